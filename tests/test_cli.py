"""The ff-gym simulation commands: --platform, the policy names of evaluate, --follower."""

import json
from pathlib import Path

import pytest

import ff_gym
from baselines import cli
from baselines.followers import FOLLOWERS

HEXA_FILE = Path(ff_gym.__file__).parent / "platforms" / "hexa.toml"


def test_evaluate_runs_the_reference_on_another_platform_file(tmp_path):
    argv = ["evaluate", "--platform", str(HEXA_FILE), "--episodes", "1", "--workers", "1"]
    cli.main([*argv, "--out", str(tmp_path)])
    summary = json.loads((tmp_path / "summary.json").read_text())
    (episode,) = summary["episodes_detail"]
    assert len(episode["propellant"]["valve_open_time_s"]) == 6  # HEXA's valves
    assert episode["end_reason"] == "success" and summary["success_rate"] == 1.0


def test_every_simulation_command_takes_a_platform_file():
    parser = cli.build_parser()
    for command in ("demo", "stabilize", "montecarlo", "line", "evaluate", "train"):
        args = parser.parse_args([command, "--platform", str(HEXA_FILE)])
        assert args.platform == HEXA_FILE
    with pytest.raises(SystemExit):
        parser.parse_args(["demo", "--platform", "no/such/platform.toml"])


def test_follower_choices_come_from_the_registry():
    parser = cli.build_parser()
    for name in FOLLOWERS:
        assert parser.parse_args(["demo", "--follower", name]).follower == name
    with pytest.raises(SystemExit):
        parser.parse_args(["demo", "--follower", "pid"])


def test_evaluate_names_a_bad_policy_in_one_line(tmp_path):
    with pytest.raises(SystemExit, match=r"ff-gym evaluate: policy 'nope' is neither"):
        cli.main(["evaluate", "--policy", "nope", "--episodes", "1", "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match=r"acts on \(9,\) actions; the env has \(7,\)"):
        cli.main(
            [
                "evaluate",
                "--policy",
                "ppo-goal",
                "--platform",
                str(HEXA_FILE),
                "--out",
                str(tmp_path),
            ]
        )
