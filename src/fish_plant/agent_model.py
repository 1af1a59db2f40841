"""Agent (control-oriented) model of the fish, Eq 3: M v' + B(v) v = tau + d.

M and B(v) are built from the same ``FishParams`` as the exact plant, so the only difference
between agent and plant is the fin: the agent sees the cycle-averaged fin wrench (exact Bessel
average of Eq 43, NOTES.md), the plant the instantaneous Lighthill wrench. What the averaging
leaves out (the beat ripple and its rectified recoil) is part of the lumped disturbance d that
the observer estimates; docs/design.md gives the measured size of that gap.
"""

from __future__ import annotations

import math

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
        return np.array(self.b_times_v_values(float(nu[0]), float(nu[1]), float(nu[2])))

    def b_times_v_values(self, u: float, v: float, r: float) -> tuple[float, float, float]:
        """:meth:`b_times_v` of nu = (u, v, r) as three floats (the per-step form)."""
        p = self.params
        return (
            -p.m22 * v * r + (p.x_u + p.x_uu * abs(u)) * u,
            p.m11 * u * r + (p.y_v + p.y_vv * abs(v)) * v + p.y_r * r,
            -(p.m11 - p.m22) * u * v + p.n_v * v + (p.n_r + p.n_rr * abs(r)) * r,
        )

    def acceleration(self, nu: np.ndarray, tau: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Acceleration v' = M^-1 (tau + d - B(v) v) (Eq 3)."""
        nu_dot: np.ndarray = self.M_inv @ (np.asarray(tau) + np.asarray(d) - self.b_times_v(nu))
        return nu_dot

    def fin_wrench(self, freq_hz: float, bias: float) -> np.ndarray:
        """Mean wrench of the fin at (freq, bias): exact cycle average of Eq 43."""
        return mean_fin_wrench(self.params, freq_hz, bias)


def lateral_force(params: FishParams, d: np.ndarray) -> float:
    """The side force [N] a disturbance d = (X, Y, N) leaves on the fish once compensated.

    The fin cancels a yaw torque N only with its side force (Tz = -c_t Fy, Section 3.4):
    Fy = N / c_t, which pushes the fish sideways as much as Y does, so the lateral force the
    fish has to crab against is Y + N / c_t (docs/design.md, "use of the whole estimate").
    """
    return float(d[1]) + float(d[2]) / params.c_t


def disturbance_crab_angle(params: FishParams, force_y: float, u: float) -> float:
    """Crab angle [rad] a steady side force ``force_y`` [N] makes at surge speed u [m/s].

    On a straight course (r = 0) the sway and yaw rows of Eq 3 hold the fish at sway v with
    the fin's side force Fy also balancing the Munk moment (m11 - m22) u v (yaw row:
    c_t Fy = (m11 - m22) u v + N):
      sway: (Y_v + Y_vv |v|) v = Fy + Y,  so  (c + Y_vv |v|) v = Y + N / c_t = force_y,
    with c = Y_v - (m11 - m22) u / c_t (as in ``steady_turn_sway``); v has the sign of
    force_y and the course differs from the heading by atan2(v, u). ``u`` is floored at
    0.02 m/s (a fish barely moving has no defined course; 16 % of the cruise speed).
    """
    p = params
    u = max(float(u), 0.02)
    f = abs(float(force_y))
    c = max(p.y_v - (p.m11 - p.m22) * u / p.c_t, 1e-9)
    if p.y_vv > 0.0:
        mag = (-c + math.sqrt(c * c + 4.0 * p.y_vv * f)) / (2.0 * p.y_vv)
    else:
        mag = f / c
    v = math.copysign(mag, float(force_y))
    return math.atan2(v, u)
