"""Nonlinear disturbance observer, Eq 4-14 (with the typo of Eq 9 corrected, NOTES.md).

  z' = K (B(v) v - tau - K M v) - K z        (Eq 10)
  d_hat = z + K M v                           (Eq 9, second line: d_hat, not d_hat')
For a constant d the error obeys d_tilde' = -K d_tilde (Eq 13), d_tilde(t) = d_tilde(0) e^{-K t}
(Eq 14). The z-equation is linear in z with input held over a step, so it is discretised
exactly (zero-order hold): z+ = e^{-K dt} z + (1 - e^{-K dt}) (B(v) v - tau - K M v).

Which wrench and which velocity feed it (docs/design.md): tau is the cycle-averaged wrench of
the fin command actually sent (after saturation and servo slew), i.e. what the fin makes on
average; v is the tail-beat-averaged velocity. The beat ripple, which the agent model does not
know, would otherwise pass into d_hat at K / (K + j w_beat).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fish_msgs_py.convert import all_finite_vector
from fish_msgs_py.errors import FishConfigError, NonFiniteError
from fish_plant.agent_model import AgentModel
from fish_plant.vec import Vector, floats


@dataclass(frozen=True)
class NdoState:
    """Auxiliary state z of Eq 4 plus the sample it was last advanced from."""

    z: np.ndarray  # (3,) [N, N, N m]
    last_nu: np.ndarray | None = None  # (3,) velocity at the previous sample


class DisturbanceObserver:
    """The NDO of Section 3.1 with gain K [1/s] (paper: K = 0.78).

    Causal use at control step k: ``step(state, nu_k, tau_{k-1}, dt)`` first advances z over
    the last interval with (nu_{k-1}, tau_{k-1}), then returns d_hat_k = z_k + K M nu_k, which
    the controller uses to make tau_k. On the first call z is set so that d_hat starts at 0.
    """

    def __init__(self, model: AgentModel, gain: float) -> None:
        if not (math.isfinite(gain) and gain > 0.0):
            raise FishConfigError(f"NDO gain K={gain} 1/s must be > 0 (Eq 14 needs K > 0)")
        self.model = model
        self.gain = float(gain)
        # the agent model's M is diagonal (Eq 3): M v is then three products, the same floats
        # as the matrix product (whose zero terms only add +0.0, hence the + 0.0 below)
        m = np.asarray(model.M, dtype=float)
        diag = np.diag(np.diag(m))
        self._m_diag: tuple[float, ...] | None = (
            tuple(np.diag(m).tolist()) if m.shape == (3, 3) and np.array_equal(m, diag) else None
        )

    def initial_state(self) -> NdoState:
        """The state before the first sample: z = 0 and no previous velocity."""
        return NdoState(z=np.zeros(3), last_nu=None)

    def step(
        self, state: NdoState, nu: Vector, tau_prev: Vector, dt: float
    ) -> tuple[NdoState, np.ndarray]:
        """One observer step; returns the new state and d_hat at this sample (Eq 9, 10)."""
        if self._m_diag is None:
            return self._step_matrix(state, nu, tau_prev, dt)
        n = floats(nu)
        tp = floats(tau_prev)
        if not (all(map(math.isfinite, n)) and all(map(math.isfinite, tp))):
            raise NonFiniteError(f"NDO input not finite: nu={n}, tau={tp}")
        K = self.gain
        m0, m1, m2 = self._m_diag
        u, v, r = n
        if state.last_nu is None:
            k = -K  # d_hat(0) = 0
            z = (k * (m0 * u + 0.0), k * (m1 * v + 0.0), k * (m2 * r + 0.0))
        else:
            u0, v0, r0 = floats(state.last_nu)
            b0, b1, b2 = self.model.b_times_v_values(u0, v0, r0)
            t0 = b0 - tp[0] - K * (m0 * u0 + 0.0)
            t1 = b1 - tp[1] - K * (m1 * v0 + 0.0)
            t2 = b2 - tp[2] - K * (m2 * r0 + 0.0)
            a = math.exp(-K * dt)
            c = 1.0 - a
            z0, z1, z2 = floats(state.z)
            z = (a * z0 + c * t0, a * z1 + c * t1, a * z2 + c * t2)  # Eq 10, exact over dt
        d_hat = np.array(
            (z[0] + K * (m0 * u + 0.0), z[1] + K * (m1 * v + 0.0), z[2] + K * (m2 * r + 0.0))
        )  # Eq 9
        return NdoState(z=np.array(z), last_nu=np.array(n)), d_hat

    def _step_matrix(
        self, state: NdoState, nu_in: Vector, tau_in: Vector, dt: float
    ) -> tuple[NdoState, np.ndarray]:
        """:meth:`step` with a full (non-diagonal) M, in numpy."""
        nu = np.asarray(nu_in, dtype=float)
        tau_prev = np.asarray(tau_in, dtype=float)
        if not (all_finite_vector(nu) and all_finite_vector(tau_prev)):
            raise NonFiniteError(
                f"NDO input not finite: nu={nu.tolist()}, tau={tau_prev.tolist()}"
            )
        K = self.gain
        M = self.model.M
        if state.last_nu is None:
            z = -K * (M @ nu)  # d_hat(0) = 0
        else:
            nu0 = state.last_nu
            target = self.model.b_times_v(nu0) - tau_prev - K * (M @ nu0)
            a = math.exp(-K * dt)
            z = a * state.z + (1.0 - a) * target  # Eq 10, exact for inputs held over dt
        d_hat = z + K * (M @ nu)  # Eq 9
        return NdoState(z=z, last_nu=nu.copy()), d_hat
