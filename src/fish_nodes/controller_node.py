"""`fish-controller`: the control law plus fin inverse (a block of the controller registry).

From /fish/state/twist, /fish/reference/twist and /fish/observer/disturbance, all stamped t_k
and joined on that stamp in both time modes (all three derive from state k), publishes
/fish/fin/command and /fish/control/wrench stamped t_k (step 5 of ``ClosedLoop.step``). A law
that acts on position errors (a baseline: ``needs_pose`` in fish_controller.registry) also
joins /fish/state/pose, /fish/reference/pose, /fish/reference/phase and
/fish/observer/current (the guidance's current estimate, shared by every law with an
observer, issue 10). Parameters: the common ones (``controller`` names the law),
``trajectory``, ``safety.state_timeout`` and the law's ``gains.*`` (fish_system.ros_params).

The fin command never carries a NaN: a refused input or a failing or non-finite control step
is logged and answered with the last valid command (with the new stamp, so a lockstep run goes
on). In real time the node runs the latched failsafe of the node base (``FAILSAFE``,
docs/safety.md): no fresh valid step for ``safety.state_timeout`` (the stale input is named by
its topic) or the orchestrator's stop -> the neutral command (f = 0, bias 0) until
``/fish/controller/arm`` (std_srvs/Trigger).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus

from fish_controller.blocks import ControlInputs
from fish_controller.model_watch import ModelWatch, ModelWatchState  # issue 11 hook
from fish_controller.registry import REGISTRY
from fish_msgs_py import graph
from fish_msgs_py.topics import (
    CURRENT_HAT,  # issue 10: the shared current estimate
    DIST_HAT,
    FIN,
    POSE,
    REF_PHASE,  # issue 9 hook
    REF_POSE,
    REF_TWIST,
    TWIST,
    WRENCH,
)
from fish_nodes.base import ParamSpec, gain_params, run_node_main, safety_specs
from fish_nodes.block_node import BlockNode, Inlet, Triple
from fish_system.ros_params import build_controller
from fish_system.safety import LIMITS


class ControllerNode(BlockNode):
    """tau_k and fin command k from nu_k, (u_r, r_r)_k and d_hat_k (see module docstring)."""

    SPEC = graph.CONTROLLER
    OUTPUTS = (FIN, WRENCH)  # the plant waits for the first
    EXTRA_PARAMS = (
        ParamSpec("trajectory", "", "JSON trajectory spec (laws that plan on it: the MPC)"),
        *safety_specs("controller"),  # safety.state_timeout (rule C)
    )
    HOLD_ACTION = "holding the last valid fin command"
    FAILSAFE = True

    def __init__(self, **kwargs: Any) -> None:
        """Build the control law named by ``controller`` and wire the topics."""
        super().__init__(**kwargs)
        self.block = build_controller(self.param_values, self.fish_params)
        # --- issue 11 hook: the model watch, reported on /diagnostics ---
        info = REGISTRY[str(self.param_values["controller"])]
        # an open-loop programme (the identification excitation) holds the fin at its limits
        # on purpose and has no model to compare with: no watch for it
        self.model_watch = None if info.open_loop else ModelWatch(self.fish_params, self.rate)
        self.model_watch_state = ModelWatchState()
        self._watch_saturation = not info.uses_observer
        # --- end of issue 11 hook ---
        self.wire()

    def extra_params(self, controller: str) -> tuple[ParamSpec, ...]:
        """The law's gains, one typed parameter per field of its gains dataclass."""
        return gain_params("gains", REGISTRY[controller].gains_class)

    def inlets(self) -> tuple[Inlet, ...]:
        """Reference twist, disturbance estimate, twist (and pose, reference pose)."""
        base = (Inlet(REF_TWIST), Inlet(DIST_HAT), Inlet(TWIST))
        if self.pose_controller:  # (REF_PHASE: issue 9 hook, the reference time)
            return (
                *base,
                Inlet(POSE, unwrap_yaw=True),
                Inlet(REF_POSE),
                Inlet(REF_PHASE),
                Inlet(CURRENT_HAT),
            )
        return base

    def initial_outputs(self) -> tuple[Triple, ...]:
        """Before the first step: the law's initial command (tail still), no wrench."""
        c0 = self.block.initial_command
        return (float(c0.freq), float(c0.bias), float(c0.amplitude)), (0.0, 0.0, 0.0)

    def neutral_outputs(self) -> tuple[Triple, ...]:
        """The neutral command (f = 0, bias 0, the law's amplitude) and no wrench."""
        amplitude = float(self.block.initial_command.amplitude)
        return (LIMITS.neutral_freq, LIMITS.neutral_bias, amplitude), (0.0, 0.0, 0.0)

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
                t_ref=float(inputs[5][2]) if pose else None,  # issue 9 hook
                v_f_hat=np.array(inputs[6][:2]) if pose else None,  # issue 10: shared current
            )
        )
        cmd, tau = ctl.command, ctl.tau
        # --- issue 11 hook: the model watch (fish_controller.model_watch) ---
        was = self.model_watch_state.fired_at
        if self.model_watch is not None:
            self.model_watch_state = self.model_watch.step(
                self.model_watch_state,
                t,
                np.array(d_hat),
                (float(cmd.freq), float(cmd.bias)),
                self._watch_saturation,
                np.array(nu),
            )
        if was is None and self.model_watch_state.fired_at is not None:
            self.get_logger().warning(self.model_watch_state.message)
            self.publish_diagnostics()
        # --- end of issue 11 hook ---
        return (
            (float(cmd.freq), float(cmd.bias), float(cmd.amplitude)),
            (float(tau[0]), float(tau[1]), float(tau[2])),
        )

    def extra_statuses(self) -> list[DiagnosticStatus]:
        """A WARN status of the model watch once it fired (issue 11)."""
        state = getattr(self, "model_watch_state", None)
        if state is None or state.fired_at is None:
            return []
        return [self.watch_status(DiagnosticStatus.WARN, "model_watch", state.message)]


def main(args: list[str] | None = None) -> None:
    """Entry point of ``fish-controller``."""
    sys.exit(run_node_main(ControllerNode, "fish-controller", args))


if __name__ == "__main__":
    main()
