"""Platform parameters: one TOML file per platform, loaded into frozen dataclasses.

`load_platform()` reads `ff_gym/platforms/reacsa.toml` (or another file) and returns a
`PlatformParams`. Every key is required except those with a default (below), no unknown
key is accepted, types and ranges are checked, and each problem raises `ParameterError`
naming the key, e.g.
``thrusters.units[3].direction: must not be the zero vector``.

Overrides replace single values after the file is read, by dotted key:
``load_platform(overrides={"body.mass_kg": 200.0, "wheel.torque_limit_nm": 0.3})``.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

PLATFORMS_DIR = Path(__file__).parent / "platforms"  # the shipped platform files
DEFAULT_PLATFORM_FILE = PLATFORMS_DIR / "reacsa.toml"


class ParameterError(ValueError):
    """A platform file or override is malformed; the message starts with the key."""


def _positive(value: float) -> str | None:
    return None if value > 0 else "must be positive"


def _non_negative(value: float) -> str | None:
    return None if value >= 0 else "must not be negative"


def _fraction(value: float) -> str | None:
    return None if 0 <= value <= 1 else "must lie in [0, 1]"


def _absent_or_positive(value: float | None) -> str | None:
    if value is None:
        return None
    return None if math.isfinite(value) and value > 0 else "must be positive and finite"


def _check(owner: object, rules: dict[str, Any]) -> None:
    """Raise ParameterError for the first field of `owner` that breaks its rule."""
    for name, rule in rules.items():
        problem = rule(getattr(owner, name))
        if problem:
            raise ParameterError(f"{name}: {problem}")


@dataclass(frozen=True)
class OutlineParams:
    """What another body touches (`ff_gym.scene`): with no ``vertices_m`` a circle of the
    body's radius, else the convex polygon of these corners (body frame, m, counter-
    clockwise, none farther out than the radius); the contact's friction coefficient and
    restitution (0: a touch that stops the closing, 1: an elastic bounce). The defaults
    (a circle, friction 0.5, restitution 0) are assumptions, not measurements."""

    vertices_m: tuple[tuple[float, float], ...] = ()
    friction: float = 0.5
    restitution: float = 0.0

    def __post_init__(self) -> None:
        _check(self, {"friction": _non_negative, "restitution": _fraction})
        corners = self.vertices_m
        if corners and len(corners) < 3:
            raise ParameterError("vertices_m: a polygon needs at least 3 corners")
        turns = [
            (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
            for a, b, c in zip(corners, corners[1:] + corners[:1], corners[2:] + corners[:2])
        ]
        if corners and not all(turn > 0 for turn in turns):
            raise ParameterError("vertices_m: must be a convex polygon, counter-clockwise")


PORT_KINDS = ("probe", "receptacle")  # a probe latches into a receptacle


@dataclass(frozen=True)
class PortParams:
    """A docking port: its name, its point on the outline and the direction it faces
    (body frame: m, rad), its kind (`PORT_KINDS`)."""

    name: str
    position_m: tuple[float, float]
    axis_rad: float
    kind: str

    def __post_init__(self) -> None:
        if self.kind not in PORT_KINDS:
            raise ParameterError(f"kind: must be one of {PORT_KINDS}, not {self.kind!r}")


@dataclass(frozen=True)
class CaptureEnvelope:
    """When a probe meeting this body's receptacle latches (`ff_gym.scene`): the probe's
    point within `lateral_m` of the receptacle's axis, the two axes within
    `misalignment_rad` of facing each other, closing at most `closing_speed_m_s`, the
    bodies' yaw rates within `yaw_rate_rad_s` of each other. A contact within `reach_m` of
    the receptacle's point is the ports meeting; farther, the hulls. The defaults are
    assumptions, for a lab to replace with its mechanism's."""

    lateral_m: float = 0.02
    misalignment_rad: float = 0.035
    closing_speed_m_s: float = 0.03
    yaw_rate_rad_s: float = 0.035
    reach_m: float = 0.06

    def __post_init__(self) -> None:
        _check(self, dict.fromkeys(self.__dataclass_fields__, _positive))


@dataclass(frozen=True)
class BodyParams:
    """Rigid body of the whole stack (the reaction wheel's inertia included); `radius_m`
    bounds its footprint (the floor's margins keep it on the floor); its collision
    outline, docking ports and capture envelope (`ff_gym.scene`)."""

    mass_kg: float
    yaw_inertia_kg_m2: float
    radius_m: float
    outline: OutlineParams = OutlineParams()
    ports: tuple[PortParams, ...] = ()
    capture: CaptureEnvelope = CaptureEnvelope()

    def __post_init__(self) -> None:
        _check(self, dict.fromkeys(("mass_kg", "yaw_inertia_kg_m2", "radius_m"), _positive))
        reach = max((math.hypot(x, y) for x, y in self.outline.vertices_m), default=0.0)
        if reach > self.radius_m * (1 + 1e-12):
            raise ParameterError(
                f"outline.vertices_m: a corner {reach:g} m from the centre lies past "
                f"radius_m = {self.radius_m:g} m"
            )


TIMING_LIMITS = ("min_on_time_s", "max_on_time_s", "min_off_time_s")  # keys of [thrusters]


@dataclass(frozen=True)
class ThrusterUnit:
    """One valve: unit force direction and mount point, body frame (m)."""

    direction: tuple[float, float]
    mount_point: tuple[float, float]

    def __post_init__(self) -> None:
        norm = math.hypot(*self.direction)
        if norm == 0:
            raise ParameterError("direction: must not be the zero vector")
        if abs(norm - 1.0) > 1e-6:
            raise ParameterError(f"direction: must be a unit vector (norm is {norm:.6g})")

    @property
    def torque_arm_m(self) -> float:
        """Yaw torque per newton of thrust: mount_point x direction (m)."""
        (px, py), (dx, dy) = self.mount_point, self.direction
        return px * dy - py * dx


@dataclass(frozen=True)
class ThrusterParams:
    """Cold-gas valves: nominal thrust, its spread between valves, pulse decay, geometry,
    and what a calibration measured (both optional in the file):

    - ``valve_thrust_n``: each valve's own thrust (N), one per unit; empty: every valve
      gives ``nominal_thrust_n``. The plants, the planner and the followers use it; the
      spread (``thrust_spread_n``, when the env draws it) is drawn around it.
    - ``valve_delay_s``: from the command's slot start to the valve's thrust (s), which the
      plants apply and the reference stack's estimator accounts for.

    and the valves' timing limits (each optional; absent: no limit beyond the valve slot),
    whole numbers of valve slots (checked by `PlatformParams`), which the simulated plants
    enforce (`ff_gym.valve_timing`):

    - ``min_on_time_s``: shortest opening (s), to reach nominal thrust;
    - ``max_on_time_s``: longest opening at nominal thrust (s), not shorter than the
      minimum;
    - ``min_off_time_s``: shortest pause between two openings of a valve (s).
    """

    nominal_thrust_n: float
    thrust_spread_n: float
    decay_hold_s: float
    decay_time_constant_s: float
    decay_floor_fraction: float
    units: tuple[ThrusterUnit, ...]
    valve_thrust_n: tuple[float, ...] = ()
    valve_delay_s: float = 0.0
    min_on_time_s: float | None = None
    max_on_time_s: float | None = None
    min_off_time_s: float | None = None

    def __post_init__(self) -> None:
        _check(
            self,
            {
                "nominal_thrust_n": _positive,
                "thrust_spread_n": _non_negative,
                "decay_hold_s": _non_negative,
                "decay_time_constant_s": _positive,
                "decay_floor_fraction": _fraction,
                "units": lambda units: None if units else "must list at least one thruster",
                "valve_thrust_n": lambda thrusts: (
                    None
                    if not thrusts or (len(thrusts) == len(self.units) and min(thrusts) >= 0)
                    else f"must be empty or {len(self.units)} thrusts >= 0 N, one per unit"
                ),
                "valve_delay_s": _non_negative,
                **dict.fromkeys(TIMING_LIMITS, _absent_or_positive),
            },
        )
        shortest, longest = self.min_on_time_s, self.max_on_time_s
        if shortest is not None and longest is not None and longest < shortest:
            raise ParameterError(
                f"max_on_time_s: {longest:g} s is shorter than min_on_time_s ({shortest:g} s)"
            )

    @property
    def timing_limits_s(self) -> dict[str, float]:
        """The timing limits the file gives (s), by key; empty: none."""
        limits = {name: getattr(self, name) for name in TIMING_LIMITS}
        return {name: value for name, value in limits.items() if value is not None}

    @property
    def count(self) -> int:
        return len(self.units)

    @property
    def thrust_per_valve_n(self) -> tuple[float, ...]:
        """Each valve's thrust (N): ``valve_thrust_n``, or the nominal thrust for all."""
        return self.valve_thrust_n or (self.nominal_thrust_n,) * self.count


@dataclass(frozen=True)
class WheelParams:
    """Reaction wheel: inertia, motor torque limit, rated speed, start speed, friction."""

    inertia_kg_m2: float
    torque_limit_nm: float
    rated_speed_rad_s: float
    start_speed_rad_s: float
    viscous_friction_nm_s_per_rad: float
    coulomb_friction_nm: float
    stiction_speed_rad_s: float

    def __post_init__(self) -> None:
        _check(
            self,
            {
                "inertia_kg_m2": _positive,
                "torque_limit_nm": _positive,
                "rated_speed_rad_s": _positive,
                "start_speed_rad_s": lambda w: (
                    None
                    if abs(w) <= self.rated_speed_rad_s
                    else "must not exceed rated_speed_rad_s in magnitude"
                ),
                "viscous_friction_nm_s_per_rad": _non_negative,
                "coulomb_friction_nm": _non_negative,
                "stiction_speed_rad_s": _non_negative,
            },
        )


@dataclass(frozen=True)
class RateParams:
    """Loop rates: physics/sensors/estimation, and the valve slot rate."""

    physics_hz: float
    valve_hz: float

    def __post_init__(self) -> None:
        _check(self, dict.fromkeys(("physics_hz", "valve_hz"), _positive))
        steps = self.physics_hz / self.valve_hz
        if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
            raise ParameterError("valve_hz: physics_hz must be a whole multiple of valve_hz")

    @property
    def physics_dt_s(self) -> float:
        return 1.0 / self.physics_hz

    @property
    def steps_per_valve_slot(self) -> int:
        return round(self.physics_hz / self.valve_hz)


@dataclass(frozen=True)
class FloorParams:
    """Flat floor: size (centred on the origin), the start box of random starts (its half
    sides, m: x ~ U[-a, a], y ~ U[-b, b]), unevenness, default random heightmap."""

    size_m: tuple[float, float]
    start_half_extent_m: tuple[float, float]
    max_slope: float
    tilt: tuple[float, float]
    grid_spacing_m: float
    correlation_length_m: float
    gravity_m_s2: float

    def __post_init__(self) -> None:
        _check(
            self,
            {
                "size_m": lambda s: None if min(s) > 0 else "both sides must be positive",
                "start_half_extent_m": lambda s: (
                    None if min(s) > 0 else "both half sides must be positive"
                ),
                "max_slope": _non_negative,
                "tilt": lambda t: (
                    None
                    if math.hypot(*t) <= self.max_slope
                    else "its magnitude must not exceed max_slope"
                ),
                "grid_spacing_m": _positive,
                "correlation_length_m": _positive,
                "gravity_m_s2": _positive,
            },
        )

    def fence_m(self, radius_m: float) -> tuple[float, float]:
        """Largest |x|, |y| (m) of a centre whose rim of `radius_m` is still on the floor."""
        return self.size_m[0] / 2 - radius_m, self.size_m[1] / 2 - radius_m


@dataclass(frozen=True)
class OutageParams:
    """A scheduled motion-capture outage: no pose is captured from `start_s` (s since
    reset) for `duration_s` (s)."""

    start_s: float
    duration_s: float

    def __post_init__(self) -> None:
        _check(self, {"start_s": _non_negative, "duration_s": _positive})


@dataclass(frozen=True)
class OcclusionZone:
    """A rectangle of the floor (world frame, m) where the motion capture cannot see a
    body: no pose is captured while the body's centre lies within `min_m` .. `max_m`."""

    min_m: tuple[float, float]
    max_m: tuple[float, float]

    def __post_init__(self) -> None:
        if not all(low < high for low, high in zip(self.min_m, self.max_m)):
            raise ParameterError("max_m: must exceed min_m on both axes")


@dataclass(frozen=True)
class PoseParams:
    """When the motion capture delivers a pose (its noise: the ``pose_*_variance`` keys of
    the sensors table): captures at `rate_hz` (a divisor of ``rates.physics_hz``), each
    delivered `latency_s` later (whole physics steps), lost with `dropout_probability`,
    and none during an outage or with the body inside an occlusion zone.
    `hold_position_std_m` (m, > 0; None: no bound): the position standard deviation past
    which the reference stack holds until a pose brings its estimate back under it."""

    rate_hz: float
    latency_s: float = 0.0
    dropout_probability: float = 0.0
    outages: tuple[OutageParams, ...] = ()
    occlusion_zones: tuple[OcclusionZone, ...] = ()
    hold_position_std_m: float | None = None

    def __post_init__(self) -> None:
        _check(
            self,
            {
                "rate_hz": _positive,
                "latency_s": _non_negative,
                "dropout_probability": lambda p: None if 0 <= p < 1 else "must lie in [0, 1)",
                "hold_position_std_m": lambda h: None if h is None or h > 0 else "must be > 0",
            },
        )


class InertialFigures(typing.NamedTuple):
    """An IMU channel's error figures in its own unit u (rad/s or m/s^2): white-noise
    density (u/sqrt(Hz)), bias random walk (u/sqrt(s)), the bound of the turn-on bias
    (u) and the measurement range (u)."""

    noise_density: float
    bias_random_walk: float
    turn_on_bias_bound: float
    range: float


@dataclass(frozen=True)
class InertialChannelParams:
    """What both IMU channels share: the sample rate (Hz, a divisor of
    ``rates.physics_hz``), the latency (s, whole physics steps), and the bounds of two
    draws made per episode: the scale-factor error (a fraction) and the misalignment of
    each sensing axis (rad). Each channel adds its figures (`InertialFigures`) under
    keys that name its unit, `_figure_keys`, in the order of `InertialFigures`."""

    rate_hz: float
    latency_s: float
    scale_factor_bound: float
    misalignment_bound_rad: float
    _figure_keys: typing.ClassVar[tuple[str, ...]] = ()

    def __post_init__(self) -> None:
        _check(
            self,
            {
                "rate_hz": _positive,
                "latency_s": _non_negative,
                "scale_factor_bound": lambda s: None if 0 <= s < 1 else "must lie in [0, 1)",
                "misalignment_bound_rad": lambda m: (
                    None if 0 <= m <= math.pi / 4 else "must lie in [0, pi/4]"
                ),
                **dict.fromkeys(self._figure_keys[:3], _non_negative),
                **dict.fromkeys(self._figure_keys[3:], _positive),
            },
        )

    @property
    def figures(self) -> InertialFigures:
        """The channel's error figures, in its own unit."""
        return InertialFigures(*(getattr(self, key) for key in self._figure_keys))


@dataclass(frozen=True)
class GyroParams(InertialChannelParams):
    """The gyro about the body's z axis (yaw rate); figures in rad/s."""

    noise_density_rad_s_per_sqrt_hz: float
    bias_random_walk_rad_s_per_sqrt_s: float
    turn_on_bias_bound_rad_s: float
    range_rad_s: float
    _figure_keys = (
        "noise_density_rad_s_per_sqrt_hz",
        "bias_random_walk_rad_s_per_sqrt_s",
        "turn_on_bias_bound_rad_s",
        "range_rad_s",
    )


@dataclass(frozen=True)
class AccelerometerParams(InertialChannelParams):
    """The accelerometer's body x and y axes (specific force); figures in m/s^2, the same
    for both axes (each axis draws its own errors)."""

    noise_density_m_s2_per_sqrt_hz: float
    bias_random_walk_m_s2_per_sqrt_s: float
    turn_on_bias_bound_m_s2: float
    range_m_s2: float
    _figure_keys = (
        "noise_density_m_s2_per_sqrt_hz",
        "bias_random_walk_m_s2_per_sqrt_s",
        "turn_on_bias_bound_m_s2",
        "range_m_s2",
    )


@dataclass(frozen=True)
class ImuParams:
    """An IMU at the body's centre (`ff_gym.imu`): its gyro and accelerometer."""

    gyro: GyroParams
    accelerometer: AccelerometerParams


@dataclass(frozen=True)
class SensorParams:
    """Measurement noise variances of the motion capture and the wheel encoder; optional
    tables: ``pose``, when the motion capture delivers (absent: every physics step, as
    the env's sensor options say), and ``imu`` (absent: none)."""

    pose_position_variance_m2: float
    pose_yaw_variance_rad2: float
    wheel_speed_variance_rad2_s2: float
    pose: PoseParams | None = None
    imu: ImuParams | None = None

    def __post_init__(self) -> None:
        names = (
            "pose_position_variance_m2",
            "pose_yaw_variance_rad2",
            "wheel_speed_variance_rad2_s2",
        )
        _check(self, dict.fromkeys(names, _non_negative))

    def timed(self) -> dict[str, PoseParams | InertialChannelParams]:
        """The tables that give a rate and a latency, by key (under ``sensors``)."""
        timed: dict[str, PoseParams | InertialChannelParams] = {}
        if self.pose is not None:
            timed["pose"] = self.pose
        if self.imu is not None:
            timed["imu.gyro"] = self.imu.gyro
            timed["imu.accelerometer"] = self.imu.accelerometer
        return timed


@dataclass(frozen=True)
class PlatformParams:
    """Everything that describes one floating platform and its floor."""

    name: str
    body: BodyParams
    thrusters: ThrusterParams
    wheel: WheelParams
    rates: RateParams
    floor: FloorParams
    sensors: SensorParams

    def __post_init__(self) -> None:
        """A start anywhere in the floor's start box keeps the platform's rim on the floor;
        each valve timing limit is a whole number of valve slots; each sensor table's rate
        divides the physics rate and its latency is whole physics steps."""
        slot_s = 1.0 / self.rates.valve_hz
        for name, limit_s in self.thrusters.timing_limits_s.items():
            slots = limit_s / slot_s
            if round(slots) < 1 or not _whole(slots):
                raise ParameterError(
                    f"thrusters.{name}: {limit_s:g} s is not a whole number of valve slots "
                    f"({slot_s:g} s each at rates.valve_hz = {self.rates.valve_hz:g})"
                )
        rates = self.rates
        for key, table in self.sensors.timed().items():
            steps = rates.physics_hz / table.rate_hz
            if round(steps) < 1 or not _whole(steps):
                raise ParameterError(
                    f"sensors.{key}.rate_hz: {table.rate_hz:g} Hz does not divide "
                    f"rates.physics_hz ({rates.physics_hz:g} Hz)"
                )
            if not _whole(table.latency_s / rates.physics_dt_s):
                raise ParameterError(
                    f"sensors.{key}.latency_s: {table.latency_s:g} s is not a whole number of "
                    f"physics steps ({rates.physics_dt_s:g} s each)"
                )
        radius = self.body.radius_m
        for axis, half, size in zip("xy", self.floor.start_half_extent_m, self.floor.size_m):
            if half + radius > size / 2:
                raise ParameterError(
                    f"floor.start_half_extent_m: a start at {axis} = +-{half:g} m puts the "
                    f"platform's rim (radius {radius:g} m) off the {size:g} m floor"
                )


def _whole(value: float) -> bool:
    """Whether `value` is a whole number (to 1e-9 of its size)."""
    return abs(value - round(value)) <= 1e-9 * max(abs(value), 1.0)


def load_platform(
    path: str | Path | None = None, overrides: dict[str, Any] | None = None
) -> PlatformParams:
    """Read a platform TOML file (default: REACSA) and apply dotted-key overrides."""
    path = Path(path) if path is not None else DEFAULT_PLATFORM_FILE
    return load_dataclass(PlatformParams, path, overrides, "platform file")


def load_dataclass(
    cls: type, path: Path, overrides: dict[str, Any] | None = None, what: str = "file"
) -> Any:
    """Build the frozen dataclass `cls` from a TOML file, with dotted-key overrides.

    Every key is required unless its field has a default, and unknown keys are refused;
    each error is a `ParameterError` that starts with the dotted key path. Fields may be
    floats, ints, bools, strings, tuples of those, nested dataclasses (TOML tables), or
    ``dict[str, X]`` (a table whose keys are the file's own, each value an X).
    """
    try:
        table = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ParameterError(f"{what} not found: {path}") from None
    except tomllib.TOMLDecodeError as error:
        raise ParameterError(f"{path}: not valid TOML ({error})") from None
    for dotted_key, value in (overrides or {}).items():
        _set_dotted(table, dotted_key, value)
    return _build(cls, table, "")


def _set_dotted(table: dict[str, Any], dotted_key: str, value: Any) -> None:
    *parents, leaf = dotted_key.split(".")
    node = table
    for part in parents:
        if not isinstance(node.get(part), dict):
            raise ParameterError(f"{dotted_key}: no such section {part!r} to override")
        node = node[part]
    node[leaf] = value  # a key the dataclass does not know is refused by `_build`


def _build(cls: type, table: Any, path: str) -> Any:
    """Build dataclass `cls` from a TOML table, naming the key path in every error."""
    if not isinstance(table, dict):
        raise ParameterError(f"{path or 'platform'}: must be a table")
    hints = typing.get_type_hints(cls)
    names = [field.name for field in dataclasses.fields(cls)]
    unknown = sorted(set(table) - set(names))
    if unknown:
        raise ParameterError(f"{_join(path, unknown[0])}: unknown key")
    optional = {
        field.name
        for field in dataclasses.fields(cls)
        if field.default is not dataclasses.MISSING
        or field.default_factory is not dataclasses.MISSING
    }
    values = {}
    for name in names:
        key = _join(path, name)
        if name not in table:
            if name in optional:
                continue
            raise ParameterError(f"{key}: missing")
        values[name] = _convert(hints[name], table[name], key)
    try:
        return cls(**values)
    except ParameterError as error:
        raise ParameterError(f"{_join(path, str(error))}") from None


def _convert(hint: Any, value: Any, key: str) -> Any:
    if isinstance(hint, types.UnionType):  # ``X | None``: an optional key
        (given,) = (arg for arg in typing.get_args(hint) if arg is not type(None))
        return None if value is None else _convert(given, value, key)
    if dataclasses.is_dataclass(hint):
        return _build(hint, value, key)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f"{key}: must be a number, not {type(value).__name__}")
        if not math.isfinite(value):
            raise ParameterError(f"{key}: must be finite")
        return float(value)
    if hint is bool:
        if not isinstance(value, bool):
            raise ParameterError(f"{key}: must be true or false, not {type(value).__name__}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(f"{key}: must be an integer, not {type(value).__name__}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ParameterError(f"{key}: must be a string, not {type(value).__name__}")
        return value
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is dict:  # a table of the user's own keys
        if not isinstance(value, dict):
            raise ParameterError(f"{key}: must be a table, not {type(value).__name__}")
        return {name: _convert(args[1], item, _join(key, name)) for name, item in value.items()}
    if origin is tuple:
        if not isinstance(value, list):
            raise ParameterError(f"{key}: must be an array, not {type(value).__name__}")
        if args[-1] is Ellipsis:
            return tuple(_convert(args[0], item, f"{key}[{i}]") for i, item in enumerate(value))
        if len(value) != len(args):
            raise ParameterError(f"{key}: must have {len(args)} entries, not {len(value)}")
        return tuple(
            _convert(a, item, f"{key}[{i}]") for i, (a, item) in enumerate(zip(args, value))
        )
    raise TypeError(f"unsupported parameter type {hint!r} for {key}")  # a bug in this module


def _join(path: str, name: str) -> str:
    return f"{path}.{name}" if path else name


def platform_toml(params: PlatformParams, header: str = "") -> str:
    """`params` as a platform file that `load_platform` reads back to the same values
    (floats written exactly); `header` lines become comments at the top."""
    lines = [f"# {line}".rstrip() for line in header.splitlines()]
    tables: list[tuple[str, Any]] = []
    for field in dataclasses.fields(params):
        value = getattr(params, field.name)
        if dataclasses.is_dataclass(value):
            tables.append((field.name, value))
        else:
            lines.append(f"{field.name} = {_toml_value(value)}")
    for name, table in tables:
        lines += ["", f"[{name}]"]
        hints = typing.get_type_hints(type(table))
        for field in dataclasses.fields(table):
            value = getattr(table, field.name)
            if value is None or (_of_tables(hints[field.name]) and value == field.default):
                continue  # an optional key, table or array of tables the file leaves out
            if isinstance(value, tuple) and value and dataclasses.is_dataclass(value[0]):
                lines.append(f"{field.name} = [")
                lines += [f"  {_toml_value(item)}," for item in value]
                lines.append("]")
            else:
                lines.append(f"{field.name} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


def _of_tables(hint: Any) -> bool:
    """Whether a field of type `hint` is a table or an array of tables in the file."""
    if dataclasses.is_dataclass(hint):
        return True
    args = typing.get_args(hint)
    return typing.get_origin(hint) is tuple and bool(args) and dataclasses.is_dataclass(args[0])


def _toml_value(value: Any) -> str:
    if dataclasses.is_dataclass(value):
        items = (
            f"{f.name} = {_toml_value(getattr(value, f.name))}"
            for f in dataclasses.fields(value)
            if getattr(value, f.name) is not None  # an optional key the file leaves out
        )
        return "{ " + ", ".join(items) + " }"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, float):
        return repr(float(value))  # numpy floats too
    if isinstance(value, tuple):
        return "[" + ", ".join(_toml_value(item) for item in value) + "]"
    return str(value)
