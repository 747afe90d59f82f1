"""From continuous thrust commands to binary valve pulses: the paper's Sigma-Delta modulator.

The follower asks for a continuous thrust per valve, which may be negative. Two steps turn
that into valve states for one valve slot (1 / valve_hz; 100 ms on REACSA):

1. `ThrustRedistribution` (`redistribute_negative_thrust` with the platform's geometry): a
   valve cannot push negatively, but other valves give exactly that wrench. A co-located
   opposite valve (same mount point, opposite direction, found by `opposing_valve_pairs`)
   gives it alone: each pair's commands (fa, fb) become (max(fa - fb, 0), max(fb - fa, 0)),
   the same net wrench, and no propellant spent on two valves that cancel. A valve without
   one moves its negative command to its substitute: the non-negative thrusts of the other
   valves with minus its wrench and the least total thrust (`nonnegative_thrusts`). Only a
   valve whose opposite wrench no other valves can give has its negative command dropped.
2. `SigmaDeltaModulator.step`: per valve, integrate desired minus delivered impulse and open
   the valve for the slot when the integral reaches the firing threshold (paper, sec. III-B).

Where the platform file gives valve timing limits (`ff_gym.valve_timing`), both modulators
plan only legal pulse trains: each keeps its valves' timing state (`PlannedValves`), takes
a valve the rule holds open or closed at the slot as fixed, chooses among the free ones
only, and counts as delivered what it fires. Without limits they are the paper's (and the
wrench modulator's) as before, bit for bit.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

from ff_gym.model import PlatformModel
from ff_gym.params import PlatformParams
from ff_gym.valve_timing import PlannedValves, TimingSlots

GEOMETRY_TOLERANCE = 1e-9  # m for mount points, unit force directions, relative wrench residual


def opposing_valve_pairs(params: PlatformParams) -> tuple[tuple[int, int], ...]:
    """Pairs (a, b), a < b, of valves at the same mount point pushing in opposite directions.

    Read from the thruster geometry; each valve is in at most one pair (REACSA:
    (0, 1), (2, 3), (4, 5), (6, 7)).
    """
    units = params.thrusters.units
    pairs: list[tuple[int, int]] = []
    paired: set[int] = set()
    for a, unit_a in enumerate(units):
        for b in range(a + 1, len(units)):
            unit_b = units[b]
            same_mount = all(
                math.isclose(p, q, abs_tol=GEOMETRY_TOLERANCE)
                for p, q in zip(unit_a.mount_point, unit_b.mount_point)
            )
            opposite = all(
                math.isclose(p, -q, abs_tol=GEOMETRY_TOLERANCE)
                for p, q in zip(unit_a.direction, unit_b.direction)
            )
            if same_mount and opposite and not {a, b} & paired:
                pairs.append((a, b))
                paired.update((a, b))
    return tuple(pairs)


def nonnegative_thrusts(
    wrench_matrix: np.ndarray, wrench: Sequence[float] | np.ndarray
) -> np.ndarray | None:
    """Valve thrusts t >= 0 (N) with body wrench ``wrench_matrix @ t == wrench`` and the
    least total thrust, or None when no non-negative thrusts give it (a linear program).

    `wrench_matrix` is (3, n), body wrench [Fx, Fy, Tz] (N, N, N m) per newton of each valve.
    """
    matrix = np.asarray(wrench_matrix, dtype=float)
    target = np.asarray(wrench, dtype=float)
    result = linprog(np.ones(matrix.shape[1]), A_eq=matrix, b_eq=target, bounds=(0.0, None))
    if result.status != 0:
        return None
    thrusts = np.maximum(result.x, 0.0)
    scale = 1.0 + float(np.max(np.abs(target)))
    if np.max(np.abs(matrix @ thrusts - target)) > GEOMETRY_TOLERANCE * scale:
        return None
    return thrusts


def redistribute_negative_thrust(
    thrust_n: Sequence[float] | np.ndarray,
    pairs: Sequence[tuple[int, int]],
    substitutes: Sequence[tuple[int, Sequence[float]]] = (),
) -> np.ndarray:
    """Non-negative valve thrusts (N) with the same body wrench as the signed `thrust_n`.

    First each ``(valve, per_newton)`` of `substitutes` with a negative command f moves it
    to the other valves: the valve's command becomes 0 and valve j gains -f * per_newton[j]
    (per_newton >= 0 with minus the valve's wrench, so the wrench is kept). Then per
    opposing pair (a, b): (fa, fb) -> (max(fa - fb, 0), max(fb - fa, 0)), exactly the same
    wrench. Negatives left on valves outside both clip to 0 (that wrench is lost).
    """
    thrust = np.asarray(thrust_n, dtype=float)
    if thrust.ndim != 1:
        raise ValueError(f"thrust_n: must be one-dimensional, got shape {thrust.shape}")
    values = thrust.tolist()  # plain floats: several times faster than numpy scalars
    if not all(map(math.isfinite, values)):
        raise ValueError("thrust_n: must be finite (got NaN or inf)")
    for valve, per_newton in substitutes:
        if not 0 <= valve < len(values) or len(per_newton) != len(values):
            raise ValueError(f"substitutes: valve {valve} is not one of {len(values)} valves")
        owed = -values[valve]
        if owed > 0.0:
            values[valve] = 0.0
            for other, share in enumerate(per_newton):
                if share:
                    values[other] += owed * share
    for a, b in pairs:
        if not (0 <= a < len(values) and 0 <= b < len(values)) or a == b:
            raise ValueError(f"pairs: ({a}, {b}) is not a pair of the {len(values)} valves")
        net = values[a] - values[b]
        values[a], values[b] = (net, 0.0) if net > 0.0 else (0.0, -net)
    return np.array([value if value > 0.0 else 0.0 for value in values])


@dataclass(frozen=True)
class ThrustRedistribution:
    """`redistribute_negative_thrust` with one platform's ``pairs`` and ``substitutes``.

    ``pairs`` are its co-located opposite valves (`opposing_valve_pairs`); ``substitutes``
    give, for each other valve whose opposite wrench the remaining valves can give,
    ``(valve, per_newton)``: the least-total non-negative thrusts (per newton of the
    valve, one per valve) with minus its wrench (`nonnegative_thrusts`). On REACSA every
    valve is paired and there are no substitutes. Call it with signed thrusts (N).
    """

    pairs: tuple[tuple[int, int], ...]
    substitutes: tuple[tuple[int, tuple[float, ...]], ...] = ()

    @classmethod
    def for_platform(cls, params: PlatformParams) -> ThrustRedistribution:
        """Pairs and substitutes from the platform's thruster geometry."""
        pairs = opposing_valve_pairs(params)
        paired = {valve for pair in pairs for valve in pair}
        wrench = PlatformModel(params).body_wrench_matrix[:, 1:]
        substitutes = []
        for valve in range(wrench.shape[1]):
            if valve in paired:
                continue
            others = wrench.copy()
            others[:, valve] = 0.0
            per_newton = nonnegative_thrusts(others, -wrench[:, valve])
            if per_newton is not None:
                substitutes.append((valve, tuple(per_newton.tolist())))
        return cls(pairs, tuple(substitutes))

    def __call__(self, thrust_n: Sequence[float] | np.ndarray) -> np.ndarray:
        """Non-negative thrusts (N) with the body wrench of the signed `thrust_n`."""
        return redistribute_negative_thrust(thrust_n, self.pairs, self.substitutes)


MAX_SEARCHED_VALVES = 12  # 2^n valve sets are searched: 4096 at most


def valve_sets(thrust_n: np.ndarray) -> np.ndarray:
    """Every set of the valves of `thrust_n` (N, (n,)) that opens none of zero thrust,
    bool (sets, n), the empty set first; ValueError beyond `MAX_SEARCHED_VALVES` valves."""
    count = len(thrust_n)
    if not 1 <= count <= MAX_SEARCHED_VALVES:
        raise ValueError(f"1 to {MAX_SEARCHED_VALVES} valves (2^n sets are searched), got {count}")
    sets = (np.arange(2**count)[:, None] >> np.arange(count)) & 1 == 1
    return sets[~(sets & (np.asarray(thrust_n) == 0)).any(axis=1)]


def valve_thrusts(valve_thrust_n: float | Sequence[float] | np.ndarray, count: int) -> np.ndarray:
    """Each valve's thrust (N, (count,)): one number for all `count` valves, or one per
    valve; ValueError unless each is finite and >= 0 and one at least is positive."""
    try:
        thrust = np.broadcast_to(np.asarray(valve_thrust_n, dtype=float), (count,))
    except (TypeError, ValueError):
        thrust = None
    if thrust is None or not (
        np.all(np.isfinite(thrust)) and thrust.min() >= 0 and thrust.max() > 0
    ):
        raise ValueError(
            f"valve_thrust_n: must be one thrust for all valves or one for each of the {count}, "
            f"each finite and >= 0 N, at least one positive; got {valve_thrust_n!r}"
        )
    return thrust.copy()


class SigmaDeltaModulator:
    """Per-valve Sigma-Delta modulation of thrust (N) into one on/off state per valve slot.

    Each slot, valve i's integrator w_i (N s, desired minus delivered impulse) gains the
    slot's desired impulse f_i * slot_s; when w_i >= threshold_fraction * epsilon_i the
    valve opens for the slot and w_i loses one pulse (the paper: one pulse resets the
    integrator), epsilon_i = F_i * slot_s, F_i the valve's thrust (``valve_thrust_n``: one
    number for all valves or one per valve; the platform file's ``thrust_per_valve_n`` in
    `for_platform`). Desired thrust above F_i is clipped to F_i: a valve cannot deliver
    more, and the integrator then cannot wind up. A valve with F_i = 0 never opens.

    With inputs in [0, F_i], w_i stays in [(threshold_fraction - 1) epsilon_i,
    threshold_fraction * epsilon_i): the delivered impulse never differs from the desired one
    by more than a pulse. The default is the paper's: fire at one full pulse
    (threshold_fraction = 1), so delivery lags by up to a pulse, half a pulse on average.
    A threshold of 0.5 rounds instead (the error stays within half a pulse either way, no
    mean lag); in the closed loop of `baselines.policies.reference` it spent more valve
    time than the paper's threshold (weight search in `baselines.control.tvlqr.TVLQRWeights`).
    Delivered impulse is taken to be F_i; thrust spread and decay are left to the closed
    loop, the valve delay to the estimator.

    With ``timing`` (the file's limits in slots; `for_platform` reads them) a valve the
    rule holds open at the slot fires and one it holds closed does not, whatever its
    integrator (valve by valve, the nearest legal state is the best one:
    `ff_gym.valve_timing.legal_valves`), and w_i loses a pulse exactly when the valve
    fires: an impulse a limit withholds stays owed (w_i may then exceed the threshold by
    the pulses withheld), one it forces is paid back later. The pulse bound above holds
    only while no limit binds.
    """

    def __init__(
        self,
        valve_count: int,
        valve_thrust_n: float | Sequence[float] | np.ndarray,
        slot_s: float,
        threshold_fraction: float = 1.0,
        wrench_matrix: np.ndarray | None = None,
        timing: TimingSlots | None = None,
    ):
        if not isinstance(valve_count, numbers.Integral) or valve_count < 1:
            raise ValueError(f"valve_count: must be a positive integer, got {valve_count!r}")
        thrust = valve_thrusts(valve_thrust_n, int(valve_count))
        if not (isinstance(slot_s, numbers.Real) and math.isfinite(slot_s) and slot_s > 0):
            raise ValueError(f"slot_s: must be positive and finite, got {slot_s!r}")
        if not (isinstance(threshold_fraction, numbers.Real) and 0 < threshold_fraction <= 1):
            raise ValueError(f"threshold_fraction: must lie in (0, 1], got {threshold_fraction!r}")
        self._valve_count = int(valve_count)
        self._slot_s = float(slot_s)
        self._threshold_fraction = float(threshold_fraction)
        self._thrust_n = thrust.tolist()
        self._pulses_n_s = (thrust * self._slot_s).tolist()
        self._thresholds_n_s = [
            self._threshold_fraction * pulse if pulse > 0 else math.inf  # never fires
            for pulse in self._pulses_n_s
        ]
        self._integrators = [0.0] * self._valve_count
        self._wrench_matrix = wrench_matrix
        self._planned = None if timing is None else PlannedValves(timing, self._valve_count)

    @classmethod
    def for_platform(
        cls, params: PlatformParams, threshold_fraction: float = 1.0
    ) -> SigmaDeltaModulator:
        """A modulator with the platform's valve count, each valve's thrust
        (``thrust_per_valve_n``), valve slot, body wrench matrix (for
        `owed_wrench_n_s`) and valve timing limits (none where the file gives none)."""
        return cls(
            params.thrusters.count,
            params.thrusters.thrust_per_valve_n,
            1.0 / params.rates.valve_hz,
            threshold_fraction,
            PlatformModel(params).body_wrench_matrix[:, 1:],
            TimingSlots.of(params),
        )

    @property
    def pulse_impulses_n_s(self) -> tuple[float, ...]:
        """epsilon_i: the impulse (N s) of each valve open for one slot at its thrust."""
        return tuple(self._pulses_n_s)

    @property
    def threshold_fraction(self) -> float:
        return self._threshold_fraction

    @property
    def integrators(self) -> tuple[float, ...]:
        """Desired minus delivered impulse (N s) per valve, after the last step."""
        return tuple(self._integrators)

    @property
    def owed_wrench_n_s(self) -> np.ndarray:
        """Desired minus delivered body wrench impulse [Fx, Fy, Tz] after the last step:
        the integrators through the body wrench matrix (needs ``wrench_matrix``)."""
        if self._wrench_matrix is None:
            raise ValueError("owed_wrench_n_s needs the modulator's wrench_matrix")
        return self._wrench_matrix @ np.asarray(self._integrators)

    def reset(self) -> None:
        """Zero every integrator, every valve closed long enough to open (a new run)."""
        self._integrators = [0.0] * self._valve_count
        if self._planned is not None:
            self._planned.reset()

    def step(self, thrust_n: Sequence[float] | np.ndarray) -> tuple[bool, ...]:
        """Valve states for this slot from the desired thrust per valve (N, >= 0, held).

        Call once per slot with the thrust sampled at the slot's start, after
        `redistribute_negative_thrust`. Returns True for each valve to open (legal under
        the timing limits, if any).
        """
        demands = self._checked_demands(thrust_n)
        slot = self._slot_s
        owed = [
            w + min(demand, limit) * slot
            for w, demand, limit in zip(self._integrators, demands, self._thrust_n)
        ]
        opened = [w >= threshold for w, threshold in zip(owed, self._thresholds_n_s)]
        if self._planned is not None:  # per valve, the nearest legal state is the best
            opened = self._planned.latch(opened)
        self._integrators = [
            w - pulse if fire else w for w, fire, pulse in zip(owed, opened, self._pulses_n_s)
        ]
        return tuple(opened)

    def _checked_demands(self, thrust_n: Sequence[float] | np.ndarray) -> list[float]:
        values = thrust_n.tolist() if isinstance(thrust_n, np.ndarray) else list(thrust_n)
        if len(values) != self._valve_count:
            raise ValueError(f"thrust_n: must have {self._valve_count} entries, not {len(values)}")
        try:
            demands = [float(v) for v in values]
        except (TypeError, ValueError):
            raise ValueError("thrust_n: must be a sequence of numbers") from None
        for i, demand in enumerate(demands):
            if not 0.0 <= demand < math.inf:
                problem = "NaN" if demand != demand else f"{demand} (need finite, >= 0)"
                raise ValueError(f"thrust_n[{i}]: is {problem}")
        return demands


class WrenchModulator:
    """Valve states for one slot chosen jointly, in wrench space (an addition to the paper).

    Per-valve Sigma-Delta fires each valve on its own integrator, so two valves that should
    push together (a pure force from two mount points, their torques cancelling) often fire
    in different slots, and each lone pulse is a torque kick (on REACSA, 10 N at 0.35 m for
    0.1 s is 0.35 N m s, 0.7 s of the wheel's full torque). This modulator keeps one
    integrator of the body wrench impulse owed, w = [Fx, Fy, Tz] (N s, N s, N m s): each
    slot w gains the desired thrusts' wrench impulse and the valve set S (of all 2^n)
    minimizing

        |w - W_S|^2_M + pulse_price * sum_{i in S} |W_i|^2_M,    M = diag(1, 1, 1 / arm^2),

    opens and is subtracted (W_S the set's wrench impulse, W_i valve i's pulse at its thrust
    F_i, arm the torque arm that makes a newton-second and a newton-metre-second
    comparable). ``valve_thrust_n`` gives F_i: one number for all valves or one per valve
    (the platform file's ``thrust_per_valve_n`` in `for_platform`).
    A set fires once a fraction (1 + pulse_price) / 2 of its impulse is owed along its
    direction: ``pulse_price`` = 1 is the paper's threshold (a full pulse), near 0 it rounds
    (half a pulse); the default 0.5 fires at three quarters, which tracked best in the MPC's
    closed loop (docs/mpc.md). Two valves whose torques cancel fire together, as one pure
    force. Thrusts are clipped to [0, F_i] as in `SigmaDeltaModulator`, so a slot never
    asks for more than the valves give; a set with a valve of F_i = 0 is never opened.
    ``pulse_price`` must lie in (0, 1]: above 1 a set would wait for more than its own
    impulse, and at 0 a set and the same set plus a cancelling pair tie (propellant for no
    wrench).

    With ``timing`` (the file's limits in slots; `for_platform` reads them) the search runs
    over the legal sets only: each holds every valve the rule holds open and none it holds
    closed (there is always one: those it holds open), and w loses the impulse of the set
    that fires.
    """

    def __init__(
        self,
        wrench_matrix: np.ndarray,
        valve_thrust_n: float | Sequence[float] | np.ndarray,
        slot_s: float,
        arm_m: float,
        pulse_price: float = 0.5,
        timing: TimingSlots | None = None,
    ):
        wrench_matrix = np.asarray(wrench_matrix, dtype=float)
        if wrench_matrix.ndim != 2 or wrench_matrix.shape[0] != 3:
            raise ValueError(f"wrench_matrix: must be (3, n), got {wrench_matrix.shape}")
        count = wrench_matrix.shape[1]
        if not 1 <= count <= MAX_SEARCHED_VALVES:
            raise ValueError(
                f"wrench_matrix: 1 to {MAX_SEARCHED_VALVES} valves (2^n sets are searched), "
                f"got {count}"
            )
        thrust = valve_thrusts(valve_thrust_n, count)
        for name, value in (("slot_s", slot_s), ("arm_m", arm_m)):
            if not (isinstance(value, numbers.Real) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: must be positive and finite, got {value!r}")
        if not (isinstance(pulse_price, numbers.Real) and 0 < pulse_price <= 1):
            raise ValueError(f"pulse_price: must lie in (0, 1], got {pulse_price!r}")
        self._thrust_n, self._slot_s = thrust, float(slot_s)
        pulses = wrench_matrix.T * (thrust * self._slot_s)[:, None]  # W_i (n, 3)
        self._wrench_matrix = wrench_matrix
        self._sets = valve_sets(thrust)
        self._set_impulses = self._sets @ pulses
        self._metric = np.array([1.0, 1.0, 1.0 / arm_m**2])
        pulse_sizes = pulses**2 @ self._metric  # |W_i|^2_M
        self._set_prices = pulse_price * (self._sets @ pulse_sizes)
        self._owed = np.zeros(3)
        self._planned = None if timing is None else PlannedValves(timing, count)

    @classmethod
    def for_platform(cls, params: PlatformParams, pulse_price: float = 0.5) -> WrenchModulator:
        """The platform's valves (body wrench per newton), each valve's thrust
        (``thrust_per_valve_n``), slot, radius and valve timing limits (none where the
        file gives none)."""
        return cls(
            PlatformModel(params).body_wrench_matrix[:, 1:],
            params.thrusters.thrust_per_valve_n,
            1.0 / params.rates.valve_hz,
            params.body.radius_m,
            pulse_price,
            TimingSlots.of(params),
        )

    @property
    def owed_wrench_n_s(self) -> np.ndarray:
        """Desired minus delivered body wrench impulse [Fx, Fy, Tz] after the last step."""
        return self._owed.copy()

    def reset(self) -> None:
        """Zero the owed impulse, every valve closed long enough to open (a new run)."""
        self._owed = np.zeros(3)
        if self._planned is not None:
            self._planned.reset()

    def step(self, thrust_n: Sequence[float] | np.ndarray) -> tuple[bool, ...]:
        """Valve states for this slot from the desired thrust per valve (N, >= 0, held);
        legal under the timing limits, if any."""
        thrust = np.asarray(thrust_n, dtype=float)
        if thrust.shape != (self._sets.shape[1],):
            raise ValueError(
                f"thrust_n: must have shape ({self._sets.shape[1]},), got {thrust.shape}"
            )
        if not np.all(np.isfinite(thrust)) or np.any(thrust < 0):
            raise ValueError("thrust_n: must be finite and >= 0")
        desired = self._wrench_matrix @ np.minimum(thrust, self._thrust_n) * self._slot_s
        residuals = (self._owed + desired) - self._set_impulses
        costs = (residuals * residuals) @ self._metric + self._set_prices
        if self._planned is not None:
            must_open, may_open = self._planned.bounds()
            sets = self._sets
            illegal = (sets & ~may_open).any(axis=1) | (~sets & must_open).any(axis=1)
            costs[illegal] = np.inf
        best = int(np.argmin(costs))
        self._owed = residuals[best]
        opened = tuple(self._sets[best].tolist())
        if self._planned is not None:
            self._planned.latch(opened)
        return opened
