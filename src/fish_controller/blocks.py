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

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from fish_controller.asmc import InverseSlidingMode, InverseSlidingModeGains
from fish_controller.fin_inverse import FinCommand, FinInverse, FinInverseResult
from fish_controller.guidance import Guidance, GuidanceGains, GuidanceOutput
from fish_controller.trajectories import RefSample, Trajectory
from fish_plant.agent_model import AgentModel
from fish_plant.filters import TailBeatFilter
from fish_plant.params import FishParams


# --- guidance --------------------------------------------------------------------------------
@dataclass(frozen=True)
class GuidanceStep:
    """What the guidance block computed at one step: the reference sample and its output."""

    ref: RefSample
    out: GuidanceOutput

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
        self.trajectory = trajectory
        self.guidance = Guidance(gains, params)
        self.filter = TailBeatFilter(3, rate)
        self._state = self.guidance.initial_state()

    def step(
        self, t: float, eta: np.ndarray, nu: np.ndarray, fin_prev: tuple[float, float]
    ) -> GuidanceStep:
        """Guidance at t from the pose eta (3,), raw velocity nu (3,) and the last (f, bias)."""
        # the pose ripples by < 1 mm and < 0.005 rad over a beat: guidance takes the raw pose
        # (an average would lag it by half a beat, 10-20 mm at the reference speed) and the
        # averaged velocity (whose beat ripple is as large as the steering yaw rates)
        nu_avg = self.filter.step(nu, fin_prev[0])
        ref = self.trajectory.sample(t)
        self._state, out = self.guidance.step(self._state, eta, nu_avg, ref, self.dt, nu_raw=nu)
        return GuidanceStep(ref=ref, out=out)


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
    """

    t: float
    nu: np.ndarray
    u_r: float
    r_r: float
    d_hat: np.ndarray
    eta: np.ndarray | None = None
    ref_pose: np.ndarray | None = None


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
        self.filter = TailBeatFilter(3, rate)
        self.initial_command = initial_fin_command(params)
        self._state = self.law.initial_state(self.initial_command)
        self._last = self.initial_command

    def step(self, inputs: ControlInputs) -> ControlStep:
        """The wrench tau and fin command at inputs.t (eta and ref_pose are not read)."""
        nu_avg = self.filter.step(inputs.nu, self._last.freq)
        d_hat = np.asarray(inputs.d_hat, dtype=float)
        if not self.use_observer:  # not compensated, but refused if not finite like any input
            d_hat = np.where(np.isfinite(d_hat), 0.0, d_hat)
        self._state, out = self.law.step(
            self._state, nu_avg, inputs.u_r, inputs.r_r, d_hat, self.dt
        )
        self._last = out.fin.command
        return ControlStep(tau=out.tau, command=out.fin.command, fin=out.fin)
