"""`fish-observer`: the disturbance observer (``fish_observer.block.ObserverBlock``) as a node.

Publishes /fish/observer/disturbance (d_hat, body frame) stamped t_k from /fish/state/twist
stamped t_k and the fin command of the step before (step 3 of ``ClosedLoop.step``):

- lockstep: joined on stamps, twist(t_k) with fin(t_k-1); fin of "step -1" is (0, 0);
- real time: twist(t_k) with the latest fin command received.
"""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np

from fish_msgs_py import graph
from fish_msgs_py.cdr import PlanarCodec
from fish_msgs_py.lockstep import StampJoin
from fish_msgs_py.topics import DIST_HAT, FIN, TWIST
from fish_nodes.base import FishNode, ParamSpec, run_node_main

_TWIST, _FIN = 0, 1


class ObserverNode(FishNode):
    """d_hat_k from nu_k and fin command k-1 (see module docstring)."""

    SPEC = graph.OBSERVER
    EXTRA_PARAMS = (
        ParamSpec(
            "observer_gain",
            0.0,
            "NDO gain K (Eq 9), 0.0 = the scenario's observer.K",
            "1/s",
            0.0,
            1000.0,
        ),
    )
    HOLD_ACTION = "publishing the last valid disturbance estimate"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.block = self.system.observer
        self._out = self.add_output(DIST_HAT)
        self._twist_codec = PlanarCodec(TWIST)
        self._fin_codec = PlanarCodec(FIN)
        self._join = StampJoin(("twist", "fin"), ordered=self.lockstep)
        if self.lockstep:
            self._join.put(_FIN, 0, (0.0, 0.0))  # ClosedLoop: fin_prev = (0, 0) at k = 0
        self._fin_latest: tuple[float, float] = (0.0, 0.0)
        self._held = (0.0, 0.0, 0.0)
        self.add_input(FIN, self._on_fin)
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

    def _on_twist(self, raw: bytes) -> None:
        ns, v = self.unpack(self._twist_codec, raw)
        if ns < 0:
            return
        try:
            key = self.key_of(ns)
        except ValueError as exc:
            self.report(f"{TWIST.name}: {exc}")
            return
        if self.lockstep:
            self._run(self._join.put(_TWIST, key, v))
        else:
            self._run([(key, [v, self._fin_latest])])

    def _run(self, ready: list[tuple[int, list[Any]]]) -> None:
        for key, (nu, fin_prev) in ready:
            t = self.time_of(key)
            if nu is not None and fin_prev is not None:
                try:
                    d = self.block.step(t, np.array(nu), fin_prev)
                    out = (float(d[0]), float(d[1]), float(d[2]))
                    if math.isfinite(out[0]) and math.isfinite(out[1]) and math.isfinite(out[2]):
                        self._held = out
                    else:
                        self.report(
                            f"observer gave d_hat = {out} at t = {t:.3f} s; {self.HOLD_ACTION}"
                        )
                except ValueError as exc:
                    self.report(f"observer failed at t = {t:.3f} s: {exc}; {self.HOLD_ACTION}")
            self._out.send(self.stamp_of(key), *self._held)


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node_main(ObserverNode, "fish-observer", args))


if __name__ == "__main__":
    main()
