"""Agent (control-oriented) model of the fish, Eq 3: M v' + B(v) v = tau + d.

M and B(v) are built from the same ``FishParams`` as the exact plant, so the only difference
between agent and plant is the fin: the agent sees the cycle-averaged fin wrench (exact Bessel
average of Eq 43, NOTES.md), the plant the instantaneous Lighthill wrench. What the averaging
leaves out (the beat ripple and its rectified recoil) is part of the lumped disturbance d that
the observer estimates; docs/design.md gives the measured size of that gap.
"""

from __future__ import annotations

import numpy as np

from fish_plant.fin import mean_fin_wrench
from fish_plant.params import FishParams


class AgentModel:
    """M, B(v) v and the averaged fin map of the agent model (Eq 3, Eq 46 in exact form)."""

    def __init__(self, params: FishParams) -> None:
        self.params = params
        self.M = np.diag([params.m11, params.m22, params.m33])
        self.M_inv = np.diag([1.0 / params.m11, 1.0 / params.m22, 1.0 / params.m33])

    def b_times_v(self, nu: np.ndarray) -> np.ndarray:
        """B(v) v [N, N, N m]: Coriolis-centripetal (rigid body + added mass) and damping."""
        p = self.params
        u, v, r = float(nu[0]), float(nu[1]), float(nu[2])
        return np.array(
            [
                -p.m22 * v * r + (p.x_u + p.x_uu * abs(u)) * u,
                p.m11 * u * r + (p.y_v + p.y_vv * abs(v)) * v + p.y_r * r,
                -(p.m11 - p.m22) * u * v + p.n_v * v + (p.n_r + p.n_rr * abs(r)) * r,
            ]
        )

    def acceleration(self, nu: np.ndarray, tau: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Acceleration v' = M^-1 (tau + d - B(v) v) (Eq 3)."""
        nu_dot: np.ndarray = self.M_inv @ (np.asarray(tau) + np.asarray(d) - self.b_times_v(nu))
        return nu_dot

    def fin_wrench(self, freq_hz: float, bias: float) -> np.ndarray:
        """Mean wrench of the fin at (freq, bias): exact cycle average of Eq 43."""
        return mean_fin_wrench(self.params, freq_hz, bias)
