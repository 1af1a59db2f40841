"""Inverse sliding mode on surge and yaw rate (Section 3.3, Eq 30) driving the fin inverse.

The paper's adaptive inverse sliding mode control (ASMC) is a cascade of blocks
(docs/design.md, sections 6-7); this module is its sliding-mode part. The adaptation, the
current estimate (Eq 35, or the kinematic current law), lives in the guidance
(:mod:`fish_controller.guidance`), which hands this law the velocity correction u_r, r_r.

Why not Eq 30 literally: Eq 30 asks for a full 3-DOF wrench through J^-1 of a 3x3, but the
single fin makes only two independent components, and its sway force is tied to its yaw
torque (Tz = -c_t Fy). Applied literally on the exact plant, the lateral part of Eq 30 is never
delivered, the lateral error is uncontrolled and the current estimate winds up (NOTES.md).
The design here keeps the paper's blocks and wires them as a cascade (docs/design.md):

  guidance (Eq 16-22, 35)  ->  u_r, r_r   (the velocity correction turns lateral error into
                                           a yaw-rate demand, Eq 22)
  sliding mode (this file) ->  tau_u, tau_r on the surfaces s_u = u - u_r, s_r = r - r_r with
                               the reaching law s' = -h s - c2 sat(s / phi) (the sat boundary
                               layer replaces sgn of Eq 30 against chattering):
      tau = M (x_r' - h s - c2 sat(s/phi)) + B(v) v - d_hat      (Eq 30 restricted to u, r,
                                                                  with its typos corrected)
  fin inverse              ->  (f, delta_0) nearest to (tau_u, -tau_r / c_t) in the fin's set.

With the NDO error e_d = d - d_hat, each surface obeys s' = -h s - c2 sat(s/phi) + e_d / m,
so |s| converges to within phi, or to |e_d| / (m h) when that is larger, whenever the fin is
not saturated. The paper's c2 = 1.06 and h = 15 act on its position-level surface at 10x the
speed and 50x the force of this fish: the gains here are the same reaching law scaled to the
fish's authority and to the half-beat delay of the tail-beat average (docs/design.md, gains).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fish_controller.fin_inverse import FinCommand, FinInverse, FinInverseResult
from fish_msgs_py.errors import FishConfigError, NonFiniteError
from fish_plant.agent_model import AgentModel
from fish_plant.vec import Vector, floats


@dataclass(frozen=True)
class InverseSlidingModeGains:
    """Reaching-law gains of the surge and yaw sliding surfaces (Eq 30; paper c2, h)."""

    h_u: float = 0.5  # 1/s, surge surface bandwidth (open loop 0.27 1/s; tuning scenario)
    h_r: float = 3.0  # 1/s, yaw-rate surface bandwidth (open loop 2.8 1/s)
    c2_u: float = 0.004  # m/s^2, switching gain: 20 % of the fin's surge authority 0.022 m/s^2
    c2_r: float = 0.04  # rad/s^2, 20 % of the fin's yaw authority 0.18 rad/s^2
    phi_u: float = 0.01  # m/s, boundary layer (10 % of cruise speed)
    phi_r: float = 0.02  # rad/s, boundary layer (20 % of the steering yaw rates)
    tau_d: float = 0.3  # s, derivative filter of u_r, r_r (two beats at 3.3 Hz)
    beat_sync: bool = False  # average nu over one beat in fin phase (fish_plant.beat)

    def __post_init__(self) -> None:
        """Every gain finite and >= 0, the boundary layers > 0 (FishConfigError names it)."""
        for name in ("h_u", "h_r", "c2_u", "c2_r", "phi_u", "phi_r", "tau_d"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                raise FishConfigError(f"sliding-mode gain {name}={value!r} must be >= 0")
        if self.phi_u <= 0.0 or self.phi_r <= 0.0:
            raise FishConfigError(
                f"boundary layers phi_u={self.phi_u}, phi_r={self.phi_r} must be > 0"
            )


@dataclass(frozen=True)
class InverseSlidingModeState:
    """The law's memory: last references, their filtered derivatives, the last command."""

    last_u_r: float | None = None
    last_r_r: float | None = None
    u_r_dot: float = 0.0  # m/s^2, filtered derivative of u_r
    r_r_dot: float = 0.0  # rad/s^2, filtered derivative of r_r
    last_command: FinCommand | None = None


@dataclass(frozen=True)
class InverseSlidingModeOutput:
    """What the law computed at one step."""

    tau: np.ndarray  # (3,) virtual control on the fin's manifold [N, N, N m]
    sliding_surface: np.ndarray  # (2,) s_u [m/s], s_r [rad/s]
    fin: FinInverseResult


def sat(x: float) -> float:
    """Saturation function of the boundary layer (replaces sgn of Eq 30)."""
    return min(1.0, max(-1.0, x))


class InverseSlidingMode:
    """Sliding mode on (u, r) plus fin inverse (Eq 30 on u, r); one ``step`` per period."""

    def __init__(
        self, model: AgentModel, gains: InverseSlidingModeGains, fin_inverse: FinInverse
    ) -> None:
        """The law on the agent model (Eq 3) driving ``fin_inverse``."""
        self.model = model
        self.gains = gains
        self.fin_inverse = fin_inverse

    def initial_state(self, command: FinCommand | None = None) -> InverseSlidingModeState:
        """No reference seen yet; ``command`` is the one the servo slew starts from."""
        return InverseSlidingModeState(last_command=command)

    def step(
        self,
        state: InverseSlidingModeState,
        nu: Vector,
        u_r: float,
        r_r: float,
        d_hat: Vector,
        dt: float,
    ) -> tuple[InverseSlidingModeState, InverseSlidingModeOutput]:
        """The virtual control tau and the fin command from nu, the references and d_hat.

        Args:
            state: the law's state before this step.
            nu: (3,) tail-beat averaged velocity u, v [m/s], r [rad/s].
            u_r: surge reference [m/s] (Eq 22).
            r_r: yaw-rate reference [rad/s] (Eq 22).
            d_hat: (3,) disturbance estimate [N, N, N m] (Eq 9), subtracted (Eq 30).
            dt: control period [s].

        Returns:
            The new state and this step's output.

        Raises:
            NonFiniteError: an input is NaN or infinite.
        """
        n = floats(nu)
        d = floats(d_hat)
        if not (
            all(map(math.isfinite, n))
            and all(map(math.isfinite, d))
            and math.isfinite(u_r)
            and math.isfinite(r_r)
        ):
            raise NonFiniteError(
                f"controller input not finite: nu={n}, u_r={u_r}, r_r={r_r}, d_hat={d}"
            )
        g = self.gains
        p = self.model.params
        # x_r' by a filtered ("dirty") derivative, time constant tau_d: a raw difference at
        # 100 Hz multiplies the small beat residue of the averaged signals by 100
        a = dt / (g.tau_d + dt)
        u_r_dot = state.u_r_dot
        r_r_dot = state.r_r_dot
        if state.last_u_r is not None and state.last_r_r is not None:
            u_r_dot += a * ((u_r - state.last_u_r) / dt - u_r_dot)
            r_r_dot += a * ((r_r - state.last_r_r) / dt - r_r_dot)
        s_u = n[0] - u_r
        s_r = n[2] - r_r
        bv = self.model.b_times_v_values(n[0], n[1], n[2])
        tau_u = p.m11 * (u_r_dot - g.h_u * s_u - g.c2_u * sat(s_u / g.phi_u)) + bv[0] - d[0]
        tau_r = p.m33 * (r_r_dot - g.h_r * s_r - g.c2_r * sat(s_r / g.phi_r)) + bv[2] - d[2]
        fin = self.fin_inverse.solve(tau_u, tau_r, state.last_command, dt)
        out = InverseSlidingModeOutput(
            tau=fin.tau_requested,
            sliding_surface=np.array([s_u, s_r]),
            fin=fin,
        )
        return InverseSlidingModeState(
            last_u_r=u_r,
            last_r_r=r_r,
            u_r_dot=u_r_dot,
            r_r_dot=r_r_dot,
            last_command=fin.command,
        ), out
