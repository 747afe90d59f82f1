"""Navigation: the reference stack on sparse motion capture and outages, with and without an IMU.

On the same seeded Monte Carlo scenarios (the paper's random starts to the origin, the
env's seeded uneven floor, sensor noise on; reset seeds
`baselines.evaluation.montecarlo.montecarlo_seeds` of ``--seed``, by default the reserved
`SEED`, never used to choose a setting) each stack of `STACKS` (TVLQR, the paper's; the
LTV MPC with its disturbance feed-forward, from whichever filter the file gives it; the
shipped agent,
`AGENT_IMU` on the IMU's files and `AGENT_POSE` on the others, in every row but the held
ones, with no plan and so no tracking error) flies REACSA
variants whose ``[sensors.pose]`` table is written by `pose_table` (no latency, no
dropouts, no occlusion zone, so that a cell differs from another only in its schedule):

- **rate** cells: a pose at each of `RATES_HZ` (Hz), no outage;
- **outage** cells: poses at `OUTAGE_RATE_HZ` and no capture for each of `OUTAGES_S` (s)
  from `OUTAGE_START_S` (s since reset); also with the bound ``hold_position_std_m`` =
  `HOLD_STD_M` (m), under which the stack holds while its position std passes it.

Each with the IMU (``ff_gym/platforms/reacsa_imu.toml``'s tables, the env with
``observe_sensors=True``, the stack on `ff_gym.inertial_estimation.InertialEstimator`) and
without (``reacsa.toml``, the paper's filter). `variant` builds each platform, written into
``--out``/platforms. Per cell (`cell_summary`): success rate, the median time to success,
mean tracking error (against the plan at the env's time, so that in the held rows, whose
plan clock stops, it is not comparable with the others), final error, the estimate's
position error (mean over steps and the largest), the share of the episodes that reached
the outage's end whose position error there lies within 3 sigma of the filter's
covariance (Mahalanobis distance <= 3), the share of all episodes that did both that and
succeed, and the time held for uncertainty (s; the held rows only). In an outage cell an
episode that succeeds before the outage's end runs on past its success (a hold window,
the env's ``success_hold_s``) until that end, so every episode but a failed one is judged
there (its final error is then the one at the outage's end). A
figure (`outage_figure`) shows the first scenario's estimate error and 3-sigma bound
through a `FIGURE_OUTAGE_S` outage, with and without the IMU.

Prints the results as JSON; with ``--doc`` writes ``docs/results/navigation.json``,
which docs/navigation.md renders (`table`, `targets`, `limits`), and copies the figure to
docs/navigation/. The full setting::

    python -m benchmarks.navigation --episodes 20 --workers 2 --doc
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.pyplot import rc_context

from baselines.evaluation.episode import run_episode
from baselines.evaluation.montecarlo import GOAL_ID, make_env, montecarlo_seeds, outcome_summary
from baselines.evaluation.results import lookup, markdown_table, statistic
from baselines.figures import style
from baselines.planning.planner import PlanningError
from baselines.policies import load_policy
from baselines.policies.reference import PAPER_STACK, StackConfig
from benchmarks.publish import ROOT, add_doc_option, publish
from benchmarks.regenerate import source
from ff_gym.files import write_text_whole
from ff_gym.params import PLATFORMS_DIR, PlatformParams, load_platform, platform_toml

SEED = 20261226  # the reserved seed of the navigation scenarios
IMU_FILE = PLATFORMS_DIR / "reacsa_imu.toml"
POSE_ONLY_FILE = PLATFORMS_DIR / "reacsa.toml"
RATES_HZ = (100.0, 10.0, 1.0, 0.2)
OUTAGES_S = (0.0, 5.0, 20.0, 60.0)
OUTAGE_RATE_HZ = 100.0  # the pose rate of the outage cells
OUTAGE_START_S = 10.0  # every outage starts then (s since reset)
HOLD_STD_M = 0.05  # the hold_position_std_m of the held outage cells (m)
FIGURE_OUTAGE_S = 20.0
SIGMAS = 3.0
AGENT_IMU = "ppo-goal-imu"  # the shipped agent trained on reacsa_imu.toml (its filter)
AGENT_POSE = "ppo-goal"  # the shipped agent trained on motion capture alone
STACKS = {  # name: (the reference stack, or None for the agent; label)
    "tvlqr": (PAPER_STACK, "TVLQR + Sigma-Delta (paper)"),
    "mpc": (StackConfig("mpc"), "LTV MPC with its disturbance feed-forward"),
    "agent": (None, f"the agent ({AGENT_IMU} with the IMU, {AGENT_POSE} without)"),
}
TARGET_TRACKING_M = 0.02  # the 1 Hz target's mean tracking error (m)
TARGET_SHARE = 0.95  # the 20 s outage target's share of episodes
FIGURES = ROOT / "docs" / "navigation"
_WORKER: dict[tuple[str, str], Any] = {}  # each worker process's env and policy, of one cell


def pose_table(rate_hz: float, outage_s: float = 0.0, hold: bool = False) -> dict[str, Any]:
    """A ``[sensors.pose]`` table: poses at `rate_hz` (Hz), no capture for `outage_s` (s)
    from `OUTAGE_START_S` (none at 0), the bound `HOLD_STD_M` where `hold`."""
    table: dict[str, Any] = {"rate_hz": float(rate_hz)}
    if outage_s > 0:
        table["outages"] = [{"start_s": OUTAGE_START_S, "duration_s": float(outage_s)}]
    if hold:
        table["hold_position_std_m"] = HOLD_STD_M
    return table


def variant(imu: bool, pose: dict[str, Any]) -> PlatformParams:
    """``reacsa_imu.toml`` (`imu`) or ``reacsa.toml`` with the ``[sensors.pose]`` table
    `pose`, everything else as the shipped file."""
    return load_platform(IMU_FILE if imu else POSE_ONLY_FILE, {"sensors.pose": pose})


def cells(
    rates_hz: tuple[float, ...] = RATES_HZ, outages_s: tuple[float, ...] = OUTAGES_S
) -> list[dict[str, Any]]:
    """Every cell's setting (a stack aside): ``kind`` ("rate", "outage"), ``rate_hz``,
    ``outage_s``, ``imu``, ``hold`` (the held rows: outage cells only), ``name``."""
    settings = []
    for imu in (True, False):
        for rate in rates_hz:
            settings.append({"kind": "rate", "rate_hz": rate, "outage_s": 0.0, "imu": imu})
        for outage in outages_s:
            for hold in (False, True):
                settings.append(
                    {
                        "kind": "outage",
                        "rate_hz": OUTAGE_RATE_HZ,
                        "outage_s": outage,
                        "imu": imu,
                        "hold": hold,
                    }
                )
    for setting in settings:
        setting.setdefault("hold", False)
        setting["name"] = (
            f"{setting['kind']}_{setting['rate_hz']:g}Hz_{setting['outage_s']:g}s_"
            f"{'imu' if setting['imu'] else 'pose'}{'_hold' if setting['hold'] else ''}"
        )
    return settings


def write_variant(folder: Path, setting: dict[str, Any]) -> Path:
    """The platform of `setting` (`cells`) as a file in `folder` (its path)."""
    pose = pose_table(setting["rate_hz"], setting["outage_s"], setting["hold"])
    params = variant(setting["imu"], pose)
    base = IMU_FILE if setting["imu"] else POSE_ONLY_FILE
    header = f"{base.name} with the pose table {pose} (benchmarks.navigation)"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{setting['name'].replace('.', 'p')}.toml"
    write_text_whole(path, platform_toml(params, header))
    return path


def outage_end_s(setting: dict[str, Any]) -> float | None:
    """When the outage of `setting` ends (s since reset; at 0 s, its start); None for a
    rate cell."""
    return OUTAGE_START_S + setting["outage_s"] if setting["kind"] == "outage" else None


def episode(
    platform: str, imu: bool, stack: str, seed: int, end_s: float | None, drawn: bool = False
) -> dict[str, Any]:
    """One seeded episode of `stack` on the platform file `platform` (`imu`: the env
    observes its sensors): `run_episode`'s record, the estimate's position error (mean
    and max, m), at `end_s` (s, None: not judged) the error's Mahalanobis distance in the
    covariance's x, y block (None if the episode ended before), the time held (s); when
    `drawn`, its series (``series``: time s, error m, 3-sigma of the worst direction m).
    With `end_s` an episode that succeeds before it runs on (a hold window) until then, so
    that every episode but a failed one is judged at `end_s`."""
    key = (platform, stack)
    if key not in _WORKER:
        for previous, _ in _WORKER.values():  # one env at a time: the cells run in turn
            previous.close()
        _WORKER.clear()
        env = make_env(GOAL_ID, "random", platform, observe_sensors=imu)
        config = STACKS[stack][0]
        agent = AGENT_IMU if imu else AGENT_POSE
        _WORKER[key] = (
            env,
            load_policy(agent, env) if config is None else load_policy("reference", env, config),
        )
    env, policy = _WORKER[key]
    covariances: list[np.ndarray] = []
    entered = [False]
    row = None if end_s is None else round(end_s / env.unwrapped.dt)

    def on_step(info: dict[str, Any]) -> None:
        covariances.append(policy.estimator.covariance[:2, :2].copy())
        entered[0] = info["success_time_s"] is not None

    def judged() -> bool:  # succeeded, and the episode's log reaches `row`
        return row is not None and entered[0] and len(covariances) > row + 1

    try:
        log = run_episode(
            env,
            policy,
            seed=seed,
            options=None if end_s is None else {"success_hold_s": end_s},
            on_step=on_step,
            should_stop=judged,
        )
    except PlanningError as error:  # a recorded failure, as in the Monte Carlo engine
        unplanned = dict.fromkeys(("estimate_error_m_mean", "estimate_error_m_max", "held_s"))
        return {
            "seed": seed,
            "success": False,
            "planning_error": f"{type(error).__name__}: {error}",
            "outage_end_mahalanobis": None,
            **unplanned,
        }
    covariances.append(covariances[-1] if covariances else np.full((2, 2), np.nan))
    error = log.estimates[:, :2] - log.states[:, :2]
    distance = np.hypot(error[:, 0], error[:, 1])
    mahalanobis = None
    if row is not None and row < len(distance):
        mahalanobis = float(math.sqrt(error[row] @ np.linalg.solve(covariances[row], error[row])))
    record = {"seed": seed, **log.summary()}
    record["estimate_error_m_mean"] = float(np.mean(distance))
    record["estimate_error_m_max"] = float(np.max(distance))
    record["outage_end_mahalanobis"] = mahalanobis
    bounded = getattr(policy, "hold_position_std_m", None) is not None  # an agent never holds
    record["held_s"] = policy.hold_steps * env.unwrapped.dt if bounded else None
    if drawn:
        worst = [np.max(np.linalg.eigvalsh(c)) for c in covariances]
        record["series"] = {
            "time_s": log.times_s.tolist(),
            "error_m": distance.tolist(),
            "three_sigma_m": (SIGMAS * np.sqrt(worst)).tolist(),
        }
    return record


def _present(records: list[dict[str, Any]], key: str) -> list[float]:
    """The records' values at `key`, where not None."""
    return [r[key] for r in records if r[key] is not None]


def cell_summary(records: list[dict[str, Any]]) -> dict[str, Any]:
    """One cell's figures over its episodes' `records` (see the module docstring)."""
    judged = [
        r["outage_end_mahalanobis"] for r in records if r["outage_end_mahalanobis"] is not None
    ]
    within = [
        r
        for r in records
        if r["outage_end_mahalanobis"] is not None and r["outage_end_mahalanobis"] <= SIGMAS
    ]
    outcome = outcome_summary(records)
    tracking = [r["errors"]["tracking_error_m"] for r in records if "errors" in r]
    held = _present(records, "held_s")
    return {
        "episodes": outcome["episodes"],
        "success_rate": outcome["success_rate"],
        "time_to_success_s_median": outcome["time_to_success_s"]["median"],
        "tracking_error_m_mean": statistic(tracking, np.mean),
        "final_position_error_m_mean": outcome["final_position_error_m_mean"],
        "estimate_error_m_mean": statistic(_present(records, "estimate_error_m_mean"), np.mean),
        "estimate_error_m_max": statistic(_present(records, "estimate_error_m_max"), max),
        "reached_outage_end": len(judged),
        "within_3_sigma_share": len(within) / len(judged) if judged else None,
        "success_within_3_sigma_share": (
            sum(r["success"] for r in within) / len(records) if judged else None
        ),
        "held_s_mean": statistic(held, np.mean) if held else None,
        "held_s_max": statistic(held, max) if held else None,
    }


def run(
    episodes: int,
    seed: int,
    workers: int,
    out: Path,
    settings: list[dict[str, Any]],
    stacks: tuple[str, ...] = tuple(STACKS),
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Every cell of `settings` x `stacks` (its setting, ``stack`` and `cell_summary`,
    its episodes under ``runs``), and the first scenario's series of TVLQR (else the first
    stack) through the `FIGURE_OUTAGE_S` outage, by ``imu``/``pose`` (where it ran)."""
    seeds = montecarlo_seeds(episodes, seed)
    rows, series = [], {}
    drawn_stack = "tvlqr" if "tvlqr" in stacks else stacks[0]
    with ProcessPoolExecutor(workers) as pool:
        for setting in settings:
            platform = str(write_variant(out / "platforms", setting))
            end_s = outage_end_s(setting)
            for stack in stacks:
                if setting["hold"] and STACKS[stack][0] is None:
                    continue  # the held rows are the stack's uncertainty bound; an agent has none
                started = time.perf_counter()
                figure = (
                    setting["kind"] == "outage"
                    and setting["outage_s"] == FIGURE_OUTAGE_S
                    and not setting["hold"]
                    and stack == drawn_stack
                )
                count = len(seeds)
                done = list(
                    pool.map(
                        episode,
                        [platform] * count,
                        [setting["imu"]] * count,
                        [stack] * count,
                        seeds,
                        [end_s] * count,
                        [figure and index == 0 for index in range(count)],
                    )
                )
                if figure:
                    series["imu" if setting["imu"] else "pose"] = done[0].pop("series")
                summary = cell_summary(done)
                wall_s = time.perf_counter() - started
                print(
                    f"{setting['name']} {stack}: success {summary['success_rate']:.0%}, "
                    f"{wall_s:.0f} s",
                    file=sys.stderr,
                    flush=True,
                )
                rows.append({**setting, "stack": stack, **summary, "wall_s": wall_s, "runs": done})
    return rows, series


@rc_context(style.PAPER_STYLE)
def outage_figure(series: dict[str, Any], stem: Path) -> list[Path]:
    """``stem``.png/.pdf: the estimate's position error and its 3-sigma bound over time,
    with the IMU and without (`series` from `run`), the outage shaded."""
    figure = style.new_figure("navigation_outage")
    ax = figure.subplots()
    labels = {"imu": "with the IMU", "pose": "motion capture only"}
    colors = dict(zip(labels, style.distinct_colors(len(labels))))
    end_s = 0.0
    for name, drawn in series.items():
        ax.plot(
            drawn["time_s"], drawn["error_m"], color=colors[name], label=f"error, {labels[name]}"
        )
        ax.plot(
            drawn["time_s"],
            drawn["three_sigma_m"],
            color=colors[name],
            linestyle="--",
            label=f"3 sigma, {labels[name]}",
        )
        end_s = max(end_s, drawn["time_s"][-1])
    ax.axvspan(OUTAGE_START_S, OUTAGE_START_S + FIGURE_OUTAGE_S, color="0.85", label="outage")
    ax.set_yscale("log")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("position estimate error (m)")
    style.time_axis(ax, 0.0, end_s)
    style.legend(ax, on=figure, loc="outside lower center", ncols=2)
    return style.save_figure(figure, stem)


def measure(
    episodes: int,
    seed: int,
    workers: int,
    out: Path,
    settings: list[dict[str, Any]],
    stacks: tuple[str, ...] = tuple(STACKS),
) -> tuple[dict[str, Any], list[Path]]:
    """The results of `run` (JSON-ready but for NaN) and the figure's files in `out` (none
    where no `FIGURE_OUTAGE_S` outage cell ran)."""
    started = time.perf_counter()
    rows, series = run(episodes, seed, workers, out, settings, stacks)
    figures = outage_figure(series, out / "navigation_outage") if series else []
    results = {
        "episodes": episodes,
        "seed": seed,
        "workers": workers,
        "wall_s": time.perf_counter() - started,
        "stacks": {name: STACKS[name][1] for name in stacks},
        "outage_start_s": OUTAGE_START_S,
        "outage_rate_hz": OUTAGE_RATE_HZ,
        "hold_position_std_m": HOLD_STD_M,
        "rows": rows,
    }
    return results, figures


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.navigation", description=__doc__)
    parser.add_argument("--episodes", type=int, default=2, help="per cell (default 2: a smoke run)")
    parser.add_argument("--seed", type=int, default=SEED)
    parser.add_argument("--workers", type=int, default=1, help="processes sharing the episodes")
    parser.add_argument("--stacks", nargs="+", choices=tuple(STACKS), default=list(STACKS))
    parser.add_argument("--rates", type=float, nargs="*", default=list(RATES_HZ), help="Hz")
    parser.add_argument("--outages", type=float, nargs="*", default=list(OUTAGES_S), help="s")
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "navigation")
    add_doc_option(parser)
    args = parser.parse_args()
    settings = cells(tuple(args.rates), tuple(args.outages))
    results, figures = measure(
        args.episodes, args.seed, args.workers, args.out, settings, tuple(args.stacks)
    )
    if args.doc:
        FIGURES.mkdir(parents=True, exist_ok=True)
        for path in figures:
            if path.suffix == ".png":
                shutil.copyfile(path, FIGURES / path.name)
    publish("navigation", results, args.doc)


COLUMNS = (
    ("success_rate", "success"),
    ("time_to_success_s_median", "time to success, median (s)"),
    ("tracking_error_m_mean", "tracking, mean (m)"),
    ("final_position_error_m_mean", "final error, mean (m)"),
    ("estimate_error_m_mean", "estimate error, mean (m)"),
    ("estimate_error_m_max", "estimate error, max (m)"),
    ("within_3_sigma_share", "within 3 sigma at the outage's end"),
    ("held_s_mean", "held, mean (s)"),
    ("held_s_max", "held, max (s)"),
)


def _schedule(row: dict[str, Any]) -> str:
    """A row's pose schedule in words."""
    if row["kind"] == "rate":
        return f"{row['rate_hz']:g} Hz"
    return f"{row['outage_s']:g} s outage at {row['rate_hz']:g} Hz"


def table(record: dict[str, Any]) -> str:
    """docs/navigation.md's table: a line per cell (stack, schedule, IMU, hold)."""
    results = record["results"]
    lines = [
        f"{results['episodes']} episodes a cell (seed {results['seed']}), outages from "
        f"{results['outage_start_s']:g} s, the held rows' bound "
        f"{results['hold_position_std_m']:g} m; the run took {results['wall_s'] / 60:.0f} min "
        f"on {results['workers']} worker(s); from {source(record)}.",
        "",
    ]
    body = [
        [
            results["stacks"][row["stack"]],
            _schedule(row),
            "yes" if row["imu"] else "no",
            "yes" if row["hold"] else "no",
            *(lookup(row, key) for key, _ in COLUMNS),
        ]
        for row in results["rows"]
    ]
    lines += markdown_table(["stack", "poses", "IMU", "hold", *(n for _, n in COLUMNS)], body)
    return "\n".join(lines)


def _find(rows: list[dict[str, Any]], **setting: Any) -> list[dict[str, Any]]:
    """The rows whose entries equal `setting`'s."""
    return [row for row in rows if all(row[k] == v for k, v in setting.items())]


def _verdict(value: Any, spec: str, met: bool, unit: str = "") -> str:
    """A target cell: the value and whether it meets the target ("-" where missing)."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{format(value, spec)}{unit} ({'met' if met else 'not met'})"


def targets(record: dict[str, Any]) -> str:
    """docs/navigation.md's targets beside the measured figures, per stack (with the IMU;
    the outage's without and with the hold)."""
    results = record["results"]
    rows = results["rows"]
    body = []
    for stack, label in results["stacks"].items():
        for row in _find(rows, stack=stack, kind="rate", rate_hz=1.0, imu=True):
            success, tracking = row["success_rate"], row["tracking_error_m_mean"]
            body.append([label, "1 Hz poses: success 100%", _verdict(success, ".0%", success == 1)])
            body.append(
                [
                    label,
                    f"1 Hz poses: mean tracking error <= {TARGET_TRACKING_M:g} m",
                    _verdict(
                        tracking,
                        ".4f",
                        tracking is not None and tracking <= TARGET_TRACKING_M,
                        " m",
                    ),
                ]
            )
        for row in _find(rows, stack=stack, kind="outage", outage_s=20.0, imu=True):
            share = row["success_within_3_sigma_share"]
            held = "with" if row["hold"] else "without"
            body.append(
                [
                    label,
                    f"20 s outage, {held} the hold: success and within 3 sigma at its end "
                    f"in >= {TARGET_SHARE:.0%}",
                    _verdict(share, ".0%", share is not None and share >= TARGET_SHARE),
                ]
            )
    return "\n".join(markdown_table(["stack", "target (with the IMU)", "measured"], body, str))


def limits(record: dict[str, Any]) -> str:
    """docs/navigation.md's limits: per stack and sensor set, along the pose rates and the
    outages (without the hold, and with it), the last setting at which the cell was
    `enough` and the first at which it was not (as far as the run went)."""
    results = record["results"]
    rows = results["rows"]
    lines = []
    for stack, label in results["stacks"].items():
        for imu in (True, False):
            sensors = "with the IMU" if imu else "motion capture only"
            rates = sorted(
                _find(rows, stack=stack, kind="rate", imu=imu), key=lambda r: -r["rate_hz"]
            )
            parts = [_edge(rates, lambda r: f"{r['rate_hz']:g} Hz", "pose rate")]
            for hold in (False, True):
                outages = sorted(
                    _find(rows, stack=stack, kind="outage", imu=imu, hold=hold),
                    key=lambda r: r["outage_s"],
                )
                what = f"outage{' (held)' if hold else ''}"
                parts.append(_edge(outages, lambda r: f"{r['outage_s']:g} s", what))
            lines.append(f"- {label}, {sensors}: " + "; ".join(parts) + ".")
    return "\n".join(lines)


def enough(row: dict[str, Any]) -> bool:
    """Whether a cell flew well enough: every episode succeeded and the mean tracking
    error is within `TARGET_TRACKING_M` (m); the agent, which follows no plan, on its
    success alone."""
    tracking = row["tracking_error_m_mean"]
    if row["success_rate"] != 1.0:
        return False
    if STACKS[row["stack"]][0] is None:
        return True
    return tracking is not None and tracking <= TARGET_TRACKING_M


def _edge(ordered: list[dict[str, Any]], name: Any, what: str) -> str:
    """Where `enough` stops along `ordered` (easiest first)."""
    if not ordered:
        return f"{what}: not run"
    last_ok = None
    for row in ordered:
        if not enough(row):
            tracking = row["tracking_error_m_mean"]
            shown = "-" if tracking is None else f"{tracking:.3f} m"
            failed = f"at {name(row)} success {row['success_rate']:.0%}, tracking {shown}"
            if last_ok is None:
                return f"{what}: not enough already {failed}"
            return f"{what}: enough through {name(last_ok)}, not {failed}"
        last_ok = row
    return f"{what}: enough through {name(last_ok)} (the last it ran)"


if __name__ == "__main__":
    main()
