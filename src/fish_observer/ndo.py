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

    def initial_state(self) -> NdoState:
        """The state before the first sample: z = 0 and no previous velocity."""
        return NdoState(z=np.zeros(3), last_nu=None)

    def step(
        self, state: NdoState, nu: np.ndarray, tau_prev: np.ndarray, dt: float
    ) -> tuple[NdoState, np.ndarray]:
        """One observer step; returns the new state and d_hat at this sample (Eq 9, 10)."""
        nu = np.asarray(nu, dtype=float)
        tau_prev = np.asarray(tau_prev, dtype=float)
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
