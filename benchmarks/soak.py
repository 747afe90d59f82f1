"""A soak of the secured link: the emulator and a deploy loop for as long as a lab session.

A secured rehearsal (`hardware.rehearsal`: fresh TEST identities, made from
``--config``, default the lab's link TOML) runs for ``--minutes``: the emulator in a second
process as the router, its pose and drivers on the mocap's and the platform's identities;
in this process the hardware env as the controller, the MCAP log on, flying the paper's
stack (``reference``) episode after episode between the two goals of `GOALS` (each episode
from where the last one ended). Every ``--sample-s`` s of wall time it records both
processes' resident memory (``VmRSS``), the MCAP file's size, the pose's clock offset
(`hardware.link.clock.StampClock`) and the samples the link and the plant dropped; every
step, the loop's jitter (wake minus deadline). At the end the emulator's valve driver
reports the valve commands and heartbeats it received, against those the env sent.

Prints one JSON object: ``samples`` (the series over time); ``memory`` (each process's
resident memory at the first sample after the first episode, when the planner and the
policy are built, at the end and at most; the growth, end over first; the slope over the
second half of the run, bytes per hour); ``jitter_ms`` (p50 and p99 to a 10 us bin, and
the max, over every step; ``window_p99_ms`` per sample interval); ``mcap`` (bytes per
second over the run, the final size, the messages read back from the closed log: a
truncated log fails); ``clock_offset`` (its range and drift); ``commands`` and
``heartbeats`` (sent, received, lost = sent - received; the driver's drops); ``episodes``
(by end reason, the safety stops' reasons) and ``targets`` (memory growth <= 5%, p99
jitter <= 5 ms, zero lost commands: met or not). With ``--doc`` also
``docs/results/soak.json`` (rendered into hardware/README.md) and the figure
``docs/soak.png``; the JSON and the figure also go to ``--out``::

    python -m benchmarks.soak --minutes 30 --doc
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from baselines.evaluation.episode import run_episode
from baselines.policies import load_policy
from benchmarks.publish import ROOT, add_doc_option, publish
from benchmarks.regenerate import source
from ff_gym.arguments import out_dir
from ff_gym.files import strict_json, write_json
from hardware.emulator import emulator_process, free_port
from hardware.env import HardwareFloatingPlatformEnv
from hardware.rehearsal import rehearsal_identities

GOALS = ((0.4, 0.3, 0.0), (-0.4, -0.3, 1.5))  # the episodes fly between these (m, m, rad)
START = (0.0, 0.0, 0.0)  # where the emulator places the platform
TARGETS = {"memory_growth_max": 0.05, "jitter_p99_ms_max": 5.0, "lost_commands_max": 0}
# The jitter is counted in bins of 10 us up to 1 s (the last bin holds anything later), so
# that recording it does not grow this process's memory over the run.
JITTER_BIN_S, JITTER_BINS = 1e-5, 100_000


def resident_bytes(pid: int | str = "self") -> int:
    """The resident memory of process `pid` (``VmRSS``), bytes."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise RuntimeError(f"/proc/{pid}/status has no VmRSS line")


class JitterHistogram:
    """Counts of the loop's jitter (s) in `JITTER_BINS` bins of `JITTER_BIN_S`, and the
    largest value exactly; fixed memory."""

    def __init__(self) -> None:
        self.counts = np.zeros(JITTER_BINS, dtype=np.int64)
        self.max_s = -np.inf

    def add(self, jitter_s: float) -> None:
        self.counts[min(max(int(jitter_s / JITTER_BIN_S), 0), JITTER_BINS - 1)] += 1
        self.max_s = max(self.max_s, jitter_s)

    @property
    def total(self) -> int:
        return int(self.counts.sum())

    def percentile_s(self, q: float) -> float:
        """The upper edge of the bin that holds the q-th percentile (s): at most one bin
        above the exact value."""
        rank = np.searchsorted(np.cumsum(self.counts), q / 100 * self.total)
        return float((rank + 1) * JITTER_BIN_S)


class Recorder:
    """Called after every step (`run_episode`'s ``on_step``): counts each step's jitter
    (overall and since the last sample) and, every `every_s` s of wall time, takes a sample
    of the run (see the module docstring)."""

    def __init__(self, emulator_pid: int, log_path: Path, every_s: float):
        self.emulator_pid = emulator_pid
        self.log_path = log_path
        self.every_s = every_s
        self.started = time.monotonic()
        self.jitter = JitterHistogram()
        self._window = JitterHistogram()
        self.samples: list[dict[str, Any]] = []
        self._next = self.started + every_s
        self.last_info: dict[str, Any] = {}

    def __call__(self, info: dict[str, Any]) -> None:
        for histogram in (self.jitter, self._window):
            histogram.add(info["loop"]["jitter_s"])
        self.last_info = info
        if time.monotonic() >= self._next:
            self._next += self.every_s
            self.sample(info)

    def sample(self, info: dict[str, Any]) -> None:
        window, self._window = self._window, JitterHistogram()
        pose = info["link"]["pose"]
        self.samples.append(
            {
                "t_s": time.monotonic() - self.started,
                "controller_rss_bytes": resident_bytes(),
                "emulator_rss_bytes": resident_bytes(self.emulator_pid),
                "mcap_bytes": self.log_path.stat().st_size,
                "clock_offset_s": pose["clock_offset_s"],
                "pose_dropped": sum(v for k, v in pose.items() if k.startswith("dropped")),
                "window_p99_ms": window.percentile_s(99) * 1e3 if window.total else None,
            }
        )


def soak(minutes: float, out: Path, link_file: Path | None, sample_s: float) -> dict[str, Any]:
    """Run the soak (see the module docstring); its results."""
    out.mkdir(parents=True, exist_ok=True)
    log_path = out / "soak.mcap"
    log_path.unlink(missing_ok=True)
    episodes: list[dict[str, Any]] = []
    port = free_port()
    with (
        rehearsal_identities(link_file=link_file) as identities,
        emulator_process(
            port, START, config=identities.router, roles=identities.emulator_roles()
        ) as emulator,
    ):
        env = HardwareFloatingPlatformEnv(
            link_config=identities.controller, connect_port=port, log_path=log_path
        )
        try:
            policy = load_policy("reference", env)
            recorder = Recorder(emulator.pid, log_path, sample_s)
            first_episode_end = None
            end = recorder.started + minutes * 60.0
            while time.monotonic() < end:
                goal = GOALS[len(episodes) % len(GOALS)]
                log = run_episode(
                    env,
                    policy,
                    options={"goal_state": goal},
                    on_step=recorder,
                    should_stop=lambda: time.monotonic() >= end,
                )
                episodes.append(
                    {
                        "end_reason": log.summary()["end_reason"],
                        "safety_stop": recorder.last_info.get("safety_stop"),
                        "goal": goal,
                    }
                )
                if first_episode_end is None:
                    recorder.sample(recorder.last_info)
                    first_episode_end = len(recorder.samples) - 1
            recorder.sample(recorder.last_info)
        finally:
            env.close()
        sent = env.plant.sent  # the close's stop too
        time.sleep(0.5)  # the last commands reach the driver
        emulator.terminate()
        remaining, _ = emulator.communicate(timeout=10)
    driver = json.loads(remaining.strip().splitlines()[-1])["driver"]
    return _results(
        recorder, first_episode_end or 0, episodes, log_path, driver, sent, minutes, sample_s
    )


def _results(
    recorder: Recorder,
    warm: int,
    episodes: list[dict[str, Any]],
    log_path: Path,
    driver: dict[str, int],
    sent: dict[str, int],
    minutes: float,
    sample_s: float,
) -> dict[str, Any]:
    samples = recorder.samples
    times = np.array([row["t_s"] for row in samples])
    memory = {}
    for process in ("controller", "emulator"):
        series = [row[f"{process}_rss_bytes"] for row in samples]
        half = len(series) // 2
        memory[process] = {
            "first_bytes": series[warm],
            "end_bytes": series[-1],
            "max_bytes": max(series[warm:]),
            "growth": series[-1] / series[warm] - 1,
            "second_half_bytes_per_h": _slope(times[half:], series[half:]) * 3600,
        }
    sizes = np.array([row["mcap_bytes"] for row in samples])
    offsets = np.array([row["clock_offset_s"] for row in samples], dtype=float)
    jitter = recorder.jitter
    lost = sent["valve_command"] - driver["commands"]
    results: dict[str, Any] = {
        "minutes": minutes,
        "sample_s": sample_s,
        "steps": jitter.total,
        "episodes": dict(Counter(e["end_reason"] for e in episodes)),
        "safety_stops": [e["safety_stop"] for e in episodes if e["safety_stop"]],
        "memory": memory,
        "jitter_ms": {
            "p50": jitter.percentile_s(50) * 1e3,
            "p99": jitter.percentile_s(99) * 1e3,
            "max": jitter.max_s * 1e3,
            "bin": JITTER_BIN_S * 1e3,
        },
        "mcap": {
            "bytes_per_s": _slope(times, sizes),
            "final_bytes": log_path.stat().st_size,
            "messages": _messages_in(log_path),
        },
        "clock_offset": {
            "min_s": float(np.nanmin(offsets)),
            "max_s": float(np.nanmax(offsets)),
            "drift_s_per_h": _slope(times, offsets) * 3600,
        },
        "commands": {
            "sent": sent["valve_command"],
            "received": driver["commands"],
            "lost": lost,
            "dropped_late": driver["dropped_late"],
            "dropped_old_stamp": driver["dropped_old_stamp"],
        },
        "heartbeats": {
            "sent": sent["heartbeat"],
            "received": driver["heartbeats"],
            "lost": sent["heartbeat"] - driver["heartbeats"],
        },
        "deadman_trips": driver["deadman_trips"],
        "pose_dropped": samples[-1]["pose_dropped"],
        "samples": samples,
    }
    growth = max(each["growth"] for each in memory.values())
    results["targets"] = {
        "memory_growth": growth <= TARGETS["memory_growth_max"],
        "jitter_p99": results["jitter_ms"]["p99"] <= TARGETS["jitter_p99_ms_max"],
        "lost_commands": lost <= TARGETS["lost_commands_max"],
        "limits": TARGETS,
    }
    return results


def _slope(times: np.ndarray, values: Any) -> float:
    """The least-squares slope of `values` over `times` (per second; NaN from one point)."""
    if len(times) < 2:
        return math.nan
    return float(np.polyfit(times, np.asarray(values, dtype=float), 1)[0])


def _messages_in(path: Path) -> int:
    """How many messages the MCAP log holds, read back to its end (a truncated log fails)."""
    from mcap.reader import make_reader

    with path.open("rb") as stream:
        return sum(1 for _ in make_reader(stream).iter_messages())


def summary(record: dict[str, Any]) -> str:
    """hardware/README.md's soak: what held over the run, against the targets."""
    results = record["results"]
    mib = 2**20
    memory = results["memory"]
    jitter, mcap, offset = results["jitter_ms"], results["mcap"], results["clock_offset"]
    commands, beats = results["commands"], results["heartbeats"]
    limits = results["targets"]["limits"]
    met = {True: "met", False: "not met"}
    episodes = ", ".join(f"{count} {reason}" for reason, count in results["episodes"].items())
    stops = "; ".join(sorted(set(results["safety_stops"]))) or "none"
    rows = [
        *(
            [
                f"resident memory, {process}",
                f"{each['first_bytes'] / mib:.1f} MiB after the first episode, "
                f"{each['end_bytes'] / mib:.1f} MiB at the end (at most "
                f"{each['max_bytes'] / mib:.1f}): {each['growth']:+.1%}; second half "
                f"{each['second_half_bytes_per_h'] / mib:+.1f} MiB/h",
                f"growth <= {limits['memory_growth_max']:.0%}: "
                f"{met[each['growth'] <= limits['memory_growth_max']]}",
            ]
            for process, each in memory.items()
        ),
        [
            "loop jitter (wake minus deadline)",
            f"p50 {jitter['p50']:.2f} ms, p99 {jitter['p99']:.2f} ms, max {jitter['max']:.2f} ms "
            f"over {results['steps']:,} steps",
            f"p99 <= {limits['jitter_p99_ms_max']:g} ms: {met[results['targets']['jitter_p99']]}",
        ],
        [
            "valve commands",
            f"{commands['sent']:,} sent, {commands['received']:,} received, {commands['lost']} "
            f"lost; {commands['dropped_late']} dropped late, "
            f"{commands['dropped_old_stamp']} as old",
            f"{limits['lost_commands_max']} lost: {met[results['targets']['lost_commands']]}",
        ],
        [
            "heartbeats",
            f"{beats['sent']:,} sent, {beats['received']:,} received, {beats['lost']} lost",
            "",
        ],
        [
            "MCAP log",
            f"{mcap['bytes_per_s'] * 3600 / mib:.0f} MiB/h; {mcap['final_bytes'] / mib:.1f} MiB, "
            f"{mcap['messages']:,} messages read back whole",
            "",
        ],
        [
            "pose clock offset",
            f"{offset['min_s'] * 1e3:.2f} to {offset['max_s'] * 1e3:.2f} ms, drift "
            f"{offset['drift_s_per_h'] * 1e3:+.2f} ms/h",
            "",
        ],
        ["episodes", f"{episodes}; safety stops: {stops}", ""],
    ]
    lines = [
        f"{results['minutes']:g} minutes, measured by {source(record)}:",
        "",
        "| what | over the run | target |",
        "|---|---|---|",
        *(f"| {' | '.join(row)} |" for row in rows),
    ]
    return "\n".join(lines)


def figure(results: dict[str, Any], path: Path) -> None:
    """Memory, jitter, log size and clock offset over the run, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    samples = results["samples"]
    minutes = [row["t_s"] / 60 for row in samples]
    fig, axes = plt.subplots(4, 1, figsize=(7, 8), sharex=True)
    for process in ("controller", "emulator"):
        rss = [row[f"{process}_rss_bytes"] / 2**20 for row in samples]
        axes[0].plot(minutes, rss, label=process)
    axes[0].set_ylabel("resident MiB")
    axes[0].legend()
    axes[1].plot(minutes, [row["window_p99_ms"] for row in samples])
    axes[1].set_ylabel("jitter p99, ms")
    axes[2].plot(minutes, [row["mcap_bytes"] / 2**20 for row in samples])
    axes[2].set_ylabel("MCAP MiB")
    axes[3].plot(minutes, [row["clock_offset_s"] * 1e3 for row in samples])
    axes[3].set_ylabel("clock offset, ms")
    axes[3].set_xlabel("minutes")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0, help="how long (default 30)")
    parser.add_argument("--sample-s", type=float, default=10.0, help="seconds between samples")
    parser.add_argument(
        "--config", type=Path, default=None, help="the link TOML the identities are made from"
    )
    parser.add_argument("--out", type=out_dir, default=Path("out") / "soak", help="output folder")
    add_doc_option(parser)
    args = parser.parse_args()
    results = soak(args.minutes, args.out, args.config, args.sample_s)
    write_json(args.out / "soak.json", strict_json(results))
    figure(results, args.out / "soak.png")
    if args.doc:
        figure(results, ROOT / "docs" / "soak.png")
    publish("soak", results, args.doc)


if __name__ == "__main__":
    main()
