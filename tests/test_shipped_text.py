"""What ships names no machine and no workshop: every text file of the wheel (the package
data pyproject.toml lists, every module of ff_gym, baselines and hardware) and of the docs
(README.md, docs/, hardware/*.md, notebooks/, benchmarks/) holds no absolute path of a
machine and none of the words of the circumstances of its development.

Files are read as bytes and decoded as text, nothing imported, so this runs without any
optional extra. A file with a NUL byte or that is not UTF-8 is binary (the agents'
model.zip, vecnormalize.pkl and evaluations.npz, the docs' PNGs) and is not read.

Allowed, and why: a machine's path is ``/work/``, ``/root/``, ``/home/`` or ``/tmp/`` at a
path's start, so ``out/tmp/x`` and ``~/.ray`` are not one; paths that are the same on every
machine set up as documented are no pattern at all (``/opt/ros/jazzy``, where ROS 2
installs, in hardware/ros2/ff_gym_msgs/README.md; ``/etc/ff_gym/...``, where
hardware/SECURITY.md's example router config puts its certificates). ``DESIGN`` is matched
in capitals only (``design.md`` in any case): "design" is a word of the docs' prose.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("ff_gym", "baselines", "hardware")
# an absolute path into a machine's own folders: at a path's start, not inside another path
MACHINE_PATH = re.compile(r"(?<![\w.~/-])/(?:work|root|home|tmp)/")
WORKSHOP = [  # (what, pattern): each case-insensitive but DESIGN
    ("a session number", re.compile(r"\bsession \d", re.IGNORECASE)),
    ("an issue number", re.compile(r"\bissue[ #-]*\d", re.IGNORECASE)),
    ("a design document", re.compile(r"\bDESIGN\b|(?i:\bdesign\.md\b)")),
    ("the round before", re.compile(r"\bthe round before\b", re.IGNORECASE)),
    ("the agent shipped before", re.compile(r"\bthe agent shipped before\b", re.IGNORECASE)),
    ("the development machine", re.compile(r"\bthe development machine\b", re.IGNORECASE)),
    ("this N-core machine", re.compile(r"\bthis \d+-core machine\b", re.IGNORECASE)),
    ("a shared/ folder", re.compile(r"\bshared/", re.IGNORECASE)),
    ("the issue's", re.compile(r"\bthe issue's\b", re.IGNORECASE)),
]


def shipped_files() -> list[Path]:
    """Every file the package and the docs ship, text or not."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    data = project["tool"]["setuptools"]["package-data"]
    files = {
        path
        for package, patterns in data.items()
        for pattern in patterns
        for path in (ROOT / package).glob(pattern)
    }
    files |= {path for package in PACKAGES for path in (ROOT / package).rglob("*.py")}
    files |= {ROOT / "README.md", *(ROOT / "docs").rglob("*.md"), *(ROOT / "hardware").glob("*.md")}
    files |= set((ROOT / "docs" / "results").glob("*.json"))  # the records the docs render
    files |= {*(ROOT / "notebooks").rglob("*"), *(ROOT / "benchmarks").rglob("*")}
    return sorted(path for path in files if path.is_file() and "__pycache__" not in path.parts)


def text_of(path: Path) -> str | None:
    """The file as text, or None for a binary file."""
    data = path.read_bytes()
    if b"\0" in data:
        return None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


def hits(text: str) -> list[str]:
    """What in `text` names a machine or the workshop: ``line N: what: the line``."""
    found = []
    for number, line in enumerate(text.splitlines(), 1):
        if MACHINE_PATH.search(line):
            found.append(f"line {number}: a machine's absolute path: {line.strip()}")
        found += [
            f"line {number}: {what}: {line.strip()}"
            for what, pattern in WORKSHOP
            if pattern.search(line)
        ]
    return found


def test_the_scan_sees_the_package_data_the_modules_and_the_docs():
    """Checked so that a changed glob cannot empty the scan."""
    names = {path.relative_to(ROOT).as_posix() for path in shipped_files()}
    for expected in (
        "README.md",
        "docs/benchmarks.md",
        "hardware/README.md",
        "notebooks/walkthrough.ipynb",
        "benchmarks/rl_vs_reference.py",
        "ff_gym/platforms/reacsa.toml",
        "ff_gym/env.py",
        "baselines/learning/agents/ppo-goal/config.json",
        "baselines/learning/agents/ppo-goal/train_summary.json",
        "baselines/campaigns/example.toml",
        "hardware/config/orbit_lab.toml",
        "hardware/foxglove/ff_gym_layout.json",
    ):
        assert expected in names, expected
    binary = [path.name for path in shipped_files() if text_of(path) is None]
    assert "model.zip" in binary and "env.py" not in binary


@pytest.mark.parametrize(
    ("text", "found"),
    [
        ('"init_from": "/work/runs/stage1"', True),
        ("files under `/tmp/ray`", True),
        ("cd /home/user/ff-gym", True),
        ("(see session 12)", True),
        ("as Issue #28 asks", True),
        ("a DESIGN document", True),
        ("notes in design.md", True),
        ("26 s on this 2-core machine", True),
        ("see ../shared/notes.md", True),
        ("the issue's targets", True),
        ("source /opt/ros/jazzy/setup.bash", False),
        ('root_ca_certificate: "/etc/ff_gym/ca.pem"', False),
        ("written to out/tmp/run", False),
        ("the design of the MPC", False),
        ("a zenoh session of the link", False),
        ("26 s on a 2-core machine", False),
    ],
)
def test_the_patterns_catch_a_machine_or_the_workshop_and_nothing_else(text, found):
    assert bool(hits(text)) is found, hits(text)


def test_no_shipped_text_names_a_machine_or_the_workshop():
    problems = [
        f"{path.relative_to(ROOT)}: {hit}"
        for path in shipped_files()
        if (text := text_of(path)) is not None
        for hit in hits(text)
    ]
    assert not problems, "\n".join(problems)
