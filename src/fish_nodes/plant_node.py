"""`fish-plant`: the simulated fish (exact plant, ``fish_plant.blocks.PlantBlock``) as a node.

Publishes /fish/state/pose, /fish/state/twist and /clock; subscribes /fish/fin/command,
/fish/truth/disturbance and /fish/truth/current.

- Lockstep (``lockstep:=true``, the default): the plant owns simulated time. Once every
  endpoint of the graph is matched (start gate, see ``fish_nodes.base.FishNode``) it
  publishes state 0 stamped t_0 = 0; it integrates [t_k, t_k+1] only when the fin command and
  the truth disturbance and current stamped t_k have all arrived (joined on stamps), then
  publishes state k+1 from that callback. After ``n_steps`` states it stops.
- Real time (``lockstep:=false``): a steady wall-clock timer at the control rate; tick k
  integrates the last interval with the LATEST fin command and truth values (zero until the
  first arrive) and publishes state k stamped k / rate. It waits for nobody once started.

A fin command that is not finite is refused (logged, the last valid command is held): the
plant never integrates a NaN.
"""

from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np
from rclpy.clock import Clock as RclClock
from rclpy.clock import ClockType

from fish_msgs_py import graph
from fish_msgs_py.cdr import ClockCodec, PlanarCodec
from fish_msgs_py.lockstep import StampJoin
from fish_msgs_py.topics import (
    CURRENT_TRUE,
    DIST_TRUE,
    FIN,
    POSE,
    RECORD_MAX_AHEAD,
    RECORD_PROGRESS,
    TWIST,
)
from fish_nodes.base import FishNode, ParamSpec, run_node_main

_FIN, _DIST, _CUR = 0, 1, 2


def may_step(k: int, recorded_k: int, gated: bool, max_ahead: int = RECORD_MAX_AHEAD) -> bool:
    """May the lockstep plant publish state k, the recorder having every topic up to step
    recorded_k? (Flow control, fish_msgs_py.topics.RECORD_PROGRESS.)"""
    return not gated or k - recorded_k <= max_ahead


class PlantNode(FishNode):
    """The exact plant stepping one control period per fin command (see module docstring)."""

    SPEC = graph.PLANT
    EXTRA_PARAMS = (
        ParamSpec("publish_clock", True, "publish /clock (simulated time) with every state"),
        ParamSpec(
            "stall_warning",
            5.0,
            "lockstep: warn if a step's inputs are missing this long",
            "s",
            0.1,
            3600.0,
        ),
    )
    HOLD_ACTION = "holding the last valid value"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.block = self.system.plant
        self.publish_clock = bool(self.param_values["publish_clock"])
        self.stall_warning = float(self.param_values["stall_warning"])
        self._pose = self.add_output(POSE)
        self._twist = self.add_output(TWIST)
        self._clock_pub, self._clock_codec = self.add_clock_output()
        self._fin_codec = PlanarCodec(FIN)
        self._dist_codec = PlanarCodec(DIST_TRUE)
        self._cur_codec = PlanarCodec(CURRENT_TRUE)
        # last valid inputs: what a refused value is replaced by (and real time's "latest")
        self._fin: tuple[float, float] = (0.0, 0.0)
        self._d = np.zeros(3)
        self._vf = np.zeros(2)
        self._join = StampJoin(("fin", "disturbance", "current"), ordered=True)
        self.k = 0  # the step whose state was published last (or is next, before start)
        self.finished = False
        self.halted = False  # halt(): no further state (an orderly stop of the whole graph)
        self.started_at: float | None = None
        self.missed_ticks = 0  # real time: ticks whose fin command was not the latest state's
        self._latest_fin_ns = -1
        self._last_state_ns = -1
        self._stalled_since = 0.0
        self.add_input(FIN, self._on_fin)
        # lockstep with a recorder: run at most RECORD_MAX_AHEAD steps ahead of what it wrote
        self._gated = self.lockstep and self.expect_recorder
        self._recorded_k = -1  # last step the recorder has on every topic
        self._held = False  # a state is due but waits for the recorder
        if self._gated:
            self._progress_codec = ClockCodec()
            self.add_input(RECORD_PROGRESS, self._on_progress, wait=False, defer=False)
        self.add_input(DIST_TRUE, self._on_dist, wait=self.lockstep)
        self.add_input(CURRENT_TRUE, self._on_current, wait=self.lockstep)
        mode = "lockstep" if self.lockstep else "real time"
        self.get_logger().info(
            f"{mode}, {self.n_steps} steps at {self.rate:g} Hz, scenario "
            f"'{self.scenario.name}': waiting for peers"
        )

    # --- start ------------------------------------------------------------------------------
    def on_ready(self) -> None:
        self.started_at = time.monotonic()
        if self.lockstep:
            self._stall_timer = self.create_timer(
                1.0, self._check_stall, clock=RclClock(clock_type=ClockType.STEADY_TIME)
            )
            self._publish_state()
        else:
            self._tick_timer = self.create_timer(
                self.dt, self._tick, clock=RclClock(clock_type=ClockType.STEADY_TIME)
            )
        self.get_logger().info("all peers matched: step 0")

    def halt(self) -> None:
        """Publish no further state (what SIGINT does to the process, for in-process graphs)."""
        self.halted = True

    def _publish_state(self) -> None:
        """Publish the state of step self.k (stamp t_k)."""
        if self.halted:
            return
        ns = self.grid.ns(self.k)
        x = self.block.state.x
        self._pose.send(ns, float(x[0]), float(x[1]), float(x[2]))
        self._twist.send(ns, float(x[3]), float(x[4]), float(x[5]))
        if self.publish_clock:
            self._clock_pub.publish(self._clock_codec.pack(ns))
        self._last_state_ns = ns
        self._stalled_since = time.monotonic()

    # --- inputs -----------------------------------------------------------------------------
    def _on_fin(self, raw: bytes) -> None:
        ns, v = self.unpack(self._fin_codec, raw)
        if ns < 0:
            return
        fin = self._fin if v is None else (v[0], v[1])
        if self.lockstep:
            self._put(_FIN, ns, fin)
        else:
            self._fin = fin
            self._latest_fin_ns = ns

    def _on_dist(self, raw: bytes) -> None:
        ns, v = self.unpack(self._dist_codec, raw)
        if ns < 0:
            return
        d = self._d if v is None else np.array(v)
        if self.lockstep:
            self._put(_DIST, ns, d)
        else:
            self._d = d

    def _on_current(self, raw: bytes) -> None:
        ns, v = self.unpack(self._cur_codec, raw)
        if ns < 0:
            return
        vf = self._vf if v is None else np.array(v[:2])
        if self.lockstep:
            self._put(_CUR, ns, vf)
        else:
            self._vf = vf

    # --- lockstep ---------------------------------------------------------------------------
    def _put(self, index: int, ns: int, value: Any) -> None:
        try:
            k = self.grid.k(ns)
        except ValueError as exc:
            self.report(f"{self._join.names[index]} input refused: {exc}")
            return
        for _, (fin, d, vf) in self._join.put(index, k, value):
            self._fin, self._d, self._vf = fin, d, vf
            self.block.step(fin, d, vf, self.dt)  # 6. integrate [t_k, t_k+1]
            self.k += 1
            if self.k >= self.n_steps:
                self._finish()
            elif may_step(self.k, self._recorded_k, self._gated):
                self._publish_state()
            else:
                self._held = True

    def _on_progress(self, raw: bytes) -> None:
        try:
            self._recorded_k = max(self._recorded_k, self.grid.k(self._progress_codec.unpack(raw)))
        except ValueError as exc:
            self.report(f"{RECORD_PROGRESS.name} refused: {exc}")
            return
        if self._held and may_step(self.k, self._recorded_k, self._gated):
            self._held = False
            self._publish_state()

    def _check_stall(self) -> None:
        if self.finished:
            return
        waited = time.monotonic() - self._stalled_since
        if waited > self.stall_warning:
            missing = ", ".join(self._join.missing(self.k))
            self.get_logger().warning(
                f"step {self.k} (t = {self.grid.t(self.k):.3f} s) has waited {waited:.1f} s "
                f"for: {missing}"
            )
            self._stalled_since = time.monotonic()

    # --- real time --------------------------------------------------------------------------
    def _tick(self) -> None:
        if self.k > 0:
            if self._latest_fin_ns != self._last_state_ns:
                self.missed_ticks += 1
            self.block.step(self._fin, self._d, self._vf, self.dt)
        self._publish_state()
        self.k += 1
        if self.k >= self.n_steps:
            self._tick_timer.cancel()
            self._finish()

    def _finish(self) -> None:
        self.finished = True
        extra = (
            f"; {self.missed_ticks} of {self.n_steps - 1} ticks applied an older fin command"
            if not self.lockstep
            else ""
        )
        self.get_logger().info(f"run complete: {self.n_steps} states published{extra}")


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node_main(PlantNode, "fish-plant", args))


if __name__ == "__main__":
    main()
