"""A secured rehearsal (``ff-gym deploy --target emulator --secure [DIR]``): the emulator as
the router, its pose and drivers on the mocap's and the platform's identities through the
router's access control, the env as the controller; real zenoh sessions over loopback TLS
and a real emulator process."""

import json
import re
import shutil
import tempfile
from pathlib import Path

import pytest
from link_support import SHARED_MACHINE_TIMING, link_file

from baselines.commands import cli
from hardware.link.certificates import make_test_certificates
from hardware.link.config import load_link_config
from hardware.rehearsal import RehearsalIdentities, rehearsal_identities

ROLES = ("router", "mocap", "platform", "controller")


@pytest.fixture(scope="module")
def rehearsal(tmp_path_factory):
    """A folder laid out as make-test-certs writes one, on the shared machine's timing."""
    directory = tmp_path_factory.mktemp("rehearsal")
    base = link_file(directory, timing=SHARED_MACHINE_TIMING)
    make_test_certificates(directory / "certs", link_file=base)
    return directory / "certs"


def deploy(*arguments):
    with pytest.raises(SystemExit) as exited:
        cli.main(["deploy", "--target", "emulator", *arguments])
    return exited.value.code


def test_a_secured_rehearsal_runs_each_role_on_its_own_identity(rehearsal, tmp_path, capsys):
    out = tmp_path / "out"
    status = deploy("--secure", str(rehearsal), "--start", "0.1", "0.1", "0.0", "--out", str(out))
    assert status == 0, capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success"] and summary["end_reason"] == "success"
    assert summary["identities"] == {role: f"ff-gym-{role}" for role in ROLES}
    assert summary["certificate_warnings"] == []


def test_a_mocap_outside_the_mocap_role_gets_no_pose_to_the_controller(rehearsal, tmp_path, capsys):
    """The emulator's pose goes through the router's access control as the lab's motion
    capture does: on the intruder's identity (a CA identity of no role) nothing arrives."""
    folder = tmp_path / "certs"
    shutil.copytree(rehearsal, folder)
    mocap = folder / "test-link-mocap.toml"
    mocap.write_text(mocap.read_text().replace("test-mocap.", "test-intruder."))
    out = tmp_path / "out"
    assert deploy("--secure", str(folder), "--dry-run", "--out", str(out)) == 1
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line.startswith("ff-gym deploy: ") and "pose" in line, line
    summary = json.loads((out / "summary.json").read_text())
    assert summary["end_reason"] == "error" and summary["identities"]["mocap"] == "ff-gym-intruder"


def test_fresh_identities_are_test_material_of_each_role_removed_after():
    with rehearsal_identities() as identities:
        folder = identities.router.parent
        assert folder.parent == Path(tempfile.gettempdir())
        assert folder.stat().st_mode & 0o077 == 0  # this user's only
        assert identities.common_names() == {role: f"ff-gym-{role}" for role in ROLES}
        for path in identities.files().values():
            assert load_link_config(path).link.security.enabled
    assert not folder.exists()


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["--secure", "--config", "x.toml"], "--secure brings every role's link TOML"),
        (["--secure", "NO_SUCH_DIR"], "--secure: no NO_SUCH_DIR/test-link-router.toml"),
    ],
)
def test_secure_usage_errors_are_one_line_and_start_nothing(tmp_path, capsys, arguments, message):
    out = tmp_path / "out"
    if "--config" in arguments:
        arguments[arguments.index("x.toml")] = str(link_file(tmp_path))
    assert deploy(*arguments, "--out", str(out)) == 2
    assert re.search(re.escape(message), capsys.readouterr().err)
    assert not out.exists()


def test_a_folder_with_security_off_is_refused_by_name(rehearsal, tmp_path):
    folder = tmp_path / "certs"
    shutil.copytree(rehearsal, folder)
    controller = folder / "test-link-controller.toml"
    controller.write_text(controller.read_text().replace("enabled = true", "enabled = false", 1))
    with pytest.raises(ValueError, match=re.escape(f"{controller} has security off")):
        RehearsalIdentities.in_folder(folder)


def test_secure_with_a_lab_target_is_a_usage_error(rehearsal, tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["deploy", "--target", str(rehearsal / "test-link-controller.toml"), "--secure"]
    with pytest.raises(SystemExit) as exited:
        cli.main([*argv, "--out", str(out)])
    assert exited.value.code == 2
    assert "--secure goes with --target emulator" in capsys.readouterr().err
    assert not out.exists()
