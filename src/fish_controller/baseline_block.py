"""What every baseline controller shares (Section 4 comparison, docs/baselines.md).

The PID and SMC laws (:mod:`fish_controller.baselines`) and the MPC
(:mod:`fish_controller.mpc`) are built on this module; neither imports the other.

What every baseline acts on:

- the reference sample eta_d(t) and its derivatives straight from the trajectory (the
  reference pose x_d, y_d, psi_d of Eq 17 that the guidance publishes is the same point,
  because the baselines have no current estimate: v_f_hat = 0 throughout);
- the pose eta as measured (its beat ripple is below 1 mm and 5 mrad) and the velocity nu
  averaged over one tail beat (the same ``TailBeatFilter`` as the DOB-ASMC, NOTES.md: the raw
  yaw rate ripples by as much as steering needs);
- NOT the velocity correction u_r, r_r of Eq 22 (the paper's contribution);
  ``ControlInputs.u_r``, ``.r_r`` are not read;
- with the observer (the dob_* variants) the guidance's current estimate v_f_hat
  (``ControlInputs.v_f_hat``, the one every controller with an observer shares, issue 10): the
  heading that holds the path in a current is crabbed into it by
  beta_c = psi_d - atan2(p_d' - v_f_hat) (the direction of the reference velocity through the
  water, Eq 25 with Eq 17), the MPC predicts with it (:mod:`fish_controller.mpc`). Without the
  observer v_f_hat = 0: a force observer cannot see a current (a velocity), so the
  comparison gives the current estimate to exactly the laws that get the force estimate.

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
  psi_los = psi_d - beta_c - beta_ss - atan((y_e + k_iy Y) / Delta),   Y' = y_e  (ILOS, k_iy > 0)
where beta_ss is the model's steady-turn crab angle at (u_d, r_d) if ``crab_feedforward``
(the fish slides outwards in a turn by up to 17 degrees, ``guidance.steady_turn_sway``) and
beta_c the current's crab above (0 without the observer).
"""

from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np

from fish_controller.acquisition import reference_sample  # issue 9 hook
from fish_controller.blocks import ControlInputs, ControlStep, initial_fin_command
from fish_controller.fin_inverse import FinInverse, FinInverseResult
from fish_controller.guidance import steady_turn_sway
from fish_controller.trajectories import RefSample, Trajectory
from fish_msgs_py.convert import all_finite_vector
from fish_msgs_py.errors import FishConfigError, NonFiniteError
from fish_plant.agent_model import AgentModel
from fish_plant.filters import TailBeatFilter
from fish_plant.params import FishParams


def check_gains(obj: Any, what: str) -> None:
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
# the block frame
# ---------------------------------------------------------------------------------------------
class BaselineBlock(ABC):
    """Common frame of every baseline: beat filter, reference, law, fin inverse.

    A subclass implements ``law(t, eta, nu_avg, d_hat, ref) -> (tau_x, tau_psi, solve_time)``;
    the block subtracts nothing itself: whether d_hat is used is the law's business
    (``use_observer``). ``solve_time`` of the ControlStep is the law's own compute time.
    """

    def __init__(
        self, params: FishParams, rate: float, trajectory: Trajectory, use_observer: bool
    ) -> None:
        """The frame at ``rate`` [Hz] on ``trajectory``; ``use_observer``: dob_* variant."""
        if not (math.isfinite(rate) and rate > 0.0):
            raise FishConfigError(f"control rate {rate} Hz must be > 0")
        self.params = params
        self.model = AgentModel(params)
        self.dt = 1.0 / rate
        self.trajectory = trajectory
        self.use_observer = bool(use_observer)
        self.fin_inverse = FinInverse(params)
        self.filter = TailBeatFilter(3, rate)
        self.initial_command = initial_fin_command(params)
        self._last = self.initial_command
        self._last_fin: FinInverseResult | None = None
        self.nu_raw = np.zeros(3)
        #: (2,) m/s, world: the shared current estimate of this step (zeros without observer)
        self.v_f_hat = np.zeros(2)

    def current_crab(self, ref: RefSample) -> float:
        """beta_c [rad]: psi_d minus the direction of the reference velocity through the water.

        With w = p_d' - v_f_hat (Eq 25) the heading that holds the path is atan2(w) (Eq 17),
        the path's own direction minus beta_c; 0 when v_f_hat = 0 or w ~ 0.
        """
        if not np.any(self.v_f_hat):
            return 0.0
        w = np.asarray(ref.dp, dtype=float) - self.v_f_hat
        if float(np.hypot(w[0], w[1])) < 1e-6:
            return 0.0
        psi_path = math.atan2(float(ref.dp[1]), float(ref.dp[0]))
        return math.remainder(psi_path - math.atan2(float(w[1]), float(w[0])), 2.0 * math.pi)

    @abstractmethod
    def law(
        self, t: float, eta: np.ndarray, nu: np.ndarray, d_hat: np.ndarray, ref: RefSample
    ) -> tuple[float, float, float | None]:
        """(tau_x [N], tau_psi [N m], solver time [s] or None) from the averaged nu."""

    def step(self, inputs: ControlInputs) -> ControlStep:
        """The wrench tau and fin command at inputs.t; u_r, r_r (Eq 22), ref_pose not read.

        Raises:
            FishConfigError: ``inputs.eta`` is None (a baseline acts on position errors).
            NonFiniteError: eta, nu or d_hat is NaN or infinite.
        """
        if inputs.eta is None:
            raise FishConfigError("baseline controllers need the pose eta (position errors)")
        eta = np.asarray(inputs.eta, dtype=float)
        nu = np.asarray(inputs.nu, dtype=float)
        d_hat = np.asarray(inputs.d_hat, dtype=float)
        if not (all_finite_vector(eta) and all_finite_vector(nu) and all_finite_vector(d_hat)):
            raise NonFiniteError(
                f"controller input not finite: eta={eta.tolist()}, nu={nu.tolist()}, "
                f"d_hat={d_hat.tolist()}"
            )
        self.nu_raw = nu  # the un-averaged velocity of this sample
        # issue 10: the shared current estimate, read by the laws with an observer only
        v_f = inputs.v_f_hat
        if self.use_observer and v_f is not None:
            v_f = np.asarray(v_f, dtype=float)
            if not np.all(np.isfinite(v_f)):
                raise NonFiniteError(f"controller input not finite: v_f_hat={v_f.tolist()}")
            self.v_f_hat = v_f[:2].copy()
        else:
            self.v_f_hat = np.zeros(2)
        nu_avg = self.filter.step(nu, self._last.freq)
        # issue 9 hook: the reference time of the guidance (acquisition), lead-in before 0
        t_ref = inputs.t if inputs.t_ref is None else float(inputs.t_ref)
        ref = reference_sample(self.trajectory, t_ref)
        tau_x, tau_psi, solve_time = self.law(max(t_ref, 0.0), eta, nu_avg, d_hat, ref)
        fin = self.fin_inverse.solve(tau_x, tau_psi, self._last, self.dt)
        self._last = fin.command
        self._last_fin = fin
        return ControlStep(
            tau=fin.tau_requested, command=fin.command, fin=fin, solve_time=solve_time
        )
