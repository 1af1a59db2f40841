"""`fish-serial-bridge --port PATH [--baud N]`: the real fish (or its emulator) as the plant.

Stands in for ``fish-plant`` (node ``/fish/plant``): the fish's FISH_STATE frames become
/fish/state/pose and /fish/state/twist, /fish/fin/command becomes FISH_FIN_COMMAND frames, over
the MAVLink 2 link of docs/serial_protocol.md (``fish_msgs_py.wire``, pyserial).

- **Only validated states are published**: a frame must pass framing, CRC, signature, replay
  and sender checks (:class:`fish_msgs_py.wire.link.LinkEndpoint`), carry a fish time newer than
  the last one of its boot, no saturated field and no position jump the fish cannot make.
  Every refusal is counted by reason.
- **Stamps**: the fish's clock mapped onto the ROS clock (offset = the least observed
  arrival delay over the last 2 s, so transit jitter does not enter the stamps). ``stamps:
  run`` (default) publishes that time minus the one of the first published state (stamps start
  at 0, as today's graph expects, once the graph listens); ``stamps: ros`` the ROS-clock time.
- **The tail**: each FISH_TAIL becomes /fish/fin/state (phase, frequency, bias), stamped like
  the states, for the tail-phase observer (``observer_fin_phase``).
- **Commands**: a command carries the stamp of the state it answers; the bridge sends the fish
  time of that state, the command clipped to the fin's limits and a validity window.
- **Link health** on /diagnostics (``diagnostic_msgs/DiagnosticArray``) once a second and at
  once when the link is lost (no valid state for ``link_timeout``), the fish reboots, or its
  failsafe latches: frame rate, counters, latencies, the fish's faults.
- **Arming**: the fish is armed when the graph is ready, and again after a reboot if it was
  armed (``auto_arm``); after a latched failsafe only the ``~/arm`` service (std_srvs/Trigger)
  re-arms; ``~/disarm`` disarms.
- **Rule P on the host** (docs/safety.md): no valid fin command for the run's
  ``safety.cmd_timeout`` of ``/fish/plant`` (or one older than that by its stamp) -> a neutral
  command and a disarm to the fish, latched until ``~/arm``, a /diagnostics ERROR. The fish's
  firmware keeps its own failsafe (its compiled-in ``cmd_timeout``), which the bridge does not
  change: a host can stop the fin earlier, never later.
- **Reconnect**: a port that fails or disappears is reopened every 0.2 s (re-plug); a
  reboot (the fish's clock restarts) resets the clock mapping.
- **Shutdown** (SIGINT, SIGTERM): a neutral command and a disarm go out before the port closes.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from collections import OrderedDict, deque
from pathlib import Path
from typing import Any

import serial
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock as RclClock
from rclpy.clock import ClockType
from std_srvs.srv import Trigger

from fish_msgs_py import graph
from fish_msgs_py.cdr import PlanarCodec
from fish_msgs_py.errors import FishConfigError
from fish_msgs_py.topics import (
    ARM,
    DIAGNOSTICS,
    END_OF_RUN,
    FIN,
    POSE,
    SAFETY_STOP,
    TAIL_STATE,
    TWIST,
)
from fish_msgs_py.wire import codec
from fish_msgs_py.wire.link import LinkEndpoint, host_endpoint, read_key
from fish_nodes.base import FishNode, ParamSpec, run_node_main
from fish_nodes.msgs import MSG_TYPES, qos_profile
from fish_nodes.plant_node import PlantNode
from fish_system.safety import LIMITS, STAMP_REASONS, CommandWatchdog, StateValidator

#: Environment variable naming the signing key file when no parameter or option gives one.
KEY_ENV = "FISH_SIGNING_KEY_FILE"
#: Diagnostic status name of the link.
DIAG_NAME = "fish/serial_bridge: link"
#: Window of the clock-offset estimate [s] (module docstring).
OFFSET_WINDOW_S = 2.0
#: Period of the watchdog timer [s]: link loss is reported within link_timeout + this.
WATCHDOG_PERIOD_S = 0.02
#: Heartbeat period on a live link, and while the link is lost (a rebooted fish adopts the
#: bridge's signing timestamp from it, fish_system.firmware_emulator) [s].
HEARTBEAT_PERIOD_S = 1.0
HEARTBEAT_LOST_PERIOD_S = 0.1
#: Arm and disarm are repeated this often until the fish acknowledges [s].
ARM_RETRY_S = 0.2


class SerialBridgeNode(FishNode):
    """The serial bridge (module docstring)."""

    SPEC = graph.PLANT
    EXTRA_PARAMS = (
        # the plant section of the run's file: the fish ignores the simulator's, the bridge
        # keeps safety.cmd_timeout (rule P on the host side, beside the fish's own)
        *PlantNode.EXTRA_PARAMS,
        ParamSpec("port", "", "serial port of the fish, or the emulator's pty"),
        ParamSpec("baud", 115200, "line rate (8N1)", "bit/s", 1200, 10_000_000),
        ParamSpec("signing_key_file", "", f"shared signing key file ('' = ${KEY_ENV})"),
        ParamSpec("stamps", "ros", "'ros': ROS time; 'run': ROS time minus the first state's"),
        ParamSpec("command_validity", 0.1, "validity window of each command", "s", 0.01, 0.5),
        ParamSpec(
            "link_timeout",
            LIMITS.state_timeout,
            "no valid state this long: link lost (docs/safety.md state_timeout)",
            "s",
            0.02,
            5.0,
        ),
        ParamSpec("auto_arm", True, "arm the fish with the graph's arm and after a reboot"),
        ParamSpec("stats_file", "", "JSON file with the link's counters, written at the end"),
    )

    def __init__(self, **kwargs: Any) -> None:
        """Open the link (or keep trying), wire the topics, start the reader thread."""
        super().__init__(**kwargs)
        v = self.param_values
        self.port = str(v["port"])
        if not self.port:
            raise FishConfigError("fish-serial-bridge: parameter port is empty: name a port")
        self.baud = int(v["baud"])
        key_file = str(v["signing_key_file"]) or os.environ.get(KEY_ENV, "")
        if not key_file:
            raise FishConfigError(
                f"fish-serial-bridge: no signing key: set signing_key_file, --key-file or "
                f"${KEY_ENV} (a file of 64 hex digits shared with the fish)"
            )
        self.stamps = str(v["stamps"])
        if self.stamps not in ("run", "ros"):
            raise FishConfigError(f"parameter stamps = {self.stamps!r} must be 'run' or 'ros'")
        self.validity_ms = int(round(float(v["command_validity"]) * 1000.0))
        self.link_timeout = float(v["link_timeout"])
        self.auto_arm = bool(v["auto_arm"])
        self.stats_file = str(v["stats_file"])
        self.ep: LinkEndpoint = host_endpoint(read_key(key_file))
        self.lockstep = False  # the fish runs in real time: the gate counts no injector
        self._pose = self.add_output(POSE)
        self._twist = self.add_output(TWIST)
        self._tail_out = self.add_output(TAIL_STATE, wait=False)  # FISH_TAIL, for the observer
        self._fin_codec = PlanarCodec(FIN)
        self.add_input(FIN, self._on_fin)
        self.validator = StateValidator(self.fish_params, self.safety_limits)
        # rule P on the host side (docs/safety.md): the run's safety.cmd_timeout, which the
        # fish's firmware does not receive (its own failsafe, compiled in, stays the last line:
        # a host can make the stop earlier, never later)
        self.cmd_watchdog = CommandWatchdog(self.safety_limits)
        self._host_fault_reported = False  # the host latch was logged and acted on
        self._graph_stopped = False  # the orchestrator's stop latched it (no fault of ours)
        self.create_subscription(
            MSG_TYPES[SAFETY_STOP.msg_type],
            SAFETY_STOP.name,
            self._on_stop,
            qos_profile(SAFETY_STOP.qos),
        )
        self.create_subscription(
            MSG_TYPES[ARM.msg_type], ARM.name, self._on_graph_arm, qos_profile(ARM.qos)
        )
        self.diag_pub = self.create_publisher(
            MSG_TYPES[DIAGNOSTICS.msg_type], DIAGNOSTICS.name, qos_profile(DIAGNOSTICS.qos)
        )
        self.create_service(Trigger, "~/arm", self._srv_arm)
        self.create_service(Trigger, "~/disarm", self._srv_disarm)
        self._lock = threading.Lock()  # the endpoint (sequence, signing time) and the port
        self._ser: serial.Serial | None = None
        self._stop = threading.Event()
        # --- link state (reader thread and timers) ---
        self.counts: dict[str, int] = {
            "states_published": 0,
            "tails_published": 0,
            "states_rejected_repeated": 0,
            "states_rejected_saturated": 0,
            "states_rejected_implausible": 0,
            "commands_sent": 0,
            "commands_unmatched": 0,
            "commands_refused": 0,
            "reboots": 0,
            "reconnects": 0,
            "link_losses": 0,
        }
        self.events: list[dict[str, Any]] = []
        self._boot = 0
        self._last_ms: int | None = None
        self._offsets: deque[tuple[float, int]] = deque()
        self._origin_ns: int | None = None
        self._last_stamp = -1
        self._stamp_to_fish: OrderedDict[int, int] = OrderedDict()
        self._state_rx: dict[int, float] = {}
        self._last_valid_mono: float | None = None
        self.link_up = False
        self.fish_flags = 0
        self.fish_faults = 0
        self.fish_status: dict[str, int] = {}
        self.tail: codec.FishTail | None = None
        self._frames_window: deque[float] = deque()
        self._loop_ms: deque[float] = deque(maxlen=1000)
        self._want_armed: bool | None = None  # arm/disarm pending until acknowledged
        self._arm_intent = False  # the last request: arm (True) or disarm
        self._arm_sent = 0.0
        self._last_hb = 0.0
        self._last_cmd_tx = 0.0
        self._level = -1
        self._message = ""
        self._stopped = False
        steady = RclClock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(WATCHDOG_PERIOD_S, self._watchdog, clock=steady)
        self.create_timer(1.0, self._publish_diagnostics, clock=steady)
        self._reader = threading.Thread(target=self._read_loop, name="serial-reader", daemon=True)
        self._reader.start()
        self.get_logger().info(
            f"serial bridge on {self.port} at {self.baud} baud, stamps '{self.stamps}': "
            f"waiting for the fish and the graph"
        )

    # --- the port -----------------------------------------------------------------------------
    def _open(self) -> bool:
        try:
            ser = serial.Serial(self.port, self.baud, timeout=0.05, write_timeout=0.05)
            ser.reset_input_buffer()  # bytes from before we listened are stale
        except (serial.SerialException, OSError, ValueError):
            return False
        with self._lock:
            self.ep.drop_buffer()
            self._ser = ser
        self._event("port_open", port=self.port)
        return True

    def _close(self, why: str) -> None:
        with self._lock:
            ser, self._ser = self._ser, None
        if ser is not None:
            try:
                ser.close()
            except (serial.SerialException, OSError):
                pass
            self._event("port_closed", why=why)

    def _write(self, frames: bytes) -> bool:
        ser = self._ser
        if ser is None:
            return False
        try:
            ser.write(frames)
        except (serial.SerialException, OSError):
            return False
        return True

    def _read_loop(self) -> None:
        opened_once = False
        while not self._stop.is_set():
            if self._ser is None:
                if not self._open():
                    self._stop.wait(0.2)
                    continue
                if opened_once:
                    self.counts["reconnects"] += 1
                opened_once = True
            ser = self._ser
            if ser is None:
                continue
            try:
                data = ser.read(1)
                if data and ser.in_waiting:
                    data += ser.read(ser.in_waiting)
            except (serial.SerialException, OSError, TypeError) as exc:
                self._close(f"read failed: {exc}")
                continue
            if not data:
                continue
            now_ns = self.get_clock().now().nanoseconds
            mono = time.monotonic()
            with self._lock:
                msgs = self.ep.feed(data)
            for msg in msgs:
                self._on_frame(msg, now_ns, mono)

    # --- frames from the fish -------------------------------------------------------------------
    def _on_frame(self, msg: Any, now_ns: int, mono: float) -> None:
        m = self.ep.m
        mid = msg.get_msgId()
        if mid == m.MAVLINK_MSG_ID_FISH_STATE:
            self._on_state(codec.state_from_fields(msg), len(msg.get_msgbuf()), now_ns, mono)
        elif mid == m.MAVLINK_MSG_ID_FISH_TAIL:
            self.tail = codec.tail_from_fields(msg)
            self._publish_tail(self.tail)
        elif mid == m.MAVLINK_MSG_ID_FISH_STATUS:
            self.fish_faults = int(msg.faults)
            self.fish_flags = int(msg.flags)
            self.fish_status = {
                "rx_crc_errors": int(msg.rx_crc_errors),
                "rx_sig_errors": int(msg.rx_sig_errors),
                "cmd_rejected": int(msg.cmd_rejected),
                "missed_ticks": int(msg.missed_ticks),
                "cmd_latency_max_us": int(msg.cmd_latency_max),
            }
        elif mid == m.MAVLINK_MSG_ID_COMMAND_ACK and msg.command == m.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.result == m.MAV_RESULT_ACCEPTED:
                self._event("ack", armed=self._want_armed)
                self._want_armed = None
        elif mid == m.MAVLINK_MSG_ID_STATUSTEXT:
            text = msg.text.decode(errors="replace") if isinstance(msg.text, bytes) else msg.text
            self._event("fish_text", text=str(text))
            self.get_logger().warning(f"fish: {text}")

    def _on_state(self, s: codec.FishState, nbytes: int, now_ns: int, mono: float) -> None:
        if self._last_ms is not None and s.time_boot_ms <= self._last_ms:
            if s.time_boot_ms == self._last_ms:
                self.counts["states_rejected_repeated"] += 1  # the same sample again
                return
            self._rebooted(s)  # signed and newer by signature, older by clock: a new boot
        if s.saturated:
            self.counts["states_rejected_saturated"] += 1
            return
        if not self.link_up:  # after a gap (stall, reboot, re-plug) a new time base begins
            self.validator.reset_time_base()
        ns = s.time_boot_ms * 1_000_000  # validated in the fish's own time base
        why = self.validator.check_pose(ns, s.x, s.y, s.psi) or self.validator.check_twist(
            ns, s.u, s.v, s.r
        )
        if why is not None and why not in STAMP_REASONS:
            self.counts["states_rejected_implausible"] += 1
            return
        self._last_ms = s.time_boot_ms
        self._last_valid_mono = mono
        self._frames_window.append(mono)
        # fish clock -> ROS clock: the least delay seen lately (module docstring)
        airtime_ns = int(nbytes * 10 / self.baud * 1e9)
        offset = now_ns - airtime_ns - s.time_boot_ms * 1_000_000
        self._offsets.append((mono, offset))
        while self._offsets and self._offsets[0][0] < mono - OFFSET_WINDOW_S:
            self._offsets.popleft()
        stamp = self._fish_time_ns(s.time_boot_ms)
        if s.failsafe and not (self.fish_flags & codec.FLAG_FAILSAFE):
            self._event("fish_failsafe")
        self.fish_flags = s.flags
        if self.stamps == "run":
            if not self.ready:
                return  # today's graph: stamps from 0 once it listens
            if self._origin_ns is None:
                self._origin_ns = stamp
            stamp -= self._origin_ns
        stamp = max(stamp, self._last_stamp + 1000)  # strictly increasing (1 us)
        self._last_stamp = stamp
        self._stamp_to_fish[stamp] = s.time_boot_ms
        self._state_rx[stamp] = mono
        while len(self._stamp_to_fish) > 100:
            old, _ = self._stamp_to_fish.popitem(last=False)
            self._state_rx.pop(old, None)
        self._pose.send(stamp, s.x, s.y, s.psi)
        self._twist.send(stamp, s.u, s.v, s.r)
        self.counts["states_published"] += 1

    def _fish_time_ns(self, time_boot_ms: int) -> int:
        """The fish's clock mapped onto the ROS clock [ns]: the least delay seen lately."""
        return min(o for _, o in self._offsets) + time_boot_ms * 1_000_000

    def _publish_tail(self, tail: codec.FishTail) -> None:
        """FISH_TAIL -> /fish/fin/state, stamped in the states' time base (module docstring).

        Not before the first state of this boot has set the clock mapping (or, with ``stamps:
        run``, the origin); counted by ``tails_published``.
        """
        if not self._offsets or (self.stamps == "run" and self._origin_ns is None):
            return
        stamp = self._fish_time_ns(tail.time_boot_ms)
        if self.stamps == "run":
            assert self._origin_ns is not None
            stamp -= self._origin_ns
        if stamp < 0:
            return
        self._tail_out.send(stamp, tail.phase, tail.frequency, tail.bias)
        self.counts["tails_published"] += 1

    def _rebooted(self, s: codec.FishState) -> None:
        self.counts["reboots"] += 1
        self._boot += 1
        self._last_ms = None
        self.validator.reset_time_base()
        self._offsets.clear()
        self._stamp_to_fish.clear()
        self._state_rx.clear()
        self.ep.reset_sequence()
        self._event("reboot_detected", time_boot_ms=s.time_boot_ms)
        self.get_logger().warning("the fish rebooted: clock mapping reset")
        if self.auto_arm and self._arm_intent:  # it was armed by us before: arm it again
            self._request_arm(True)
        self._publish_diagnostics()

    # --- commands to the fish -------------------------------------------------------------------
    def _on_fin(self, raw: bytes) -> None:
        ns, v = self.unpack(self._fin_codec, raw)
        if ns < 0 or v is None:
            self.counts["commands_refused"] += 1
            return
        fish_ms = self._stamp_to_fish.get(ns)
        if fish_ms is None:
            self.counts["commands_unmatched"] += 1  # answers a state of another boot or none
            return
        now = time.monotonic()
        dog = self.cmd_watchdog
        dog.command(now, (v[0], v[1]), stamp_age=max(self._last_stamp - ns, 0) * 1e-9)
        if dog.fault is not None:  # latched (or this command too old): nothing swims
            self._host_failsafe(now)
            return
        p = self.fish_params
        c = codec.FinCommand(
            state_time_boot_ms=fish_ms,
            frequency=min(max(v[0], 0.0), p.f_max),
            bias=min(max(v[1], -p.bias_max), p.bias_max),
            amplitude=min(max(v[2], 0.0), p.delta_a),
            valid_ms=self.validity_ms,
        )
        with self._lock:
            frames = self.ep.command(c)
            frames += self._extras(now)
            ok = self._write(frames)
        if ok:
            self.counts["commands_sent"] += 1
            self._last_cmd_tx = now
            rx = self._state_rx.get(ns)
            if rx is not None:
                self._loop_ms.append((now - rx) * 1e3)

    def _extras(self, now: float) -> bytes:
        """Heartbeat and pending arm/disarm, sent right after a command (caller holds the lock)."""
        out = b""
        period = HEARTBEAT_PERIOD_S if self.link_up else HEARTBEAT_LOST_PERIOD_S
        if now - self._last_hb >= period:
            out += self.ep.heartbeat(fish=False)
            self._last_hb = now
        if self._want_armed is not None and now - self._arm_sent >= ARM_RETRY_S:
            out += self.ep.arm(self._want_armed)
            self._arm_sent = now
        return out

    def _request_arm(self, arm: bool) -> None:
        self._want_armed = arm
        self._arm_intent = arm
        self._arm_sent = 0.0
        self._event("arm_request" if arm else "disarm_request")

    def on_ready(self) -> None:
        """Every endpoint is matched: arm the fish (auto_arm)."""
        self._event("graph_ready")
        if self.auto_arm:
            self._request_arm(True)

    def _on_graph_arm(self, _msg: Any) -> None:
        """The graph's arm (fish_msgs_py.topics.ARM): arm the fish (auto_arm)."""
        self._event("graph_arm")
        if self.auto_arm and self._want_armed is None and not self.fish_flags & codec.FLAG_ARMED:
            self._request_arm(True)

    def _on_stop(self, msg: Any) -> None:
        """The orchestrator's stop (fish_msgs_py.topics.SAFETY_STOP): neutral, disarm."""
        self._event("graph_stop", reason=str(msg.data), end_of_run=msg.data == END_OF_RUN)
        self.cmd_watchdog.trip(f"stop from the orchestrator: {msg.data}", time.monotonic())
        self._host_fault_reported = self._graph_stopped = True  # the stop is its own report
        self._request_arm(False)
        self._send_neutral()

    def _host_failsafe(self, now: float) -> None:
        """Rule P latched on the host: neutral and disarm the fish, report once."""
        if self._host_fault_reported:
            return
        self._host_fault_reported = True
        self._event("host_failsafe", reason=self.cmd_watchdog.fault)
        self.get_logger().error(
            f"neutral fin command, fish disarmed (latched until ~/arm): {self.cmd_watchdog.fault}"
        )
        self._request_arm(False)
        self._send_neutral()
        self._publish_diagnostics()

    def _srv_arm(self, _req: Any, res: Any) -> Any:
        self.cmd_watchdog.arm()
        self._host_fault_reported = self._graph_stopped = False
        self._request_arm(True)
        res.success = self.link_up
        res.message = "arm sent" if self.link_up else "arm queued: the link is down"
        return res

    def _srv_disarm(self, _req: Any, res: Any) -> Any:
        self._request_arm(False)
        res.success = self.link_up
        res.message = "disarm sent" if self.link_up else "disarm queued: the link is down"
        return res

    # --- watchdog and diagnostics ---------------------------------------------------------------
    def _watchdog(self) -> None:
        now = time.monotonic()
        dog = self.cmd_watchdog  # rule P: neutral within cmd_timeout, one period ahead
        dog.output(now, horizon=WATCHDOG_PERIOD_S)
        if dog.fault is not None:
            self._host_failsafe(now)
        last = self._last_valid_mono
        up = last is not None and now - last <= self.link_timeout
        if up != self.link_up:
            self.link_up = up
            if not up:
                self.counts["link_losses"] += 1
                self.get_logger().warning(
                    f"link lost: no valid state from {self.port} for {self.link_timeout:g} s"
                )
            else:
                self.get_logger().info(f"link up: the fish answers on {self.port}")
            self._event(
                "link_up" if up else "link_lost",
                last_valid_age_s=None if last is None else now - last,
            )
            self._publish_diagnostics()
        elif self._level_now()[0] != self._level:
            self._publish_diagnostics()
        if now - self._last_cmd_tx > 0.05:  # no command traffic: heartbeat and arm go alone
            with self._lock:
                extras = self._extras(now)
                if extras:
                    self._write(extras)

    def _level_now(self) -> tuple[int, str]:
        if self._ser is None:
            return 2, f"port {self.port} not open (reconnecting)"
        if not self.link_up:
            return 2, f"link lost: no valid state for more than {self.link_timeout:g} s"
        if self.cmd_watchdog.fault is not None and not self._graph_stopped:
            return 2, f"host failsafe latched ({self.cmd_watchdog.fault}): call ~/arm"
        if self.fish_flags & codec.FLAG_FAILSAFE:
            return 2, "fish failsafe latched (no valid command for cmd_timeout): call ~/arm"
        if not self.fish_flags & codec.FLAG_ARMED:
            return 1, "fish disarmed"
        if self.fish_faults & ~codec.FAULT_BOOT:
            return 1, "fish faults: " + ", ".join(codec.fault_names(self.fish_faults))
        return 0, "link ok"

    def _publish_diagnostics(self) -> None:
        level, message = self._level_now()
        self._level, self._message = level, message
        now = time.monotonic()
        while self._frames_window and self._frames_window[0] < now - 1.0:
            self._frames_window.popleft()
        loop = sorted(self._loop_ms)
        c = self.ep.counters.as_dict()
        values = {
            "port": self.port,
            "baud": str(self.baud),
            "state_rate_hz": str(len(self._frames_window)),
            "last_state_age_s": "none"
            if self._last_valid_mono is None
            else f"{now - self._last_valid_mono:.3f}",
            **{f"rx_{k}": str(n) for k, n in c.items()},
            **{k: str(n) for k, n in self.counts.items()},
            "bridge_loop_ms_p50": f"{loop[len(loop) // 2]:.2f}" if loop else "none",
            "bridge_loop_ms_max": f"{loop[-1]:.2f}" if loop else "none",
            "fish_flags": str(self.fish_flags),
            "fish_faults": ",".join(codec.fault_names(self.fish_faults)) or "none",
            **{f"fish_{k}": str(n) for k, n in self.fish_status.items()},
            **{f"refused_{k}": str(n) for k, n in self.validator.counts.items()},
        }
        if self.tail is not None:
            values["tail_frequency_hz"] = f"{self.tail.frequency:.3f}"
            values["tail_bias_rad"] = f"{self.tail.bias:.4f}"
        status = DiagnosticStatus(
            level=bytes([level]),
            name=DIAG_NAME,
            message=message,
            hardware_id=self.port,
            values=[KeyValue(key=k, value=v) for k, v in values.items()],
        )
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(arr)

    def _event(self, kind: str, **extra: Any) -> None:
        self.events.append({"kind": kind, "t_mono": time.monotonic(), **extra})

    # --- shutdown --------------------------------------------------------------------------------
    def _neutral(self) -> codec.FinCommand:
        fish_ms = self._last_ms if self._last_ms is not None else 0
        return codec.FinCommand(
            fish_ms, LIMITS.neutral_freq, LIMITS.neutral_bias, 0.0, self.validity_ms
        )

    def _send_neutral(self) -> None:
        with self._lock:
            self._write(self.ep.command(self._neutral()) + self.ep.arm(False))

    def stop_fish(self, timeout: float = 0.3) -> None:
        """Neutral command and disarm (repeated until acknowledged or ``timeout``)."""
        self._stopped = True
        if self._ser is None:
            return
        self._want_armed = False
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and self._want_armed is not None:
            self._send_neutral()
            time.sleep(0.05)
        self._event("stopped", disarm_acknowledged=self._want_armed is None)

    def results(self) -> dict[str, Any]:
        """Counters and events (the stats file)."""
        return {
            "port": self.port,
            "link_rx": self.ep.counters.as_dict(),
            **self.counts,
            "fish_status": self.fish_status,
            "refused": dict(self.validator.counts),
            "fish_faults": codec.fault_names(self.fish_faults),
            "bridge_loop_ms": sorted(self._loop_ms)[-5:],
            "events": self.events,
        }

    def destroy_node(self) -> None:
        """Stop the fish (if not yet), the reader, close the port, write the stats; destroy."""
        try:
            if not self._stopped:
                self.stop_fish()
        finally:
            self._stop.set()
            self._reader.join(timeout=1.0)
            self._close("shutdown")
            if self.stats_file:
                Path(self.stats_file).write_text(json.dumps(self.results(), indent=1))
        super().destroy_node()  # type: ignore[no-untyped-call]


def main(args: list[str] | None = None) -> None:
    """Entry point of ``fish-serial-bridge``.

    ``--port PATH [--baud N] [--key-file F] [--stats F] [--stamps ros|run] [--ros-args ...]``:
    the options become the node's parameters.
    """
    argv = list(sys.argv[1:] if args is None else args)
    ros = argv[argv.index("--ros-args") :] if "--ros-args" in argv else []
    own = argv[: len(argv) - len(ros)]
    p = argparse.ArgumentParser(prog="fish-serial-bridge", description=__doc__.splitlines()[0])
    p.add_argument("--port", required=True, help="serial port or the emulator's pty")
    p.add_argument("--baud", type=int, default=None, help="line rate [bit/s] (default 115200)")
    p.add_argument("--key-file", default=None, help=f"signing key file (default ${KEY_ENV})")
    p.add_argument("--stats", default=None, help="JSON file with the link counters at the end")
    p.add_argument("--stamps", choices=("run", "ros"), default=None, help="stamp convention")
    opts = p.parse_args(own)
    overrides = [f"port:={opts.port}"]
    if opts.baud is not None:
        overrides.append(f"baud:={opts.baud}")
    if opts.key_file:
        overrides.append(f"signing_key_file:={opts.key_file}")
    if opts.stats:
        overrides.append(f"stats_file:={opts.stats}")
    if opts.stamps:
        overrides.append(f"stamps:={opts.stamps}")
    ros_args = [*ros, "--ros-args", *[x for o in overrides for x in ("-p", o)]]
    sys.exit(run_bridge(["fish-serial-bridge", *ros_args]))


def run_bridge(args: list[str]) -> int:
    """``fish_nodes.base.run_node_main`` with the fish stopped first on a signal.

    The neutral command and the disarm go out at once, before the publishers are flushed (a
    second signal during the flush must not leave the fin beating). Exit codes as there.
    """
    return run_node_main(
        SerialBridgeNode, "fish-serial-bridge", args, on_stop=lambda node: node.stop_fish()
    )


if __name__ == "__main__":
    main()
