"""A benchmark's results file: what it measured, and how, for the docs to render from.

`publish(name, results, doc)` prints the results as JSON on stdout. With ``doc`` it also
writes ``docs/results/NAME.json`` whole: the record of `record` (the command, the package
version, the git commit, the date, the machine) around the results, and then renders the
docs from the results files again (``python -m benchmarks.regenerate``, in a second
process). `reference_loop_s` is the machine's speed in one number, for timings to be given
as ratios measured in the same run.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from importlib.metadata import version
from pathlib import Path
from typing import Any

from ff_gym.files import strict_json, write_json

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
LOOP_ITERATIONS = 10_000_000


def add_doc_option(parser: argparse.ArgumentParser) -> None:
    """``--doc``: also write the results file the docs render from."""
    parser.add_argument(
        "--doc",
        action="store_true",
        help="also write docs/results/NAME.json and render the docs from it",
    )


def reference_loop_s(repeats: int = 3) -> float:
    """Wall time (s) of an empty 10-million-iteration Python ``for`` loop, best of
    `repeats`: the yardstick that a benchmark's timings are divided by."""
    best = float("inf")
    for _ in range(repeats):
        started = time.perf_counter()
        for _ in range(LOOP_ITERATIONS):
            pass
        best = min(best, time.perf_counter() - started)
    return best


def _git(*arguments: str) -> str:
    try:
        done = subprocess.run(
            ["git", "-C", str(ROOT), *arguments], capture_output=True, text=True, check=True
        )
    except (OSError, subprocess.CalledProcessError):
        return ""
    return done.stdout.strip()


def cpu_model() -> str:
    """The CPU's model name (from /proc/cpuinfo where there is one)."""
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


# The code a benchmark runs is the code of when it started: read the commit then, and
# whether a tracked file other than the docs differed from it.
STARTED_AT = {
    "commit": _git("rev-parse", "HEAD") or "unknown",
    "modified": bool(
        _git("status", "--porcelain", "--untracked-files=no", "--", ".", ":!docs", ":!*.md")
    ),
}


def record(name: str, results: dict[str, Any], argv: list[str] | None = None) -> dict[str, Any]:
    """The results file's content: `results` with how and where they were measured (the
    commit, and whether tracked code differed from it, as the benchmark started)."""
    arguments = sys.argv[1:] if argv is None else argv
    return {
        "benchmark": name,
        "command": shlex.join(["python", "-m", f"benchmarks.{name}", *arguments]),
        "version": version("ff-gym"),
        **STARTED_AT,
        "date": datetime.date.today().isoformat(),
        "cpu_count": os.cpu_count(),
        "cpu": cpu_model(),
        "results": strict_json(results),
    }


def publish(name: str, results: dict[str, Any], doc: bool) -> None:
    """Print `results` as JSON; with `doc` write ``docs/results/NAME.json`` and render the
    docs from the results files."""
    print(json.dumps(strict_json(results), indent=2))
    if not doc:
        return
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = write_json(RESULTS / f"{name}.json", record(name, results))
    print(f"wrote {path.relative_to(ROOT)}", file=sys.stderr)
    rendered = subprocess.run([sys.executable, "-m", "benchmarks.regenerate"], cwd=ROOT)
    if rendered.returncode:
        sys.exit(f"{path.name} is written, but the docs did not render (the line above)")
