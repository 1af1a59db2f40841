"""Cores of the guidance node and of the controller node, one ``step`` per control step.

The node graph and the in-process loop (src/fish_system/closed_loop.py) wrap these same
objects, so a lockstep graph run reproduces a core run exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fish_controller.asmc import InverseSlidingModeController, SmcGains
from fish_controller.fin_inverse import FinCommand, FinInverse, FinInverseResult
from fish_controller.guidance import Guidance, GuidanceGains, GuidanceOutput
from fish_controller.trajectories import RefSample, Trajectory
from fish_plant.agent_model import AgentModel
from fish_plant.filters import TailBeatFilter
from fish_plant.params import FishParams


@dataclass(frozen=True)
class GuidanceStep:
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
        self.dt = 1.0 / rate
        self.trajectory = trajectory
        self.guidance = Guidance(gains, params)
        self.filter = TailBeatFilter(3, rate)
        self._state = self.guidance.initial_state()

    def step(
        self, t: float, eta: np.ndarray, nu: np.ndarray, fin_prev: tuple[float, float]
    ) -> GuidanceStep:
        # the pose ripples by < 1 mm and < 0.005 rad over a beat: guidance takes the raw pose
        # (an average would lag it by half a beat, 10-20 mm at the reference speed) and the
        # averaged velocity (whose beat ripple is as large as the steering yaw rates)
        nu_avg = self.filter.step(nu, fin_prev[0])
        ref = self.trajectory.sample(t)
        self._state, out = self.guidance.step(self._state, eta, nu_avg, ref, self.dt, nu_raw=nu)
        return GuidanceStep(ref=ref, out=out)


@dataclass(frozen=True)
class ControlStep:
    tau: np.ndarray  # (3,) virtual wrench [N, N, N m]
    command: FinCommand
    fin: FinInverseResult
    solve_time: float | None = None  # s, optimiser time of this step (the MPC), else None


class ControllerBlock:
    """Adaptive inverse sliding mode (Section 3.3) plus fin inverse (Section 3.4)."""

    def __init__(self, params: FishParams, gains: SmcGains, rate: float) -> None:
        self.params = params
        self.dt = 1.0 / rate
        self.fin_inverse = FinInverse(params)
        self.smc = InverseSlidingModeController(AgentModel(params), gains, self.fin_inverse)
        self.filter = TailBeatFilter(3, rate)
        self.initial_command = FinCommand(freq=0.0, bias=0.0, amplitude=params.delta_a)
        self._state = self.smc.initial_state(self.initial_command)
        self._last = self.initial_command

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
        """tau and fin command at t. ``eta`` (pose) and ``ref_pose`` (x_d, y_d, psi_d) are
        not used by the sliding mode but are part of the interface every controller block
        shares (the baselines of issue #4 act on position errors)."""
        nu_avg = self.filter.step(nu, self._last.freq)
        self._state, out = self.smc.step(self._state, nu_avg, u_r, r_r, d_hat, self.dt)
        self._last = out.fin.command
        return ControlStep(tau=out.tau, command=out.fin.command, fin=out.fin)


#: controller kind -> factory(params, gains: dict, rate, trajectory) -> block with the
#: ``ControllerBlock.step`` signature. Baselines register here (fish_controller.baselines).
CONTROLLER_FACTORIES: dict[str, object] = {}


def uses_observer(kind: str) -> bool:
    """Whether a controller kind compensates the NDO estimate (dob_* and the paper's)."""
    return kind.startswith("dob_")
