"""`fish-guidance`: reference and velocity correction (``GuidanceBlock``) as a node.

From /fish/state/pose and /fish/state/twist stamped t_k and the fin command of the step
before, publishes /fish/reference/pose, /fish/reference/twist (u_r, r_r of Eq 22) and
/fish/observer/current (the current estimate), all stamped t_k (step 4 of
``ClosedLoop.step``):

- lockstep: pose(t_k), twist(t_k), fin(t_k-1) joined on stamps; fin of "step -1" is (0, 0);
- real time: pose and twist joined on their (common) stamp, with the latest fin command.
"""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np

from fish_msgs_py import graph
from fish_msgs_py.cdr import PlanarCodec
from fish_msgs_py.lockstep import StampJoin, YawUnwrap
from fish_msgs_py.topics import CURRENT_HAT, FIN, POSE, REF_POSE, REF_TWIST, TWIST
from fish_nodes.base import FishNode, run_node_main

_POSE, _TWIST, _FIN = 0, 1, 2


class GuidanceNode(FishNode):
    """Reference at t_k and the corrected velocity reference (see module docstring)."""

    SPEC = graph.GUIDANCE
    HOLD_ACTION = "publishing the last valid reference"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.block = self.system.guidance
        self._ref_pose = self.add_output(REF_POSE)
        self._ref_twist = self.add_output(REF_TWIST)
        self._current = self.add_output(CURRENT_HAT)
        self._pose_codec = PlanarCodec(POSE)
        self._twist_codec = PlanarCodec(TWIST)
        self._fin_codec = PlanarCodec(FIN)
        self._unwrap = YawUnwrap()
        if self.lockstep:
            self._join = StampJoin(("pose", "twist", "fin"), ordered=True)
            self._join.put(_FIN, 0, (0.0, 0.0))  # ClosedLoop: fin_prev = (0, 0) at k = 0
        else:
            self._join = StampJoin(("pose", "twist"), ordered=False)
        self._fin_latest: tuple[float, float] = (0.0, 0.0)
        ref0 = self.block.trajectory.sample(0.0)
        psi0 = math.atan2(ref0.dp[1], ref0.dp[0])
        self._held = ((float(ref0.p[0]), float(ref0.p[1]), psi0), (0.0, 0.0), (0.0, 0.0))
        self.add_input(FIN, self._on_fin)
        self.add_input(POSE, self._on_pose)
        self.add_input(TWIST, self._on_twist)

    def _on_fin(self, raw: bytes) -> None:
        ns, v = self.unpack(self._fin_codec, raw)
        if ns < 0:
            return
        if not self.lockstep:
            if v is not None:
                self._fin_latest = (v[0], v[1])
            return
        try:
            k = self.grid.k(ns) + 1  # fin of step k-1 feeds step k
        except ValueError as exc:
            self.report(f"{FIN.name}: {exc}")
            return
        self._run(self._join.put(_FIN, k, None if v is None else (v[0], v[1])))

    def _on_pose(self, raw: bytes) -> None:
        ns, v = self.unpack(self._pose_codec, raw)
        if ns >= 0:
            if v is not None:
                v = (v[0], v[1], self._unwrap(v[2]))
            self._on_state(_POSE, ns, v)

    def _on_twist(self, raw: bytes) -> None:
        ns, v = self.unpack(self._twist_codec, raw)
        if ns >= 0:
            self._on_state(_TWIST, ns, v)

    def _on_state(self, index: int, ns: int, v: tuple[float, float, float] | None) -> None:
        try:
            key = self.key_of(ns)
        except ValueError as exc:
            self.report(f"{self._join.names[index]}: {exc}")
            return
        ready = self._join.put(index, key, v)
        if not self.lockstep:
            ready = [(k, [eta, nu, self._fin_latest]) for k, (eta, nu) in ready]
        self._run(ready)

    def _run(self, ready: list[tuple[int, list[Any]]]) -> None:
        for key, (eta, nu, fin_prev) in ready:
            t = self.time_of(key)
            if eta is not None and nu is not None and fin_prev is not None:
                try:
                    gd = self.block.step(t, np.array(eta), np.array(nu), fin_prev)
                    rp, rt, vf = gd.ref_pose, gd.ref_twist, gd.out.v_f_hat
                    out = (
                        (float(rp[0]), float(rp[1]), float(rp[2])),
                        (float(rt[0]), float(rt[1])),
                        (float(vf[0]), float(vf[1])),
                    )
                    if all(math.isfinite(x) for part in out for x in part):
                        self._held = out
                    else:
                        self.report(f"guidance gave {out} at t = {t:.3f} s; {self.HOLD_ACTION}")
                except ValueError as exc:
                    self.report(f"guidance failed at t = {t:.3f} s: {exc}; {self.HOLD_ACTION}")
            ns = self.stamp_of(key)
            (x_d, y_d, psi_d), (u_r, r_r), (vfx, vfy) = self._held
            self._ref_twist.send(ns, u_r, 0.0, r_r)  # the controller waits for this one
            self._ref_pose.send(ns, x_d, y_d, psi_d)
            self._current.send(ns, vfx, vfy, 0.0)


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node_main(GuidanceNode, "fish-guidance", args))


if __name__ == "__main__":
    main()
