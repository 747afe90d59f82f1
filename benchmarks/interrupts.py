"""Ctrl-C at random points of every ``ff-gym`` command: how long each takes to end, and what
it leaves behind.

Each command of `COMMANDS` runs in its own process group (as a terminal runs it), writing
into a fresh folder; after a delay drawn from ``--seed`` (uniform in `DELAY_S`: while it
starts, plans, simulates, trains or flies) the whole group gets SIGINT, as a terminal's
Ctrl-C sends it. Per command and trial: the delay, whether it was still running, the
seconds from the signal to the process's end (``exit_s``; killed at `KILL_AFTER_S`), its
exit status, its last line on stderr (its folder named OUT), whether a traceback was
printed, and what its folder holds: each ``*summary*.json``'s ``incomplete`` mark, and
files left with a partial name (``*.partial*``, ``*.tmp``). ``replay`` and ``identify``
read the log of a 300 s ``excite --target sim`` run first. ``targets``: every command
gone with all its processes within 1 s of the signal, exit status 130 (or 0: it had just
finished), no traceback, no partial file.

Prints one JSON object; with ``--doc`` also ``docs/results/interrupts.json`` (rendered into
docs/architecture.md's interrupt section)::

    python -m benchmarks.interrupts --trials 2 --doc
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.publish import ROOT, add_doc_option, publish
from benchmarks.regenerate import source
from hardware.emulator import free_port

DELAY_S = (2.0, 8.0)  # when the signal comes, s after the start
KILL_AFTER_S = 30.0  # a command still running this long after the signal is killed
EXIT_TARGET_S = 1.0
LOG = "{work}/log/excite.mcap"
CAMPAIGN = str(ROOT / "baselines" / "campaigns" / "example.toml")
# Each command's arguments; {out}: its fresh folder, {work}: the drill's folder, {port}: free.
COMMANDS: dict[str, list[str]] = {
    "demo": ["demo", "--out", "{out}"],
    "stabilize": ["stabilize", "--out", "{out}"],
    "montecarlo": ["montecarlo", "--episodes", "20", "--out", "{out}"],
    "line": ["line", "--out", "{out}"],
    "evaluate": ["evaluate", "--policy", "reference", "--episodes", "20", "--out", "{out}"],
    "compare": [
        "compare",
        "--policies",
        "reference",
        "ppo-goal",
        "--episodes",
        "10",
        "--out",
        "{out}",
    ],
    "train": ["train", "--timesteps", "100000", "--out", "{out}"],
    "retrain": ["retrain", "ppo-goal", "--out", "{out}"],
    "campaign": ["campaign", CAMPAIGN, "--workers", "1", "--out", "{out}"],
    "warm-starts": ["warm-starts", "--folder", "{out}"],
    "emulate": ["emulate", "--listen-port", "{port}"],
    "deploy": ["deploy", "--target", "emulator", "--out", "{out}"],
    "excite": ["excite", "--target", "sim", "--duration-s", "600", "--out", "{out}"],
    "replay": ["replay", LOG, "--out", "{out}"],
    "identify": ["identify", LOG, "--out", "{out}/identified.toml"],
}


def _run(argv: list[str], delay_s: float, out: Path, after: str | None = None) -> dict[str, Any]:
    """One trial: the command started, Ctrl-C'd after `delay_s`, its end observed. With
    `after`, the delay counts from when its stderr first holds `after` (e.g. a line it
    prints once it runs), or from its end if it ends before that."""
    out.mkdir(parents=True, exist_ok=True)  # empty: what the command writes is counted
    with tempfile.TemporaryFile("w+") as errors:
        process = subprocess.Popen(
            [sys.executable, "-m", "baselines.commands.cli", *argv],
            stdout=subprocess.DEVNULL,
            stderr=errors,
            text=True,
            start_new_session=True,
            cwd=out.parent,
        )
        if after is not None:
            _wait_for(process, errors.fileno(), after)
        time.sleep(delay_s)
        running = process.poll() is None
        signalled = time.monotonic()
        if running:
            os.killpg(process.pid, signal.SIGINT)
        try:
            process.wait(timeout=KILL_AFTER_S)
            killed = False
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
            killed = True
        exit_s = time.monotonic() - signalled
        group_exit_s = _group_gone(process.pid, signalled)
        errors.seek(0)
        stderr = errors.read()
    lines = [line for line in stderr.replace("\r", "\n").splitlines() if line.strip()]
    return {
        "delay_s": delay_s,
        "running_at_signal": running,
        "exit_s": exit_s if running else None,
        "group_exit_s": group_exit_s if running else None,
        "killed": killed,
        "status": process.returncode,
        "last_line": lines[-1].replace(str(out), "OUT")[:200] if lines else "",
        "traceback": "Traceback (most recent call last)" in stderr,
        **_left_behind(out),
    }


def _wait_for(process: subprocess.Popen, fd: int, text: str) -> None:
    """Until the file `fd` (the process's stderr, read from its start without moving the
    offset it shares with the process) holds `text`, or the process has ended."""
    while text.encode() not in os.pread(fd, os.fstat(fd).st_size, 0):
        if process.poll() is not None:
            return
        time.sleep(0.05)


def _group_gone(group: int, since: float) -> float:
    """Seconds from `since` until every process of process group `group` (the command's
    children too) has ended; SIGKILL to the group after `KILL_AFTER_S`. An ended process
    its parent left to init to collect (a zombie: it runs nothing) counts as ended."""
    while _running_members(group):
        if time.monotonic() - since > KILL_AFTER_S:
            os.killpg(group, signal.SIGKILL)
        time.sleep(0.01)
    return time.monotonic() - since


def _running_members(group: int) -> list[int]:
    """The processes of process group `group` that have not ended (from ``/proc``)."""
    members = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:  # ended as it was read
            continue
        state, _, group_id = stat[stat.rindex(")") + 2 :].split()[:3]
        if int(group_id) == group and state != "Z":
            members.append(int(entry.name))
    return members


def _left_behind(out: Path) -> dict[str, Any]:
    """Each summary's ``incomplete`` mark, and the partial files, in `out`."""
    files = [path for path in out.rglob("*") if path.is_file()] if out.exists() else []
    summaries = {}
    for path in files:
        if "summary" in path.name and path.suffix == ".json":
            try:
                summaries[str(path.relative_to(out))] = json.loads(path.read_text()).get(
                    "incomplete"
                )
            except (json.JSONDecodeError, AttributeError):
                summaries[str(path.relative_to(out))] = "unreadable"
    partial = [
        str(path.relative_to(out))
        for path in files
        if ".partial" in path.name or path.suffix == ".tmp"
    ]
    return {"files": len(files), "summaries": summaries, "partial_files": partial}


def drill(trials: int, seed: int, commands: list[str]) -> dict[str, Any]:
    """Every command of `commands`, `trials` times each, at seeded random delays."""
    rng = np.random.default_rng(seed)
    # A command inherits an ignored SIGINT (this drill started in the background): Python
    # then installs no Ctrl-C handler in it. The default here, so that each gets its own.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    results: dict[str, Any] = {"trials": trials, "seed": seed, "commands": {}}
    with tempfile.TemporaryDirectory(prefix="ff-gym-interrupts-") as folder:
        work = Path(folder)
        if {"replay", "identify"} & set(commands):
            excite = ["excite", "--target", "sim", "--duration-s", "300", "--out", f"{work}/log"]
            subprocess.run(
                [sys.executable, "-m", "baselines.commands.cli", *excite],
                check=True,
                capture_output=True,
                cwd=work,
            )
        for name in commands:
            runs = []
            for trial in range(trials):
                out = work / name / str(trial) / "out"
                fields = {"out": str(out), "work": str(work), "port": str(free_port())}
                argv = [part.format(**fields) for part in COMMANDS[name]]
                runs.append(_run(argv, float(rng.uniform(*DELAY_S)), out))
            results["commands"][name] = runs
    results["targets"] = _targets(results["commands"])
    return results


def _targets(commands: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """Per command, whether every trial signalled while running ended within
    `EXIT_TARGET_S` with status 130, no traceback and no partial file."""
    verdicts = {}
    for name, runs in commands.items():
        signalled = [run for run in runs if run["running_at_signal"]]
        verdicts[name] = {
            "signalled": len(signalled),
            "exit_s_max": max((run["group_exit_s"] for run in signalled), default=None),
            "met": all(
                run["group_exit_s"] <= EXIT_TARGET_S
                and run["status"] in (0, 130)  # 0: it had just finished its work
                and not run["traceback"]
                and not run["partial_files"]
                for run in signalled
            ),
        }
    return {"exit_target_s": EXIT_TARGET_S, "commands": verdicts}


def table(record: dict[str, Any]) -> str:
    """docs/architecture.md's interrupts: per command, how it ended after Ctrl-C."""
    results = record["results"]
    target = results["targets"]["exit_target_s"]
    rows = []
    for name, runs in results["commands"].items():
        verdict = results["targets"]["commands"][name]
        signalled = [run for run in runs if run["running_at_signal"]]
        exits = ", ".join(f"{run['group_exit_s']:.2f} s" for run in signalled) or "-"
        statuses = ", ".join(sorted({str(run["status"]) for run in signalled})) or "-"
        marks = sorted({str(mark) for run in signalled for mark in run["summaries"].values()})
        partial = sum(len(run["partial_files"]) for run in signalled)
        rows.append(
            f"| `{name}` | {len(signalled)} of {len(runs)} | {exits} | {statuses} | "
            f"{', '.join(marks) or 'none'} | {partial} | {'met' if verdict['met'] else 'not met'} |"
        )
    return "\n".join(
        [
            f"Ctrl-C (SIGINT to the command's process group) {results['trials']} times per "
            f"command at seeded random moments, measured by {source(record)}:",
            "",
            "| command | signalled while running | all its processes gone after the signal | "
            "exit status | summaries' `incomplete` | partial files | within "
            f"{target:g} s, 130 (0: done), no traceback |",
            "|---|---|---|---|---|---|---|",
            *rows,
        ]
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=2, help="signals per command")
    parser.add_argument("--seed", type=int, default=0, help="seed of the delays")
    parser.add_argument("--commands", nargs="+", choices=sorted(COMMANDS), default=list(COMMANDS))
    add_doc_option(parser)
    args = parser.parse_args()
    publish("interrupts", drill(args.trials, args.seed, args.commands), args.doc)


if __name__ == "__main__":
    main()
