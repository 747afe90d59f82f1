"""Authenticated, authorized link: zenoh's mutual TLS and access control, and test certificates.

`security_options` is what `hardware.link.config.LinkSettings.zenoh_options` adds when
``[link.security] enabled`` is true:

- ``transport/link/protocols = ["tls"]`` and ``transport/link/tls``: the CA, this process's
  certificate and key for both listening and connecting, client certificates required
  (``enable_mtls``), the server's name checked against its certificate
  (``verify_name_on_connect``), links closed when a certificate expires;
- in router mode, ``access_control``: puts and deletes on the controller's topics only from
  the controller's certificate common names, on the motion-capture topics only from the
  motion capture's, everything else allowed to any TLS-authenticated peer, and nothing to
  anyone else (``default_permission = "deny"``). Rules match rmw_zenoh's key expressions
  ``<domain>/<topic>/<type>/<hash>`` with ``*`` for type and hash, so a publisher with
  another type or hash is denied too.

The router enforces the rules on the messages it receives from its remote peers; a
router's own session (the emulator's simulated motion capture) is not filtered.
`make_test_certificates` (``ff-gym make-test-certs DIR``) writes a TEST CA, one
certificate per identity of `IDENTITIES`, the lab router's security settings
(``router-security.json5``) and link TOMLs with security on as the test identities. See
hardware/SECURITY.md.
"""

from __future__ import annotations

import argparse
import datetime
import ipaddress
import json
import os
import re
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ff_gym.params import ParameterError

if TYPE_CHECKING:
    from hardware.link.config import LinkConfig, LinkSettings, SecuritySettings

# Every message kind zenoh's access control knows (zenoh 1.x, DEFAULT_CONFIG.json5).
ACL_MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
)
IDENTITIES = ("controller", "mocap", "router", "intruder")  # CN "ff-gym-<identity>"
TEST_ORGANIZATION = "ff-gym TEST certificates, not for production"
ROUTER_FILE = "router-security.json5"
README_FILE = "README-TEST-CERTIFICATES.txt"
LINK_FILE_IDENTITIES = ("controller", "mocap", "intruder")  # test-link-<identity>.toml


def common_name(identity: str) -> str:
    """The certificate common name of a test identity."""
    return f"ff-gym-{identity}"


def topic_key_expressions(domain_id: int, topics: tuple[str, ...]) -> list[str]:
    """rmw_zenoh's key expressions of `topics` on `domain_id`, any type and type hash."""
    return [f"{domain_id}/{topic.strip('/')}/*/*" for topic in topics]


def tls_options(security: SecuritySettings) -> dict[str, Any]:
    """zenoh's ``transport/link/tls`` for one identity (the same files to listen and connect)."""
    return {
        "root_ca_certificate": security.ca_certificate,
        "listen_certificate": security.certificate,
        "listen_private_key": security.private_key,
        "connect_certificate": security.certificate,
        "connect_private_key": security.private_key,
        "enable_mtls": True,
        "verify_name_on_connect": True,
        "close_link_on_expiration": True,
    }


def access_control(settings: LinkSettings) -> dict[str, Any]:
    """zenoh's ``access_control`` for a router: see the module docstring."""
    security = settings.security
    controller = topic_key_expressions(settings.domain_id, security.controller_topics)
    mocap = topic_key_expressions(settings.domain_id, security.mocap_topics)
    publish = ["put", "delete"]

    def rule(rule_id: str, permission: str, messages: list[str], keys: list[str]) -> dict:
        flows = ["ingress", "egress"] if rule_id == "ros_graph" else ["ingress"]
        return {
            "id": rule_id,
            "permission": permission,
            "messages": messages,
            "flows": flows,
            "key_exprs": keys,
        }

    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": [
            rule("ros_graph", "allow", list(ACL_MESSAGES), ["**"]),
            rule("controller_topics_closed", "deny", publish, controller),
            rule("mocap_topics_closed", "deny", publish, mocap),
            rule("controller_topics_open", "allow", publish, controller),
            rule("mocap_topics_open", "allow", publish, mocap),
        ],
        "subjects": [
            {"id": "authenticated", "link_protocols": ["tls"]},
            {"id": "controller", "cert_common_names": list(security.controller_names)},
            {"id": "mocap", "cert_common_names": list(security.mocap_names)},
        ],
        "policies": [
            {
                "id": "graph",
                "rules": ["ros_graph", "controller_topics_closed", "mocap_topics_closed"],
                "subjects": ["authenticated"],
            },
            {"id": "controller", "rules": ["controller_topics_open"], "subjects": ["controller"]},
            {"id": "mocap", "rules": ["mocap_topics_open"], "subjects": ["mocap"]},
        ],
    }


def security_options(settings: LinkSettings) -> dict[str, Any]:
    """The zenoh config entries (json5 path -> value) that security adds to `settings`;
    ParameterError when a certificate file is missing."""
    security = settings.security
    for name in ("ca_certificate", "certificate", "private_key"):
        if not Path(getattr(security, name)).is_file():
            raise ParameterError(f"link.security.{name}: no file {getattr(security, name)}")
    options: dict[str, Any] = {
        "transport/link/protocols": ["tls"],
        "transport/link/tls": tls_options(security),
    }
    if settings.mode == "router":
        options["access_control"] = access_control(settings)
    return options


def router_config(
    config: LinkConfig, certificate: Path, private_key: Path, ca_certificate: Path, listen: str
) -> dict[str, Any]:
    """The security part of a lab router's zenoh config (nested, as in a json5 file): the
    same options the emulator's router gets from `config`, with the router's own files."""
    security = replace(
        config.link.security,
        enabled=True,
        ca_certificate=str(ca_certificate),
        certificate=str(certificate),
        private_key=str(private_key),
    )
    link = replace(config.link, mode="router", connect=(), listen=(listen,), security=security)
    nested: dict[str, Any] = {}
    for path, value in link.zenoh_options().items():
        if path.startswith(("scouting/", "connect/")):
            continue  # the router's scouting and its links to other routers are the lab's
        *parents, leaf = path.split("/")
        node = nested
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return nested


def secure_link_text(base: str, identity: str) -> str:
    """A link TOML's text `base` with security on, `identity`'s test files (beside it) and
    ``tls/`` instead of ``tcp/`` endpoints; ValueError when a key is not found once."""
    values = {
        "enabled": "true",
        "ca_certificate": '"test-ca.pem"',
        "certificate": f'"test-{identity}.pem"',
        "private_key": f'"test-{identity}.key"',
    }
    text = base
    for key, value in values.items():
        text, count = re.subn(rf"^{key} = .*$", f"{key} = {value}", text, count=1, flags=re.M)
        if count != 1:
            raise ValueError(f"the link TOML has no line starting '{key} = '")
    for key in ("connect", "listen"):
        text = re.sub(
            rf"^{key} = .*$", lambda line: line[0].replace('"tcp/', '"tls/'), text, flags=re.M
        )
    return text


def make_test_certificates(
    directory: Path,
    hosts: tuple[str, ...] = (),
    days: int = 90,
    listen: str = "tls/[::]:7447",
    link_file: Path | None = None,
) -> list[Path]:
    """Write a TEST CA (``test-ca.pem``; its key is not kept), for each of `IDENTITIES` a
    certificate ``test-<identity>.pem`` (CN ``ff-gym-<identity>``, valid for `days`, for
    ``localhost``, ``127.0.0.1`` and `hosts`) with its key ``test-<identity>.key`` (mode
    0600), the router's `router_config` for `link_file` (default: the lab's link TOML) as
    ``router-security.json5``, for each of `LINK_FILE_IDENTITIES` that link TOML with its
    identity (`secure_link_text`) as ``test-link-<identity>.toml``, and a README saying they
    are test material. Returns the paths written."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    from hardware.link.config import DEFAULT_LINK_FILE, load_link_config

    link_file = link_file or DEFAULT_LINK_FILE
    directory.mkdir(parents=True, exist_ok=True)
    now = datetime.datetime.now(datetime.UTC)
    start, end = now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=days)

    def name(common: str) -> x509.Name:
        return x509.Name(
            [
                x509.NameAttribute(NameOID.ORGANIZATION_NAME, TEST_ORGANIZATION),
                x509.NameAttribute(NameOID.COMMON_NAME, common),
            ]
        )

    def builder(subject: x509.Name, issuer: x509.Name, key: Any) -> x509.CertificateBuilder:
        return (
            x509.CertificateBuilder()
            .subject_name(subject)
            .issuer_name(issuer)
            .public_key(key)
            .serial_number(x509.random_serial_number())
            .not_valid_before(start)
            .not_valid_after(end)
        )

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = name("ff-gym TEST CA")
    ca = (
        builder(ca_name, ca_name, ca_key.public_key())
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=False,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                key_cert_sign=True,
                crl_sign=True,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), False)
        .sign(ca_key, hashes.SHA256())
    )
    written = [directory / "test-ca.pem"]
    written[0].write_bytes(ca.public_bytes(serialization.Encoding.PEM))

    alt_names: list[x509.GeneralName] = []
    for host in ("localhost", "127.0.0.1", *hosts):
        try:
            alt_names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            alt_names.append(x509.DNSName(host))
    for identity in IDENTITIES:
        key = ec.generate_private_key(ec.SECP256R1())
        certificate = (
            builder(name(common_name(identity)), ca_name, key.public_key())
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.SubjectAlternativeName(alt_names), critical=False)
            .add_extension(
                x509.ExtendedKeyUsage(
                    [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
                ),
                critical=False,
            )
            .add_extension(
                x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), False
            )
            .sign(ca_key, hashes.SHA256())
        )
        pem, key_file = directory / f"test-{identity}.pem", directory / f"test-{identity}.key"
        pem.write_bytes(certificate.public_bytes(serialization.Encoding.PEM))
        descriptor = os.open(key_file, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(descriptor, "wb") as stream:
            stream.write(
                key.private_bytes(
                    serialization.Encoding.PEM,
                    serialization.PrivateFormat.PKCS8,
                    serialization.NoEncryption(),
                )
            )
        os.chmod(key_file, 0o600)  # also when the file existed with other permissions
        written += [pem, key_file]

    folder = directory.resolve()
    router = router_config(
        load_link_config(link_file),
        folder / "test-router.pem",
        folder / "test-router.key",
        folder / "test-ca.pem",
        listen,
    )
    router_file = directory / ROUTER_FILE
    router_file.write_text(
        "// TEST security settings of the lab's zenoh router (rmw_zenohd), made by\n"
        "// `ff-gym make-test-certs`: merge into the router's config file; hardware/SECURITY.md.\n"
        + json.dumps(router, indent=2)
        + "\n"
    )
    link_files = []
    for identity in LINK_FILE_IDENTITIES:
        link_files.append(directory / f"test-link-{identity}.toml")
        link_files[-1].write_text(secure_link_text(link_file.read_text(), identity))
    readme = directory / README_FILE
    readme.write_text(
        "TEST CERTIFICATES made by `ff-gym make-test-certs`: for tests and rehearsals only.\n"
        "The CA's key was discarded, and these keys are stored unencrypted; a lab's own CA\n"
        "issues the certificates of the platform. See hardware/SECURITY.md.\n\n"
        + "".join(
            f"test-{identity}.pem / .key: common name {common_name(identity)}\n"
            for identity in IDENTITIES
        )
        + f"hosts: localhost, 127.0.0.1{''.join(', ' + h for h in hosts)}; "
        f"valid until {end:%Y-%m-%d %H:%M} UTC\n"
        "test-link-<identity>.toml: the link config with security on as that identity;\n"
        f"{ROUTER_FILE}: the router's TLS and access control, to merge into its config.\n"
    )
    return [*written, router_file, *link_files, readme]


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    parser = parser or argparse.ArgumentParser(
        prog="ff-gym make-test-certs", description=make_test_certificates.__doc__
    )
    parser.add_argument("directory", type=Path, help="where to write the test certificates")
    parser.add_argument(
        "--host",
        action="append",
        default=[],
        help="another name or IP address the certificates are valid for (the router's); repeat",
    )
    parser.add_argument("--days", type=int, default=90, help="validity in days (default 90)")
    parser.add_argument(
        "--config",
        type=Path,
        default=None,
        help="the link TOML the rules and test-link files derive from (default: the lab's)",
    )
    parser.add_argument(
        "--listen", default="tls/[::]:7447", help="the router's endpoint in router-security.json5"
    )
    return parser


def run_from_arguments(args: argparse.Namespace) -> None:
    """Make the test certificates and print what was written."""
    if args.days < 1:
        raise SystemExit("--days: must be at least 1")
    for path in make_test_certificates(
        args.directory, tuple(args.host), args.days, args.listen, args.config
    ):
        print(path)
