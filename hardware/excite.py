"""``ff-gym excite``: the identification maneuver (`baselines.policies.excitation`), logged to MCAP.

`run_excite` runs one `ExciteSpec`. On ``"emulator"`` or a lab's link TOML it runs as
``ff-gym deploy`` runs a policy: it builds its `hardware.deploy.DeploySpec` (task ``hold``,
no success ends it, for ``duration_s``; the goal is the start) and runs it on the hardware
env with the deadman, the geofence, the speed limit, the propellant budget and every other
safety bound active. On ``"sim"`` it runs the same policy on the simulated plant, faster
than real time, and writes the same log format (`hardware.logs.flight_log.FlightLogWriter`),
stamps starting at 0 ns (a seed gives the same file).

The spec's ``platform`` and ``floor`` are what is simulated (sim) or emulated (emulator):
the hidden truth that identification should find; its ``model`` is the platform the
maneuver's controller uses. Its ``settings`` are the 1 m square or, with a survey, an X by
Y m rectangle around the start (logs for the floor's heightmap). The output folder gets
``excite.mcap`` (sim; written whole or not at all) or the deploy runner's log, and
``summary.json``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from baselines.evaluation.results import write_summary
from baselines.policies.excitation import ExcitationPolicy, ExcitationSettings
from ff_gym.arguments import FloorOptions
from ff_gym.env import FloatingPlatformEnv
from ff_gym.files import written_whole
from ff_gym.hold import hold
from ff_gym.params import PlatformParams
from ff_gym.physics import PhysicsOptions
from ff_gym.simulated_plant import SimulatedPlant
from hardware.deploy import DeploySpec, run_deploy
from hardware.emulator import Pose
from hardware.link.config import load_link_config
from hardware.logs.flight_log import FlightLogWriter, RecordingPlant
from hardware.rehearsal import RehearsalIdentities

DEFAULT_DURATION_S = 600.0
SHIPPED = "REACSA (shipped)"  # the summary's name of the shipped platform file


@dataclass(frozen=True)
class ExciteSpec:
    """One maneuver.

    - ``target``: "sim", "emulator" or a lab's link TOML;
    - ``platform``: the parameters simulated (sim); ``platform_file``: their file, which
      the emulator emulates (None: the shipped REACSA);
    - ``model``: the parameters the maneuver's controller uses; ``model_file``: theirs;
    - ``start``: where the maneuver starts and circles around (m, m, rad); ``out``: the
      output folder; ``floor``: the floor simulated or emulated;
    - ``settings``: the square or the survey; ``duration_s``; ``seed``: of the simulated
      noise; ``config``: the link TOML (the topic names in sim, the rehearsal's link
      settings with the emulator); ``identities``: a secured rehearsal's
      (`hardware.deploy.DeploySpec`).
    """

    target: str
    platform: PlatformParams
    platform_file: Path | None
    model: PlatformParams
    model_file: Path | None
    start: Pose
    out: Path
    floor: FloorOptions = field(default_factory=FloorOptions)
    settings: ExcitationSettings = field(default_factory=ExcitationSettings)
    duration_s: float = DEFAULT_DURATION_S
    seed: int = 0
    config: Path | None = None
    identities: RehearsalIdentities | None = None


def run_excite(spec: ExciteSpec) -> tuple[dict[str, Any], int]:
    """Run the maneuver on ``spec.target``; (summary, exit status as `hardware.deploy`'s)."""
    if spec.target == "sim":
        return _excite_sim(spec), 0
    deploy = DeploySpec(
        target=spec.target,
        policy="excitation",
        platform=spec.model,
        start=spec.start,
        goal=spec.start,
        out=spec.out,
        config=spec.config,
        identities=spec.identities,
        emulator_platform=spec.platform_file,
        floor=spec.floor,
        max_seconds=spec.duration_s,
        task="hold",
    )
    return run_deploy(deploy, make_policy=lambda env: ExcitationPolicy(env, spec.settings))


def _excite_sim(spec: ExciteSpec) -> dict[str, Any]:
    truth = spec.platform
    floor = spec.floor.spec(truth)
    topics = load_link_config(spec.config).topics
    spec.out.mkdir(parents=True, exist_ok=True)
    path = spec.out / "excite.mcap"
    options = PhysicsOptions(wheel_friction=True)
    with written_whole(path) as partial:
        partial.unlink(missing_ok=True)  # a crashed run's; the log writes a new file
        writer = FlightLogWriter(partial, truth, topics)

        def plant(_: Any) -> RecordingPlant:
            return RecordingPlant(SimulatedPlant(truth, floor, physics_options=options), writer)

        try:
            env = FloatingPlatformEnv(
                task="hold", platform=spec.model, max_episode_s=spec.duration_s, plant=plant
            )
            policy = ExcitationPolicy(env, spec.settings)
            observation, info = env.reset(seed=spec.seed, options={"start_state": spec.start})
            policy.reset(observation, info)
            hold("first-step")
            steps, end = 0, None
            while end is None:
                observation, _, terminated, truncated, info = env.step(policy(observation))
                steps += 1
                if terminated or truncated:
                    end = "time_limit" if truncated else info.get("end_reason", "terminated")
            env.close()
        except BaseException:
            writer.discard()  # the partial file goes: finishing it would only wait
            raise
        writer.close()
    summary = {
        "target": "sim",
        "mcap_log": str(path),
        "end_reason": end,
        "duration_s": steps * truth.rates.physics_dt_s,
        "platform": str(spec.platform_file) if spec.platform_file else SHIPPED,
        "model": str(spec.model_file) if spec.model_file else SHIPPED,
        "floor": floor,
        "seed": spec.seed,
        "valve_open_time_s": float(np.sum(info["valve_open_time_s"])),
        "excitation": policy.describe(),
    }
    write_summary(spec.out, summary)
    return summary
