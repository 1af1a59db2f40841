"""Internal-model disturbance observer: a slowly varying bias plus oscillators (issue 10).

The paper's NDO (Eq 9-10, :mod:`fish_observer.ndo`) is, for a slowly varying d, the first-order
low-pass d_hat = K / (s + K) d: at the paper's K = 0.78 1/s a 1 rad/s wave comes through at
79 % amplitude with 52 degrees of lag (NOTES.md). The internal-model principle (Francis and
Wonham 1976) removes that error: an observer that contains a model of the disturbance's
generator tracks it without steady error. Per body axis j (M is diagonal, Eq 3) the observer's
model is the agent model with the disturbance as state::

    m_j v_j' = u_j + b_j + sum_i q_ij          u_j = (tau - B(v) v)_j, known   (Eq 3)
    b_j' = 0                                    slowly varying bias
    q_ij' = omega_i p_ij,  p_ij' = -omega_i q_ij   an oscillator at each wave frequency

with the measurement y = v_j and the estimate d_hat_j = b_j + sum_i q_ij. In state form
x = (v, b, q_1, p_1, ..., q_n, p_n), x' = A x + B u, y = C x; (A, C) is observable for distinct
omega_i > 0 (the observability matrix is triangular with non-zero pivots 1, 1/m, omega_i/m ...).
The Luenberger observer x_hat' = A x_hat + B u + L (y - C x_hat) has the error dynamics
e' = (A - L C) e; L places all 2 n + 2 eigenvalues of A - L C at -lambda (Ackermann's formula,
``L = p(A) O^-1 e_last`` with p(s) = (s + lambda)^(2n+2); docs/design.md derives it). For a
constant or sinusoidal d at the omega_i the error decays to zero at the rate lambda.

Inputs held over a control step, the observer is integrated exactly: with F = A - L C,
x_hat_k = e^{F dt} x_hat_{k-1} + (integral_0^dt e^{F s} ds) (B u_{k-1} + L y_{k-1}).

Beat-clean inputs (docs/design.md): the fin wrench and the velocity's increments pass through
the same tail-beat moving average (the measurement is the sum of the averaged increments, so
its derivative is the average of v' even while the window changes with the beat frequency;
B(v) v is evaluated at the averaged velocity), so the observer sees the agent model's signals
delayed consistently by half a beat, T_b / 2, and estimates d(t - T_b / 2). The oscillator
states are then advanced by T_b / 2 (rotated by omega_i T_b / 2) and divided by the moving
average's gain at omega_i, sin(omega T_b / 2) / (omega T_b / 2); the bias is not advanced.

Frequencies are given, or estimated online by a frequency-locked loop
(:class:`FrequencyLockedLoop`, a second-order generalised integrator with FLL) on a first-order
estimate of the disturbance, which passes the wave's frequency unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from fish_msgs_py.convert import all_finite_vector
from fish_msgs_py.errors import FishConfigError, NonFiniteError
from fish_plant.agent_model import AgentModel


def oscillator_model(mass: float, omegas: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """(A, C) of one axis: x = (v, b, q_1, p_1, ..., q_n, p_n), y = v (module docstring).

    Args:
        mass: the axis's inertia m_j of Eq 3 [kg or kg m^2].
        omegas: wave frequencies [rad/s], distinct and > 0.

    Returns:
        A (2n+2, 2n+2) and C (1, 2n+2); B is the first unit vector divided by ``mass``.
    """
    n = 2 + 2 * len(omegas)
    a = np.zeros((n, n))
    a[0, 1] = 1.0 / mass
    for i, w in enumerate(omegas):
        k = 2 + 2 * i
        a[0, k] = 1.0 / mass
        a[k, k + 1] = w
        a[k + 1, k] = -w
    c = np.zeros((1, n))
    c[0, 0] = 1.0
    return a, c


def ackermann_gain(a: np.ndarray, c: np.ndarray, poles: Sequence[float]) -> np.ndarray:
    """Observer gain L (n,) that gives A - L C the characteristic polynomial prod (s - pole).

    Ackermann's formula for the dual (observer) problem: L = p(A) O^-1 e_n with O the
    observability matrix (C; C A; ...; C A^(n-1)) and e_n the last unit vector.

    Raises:
        FishConfigError: (A, C) is not observable (e.g. a frequency 0 or twice the same).
    """
    n = a.shape[0]
    if len(poles) != n:
        raise FishConfigError(f"{len(poles)} poles given for an observer of order {n}")
    rows = [c[0]]
    for _ in range(n - 1):
        rows.append(rows[-1] @ a)
    obs = np.array(rows)
    cond = np.linalg.cond(obs)
    if not math.isfinite(cond) or cond > 1e14:
        raise FishConfigError(
            f"observer model not observable (condition number {cond:.3g} of O); the wave "
            "frequencies must be distinct and > 0"
        )
    p_a = np.eye(n)
    for s in poles:
        p_a = p_a @ (a - s * np.eye(n))
    e_n = np.zeros(n)
    e_n[-1] = 1.0
    gain: np.ndarray = p_a @ np.linalg.solve(obs, e_n)
    return gain


def _check_omegas(omegas: Sequence[float]) -> tuple[float, ...]:
    out = tuple(float(w) for w in omegas)
    for w in out:
        if not (math.isfinite(w) and w > 0.0):
            raise FishConfigError(f"observer wave frequency {w} rad/s must be finite and > 0")
    if len(set(out)) != len(out):
        raise FishConfigError(f"observer wave frequencies {list(out)} rad/s must be distinct")
    return out


@dataclass
class _AxisDesign:
    """The discretised observer of one axis at one set of frequencies."""

    omegas: tuple[float, ...]
    gain: np.ndarray  # L (n,)
    ad: np.ndarray  # e^{F dt}
    bu: np.ndarray  # (n,) input column for u
    by: np.ndarray  # (n,) input column for y


def design_axis(mass: float, omegas: Sequence[float], bandwidth: float, dt: float) -> _AxisDesign:
    """Gain by pole placement (all poles at -bandwidth) and exact ZOH discretisation."""
    om = _check_omegas(omegas)
    a, c = oscillator_model(mass, om)
    n = a.shape[0]
    gain = ackermann_gain(a, c, [-bandwidth] * n)
    f = a - np.outer(gain, c[0])
    b = np.zeros(n)
    b[0] = 1.0 / mass
    # exact ZOH of x' = F x + [b, L] (u, y): expm of the augmented matrix (Van Loan)
    aug = np.zeros((n + 2, n + 2))
    aug[:n, :n] = f
    aug[:n, n] = b
    aug[:n, n + 1] = gain
    import scipy.linalg  # lazily: ~0.1 s to import, only this observer needs it

    e = scipy.linalg.expm(aug * dt)
    return _AxisDesign(om, gain, e[:n, :n], e[:n, n].copy(), e[:n, n + 1].copy())


@dataclass
class InternalModelState:
    """The observer's state: x_hat per axis, rows (v, b, q_1, p_1, ...), plus last inputs."""

    x: np.ndarray | None = None  # (3, 2n+2)
    last_u: np.ndarray | None = None  # (3,) u = tau - B(v) v of the previous sample
    last_y: np.ndarray | None = None  # (3,) velocity of the previous sample
    designs: list[_AxisDesign] = field(default_factory=list)


class InternalModelObserver:
    """Bias-plus-oscillators observer on every axis of Eq 3 (module docstring).

    ``step(state, nu, tau, dt, omegas, delay)`` advances over the last interval with the
    inputs of the previous sample, then returns d_hat at this sample advanced by ``delay``
    (the half beat of the averaging) on the oscillators.
    """

    def __init__(
        self, model: AgentModel, omegas: Sequence[float], bandwidth: float, dt: float
    ) -> None:
        """Observer on ``model`` at the given frequencies, all poles at -``bandwidth``."""
        if not (math.isfinite(bandwidth) and bandwidth > 0.0):
            raise FishConfigError(f"observer bandwidth {bandwidth} rad/s must be > 0")
        if not (math.isfinite(dt) and dt > 0.0):
            raise FishConfigError(f"observer period {dt} s must be > 0")
        self.model = model
        self.omegas = _check_omegas(omegas)
        self.bandwidth = float(bandwidth)
        self.dt = float(dt)
        self.masses = (model.params.m11, model.params.m22, model.params.m33)
        self._base = [design_axis(m, self.omegas, self.bandwidth, self.dt) for m in self.masses]

    @property
    def order(self) -> int:
        """States per axis, 2 n + 2."""
        return 2 + 2 * len(self.omegas)

    def initial_state(self) -> InternalModelState:
        """No sample yet (d_hat starts at 0 at the first one)."""
        return InternalModelState(designs=list(self._base))

    def redesign(self, state: InternalModelState, omegas: Sequence[float]) -> None:
        """Re-place the gains for new frequencies (the FLL's), keeping the state x_hat."""
        state.designs = [design_axis(m, omegas, self.bandwidth, self.dt) for m in self.masses]

    def estimate(self, state: InternalModelState, delay: float = 0.0) -> np.ndarray:
        """d_hat (3,) = b + sum of the oscillators advanced by ``delay`` [s] (module doc)."""
        if state.x is None:
            return np.zeros(3)
        d: np.ndarray = state.x[:, 1].copy()
        for j, des in enumerate(state.designs):
            for i, w in enumerate(des.omegas):
                k = 2 + 2 * i
                q, p = state.x[j, k], state.x[j, k + 1]
                th = w * delay
                gain = 1.0 if th <= 0.0 else th / math.sin(th) if th < math.pi else 1.0
                d[j] += gain * (math.cos(th) * q + math.sin(th) * p)
        return d

    def step(
        self,
        state: InternalModelState,
        nu: np.ndarray,
        tau: np.ndarray,
        delay: float = 0.0,
        damping_nu: np.ndarray | None = None,
    ) -> tuple[InternalModelState, np.ndarray]:
        """One step from the (averaged) velocity nu and the (averaged) fin wrench tau.

        Args:
            state: the state (modified in place and returned).
            nu: (3,) the measurement y: velocity [m/s, m/s, rad/s] at this sample.
            tau: (3,) fin wrench [N, N, N m] of the previous interval.
            delay: the delay of the inputs [s] that the oscillators are advanced by.
            damping_nu: (3,) the velocity B(v) v is evaluated at (default ``nu``); the block
                passes the beat-averaged velocity here and, as ``nu``, the level whose
                increments are the averaged increments
                (:class:`fish_plant.filters.IncrementAverage`).

        Returns:
            The state and d_hat (3,) [N, N, N m].

        Raises:
            NonFiniteError: an input is NaN or infinite.
        """
        nu = np.asarray(nu, dtype=float)
        tau = np.asarray(tau, dtype=float)
        v_b = nu if damping_nu is None else np.asarray(damping_nu, dtype=float)
        if not (all_finite_vector(nu) and all_finite_vector(tau) and all_finite_vector(v_b)):
            raise NonFiniteError(
                f"observer input not finite: nu={nu.tolist()}, tau={tau.tolist()}, "
                f"damping_nu={v_b.tolist()}"
            )
        if state.x is None:
            x = np.zeros((3, self.order))
            x[:, 0] = nu  # d_hat(0) = 0: bias and oscillators start at 0
            state.x = x
        else:
            assert state.last_u is not None and state.last_y is not None
            for j, des in enumerate(state.designs):
                state.x[j] = (
                    des.ad @ state.x[j] + des.bu * state.last_u[j] + des.by * (state.last_y[j])
                )
        state.last_u = tau - self.model.b_times_v(v_b)
        state.last_y = nu.copy()
        return state, self.estimate(state, delay)


class FrequencyLockedLoop:
    """Frequency of the dominant oscillation of a signal: SOGI with a frequency-locked loop.

    Second-order generalised integrator (Rodriguez et al. 2006, "New positive-sequence voltage
    detector for grid synchronization", IEEE PESC), with an estimate of the signal's mean so a
    bias does not pull the frequency, and the normalised FLL gain (Rodriguez et al. 2012)::

        e = x - v - m;  v' = w (k e - qv);  qv' = w v;  m' = k_m w e
        w' = -Gamma k w e qv / (v^2 + qv^2)

    integrated semi-implicitly at the control rate. The estimate is clipped to
    [w_min, w_max]: the band the wave model is meant for.
    """

    def __init__(
        self,
        omega0: float,
        dt: float,
        gamma: float = 0.3,
        k: float = math.sqrt(2.0),
        k_mean: float = 0.3,
        omega_min: float = 0.2,
        omega_max: float = 3.0,
    ) -> None:
        """FLL started at ``omega0`` [rad/s], period ``dt`` [s], FLL gain ``gamma`` [1/s]."""
        for name, value in (("omega0", omega0), ("dt", dt), ("gamma", gamma), ("k", k)):
            if not (math.isfinite(value) and value > 0.0):
                raise FishConfigError(f"FLL {name}={value} must be finite and > 0")
        if not (0.0 < omega_min <= omega0 <= omega_max):
            raise FishConfigError(
                f"FLL omega0={omega0} rad/s must lie in [{omega_min}, {omega_max}] rad/s"
            )
        self.dt = float(dt)
        self.gamma = float(gamma)
        self.k = float(k)
        self.k_mean = float(k_mean)
        self.omega_min = float(omega_min)
        self.omega_max = float(omega_max)
        self.omega = float(omega0)
        self.v = 0.0
        self.qv = 0.0
        self.mean = 0.0

    def step(self, x: float) -> float:
        """Push one sample x; returns the frequency estimate [rad/s]."""
        if not math.isfinite(x):
            raise NonFiniteError(f"FLL input {x} is not finite")
        w, dt = self.omega, self.dt
        e = x - self.v - self.mean
        self.v += dt * w * (self.k * e - self.qv)
        self.qv += dt * w * self.v  # semi-implicit: the updated v
        self.mean += dt * self.k_mean * w * e
        norm = self.v * self.v + self.qv * self.qv
        if norm > 1e-18:
            w_dot = -self.gamma * self.k * w * e * self.qv / norm
            self.omega = min(max(w + dt * w_dot, self.omega_min), self.omega_max)
        return self.omega
