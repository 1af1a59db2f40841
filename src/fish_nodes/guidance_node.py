"""`fish-guidance`: reference and velocity correction (``GuidanceBlock``) as a node.

From /fish/state/pose and /fish/state/twist stamped t_k and the fin command of the step
before, publishes /fish/reference/twist (u_r, r_r of Eq 22), /fish/reference/pose and
/fish/observer/current (the current estimate), all stamped t_k (step 4 of
``ClosedLoop.step``): in lockstep joined on stamps (the fin of "step -1" is (0, 0)); in real
time pose and twist joined on their common stamp, with the latest fin command. Parameters: the
common ones, ``trajectory`` and ``gains.*`` (GuidanceGains; fish_system.ros_params).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus  # issue 9 hook

from fish_controller.acquisition import PHASE_NAMES, slow_acquisition
from fish_controller.guidance import GuidanceGains
from fish_msgs_py import graph
from fish_msgs_py.topics import (
    CURRENT_HAT,
    DIST_HAT,
    FIN,
    POSE,
    REF_PHASE,  # issue 9 hook
    REF_POSE,
    REF_TWIST,
    TWIST,
)
from fish_nodes.base import ParamSpec, gain_params, run_node_main
from fish_nodes.block_node import BlockNode, Inlet, Triple
from fish_system.ros_params import build_guidance, check_trajectory, trajectory_of


class GuidanceNode(BlockNode):
    """Reference at t_k and the corrected velocity reference (see module docstring)."""

    SPEC = graph.GUIDANCE
    OUTPUTS = (REF_TWIST, REF_POSE, CURRENT_HAT, REF_PHASE)  # the controller waits for the first
    # (REF_PHASE: issue 9 hook, the acquisition phase and the reference clock)
    EXTRA_PARAMS = (
        ParamSpec("trajectory", "", "JSON trajectory spec (fish_controller.trajectories)"),
        *gain_params("gains", GuidanceGains),
    )
    HOLD_ACTION = "publishing the last valid reference"

    #: the slow-acquisition warning of the last step ('' if none; issue 11), and whether it
    #: was logged (once)
    slow_message: str = ""
    slow_reported: bool = False

    def __init__(self, **kwargs: Any) -> None:
        """Build the guidance block on its (checked) trajectory and wire the topics."""
        super().__init__(**kwargs)
        trajectory = trajectory_of(self.param_values)
        check_trajectory(trajectory, float(self.param_values["duration"]), self.fish_params)
        self.block = build_guidance(self.param_values, self.fish_params, trajectory)
        self.wire()

    def inlets(self) -> tuple[Inlet, ...]:
        """The fin command of the step before, the pose and the twist."""
        fin = Inlet(FIN, width=2, offset=1, initial=(0.0, 0.0), latest_in_realtime=True)
        # issue 10 hook: the observer's estimate feeds the crab angle, low-passed at 10 s: the
        # one of step k-1 (offset 1; in real time the latest one), so the observer and the
        # guidance run side by side and the observer adds no hop to a step (issue 13)
        d_hat = Inlet(DIST_HAT, offset=1, initial=(0.0, 0.0, 0.0), latest_in_realtime=True)
        return (fin, Inlet(POSE, unwrap_yaw=True), Inlet(TWIST), d_hat)

    def initial_outputs(self) -> tuple[Triple, ...]:
        """Before the first step: the reference's start pose, no velocity, no current."""
        ref0 = self.block.trajectory.sample(0.0)
        psi0 = math.atan2(ref0.dp[1], ref0.dp[0])
        phase0 = (0.0, -1.0, 0.0) if self.block.gains.acquire else (1.0, 0.0, 0.0)  # issue 9
        return (
            (0.0, 0.0, 0.0),
            (float(ref0.p[0]), float(ref0.p[1]), psi0),
            (0.0, 0.0, 0.0),
            phase0,
        )

    def step_block(self, t: float, inputs: Sequence[tuple[float, ...]]) -> tuple[Triple, ...]:
        """Reference at t, (u_r, r_r) of Eq 22 and the current estimate."""
        fin_prev, eta, nu, d_hat = inputs  # d_hat: issue 10 hook
        gd = self.block.step(
            t, np.array(eta), np.array(nu), (fin_prev[0], fin_prev[1]), np.array(d_hat)
        )
        rp, rt, vf = gd.ref_pose, gd.ref_twist, gd.out.v_f_hat
        if gd.message:  # issue 9 hook: divergence watch fired / acquisition failed
            self.guidance_stop = gd.message
            self.get_logger().error(gd.message)
            self.publish_diagnostics()
        self.slow_message = slow_acquisition(self.block.acquisition, t, self.block.tolerances)
        if not gd.message and self.slow_message and not self.slow_reported:
            self.slow_reported = True  # once: the status repeats it until the clock starts
            self.get_logger().warning(self.slow_message)
            self.publish_diagnostics()
        return (
            (float(rt[0]), 0.0, float(rt[1])),
            (float(rp[0]), float(rp[1]), float(rp[2])),
            (float(vf[0]), float(vf[1]), 0.0),
            gd.phase_vector,  # issue 9 hook: /fish/reference/phase
        )

    def diagnostic_values(self) -> dict[str, Any]:
        """The phase, why acquisition is not done yet, and when the reference clock started."""
        block = getattr(self, "block", None)
        if block is None:  # a status published before the block was built
            return super().diagnostic_values()
        acq = block.acquisition
        return {
            **super().diagnostic_values(),
            "phase": PHASE_NAMES.get(acq.phase, str(acq.phase)),
            "acquisition": acq.reason,  # the first unmet trim condition ("" once tracking)
            "clock_started_at_s": "" if acq.t_clock is None else f"{acq.t_clock:.2f}",
        }

    def extra_statuses(self) -> list[DiagnosticStatus]:
        """ERROR once the guidance ended the run (issue 9), WARN while acquisition is slow.

        Slow: beyond two thirds of its timeout (``acquisition.slow_acquisition``, issue 11).
        """
        why = getattr(self, "guidance_stop", "")
        if why:
            return [self.watch_status(DiagnosticStatus.ERROR, "divergence_watch", why)]
        if self.slow_message:
            return [self.watch_status(DiagnosticStatus.WARN, "acquisition", self.slow_message)]
        return []


def main(args: list[str] | None = None) -> None:
    """Entry point of ``fish-guidance``."""
    sys.exit(run_node_main(GuidanceNode, "fish-guidance", args))


if __name__ == "__main__":
    main()
