"""`fish-plant`: the simulated fish (exact plant, ``fish_plant.blocks.PlantBlock``) as a node.

Publishes /fish/state/pose, /fish/state/twist, /clock and, every tenth of a second, the servo's
tail on /fish/fin/state (what FISH_TAIL carries from a real fish); subscribes /fish/fin/command,
/fish/truth/disturbance and /fish/truth/current (and, in lockstep with a recorder,
/fish/record/progress). When the plant steps and when a state goes out is decided by the pure
:class:`fish_system.plant_driver.PlantDriver` (lockstep, flow control, real time); this node
decodes, hands over and publishes. A fin command that is not finite is refused (logged, the last
valid command is held): the plant never integrates a NaN. Parameters: the common ones and
``initial_pose``, ``initial_twist`` (fish_system.ros_params), ``publish_clock``,
``stall_warning``, ``safety.cmd_timeout``.

Real time: the plant side's rule of docs/safety.md (``fish_system.safety.CommandWatchdog``,
what every bridge implements too): no valid fin command for ``safety.cmd_timeout`` (0.5 s) or one
older than that by its stamp, or the orchestrator's ``/fish/safety/stop`` -> the neutral
command (f = 0, bias 0), latched until ``/fish/plant/arm`` (std_srvs/Trigger); /diagnostics
error at once.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from rclpy.clock import Clock as RclClock
from rclpy.clock import ClockType
from std_srvs.srv import Trigger

from fish_msgs_py import graph
from fish_msgs_py.cdr import ClockCodec, PlanarCodec
from fish_msgs_py.topics import (
    CURRENT_TRUE,
    DIST_TRUE,
    END_OF_RUN,
    FIN,
    POSE,
    RECORD_PROGRESS,
    SAFETY_STOP,
    TAIL_STATE,
    TWIST,
    tail_state_every,
)
from fish_nodes.base import FishNode, ParamSpec, run_node_main, safety_specs
from fish_nodes.msgs import MSG_TYPES, qos_profile
from fish_system.plant_driver import CURRENT, DISTURBANCE, INPUT_NAMES, PlantDriver
from fish_system.plant_driver import FIN as FIN_INPUT
from fish_system.ros_params import build_plant
from fish_system.safety import CommandWatchdog, tick_horizon


class PlantNode(FishNode):
    """The exact plant stepping one control period per fin command (see module docstring)."""

    SPEC = graph.PLANT
    EXTRA_PARAMS = (
        ParamSpec("initial_pose", (0.0, 0.0, 0.0), "x, y, psi at t = 0", "m, m, rad", size=3),
        ParamSpec("initial_twist", (0.0, 0.0, 0.0), "u, v, r at t = 0", "m/s, m/s, rad/s", size=3),
        ParamSpec("publish_clock", True, "publish /clock (simulated time) with every state"),
        ParamSpec(
            "stall_warning",
            5.0,
            "lockstep: warn if a step's inputs are missing this long",
            "s",
            0.1,
            3600.0,
        ),
        *safety_specs("plant"),  # safety.cmd_timeout (rule P)
    )
    HOLD_ACTION = "holding the last valid value"

    def __init__(self, **kwargs: Any) -> None:
        """Build the plant and its driver from the node's parameters; wire the topics."""
        super().__init__(**kwargs)
        self.block = build_plant(self.param_values, self.fish_params)
        self.driver = PlantDriver(
            self.block,
            self.grid,
            self.n_steps,
            lockstep=self.lockstep,
            gated=self.expect_recorder,
        )
        self.publish_clock = bool(self.param_values["publish_clock"])
        self.stall_warning = float(self.param_values["stall_warning"])
        self._pose = self.add_output(POSE)
        self._twist = self.add_output(TWIST)
        # the servo's tail, as a fish reports it (FISH_TAIL): nobody has to listen
        self._tail = self.add_output(TAIL_STATE, wait=False)
        self._tail_every = tail_state_every(self.rate)
        self._clock_pub, self._clock_codec = self.add_clock_output()
        self._stalled_since = 0.0
        self.started_at: float | None = None
        self.add_input(FIN, self._input(FIN_INPUT, PlanarCodec(FIN), 2))
        if self.driver.gated:
            self._progress_codec = ClockCodec()
            self.add_input(RECORD_PROGRESS, self._on_progress, wait=False, defer=False)
        self.add_input(
            DIST_TRUE, self._input(DISTURBANCE, PlanarCodec(DIST_TRUE), 3), wait=self.lockstep
        )
        self.add_input(
            CURRENT_TRUE, self._input(CURRENT, PlanarCodec(CURRENT_TRUE), 2), wait=self.lockstep
        )
        self.cmd_watchdog: CommandWatchdog | None = None
        if not self.lockstep:
            self.cmd_watchdog = CommandWatchdog(self.safety_limits)
            self.create_subscription(
                MSG_TYPES[SAFETY_STOP.msg_type],
                SAFETY_STOP.name,
                self._on_stop,
                qos_profile(SAFETY_STOP.qos),
            )
            self.create_service(Trigger, "~/arm", self._on_arm)
        self.enable_diagnostics()
        mode = "lockstep" if self.lockstep else "real time"
        self.get_logger().info(
            f"{mode}, {self.n_steps} steps at {self.rate:g} Hz: waiting for peers"
        )

    # --- compatibility views of the driver's state -------------------------------------------
    @property
    def k(self) -> int:
        """The step whose state was published last (or is next)."""
        return self.driver.k

    @property
    def finished(self) -> bool:
        """All ``n_steps`` states are published."""
        return self.driver.finished

    @property
    def missed_ticks(self) -> int:
        """Real time: ticks whose fin command was not the latest state's."""
        return self.driver.missed_ticks

    # --- start ------------------------------------------------------------------------------
    def on_ready(self) -> None:
        """Every endpoint is matched: publish state 0 (lockstep) or start the tick timer."""
        self.started_at = time.monotonic()
        steady = RclClock(clock_type=ClockType.STEADY_TIME)
        if self.lockstep:
            self._stall_timer = self.create_timer(1.0, self._check_stall, clock=steady)
            self._publish(self.driver.start())
        else:
            self._tick_timer = self.create_timer(self.dt, self._tick, clock=steady)
        self.get_logger().info("all peers matched: step 0")

    def halt(self) -> None:
        """Publish no further state (what SIGINT does to the process, for in-process graphs)."""
        self.driver.halted = True

    def _publish(self, due: bool) -> None:
        """Publish the block's state stamped t_k of the driver's step, if ``due``."""
        if not due:
            if self.driver.finished:
                self._finish()
            return
        ns = self.grid.ns(self.driver.k)
        state = self.block.state
        x = state.x
        if self.driver.k % self._tail_every == 0:  # the observer applies it at its next step
            self._tail.send(ns, *state.tail)
        self._pose.send(ns, float(x[0]), float(x[1]), float(x[2]))
        self._twist.send(ns, float(x[3]), float(x[4]), float(x[5]))
        if self.publish_clock:
            self._clock_pub.publish(self._clock_codec.pack(ns))
        self._stalled_since = time.monotonic()

    # --- inputs -----------------------------------------------------------------------------
    def _input(self, index: int, codec: PlanarCodec, width: int) -> Callable[[bytes], None]:
        def on_message(raw: bytes) -> None:
            ns, v = self.unpack(codec, raw)
            if ns < 0:
                return
            value: Any = None
            if v is not None:
                value = (v[0], v[1]) if index == FIN_INPUT else np.array(v[:width])
                dog = self.cmd_watchdog
                if dog is not None and index == FIN_INPUT:
                    age = (self.grid.ns(self.driver.k) - ns) * 1e-9
                    dog.command(time.monotonic(), value, stamp_age=age)
                    self._note_fault()
            try:
                due = self.driver.put(index, ns, value)
            except ValueError as exc:
                self.report(f"{INPUT_NAMES[index]} input refused: {exc}")
                return
            self._publish(due)

        return on_message

    def _on_progress(self, raw: bytes) -> None:
        try:
            k = self.grid.k(self._progress_codec.unpack(raw))
        except ValueError as exc:
            self.report(f"{RECORD_PROGRESS.name} refused: {exc}")
            return
        self._publish(self.driver.progress(k))

    def _check_stall(self) -> None:
        if self.driver.finished:
            return
        waited = time.monotonic() - self._stalled_since
        if waited > self.stall_warning:
            self.get_logger().warning(
                f"step {self.driver.k} (t = {self.grid.t(self.driver.k):.3f} s) has waited "
                f"{waited:.1f} s for: {', '.join(self.driver.missing())}"
            )
            self._stalled_since = time.monotonic()

    # --- real time --------------------------------------------------------------------------
    def _note_fault(self, quiet: bool = False) -> None:
        """Publish /diagnostics and log once when the command watchdog has just latched."""
        dog = self.cmd_watchdog
        if dog is not None and dog.fault is not None and self.fault is None:
            self.fault = dog.fault
            self.fault_at = dog.fault_at if dog.fault_at is not None else time.monotonic()
            log = self.get_logger().info if quiet else self.get_logger().error
            log(f"neutral fin command (latched until re-armed): {dog.fault}")
            self.publish_diagnostics()

    def _on_stop(self, msg: Any) -> None:
        if self.cmd_watchdog is not None:
            self.cmd_watchdog.trip(f"stop from the orchestrator: {msg.data}", time.monotonic())
            self.driver.fin = self.cmd_watchdog.neutral_command
            self._note_fault(quiet=msg.data == END_OF_RUN)

    def _on_arm(self, _request: Any, response: Any) -> Any:
        if self.cmd_watchdog is None:
            response.success, response.message = False, "no watchdog in lockstep"
            return response
        response.message = self.cmd_watchdog.arm()
        response.success = True
        self.fault = self.fault_at = None
        self.get_logger().warning(f"re-armed: {response.message}")
        self.publish_diagnostics()
        return response

    def _tick(self) -> None:
        dog = self.cmd_watchdog
        if dog is not None:  # what the fin does over the coming interval
            self.driver.fin = dog.output(time.monotonic(), horizon=tick_horizon(self.dt))
            self._note_fault()
        self._publish(self.driver.tick())
        self.driver.ticked()
        if self.driver.finished:
            self._tick_timer.cancel()
            self._finish()

    def _finish(self) -> None:
        if getattr(self, "_finished_logged", False):
            return
        self._finished_logged = True
        extra = (
            f"; {self.driver.missed_ticks} of {self.n_steps - 1} ticks applied an older fin "
            f"command"
            if not self.lockstep
            else ""
        )
        self.get_logger().info(f"run complete: {self.n_steps} states published{extra}")


def main(args: list[str] | None = None) -> None:
    """Entry point of ``fish-plant``."""
    sys.exit(run_node_main(PlantNode, "fish-plant", args))


if __name__ == "__main__":
    main()
