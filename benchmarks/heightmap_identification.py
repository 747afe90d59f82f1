"""The floor's heightmap identified from a survey, against the truth, on uneven floors.

For each floor seed: the hidden truth (tests/hidden_truth.toml) on the random floor map of
that seed (its tilt plus bumps, slope up to the file's 1 mm/m), ``ff-gym excite --target sim
--survey X Y`` for ``--duration-s``, then ``ff-gym identify`` with the heightmap (the default)
and with the tilt alone (``--heightmap-spacing 0``). Measured on the surveyed rectangle
(a grid of points inside it, 0.1 m in from its edges): the RMS of the identified floor's
gradient minus the truth's, for the map and for the tilt alone, next to the truth's own
variation (the RMS of its gradient about its mean there); the largest error of a valve's
thrust, of the mass and of the yaw inertia for both fits; the covered fraction, the pose
residuals, and the ranges over the seeds that docs/sim2real.md quotes.

Prints progress on stderr and the results as JSON (`benchmarks.publish`): per seed, the
mean over seeds of each number (``mean``) and the ranges (``range``). Writes the logs and
identified files to ``--out``; with ``--doc`` also
``docs/results/heightmap_identification.json`` (rendered into docs/sim2real.md)::

    python -m benchmarks.heightmap_identification --seeds 5 6 7 --survey 2 2 \\
        --duration-s 300 --doc
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import statistics
import sys
from pathlib import Path

import numpy as np

from baselines.commands.cli import main as ff_gym
from baselines.evaluation.results import markdown_table
from benchmarks.publish import add_doc_option, publish
from benchmarks.regenerate import source
from ff_gym.floor import Heightmap, load_floor_map, planar_heightmap
from ff_gym.params import PlatformParams, load_platform
from ff_gym.simulated_plant import resolve_floor

HIDDEN_TRUTH_FILE = Path(__file__).parents[1] / "tests" / "hidden_truth.toml"
EDGE_M = 0.1  # the error is measured this far inside the surveyed rectangle


def run(*argv: str) -> dict:
    """An ``ff-gym`` command's JSON summary (its stderr kept off the benchmark's)."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        ff_gym(list(argv))
    return json.loads(out.getvalue())


def gradient_error(first: Heightmap, second: Heightmap, points: np.ndarray) -> float:
    difference = [np.subtract(first.gradient(*p), second.gradient(*p)) for p in points]
    return float(np.sqrt(np.mean(np.sum(np.square(difference), axis=1))))


def body_errors(identified: PlatformParams, truth: PlatformParams) -> dict[str, float]:
    thrust = np.array(identified.thrusters.valve_thrust_n) / truth.thrusters.valve_thrust_n
    return {
        "thrust_error_max": float(np.max(np.abs(thrust - 1))),
        "mass_error": identified.body.mass_kg / truth.body.mass_kg - 1,
        "yaw_inertia_error": identified.body.yaw_inertia_kg_m2 / truth.body.yaw_inertia_kg_m2 - 1,
    }


def one_floor(seed: int, args: argparse.Namespace, truth: PlatformParams) -> dict:
    folder = args.out / f"floor_{seed}"
    log = run(
        *("excite", "--target", "sim", "--platform", str(HIDDEN_TRUTH_FILE)),
        *("--floor", "random", "--floor-seed", str(seed), "--survey", *map(str, args.survey)),
        *("--duration-s", str(args.duration_s), "--seed", str(args.seed), "--out", str(folder)),
    )["mcap_log"]
    truth_floor = resolve_floor({"seed": seed}, truth, None)
    half_x, half_y = (side / 2 - EDGE_M for side in args.survey)
    points = np.array(
        [(x, y) for x in np.linspace(-half_x, half_x, 25) for y in np.linspace(-half_y, half_y, 25)]
    )
    truth_gradients = np.array([truth_floor.gradient(*p) for p in points])
    variation = float(np.sqrt(np.mean(np.sum((truth_gradients - truth_gradients.mean(0)) ** 2, 1))))
    result: dict = {"floor_seed": seed, "truth_slope_variation": variation}
    for name, extra in (("heightmap", ()), ("tilt_only", ("--heightmap-spacing", "0"))):
        out = folder / f"{name}.toml"
        summary = run("identify", log, *extra, "--out", str(out))
        identified = load_platform(out)
        if name == "heightmap":
            floor = load_floor_map(
                summary["floor_map"], summary["floor_spacing_m"], identified.floor
            )
            fit = summary["floor_heightmap"]
            result["covered_fraction"] = fit["covered_fraction"]
            result["pose_residual_rms_over_noise"] = fit["pose_residual_rms_over_noise"]
        else:
            floor = planar_heightmap(identified.floor, identified.floor.tilt)
        error = gradient_error(floor, truth_floor, points)
        result[name] = {
            "slope_error_rms": error,
            "slope_error_over_variation": error / variation,
            **body_errors(identified, truth),
        }
        print(f"floor {seed} {name}: {result[name]}", file=sys.stderr)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[5, 6, 7])
    parser.add_argument("--survey", type=float, nargs=2, default=[2.0, 2.0], metavar=("X_M", "Y_M"))
    parser.add_argument("--duration-s", type=float, default=300.0)
    parser.add_argument("--seed", type=int, default=3, help="seed of the sensor noise")
    parser.add_argument("--out", type=Path, default=Path("out") / "heightmap_identification")
    add_doc_option(parser)
    args = parser.parse_args()
    truth = load_platform(HIDDEN_TRUTH_FILE)
    floors = [one_floor(seed, args, truth) for seed in args.seeds]

    def mean(path: tuple[str, ...]) -> float:
        values = []
        for floor in floors:
            value = floor
            for key in path:
                value = value[key]
            values.append(abs(value))
        return statistics.fmean(values)

    keys = ("slope_error_rms", "thrust_error_max", "mass_error", "yaw_inertia_error")
    summary = {
        "survey_m": args.survey,
        "duration_s": args.duration_s,
        "floors": floors,
        "mean": {
            "truth_slope_variation": mean(("truth_slope_variation",)),
            "covered_fraction": mean(("covered_fraction",)),
            **{
                f"{fit}_{key}": mean((fit, key))
                for fit in ("heightmap", "tilt_only")
                for key in keys
            },
        },
    }
    summary["range"] = {
        f"{fit}_{key}_{end}": function(abs(floor[fit][key]) for floor in floors)
        for fit in ("heightmap", "tilt_only")
        for key in ("slope_error_over_variation", "mass_error", "thrust_error_max")
        for end, function in (("min", min), ("max", max))
    }
    publish("heightmap_identification", summary, args.doc)


def floors_table(record: dict) -> str:
    """docs/sim2real.md's table: per floor seed, the map's and the tilt's errors."""
    results = record["results"]
    rows = []
    for floor in results["floors"]:
        fit, tilt = floor["heightmap"], floor["tilt_only"]
        residual = floor["pose_residual_rms_over_noise"]
        rows.append(
            (
                floor["floor_seed"],
                f"{1e3 * floor['truth_slope_variation']:.3f} mm/m",
                f"{1e3 * fit['slope_error_rms']:.3f} / {1e3 * tilt['slope_error_rms']:.3f} mm/m",
                f"{residual['tilt_only']:.2f} / {residual['heightmap']:.2f}",
                f"{100 * fit['mass_error']:+.2f}% / {100 * tilt['mass_error']:+.1f}%",
                f"{100 * fit['thrust_error_max']:.2f}% / {100 * tilt['thrust_error_max']:.1f}%",
            )
        )
    survey = " x ".join(f"{side:g}" for side in results["survey_m"])
    lines = [
        f"A {results['duration_s']:g} s survey of {survey} m per floor seed; from "
        f"{source(record)}.",
        "",
    ]
    lines += markdown_table(
        (
            "floor seed",
            "truth's slope variation there",
            "slope error, map / tilt alone",
            "pose residual over noise, tilt alone / map",
            "mass error, map / tilt alone",
            "largest thrust error, map / tilt alone",
        ),
        rows,
        str,
    )
    return "\n".join(lines)


if __name__ == "__main__":
    main()
