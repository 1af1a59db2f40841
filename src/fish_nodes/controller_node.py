"""`fish-controller`: adaptive inverse sliding mode plus fin inverse (``ControllerBlock``).

From /fish/state/twist, /fish/reference/twist and /fish/observer/disturbance, all stamped t_k
and joined on that stamp (in both time modes: all three derive from state k), publishes
/fish/fin/command and /fish/control/wrench stamped t_k (step 5 of ``ClosedLoop.step``). A
baseline law (PID, SMC, MPC of issue 4), which acts on position errors, also joins
/fish/state/pose and /fish/reference/pose (``graph_config.controller_uses_pose``); the
sliding mode ignores both, so its graph does not carry them to this node.

The fin command never carries a NaN: a refused input, a failing or non-finite control step
logs an error naming the value and publishes the last valid command again (with the new
stamp, so a lockstep run goes on).
"""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np

from fish_msgs_py import graph
from fish_msgs_py.cdr import PlanarCodec
from fish_msgs_py.lockstep import StampJoin, YawUnwrap
from fish_msgs_py.topics import DIST_HAT, FIN, POSE, REF_POSE, REF_TWIST, TWIST, WRENCH
from fish_nodes.base import FishNode, run_node_main

_TWIST, _REF, _DHAT, _POSE, _REF_POSE = 0, 1, 2, 3, 4


class ControllerNode(FishNode):
    """tau_k and fin command k from nu_k, (u_r, r_r)_k and d_hat_k (see module docstring)."""

    SPEC = graph.CONTROLLER
    HOLD_ACTION = "holding the last valid fin command"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.block = self.system.control
        self._fin = self.add_output(FIN)
        self._wrench = self.add_output(WRENCH)
        self._twist_codec = PlanarCodec(TWIST)
        self._ref_codec = PlanarCodec(REF_TWIST)
        self._dhat_codec = PlanarCodec(DIST_HAT)
        names = ("twist", "reference twist", "d_hat")
        if self.pose_controller:
            names += ("pose", "reference pose")
        self._join = StampJoin(names, ordered=self.lockstep)
        c0 = self.block.initial_command
        self._held_fin = (float(c0.freq), float(c0.bias), float(c0.amplitude))
        self._held_tau = (0.0, 0.0, 0.0)
        self.add_input(REF_TWIST, lambda raw: self._on(_REF, self._ref_codec, raw))
        self.add_input(DIST_HAT, lambda raw: self._on(_DHAT, self._dhat_codec, raw))
        self.add_input(TWIST, lambda raw: self._on(_TWIST, self._twist_codec, raw))
        if self.pose_controller:
            self._unwrap = YawUnwrap()
            self._pose_codec = PlanarCodec(POSE)
            self._ref_pose_codec = PlanarCodec(REF_POSE)
            self.add_input(POSE, lambda raw: self._on(_POSE, self._pose_codec, raw))
            self.add_input(REF_POSE, lambda raw: self._on(_REF_POSE, self._ref_pose_codec, raw))

    def _on(self, index: int, codec: PlanarCodec, raw: bytes) -> None:
        ns, v = self.unpack(codec, raw)
        if ns < 0:
            return
        try:
            key = self.key_of(ns)
        except ValueError as exc:
            self.report(f"{codec.spec.name}: {exc}")
            return
        if index == _POSE and v is not None:
            v = (v[0], v[1], self._unwrap(v[2]))
        for key_, inputs in self._join.put(index, key, v):
            self._run(key_, inputs)

    def _run(self, key: int, inputs: list[Any]) -> None:
        t = self.time_of(key)
        if all(v is not None for v in inputs):
            nu, ref, d_hat = inputs[0], inputs[1], inputs[2]
            extra = (np.array(inputs[3]), np.array(inputs[4])) if self.pose_controller else ()
            try:
                ctl = self.block.step(t, np.array(nu), ref[0], ref[2], np.array(d_hat), *extra)
                cmd, tau = ctl.command, ctl.tau
                fin = (float(cmd.freq), float(cmd.bias), float(cmd.amplitude))
                w = (float(tau[0]), float(tau[1]), float(tau[2]))
                if all(math.isfinite(x) for x in (*fin, *w)):
                    self._held_fin, self._held_tau = fin, w
                else:
                    self.report(
                        f"control step gave fin {fin}, tau {w} at t = {t:.3f} s; "
                        f"{self.HOLD_ACTION} {self._held_fin}"
                    )
            except ValueError as exc:
                self.report(
                    f"control step failed at t = {t:.3f} s: {exc}; "
                    f"{self.HOLD_ACTION} {self._held_fin}"
                )
        ns = self.stamp_of(key)
        self._fin.send(ns, *self._held_fin)  # first: the plant waits for it
        self._wrench.send(ns, *self._held_tau)


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node_main(ControllerNode, "fish-controller", args))


if __name__ == "__main__":
    main()
