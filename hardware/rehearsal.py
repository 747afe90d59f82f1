"""The identities of a secured rehearsal: one link TOML per role, as the lab runs them.

A secured rehearsal (``ff-gym deploy --target emulator --secure [DIR]``) runs the lab's
configuration on one machine: the emulator is the router on its own identity, publishes
the pose as the motion capture and the valve and wheel state as the platform, each over a
session of its own that the router's access control admits or refuses as it would the
lab's, and the controller (the env) is a client on its identity. `RehearsalIdentities`
names the four link TOMLs; `rehearsal_identities` gives those of a folder laid out as
``ff-gym make-test-certs`` writes one (``test-link-<role>.toml``), or makes TEST ones in a
private temporary folder that it removes after.
"""

from __future__ import annotations

import contextlib
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, fields
from pathlib import Path

from ff_gym.params import ParameterError
from hardware.link.config import load_link_config


@dataclass(frozen=True)
class RehearsalIdentities:
    """The link TOML of each role of a secured rehearsal (security on in each)."""

    router: Path  # the emulator's router session
    mocap: Path  # the emulator's pose publisher
    platform: Path  # the emulator's drivers: valve and wheel state, the commands read
    controller: Path  # the env

    @classmethod
    def in_folder(cls, folder: Path) -> RehearsalIdentities:
        """``folder/test-link-<role>.toml`` of each role; ParameterError naming the first
        file that is missing or has security off."""
        paths = {field.name: folder / f"test-link-{field.name}.toml" for field in fields(cls)}
        for role, path in paths.items():
            if not path.is_file():
                raise ParameterError(
                    f"--secure: no {path} (the {role}'s link TOML); make the folder with "
                    f"ff-gym make-test-certs {folder}, or give one laid out like it"
                )
            if not load_link_config(path).link.security.enabled:
                raise ParameterError(f"--secure: {path} has security off ([link.security])")
        return cls(**paths)

    def emulator_roles(self) -> dict[str, Path]:
        """The emulator's client sessions beside its router: role -> link TOML."""
        return {"mocap": self.mocap, "platform": self.platform}

    def files(self) -> dict[str, Path]:
        """Every role's link TOML: role -> path."""
        return {field.name: getattr(self, field.name) for field in fields(self)}

    def common_names(self) -> dict[str, str]:
        """Every role's identity: role -> its certificate's common name."""
        from cryptography import x509  # the hardware extra
        from cryptography.x509.oid import NameOID

        names = {}
        for role, path in self.files().items():
            pem = Path(load_link_config(path).link.security.certificate).read_bytes()
            subject = x509.load_pem_x509_certificate(pem).subject
            names[role] = str(subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value)
        return names


@contextlib.contextmanager
def rehearsal_identities(
    folder: Path | None = None, link_file: Path | None = None
) -> Iterator[RehearsalIdentities]:
    """`folder`'s identities (`RehearsalIdentities.in_folder`), or, with None, fresh TEST
    identities made from `link_file` (default: the lab's link TOML;
    `hardware.link.certificates.make_test_certificates`) in a temporary folder only this
    user may read, removed when the block ends."""
    if folder is not None:
        yield RehearsalIdentities.in_folder(folder)
        return
    from hardware.link.certificates import make_test_certificates  # cryptography: hardware extra

    with tempfile.TemporaryDirectory(prefix="ff-gym-rehearsal-") as made:
        make_test_certificates(Path(made), link_file=link_file)
        yield RehearsalIdentities.in_folder(Path(made))
