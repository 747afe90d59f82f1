"""The hardware env: `FloatingPlatformEnv` on the real platform, through `hardware.plant`.

``gym.make("hardware:FloatingPlatformHardware-v0", link_config="lab.toml")`` instead of
``gym.make("FloatingPlatform-v0")``: the same spaces, observations, reward, ``info``,
tasks, time limit and reset options (``start_state``, ``goal_state``, ``reference``), so the
same policy code runs on the platform (or on the emulator, `hardware.emulator`). The env
steps a `hardware.plant.LinkPlant` instead of the simulation; what that changes:

- **Time.** Each step waits for its deadline (real time) and returns the newest fresh
  measurement; ``info["loop"]`` reports the timing, ``info["link"]`` the samples accepted
  and dropped, ``info["dry_run"]`` whether valves may open.
- **State.** The true state is unknown: ``info["state"]``, errors, success and reward come
  from the env's `ff_gym.estimation.StateEstimator` (driven by the commanded input).
  ``valve_thrust_n``, ``valve_open_time_s`` and ``valve_impulse_n_s`` are the commanded
  valves at the platform file's thrust of each valve (``thrust_per_valve_n``).
- **Reset** waits for data, checks the platform is at the start (a goal task without a
  ``start_state`` starts where the platform is) and spins the wheel up.
- **Safety.** An episode ends (terminated, valves closed, the reason in
  ``info["safety_stop"]``) on stale measurements (the pose's bound from the platform
  file's schedule; with an IMU, a pose gap past ``max_pose_gap_s``), the geofence, the
  speed limit or the propellant budget; valves close on any exception, on `close`, on
  SIGINT/SIGTERM and at exit (see `hardware.plant`).
- **Sensors.** ``observe_sensors=True`` observes the pose's freshness and age and, with the
  platform file's ``[sensors.imu]``, the IMU's samples from ``topics.imu`` (on the env's
  step grid; a failed IMU check ends the episode: `hardware.plant`), as in simulation.
- **Other bodies.** A docking task reads the target's pose, the latch and the contact
  sensor from the link config's ``[scene]`` (a contact away from the ports is a safety
  stop; `hardware.plant`).
- **Logs.** With ``log_path``, every message in and out and the loop timing go to an MCAP
  file, complete after `close` or SIGTERM.
"""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Any

from ff_gym.env import FloatingPlatformEnv
from ff_gym.params import PlatformParams
from hardware.link.config import LinkConfig, load_link_config
from hardware.plant import LinkPlant, LinkPlantOptions, SafetyStopError

__all__ = ["HardwareFloatingPlatformEnv", "SafetyStopError"]


class HardwareFloatingPlatformEnv(FloatingPlatformEnv):
    """`FloatingPlatformEnv` on the platform over ROS 2; see the module docstring.

    Arguments beyond the env's own (task, platform, action form, reward, time limit):
    ``link_config`` (a TOML path, or a `LinkConfig`), ``link_overrides`` (dotted keys),
    ``connect_port`` (connect as a client to ``tcp/127.0.0.1:port``, e.g. the emulator),
    and the fields of `hardware.plant.LinkPlantOptions` (``dry_run``, ``log_path``,
    ``wait_for_operator``, ``operator_timeout_s``, ``data_timeout_s``,
    ``spin_up_timeout_s``).
    """

    def __init__(
        self,
        link_config: str | Path | LinkConfig | None = None,
        link_overrides: dict[str, Any] | None = None,
        connect_port: int | None = None,
        **kwargs: Any,
    ):
        if isinstance(link_config, LinkConfig) and link_overrides:
            raise ValueError("link_overrides apply to a link TOML, not to a loaded LinkConfig")
        names = {field.name for field in fields(LinkPlantOptions)}
        options = LinkPlantOptions(**{k: kwargs.pop(k) for k in names & set(kwargs)})
        config = (
            link_config
            if isinstance(link_config, LinkConfig)
            else load_link_config(link_config, link_overrides)
        )
        if connect_port is not None:
            config = config.on_loopback_port(connect_port)
        self.link_config = config

        def link_plant(params: PlatformParams) -> LinkPlant:
            return LinkPlant(params, config, options)

        super().__init__(plant=link_plant, **kwargs)

    @property
    def dry_run(self) -> bool:
        """True: no valve ever opens (the wheel still gets its torque)."""
        return self.plant.dry_run

    def stop(self) -> None:
        """Close every valve and zero the wheel torque now (safe from a signal handler)."""
        self.plant.stop()

    def close(self) -> None:
        """Close the valves, the log and the link; idempotent."""
        try:
            self.plant.close()
        finally:
            super().close()

    def render(self):
        raise NotImplementedError("the hardware env does not render; record the MCAP log")
