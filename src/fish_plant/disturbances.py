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
        raw: np.ndarray = self.amplitude * np.sin(self.omega * (t - self.onset) + self.phase)
        return raw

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
        bound: np.ndarray = self.amplitudes * self.n_components
        return bound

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


# --- disturbances a fish really meets (issue 10) ------------------------------------------
#: Standard gravity [m/s^2] (deep-water dispersion omega^2 = g k).
GRAVITY = 9.81
#: Density of sea water [kg/m^3] (the default of FishParams.rho, fish_params.yaml).
RHO_SEA = 1025.0


def deep_water_wavenumber(omega: float) -> float:
    """Wavenumber k [1/m] of a deep-water gravity wave of angular frequency omega [rad/s].

    Linear (Airy) dispersion in deep water, omega^2 = g k (Faltinsen 1990, Table 2.1).
    """
    return omega * omega / GRAVITY


class WaveOrbitalCurrent(DisturbanceComponent):
    """First-order (linear) wave: the orbital velocity of the water at the fish's depth.

    A fish of 0.45 m in a wave of 40-200 m length is a small, neutrally buoyant body: the
    Froude-Krylov force plus the added-mass force, (m + m_a) a_water, accelerate it exactly
    with the water around it (Morison's inertia term with C_M = 1 + C_a on a body of the
    water's density). In the relative-velocity form of the plant (Eq 25) this is a current:
    the water and the fish in it are moved together, with no force on the fish relative to
    the water. So the first-order wave enters the kinematics, and the observer, which
    estimates forces, cannot see it; the fish can only counter the displacement it causes.

    Horizontal orbital velocity of a deep-water Airy wave (Faltinsen 1990, Table 2.1)::

        v(t) = (H / 2) omega e^{-k depth} cos(omega (t - onset) + phase) (cos beta, sin beta)

    with omega = 2 pi / period, k = omega^2 / g, beta the direction the waves travel (ENU).
    The vertical orbital motion is outside the 3-DOF model.

    Args:
        height: wave height H (crest to trough) [m], >= 0.
        period: wave period [s], > 0 (swell: 5-12 s; the paper's 1 rad/s: 6.28 s).
        depth: depth of the fish below the mean surface [m], >= 0.
        direction: direction the waves travel, beta [rad] in ENU; default 0 (towards +x).
        phase: phase [rad]; default 0.
        onset, until: as for the other components.
    """

    kind = "current"

    def __init__(
        self,
        height: float,
        period: float,
        depth: float,
        direction: float = 0.0,
        phase: float = 0.0,
        onset: float = 0.0,
        until: float | None = None,
    ) -> None:
        self.height = _nonneg("height", height, "a wave height in m")
        self.period = _positive("period", period)
        self.depth = _nonneg("depth", depth, "below the mean surface, in m")
        self.direction = _finite("direction", direction)
        self.phase = _finite("phase", phase)
        self.onset, self.until = _window(onset, until)
        self.omega = 2.0 * math.pi / self.period
        self.wavenumber = deep_water_wavenumber(self.omega)
        self.amplitude = 0.5 * self.height * self.omega * math.exp(-self.wavenumber * self.depth)

    def current_world(self, t: float) -> np.ndarray:
        """The orbital velocity (vx, vy) [m/s] (ENU) at t."""
        if not self.active(t):
            return np.zeros(2)
        s = self.amplitude * math.cos(self.omega * (t - self.onset) + self.phase)
        return np.array([s * math.cos(self.direction), s * math.sin(self.direction)])

    def max_current_speed(self) -> float:
        """The orbital velocity amplitude (H/2) omega e^{-k depth} [m/s]."""
        return self.amplitude

    def __repr__(self) -> str:
        return (
            f"WaveOrbitalCurrent(height={self.height}, period={self.period}, "
            f"depth={self.depth}, direction={self.direction}, phase={self.phase}, "
            f"onset={self.onset}, until={self.until})"
        )


class WaveDriftForce(_ForceComponent):
    """Second-order wave drift: a slowly varying force with a non-zero mean, ~ H^2.

    The mean drift force of a body that reflects part of the incoming waves is, per unit of
    its length across the waves, 1/2 rho g A^2 R^2 (Maruo 1960; Faltinsen 1990, Sec. 5.3),
    with A = H / 2 the wave amplitude and R the reflection coefficient. A submerged body
    feels the wave field decayed by e^{-k depth} in amplitude, so by e^{-2 k depth} in A^2.
    In a wave group the amplitude beats; with two equal components a period T_g apart the
    squared envelope is A^2 (1 + m cos(2 pi t / T_g + phase)) (Newman's approximation: the
    slow drift follows the squared envelope), so::

        F(t) = 1/2 rho g (H/2)^2 R^2 L e^{-2 k depth} (1 + m cos(2 pi (t - onset) / T_g + phase))

    along the direction the waves travel (a world-frame force, rotated into the body by psi),
    with a yaw moment ``yaw_arm`` times its body-frame side component (the centre of pressure
    ``yaw_arm`` ahead of the centre of mass). It scales with H^2 by construction.

    Args:
        height: wave height H [m], >= 0.
        period: wave period [s], > 0 (k = omega^2 / g, deep water).
        depth: depth of the fish [m], >= 0.
        reflection: reflection coefficient R, 0..1.
        length: length of the body across the waves L [m], > 0.
        group_period: period of the wave group's envelope T_g [s], > 0.
        modulation: m, 0..1 (0: a steady drift force; 1: two equal components).
        direction: direction the waves travel [rad] (ENU); default 0.
        yaw_arm: centre of pressure ahead of the centre of mass [m]; default 0.
        rho: water density [kg/m^3]; default 1025 (sea water).
        phase: phase of the envelope [rad]; default 0.
        onset, until: as for the other components.
    """

    def __init__(
        self,
        height: float,
        period: float,
        depth: float,
        reflection: float,
        length: float,
        group_period: float,
        modulation: float = 1.0,
        direction: float = 0.0,
        yaw_arm: float = 0.0,
        rho: float = RHO_SEA,
        phase: float = 0.0,
        onset: float = 0.0,
        until: float | None = None,
    ) -> None:
        self.height = _nonneg("height", height, "a wave height in m")
        self.period = _positive("period", period)
        self.depth = _nonneg("depth", depth, "below the mean surface, in m")
        self.reflection = _nonneg("reflection", reflection, "a reflection coefficient")
        if self.reflection > 1.0:
            raise FishConfigError(f"reflection={reflection!r} is above the limit 1")
        self.length = _positive("length", length)
        self.group_period = _positive("group_period", group_period)
        self.modulation = _nonneg("modulation", modulation, "an envelope depth 0..1")
        if self.modulation > 1.0:
            raise FishConfigError(f"modulation={modulation!r} is above the limit 1")
        self.direction = _finite("direction", direction)
        self.yaw_arm = _finite("yaw_arm", yaw_arm)
        self.rho = _positive("rho", rho)
        self.phase = _finite("phase", phase)
        self.onset, self.until = _window(onset, until)
        self.frame = "world"
        k = deep_water_wavenumber(2.0 * math.pi / self.period)
        a = 0.5 * self.height
        self.mean_force = (
            0.5 * self.rho * GRAVITY * a * a * self.reflection**2 * self.length
        ) * math.exp(-2.0 * k * self.depth)

    def magnitude(self, t: float) -> float:
        """|F| [N] at t (zero outside the window)."""
        if not self.active(t):
            return 0.0
        arg = 2.0 * math.pi * (t - self.onset) / self.group_period + self.phase
        return self.mean_force * (1.0 + self.modulation * math.cos(arg))

    def _raw(self, t: float) -> np.ndarray:
        f = self.magnitude(t)
        return np.array([f * math.cos(self.direction), f * math.sin(self.direction), 0.0])

    def _raw_bound(self) -> np.ndarray:
        f = self.mean_force * (1.0 + self.modulation)
        return np.array(
            [f * abs(math.cos(self.direction)), f * abs(math.sin(self.direction)), 0.0]
        )

    def force_body(self, t: float, psi: float) -> np.ndarray:
        """The drift force in the body frame and its yaw moment yaw_arm * Fy_body."""
        f = super().force_body(t, psi)
        f[2] = self.yaw_arm * f[1]
        return f

    def max_force_amplitude(self) -> np.ndarray:
        """Per-axis bound: the peak force on x and y, yaw_arm times it on z."""
        f = self.mean_force * (1.0 + self.modulation)
        return np.array([f, f, abs(self.yaw_arm) * f])

    def __repr__(self) -> str:
        return (
            f"WaveDriftForce(height={self.height}, period={self.period}, depth={self.depth}, "
            f"reflection={self.reflection}, length={self.length}, "
            f"group_period={self.group_period}, modulation={self.modulation}, "
            f"direction={self.direction}, yaw_arm={self.yaw_arm}, onset={self.onset}, "
            f"until={self.until})"
        )


class TurningCurrent(DisturbanceComponent):
    """A current of constant speed whose direction turns at a constant rate.

    ``v(t) = speed (cos theta, sin theta)``, ``theta = heading + turn_rate (t - onset)``. A
    tidal current turns by 2 pi in 12.42 h (1.4e-4 rad/s); a fish crossing an eddy of radius
    R_e at speed U sees the current turn at about U / R_e (0.016 rad/s for 5 m at 0.08 m/s).

    Args:
        speed: current speed [m/s], >= 0.
        heading: direction at onset [rad] (ENU).
        turn_rate: rate of turn [rad/s] (positive: counter-clockwise).
        onset, until: as for the other components.
    """

    kind = "current"

    def __init__(
        self,
        speed: float,
        heading: float,
        turn_rate: float,
        onset: float = 0.0,
        until: float | None = None,
    ) -> None:
        self.speed = _nonneg("speed", speed, "a speed in m/s")
        self.heading = _finite("heading", heading)
        self.turn_rate = _finite("turn_rate", turn_rate)
        self.onset, self.until = _window(onset, until)

    def current_world(self, t: float) -> np.ndarray:
        """The current (vx, vy) [m/s] (ENU) at t."""
        if not self.active(t):
            return np.zeros(2)
        th = self.heading + self.turn_rate * (t - self.onset)
        return np.array([self.speed * math.cos(th), self.speed * math.sin(th)])

    def max_current_speed(self) -> float:
        """The speed [m/s]."""
        return self.speed

    def __repr__(self) -> str:
        return (
            f"TurningCurrent(speed={self.speed}, heading={self.heading}, "
            f"turn_rate={self.turn_rate}, onset={self.onset}, until={self.until})"
        )


class TetherDrag(_ForceComponent):
    """Drag of a tether (communication or safety line) carried by the fish.

    Cross-flow drag of a cylinder, 1/2 rho C_D d l |v|^2 (Hoerner 1965; C_D ~ 1.2 for a
    circular cylinder at the Reynolds numbers of a thin line, 10^2-10^3), of which the fish
    end carries the fraction ``share`` (about half for a line whose other end is held). Two
    parts, both constant:

    * the line dragged through the water at the fish's swimming speed ``tow_speed``: a force
      against the fish's surge, -1/2 rho C_D d l share tow_speed^2 (body x);
    * the line streaming in the ambient current ``current`` (world), 1/2 rho C_D d l share
      |v_c| v_c (a world-frame pull, rotated into the body by psi).

    The injector is a function of time and yaw only, so the swimming speed is a parameter (the
    reference speed): a designed simplification of the u-dependence of the first part.

    Args:
        length: wetted tether length l [m], > 0.
        diameter: tether diameter d [m], > 0.
        tow_speed: speed the fish drags the line through the water [m/s], >= 0.
        current: (vx, vy) ambient current on the line [m/s] (ENU); default (0, 0).
        cd: cross-flow drag coefficient; default 1.2.
        share: fraction of the line's drag carried by the fish, 0..1; default 0.5.
        rho: water density [kg/m^3]; default 1025.
        onset, until: as for the other components.
    """

    def __init__(
        self,
        length: float,
        diameter: float,
        tow_speed: float,
        current: Sequence[float] = (0.0, 0.0),
        cd: float = 1.2,
        share: float = 0.5,
        rho: float = RHO_SEA,
        onset: float = 0.0,
        until: float | None = None,
    ) -> None:
        self.length = _positive("length", length)
        self.diameter = _positive("diameter", diameter)
        self.tow_speed = _nonneg("tow_speed", tow_speed, "a speed in m/s")
        self.current = _vector("current", current, 2)
        self.cd = _nonneg("cd", cd, "a drag coefficient")
        self.share = _nonneg("share", share, "a fraction 0..1")
        if self.share > 1.0:
            raise FishConfigError(f"share={share!r} is above the limit 1")
        self.rho = _positive("rho", rho)
        self.onset, self.until = _window(onset, until)
        self.frame = "body"
        q = 0.5 * self.rho * self.cd * self.diameter * self.length * self.share
        self.tow_force = q * self.tow_speed**2  # N, against surge
        vc = float(math.hypot(*self.current))
        self.current_force = q * vc * np.asarray(self.current)  # N, world frame

    def force_body(self, t: float, psi: float) -> np.ndarray:
        """-tow_force on body x plus the current pull rotated into the body by psi."""
        if not self.active(t):
            return np.zeros(3)
        c, s = math.cos(psi), math.sin(psi)
        fx, fy = float(self.current_force[0]), float(self.current_force[1])
        return np.array([-self.tow_force + c * fx + s * fy, -s * fx + c * fy, 0.0])

    def max_force_amplitude(self) -> np.ndarray:
        """Per-axis bound: tow force plus the current pull's magnitude."""
        h = float(math.hypot(*self.current_force))
        return np.array([self.tow_force + h, h, 0.0])

    def __repr__(self) -> str:
        return (
            f"TetherDrag(length={self.length}, diameter={self.diameter}, "
            f"tow_speed={self.tow_speed}, current={self.current.tolist()}, cd={self.cd}, "
            f"share={self.share}, onset={self.onset}, until={self.until})"
        )


class FinAsymmetry(_ForceComponent):
    """A fin that does not beat symmetrically: a constant side force and yaw torque.

    A zero error ``bias_offset`` of the tail servo (or a bent fin) turns the fin's mean thrust
    F by that angle: the fin adds Fy = F sin(offset) and, through the fin's lever c_t
    (Tz = -c_t Fy, Section 3.4), Tz = -c_t F sin(offset), and loses F (1 - cos offset) of
    thrust. An appendage on one side (a sensor pod of frontal area A at lateral arm a) adds
    the yaw torque a 1/2 rho C_D A u^2, given as ``extra_yaw_torque``. F is the mean thrust
    at the swimming speed (the drag there), a parameter: the injector does not see the fin.

    Args:
        bias_offset: servo zero error [rad].
        thrust: mean thrust at which it acts [N], >= 0.
        lever: c_t [m], > 0 (FishParams.c_t).
        extra_yaw_torque: further constant yaw torque [N m]; default 0.
        onset, until: as for the other components.
    """

    def __init__(
        self,
        bias_offset: float,
        thrust: float,
        lever: float,
        extra_yaw_torque: float = 0.0,
        onset: float = 0.0,
        until: float | None = None,
    ) -> None:
        self.bias_offset = _finite("bias_offset", bias_offset)
        self.thrust = _nonneg("thrust", thrust, "a thrust in N")
        self.lever = _positive("lever", lever)
        self.extra_yaw_torque = _finite("extra_yaw_torque", extra_yaw_torque)
        self.onset, self.until = _window(onset, until)
        self.frame = "body"
        fy = self.thrust * math.sin(self.bias_offset)
        fx = -self.thrust * (1.0 - math.cos(self.bias_offset))
        wrench = np.array([fx, fy, -self.lever * fy + self.extra_yaw_torque])
        wrench.setflags(write=False)
        self.wrench = wrench

    def _raw(self, t: float) -> np.ndarray:
        return np.array(self.wrench)

    def _raw_bound(self) -> np.ndarray:
        bound: np.ndarray = np.abs(self.wrench)
        return bound

    def __repr__(self) -> str:
        return (
            f"FinAsymmetry(bias_offset={self.bias_offset}, thrust={self.thrust}, "
            f"lever={self.lever}, extra_yaw_torque={self.extra_yaw_torque}, "
            f"onset={self.onset}, until={self.until})"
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
    "wave_orbital": (
        WaveOrbitalCurrent,
        ("height", "period", "depth"),
        ("direction", "phase", "onset", "until"),
    ),
    "wave_drift": (
        WaveDriftForce,
        ("height", "period", "depth", "reflection", "length", "group_period"),
        ("modulation", "direction", "yaw_arm", "rho", "phase", "onset", "until"),
    ),
    "current_turning": (
        TurningCurrent,
        ("speed", "heading", "turn_rate"),
        ("onset", "until"),
    ),
    "tether": (
        TetherDrag,
        ("length", "diameter", "tow_speed"),
        ("current", "cd", "share", "rho", "onset", "until"),
    ),
    "fin_asymmetry": (
        FinAsymmetry,
        ("bias_offset", "thrust", "lever"),
        ("extra_yaw_torque", "onset", "until"),
    ),
}
#: Alternative type names.
TYPE_ALIASES = {"step_current": "current_constant", "swell": "wave_orbital"}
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

    def steady_current_world(self, t: float) -> np.ndarray:
        """The current (vx, vy) [m/s] at t without the waves' orbital velocity.

        The orbital velocity of a wave (:class:`WaveOrbitalCurrent`) is zero-mean at the wave
        frequency: the fish is carried by it, it does not steer with it. A feasibility check
        of the path through the water wants this slowly varying part.
        """
        _check_time(float(t))
        v = np.zeros(2)
        for c in self._currents:
            if not isinstance(c, WaveOrbitalCurrent):
                v += c.current_world(float(t))
        return v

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
