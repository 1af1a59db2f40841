"""`fish-controller`: the control law plus fin inverse (a block of the controller registry).

From /fish/state/twist, /fish/reference/twist and /fish/observer/disturbance, all stamped t_k
and joined on that stamp in both time modes (all three derive from state k), publishes
/fish/fin/command and /fish/control/wrench stamped t_k (step 5 of ``ClosedLoop.step``). A law
that acts on position errors (a baseline: ``needs_pose`` in fish_controller.registry) also
joins /fish/state/pose and /fish/reference/pose. Parameters: the common ones (``controller``
names the law), ``trajectory`` and the law's ``gains.*`` (fish_system.ros_params).

The fin command never carries a NaN: a refused input or a failing or non-finite control step
is logged and answered with the last valid command (with the new stamp, so a lockstep run goes
on).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from fish_controller.blocks import ControlInputs
from fish_controller.registry import REGISTRY
from fish_msgs_py import graph
from fish_msgs_py.topics import DIST_HAT, FIN, POSE, REF_POSE, REF_TWIST, TWIST, WRENCH
from fish_nodes.base import ParamSpec, gain_params, run_node_main
from fish_nodes.block_node import BlockNode, Inlet, Triple
from fish_system.ros_params import build_controller


class ControllerNode(BlockNode):
    """tau_k and fin command k from nu_k, (u_r, r_r)_k and d_hat_k (see module docstring)."""

    SPEC = graph.CONTROLLER
    OUTPUTS = (FIN, WRENCH)  # the plant waits for the first
    EXTRA_PARAMS = (
        ParamSpec("trajectory", "", "JSON trajectory spec (laws that plan on it: the MPC)"),
    )
    HOLD_ACTION = "holding the last valid fin command"

    def __init__(self, **kwargs: Any) -> None:
        """Build the control law named by ``controller`` and wire the topics."""
        super().__init__(**kwargs)
        self.block = build_controller(self.param_values, self.fish_params)
        self.wire()

    def extra_params(self, controller: str) -> tuple[ParamSpec, ...]:
        """The law's gains, one typed parameter per field of its gains dataclass."""
        return gain_params("gains", REGISTRY[controller].gains_class)

    def inlets(self) -> tuple[Inlet, ...]:
        """Reference twist, disturbance estimate, twist (and pose, reference pose)."""
        base = (Inlet(REF_TWIST), Inlet(DIST_HAT), Inlet(TWIST))
        if self.pose_controller:
            return (*base, Inlet(POSE, unwrap_yaw=True), Inlet(REF_POSE))
        return base

    def initial_outputs(self) -> tuple[Triple, ...]:
        """Before the first step: the law's initial command (tail still), no wrench."""
        c0 = self.block.initial_command
        return (float(c0.freq), float(c0.bias), float(c0.amplitude)), (0.0, 0.0, 0.0)

    def step_block(self, t: float, inputs: Sequence[tuple[float, ...]]) -> tuple[Triple, ...]:
        """The fin command and the virtual wrench at t."""
        ref, d_hat, nu = inputs[0], inputs[1], inputs[2]
        pose = self.pose_controller
        ctl = self.block.step(
            ControlInputs(
                t=t,
                nu=np.array(nu),
                u_r=ref[0],
                r_r=ref[2],
                d_hat=np.array(d_hat),
                eta=np.array(inputs[3]) if pose else None,
                ref_pose=np.array(inputs[4]) if pose else None,
            )
        )
        cmd, tau = ctl.command, ctl.tau
        return (
            (float(cmd.freq), float(cmd.bias), float(cmd.amplitude)),
            (float(tau[0]), float(tau[1]), float(tau[2])),
        )


def main(args: list[str] | None = None) -> None:
    """Entry point of ``fish-controller``."""
    sys.exit(run_node_main(ControllerNode, "fish-controller", args))


if __name__ == "__main__":
    main()
