"""The ff-gym simulation commands: --platform, --floor, the policy names of evaluate,
--follower, --warm-starts."""

import contextlib
import dataclasses
import io
import json
import struct
from pathlib import Path

import numpy as np
import pytest

import ff_gym
from baselines.commands import cli, simulation
from baselines.control.followers import FOLLOWERS
from baselines.figures import style
from baselines.planning.planner import PlannerSettings, TrajectoryPlanner, cached_planner
from baselines.planning.warm_start import Grid, build_table, task_goal
from ff_gym.arguments import floor_spec
from ff_gym.inertial_estimation import InertialEstimator
from ff_gym.params import load_platform

HEXA_FILE = Path(ff_gym.__file__).parent / "platforms" / "hexa.toml"
IMU_FILE = HEXA_FILE.with_name("reacsa_imu.toml")
EXAMPLE_MAP = Path(ff_gym.__file__).parent / "floors" / "example_tilt.csv"
SIMULATION_COMMANDS = ("demo", "stabilize", "montecarlo", "line", "evaluate", "compare")
ONE_EPISODE = ["--episodes", "1", "--workers", "1", "--no-figures"]  # in this process, tables only


def test_evaluate_runs_the_reference_on_another_platform_file(tmp_path):
    argv = ["evaluate", "--platform", str(HEXA_FILE), *ONE_EPISODE]
    cli.main([*argv, "--out", str(tmp_path)])
    summary = json.loads((tmp_path / "summary.json").read_text())
    (episode,) = summary["episodes_detail"]
    assert len(episode["propellant"]["valve_open_time_s"]) == 6  # HEXA's valves
    assert episode["end_reason"] == "success" and summary["success_rate"] == 1.0


def test_evaluate_flies_the_reference_on_a_platform_file_with_an_imu(tmp_path, monkeypatch):
    """The evaluation env observes the sensors of a file with an IMU, so the stack runs on
    its inertial filter (without them it refuses: the filter reads the observation), and
    so does an agent (the shipped one, of the default observation) through the loader."""
    steps = []
    step = InertialEstimator.step
    monkeypatch.setattr(  # in this process (--workers 1): count the filter's steps
        InertialEstimator, "step", lambda self, *a, **k: steps.append(1) or step(self, *a, **k)
    )
    cli.main(["evaluate", "--platform", str(IMU_FILE), *ONE_EPISODE, "--out", str(tmp_path)])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["success_rate"] == 1.0
    # the filter stepped at every env step after the first (the reset's measurement starts it)
    assert len(steps) == round(summary["episodes_detail"][0]["simulated_s"] * 100) - 1
    steps.clear()
    argv = ["evaluate", "--platform", str(IMU_FILE), "--policy", "ppo-goal", *ONE_EPISODE]
    cli.main([*argv, "--out", str(tmp_path / "agent")])
    summary = json.loads((tmp_path / "agent" / "summary.json").read_text())
    assert len(steps) == round(summary["episodes_detail"][0]["simulated_s"] * 100) - 1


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


def test_evaluate_names_a_bad_policy_in_one_line_and_writes_nothing(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(SystemExit, match=r"ff-gym evaluate: policy 'nope' is neither"):
        cli.main(["evaluate", "--policy", "nope", "--episodes", "1", "--out", str(out)])
    assert not out.exists()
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


def test_version_and_defaults_in_help(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["--version"])
    assert exit_info.value.code == 0 and capsys.readouterr().out.startswith("ff-gym 0.")
    with pytest.raises(SystemExit):
        cli.main(["montecarlo", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "episodes to run (default: 100)" in text and "(default: out/montecarlo)" in text


@dataclasses.dataclass
class Run:
    """A command's run in this process: its folder, stdout, stderr and the plans made."""

    out: Path
    stdout: str
    stderr: str
    plans: list


@pytest.fixture(scope="module")
def default_evaluate(tmp_path_factory) -> Run:
    """``ff-gym evaluate --episodes 1 --workers 1``: the reference stack, level 0, its one
    episode planned in this process (each `TrajectoryPlanner.plan` recorded)."""
    out = tmp_path_factory.mktemp("evaluate")
    plans = []
    plan = TrajectoryPlanner.plan

    def recorded(self, *args, **kwargs):
        plans.append(plan(self, *args, **kwargs))
        return plans[-1]

    stdout, stderr = io.StringIO(), io.StringIO()
    with pytest.MonkeyPatch.context() as monkeypatch:
        monkeypatch.setattr(TrajectoryPlanner, "plan", recorded)
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            cli.main(["evaluate", *ONE_EPISODE, "--out", str(out)])
    return Run(out, stdout.getvalue(), stderr.getvalue(), plans)


def test_stdout_is_the_summary_as_strict_json_and_notes_go_to_stderr(default_evaluate):
    summary = json.loads(default_evaluate.stdout)  # NaN would be refused by a strict parser
    json.dumps(summary, allow_nan=False)
    assert summary["episodes"] == 1 and "written to" in default_evaluate.stderr


def test_an_error_past_the_front_door_is_one_line_and_debug_shows_the_traceback(
    tmp_path, capsys, monkeypatch
):
    def fails(*args, **kwargs):
        raise OSError("No space left on device")

    monkeypatch.setattr(simulation.experiments, "run_montecarlo", fails)
    argv = ["montecarlo", "--episodes", "1", "--out", str(tmp_path)]
    with pytest.raises(SystemExit) as exit_info:
        cli.main(argv)
    assert exit_info.value.code == 1
    assert capsys.readouterr().err.strip() == (
        "ff-gym montecarlo: OSError: No space left on device (--debug shows where)"
    )
    with pytest.raises(OSError, match="No space left"):
        cli.main(["--debug", *argv])


def test_an_out_folder_that_cannot_be_written_is_refused_before_any_work(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["demo", "--out", str(blocker / "demo")])
    assert exit_info.value.code == 2
    assert f"{blocker} is not a writable directory" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("command", "arguments", "message"),
    [
        ("montecarlo", ["--episodes", "100000000000"], "--episodes: must be at most 1,000,000"),
        ("evaluate", ["--episodes", "100000000000"], "--episodes: must be at most 1,000,000"),
        ("evaluate", ["--hold-s", "-1"], "argument --hold-s: must be a number >= 0, got -1"),
        ("compare", ["--hold-s", "-1"], "argument --hold-s: must be a number >= 0, got -1"),
    ],
)
def test_a_bad_count_or_hold_is_refused_in_one_line(tmp_path, capsys, command, arguments, message):
    with pytest.raises(SystemExit) as exit_info:
        cli.main([command, *arguments, "--out", str(tmp_path / "out")])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_every_simulation_command_takes_a_floor_map():
    parser = cli.build_parser()
    argv = ["--floor", str(EXAMPLE_MAP), "--floor-spacing", "0.1", "--floor-allow-steep"]
    for command in SIMULATION_COMMANDS:
        args = parser.parse_args([command, *argv])
        assert floor_spec(args) == {
            "path": str(EXAMPLE_MAP),
            "spacing_m": 0.1,
            "allow_steep": True,
        }
        assert floor_spec(parser.parse_args([command, "--floor", "flat"])) == "flat"
        seeded = parser.parse_args([command, "--floor-seed", "7"])
        assert floor_spec(seeded) == {"seed": 7}
    with pytest.raises(SystemExit):
        parser.parse_args(["train", *argv])


def test_evaluate_on_a_floor_of_another_seed_records_it(tmp_path):
    """--floor-seed S: the uneven map drawn from seed S, another than the env's own."""
    argv = ["evaluate", *ONE_EPISODE, "--seed", "3"]
    starts, floors = [], []
    for index, floor in enumerate(([], ["--floor-seed", "11"])):
        cli.main([*argv, "--out", str(tmp_path / str(index)), *floor])
        summary = json.loads((tmp_path / str(index) / "summary.json").read_text())
        floors.append(summary["floor"])
        starts.append(summary["episodes_detail"][0]["start"])
        slope_time = summary["episodes_detail"][0]["slope_valve_time_s"]
        starts[-1].append(slope_time)
    assert floors == ["random", {"seed": 11}]
    assert starts[0][:3] == starts[1][:3]  # the same scenario
    assert starts[0][3] != starts[1][3]  # on another floor


def test_montecarlo_runs_on_the_example_floor_map(tmp_path):
    argv = ["montecarlo", *ONE_EPISODE, "--out", str(tmp_path)]
    cli.main([*argv, "--floor", str(EXAMPLE_MAP), "--floor-spacing", "0.1"])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["floor"] == {"path": str(EXAMPLE_MAP), "spacing_m": 0.1}
    assert summary["success_rate"] == 1.0


@pytest.mark.parametrize(
    ("floor_argv", "code", "message"),
    [
        (["--floor", "no/such/floor.csv", "--floor-spacing", "0.1"], 2, "is not a file"),
        (["--floor", "bumpy"], 2, "expected random, flat, tilted or a .npy/.csv map file"),
        (["--floor", str(EXAMPLE_MAP)], 2, "--floor PATH needs --floor-spacing M"),
        (["--floor", str(EXAMPLE_MAP), "--floor-spacing", "0"], 2, "must be a number > 0"),
        (["--floor", "flat", "--floor-spacing", "0.1"], 2, "go with --floor PATH"),
        (["--floor", "flat", "--floor-seed", "3"], 2, "goes with --floor random"),
        (["--floor", str(EXAMPLE_MAP), "--floor-spacing", "0.05"], 2, "must cover the whole"),
    ],
)
def test_a_bad_floor_fails_in_one_line_before_any_work(tmp_path, capsys, floor_argv, code, message):
    out = tmp_path / "demo"
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["demo", "--out", str(out), *floor_argv])
    assert exit_info.value.code == code
    errors = [line for line in capsys.readouterr().err.splitlines() if "error" in line.lower()]
    assert len(errors) == 1 and message in errors[0]
    assert not out.exists()


def test_a_steep_floor_map_needs_the_flag_and_then_warns(tmp_path, capsys):
    path = tmp_path / "steep.npy"
    np.save(path, 50 * np.loadtxt(EXAMPLE_MAP, delimiter=","))
    argv = ["montecarlo", "--out", str(tmp_path / "out"), "--floor", str(path)]
    with pytest.raises(SystemExit) as exit_info:
        cli.main([*argv, "--floor-spacing", "0.1"])
    assert exit_info.value.code == 2  # a usage error: the map the command was given
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        f"ff-gym montecarlo: error: {path}: steepest slope 0.0125 exceeds the "
        "platform's floor.max_slope 0.001 (allow_steep / --floor-allow-steep accepts it)"
    )
    args = cli.build_parser().parse_args([*argv, "--floor-spacing", "0.1", "--floor-allow-steep"])
    with pytest.warns(UserWarning, match="steepest slope 0.0125 .* accepted"):
        assert floor_spec(args)["allow_steep"] is True
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("policies", "message"),
    [
        (["reference", "nope"], "ff-gym compare: policy 'nope' is neither"),
        (["reference", "reference:tvlqr"], "name one policy twice"),
    ],
)
def test_compare_refuses_a_bad_policy_list_before_any_work(tmp_path, policies, message):
    out = tmp_path / "compare"
    with pytest.raises(SystemExit, match=message):
        cli.main(["compare", "--policies", *policies, "--episodes", "1", "--out", str(out)])
    assert not out.exists()


def test_compare_runs_every_policy_at_one_level_and_names_followers_in_the_policies():
    args = cli.build_parser().parse_args(["compare"])
    assert args.policies == list(simulation.COMPARED_POLICIES) and args.level == 0
    with pytest.raises(SystemExit):
        cli.build_parser().parse_args(["compare", "--follower", "mpc"])  # use reference:mpc


def test_every_subcommand_has_a_description_an_example_that_parses_and_option_help():
    import argparse
    import shlex

    parser = cli.build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, command in commands.choices.items():
        assert command.description, name
        assert command.epilog and command.epilog.startswith("example: ff-gym "), name
        argv = shlex.split(command.epilog.removeprefix("example: ff-gym "))
        assert argv[0] == name
        cli.build_parser().parse_args(argv)  # the example is a valid command line
        for action in command._actions:
            if action.option_strings and action.dest != "help":
                assert action.help, (name, action.option_strings)


def test_a_warning_is_one_line_naming_the_command(tmp_path):
    """In a process of its own: pytest records warnings itself."""
    import subprocess
    import sys

    path = tmp_path / "steep.npy"
    np.save(path, 50 * np.loadtxt(EXAMPLE_MAP, delimiter=","))
    argv = ["demo", "--seed", "3", "--floor", str(path), "--floor-spacing", "0.1"]
    argv += ["--floor-allow-steep", "--out", str(tmp_path / "demo")]
    result = subprocess.run(
        [sys.executable, "-c", f"from baselines.commands.cli import main; main({argv!r})"],
        capture_output=True,
        text=True,
        check=True,
    )
    warnings = [line for line in result.stderr.splitlines() if ": warning: " in line]
    assert warnings == [
        f"ff-gym demo: warning: {path}: steepest slope 0.0125 exceeds the platform's "
        "floor.max_slope 0.001; accepted (allow_steep)"
    ]


def assert_the_level_is_named_before_any_episode(stderr: str, out: Path, level, reason):
    err = stderr.splitlines()
    notes = [line for line in err if line.startswith("ff-gym evaluate:")]
    assert notes == [f"ff-gym evaluate: randomization level {level} ({reason}; --level to choose)"]
    assert err[0] == notes[0]  # before the progress bar
    assert json.loads((out / "summary.json").read_text())["level"] == level


@pytest.mark.parametrize(
    ("argv", "level", "reason"),
    [
        (["--policy", "ppo-goal"], 3, "ppo-goal's training level"),
        (["--policy", "ppo-goal", "--level", "1"], 1, "as --level asks"),
    ],
)
def test_evaluate_names_the_level_it_runs_and_why_before_any_episode(
    tmp_path, capsys, argv, level, reason
):
    """evaluate's --level defaults differ between policies (an agent's training level, 0
    for the reference stack): one stderr line says which level ran, the summary's."""
    cli.main(["evaluate", *argv, *ONE_EPISODE, "--out", str(tmp_path)])
    assert_the_level_is_named_before_any_episode(capsys.readouterr().err, tmp_path, level, reason)


def test_evaluate_of_the_reference_names_level_0_before_any_episode(default_evaluate):
    reason = "the default for reference, which has no training level"
    assert_the_level_is_named_before_any_episode(
        default_evaluate.stderr, default_evaluate.out, 0, reason
    )


def test_compare_names_its_one_level_before_any_episode(tmp_path, capsys):
    out = tmp_path / "compare"
    with pytest.raises(SystemExit, match="is neither"):  # fails after the note, before work
        cli.main(["compare", "--policies", "reference", "nope", "--level", "2", "--out", str(out)])
    assert "ff-gym compare: randomization level 2 for every policy" in capsys.readouterr().err


def _without_timing(value):
    """A summary without its wall-clock entries (they differ from run to run) and the paths
    of its files (in another folder)."""
    timing = ("wall_s", "plan_time_s", "plan_time_s_median", "plan_time_s_max", "riccati_time_ms")
    timing += ("figures", "data")
    if isinstance(value, dict):
        return {k: _without_timing(v) for k, v in value.items() if k not in timing}
    if isinstance(value, list):
        return [_without_timing(v) for v in value]
    return value


def test_evaluate_holds_the_success_set_for_hold_s_and_keeps_the_papers_metrics(tmp_path):
    """``evaluate --hold-s 3`` on two episodes: each runs 3 s past its first entry into the
    success set; the paper's metrics are those of ``--hold-s 0`` (the default, which adds no
    key and no column), and the hold's are in the records, the CSV and the summary.
    ``--no-figures`` (the last two runs) writes the same tables and no figure."""
    argv = ["evaluate", "--episodes", "2", "--workers", "1", "--floor", "flat"]
    cli.main([*argv, "--out", str(tmp_path / "plain")])
    cli.main([*argv, "--hold-s", "0", "--no-figures", "--out", str(tmp_path / "zero")])
    cli.main([*argv, "--hold-s", "3", "--no-figures", "--out", str(tmp_path / "held")])
    plain, zero, held = (
        json.loads((tmp_path / name / "summary.json").read_text())
        for name in ("plain", "zero", "held")
    )
    assert [Path(path).name for path in plain["figures"]] == ["montecarlo.png", "montecarlo.pdf"]
    assert zero["figures"] == [] and len(zero["data"]) == len(plain["data"]) == 3
    assert not list((tmp_path / "zero").glob("*.p[nd][gf]"))
    assert _without_timing(zero) == _without_timing(plain)
    for name in ("episodes.csv", "timeseries/episode_000.csv", "timeseries/episode_001.csv"):
        assert (tmp_path / "zero" / name).read_bytes() == (tmp_path / "plain" / name).read_bytes()
    header = (tmp_path / "plain" / "episodes.csv").read_text().splitlines()[0]
    assert "hold" not in header and "success_hold" not in json.dumps(plain)
    assert held["success_hold_s"] == 3.0
    summary = held.pop("success_hold")
    assert summary["episodes"] == summary["entered"] == summary["held"] == 2
    assert summary["final_position_error_m"]["p95"] < 0.2
    assert summary["wheel_saturated_s"]["max"] == 0.0  # the stack keeps its wheel in band
    for record, paper in zip(held["episodes_detail"], plain["episodes_detail"]):
        hold = record.pop("success_hold")
        # The policy's own counters count the whole episode: 3 s more of 100 Hz controls.
        assert record.pop("tvlqr")["controls"] == paper.pop("tvlqr")["controls"] + 300
        assert _without_timing(record) == _without_timing(paper)
        assert hold["end_reason"] == "held" and hold["held_s"] == pytest.approx(3.0)
        assert hold["max_position_error_m"] >= hold["final_position_error_m"]
    assert held.pop("tvlqr")["controls"] == plain.pop("tvlqr")["controls"] + 600
    assert _without_timing({k: v for k, v in held.items() if k != "success_hold_s"}) == {
        **_without_timing(plain),
        "episodes_detail": _without_timing(held["episodes_detail"]),
    }
    rows = (tmp_path / "held" / "episodes.csv").read_text().splitlines()
    assert rows[0].startswith(header + ",hold_window_s,held_s,hold_end_reason")
    assert len(rows) == 3 and ",held," in rows[1]


def test_compare_passes_the_hold_to_every_policy_and_its_figure_shows_it(tmp_path):
    argv = ["compare", "--policies", "reference", "ppo-goal", "--episodes", "2", "--workers", "1"]
    cli.main([*argv, "--floor", "flat", "--hold-s", "2", "--out", str(tmp_path)])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["success_hold_s"] == 2.0
    for name in ("reference (tvlqr)", "ppo-goal"):
        assert summary["policies"][name]["success_hold"]["episodes"] == 2
    header = (tmp_path / "compare_episodes.csv").read_text().splitlines()[0]
    assert header.endswith("episode_wheel_saturated_s,episode_wheel_outside_band_s")
    png = tmp_path / "compare.png"
    assert summary["figures"] == [str(png), str(tmp_path / "compare.pdf")]
    width_in, height_in = style.FIGURE_SIZES_IN["compare_hold"]  # with the hold's row
    size = struct.unpack(">II", png.read_bytes()[16:24])  # the PNG's IHDR width, height
    assert size == (round(width_in * style.DPI), round(height_in * style.DPI))


def test_evaluate_with_a_warm_start_table_plans_as_it_does_cold(
    default_evaluate, tmp_path, monkeypatch
):
    plans = list(default_evaluate.plans)  # the cold run's
    plan = TrajectoryPlanner.plan

    def recorded(self, *args, **kwargs):
        plans.append(plan(self, *args, **kwargs))
        return plans[-1]

    monkeypatch.setattr(TrajectoryPlanner, "plan", recorded)  # --workers 1: in this process
    argv = ["evaluate", *ONE_EPISODE]
    cold = json.loads((default_evaluate.out / "summary.json").read_text())
    (episode,) = cold["episodes_detail"]
    # a table of one entry near this episode's start (0.1 m, 0.1 m, 0.1 rad off)
    planner = cached_planner(load_platform(), PlannerSettings())
    low = tuple(float(v) for v in np.add(episode["start"], (0.1, -0.1, 0.1)))
    table = build_table(planner, task_goal(planner.params), Grid(low, (0.5, 0.5, 0.5), (1, 1, 1)))
    path = table.save(tmp_path)
    cli.main([*argv, "--warm-starts", str(path), "--out", str(tmp_path / "warm")])
    warm = json.loads((tmp_path / "warm" / "summary.json").read_text())
    (warm_episode,) = warm["episodes_detail"]
    assert warm["warm_starts"] == str(path) and "warm_starts" not in cold
    reference, planned = plans
    assert reference.solver_stats["min_time"]["warm_start"] is None
    assert planned.solver_stats["min_time"]["warm_start"]["converged"]
    assert planned.min_time_s == pytest.approx(reference.min_time_s, rel=1e-3)
    assert planned.cost == pytest.approx(reference.cost, rel=1e-3)
    assert warm_episode["end_reason"] == episode["end_reason"] == "success"
