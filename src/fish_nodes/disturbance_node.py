"""`fish-disturbance`: the disturbance injector (``fish_plant.blocks.InjectorBlock``) as a node.

Answers every /fish/state/pose stamped t_k with /fish/truth/disturbance (body-frame wrench at
t_k for the fish's yaw) and /fish/truth/current (world-frame water current at t_k), both
stamped t_k (step 2 of ``ClosedLoop.step``). Simulation only: the real fish has no injector.
Parameters: the common ones and ``seed``, ``disturbances`` (fish_system.ros_params).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

from fish_msgs_py import graph
from fish_msgs_py.topics import CURRENT_TRUE, DIST_TRUE, POSE
from fish_nodes.base import ParamSpec, run_node_main
from fish_nodes.block_node import BlockNode, Inlet, Triple
from fish_system.ros_params import build_injector


class DisturbanceNode(BlockNode):
    """d(t_k, psi_k) and v_f(t_k) for every pose (see module docstring)."""

    SPEC = graph.DISTURBANCE
    OUTPUTS = (DIST_TRUE, CURRENT_TRUE)
    EXTRA_PARAMS = (
        ParamSpec("seed", 0, "seed of the random disturbance components", "", 0, 2**31 - 1),
        ParamSpec(
            "disturbances", "[]", "JSON list of disturbance components (fish_plant.disturbances)"
        ),
    )
    HOLD_ACTION = "publishing the last valid disturbance and current"

    def __init__(self, **kwargs: Any) -> None:
        """Build the injector from the node's parameters and wire the topics."""
        super().__init__(**kwargs)
        self.block = build_injector(self.param_values)
        self.wire()

    def inlets(self) -> tuple[Inlet, ...]:
        """The pose (its continuous yaw turns the world-frame waves into the body frame)."""
        return (Inlet(POSE, unwrap_yaw=True),)

    def step_block(self, t: float, inputs: Sequence[tuple[float, ...]]) -> tuple[Triple, ...]:
        """The disturbance wrench and the current at t for the fish's yaw."""
        d, vf = self.block.step(t, inputs[0][2])
        return (float(d[0]), float(d[1]), float(d[2])), (float(vf[0]), float(vf[1]), 0.0)


def main(args: list[str] | None = None) -> None:
    """Entry point of ``fish-disturbance``."""
    sys.exit(run_node_main(DisturbanceNode, "fish-disturbance", args))


if __name__ == "__main__":
    main()
