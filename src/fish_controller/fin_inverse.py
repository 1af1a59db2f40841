"""Fin inverse (Section 3.4): virtual wrench -> tail-beat frequency and bias, within limits.

The fin has two inputs for three wrench components, and its mean wrench (exact cycle average
of Eq 43, NOTES.md) is F(f, delta_0) = a0 f^2 [cos delta_0, sin delta_0, -c_t sin delta_0]
with a0 = 1/2 K_t m_t L^2 delta_A (2 pi)^2 J1(delta_A). Sway force and yaw torque are tied:
Tz = -c_t Fy. The inverse therefore serves surge and yaw: it asks for the side force
Fy* = -tau_psi / c_t that makes the yaw torque, and solves for the point of the fin's
reachable set {F (cos d, sin d): F in [a0 f_min^2, a0 f_max^2], |d| <= bias_max} closest to
(tau_x, Fy*) in the force plane, the side-force error weighted by ``yaw_weight``. This is
closed form (no fsolve), never NaN, and exact whenever the request is reachable. Then the
servo rate limits are applied relative to the previous command. The residual
tau - F(f, delta_0) is returned, in all three axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fish_msgs_py.errors import NonFiniteError
from fish_plant.fin import mean_fin_wrench
from fish_plant.params import FishParams, j1


@dataclass(frozen=True)
class FinCommand:
    """Command to the caudal fin (topic /fish/fin/command)."""

    freq: float  # Hz, tail-beat frequency
    bias: float  # rad, delta_0
    amplitude: float  # rad, delta_A (constant pi/4, Section 3.4)


@dataclass(frozen=True)
class FinInverseResult:
    """One solve of the fin inverse: the command and how much of the request it meets."""

    command: FinCommand
    tau_requested: np.ndarray  # (3,) the virtual wrench on the fin's manifold
    tau_achieved: np.ndarray  # (3,) mean wrench of the command
    residual: np.ndarray  # (3,) requested - achieved
    saturated_freq: bool
    saturated_bias: bool


class FinInverse:
    """Closed-form inverse of the averaged fin map with saturation and servo slew."""

    def __init__(self, params: FishParams, yaw_weight: float = 4.0) -> None:
        """The inverse for the fin of ``params`` (a0 of the module docstring)."""
        # yaw_weight: weight of the side-force (yaw) error against the surge error when the
        # request is out of reach; > 1 gives heading priority, since heading makes the path
        # and a surge surplus is corrected by the along-track feedback (docs/design.md).
        self.params = params
        self.yaw_weight = float(yaw_weight)
        self.a0 = (
            0.5
            * params.fin_gain
            * params.delta_a
            * (2.0 * math.pi) ** 2
            * float(j1(params.delta_a))
        )
        self.f_min_force = self.a0 * params.f_min**2
        self.f_max_force = self.a0 * params.f_max**2

    def virtual_wrench(self, tau_x: float, tau_psi: float) -> np.ndarray:
        """The wrench the fin is asked for: (tau_x, -tau_psi / c_t, tau_psi)."""
        return np.array([tau_x, -tau_psi / self.params.c_t, tau_psi])

    def solve(
        self, tau_x: float, tau_psi: float, previous: FinCommand | None, dt: float
    ) -> FinInverseResult:
        """Frequency and bias for the surge force tau_x [N] and yaw torque tau_psi [N m]."""
        p = self.params
        if not (math.isfinite(tau_x) and math.isfinite(tau_psi)):
            raise NonFiniteError(
                f"fin inverse input not finite: tau_x={tau_x} N, tau_psi={tau_psi} N m"
            )
        fy = -tau_psi / p.c_t
        mag = math.hypot(tau_x, fy)
        ang = math.atan2(fy, tau_x)
        bmax = p.bias_max
        if abs(ang) <= bmax:
            force, bias = mag, ang
        else:
            # nearest point on the boundary ray of the sector on the side of the request
            bias = math.copysign(bmax, fy if fy != 0.0 else 1.0)
            cb, sb = math.cos(bias), math.sin(bias)
            wy = self.yaw_weight
            force = max(0.0, (tau_x * cb + wy * fy * sb) / (cb * cb + wy * sb * sb))
        if force > self.f_max_force:
            force = self.f_max_force
        elif force < self.f_min_force:
            force = self.f_min_force
        freq = math.sqrt(force / self.a0) if force > 0.0 else 0.0
        if force <= 0.0:
            bias = 0.0  # no thrust wanted: centre the tail rather than park it at a limit
        if previous is not None:  # servo slew limits (the plant's servo has the same)
            df = p.f_slew * dt
            db = p.bias_slew * dt
            freq = min(max(freq, previous.freq - df), previous.freq + df)
            bias = min(max(bias, previous.bias - db), previous.bias + db)
        freq = min(max(freq, p.f_min), p.f_max)
        bias = min(max(bias, -bmax), bmax)
        cmd = FinCommand(freq=freq, bias=bias, amplitude=p.delta_a)
        achieved = mean_fin_wrench(p, freq, bias)
        requested = np.array([tau_x, fy, tau_psi])
        return FinInverseResult(
            command=cmd,
            tau_requested=requested,
            tau_achieved=achieved,
            residual=requested - achieved,
            saturated_freq=freq >= p.f_max - 1e-9,
            saturated_bias=abs(bias) >= bmax - 1e-9,
        )
