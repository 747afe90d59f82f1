"""Certificates and keys are checked before any session opens (hardware/link/identity.py):
each fault is one line naming the file and the fix, exit status 2 from the commands, and
nothing started (no connection attempt, no summary, no listening port); expiry within the
warning window is printed at start and recorded in deploy's summary. Keys are written new,
never through a link, mode 0600, and not into a git work tree unless asked.
"""

import datetime
import json
import os
import re
import socket
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from cryptography.hazmat.primitives import serialization

from baselines.commands import cli
from hardware.emulator import free_port
from hardware.env import HardwareFloatingPlatformEnv
from hardware.link.certificates import (
    GitTreeError,
    issue,
    make_test_certificates,
    new_ca,
    write_identity,
)
from hardware.link.config import load_link_config
from hardware.link.identity import CertificateError, check_files

ROOT = Path(__file__).resolve().parents[3]
DAY = datetime.timedelta(days=1)


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """TEST link TOMLs beside a CA whose key the test keeps (to issue faulty certificates)."""
    directory = tmp_path_factory.mktemp("lab")
    make_test_certificates(directory)
    now = datetime.datetime.now(datetime.UTC)
    ca = new_ca(now - DAY, now + 400 * DAY)
    (directory / "test-ca.pem").write_bytes(ca[0].public_bytes(serialization.Encoding.PEM))
    write_identity(
        directory, "test-controller", *issue(ca, "ff-gym-controller", now - DAY, now + 300 * DAY)
    )
    return ca, directory


def _fault(lab, tmp_path, fault):
    """A copy of the controller's link TOML whose files have `fault`; the file at fault."""
    ca, directory = lab
    now = datetime.datetime.now(datetime.UTC)
    certificate, key = directory / "test-controller.pem", directory / "test-controller.key"
    if fault in ("not_yet_valid", "expired", "key_of_another"):
        start, end = {
            "not_yet_valid": (now + DAY, now + 2 * DAY),
            "expired": (now - 2 * DAY, now - DAY),
            "key_of_another": (now - DAY, now + DAY),
        }[fault]
        write_identity(tmp_path, "faulty", *issue(ca, "ff-gym-controller", start, end))
        certificate = tmp_path / "faulty.pem"
        if fault == "key_of_another":
            key = directory / "test-router.key"  # the other CA's router: any other key
            key.chmod(0o600)
        else:
            key = tmp_path / "faulty.key"
    elif fault == "wrong_ca":
        other = tmp_path / "other"
        make_test_certificates(other)
        certificate, key = other / "test-controller.pem", other / "test-controller.key"
    elif fault == "key_readable":
        key = tmp_path / "readable.key"
        key.write_bytes((directory / "test-controller.key").read_bytes())
        key.chmod(0o644)
    elif fault == "not_a_certificate":
        certificate = tmp_path / "empty.pem"
        certificate.write_text("")
    text = (directory / "test-link-controller.toml").read_text()
    text = text.replace('"test-controller.pem"', f'"{certificate}"')
    text = text.replace('"test-controller.key"', f'"{key}"')
    text = text.replace('"test-ca.pem"', f'"{directory / "test-ca.pem"}"')
    path = tmp_path / "link.toml"
    path.write_text(text)
    at_fault = key if fault in ("key_of_another", "key_readable") else certificate
    return path, at_fault


FAULTS = {  # the fault -> what its line says
    "not_yet_valid": "is not valid before",
    "expired": "expired on",
    "wrong_ca": "is not signed by the CA in",
    "key_of_another": "is not the key of",
    "key_readable": "is readable by group or others (mode 0644); make it its user's only",
    "not_a_certificate": "is not a PEM certificate",
}


class Listener:
    """A plain TCP socket on 127.0.0.1 that counts the connections made to it."""

    def __init__(self):
        self.socket = socket.socket()
        self.socket.bind(("127.0.0.1", 0))
        self.socket.listen(8)
        self.socket.settimeout(0.2)
        self.port = self.socket.getsockname()[1]

    def connections(self):
        count = 0
        try:
            while True:
                self.socket.accept()[0].close()
                count += 1
        except TimeoutError:
            return count


@pytest.mark.parametrize("fault", FAULTS)
def test_a_certificate_or_key_fault_is_one_line_exit_2_and_nothing_started(
    lab, tmp_path, fault, capsys
):
    path, at_fault = _fault(lab, tmp_path, fault)
    listener = Listener()  # where the link would connect: no attempt may reach it
    text = path.read_text().replace("tls/127.0.0.1:7447", f"tls/127.0.0.1:{listener.port}")
    path.write_text(text)
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exited:
        cli.main(
            ["deploy", "--target", str(path), "--dry-run", "--max-seconds", "1", "--out", str(out)]
        )
    assert exited.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ff-gym deploy: link.security.")
    assert str(at_fault) in lines[0] and FAULTS[fault] in lines[0]
    assert not out.exists()  # no summary, no log: nothing started
    with pytest.raises(CertificateError, match=re.escape(FAULTS[fault])):
        HardwareFloatingPlatformEnv(link_config=path)  # the env's own door, same line
    assert listener.connections() == 0


def test_the_emulator_refuses_a_faulty_key_before_it_listens(lab, tmp_path):
    path, key = _fault(lab, tmp_path, "key_readable")
    port = free_port()
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "hardware.emulator",
            "--config",
            str(path),
            "--listen-port",
            str(port),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.strip() == (
        f"ff-gym emulate: link.security.private_key: {key} is readable by group or others "
        f"(mode 0644); make it its user's only: chmod 600 {key}"
    )
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", port))  # nothing listened there


def test_expiry_within_the_warning_window_is_printed_at_start_and_recorded(lab, tmp_path, capsys):
    ca, directory = lab
    now = datetime.datetime.now(datetime.UTC)
    write_identity(tmp_path, "soon", *issue(ca, "ff-gym-controller", now - DAY, now + 3 * DAY))
    text = (directory / "test-link-controller.toml").read_text()
    text = text.replace('"test-controller.pem"', f'"{tmp_path / "soon.pem"}"')
    text = text.replace('"test-controller.key"', f'"{tmp_path / "soon.key"}"')
    text = text.replace('"test-ca.pem"', f'"{directory / "test-ca.pem"}"')
    listener = Listener()  # a port where no router answers: the run ends at once
    text = text.replace("tls/127.0.0.1:7447", f"tls/127.0.0.1:{listener.port}")
    path = tmp_path / "link.toml"
    path.write_text(text)
    config = load_link_config(path)
    assert check_files(config.link.security) and not check_files(
        load_link_config(path, {"link.security.expiry_warning_days": 2}).link.security
    )
    out = tmp_path / "out"
    listener.socket.close()
    with pytest.raises(SystemExit) as exited:
        cli.main(
            ["deploy", "--target", str(path), "--dry-run", "--max-seconds", "1", "--out", str(out)]
        )
    assert exited.value.code == 1  # no router: the run fails, after the warning
    err = capsys.readouterr().err
    first = err.splitlines()[0]
    assert first.startswith("ff-gym deploy: warning: link.security.certificate: ")
    assert "in 3.0 days (warning at 14)" in first
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["certificate_warnings"]) == 1
    assert "soon.pem expires on" in summary["certificate_warnings"][0]


def test_keys_are_written_new_never_through_a_link_and_mode_0600(tmp_path):
    victim = tmp_path / "victim"
    victim.write_text("untouched")
    certs = tmp_path / "certs"
    certs.mkdir()
    (certs / "test-controller.key").symlink_to(victim)  # a link where the key goes
    (certs / "test-mocap.partial.key").symlink_to(victim)  # and where its partial file goes
    (certs / "test-ca.partial.pem").symlink_to(victim)  # a certificate's partial file too
    old_umask = os.umask(0)  # the widest umask: the mode must not come from it
    try:
        make_test_certificates(certs)
    finally:
        os.umask(old_umask)
    assert victim.read_text() == "untouched"
    for key in certs.glob("*.key"):
        assert not key.is_symlink() and stat.S_IMODE(key.stat().st_mode) == 0o600
    for certificate in certs.glob("test-*.pem"):
        assert stat.S_IMODE(certificate.stat().st_mode) == 0o644
    assert not list(certs.glob("*.partial*"))


def test_make_test_certs_refuses_a_git_work_tree_unless_told(tmp_path, capsys):
    (tmp_path / ".git").mkdir()
    inside = tmp_path / "deep" / "certs"
    with pytest.raises(SystemExit) as exited:
        cli.main(["make-test-certs", str(inside)])
    assert exited.value.code == 2
    line = capsys.readouterr().err.strip()
    assert "\n" not in line and f"inside the git work tree {tmp_path}" in line
    assert not (tmp_path / "deep").exists()  # nothing written
    with pytest.raises(GitTreeError):
        make_test_certificates(inside)
    cli.main(["make-test-certs", str(inside), "--in-git-tree"])
    assert (inside / "test-controller.key").is_file()


def test_the_repository_ignores_key_material_and_the_sample_points_outside_it():
    for name in ("hardware/config/certs/test-controller.key", "lab/ca.pem", "x/router.csr"):
        done = subprocess.run(["git", "check-ignore", "-q", name], cwd=ROOT)
        assert done.returncode == 0, name
    security = load_link_config().link.security
    for name in ("ca_certificate", "certificate", "private_key"):
        path = Path(getattr(security, name))
        assert path.is_absolute() and not path.is_relative_to(ROOT), path


def test_deploy_refuses_the_emulator_with_a_secure_config(lab, tmp_path, capsys):
    """The emulator needs the router's identity, the env the controller's: one file cannot
    serve both, so the usage error comes before anything starts."""
    _, directory = lab
    out = tmp_path / "out"
    argv = ["deploy", "--config", str(directory / "test-link-controller.toml"), "--out", str(out)]
    with pytest.raises(SystemExit) as exited:
        cli.main(argv)
    assert exited.value.code == 2
    assert "has security on, and the emulator and the env need" in capsys.readouterr().err
    assert not out.exists()
