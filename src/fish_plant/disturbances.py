"""Disturbance injector of the plant: wave forces in the dynamics, ocean current in the kinematics.

Two signals leave this module, both pure functions of the simulation time ``t`` [s] and the
fish yaw ``psi`` [rad]:

* ``d_body`` = (Fx [N], Fy [N], Tz [N m]), the lumped disturbance wrench in the body frame. It
  enters the dynamics ``M v_dot + B(v) v = tau + d`` (Eq 3; the ``d`` that the NDO of Eq 9-10
  estimates).
* ``current_world`` = (vx, vy) [m/s], the ocean current ``v_f`` in the world (ENU) frame. It
  enters the kinematics ``eta_dot = J(eta) v + v_f`` (Eq 25).

The paper's Section 4 uses ``F = 5 sin t`` N per axis and ``v_f = 3`` m/s. NOTES.md
("Disturbance") shows both are far beyond what a 0.45 m fish with well under 1 N of thrust can
counter, so scenarios scale amplitudes relative to the fish's authority
(``FishParams.max_thrust``, ``FishParams.cruise_speed``); ``max_force_amplitude`` and
``max_current_speed`` give the upper bounds those ratio checks need.

Every component is zero before its ``onset`` [s] and from its optional ``until`` [s] on.
Randomised components draw from a seeded ``numpy.random.Generator`` and are pure functions of
``t``: the same seed and ``t`` give bit-identical values, whatever the order and number of calls.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from fish_msgs_py.errors import FishConfigError, NonFiniteError

SeedLike = int | np.random.SeedSequence

#: Frames a force component may be given in. "body": Eq 3's d directly (the paper's choice);
#: "world": a force fixed in ENU (e.g. waves from one direction), rotated into the body by psi.
FRAMES = ("body", "world")


# --- validation helpers: every message starts with the key so callers can prefix a place ------
def _finite(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        hint = ""
        if isinstance(value, str):
            hint = " (YAML 1.1 reads 1e-3 as text: write 1.0e-3)"
        raise FishConfigError(f"{key}={value!r} must be a finite number{hint}")
    out = float(value)
    if not math.isfinite(out):
        raise FishConfigError(f"{key}={value!r} must be a finite number (NaN and inf are not)")
    return out


def _nonneg(key: str, value: Any, what: str = "") -> float:
    out = _finite(key, value)
    if out < 0.0:
        hint = f" ({what})" if what else ""
        raise FishConfigError(f"{key}={value!r} is below the limit 0, must be >= 0{hint}")
    return out


def _positive(key: str, value: Any) -> float:
    out = _finite(key, value)
    if out <= 0.0:
        raise FishConfigError(f"{key}={value!r} is not above the limit 0, must be > 0")
    return out


def _vector(key: str, value: Any, n: int, nonneg: bool = False, what: str = "") -> np.ndarray:
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, (Sequence, np.ndarray)):
        raise FishConfigError(f"{key}={value!r} must be a list of {n} numbers")
    if len(value) != n:
        raise FishConfigError(f"{key}={value!r} must have exactly {n} entries, has {len(value)}")
    if nonneg:
        out = [_nonneg(f"{key}[{i}]", v, what) for i, v in enumerate(value)]
    else:
        out = [_finite(f"{key}[{i}]", v) for i, v in enumerate(value)]
    arr = np.array(out, dtype=float)
    arr.setflags(write=False)
    return arr


def _window(onset: Any, until: Any) -> tuple[float, float | None]:
    on = _nonneg("onset", onset, "time starts at 0 s")
    if until is None:
        return on, None
    end = _finite("until", until)
    if end <= on:
        raise FishConfigError(f"until={until!r} must be later than onset={on} s")
    return on, end


def _seed(key: str, value: Any) -> SeedLike:
    if isinstance(value, np.random.SeedSequence):
        return value
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise FishConfigError(f"{key}={value!r} must be an integer >= 0")
    if value < 0:
        raise FishConfigError(f"{key}={value!r} is below the limit 0, must be an integer >= 0")
    return int(value)


def _frame(value: Any) -> str:
    if value not in FRAMES:
        raise FishConfigError(f"frame={value!r} is not one of {list(FRAMES)}")
    return str(value)


def _check_time(t: float, psi: float = 0.0) -> None:
    if not (math.isfinite(t) and math.isfinite(psi)):
        raise NonFiniteError(f"disturbance evaluated at t={t!r}, psi={psi!r}; both must be finite")


# --- components ------------------------------------------------------------------------------
class DisturbanceComponent:
    """Base class: a force in the dynamics or a current in the kinematics, gated in time."""

    #: "force" (contributes to ``d_body``) or "current" (contributes to ``current_world``).
    kind: ClassVar[str] = ""
    onset: float
    until: float | None

    def active(self, t: float) -> bool:
        """True for onset <= t < until."""
        return t >= self.onset and (self.until is None or t < self.until)

    def force_body(self, t: float, psi: float) -> np.ndarray:
        """Body-frame wrench (Fx [N], Fy [N], Tz [N m]) at time t for yaw psi."""
        return np.zeros(3)

    def current_world(self, t: float) -> np.ndarray:
        """World-frame (ENU) current (vx, vy) [m/s] at time t."""
        return np.zeros(2)

    def max_force_amplitude(self) -> np.ndarray:
        """Per-axis upper bound of |d_body| (Fx [N], Fy [N], Tz [N m])."""
        return np.zeros(3)

    def max_current_speed(self) -> float:
        """Upper bound of |current_world| [m/s]."""
        return 0.0


class _ForceComponent(DisturbanceComponent):
    """A force given in the body frame or in the world frame (rotated into the body by psi)."""

    kind = "force"
    frame: str

    def _raw(self, t: float) -> np.ndarray:
        """The force in its own frame, for an active t."""
        raise NotImplementedError

    def _raw_bound(self) -> np.ndarray:
        """Per-axis upper bound of the force in its own frame."""
        raise NotImplementedError

    def force_body(self, t: float, psi: float) -> np.ndarray:
        if not self.active(t):
            return np.zeros(3)
        f = self._raw(t)
        if self.frame == "world":
            # body = R(psi)^T world, R the yaw rotation of Eq 1's J(eta); torque about z unchanged
            c, s = math.cos(psi), math.sin(psi)
            f = np.array([c * f[0] + s * f[1], -s * f[0] + c * f[1], f[2]])
        return f

    def max_force_amplitude(self) -> np.ndarray:
        b = self._raw_bound()
        if self.frame == "world":
            # |c Fx + s Fy| <= hypot(Fx, Fy) for every psi
            h = math.hypot(b[0], b[1])
            return np.array([h, h, b[2]])
        return np.array(b, dtype=float)


class WaveForce(_ForceComponent):
    """Regular wave force ``d_i = A_i sin(omega (t - onset) + phase_i)`` per axis.

    This is the paper's ``F = A sin(w t)`` (Section 4) with its time origin at ``onset``, so a
    wave switched on mid-run starts from zero instead of with a step.

    Args:
        amplitude: (Ax [N], Ay [N], Az [N m]), each >= 0 (a sign is a phase shift of pi).
        omega: angular frequency [rad/s], >= 0; the paper uses 1 rad/s.
        phase: per-axis phase [rad]; default 0 as in the paper's ``A sin(w t)``.
        onset: start time [s]; default 0 (from the start of the run).
        until: optional end time [s].
        frame: "body" (default; Eq 3's d) or "world" (Ax, Ay fixed in ENU).
    """

    def __init__(
        self,
        amplitude: Sequence[float],
        omega: float,
        phase: Sequence[float] = (0.0, 0.0, 0.0),
        onset: float = 0.0,
        until: float | None = None,
        frame: str = "body",
    ) -> None:
        self.amplitude = _vector(
            "amplitude", amplitude, 3, nonneg=True, what="a sign is a phase shift; use phase"
        )
        self.omega = _nonneg("omega", omega, "a frequency in rad/s")
        self.phase = _vector("phase", phase, 3)
        self.onset, self.until = _window(onset, until)
        self.frame = _frame(frame)

    def _raw(self, t: float) -> np.ndarray:
        return self.amplitude * np.sin(self.omega * (t - self.onset) + self.phase)

    def _raw_bound(self) -> np.ndarray:
        return np.array(self.amplitude)

    def __repr__(self) -> str:
        return (
            f"WaveForce(amplitude={self.amplitude.tolist()}, omega={self.omega}, "
            f"phase={self.phase.tolist()}, onset={self.onset}, until={self.until}, "
            f"frame={self.frame!r})"
        )


class RandomWaveForce(_ForceComponent):
    """Band-limited random force: a sum of sinusoids with random phases (spectral method).

    Per axis ``d_i(t) = sum_k a_i sin(w_k (t - onset) + phi_ik)`` with ``w_k`` at the centres
    of ``n_components`` equal bins of ``band`` (Shinozuka's spectral representation of a flat
    spectrum), ``phi_ik`` uniform on [0, 2 pi) from the seeded generator (independent per axis)
    and ``a_i = rms_i sqrt(2 / n_components)``, so the mean square of every axis is ``rms_i^2``
    (exactly so over any multiple of the envelope period ``2 pi / bin width``).

    Args:
        rms: (Fx [N], Fy [N], Tz [N m]) root-mean-square per axis, each >= 0.
        band: (w_lo, w_hi) [rad/s], 0 <= w_lo < w_hi.
        n_components: number of sinusoids; default 32 (engineering choice: enough for a nearly
            Gaussian amplitude distribution, few enough to evaluate cheaply at the plant rate).
        seed: int >= 0 or a numpy SeedSequence; default 0.
        onset, until, frame: as for ``WaveForce``.
    """

    def __init__(
        self,
        rms: Sequence[float],
        band: Sequence[float],
        n_components: int = 32,
        seed: SeedLike = 0,
        onset: float = 0.0,
        until: float | None = None,
        frame: str = "body",
    ) -> None:
        self.rms = _vector("rms", rms, 3, nonneg=True)
        lo_hi = _vector("band", band, 2, nonneg=True, what="frequencies in rad/s")
        if lo_hi[1] <= lo_hi[0]:
            raise FishConfigError(
                f"band={list(band)!r} must have w_lo < w_hi (rad/s), got w_hi <= w_lo"
            )
        self.band = lo_hi
        if (
            isinstance(n_components, bool)
            or not isinstance(n_components, (int, np.integer))
            or n_components < 1
        ):
            raise FishConfigError(f"n_components={n_components!r} must be an integer >= 1")
        self.n_components = int(n_components)
        self.seed = _seed("seed", seed)
        self.onset, self.until = _window(onset, until)
        self.frame = _frame(frame)
        n = self.n_components
        width = (lo_hi[1] - lo_hi[0]) / n
        self.omegas = lo_hi[0] + (np.arange(n) + 0.5) * width
        rng = np.random.default_rng(self.seed)
        self.phases = rng.uniform(0.0, 2.0 * math.pi, size=(3, n))
        self.amplitudes = self.rms * math.sqrt(2.0 / n)  # (3,)

    def _raw(self, t: float) -> np.ndarray:
        arg = self.omegas * (t - self.onset) + self.phases  # (3, n)
        force: np.ndarray = self.amplitudes * np.sin(arg).sum(axis=1)
        return force

    def _raw_bound(self) -> np.ndarray:
        # hard bound: all n sinusoids in phase; rms * sqrt(2 n)
        return self.amplitudes * self.n_components

    def __repr__(self) -> str:
        return (
            f"RandomWaveForce(rms={self.rms.tolist()}, band={self.band.tolist()}, "
            f"n_components={self.n_components}, seed={self.seed!r}, onset={self.onset}, "
            f"until={self.until}, frame={self.frame!r})"
        )


class ConstantCurrent(DisturbanceComponent):
    """Constant world-frame current; with ``onset`` > 0 it is a step current.

    Args:
        velocity: (vx, vy) [m/s] in ENU.
        onset: start time [s]; default 0 (from the start of the run).
        until: optional end time [s].
    """

    kind = "current"

    def __init__(
        self, velocity: Sequence[float], onset: float = 0.0, until: float | None = None
    ) -> None:
        self.velocity = _vector("velocity", velocity, 2)
        self.onset, self.until = _window(onset, until)

    def current_world(self, t: float) -> np.ndarray:
        """The constant velocity [m/s] (ENU) while active, else zero."""
        return np.array(self.velocity) if self.active(t) else np.zeros(2)

    def max_current_speed(self) -> float:
        """|velocity| [m/s]."""
        return math.hypot(*self.velocity)

    def __repr__(self) -> str:
        return (
            f"ConstantCurrent(velocity={self.velocity.tolist()}, onset={self.onset}, "
            f"until={self.until})"
        )


class RampCurrent(DisturbanceComponent):
    """Current ramping linearly from ``start`` at ``t0`` to ``end`` at ``t1`` [s].

    ``start`` before ``t0``, ``end`` after ``t1`` (``t1 == t0`` is a step at t0); zero before
    ``onset`` (default 0, the start of the run) and from ``until`` on.

    Args:
        start, end: (vx, vy) [m/s] in ENU.
        t0, t1: ramp start and end times [s], 0 <= t0 <= t1.
    """

    kind = "current"

    def __init__(
        self,
        start: Sequence[float],
        end: Sequence[float],
        t0: float,
        t1: float,
        onset: float = 0.0,
        until: float | None = None,
    ) -> None:
        self.start = _vector("start", start, 2)
        self.end = _vector("end", end, 2)
        self.t0 = _nonneg("t0", t0, "time starts at 0 s")
        self.t1 = _finite("t1", t1)
        if self.t1 < self.t0:
            raise FishConfigError(f"t1={t1!r} must be >= t0={self.t0} s")
        self.onset, self.until = _window(onset, until)

    def current_world(self, t: float) -> np.ndarray:
        """The ramp's velocity [m/s] (ENU) at t: start, linear in between, end."""
        if not self.active(t):
            return np.zeros(2)
        if t < self.t0:
            return np.array(self.start)
        if t >= self.t1:
            return np.array(self.end)
        s = (t - self.t0) / (self.t1 - self.t0)
        velocity: np.ndarray = self.start + s * (self.end - self.start)
        return velocity

    def max_current_speed(self) -> float:
        """The larger of |start| and |end| [m/s]."""
        # the norm is convex, so its maximum on the segment is at an end point
        return max(math.hypot(*self.start), math.hypot(*self.end))

    def __repr__(self) -> str:
        return (
            f"RampCurrent(start={self.start.tolist()}, end={self.end.tolist()}, t0={self.t0}, "
            f"t1={self.t1}, onset={self.onset}, until={self.until})"
        )


class GaussMarkovCurrent(DisturbanceComponent):
    """First-order Gauss-Markov current per axis (a slowly wandering current).

    On the grid ``t_k = onset + k dt`` the deviation from ``mean`` follows the exact
    discretisation of ``x_dot = -x / tau + w``::

        x_{k+1} = mean + e^{-dt/tau} (x_k - mean) + sigma sqrt(1 - e^{-2 dt/tau}) xi_k

    with ``xi_k`` standard normal from the seeded generator, independent per axis, so the
    stationary standard deviation is ``sigma`` and the autocorrelation ``e^{-|lag|/tau}``.
    Design decision: the process starts at ``x_0 = mean`` (a run begins in the mean current and
    its spread grows to sigma within a few tau) rather than with a stationary draw, so the start
    of a run is the same for every seed.

    Between grid points the value is linearly interpolated, so it is continuous for the RK4
    sub-steps of the plant. The grid is generated lazily in fixed blocks from one generator, in
    order, so ``current_world(t)`` is a pure function of ``t``: the same seed and ``t`` give
    bit-identical values whatever the call order or count.

    Args:
        mean: (vx, vy) [m/s] mean current in ENU; default (0, 0).
        sigma: stationary standard deviation per axis [m/s], >= 0.
        tau: correlation time [s], > 0.
        seed: int >= 0 or a numpy SeedSequence; default 0.
        onset, until: as for the other components (zero outside).
        dt: grid step [s]; default 0.01, one period of the default 100 Hz control rate.
        max_time: longest time after onset [s] that may be asked for; default 7200, twice the
            scenario limit of 3600 s (it bounds the memory of the grid: 16 bytes per step).
    """

    kind = "current"
    _BLOCK: ClassVar[int] = 4096  # grid steps generated at a time (implementation detail)

    def __init__(
        self,
        sigma: float,
        tau: float,
        mean: Sequence[float] = (0.0, 0.0),
        seed: SeedLike = 0,
        onset: float = 0.0,
        until: float | None = None,
        dt: float = 0.01,
        max_time: float = 7200.0,
    ) -> None:
        self.mean = _vector("mean", mean, 2)
        self.sigma = _nonneg("sigma", sigma, "a standard deviation in m/s")
        self.tau = _positive("tau", tau)
        self.seed = _seed("seed", seed)
        self.onset, self.until = _window(onset, until)
        self.dt = _positive("dt", dt)
        self.max_time = _positive("max_time", max_time)
        self._a = math.exp(-self.dt / self.tau)
        self._s = self.sigma * math.sqrt(-math.expm1(-2.0 * self.dt / self.tau))
        self._rng = np.random.default_rng(self.seed)
        self._grid = np.zeros((self._BLOCK + 1, 2))  # deviations from mean; row 0 is x_0 = 0
        self._n = 1  # rows of _grid filled
        self._lock = threading.Lock()

    def _extend_to(self, k: int) -> None:
        """Fill the grid up to row k (inclusive), block by block, always in the same order."""
        with self._lock:
            while self._n <= k:
                xi = self._rng.standard_normal((self._BLOCK, 2)).tolist()
                if self._n + self._BLOCK > self._grid.shape[0]:
                    grown = np.zeros((2 * self._grid.shape[0], 2))
                    grown[: self._n] = self._grid[: self._n]
                    self._grid = grown
                a, s = self._a, self._s
                x0, x1 = float(self._grid[self._n - 1, 0]), float(self._grid[self._n - 1, 1])
                rows = []
                for n0, n1 in xi:
                    x0 = a * x0 + s * n0
                    x1 = a * x1 + s * n1
                    rows.append((x0, x1))
                self._grid[self._n : self._n + self._BLOCK] = rows
                self._n += self._BLOCK

    def current_world(self, t: float) -> np.ndarray:
        """Mean plus the Gauss-Markov deviation, linearly interpolated on the dt grid [m/s]."""
        if not self.active(t):
            return np.zeros(2)
        tau_rel = t - self.onset
        if tau_rel > self.max_time:
            raise ValueError(
                f"GaussMarkovCurrent asked at t={t} s, {tau_rel} s after onset; the limit is "
                f"max_time={self.max_time} s"
            )
        pos = tau_rel / self.dt
        k = int(math.floor(pos))
        frac = pos - k
        if self._n <= k + 1:
            self._extend_to(k + 1)
        g = self._grid
        velocity: np.ndarray = self.mean + g[k] + frac * (g[k + 1] - g[k])
        return velocity

    def grid(self, n: int) -> np.ndarray:
        """The first n grid values (mean included) as an (n, 2) array [m/s], for inspection."""
        if n > 0:
            self._extend_to(n - 1)
        values: np.ndarray = self.mean + self._grid[:n].copy()
        return values

    def max_current_speed(self) -> float:
        """|mean| plus a 3-sigma bound of the deviation [m/s] (not a hard bound)."""
        # Gaussian, so unbounded: a 3-sigma bound per axis (not a hard one)
        return math.hypot(*self.mean) + 3.0 * math.sqrt(2.0) * self.sigma

    def __repr__(self) -> str:
        return (
            f"GaussMarkovCurrent(mean={self.mean.tolist()}, sigma={self.sigma}, tau={self.tau}, "
            f"seed={self.seed!r}, onset={self.onset}, until={self.until}, dt={self.dt})"
        )


# --- injector ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class DisturbanceSample:
    """What the plant receives at one instant."""

    d_body: np.ndarray  # (3,) Fx [N], Fy [N], Tz [N m], body frame (Eq 3's d)
    current_world: np.ndarray  # (2,) vx, vy [m/s], world ENU frame (Eq 25's v_f)


#: Scenario ``type`` name -> (class, required keys, optional keys).
COMPONENT_TYPES: dict[str, tuple[type[DisturbanceComponent], tuple[str, ...], tuple[str, ...]]] = {
    "wave": (WaveForce, ("amplitude", "omega"), ("phase", "onset", "until", "frame")),
    "random_wave": (
        RandomWaveForce,
        ("rms", "band"),
        ("n_components", "seed", "onset", "until", "frame"),
    ),
    "current_constant": (ConstantCurrent, ("velocity",), ("onset", "until")),
    "current_ramp": (RampCurrent, ("start", "end", "t0", "t1"), ("onset", "until")),
    "current_gauss_markov": (
        GaussMarkovCurrent,
        ("sigma", "tau"),
        ("mean", "seed", "onset", "until", "dt"),
    ),
}
#: Alternative type names.
TYPE_ALIASES = {"step_current": "current_constant"}
_SEEDED = (RandomWaveForce, GaussMarkovCurrent)


def allowed_types() -> list[str]:
    """All accepted ``type`` names, aliases included."""
    return sorted([*COMPONENT_TYPES, *TYPE_ALIASES])


class DisturbanceInjector:
    """Sum of disturbance components; ``evaluate(t, psi)`` is a pure function of t and psi."""

    def __init__(self, components: Sequence[DisturbanceComponent] = ()) -> None:
        for i, c in enumerate(components):
            if not isinstance(c, DisturbanceComponent):
                raise FishConfigError(
                    f"components[{i}]={c!r} is not a DisturbanceComponent "
                    f"(build it from a spec with DisturbanceInjector.from_specs)"
                )
        self.components: tuple[DisturbanceComponent, ...] = tuple(components)
        self._forces = tuple(c for c in self.components if c.kind == "force")
        self._currents = tuple(c for c in self.components if c.kind == "current")

    @classmethod
    def from_specs(
        cls, specs: Sequence[Mapping[str, Any]], seed: int = 0, where: str = "disturbances"
    ) -> DisturbanceInjector:
        """Build from scenario dicts such as ``{"type": "wave", "amplitude": [...], ...}``.

        Component ``i`` without its own ``seed`` draws from
        ``SeedSequence(seed, spawn_key=(i,))`` (child ``i`` of the injector seed). Errors name
        the place, e.g. ``disturbances[0].amplitude[1]=-0.1 ...``.
        """
        root = _seed(f"{where} seed", seed)
        if isinstance(specs, (str, bytes, Mapping)) or not isinstance(specs, Sequence):
            raise FishConfigError(f"{where}={specs!r} must be a list of component mappings")
        components = []
        for i, spec in enumerate(specs):
            place = f"{where}[{i}]"
            components.append(_build_component(spec, place, root, i))
        return cls(components)

    def evaluate(self, t: float, psi: float = 0.0) -> DisturbanceSample:
        """Body wrench and world current at time t [s] for fish yaw psi [rad]."""
        t = float(t)
        psi = float(psi)
        _check_time(t, psi)
        d = np.zeros(3)
        for c in self._forces:
            d += c.force_body(t, psi)
        v = np.zeros(2)
        for c in self._currents:
            v += c.current_world(t)
        return DisturbanceSample(d_body=d, current_world=v)

    def max_force_amplitude(self) -> np.ndarray:
        """Per-axis upper bound of |d_body| (Fx [N], Fy [N], Tz [N m]) over all t and psi."""
        total = np.zeros(3)
        for c in self._forces:
            total += c.max_force_amplitude()
        return total

    def max_current_speed(self) -> float:
        """Upper bound of |current_world| [m/s] (3-sigma for Gauss-Markov components)."""
        return float(sum(c.max_current_speed() for c in self._currents))

    def __len__(self) -> int:
        return len(self.components)

    def __repr__(self) -> str:
        return f"DisturbanceInjector({list(self.components)!r})"


def _build_component(spec: Any, place: str, root: SeedLike, index: int) -> DisturbanceComponent:
    if not isinstance(spec, Mapping):
        raise FishConfigError(f"{place}={spec!r} must be a mapping with a 'type' key")
    if "type" not in spec:
        raise FishConfigError(
            f"{place}.type is missing; allowed types: {', '.join(allowed_types())}"
        )
    name = spec["type"]
    canonical = TYPE_ALIASES.get(name, name) if isinstance(name, str) else name
    if canonical not in COMPONENT_TYPES:
        raise FishConfigError(
            f"{place}.type={name!r} is not a known disturbance type; "
            f"allowed types: {', '.join(allowed_types())}"
        )
    klass, required, optional = COMPONENT_TYPES[canonical]
    allowed = {"type", *required, *optional}
    unknown = sorted(str(k) for k in spec if k not in allowed)
    if unknown:
        raise FishConfigError(
            f"{place}.{unknown[0]}: unknown key for type {name!r} (unknown: {unknown}); "
            f"allowed keys: {', '.join(sorted(allowed))}"
        )
    missing = [k for k in required if k not in spec]
    if missing:
        raise FishConfigError(
            f"{place}.{missing[0]} is missing for type {name!r}; required keys: "
            f"{', '.join(required)}"
        )
    kwargs = {k: v for k, v in spec.items() if k != "type"}
    if issubclass(klass, _SEEDED) and "seed" not in kwargs:
        if isinstance(root, np.random.SeedSequence):
            kwargs["seed"] = np.random.SeedSequence(
                root.entropy, spawn_key=(*root.spawn_key, index)
            )
        else:
            kwargs["seed"] = np.random.SeedSequence(root, spawn_key=(index,))
    try:
        return klass(**kwargs)
    except FishConfigError as exc:
        raise FishConfigError(f"{place}.{exc}") from None
