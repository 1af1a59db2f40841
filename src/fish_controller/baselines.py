"""Baseline controllers of the paper's comparison (Section 4, Figs. 5 and 12-14).

Five baselines, each a controller block with the ``ControllerBlock.step`` signature, each
driving the same :class:`~fish_controller.fin_inverse.FinInverse` (Section 3.4) under the same
fin limits and servo slew as the paper's DOB-ASMC:

==========  ==========================================================  =================
kind        law                                                         NDO estimate
==========  ==========================================================  =================
``pid``     PID on the along-track error + PID on the LOS heading error  ignored
``dob_pid`` the same                                                    subtracted
``smc``     conventional SMC, s = e' + lambda e on the same errors        ignored
``dob_smc`` the same ("conventional sliding mode with observer", Fig. 5)  subtracted
``dob_mpc`` LTV MPC along the reference (:mod:`fish_controller.mpc`)    in the prediction
==========  ==========================================================  =================

What every baseline acts on (docs/baselines.md):

- the reference sample eta_d(t) and its derivatives straight from the trajectory (the
  reference pose x_d, y_d, psi_d of Eq 17 that the guidance publishes is the same point,
  because the baselines have no current estimate: v_f_hat = 0 throughout);
- the pose eta as measured (its beat ripple is below 1 mm and 5 mrad) and the velocity nu
  averaged over one tail beat (the same ``TailBeatFilter`` as the DOB-ASMC, NOTES.md: the raw
  yaw rate ripples by as much as steering needs);
- NOT the velocity correction u_r, r_r of Eq 22 and NOT the adaptive current estimate of
  Eq 35 (both are the paper's contribution); the ``u_r``, ``r_r`` arguments are ignored.

Errors are taken in the path frame, Eq 16 with psi replaced by psi_d (the frame the MPC
linearises in, and the cross-track error of line-of-sight guidance):
  x_e = cos(psi_d) (x - x_d) + sin(psi_d) (y - y_d)      (along-track, + = ahead)
  y_e = -sin(psi_d) (x - x_d) + cos(psi_d) (y - y_d)     (cross-track, + = left of the path)
  psi_e = psi - psi_d                                     (Eq 18)
and, from Eq 1 and the rotating path frame (the analogue of Eq 19),
  x_e' = u cos psi_e - v sin psi_e - u_d + r_d y_e
  y_e' = u sin psi_e + v cos psi_e - r_d x_e.
The fish is underactuated (one fin, sway tied to yaw: Fy = -tau_psi / c_t), so the lateral
error is steered through the heading, by the classic line-of-sight law (Fossen 2011, Sec.
10.3.2; not in the paper, which gives no baseline structure):
  psi_los = psi_d - beta_ss - atan((y_e + k_iy Y) / Delta),   Y' = y_e   (ILOS if k_iy > 0)
where beta_ss is the model's steady-turn crab angle at (u_d, r_d) if ``crab_feedforward``
(the fish slides outwards in a turn by up to 17 degrees, ``guidance.steady_turn_sway``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from fish_controller.blocks import CONTROLLER_FACTORIES, ControlStep
from fish_controller.fin_inverse import FinCommand, FinInverse, FinInverseResult
from fish_controller.guidance import steady_turn_sway
from fish_controller.trajectories import RefSample, Trajectory
from fish_msgs_py.errors import FishConfigError, NonFiniteError
from fish_plant.agent_model import AgentModel
from fish_plant.filters import TailBeatFilter
from fish_plant.params import FishParams

#: Baseline kinds this module registers in ``CONTROLLER_FACTORIES``.
BASELINES = ("pid", "dob_pid", "smc", "dob_smc", "dob_mpc")


# ---------------------------------------------------------------------------------------------
# gains
# ---------------------------------------------------------------------------------------------
def _check_gains(obj: Any, what: str) -> None:
    """Every float field finite and >= 0, every bool field a bool (FishConfigError names it)."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if f.type in ("bool", bool):
            if not isinstance(value, bool):
                raise FishConfigError(f"{what} gain {f.name}={value!r} must be true or false")
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise FishConfigError(f"{what} gain {f.name}={value!r} must be a number")
        if not (math.isfinite(value) and value >= 0.0):
            raise FishConfigError(f"{what} gain {f.name}={value!r} must be finite and >= 0")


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
        _check_gains(self, "PID")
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
        _check_gains(self, "SMC")
        if self.lookahead <= 0.0 or self.phi_x <= 0.0 or self.phi_psi <= 0.0:
            raise FishConfigError(
                f"SMC gains lookahead={self.lookahead} m, phi_x={self.phi_x} m/s, "
                f"phi_psi={self.phi_psi} rad/s must be > 0"
            )


# ---------------------------------------------------------------------------------------------
# errors along the reference
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PathErrors:
    """Errors relative to the reference point in the path frame (module docstring)."""

    x_e: float  # m
    y_e: float  # m
    psi_e: float  # rad, psi - psi_d wrapped to (-pi, pi]
    x_e_dot: float  # m/s
    y_e_dot: float  # m/s
    psi_d: float  # rad, Eq 17
    u_d: float  # m/s
    u_d_dot: float  # m/s^2
    r_d: float  # rad/s, corrected formula below Eq 19
    r_d_dot: float  # rad/s^2


def reference_rates(ref: RefSample) -> tuple[float, float, float, float, float]:
    """(psi_d, u_d, u_d', r_d, r_d') of a reference sample (Eq 17, below Eq 19)."""
    a, b = float(ref.dp[0]), float(ref.dp[1])
    c, d = float(ref.ddp[0]), float(ref.ddp[1])
    e, f = float(ref.dddp[0]), float(ref.dddp[1])
    u2 = a * a + b * b
    if u2 < 1e-12:
        raise FishConfigError(
            f"reference speed {math.sqrt(u2):.3g} m/s at t={ref.t:.2f} s is ~0: psi_d (Eq 17) "
            "is undefined"
        )
    u_d = math.sqrt(u2)
    r_d = (a * d - b * c) / u2
    u_d_dot = (a * c + b * d) / u_d
    r_d_dot = (a * f - b * e) / u2 - 2.0 * r_d * (a * c + b * d) / u2
    return math.atan2(b, a), u_d, u_d_dot, r_d, r_d_dot


def path_errors(ref: RefSample, eta: np.ndarray, nu: np.ndarray) -> PathErrors:
    """Path-frame errors and their rates from pose eta, velocity nu and the reference."""
    psi_d, u_d, u_d_dot, r_d, r_d_dot = reference_rates(ref)
    ex, ey = float(eta[0]) - float(ref.p[0]), float(eta[1]) - float(ref.p[1])
    cd, sd = math.cos(psi_d), math.sin(psi_d)
    x_e = cd * ex + sd * ey
    y_e = -sd * ex + cd * ey
    psi_e = math.remainder(float(eta[2]) - psi_d, 2.0 * math.pi)
    u, v = float(nu[0]), float(nu[1])
    ce, se = math.cos(psi_e), math.sin(psi_e)
    return PathErrors(
        x_e=x_e,
        y_e=y_e,
        psi_e=psi_e,
        x_e_dot=u * ce - v * se - u_d + r_d * y_e,
        y_e_dot=u * se + v * ce - r_d * x_e,
        psi_d=psi_d,
        u_d=u_d,
        u_d_dot=u_d_dot,
        r_d=r_d,
        r_d_dot=r_d_dot,
    )


def crab_angle(params: FishParams, u_d: float, r_d: float) -> tuple[float, float]:
    """(beta_ss [rad], v_ss [m/s]): steady-turn sideslip of the agent model at (u_d, r_d)."""
    v_ss = steady_turn_sway(params, u_d, r_d)
    return math.atan2(v_ss, u_d), v_ss


@dataclass(frozen=True)
class LosHeading:
    """Line-of-sight heading target and the error to it (module docstring)."""

    psi_los: float  # rad
    error: float  # rad, psi - psi_los wrapped
    error_dot: float  # rad/s, r - psi_los' (beta_ss' neglected: it follows the slow r_d)
    target_rate: float  # rad/s, psi_los'


def los_heading(
    e: PathErrors,
    psi: float,
    r: float,
    lookahead: float,
    beta_ss: float,
    y_int: float = 0.0,
    k_iy: float = 0.0,
) -> LosHeading:
    """psi_los = psi_d - beta_ss - atan((y_e + k_iy Y) / Delta) and its error."""
    y_eff = e.y_e + k_iy * y_int
    psi_los = e.psi_d - beta_ss - math.atan(y_eff / lookahead)
    y_eff_dot = e.y_e_dot + k_iy * e.y_e
    target_rate = e.r_d - lookahead * y_eff_dot / (lookahead * lookahead + y_eff * y_eff)
    err = math.remainder(psi - psi_los, 2.0 * math.pi)
    return LosHeading(
        psi_los=psi_los, error=err, error_dot=r - target_rate, target_rate=target_rate
    )


# ---------------------------------------------------------------------------------------------
# blocks
# ---------------------------------------------------------------------------------------------
class BaselineBlock:
    """Common frame of every baseline: beat filter, reference, law, fin inverse.

    A subclass implements ``law(t, eta, nu_avg, d_hat, ref) -> (tau_x, tau_psi, info)``;
    the block subtracts nothing itself: whether d_hat is used is the law's business
    (``use_observer``). ``solve_time`` of the ControlStep is the law's own compute time.
    """

    def __init__(
        self, params: FishParams, rate: float, trajectory: Trajectory, use_observer: bool
    ) -> None:
        if not (math.isfinite(rate) and rate > 0.0):
            raise FishConfigError(f"control rate {rate} Hz must be > 0")
        self.params = params
        self.model = AgentModel(params)
        self.dt = 1.0 / rate
        self.trajectory = trajectory
        self.use_observer = bool(use_observer)
        self.fin_inverse = FinInverse(params)
        self.filter = TailBeatFilter(3, rate)
        self.initial_command = FinCommand(freq=0.0, bias=0.0, amplitude=params.delta_a)
        self._last = self.initial_command
        self._last_fin: FinInverseResult | None = None
        self.nu_raw = np.zeros(3)

    def law(
        self, t: float, eta: np.ndarray, nu: np.ndarray, d_hat: np.ndarray, ref: RefSample
    ) -> tuple[float, float, float | None]:
        """(tau_x [N], tau_psi [N m], solver time [s] or None)."""
        raise NotImplementedError

    def step(
        self,
        t: float,
        nu: np.ndarray,
        u_r: float,
        r_r: float,
        d_hat: np.ndarray,
        eta: np.ndarray | None = None,
        ref_pose: np.ndarray | None = None,
    ) -> ControlStep:
        """tau and fin command at t; ``u_r``, ``r_r`` (Eq 22) and ``ref_pose`` are unused."""
        del u_r, r_r, ref_pose
        if eta is None:
            raise FishConfigError("baseline controllers need the pose eta (position errors)")
        eta = np.asarray(eta, dtype=float)
        nu = np.asarray(nu, dtype=float)
        d_hat = np.asarray(d_hat, dtype=float)
        if not (
            np.all(np.isfinite(eta)) and np.all(np.isfinite(nu)) and np.all(np.isfinite(d_hat))
        ):
            raise NonFiniteError(
                f"controller input not finite: eta={eta.tolist()}, nu={nu.tolist()}, "
                f"d_hat={d_hat.tolist()}"
            )
        self.nu_raw = nu  # the un-averaged velocity of this sample (the MPC's drift estimate)
        nu_avg = self.filter.step(nu, self._last.freq)
        ref = self.trajectory.sample(t)
        tau_x, tau_psi, solve_time = self.law(t, eta, nu_avg, d_hat, ref)
        fin = self.fin_inverse.solve(tau_x, tau_psi, self._last, self.dt)
        self._last = fin.command
        self._last_fin = fin
        return ControlStep(
            tau=fin.tau_requested, command=fin.command, fin=fin, solve_time=solve_time
        )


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
        super().__init__(params, rate, trajectory, use_observer)
        self.gains = gains
        self.i_x = 0.0  # m s
        self.i_psi = 0.0  # rad s
        self.i_y = 0.0  # m s, ILOS state

    def law(
        self, t: float, eta: np.ndarray, nu: np.ndarray, d_hat: np.ndarray, ref: RefSample
    ) -> tuple[float, float, float | None]:
        g, p, dt = self.gains, self.params, self.dt
        e = path_errors(ref, eta, nu)
        beta, v_ss = crab_angle(p, e.u_d, e.r_d) if g.crab_feedforward else (0.0, 0.0)
        los = los_heading(e, float(eta[2]), float(nu[2]), g.lookahead, beta, self.i_y, g.k_iy)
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


def sat(x: float) -> float:
    """Boundary-layer saturation (replaces sgn)."""
    return min(1.0, max(-1.0, x))


class SmcBlock(BaselineBlock):
    """Conventional SMC (and DOB-SMC) on the position and heading errors directly.

    Surfaces (no velocity correction of Eq 22, no current estimate of Eq 35):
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
        super().__init__(params, rate, trajectory, use_observer)
        self.gains = gains

    def law(
        self, t: float, eta: np.ndarray, nu: np.ndarray, d_hat: np.ndarray, ref: RefSample
    ) -> tuple[float, float, float | None]:
        g, p = self.gains, self.params
        e = path_errors(ref, eta, nu)
        beta = crab_angle(p, e.u_d, e.r_d)[0] if g.crab_feedforward else 0.0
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
# defaults per kind and the registry
# ---------------------------------------------------------------------------------------------
#: Default gains per baseline kind: the best of the tuning sweep (launch_scripts/
#: tune_baselines.py on the ``tuning`` scenario only; table in docs/baselines.md).
DEFAULT_GAINS: dict[str, Any] = {
    "pid": PidGains(),
    "dob_pid": PidGains(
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
    ),
    "smc": SmcGains(),
    "dob_smc": SmcGains(
        lambda_x=5.0,
        h_x=0.9375,
        k_x=0.06625,
        lambda_psi=2.5,
        h_psi=3.75,
        k_psi=0.0165625,
        lookahead=0.35,
        crab_feedforward=True,
    ),
}


def gains_class(kind: str) -> type:
    """The gains dataclass of a baseline kind."""
    if kind in ("pid", "dob_pid"):
        return PidGains
    if kind in ("smc", "dob_smc"):
        return SmcGains
    if kind == "dob_mpc":
        from fish_controller.mpc import MpcGains

        return MpcGains
    raise FishConfigError(f"controller '{kind}' is not a baseline; baselines: {list(BASELINES)}")


def default_gains(kind: str) -> Any:
    """The tuned default gains of a baseline kind."""
    if kind == "dob_mpc":
        from fish_controller.mpc import DEFAULT_MPC_GAINS

        return DEFAULT_MPC_GAINS
    gains_class(kind)  # raises for an unknown kind
    return DEFAULT_GAINS[kind]


def baseline_gains(kind: str, gains: Mapping[str, Any]) -> Any:
    """The kind's defaults with ``gains`` replacing some; unknown names are a FishConfigError."""
    cls = gains_class(kind)
    known = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(gains) - set(known))
    if unknown:
        raise FishConfigError(
            f"controller.gains: unknown gain(s) {unknown} for controller '{kind}'; "
            f"known: {sorted(known)}"
        )
    return dataclasses.replace(default_gains(kind), **dict(gains))


def make_baseline(
    kind: str, params: FishParams, gains: Mapping[str, Any], rate: float, trajectory: Trajectory
) -> BaselineBlock:
    """A baseline block of ``kind`` with validated gains."""
    g = baseline_gains(kind, gains)
    use_observer = kind.startswith("dob_")
    if kind in ("pid", "dob_pid"):
        return PidBlock(params, g, rate, trajectory, use_observer)
    if kind in ("smc", "dob_smc"):
        return SmcBlock(params, g, rate, trajectory, use_observer)
    from fish_controller.mpc import MpcBlock

    return MpcBlock(params, g, rate, trajectory, use_observer)


def _factory(kind: str) -> Callable[..., BaselineBlock]:
    def factory(
        params: FishParams, gains: Mapping[str, Any], rate: float, trajectory: Trajectory
    ) -> BaselineBlock:
        return make_baseline(kind, params, gains, rate, trajectory)

    factory.__name__ = f"make_{kind}"
    factory.__doc__ = f"Factory of the '{kind}' baseline (CONTROLLER_FACTORIES)."
    return factory


for _kind in BASELINES:
    CONTROLLER_FACTORIES[_kind] = _factory(_kind)
