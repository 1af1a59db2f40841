"""The PID and SMC baselines of the paper's comparison (Section 4, Figs. 5 and 12-14).

Five baselines, each a controller block with the one interface of
:class:`~fish_controller.blocks.ControllerBlock`, each driving the same
:class:`~fish_controller.fin_inverse.FinInverse` (Section 3.4) under the same fin limits and
servo slew as the paper's DOB-ASMC (their entries: :mod:`fish_controller.registry`):

==========  ==========================================================  =================
kind        law                                                         NDO estimate
==========  ==========================================================  =================
``pid``     PID on the along-track error + PID on the LOS heading error  ignored
``dob_pid`` the same                                                    subtracted
``smc``     conventional SMC, s = e' + lambda e on the same errors        ignored
``dob_smc`` the same ("conventional sliding mode with observer", Fig. 5)  subtracted
``dob_mpc`` LTV MPC along the reference (:mod:`fish_controller.mpc`)    in the prediction
==========  ==========================================================  =================

What every baseline acts on, the path-frame errors and the line-of-sight heading they share:
:mod:`fish_controller.baseline_block` (docs/baselines.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fish_controller.asmc import sat
from fish_controller.baseline_block import (
    BaselineBlock,
    check_gains,
    crab_angle,
    los_heading,
    path_errors,
)
from fish_controller.trajectories import RefSample, Trajectory
from fish_msgs_py.errors import FishConfigError
from fish_plant.params import FishParams

# ---------------------------------------------------------------------------------------------
# gains
# ---------------------------------------------------------------------------------------------
#: The paper's PID gains (Section 4), used as the sweep's starting point. They are read as
#: gains per unit inertia (tau = M (Kp e + Ki int e + Kd e')), so that they carry over to this
#: fish's M (m11 = 4.04 kg, m33 = 0.0352 kg m^2) instead of to its force authority.
PAPER_PID = {"kp": 19.08, "ki": 1.02, "kd": 0.1}


@dataclass(frozen=True)
class PidGains:
    """PID gains in acceleration units (multiplied by m11 or m33 of Eq 3 to give tau).

    Defaults: best of the sweep on the ``tuning`` scenario (launch_scripts/tune_baselines.py,
    table in docs/baselines.md), started from the paper's Kp 19.08, Ki 1.02, Kd 0.1.
    """

    kp_x: float = 1.1925  # 1/s^2, along-track P (paper 19.08; sweep)
    ki_x: float = 0.06375  # 1/s^3, along-track I (paper 1.02; sweep)
    kd_x: float = 0.1  # 1/s, along-track D on x_e' (paper 0.1; sweep)
    kp_psi: float = 19.08  # 1/s^2, heading P (paper 19.08; sweep)
    ki_psi: float = 1.02  # 1/s^3, heading I (paper 1.02; sweep)
    kd_psi: float = 0.4  # 1/s, heading D on psi_e' (paper 0.1; sweep)
    lookahead: float = 0.35  # m, LOS Delta (start: the guidance's 0.35 m; sweep)
    k_iy: float = 0.1  # 1/s, ILOS integral of the cross-track error (sweep)
    crab_feedforward: bool = True  # steady-turn crab angle in psi_los (sweep)
    model_feedforward: bool = False  # yaw part of tau_ff = B(nu_d) nu_d (sweep)
    i_limit: float = 0.5  # -, |integral term| <= i_limit x the fin's authority (anti-windup)

    def __post_init__(self) -> None:
        """Every gain finite and >= 0, the switches bool, lookahead > 0 (FishConfigError)."""
        check_gains(self, "PID")
        if self.lookahead <= 0.0:
            raise FishConfigError(f"PID gain lookahead={self.lookahead} m must be > 0")


@dataclass(frozen=True)
class SmcGains:
    """Conventional sliding mode on the position and heading errors, s = e' + lambda e.

    Reaching law s' = -h s - k sat(s / phi) (the sat boundary layer replaces sgn, as in the
    DOB-ASMC). Defaults: best of the sweep on ``tuning`` (docs/baselines.md), started from
    the paper's c1 = 1.25 (as lambda), h = 15 and c2 = 1.06 (as k), Section 4.
    """

    lambda_x: float = 2.5  # 1/s, along-track surface slope (paper c1 1.25; sweep)
    h_x: float = 1.875  # 1/s, along-track reaching bandwidth (paper h 15; sweep)
    k_x: float = 0.033125  # m/s^2, along-track switching gain (paper c2 1.06; sweep)
    phi_x: float = 0.01  # m/s, along-track boundary layer (the DOB-ASMC's phi_u)
    lambda_psi: float = 2.5  # 1/s, heading surface slope (paper c1 1.25; sweep)
    h_psi: float = 3.75  # 1/s, heading reaching bandwidth (paper h 15; sweep)
    k_psi: float = 0.00828125  # rad/s^2, heading switching gain (paper c2 1.06; sweep)
    phi_psi: float = 0.02  # rad/s, heading boundary layer (the DOB-ASMC's phi_r)
    lookahead: float = 0.35  # m, LOS Delta (start: the guidance's 0.35 m; sweep)
    crab_feedforward: bool = True  # steady-turn crab angle in psi_los (sweep)

    def __post_init__(self) -> None:
        """Every gain finite and >= 0, the switch bool, lookahead and phi > 0 (FishConfigError)."""
        check_gains(self, "SMC")
        if self.lookahead <= 0.0 or self.phi_x <= 0.0 or self.phi_psi <= 0.0:
            raise FishConfigError(
                f"SMC gains lookahead={self.lookahead} m, phi_x={self.phi_x} m/s, "
                f"phi_psi={self.phi_psi} rad/s must be > 0"
            )


# ---------------------------------------------------------------------------------------------
# blocks
# ---------------------------------------------------------------------------------------------
class PidBlock(BaselineBlock):
    """PID (and DOB-PID): surge from the along-track error, yaw from the LOS heading error.

      tau_x   = B(nu_d) nu_d [0] - m11 (kp_x x_e + ki_x int x_e + kd_x x_e')   (- d_hat_x)
      tau_psi = B(nu_d) nu_d [2] - m33 (kp_psi e + ki_psi int e + kd_psi e')   (- d_hat_psi)
    with e = psi - psi_los, nu_d = (u_d, v_ss, r_d) the agent model's steady motion along the
    reference (Eq 3; the surge part is the drag feedforward at u_d), d_hat of Eq 9 subtracted
    for ``dob_pid``. Anti-windup: an integrator stops while the fin saturates in the direction
    it pushes, and its term is clamped to ``i_limit`` times the fin's authority.
    """

    def __init__(
        self,
        params: FishParams,
        gains: PidGains,
        rate: float,
        trajectory: Trajectory,
        use_observer: bool,
    ) -> None:
        """The PID block; ``use_observer`` subtracts d_hat (DOB-PID)."""
        super().__init__(params, rate, trajectory, use_observer)
        self.gains = gains
        self.i_x = 0.0  # m s
        self.i_psi = 0.0  # rad s
        self.i_y = 0.0  # m s, ILOS state

    def law(
        self, t: float, eta: np.ndarray, nu: np.ndarray, d_hat: np.ndarray, ref: RefSample
    ) -> tuple[float, float, float | None]:
        """(tau_x, tau_psi, None) of the class docstring's law."""
        g, p, dt = self.gains, self.params, self.dt
        e = path_errors(ref, eta, nu)
        beta, v_ss = crab_angle(p, e.u_d, e.r_d) if g.crab_feedforward else (0.0, 0.0)
        beta_c = self.current_crab(ref)  # issue 10: the shared current estimate (dob_pid)
        los = los_heading(
            e, float(eta[2]), float(nu[2]), g.lookahead, beta + beta_c, self.i_y, g.k_iy
        )
        ff = self.model.b_times_v(np.array([e.u_d, v_ss, e.r_d]))
        ff_x = float(ff[0])
        ff_psi = float(ff[2]) if g.model_feedforward else 0.0
        # conditional integration against the last fin command's saturation
        fin = self._last_fin
        stop_x = fin is not None and (
            (fin.saturated_freq and e.x_e < 0.0)
            or (fin.command.freq <= p.f_min + 1e-9 and e.x_e > 0.0)
        )
        bias = fin.command.bias if fin is not None else 0.0
        # + bias -> + Fy -> - tau_psi: a positive heading error asks for + bias
        stop_psi = fin is not None and fin.saturated_bias and bias * los.error > 0.0
        if not stop_x:
            self.i_x += dt * e.x_e
        if not stop_psi:
            self.i_psi += dt * los.error
        if g.k_iy > 0.0:
            self.i_y += (
                dt * e.y_e * g.lookahead**2 / (g.lookahead**2 + (e.y_e + g.k_iy * self.i_y) ** 2)
            )
        t_max = p.c_t * p.max_thrust * math.sin(p.bias_max)
        if g.ki_x > 0.0:
            lim = g.i_limit * p.max_thrust / (p.m11 * g.ki_x)
            self.i_x = min(max(self.i_x, -lim), lim)
        if g.ki_psi > 0.0:
            lim = g.i_limit * t_max / (p.m33 * g.ki_psi)
            self.i_psi = min(max(self.i_psi, -lim), lim)
        tau_x = ff_x - p.m11 * (g.kp_x * e.x_e + g.ki_x * self.i_x + g.kd_x * e.x_e_dot)
        tau_psi = ff_psi - p.m33 * (
            g.kp_psi * los.error + g.ki_psi * self.i_psi + g.kd_psi * los.error_dot
        )
        if self.use_observer:
            tau_x -= float(d_hat[0])
            tau_psi -= float(d_hat[2])
        return tau_x, tau_psi, None


class SmcBlock(BaselineBlock):
    """Conventional SMC (and DOB-SMC) on the position and heading errors directly.

    Surfaces (no velocity correction of Eq 22; DOB-SMC crabs into the shared current
    estimate, :mod:`fish_controller.baseline_block`):
      s_x = x_e' + lambda_x x_e,      s_psi = e' + lambda_psi e,   e = psi - psi_los.
    Setting s' = -h s - k sat(s / phi) and solving for the actuated accelerations (u' in
    x_e'' through cos psi_e; r' in e''), with the agent model of Eq 3 for u', r':
      u'* cos psi_e = u_d' - lambda_x x_e' + (u sin psi_e + v cos psi_e)(r - r_d)
                      - r_d' y_e - r_d y_e' - h_x s_x - k_x sat(s_x / phi_x)
      r'* = r_d' - lambda_psi e' - h_psi s_psi - k_psi sat(s_psi / phi_psi)
      tau_x = m11 u'* + [B(v) v]_x (- d_hat_x),   tau_psi = m33 r'* + [B(v) v]_psi (- d_hat_psi)
    (the sway acceleration's share of x_e'' and the LOS term's second derivative are left to
    the switching term).
    """

    def __init__(
        self,
        params: FishParams,
        gains: SmcGains,
        rate: float,
        trajectory: Trajectory,
        use_observer: bool,
    ) -> None:
        """The SMC block; ``use_observer`` subtracts d_hat (DOB-SMC)."""
        super().__init__(params, rate, trajectory, use_observer)
        self.gains = gains

    def law(
        self, t: float, eta: np.ndarray, nu: np.ndarray, d_hat: np.ndarray, ref: RefSample
    ) -> tuple[float, float, float | None]:
        """(tau_x, tau_psi, None) of the class docstring's law."""
        g, p = self.gains, self.params
        e = path_errors(ref, eta, nu)
        beta = crab_angle(p, e.u_d, e.r_d)[0] if g.crab_feedforward else 0.0
        beta += self.current_crab(ref)  # issue 10: the shared current estimate (dob_smc)
        u, v, r = float(nu[0]), float(nu[1]), float(nu[2])
        los = los_heading(e, float(eta[2]), r, g.lookahead, beta)
        s_x = e.x_e_dot + g.lambda_x * e.x_e
        s_psi = los.error_dot + g.lambda_psi * los.error
        ce, se = math.cos(e.psi_e), math.sin(e.psi_e)
        acc_x = (
            e.u_d_dot
            - g.lambda_x * e.x_e_dot
            + (u * se + v * ce) * (r - e.r_d)
            - e.r_d_dot * e.y_e
            - e.r_d * e.y_e_dot
            - g.h_x * s_x
            - g.k_x * sat(s_x / g.phi_x)
        ) / max(ce, 0.5)
        acc_r = (
            e.r_d_dot
            - g.lambda_psi * los.error_dot
            - g.h_psi * s_psi
            - g.k_psi * sat(s_psi / g.phi_psi)
        )
        bv = self.model.b_times_v(nu)
        tau_x = p.m11 * acc_x + float(bv[0])
        tau_psi = p.m33 * acc_r + float(bv[2])
        if self.use_observer:
            tau_x -= float(d_hat[0])
            tau_psi -= float(d_hat[2])
        return tau_x, tau_psi, None


# ---------------------------------------------------------------------------------------------
# tuned gains of the dob_* variants
# ---------------------------------------------------------------------------------------------
#: dob_pid's gains: the best of the tuning sweep (launch_scripts/tune_baselines.py on the
#: ``tuning`` scenario only; table in docs/baselines.md). ``pid`` has the PidGains defaults.
DOB_PID_GAINS = PidGains(
    kp_x=0.59625,
    ki_x=0.1275,
    kd_x=0.2,
    kp_psi=19.08,
    ki_psi=1.02,
    kd_psi=0.025,
    lookahead=0.35,
    k_iy=0.1,
    crab_feedforward=True,
    model_feedforward=False,
)
#: dob_smc's gains, from the same sweep. ``smc`` has the SmcGains defaults.
DOB_SMC_GAINS = SmcGains(
    lambda_x=5.0,
    h_x=0.9375,
    k_x=0.06625,
    lambda_psi=2.5,
    h_psi=3.75,
    k_psi=0.0165625,
    lookahead=0.35,
    crab_feedforward=True,
)
