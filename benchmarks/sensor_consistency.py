"""Sensor consistency: the IMU filter's NEES and NIS over Monte Carlo episodes, and the IMU's
Allan deviation against its platform file.

**Filter consistency.** The reference stack (TVLQR, the paper's) flies ``--episodes``
seeded Monte Carlo episodes (the paper's random starts to the origin on the env's seeded
uneven floor, sensor noise on; reset seeds `baselines.evaluation.montecarlo.montecarlo_seeds`
of ``--seed``, by default the reserved `SEED`, never used to choose a setting) on
``reacsa_imu.toml`` variants whose ``[sensors.pose]`` table is
`benchmarks.navigation.pose_table`'s (no latency, dropouts or occlusion zone) in each case
of `CASES`: poses at 1 Hz, at 100 Hz, and at 100 Hz with a `OUTAGE_S` outage from
`benchmarks.navigation.OUTAGE_START_S`. At every step the NEES of the compared states
`COMPARED` (x, y, yaw, xdot, ydot; the filter's estimate against the simulator's truth,
yaw wrapped), and at every pose correction the NIS of its innovation (x, y, yaw). The
biases, the gyro scale factor and the unfelt acceleration are not compared: the filter
leaves the misalignments and the accelerometer's scale factors to its bias states and
noise, so their "true" value is not the simulator's bias alone, and the unfelt
acceleration's truth is the floor's slope under the platform, which no state of the
simulator holds as such. Per case (`case_summary`): the NEES at each step averaged over
the episodes still running then, against the two-sided 95% bounds of a mean of that many
chi-square(5) values (`ff_gym.consistency.average_bounds`), and the share of the steps
inside; the same for the NIS at each pose correction (the k-th correction of every
episode, chi-square(3)); the time-averaged NEES with the bounds of a mean over the
episodes (the steps of one episode are correlated, so they do not narrow it), and the
mean of every NIS with the bounds of a mean of that many (a consistent filter's
innovations are white).

**Allan deviation.** `LOGS` (``--logs``) stationary logs of ``--hours`` hours each of the
platform file's IMU (`ff_gym.imu.Imu`, stepped at the physics rate with zero truth: no
rotation, no specific force), each from its own seed; per channel the overlapping Allan
deviation (`allan_deviation`) at cluster times from one sample to a `MIN_CLUSTERS`-th of
the log, and the weighted fit of sigma^2(tau) = N^2 / tau + K^2 tau / 3 (`fit_noise`):
the white-noise density N (the slope -1/2 asymptote at tau = 1 s) and the bias random
walk K (the slope +1/2 asymptote at tau = 3 s), held against the file's figures. An Allan
deviation from n independent clusters scatters by about 1 / sqrt(2 (n - 1)) (relative,
one sigma): at 1 s the log has thousands of clusters, so N's bound `N_BOUND` is many
sigma wide; K is read from the longest cluster times, down to `MIN_CLUSTERS` clusters,
where that scatter is `cluster_scatter`, and `K_BOUND` is about three times it.
A figure (`allan_figure`) shows the first log's deviations with the file's asymptotes.

Prints the results as JSON; with ``--doc`` writes ``docs/results/sensor_consistency.json``,
which docs/sensors.md renders (`consistency_table`, `verdicts`, `allan_table`), and copies the
figure to docs/sensors/. The full setting::

    python -m benchmarks.sensor_consistency --episodes 100 --workers 2 --doc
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
from baselines.evaluation.montecarlo import GOAL_ID, make_env, montecarlo_seeds
from baselines.evaluation.results import markdown_table
from baselines.figures import style
from baselines.planning.planner import PlanningError
from baselines.policies import load_policy
from baselines.policies.reference import PAPER_STACK
from benchmarks import navigation
from benchmarks.publish import ROOT, add_doc_option, publish
from benchmarks.regenerate import source
from ff_gym.consistency import average_bounds, normalized_error
from ff_gym.geometry import wrap_angle
from ff_gym.imu import Imu
from ff_gym.params import PlatformParams, load_platform

SEED = 20261227  # the reserved seed of the sensor-consistency scenarios and IMU logs
IMU_FILE = navigation.IMU_FILE
COMPARED = ("x", "y", "theta", "xdot", "ydot")  # the NEES's states (the nav state's first 5)
POSE_DIM = 3  # the NIS's: the pose's x, y, yaw
PROBABILITY = 0.95
OUTAGE_S = 20.0
CASES = (  # (name, pose rate Hz, outage s)
    ("1 Hz", 1.0, 0.0),
    ("100 Hz", 100.0, 0.0),
    (f"100 Hz, {OUTAGE_S:g} s outage", navigation.OUTAGE_RATE_HZ, OUTAGE_S),
)
LOGS = 4
LOG_HOURS = 24.0
MIN_CLUSTERS = 50  # the longest cluster time fitted and drawn: a MIN_CLUSTERS-th of a log
TAUS_PER_DECADE = 8
N_BOUND = 0.10  # |N measured / N file - 1| at most this
K_BOUND = 0.30  # |K measured / K file - 1| at most this
CHANNELS = (  # (name, the Imu's channel, its axis)
    ("gyro", "gyro", 0),
    ("accelerometer x", "accelerometer", 0),
    ("accelerometer y", "accelerometer", 1),
)
FIGURES = ROOT / "docs" / "sensors"
_WORKER: dict[str, Any] = {}  # each worker process's env and policy, of one platform


# ------------------------------------------------------------------ filter consistency


def case_setting(rate_hz: float, outage_s: float) -> dict[str, Any]:
    """A `benchmarks.navigation.cells` setting with the IMU (no hold)."""
    kind = "outage" if outage_s > 0 else "rate"
    return {
        "kind": kind,
        "rate_hz": rate_hz,
        "outage_s": outage_s,
        "imu": True,
        "hold": False,
        "name": f"consistency_{rate_hz:g}Hz_{outage_s:g}s",
    }


def episode(platform: str, seed: int) -> dict[str, Any]:
    """One seeded episode of the paper's stack on the platform file `platform` (with the
    IMU): per step the NEES of `COMPARED`, per pose correction its NIS and the step it
    came at (the row of the episode's log); a planning failure recorded, with no series."""
    if platform not in _WORKER:
        for previous, _ in _WORKER.values():  # one env at a time: the cases run in turn
            previous.close()
        _WORKER.clear()
        env = make_env(GOAL_ID, "random", platform, observe_sensors=True)
        _WORKER[platform] = (env, load_policy("reference", env, PAPER_STACK))
    env, policy = _WORKER[platform]
    dim = len(COMPARED)
    states, covariances, nis, nis_rows = [], [], [], []
    seen: list[Any] = [None]

    def snapshot(_: dict[str, Any]) -> None:
        # After env.step k the filter has taken in the observation of row k - 1 (the
        # policy steps it before it acts), so this snapshot is of the log's row len(states).
        estimator = policy.estimator
        states.append(estimator.nav_state[:dim])
        covariances.append(estimator.nav_covariance[:dim, :dim])
        innovation = estimator.last_innovation
        if innovation is not None and innovation is not seen[0]:
            seen[0] = innovation
            nis.append(float(normalized_error(innovation, estimator.last_innovation_covariance)))
            nis_rows.append(len(states) - 1)

    try:
        log = run_episode(env, policy, seed=seed, on_step=snapshot)
    except PlanningError as error:
        return {"seed": seed, "success": False, "planning_error": f"{error}", "nees": []}
    error = np.array(states) - log.states[: len(states), :dim]
    error[:, 2] = wrap_angle(error[:, 2])
    return {
        "seed": seed,
        "success": log.summary()["success"],
        "nees": normalized_error(error, np.array(covariances)).tolist(),
        "nis": nis,
        "nis_rows": nis_rows,
    }


def per_index(series: list[list[float]], dimension: int) -> dict[str, Any]:
    """The mean over the episodes at each index of `series` (one list per episode, of any
    length), the number of episodes there, and whether each mean lies within the
    `PROBABILITY` bounds of a mean of that many chi-square(`dimension`) values; their
    share inside, and below and above."""
    length = max((len(s) for s in series), default=0)
    if length == 0:
        return {"indices": 0, "share_inside": None, "share_below": None, "share_above": None}
    padded = np.full((len(series), length), np.nan)
    for row, values in enumerate(series):
        padded[row, : len(values)] = values
    counts = np.sum(~np.isnan(padded), axis=0)
    means = np.nanmean(padded, axis=0)
    low, high = average_bounds(dimension, counts, PROBABILITY)
    return {
        "indices": length,
        "episodes_min": int(counts.min()),
        "mean_min": float(means.min()),
        "mean_max": float(means.max()),
        "share_inside": float(np.mean((means >= low) & (means <= high))),
        "share_below": float(np.mean(means < low)),
        "share_above": float(np.mean(means > high)),
    }


def case_summary(records: list[dict[str, Any]]) -> dict[str, Any]:
    """One case's figures over its episodes' `records` (see the module docstring)."""
    flown = [r for r in records if r["nees"]]
    nees = [r["nees"] for r in flown]
    nis = [r["nis"] for r in flown]
    every_nis = [value for values in nis for value in values]
    nees_low, nees_high = average_bounds(len(COMPARED), max(len(flown), 1), PROBABILITY)
    nis_low, nis_high = average_bounds(POSE_DIM, max(len(every_nis), 1), PROBABILITY)
    average_nees = float(np.mean([np.mean(s) for s in nees])) if nees else None
    return {
        "episodes": len(records),
        "flown": len(flown),
        "success_rate": sum(r["success"] for r in records) / len(records),
        "nees_steps": per_index(nees, len(COMPARED)),
        "nis_poses": per_index(nis, POSE_DIM),
        "nees_time_average": average_nees,
        "nees_time_average_bounds": [float(nees_low), float(nees_high)],
        "nis_mean": float(np.mean(every_nis)) if every_nis else None,
        "nis_count": len(every_nis),
        "nis_mean_bounds": [float(nis_low), float(nis_high)],
    }


def consistency(episodes: int, seed: int, pool: ProcessPoolExecutor, out: Path) -> list[dict]:
    """Every case of `CASES`: its setting, `case_summary` and wall time (s)."""
    seeds = montecarlo_seeds(episodes, seed)
    rows = []
    for name, rate_hz, outage_s in CASES:
        started = time.perf_counter()
        setting = case_setting(rate_hz, outage_s)
        platform = str(navigation.write_variant(out / "platforms", setting))
        done = list(pool.map(episode, [platform] * len(seeds), seeds))
        summary = case_summary(done)
        wall_s = time.perf_counter() - started
        print(
            f"{name}: NEES inside {summary['nees_steps']['share_inside']}, "
            f"NIS inside {summary['nis_poses']['share_inside']}, {wall_s:.0f} s",
            file=sys.stderr,
            flush=True,
        )
        rows.append(
            {"case": name, "rate_hz": rate_hz, "outage_s": outage_s, **summary, "wall_s": wall_s}
        )
    return rows


# -------------------------------------------------------------------- Allan deviation


def stationary_log(params: PlatformParams, hours: float, seed: int) -> dict[str, np.ndarray]:
    """`hours` of the IMU of `params` at rest (zero truth, noise on, seeded by `seed`):
    each channel of `CHANNELS`'s samples, in the order they arrived."""
    imu = Imu(params.sensors.imu, params.rates.physics_dt_s, noise=True)
    imu.reset(np.random.default_rng(seed), 0.0)
    steps = round(hours * 3600.0 / params.rates.physics_dt_s)
    channels = {"gyro": imu.gyro, "accelerometer": imu.accelerometer}
    arrays = {name: np.empty((steps, len(c.latest))) for name, c in channels.items()}
    counts = dict.fromkeys(channels, 0)
    rest = (0.0, 0.0, 0.0)
    for _ in range(steps):
        imu.step(rest)
        for name, channel in channels.items():
            if channel.fresh:
                arrays[name][counts[name]] = channel.latest
                counts[name] += 1
    arrays = {name: values[: counts[name]] for name, values in arrays.items()}
    return {name: arrays[channel][:, axis] for name, channel, axis in CHANNELS}


def cluster_sizes(count: int) -> np.ndarray:
    """Cluster sizes m (samples), about `TAUS_PER_DECADE` a decade, from 1 to
    count / `MIN_CLUSTERS`."""
    top = max(count // MIN_CLUSTERS, 1)
    sizes = np.logspace(0.0, math.log10(top), round(TAUS_PER_DECADE * math.log10(top)) + 1)
    return np.unique(np.round(sizes).astype(int))


def allan_deviation(samples: np.ndarray, rate_hz: float, sizes: np.ndarray) -> np.ndarray:
    """The overlapping Allan deviation of `samples` (u; each the mean over its interval
    1 / `rate_hz`) at cluster sizes `sizes` (samples; tau = m / rate_hz, each m at most a
    third of the log): sqrt(sum (Theta[k+2m] - 2 Theta[k+m] + Theta[k])^2 /
    (2 tau^2 (n - 2m))), Theta the running integral of the samples."""
    samples = np.asarray(samples, dtype=float)
    sizes = np.asarray(sizes, dtype=int)
    if samples.ndim != 1 or np.any(sizes < 1) or np.any(3 * sizes > len(samples)):
        raise ValueError(
            f"allan_deviation needs one series and cluster sizes in [1, n / 3], got shape "
            f"{samples.shape} and sizes {sizes.min()}..{sizes.max()}"
        )
    theta = np.concatenate([[0.0], np.cumsum(samples - samples.mean())]) / rate_hz
    deviations = []
    for m in sizes:
        second = theta[2 * m :] - 2.0 * theta[m:-m] + theta[: -2 * m]
        tau = m / rate_hz
        deviations.append(math.sqrt(np.mean(second * second) / (2.0 * tau * tau)))
    return np.array(deviations)


def fit_noise(taus_s: np.ndarray, deviations: np.ndarray, log_s: float) -> tuple[float, float]:
    """(N, K): the weighted least-squares fit of sigma^2(tau) = N^2 / tau + K^2 tau / 3 to
    the Allan deviations `deviations` at `taus_s` (s) of a `log_s` (s) log, each variance
    weighted by its clusters log_s / tau over the model's variance squared (its relative
    scatter ~ sqrt(2 / clusters)); the weights from the model, refined twice."""
    taus_s, variances = np.asarray(taus_s), np.asarray(deviations) ** 2
    design = np.column_stack([1.0 / taus_s, taus_s / 3.0])
    model = variances
    for _ in range(3):
        weight = np.sqrt(log_s / taus_s) / model
        coefficients = np.linalg.lstsq(design * weight[:, None], variances * weight, rcond=None)[0]
        coefficients = np.maximum(coefficients, 0.0)
        model = np.maximum(design @ coefficients, 1e-300)
    return float(math.sqrt(coefficients[0])), float(math.sqrt(coefficients[1]))


def cluster_scatter(clusters: float) -> float:
    """The relative one-sigma scatter 1 / sqrt(2 (n - 1)) of an Allan deviation from
    `clusters` independent clusters."""
    return 1.0 / math.sqrt(2.0 * (clusters - 1.0))


def channel_figures(params: PlatformParams, name: str) -> tuple[float, float, float]:
    """A channel's (rate Hz, N, K) in the platform file."""
    _, channel, _ = next(c for c in CHANNELS if c[0] == name)
    table = getattr(params.sensors.imu, channel)
    density, walk, _, _ = table.figures
    return table.rate_hz, density, walk


def allan_log(platform: str, hours: float, seed: int) -> dict[str, Any]:
    """One stationary log's Allan deviation per channel, its fitted N and K and their
    ratios to the file's."""
    params = load_platform(platform)
    log = stationary_log(params, hours, seed)
    channels = {}
    for name, samples in log.items():
        rate_hz, density, walk = channel_figures(params, name)
        sizes = cluster_sizes(len(samples))
        taus = sizes / rate_hz
        deviations = allan_deviation(samples, rate_hz, sizes)
        n_fit, k_fit = fit_noise(taus, deviations, len(samples) / rate_hz)
        channels[name] = {
            "taus_s": taus.tolist(),
            "allan_deviation": deviations.tolist(),
            "noise_density": n_fit,
            "bias_random_walk": k_fit,
            "noise_density_ratio": n_fit / density,
            "bias_random_walk_ratio": k_fit / walk,
        }
    return {"seed": seed, "channels": channels}


def allan_summary(params: PlatformParams, logs: list[dict[str, Any]], hours: float) -> list[dict]:
    """Per channel: the file's N and K, each log's ratios, their extremes, the expected
    scatter (`cluster_scatter` at 1 s and at the longest cluster time) and whether every
    log's ratios lie within `N_BOUND` and `K_BOUND`."""
    log_s = hours * 3600.0
    rows = []
    for name, _, _ in CHANNELS:
        rate_hz, density, walk = channel_figures(params, name)
        n_ratios = [log["channels"][name]["noise_density_ratio"] for log in logs]
        k_ratios = [log["channels"][name]["bias_random_walk_ratio"] for log in logs]
        rows.append(
            {
                "channel": name,
                "rate_hz": rate_hz,
                "noise_density_file": density,
                "bias_random_walk_file": walk,
                "crossover_s": math.sqrt(3.0) * density / walk,
                "noise_density_ratios": n_ratios,
                "bias_random_walk_ratios": k_ratios,
                "noise_density_scatter_1s": cluster_scatter(log_s),
                "bias_random_walk_scatter": cluster_scatter(MIN_CLUSTERS),
                "noise_density_within": all(abs(r - 1.0) <= N_BOUND for r in n_ratios),
                "bias_random_walk_within": all(abs(r - 1.0) <= K_BOUND for r in k_ratios),
            }
        )
    return rows


@rc_context(style.PAPER_STYLE)
def allan_figure(params: PlatformParams, log: dict[str, Any], stem: Path) -> list[Path]:
    """``stem``.png/.pdf: one log's (`allan_log`) Allan deviation per channel against tau,
    the gyro's and the accelerometer's in their own panels, with the file's asymptotes
    N / sqrt(tau) and K sqrt(tau / 3)."""
    figure = style.new_figure("allan_deviation")
    axes = figure.subplots(2, 1, sharex=True)
    panels = {"gyro": (axes[0], "gyro (rad/s)"), "accelerometer": (axes[1], "accel. (m/s$^2$)")}
    colors = dict(zip([c[0] for c in CHANNELS], style.distinct_colors(len(CHANNELS))))
    for name, channel, _ in CHANNELS:
        ax = panels[channel][0]
        drawn = log["channels"][name]
        ax.loglog(drawn["taus_s"], drawn["allan_deviation"], color=colors[name], label=name)
    for channel, (ax, label) in panels.items():
        name = next(c[0] for c in CHANNELS if c[1] == channel)
        _, density, walk = channel_figures(params, name)
        taus = np.array(log["channels"][name]["taus_s"])
        ax.loglog(taus, density / np.sqrt(taus), color="0.4", linestyle="--", label="file: N")
        ax.loglog(taus, walk * np.sqrt(taus / 3.0), color="0.4", linestyle=":", label="file: K")
        ax.set_ylabel(f"Allan dev., {label}")
        ax.grid(True, which="major")
        style.legend(ax, loc="lower left")
    axes[1].set_xlabel("cluster time tau (s)")
    return style.save_figure(figure, stem)


# ------------------------------------------------------------------------------ run


def measure(
    episodes: int, seed: int, workers: int, out: Path, logs: int, hours: float
) -> tuple[dict[str, Any], list[Path]]:
    """The consistency cases and the Allan logs (seeds `seed` + 1 ..), JSON-ready but
    for NaN, and the figure's files in `out` (none without a log)."""
    started = time.perf_counter()
    params = load_platform(IMU_FILE)
    with ProcessPoolExecutor(workers) as pool:
        allan_started = time.perf_counter()
        log_seeds = [seed + 1 + index for index in range(logs)]
        pending = [pool.submit(allan_log, str(IMU_FILE), hours, s) for s in log_seeds]
        rows = consistency(episodes, seed, pool, out) if episodes else []
        allan_logs = [job.result() for job in pending]
        allan_s = time.perf_counter() - allan_started
    figures = allan_figure(params, allan_logs[0], out / "allan_deviation") if allan_logs else []
    results = {
        "episodes": episodes,
        "seed": seed,
        "workers": workers,
        "wall_s": time.perf_counter() - started,
        "stack": "TVLQR + Sigma-Delta (paper)",
        "compared": list(COMPARED),
        "probability": PROBABILITY,
        "outage_start_s": navigation.OUTAGE_START_S,
        "cases": rows,
        "allan": {
            "logs": logs,
            "hours": hours,
            "log_seeds": log_seeds,
            "min_clusters": MIN_CLUSTERS,
            "n_bound": N_BOUND,
            "k_bound": K_BOUND,
            "wall_s": allan_s,
            "channels": allan_summary(params, allan_logs, hours) if allan_logs else [],
        },
    }
    return results, figures


def main() -> None:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.sensor_consistency", description=__doc__
    )
    parser.add_argument("--episodes", type=int, default=100, help="per case (default 100)")
    parser.add_argument("--seed", type=int, default=SEED)
    parser.add_argument("--workers", type=int, default=1, help="processes sharing the runs")
    parser.add_argument("--logs", type=int, default=LOGS, help="stationary IMU logs")
    parser.add_argument("--hours", type=float, default=LOG_HOURS, help="each log's length (h)")
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "sensor_consistency")
    add_doc_option(parser)
    args = parser.parse_args()
    if args.episodes < 0 or args.logs < 0 or args.workers < 1 or not args.hours > 0:
        parser.error("--episodes and --logs must be >= 0, --workers >= 1 and --hours > 0")
    results, figures = measure(
        args.episodes, args.seed, args.workers, args.out, args.logs, args.hours
    )
    if args.doc:
        FIGURES.mkdir(parents=True, exist_ok=True)
        for path in figures:
            if path.suffix == ".png":
                shutil.copyfile(path, FIGURES / path.name)
    publish("sensor_consistency", results, args.doc)


# ---------------------------------------------------------------------------- docs


def _share(summary: dict[str, Any]) -> str:
    """A share inside its bounds with the shares below and above, or "-"."""
    if summary["share_inside"] is None:
        return "-"
    return (
        f"{summary['share_inside']:.1%} ({summary['share_below']:.1%} below, "
        f"{summary['share_above']:.1%} above)"
    )


def _within(value: float | None, bounds: list[float]) -> str:
    """A mean and its bounds, and whether it lies within them."""
    if value is None:
        return "-"
    inside = bounds[0] <= value <= bounds[1]
    return f"{value:.4g} in [{bounds[0]:.4g}, {bounds[1]:.4g}]: {'inside' if inside else 'outside'}"


def consistency_table(record: dict[str, Any]) -> str:
    """docs/sensors.md's consistency table: a line per case."""
    results = record["results"]
    lines = [
        f"{results['episodes']} episodes a case (seed {results['seed']}) of the "
        f"{results['stack']} stack; the NEES of ({', '.join(results['compared'])}); "
        f"{results['probability']:.0%} bounds; the run took {results['wall_s'] / 60:.0f} min "
        f"on {results['workers']} worker(s); from {source(record)}.",
        "",
    ]
    body = [
        [
            row["case"],
            f"{row['success_rate']:.0%}",
            f"{row['nees_steps']['indices']} ({row['nees_steps'].get('episodes_min', '-')})",
            _share(row["nees_steps"]),
            _within(row["nees_time_average"], row["nees_time_average_bounds"]),
            f"{row['nis_poses']['indices']}",
            _share(row["nis_poses"]),
            _within(row["nis_mean"], row["nis_mean_bounds"]),
        ]
        for row in results["cases"]
    ]
    header = [
        "poses",
        "success",
        "steps (fewest episodes at one)",
        "steps whose mean NEES is inside",
        "time-averaged NEES",
        "pose corrections",
        "corrections whose mean NIS is inside",
        "mean NIS",
    ]
    lines += markdown_table(header, body, str)
    return "\n".join(lines)


def _side(summary: dict[str, Any]) -> str:
    """Where a series' means lie: consistent where the share inside is at least
    `PROBABILITY` less two binomial sigmas of its count (as if the indices were
    independent; correlated ones scatter more, so this is strict); else the side the
    rest mostly falls on: below (a covariance larger than the errors: conservative) or
    above (smaller: overconfident)."""
    if summary["share_inside"] is None:
        return "not measured"
    sigma = math.sqrt(PROBABILITY * (1.0 - PROBABILITY) / summary["indices"])
    if summary["share_inside"] >= PROBABILITY - 2.0 * sigma:
        return "consistent"
    if summary["share_below"] > summary["share_above"]:
        return "conservative (mostly below its bounds)"
    return "overconfident (mostly above its bounds)"


def verdicts(record: dict[str, Any]) -> str:
    """docs/sensors.md's verdicts: per case, the per-step NEES's and the per-pose NIS's
    side of their bounds (`_side`), against the `PROBABILITY` share a consistent filter
    keeps inside."""
    lines = []
    for row in record["results"]["cases"]:
        lines.append(
            f"- {row['case']}: NEES {_side(row['nees_steps'])}; NIS {_side(row['nis_poses'])}."
        )
    return "\n".join(lines)


def allan_table(record: dict[str, Any]) -> str:
    """docs/sensors.md's Allan-deviation table: a line per channel."""
    allan = record["results"]["allan"]
    lines = [
        f"{allan['logs']} stationary logs of {allan['hours']:g} h (seeds "
        f"{', '.join(map(str, allan['log_seeds']))}); bounds: N within "
        f"{allan['n_bound']:.0%}, K within {allan['k_bound']:.0%}; from {source(record)}.",
        "",
    ]

    def ratios(values: list[float]) -> str:
        return ", ".join(f"{v:.3f}" for v in values)

    body = [
        [
            row["channel"],
            f"{row['noise_density_file']:.4g}",
            ratios(row["noise_density_ratios"]),
            f"{row['noise_density_scatter_1s']:.1%}",
            "yes" if row["noise_density_within"] else "no",
            f"{row['bias_random_walk_file']:.3g}",
            ratios(row["bias_random_walk_ratios"]),
            f"{row['bias_random_walk_scatter']:.0%}",
            "yes" if row["bias_random_walk_within"] else "no",
            f"{row['crossover_s']:.0f}",
        ]
        for row in allan["channels"]
    ]
    header = [
        "channel",
        "N, file (u/sqrt(Hz))",
        "N measured / file, per log",
        "scatter at 1 s",
        "N within",
        "K, file (u/sqrt(s))",
        "K measured / file, per log",
        "scatter at the longest tau",
        "K within",
        "crossover (s)",
    ]
    lines += markdown_table(header, body, str)
    return "\n".join(lines)


if __name__ == "__main__":
    main()
