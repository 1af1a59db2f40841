"""`fish-disturbance`: the disturbance injector (``fish_plant.blocks.InjectorBlock``) as a node.

Answers every /fish/state/pose stamped t_k with /fish/truth/disturbance (body-frame wrench at
t_k for the fish's yaw) and /fish/truth/current (world-frame water current at t_k), both
stamped t_k. Poses come from one writer in order, so no join is needed; the same code runs in
lockstep and in real time. Simulation only: the real fish has no injector.
"""

from __future__ import annotations

import math
import sys
from typing import Any

from fish_msgs_py import graph
from fish_msgs_py.cdr import PlanarCodec
from fish_msgs_py.lockstep import YawUnwrap
from fish_msgs_py.topics import CURRENT_TRUE, DIST_TRUE, POSE
from fish_nodes.base import FishNode, run_node_main


class DisturbanceNode(FishNode):
    """d(t_k, psi_k) and v_f(t_k) for every pose (step 2 of ``ClosedLoop.step``)."""

    SPEC = graph.DISTURBANCE
    HOLD_ACTION = "publishing the last valid disturbance and current"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.block = self.system.injector
        self._dist = self.add_output(DIST_TRUE)
        self._cur = self.add_output(CURRENT_TRUE)
        self._pose_codec = PlanarCodec(POSE)
        self._unwrap = YawUnwrap()
        self._held = ((0.0, 0.0, 0.0), (0.0, 0.0))
        self.add_input(POSE, self._on_pose)

    def _on_pose(self, raw: bytes) -> None:
        ns, v = self.unpack(self._pose_codec, raw)
        if ns < 0:
            return
        try:
            key = self.key_of(ns)
        except ValueError as exc:
            self.report(f"{POSE.name}: {exc}")
            return
        if v is not None:
            t = self.time_of(key)
            try:
                d, vf = self.block.step(t, self._unwrap(v[2]))
                out = ((float(d[0]), float(d[1]), float(d[2])), (float(vf[0]), float(vf[1])))
                if all(math.isfinite(x) for x in (*out[0], *out[1])):
                    self._held = out
                else:
                    self.report(f"injector gave {out} at t = {t:.3f} s; {self.HOLD_ACTION}")
            except ValueError as exc:
                self.report(f"injector failed at t = {t:.3f} s: {exc}; {self.HOLD_ACTION}")
        (d0, d1, d2), (v0, v1) = self._held
        self._dist.send(ns, d0, d1, d2)
        self._cur.send(ns, v0, v1, 0.0)


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node_main(DisturbanceNode, "fish-disturbance", args))


if __name__ == "__main__":
    main()
