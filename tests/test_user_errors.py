"""Failures a user can cause end in one line that names the problem and what to do, and
leave nothing behind: a port in use, no router, a port out of range, a bad training
setting. Real zenoh sessions on loopback."""

from __future__ import annotations

import socket

import pytest

from baselines.commands.cli import main
from baselines.learning.config import TrainConfig
from ff_gym.params import ParameterError
from hardware.emulator import free_port
from hardware.link.config import load_link_config
from hardware.link.transport import LinkError, open_link


def one_line_error(capsys, argv: list[str]) -> tuple[int, str]:
    """The exit status and the error line of ``ff-gym ARGV`` (argparse's usage errors:
    the last line, after the usage)."""
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    code = exit_info.value.code
    if isinstance(code, str):  # SystemExit(message): Python prints it, exit status 1
        return 1, code
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 or len(lines) == 1, lines
    return code, lines[-1]


def test_a_port_in_use_is_named_with_what_to_do():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        config = load_link_config().on_loopback_port(port, listen=True)
        with pytest.raises(LinkError) as error:
            open_link(config)
    text = str(error.value)
    assert f"tcp/127.0.0.1:{port}" in text and "in use" in text
    assert ".rs" not in text and "LinkSettings(" not in text


def test_no_router_reachable_is_named_with_what_to_do():
    config = load_link_config().on_loopback_port(free_port())
    with pytest.raises(LinkError) as error:
        open_link(config)
    text = str(error.value)
    assert "no zenoh router reachable" in text and "rmw_zenohd" in text
    assert ".rs" not in text and "LinkSettings(" not in text


def test_ports_out_of_range_are_refused_before_anything_opens(capsys):
    code, line = one_line_error(capsys, ["emulate", "--listen-port", "99999"])
    assert code == 2 and "1..65535" in line
    with pytest.raises(ParameterError, match=r"needs a port in 1\.\.65535"):
        load_link_config(overrides={"link.connect": ["tcp/127.0.0.1:70000"]})


def test_a_link_config_for_another_ros_distro_is_refused():
    with pytest.raises(ParameterError, match="ros_distro: the link speaks 'jazzy'"):
        load_link_config(overrides={"link.ros_distro": "humble"})


def test_a_bad_training_setting_writes_nothing(tmp_path, capsys):
    out = tmp_path / "agent"
    code, line = one_line_error(
        capsys, ["train", "--learning-rate", "-1", "--timesteps", "10", "--out", str(out)]
    )
    assert code == 2 and "--learning-rate: must be a number > 0, got -1" in line
    assert not out.exists()
    with pytest.raises(ValueError, match="learning_rate must be a positive number"):
        TrainConfig(learning_rate=float("nan"))  # the Python API checks it too
    for argv, message in (
        (["--success-threshold", "position_m=-0.01"], "success threshold position_m must be > 0"),
        (["--history", "-2"], "history must be an integer >= 0, got -2"),
    ):
        code, line = one_line_error(
            capsys, ["train", *argv, "--timesteps", "10", "--out", str(out)]
        )
        assert code != 0 and message in line
        assert not out.exists()
    code, line = one_line_error(capsys, ["retrain", str(tmp_path / "none"), "--out", str(out)])
    assert code != 0 and "is not a saved agent" in line and "train_summary.json" in line
    assert not out.exists()


def test_deploy_without_a_router_leaves_its_summary_and_no_empty_log(tmp_path, capsys):
    from link_support import link_file

    config = link_file(tmp_path, free_port())
    out = tmp_path / "deploy"
    with pytest.raises(SystemExit) as exit_info:
        main(["deploy", "--target", str(config), "--max-seconds", "1", "--out", str(out)])
    assert exit_info.value.code == 1
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert "no zenoh router reachable" in line and "valves closed" in line
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]


@pytest.mark.parametrize("command", ["deploy", "excite"])
def test_a_start_off_the_floor_is_a_usage_error_before_anything_starts(command, tmp_path, capsys):
    out = tmp_path / "out"
    code, line = one_line_error(capsys, [command, "--start", "5", "0", "0", "--out", str(out)])
    assert code == 2 and "--start (5.000, 0.000) is off the floor" in line
    assert not out.exists()


def test_a_rehearsal_config_beside_a_lab_target_is_a_usage_error(tmp_path, capsys):
    from link_support import link_file

    config = link_file(tmp_path, free_port())
    out = tmp_path / "out"
    argv = ["deploy", "--target", str(config), "--config", str(config), "--out", str(out)]
    code, line = one_line_error(capsys, argv)
    assert code == 2 and "--config goes with --target emulator" in line
    assert not out.exists()


def test_excite_with_a_missing_link_config_names_it(tmp_path, capsys):
    argv = ["excite", "--target", str(tmp_path / "lab.toml"), "--out", str(tmp_path / "out")]
    code, line = one_line_error(capsys, argv)
    assert code == 1 and "link config file not found" in line and "lab.toml" in line
