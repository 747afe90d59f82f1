"""benchmarks.interrupts: one real command signalled in its process group, and the verdicts
its figures are judged by."""

from __future__ import annotations

import pytest

from benchmarks import interrupts

GOOD = {
    "running_at_signal": True,
    "exit_s": 0.4,
    "group_exit_s": 0.45,
    "status": 130,
    "traceback": False,
    "partial_files": [],
}


@pytest.mark.parametrize(
    "fault",
    [
        {"group_exit_s": 1.5},  # a child outlived the command by more than the target
        {"status": 1},
        {"status": -2},
        {"traceback": True},
        {"partial_files": ["x.partial"]},
    ],
)
def test_each_fault_fails_its_command_and_only_its_own(fault):
    verdicts = interrupts._targets({"bad": [GOOD, {**GOOD, **fault}], "good": [GOOD]})
    assert not verdicts["commands"]["bad"]["met"] and verdicts["commands"]["good"]["met"]


def test_a_run_that_ended_before_its_signal_is_not_judged():
    ended = {**GOOD, "running_at_signal": False, "exit_s": None, "group_exit_s": None}
    ended["status"] = 0
    verdict = interrupts._targets({"quick": [ended]})["commands"]["quick"]
    assert verdict["met"] and verdict["signalled"] == 0


def test_evaluate_ctrl_c_in_its_process_group_ends_with_130_and_a_marked_summary(tmp_path):
    out = tmp_path / "out"
    argv = ["evaluate", "--policy", "reference", "--episodes", "20", "--out", str(out)]
    # Signalled once an episode has arrived (its progress bar's "1/20"): its pool's workers
    # are running episodes, long past any import.
    run = interrupts._run(argv, 0.0, out, after=" 1/20 ")
    assert run["running_at_signal"] and not run["killed"]
    assert run["status"] == 130 and not run["traceback"] and not run["partial_files"]
    assert run["exit_s"] <= run["group_exit_s"] < 5.0  # 1 s: the benchmark's, machine quiet
