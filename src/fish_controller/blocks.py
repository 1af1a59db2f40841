"""Cores of the guidance node and of the controller node, one ``step`` per control step.

The node graph and the in-process loop (src/fish_system/closed_loop.py) wrap these same
objects, so a lockstep graph run reproduces a core run exactly.

Every controller block, the paper's and the baselines', has one interface
(:class:`ControllerBlock`): ``step(ControlInputs) -> ControlStep`` and an
``initial_command``. Which inputs a block actually reads is recorded in its entry of
:mod:`fish_controller.registry` (``needs_pose``, ``uses_observer``,
``uses_current_estimate``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from fish_controller.acquisition import (
    PHASE_ACQUIRING,
    PHASE_DIVERGED,
    PHASE_FAILED,
    PHASE_TRACKING,
    AcquisitionState,
    AcquisitionTolerances,
    TrimErrors,
    TrimWindow,
    acquisition_step,
    first_projection,
    paper_start,
    project_time,
    reference_sample,
    tracking_time,
)
from fish_controller.asmc import InverseSlidingMode, InverseSlidingModeGains
from fish_controller.fin_inverse import FinCommand, FinInverse, FinInverseResult
from fish_controller.guidance import (
    Guidance,
    GuidanceGains,
    GuidanceOutput,
    PoseFilter,
    steady_turn_sway,
    water_velocity_world,
)
from fish_controller.trajectories import RefSample, Trajectory
from fish_controller.watch import WatchState, divergence_message, watch_step
from fish_plant.agent_model import AgentModel, disturbance_crab_angle, lateral_force
from fish_plant.beat import BeatAverage
from fish_plant.filters import TailBeatFilter
from fish_plant.params import FishParams
from fish_plant.vec import floats

#: -, an interval between two states longer than this many control periods means the link
#: dropped the states between them (one dropped state makes 2; the stamps' jitter through the
#: serial bridge is +-2 %, docs/design.md 6.2): the guidance then differences the position over
#: the real interval. Below it, the control period: a lockstep run is unchanged to the bit.
DROPPED_STATE = 1.5


# --- guidance --------------------------------------------------------------------------------
@dataclass(frozen=True)
class GuidanceStep:
    """What the guidance block computed at one step: the reference sample and its output."""

    ref: RefSample
    out: GuidanceOutput
    phase: int = PHASE_TRACKING  # fish_controller.acquisition.PHASE_*
    t_clock: float | None = 0.0  # s, when the reference clock started (None: not yet)
    message: str = ""  # why the run must end (divergence or failed acquisition), else ''

    @property
    def t_ref(self) -> float:
        """Reference time of this step [s] (topic /fish/reference/phase, vector.z)."""
        return float(self.ref.t)

    @property
    def phase_vector(self) -> tuple[float, float, float]:
        """(phase, t_clock or -1, t_ref): the /fish/reference/phase message's vector."""
        tc = -1.0 if self.t_clock is None else float(self.t_clock)
        return float(self.phase), tc, self.t_ref

    @property
    def ref_pose(self) -> np.ndarray:
        """x_d, y_d [m], psi_d [rad] (topic /fish/reference/pose)."""
        return np.array([self.ref.p[0], self.ref.p[1], self.out.psi_d])

    @property
    def ref_twist(self) -> np.ndarray:
        """u_r [m/s], r_r [rad/s] (topic /fish/reference/twist)."""
        return np.array([self.out.u_r, self.out.r_r])


class GuidanceBlock:
    """Reference, velocity correction (Eq 16-22) and current estimate from pose and twist."""

    def __init__(
        self, params: FishParams, gains: GuidanceGains, trajectory: Trajectory, rate: float
    ) -> None:
        """Guidance on ``trajectory`` at ``rate`` [Hz] with the fish's tail-beat filter."""
        self.dt = 1.0 / rate
        self.rate = float(rate)
        self.gains = gains
        self.trajectory = trajectory
        self.guidance = Guidance(gains, params)
        if gains.beat_sync:  # beat-synchronous averages (fish_plant.beat), issue 9
            self.filter: TailBeatFilter | BeatAverage = BeatAverage(3, rate, params.f_slew)
            self.heading_filter: TailBeatFilter | BeatAverage = BeatAverage(
                1, rate, params.f_slew, angle_index=(0,)
            )
        else:
            self.filter = TailBeatFilter(3, rate)
            self.heading_filter = TailBeatFilter(1, rate, angle_index=(0,))
        # the position's beat ripple is ~0.1 mm sideways, but the line of sight turns it into
        # k_psi dy / lookahead of yaw-rate demand: averaged in fin phase like the heading
        self.position_filter = BeatAverage(2, rate, params.f_slew)
        #: the measured position's complementary filter (gains.pose_filter > 0, else None)
        self.pose_filter = PoseFilter(gains.pose_filter) if gains.pose_filter > 0.0 else None
        self._t_last: float | None = None  # s, the time of the state before
        self._state = self.guidance.initial_state()
        self.tolerances = AcquisitionTolerances(
            position=gains.acq_tol_position,
            heading=gains.acq_tol_heading,
            speed=gains.acq_tol_speed,
            yaw_rate=gains.acq_tol_yaw_rate,
            hold=gains.acq_hold,
            timeout=gains.acq_timeout,
        )
        self.acquisition = AcquisitionState() if gains.acquire else paper_start()
        self.trim_window = TrimWindow(gains.acq_window, rate) if gains.acq_window > 0 else None
        self.watch = WatchState()
        self._first = True
        #: Extra crab angle [rad] fed to the guidance each step: the hook where a lateral
        #: disturbance feedforward (the observer's d_hat_y, issue 10) enters the guidance.
        self.crab_feedforward = 0.0

    def feedback_heading(self, psi: float, r_avg: float, freq: float) -> float:
        """The heading the guidance feeds back [rad]: beat-averaged, advanced by half a beat.

        A moving average over one beat removes the yaw ripple at the beat frequency and its
        harmonics and delays the heading by half a window; the averaged yaw rate times that
        half window puts the delay back to first order (the yaw rate changes slowly against
        a beat).
        """
        hf = self.heading_filter
        if isinstance(hf, BeatAverage):
            avg = float(hf.step(np.array([psi]), freq)[0])
            half = hf.half_window
        else:
            avg = hf.step_values((psi,), freq)[0]
            f_win = hf._freq if hf._freq is not None else freq
            half = 0.5 * hf.window(f_win) / self.rate
        return avg + r_avg * half

    def step(
        self,
        t: float,
        eta: np.ndarray,
        nu: np.ndarray,
        fin_prev: tuple[float, float],
        d_hat: np.ndarray | None = None,
    ) -> GuidanceStep:
        """Guidance at t from the pose eta (3,), raw velocity nu (3,) and the last (f, bias).

        ``d_hat`` (3,), the observer's estimate at t, feeds the crab angle (issue 10).

        Acquisition first (fish_controller.acquisition): the reference is the path point
        nearest the fish until it is in trim; then the reference clock runs. While it runs the
        divergence watch (fish_controller.watch) checks the error; once fired, or once
        acquisition failed, the guidance asks u_r = 0, r_r = 0 (a safe command).
        """
        # the position ripples by < 1 mm over a beat: guidance takes the raw position (an
        # average would lag it by half a beat, 10-20 mm at the reference speed); the heading
        # and the velocity are beat-averaged (their ripple is as large as steering needs)
        flt = self.filter
        nu_avg = (  # (3,) floats
            flt.step_values(nu, fin_prev[0])
            if isinstance(flt, TailBeatFilter)
            else floats(flt.step(nu, fin_prev[0]))
        )
        e = floats(eta)
        # the interval since the state before: the control period, or, where the link dropped
        # states, their real interval, so that the current estimate's position difference is
        # divided by the time it took (docs/design.md 6.2)
        gap = None if self._t_last is None else t - self._t_last
        self._t_last = t
        dt_step = gap if gap is not None and gap > DROPPED_STATE * self.dt else self.dt
        if self.pose_filter is not None:  # the measured position, quantisation filtered out
            ph = self.pose_filter.step(e[:2], e[2], nu, self.dt if gap is None else max(gap, 0.0))
            e = [ph[0], ph[1], e[2]]
        # --- issue 10 hook: the crab a slowly varying lateral disturbance needs, from the
        # observer's estimate low-passed below the lateral loop's bandwidth (u_d / lookahead
        # ~ 0.2 1/s): a wave-frequency estimate fed forward makes the tracking worse
        if d_hat is not None and self.gains.disturbance_feedforward:
            prm = self.guidance.params
            beta_d = disturbance_crab_angle(prm, lateral_force(prm, d_hat), float(nu_avg[0]))
            a_ff = self.dt / (self.gains.crab_tau + self.dt)
            self.crab_feedforward += a_ff * (beta_d - self.crab_feedforward)
        # --- end of issue 10 hook ---
        if self.gains.heading_average:
            psi_fb = self.feedback_heading(e[2], nu_avg[2], fin_prev[0])
            # position: beat-averaged and advanced by half a window with the averaged
            # velocity (through the water, plus the current estimate), which puts the
            # average's half-beat delay back to first order
            p_fb = e[:2]
            if self.gains.position_average:
                pf = self.position_filter
                p_avg = pf.step(np.array(e[:2]), fin_prev[0])
                v_ground = water_velocity_world(psi_fb, nu_avg) + self._state.v_f_hat
                p_fb = floats(p_avg + v_ground * pf.half_window)
            eta_g = [p_fb[0], p_fb[1], psi_fb]
        else:
            eta_g = e
        acq = self.acquisition
        p = e[:2]
        if acq.phase == PHASE_ACQUIRING:
            tau = (
                first_projection(self.trajectory, p)
                if self._first
                else project_time(self.trajectory, acq.tau, p)
            )
        elif acq.phase == PHASE_TRACKING or acq.t_clock is not None:
            tau = tracking_time(acq, t)
        else:
            tau = acq.tau
        self._first = False
        ref = reference_sample(self.trajectory, tau)
        self._state, out = self.guidance.step(
            self._state,
            eta_g,
            nu_avg,
            ref,
            dt_step,
            nu_raw=nu,
            crab_feedforward=self.crab_feedforward,
            eta_raw=e,
        )
        message = ""
        if acq.phase == PHASE_ACQUIRING:
            beta = (
                math.atan2(steady_turn_sway(self.guidance.params, out.u_d, out.r_d), out.u_d)
                if self.gains.sideslip_feedforward
                else 0.0
            )
            errors = TrimErrors(
                tau=tau,
                cross_track=out.y_e,
                heading=out.psi_e,
                speed=float(nu_avg[0]) - out.u_d * math.cos(beta),
                yaw_rate=float(nu_avg[2]) - out.r_d,
            )
            if self.trim_window is not None:  # trim of the mean track (acq_window)
                errors = self.trim_window.step(errors)
            self.acquisition = acquisition_step(acq, t, errors, self.tolerances)
            if self.acquisition.phase == PHASE_FAILED:
                message = self.acquisition.reason
        elif acq.phase == PHASE_TRACKING:
            g = self.gains
            err = float(math.hypot(out.z1[0], out.z1[1]))
            self.watch = watch_step(self.watch, t, err, g.watch_bound, g.watch_time)
            if self.watch.fired_at is not None:
                self.acquisition = replace(acq, phase=PHASE_DIVERGED)
                message = divergence_message(self.watch, g.watch_bound, g.watch_time)
        phase = self.acquisition.phase
        if phase in (PHASE_DIVERGED, PHASE_FAILED):
            out = replace(out, u_r=0.0, r_r=0.0)  # the safe command: tail stops, bias centred
        return GuidanceStep(
            ref=ref, out=out, phase=phase, t_clock=self.acquisition.t_clock, message=message
        )


# --- the one controller interface --------------------------------------------------------------
@dataclass(frozen=True)
class ControlInputs:
    """Everything a controller block may read at one control step (all stamped t).

    Attributes:
        t: time of the step [s].
        nu: (3,) raw (un-averaged) velocity u, v [m/s], r [rad/s] (topic /fish/state/twist).
        u_r: surge reference of the velocity correction [m/s] (Eq 22).
        r_r: yaw-rate reference of the velocity correction [rad/s] (Eq 22).
        d_hat: (3,) NDO estimate [N, N, N m] (Eq 9; zeros while the observer is off).
        eta: (3,) pose x, y [m], psi [rad] (/fish/state/pose), or None where the law does not
            read it (registry ``needs_pose``).
        ref_pose: (3,) reference pose x_d, y_d [m], psi_d [rad] (Eq 17,
            /fish/reference/pose), or None like ``eta``.
        t_ref: the reference time of the step [s] (/fish/reference/phase, vector.z: the
            guidance's path time, which lags t by the acquisition), or None for t. A law that
            samples the trajectory itself (a baseline) samples it there.
        v_f_hat: (2,) the guidance's current estimate [m/s], world frame
            (/fish/observer/current): the one current estimate every controller with an
            observer shares (issue 10), or None where the law does not read it.
    """

    t: float
    nu: np.ndarray
    u_r: float
    r_r: float
    d_hat: np.ndarray
    eta: np.ndarray | None = None
    ref_pose: np.ndarray | None = None
    t_ref: float | None = None
    v_f_hat: np.ndarray | None = None


@dataclass(frozen=True)
class ControlStep:
    """What a controller block returns at one control step.

    Attributes:
        tau: (3,) virtual wrench asked of the fin [N, N, N m] (on the fin's manifold).
        command: the fin command sent (topic /fish/fin/command).
        fin: the fin inverse's result (Section 3.4), with the residual in all three axes.
        solve_time: optimiser time of this step [s] (the MPC's QP), else None.
    """

    tau: np.ndarray
    command: FinCommand
    fin: FinInverseResult
    solve_time: float | None = None


class ControllerBlock(Protocol):
    """The interface every controller block implements (one per controller node)."""

    #: The command held before the first step (zero frequency, the fixed amplitude).
    initial_command: FinCommand

    def step(self, inputs: ControlInputs) -> ControlStep:
        """The wrench tau and the fin command of one control step."""
        ...


def initial_fin_command(params: FishParams) -> FinCommand:
    """The command before the first step: tail still, amplitude delta_A (Section 3.4)."""
    return FinCommand(freq=0.0, bias=0.0, amplitude=params.delta_a)


# --- the paper's controller block --------------------------------------------------------------
class InverseSlidingModeBlock:
    """Inverse sliding mode on surge and yaw rate (Section 3.3) plus fin inverse (3.4).

    It reads nu, the velocity correction u_r, r_r (Eq 22, computed with the current estimate
    by the guidance, where the paper's adaptation lives) and, with ``use_observer``, d_hat;
    not the pose. With the guidance block it is the paper's (DOB-)ASMC (docs/design.md,
    section 7).
    """

    def __init__(
        self, params: FishParams, gains: InverseSlidingModeGains, rate: float, use_observer: bool
    ) -> None:
        """The block at ``rate`` [Hz]; ``use_observer`` False ignores d_hat (the ASMC)."""
        self.params = params
        self.dt = 1.0 / rate
        self.use_observer = bool(use_observer)
        self.fin_inverse = FinInverse(params)
        self.law = InverseSlidingMode(AgentModel(params), gains, self.fin_inverse)
        self.filter: TailBeatFilter | BeatAverage = (
            BeatAverage(3, rate, params.f_slew) if gains.beat_sync else TailBeatFilter(3, rate)
        )
        self.initial_command = initial_fin_command(params)
        self._state = self.law.initial_state(self.initial_command)
        self._last = self.initial_command

    def step(self, inputs: ControlInputs) -> ControlStep:
        """The wrench tau and fin command at inputs.t (eta and ref_pose are not read)."""
        flt = self.filter
        nu_avg = (
            flt.step_values(inputs.nu, self._last.freq)
            if isinstance(flt, TailBeatFilter)
            else flt.step(inputs.nu, self._last.freq)
        )
        d_hat = inputs.d_hat
        if not self.use_observer:  # not compensated, but refused if not finite like any input
            d_hat = np.asarray(d_hat, dtype=float)
            d_hat = np.where(np.isfinite(d_hat), 0.0, d_hat)
        self._state, out = self.law.step(
            self._state, nu_avg, inputs.u_r, inputs.r_r, d_hat, self.dt
        )
        self._last = out.fin.command
        return ControlStep(tau=out.tau, command=out.fin.command, fin=out.fin)
