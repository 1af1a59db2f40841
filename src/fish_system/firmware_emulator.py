"""The fish's firmware, emulated: the exact plant in real time behind a pseudo-terminal.

The reference a firmware author tests against (docs/serial_protocol.md). :class:`Firmware` holds
the firmware's rules and is pure (every method takes the time); :class:`Emulator` runs it in real
time on a pty with the link's baud rate and injected link faults.

Firmware rules (docs/serial_protocol.md, "Firmware rules"):

- Control tick every 1 / control_rate s: the plant integrates the last interval with the fin
  command that is in force at the tick (as ``fish-plant`` does in real time,
  ``fish_system.plant_driver``), then the state is sampled and sent as FISH_STATE stamped with
  the tick's ``time_boot_ms``. Before the first arm the fish is held at its initial pose.
- A FISH_FIN_COMMAND is valid if the fish is armed, not in failsafe, and
  ``0 <= now - state_time_boot_ms <= min(valid_ms, cmd_timeout)``; otherwise it is refused and
  counted. A valid command is clipped to the servo's limits (f_min .. f_max, +-bias_max,
  0 .. delta_a; counted and flagged) and takes effect at the next tick; the servo then slews at
  f_slew and bias_slew (the exact plant's servo, ``fish_plant.plant``).
- No valid command for ``cmd_timeout`` while armed (the arm counts as one): the fin setpoint
  goes to neutral (f = 0, bias 0) at that instant, the failsafe latches (FISH_STATE_FLAG_FAILSAFE,
  FISH_FAULT_CMD_TIMEOUT) and a FISH_STATUS and a STATUSTEXT go out at once; only an arm clears
  it. Disarm: neutral, not latched.
- HEARTBEAT once a second, FISH_STATUS twice a second and at once on a new fault, FISH_TAIL
  ten times a second; COMMAND_LONG
  MAV_CMD_COMPONENT_ARM_DISARM is answered by COMMAND_ACK.
- Signing timestamps: the fish has no real-time clock; it starts from the value it persisted
  (once a second) and adopts any newer timestamp of a verified frame of the bridge (MAVLink
  signing rule), so after a reboot its frames are accepted once it heard the bridge.
- A reboot restarts ``time_boot_ms`` and the sequence numbers, disarms, and sets
  FISH_FAULT_BOOT; the fish itself (the plant) swims on with the fin slewing to neutral.
"""

from __future__ import annotations

import errno
import heapq
import json
import math
import os
import random
import select
import time
import tty
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from fish_msgs_py.errors import FishConfigError
from fish_msgs_py.wire import codec
from fish_msgs_py.wire.link import LinkEndpoint, fish_endpoint
from fish_plant.blocks import InjectorBlock, PlantBlock
from fish_plant.params import FishParams
from fish_system.ros_params import build_injector, build_plant, node_values
from fish_system.safety import LIMITS

#: No valid command for this long -> neutral, latched [s]: the plant side's cmd_timeout of the
#: safety rules (docs/safety.md, fish_system.safety.LIMITS).
CMD_TIMEOUT_S = LIMITS.cmd_timeout
#: The link's default baud rate (8N1: 10 bit times per byte).
DEFAULT_BAUD = 115200
BITS_PER_BYTE = 10
#: Silence after a reboot before the firmware sends again [s] (a small MCU's boot, assumed).
BOOT_TIME_S = 0.3
#: HEARTBEAT and FISH_STATUS periods in control ticks at 100 Hz (1 Hz and 2 Hz).
HEARTBEAT_PERIOD_S = 1.0
STATUS_PERIOD_S = 0.5
#: FISH_TAIL period [s] (10 Hz).
TAIL_PERIOD_S = 0.1
#: The fish persists its signing timestamp this often [s] (docstring).
PERSIST_PERIOD_S = 1.0
#: A frame that would wait longer than this for the line is not sent (transmit overrun) [s].
TX_QUEUE_LIMIT_S = 0.02

FAULT_KINDS = ("byte_errors", "drop", "duplicate", "stall", "reboot", "garbage")


@dataclass(frozen=True)
class LinkFault:
    """One injected link fault, from ``at_s`` after the first arm for ``duration_s``.

    ``value``: byte error probability per byte (byte_errors), frame probability (drop,
    duplicate), number of frames (garbage); unused for stall and reboot.
    """

    kind: str
    at_s: float
    duration_s: float = 0.0
    value: float = 0.0

    @staticmethod
    def parse(text: str) -> LinkFault:
        """``KIND@T[:DURATION][=VALUE]``, e.g. ``stall@5:1``, ``byte_errors@2:3=1e-3``.

        Raises:
            FishConfigError: unknown kind or a malformed number (names the text).
        """
        try:
            kind, rest = text.split("@", 1)
            value = 0.0
            if "=" in rest:
                rest, v = rest.split("=", 1)
                value = float(v)
            duration = 0.0
            if ":" in rest:
                rest, d = rest.split(":", 1)
                duration = float(d)
            at = float(rest)
        except ValueError:
            raise FishConfigError(
                f"link fault {text!r} must look like KIND@T[:DURATION][=VALUE]"
            ) from None
        if kind not in FAULT_KINDS:
            raise FishConfigError(f"link fault kind {kind!r} must be one of {FAULT_KINDS}")
        if at < 0 or duration < 0 or not math.isfinite(at + duration + value):
            raise FishConfigError(f"link fault {text!r}: times must be finite and >= 0 s")
        if kind in ("byte_errors", "drop", "duplicate") and not 0.0 <= value <= 1.0:
            raise FishConfigError(f"link fault {text!r}: probability {value} not within 0..1")
        return LinkFault(kind, at, duration, value)


@dataclass
class FirmwareStats:
    """Counters of the firmware (FISH_STATUS and the emulator's stats file)."""

    states_sent: int = 0
    cmd_accepted: int = 0
    cmd_rejected: int = 0
    cmd_clipped: int = 0
    missed_ticks: int = 0
    armed_ticks: int = 0
    tx_overruns: int = 0
    latency_s: list[float] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)


class Firmware:
    """The firmware's rules over the exact plant (module docstring). Times are monotonic [s].

    Args:
        params: the fish.
        plant: the exact plant at its initial state.
        injector: the disturbances acting on the fish (None: calm water).
        key: the shared signing key.
        rate: control rate [Hz].
        cmd_timeout: no valid command for this long -> neutral, latched [s].
        persisted_timestamp: the signing timestamp the fish starts from [10 us].
    """

    def __init__(
        self,
        params: FishParams,
        plant: PlantBlock,
        injector: InjectorBlock | None,
        key: bytes,
        *,
        rate: float = 100.0,
        cmd_timeout: float = CMD_TIMEOUT_S,
        persisted_timestamp: int = 0,
    ) -> None:
        if not 1.0 <= rate <= 1000.0:
            raise FishConfigError(f"control rate {rate} Hz must be within 1 .. 1000 Hz")
        if not 0.0 < cmd_timeout <= 10.0:
            raise FishConfigError(f"cmd_timeout {cmd_timeout} s must be within 0 .. 10 s")
        self.params = params
        self.plant = plant
        self.injector = injector
        self.key = key
        self.dt = 1.0 / rate
        self.cmd_timeout = cmd_timeout
        self.stats = FirmwareStats()
        self.boots = 0
        self.first_arm: float | None = None  # the run's time origin (disturbances, faults)
        self.persisted_timestamp = persisted_timestamp
        self.rx_earlier: dict[str, int] = {}
        self._boot(0.0)

    # --- boot -------------------------------------------------------------------------------
    def _boot(self, now: float) -> None:
        self.boot_t = now
        self.boots += 1
        self.armed = False
        self.failsafe = False
        self.faults = codec.FAULT_BOOT
        self.setpoint = (0.0, 0.0)  # fin setpoint (f [Hz], bias [rad]) in force
        self.clipped = False
        self.cmd_state_ms = -1  # the state the command in force answers
        self.last_valid = now
        self.last_state_ms = -1
        self._answerable = False
        self.latency_max_s = 0.0
        old = getattr(self, "endpoint", None)
        if old is not None:  # the counters of earlier boots (the stats file sums them)
            for name, n in old.counters.as_dict().items():
                self.rx_earlier[name] = self.rx_earlier.get(name, 0) + n
        self.endpoint: LinkEndpoint = fish_endpoint(
            self.key, clock=self._signing_clock, initial_timestamp=self.persisted_timestamp
        )
        self._clock_base = self.persisted_timestamp
        self._clock_t0 = now

    def _signing_clock(self) -> int:
        return self._clock_base + int((self._now - self._clock_t0) * 100_000)

    _now = 0.0

    def reboot(self, now: float) -> None:
        """The firmware restarts (module docstring): new clock, sequence, link state; disarmed."""
        self._event(now, "reboot")
        self._boot(now)

    def time_boot_ms(self, now: float) -> int:
        """The firmware's clock at ``now`` [ms]."""
        return int(round((now - self.boot_t) * 1000.0))

    def persist(self) -> None:
        """Store the signing timestamp (what survives a reboot)."""
        self.persisted_timestamp = self.endpoint.signing_timestamp

    # --- control tick -----------------------------------------------------------------------
    def tick(self, now: float, integrate: bool) -> codec.FishState:
        """The control tick at ``now``: integrate the last interval if ``integrate``, sample."""
        self._now = now
        if integrate and self.first_arm is not None:
            if self.armed and not self.failsafe and self._answerable:
                self.stats.armed_ticks += 1
                if self.cmd_state_ms != self.last_state_ms:
                    self.stats.missed_ticks += 1
            t = now - self.first_arm
            if self.injector is not None:
                d, cur = self.injector.step(t - self.dt, float(self.plant.state.x[2]))
            else:
                d, cur = np.zeros(3), np.zeros(2)
            self.plant.step(self.setpoint, d, cur, self.dt)
        x = self.plant.state.x
        ms = self.time_boot_ms(now)
        self.last_state_ms = ms
        self._answerable = self.armed and not self.failsafe  # its answer is due next tick
        self.stats.states_sent += 1
        return codec.FishState(
            time_boot_ms=ms,
            x=float(x[0]),
            y=float(x[1]),
            psi=float(x[2]),
            u=float(x[3]),
            v=float(x[4]),
            r=float(x[5]),
            flags=self.flags,
        )

    def tail(self, now: float) -> codec.FishTail:
        """The tail as the servo measures it now (FISH_TAIL)."""
        st = self.plant.state
        return codec.FishTail(self.time_boot_ms(now), float(st.x[6]), st.freq, st.bias)

    @property
    def flags(self) -> int:
        """FISH_STATE_FLAG bits now."""
        return (
            (codec.FLAG_ARMED if self.armed else 0)
            | (codec.FLAG_FAILSAFE if self.failsafe else 0)
            | (codec.FLAG_CLIPPED if self.clipped else 0)
        )

    # --- failsafe ---------------------------------------------------------------------------
    @property
    def failsafe_deadline(self) -> float | None:
        """When the failsafe fires if no valid command comes (None: not armed)."""
        if not self.armed or self.failsafe:
            return None
        return self.last_valid + self.cmd_timeout

    def check_failsafe(self, now: float) -> bool:
        """Fire the failsafe if its deadline passed; True if it fired now."""
        deadline = self.failsafe_deadline
        if deadline is None or now < deadline:
            return False
        self.failsafe = True
        self.faults |= codec.FAULT_CMD_TIMEOUT
        f_before = self.plant.state.freq
        self.setpoint = (LIMITS.neutral_freq, LIMITS.neutral_bias)
        self._event(
            now,
            "failsafe",
            since_last_valid_s=now - self.last_valid,
            servo_freq_hz=f_before,
            servo_neutral_after_s=f_before / self.params.f_slew,
        )
        return True

    # --- messages ---------------------------------------------------------------------------
    def receive(self, data: bytes, now: float) -> list[bytes]:
        """Bytes from the bridge (received completely at ``now``); returns frames to send."""
        self._now = now
        before = self.endpoint.counters.rejected
        out: list[bytes] = []
        for msg in self.endpoint.feed(data):
            out.extend(self._on_message(msg, now))
        if self.endpoint.counters.rejected != before:
            self.faults |= codec.FAULT_LINK_RX
        return out

    def _on_message(self, msg: Any, now: float) -> list[bytes]:
        m = self.endpoint.m
        mid = msg.get_msgId()
        if mid == m.MAVLINK_MSG_ID_FISH_FIN_COMMAND:
            self._command(codec.command_from_fields(msg), now)
            return []
        if mid == m.MAVLINK_MSG_ID_COMMAND_LONG and msg.command == m.MAV_CMD_COMPONENT_ARM_DISARM:
            arm = msg.param1 >= 0.5
            if arm:
                self.armed, self.failsafe = True, False
                self.faults = 0
                self.last_valid = now
                if self.first_arm is None:
                    self.first_arm = now
            else:
                self.armed = False
                self.setpoint = (0.0, 0.0)
            self._event(now, "arm" if arm else "disarm")
            return [self.endpoint.ack(msg.command, m.MAV_RESULT_ACCEPTED), self.status_frame(now)]
        return []  # HEARTBEAT and anything else: the link is alive, nothing to do

    def _command(self, c: codec.FinCommand, now: float) -> None:
        age_ms = self.time_boot_ms(now) - c.state_time_boot_ms
        window_ms = min(c.valid_ms, self.cmd_timeout * 1000.0)
        if not (self.armed and not self.failsafe and 0 <= age_ms <= window_ms):
            self.stats.cmd_rejected += 1
            self.faults |= codec.FAULT_CMD_REJECTED
            return
        p = self.params
        f = min(max(c.frequency, p.f_min), p.f_max)
        b = min(max(c.bias, -p.bias_max), p.bias_max)
        a = min(max(c.amplitude, 0.0), p.delta_a)
        # beyond the limits by more than the encoding's half count (pi/4 is sent as 7854e-4)
        self.clipped = (
            abs(f - c.frequency) > 0.5 * codec.FREQ_SCALE
            or abs(b - c.bias) > 0.5 * codec.FIN_ANGLE_SCALE
            or abs(a - c.amplitude) > 0.5 * codec.FIN_ANGLE_SCALE
        )
        if self.clipped:
            self.stats.cmd_clipped += 1
            self.faults |= codec.FAULT_CMD_CLIPPED
        self.setpoint = (f, b)  # the exact plant's fin has the fixed amplitude delta_a
        self.cmd_state_ms = c.state_time_boot_ms
        self.last_valid = now
        self.stats.cmd_accepted += 1
        latency = now - (self.boot_t + c.state_time_boot_ms / 1000.0)
        self.stats.latency_s.append(latency)
        self.latency_max_s = max(self.latency_max_s, latency)

    # --- outgoing frames --------------------------------------------------------------------
    def state_frame(self, s: codec.FishState) -> bytes:
        """The FISH_STATE frame of ``s``."""
        return self.endpoint.state(s)

    def heartbeat_frame(self, now: float) -> bytes:
        """The fish's HEARTBEAT (armed flag; STANDBY, ACTIVE or CRITICAL in failsafe)."""
        self._now = now
        m = self.endpoint.m
        status = (
            m.MAV_STATE_CRITICAL
            if self.failsafe
            else (m.MAV_STATE_ACTIVE if self.armed else m.MAV_STATE_STANDBY)
        )
        return self.endpoint.heartbeat(fish=True, armed=self.armed, status=status)

    def status_frame(self, now: float) -> bytes:
        """A FISH_STATUS with the faults, counters and the latency maximum (then reset)."""
        self._now = now
        c = self.endpoint.counters
        frame = self.endpoint.status(
            time_boot_ms=self.time_boot_ms(now),
            faults=self.faults,
            rx_crc_errors=c.crc_errors,
            rx_sig_errors=c.bad_signature + c.unsigned + c.replayed,
            cmd_rejected=self.stats.cmd_rejected,
            missed_ticks=self.stats.missed_ticks,
            cmd_latency_max_us=int(self.latency_max_s * 1e6),
            flags=self.flags,
        )
        self.latency_max_s = 0.0
        return frame

    def failsafe_text(self, now: float) -> bytes:
        """The STATUSTEXT sent when the failsafe latches."""
        self._now = now
        return self.endpoint.statustext(f"failsafe: no valid command for {self.cmd_timeout:.2f} s")

    def _event(self, now: float, kind: str, **extra: Any) -> None:
        t_run = None if self.first_arm is None else now - self.first_arm
        self.stats.events.append(
            {"kind": kind, "t_mono": now, "t_run": t_run, "boot": self.boots, **extra}
        )


# --- the real-time loop on a pty -----------------------------------------------------------
class Emulator:
    """:class:`Firmware` in real time behind a pseudo-terminal (module docstring).

    Args:
        firmware: the firmware and its plant.
        baud: emulated line rate [bit/s] (8N1).
        faults: link faults to inject.
        seed: seed of the fault injection.
        link: path of a symlink to the pty's slave end (like socat's ``link=``), or None.
        stats_path: JSON file with counters, latencies and events (written at the end).
        state_log: CSV file of every state sent (boot, time_boot_ms, x, y, psi, u, v, r).
        fault_clock: fault times count from the first ``"arm"`` (a closed loop) or from the
            ``"start"`` (a bridge alone, which never arms).
    """

    def __init__(
        self,
        firmware: Firmware,
        *,
        baud: int = DEFAULT_BAUD,
        faults: tuple[LinkFault, ...] = (),
        seed: int = 0,
        link: Path | None = None,
        stats_path: Path | None = None,
        state_log: Path | None = None,
        fault_clock: str = "arm",
    ) -> None:
        if fault_clock not in ("arm", "start"):
            raise FishConfigError(f"fault clock {fault_clock!r} must be 'arm' or 'start'")
        self.fault_clock = fault_clock
        self._t_start = 0.0
        if not 1200 <= baud <= 10_000_000:
            raise FishConfigError(f"baud rate {baud} must be within 1200 .. 10000000 bit/s")
        self.fw = firmware
        self.baud = baud
        self.byte_time = BITS_PER_BYTE / baud
        self.faults = faults
        self.rng = random.Random(seed)
        self.link = link
        self.stats_path = stats_path
        self._state_log: TextIO | None = None
        self._state_log_path = state_log
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # no echo, no line editing: a UART's bytes as they are
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        if link is not None:
            if link.is_symlink() or link.exists():
                link.unlink()
            link.symlink_to(self.path)
        self._events: list[tuple[float, int, str, Any]] = []
        self._n = 0
        self._tx_free = 0.0
        self._rx_free = 0.0
        self._booting_until = 0.0
        self._applied: set[int] = set()
        self.garbage_sent: dict[str, int] = {}
        self.tx_bytes = 0
        self.rx_bytes = 0
        self._old_frames: list[bytes] = []

    # --- scheduling -------------------------------------------------------------------------
    def _at(self, t: float, kind: str, data: Any = None) -> None:
        self._n += 1
        heapq.heappush(self._events, (t, self._n, kind, data))

    def _fault_origin(self) -> float | None:
        return self._t_start if self.fault_clock == "start" else self.fw.first_arm

    def _fault_active(self, kind: str, now: float) -> LinkFault | None:
        t0 = self._fault_origin()
        if t0 is None:
            return None
        t = now - t0
        for f in self.faults:
            if f.kind == kind and f.at_s <= t < f.at_s + f.duration_s:
                return f
        return None

    # --- transmit ---------------------------------------------------------------------------
    def send(self, frame: bytes, now: float) -> bool:
        """Queue ``frame`` on the emulated line: it reaches the bridge when its last byte has.

        Returns False if the line is too far behind (transmit overrun: the frame is not sent).
        """
        start = max(now, self._tx_free)
        if start - now > TX_QUEUE_LIMIT_S:
            self.fw.stats.tx_overruns += 1
            self.fw.faults |= codec.FAULT_TX_OVERRUN
            return False
        self._tx_free = start + len(frame) * self.byte_time
        self._at(self._tx_free, "tx", frame)
        return True

    def _deliver(self, frame: bytes, now: float) -> None:
        if now < self._booting_until or self._fault_active("stall", now):
            return
        f = self._fault_active("drop", now)
        if f and self.rng.random() < f.value:
            return
        data = self._corrupt(frame, now)
        f = self._fault_active("duplicate", now)
        if f and self.rng.random() < f.value:
            data = data + data
        self._write(data)

    def _write(self, data: bytes) -> None:
        try:
            os.write(self.master, data)
            self.tx_bytes += len(data)
        except BlockingIOError:
            pass  # nobody reads the port: a UART's bytes are lost
        except OSError as exc:
            if exc.errno not in (errno.EIO, errno.EAGAIN):
                raise

    def _corrupt(self, data: bytes, now: float) -> bytes:
        f = self._fault_active("byte_errors", now)
        if not f or f.value <= 0.0:
            return data
        out = bytearray(data)
        for i in range(len(out)):
            if self.rng.random() < f.value:
                out[i] ^= 1 << self.rng.randrange(8)
        return bytes(out)

    # --- garbage frames (the 10^4-frame test) -------------------------------------------------
    def _garbage(self, now: float) -> tuple[str, bytes]:
        """One corrupted, random, unsigned, foreign-key or replayed frame and its kind."""
        kinds = ("random", "bitflip", "truncated", "unsigned", "foreign_key", "replayed")
        kind = self.rng.choice(kinds)
        ep = self.fw.endpoint
        genuine = ep.state(self.fw.tick(now, integrate=False))
        self.fw.stats.states_sent -= 1  # not a state of the run
        if kind == "random":
            n = self.rng.randrange(10, 60)
            data = bytes([0xFD]) + bytes(self.rng.randrange(256) for _ in range(n))
        elif kind == "bitflip":
            b = bytearray(genuine)
            for _ in range(self.rng.randrange(1, 4)):
                b[self.rng.randrange(len(b))] ^= 1 << self.rng.randrange(8)
            data = bytes(b) if bytes(b) != genuine else bytes(b[:-1])
        elif kind == "truncated":
            data = genuine[: self.rng.randrange(1, len(genuine) - 1)]
        elif kind == "unsigned":
            ep.mav.signing.sign_outgoing = False
            data = ep.pack(ep.m.MAVLink_fish_state_message(**codec.state_fields(self._fake())))
            ep.mav.signing.sign_outgoing = True
        elif kind == "foreign_key":
            other = fish_endpoint(bytes(32), clock=lambda: ep.signing_timestamp + 10)
            data = other.state(self._fake())
        else:
            data = self._old_frames[0] if self._old_frames else genuine
        return kind, data

    def _fake(self) -> codec.FishState:
        return codec.FishState(self.fw.last_state_ms, 1e3, -1e3, 3.0, 3.0, -3.0, 3.0)

    # --- receive ----------------------------------------------------------------------------
    def _read(self, now: float) -> None:
        try:
            data = os.read(self.master, 4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            if exc.errno == errno.EIO:  # no process has the port open
                return
            raise
        if not data:
            return
        self.rx_bytes += len(data)
        self._rx_free = max(self._rx_free, now) + len(data) * self.byte_time
        self._at(self._rx_free, "rx", data)

    def _received(self, data: bytes, now: float) -> None:
        if now < self._booting_until or self._fault_active("stall", now):
            return
        f = self._fault_active("drop", now)
        if f and self.rng.random() < f.value:
            return
        data = self._corrupt(data, now)
        f = self._fault_active("duplicate", now)
        if f and self.rng.random() < f.value:
            data = data + data
        for frame in self.fw.receive(data, now):
            self.send(frame, now)

    # --- the loop ---------------------------------------------------------------------------
    def run(
        self, stop: Callable[[], bool], on_tick: Callable[[float], None] | None = None
    ) -> None:
        """Run in real time until ``stop()`` (checked at least every 50 ms)."""
        fw = self.fw
        t0 = time.monotonic()
        self._t_start = t0
        fw.boot_t = t0
        fw.last_valid = t0
        fw._clock_t0 = t0
        k = 0
        self._at(t0, "tick", 0)
        self._at(t0 + PERSIST_PERIOD_S, "persist")
        if self._state_log_path is not None:
            self._state_log = open(self._state_log_path, "w", encoding="ascii")  # noqa: SIM115
            self._state_log.write("boot,time_boot_ms,x,y,psi,u,v,r,flags\n")
        try:
            while not stop():
                now = time.monotonic()
                deadline = fw.failsafe_deadline
                wake = self._events[0][0] if self._events else now + 0.05
                if deadline is not None:
                    wake = min(wake, deadline)
                timeout = min(max(wake - now, 0.0), 0.05)
                readable, _, _ = select.select([self.master], [], [], timeout)
                now = time.monotonic()
                if readable:
                    self._read(now)
                if fw.check_failsafe(now):
                    self.send(fw.status_frame(now), now)
                    self.send(fw.failsafe_text(now), now)
                while self._events and self._events[0][0] <= now:
                    t, _, kind, data = heapq.heappop(self._events)
                    if kind == "tick":
                        k = int(data)
                        self._tick(k, t)
                        self._at(t0 + (k + 1) * fw.dt, "tick", k + 1)
                        if on_tick is not None:
                            on_tick(t)
                    elif kind == "tx":
                        self._deliver(data, t)
                    elif kind == "rx":
                        self._received(data, t)
                    elif kind == "persist":
                        fw.persist()
                        self._at(t + PERSIST_PERIOD_S, "persist")
                    elif kind == "boot_done":
                        fw.reboot(t)
        finally:
            if self._state_log is not None:
                self._state_log.close()

    def _tick(self, k: int, t: float) -> None:
        fw = self.fw
        self._apply_faults(t)
        if t < self._booting_until:
            fw.tick(t, integrate=True)  # the fish swims on while its firmware boots
            fw.stats.states_sent -= 1
            return
        s = fw.tick(t, integrate=k > 0)
        frame = fw.state_frame(s)
        self.send(frame, t)
        if self._state_log is not None:
            self._state_log.write(
                f"{fw.boots},{s.time_boot_ms},{s.x!r},{s.y!r},{s.psi!r},{s.u!r},{s.v!r},"
                f"{s.r!r},{s.flags}\n"
            )
        if len(self._old_frames) < 4:
            self._old_frames.append(frame)
        ticks_hb = max(1, round(HEARTBEAT_PERIOD_S / fw.dt))
        ticks_st = max(1, round(STATUS_PERIOD_S / fw.dt))
        ticks_tail = max(1, round(TAIL_PERIOD_S / fw.dt))
        if k % ticks_hb == 0:
            self.send(fw.heartbeat_frame(t), t)
        elif k % ticks_st == ticks_st // 2:
            self.send(fw.status_frame(t), t)
        elif k % ticks_tail == ticks_tail // 2:
            self.send(fw.endpoint.tail(fw.tail(t)), t)
        g = self._fault_active("garbage", t)
        if g is not None and g.duration_s > 0:
            per_tick = g.value * fw.dt / g.duration_s
            n = int(per_tick) + (1 if self.rng.random() < per_tick - int(per_tick) else 0)
            for _ in range(n):
                kind, data = self._garbage(t)
                if self.send(data, t):  # counted when it goes on the line
                    self.garbage_sent[kind] = self.garbage_sent.get(kind, 0) + 1

    def _apply_faults(self, t: float) -> None:
        fw = self.fw
        t0 = self._fault_origin()
        if t0 is None:
            return
        for i, f in enumerate(self.faults):
            if f.kind == "reboot" and i not in self._applied and t - t0 >= f.at_s:
                self._applied.add(i)
                fw.armed = False
                fw.setpoint = (0.0, 0.0)
                fw._event(t, "reboot_start")
                self._booting_until = t + BOOT_TIME_S
                self._at(self._booting_until, "boot_done")
            elif f.kind == "stall" and i not in self._applied and t - t0 >= f.at_s:
                self._applied.add(i)
                fw._event(t, "stall_start", duration_s=f.duration_s)

    # --- results ----------------------------------------------------------------------------
    def results(self) -> dict[str, Any]:
        """Counters, latency figures and events (the stats file's content)."""
        st = self.fw.stats
        lat = np.asarray(st.latency_s) * 1e3

        def pct(q: float) -> float | None:
            return float(np.percentile(lat, q)) if lat.size else None

        return {
            "port": self.path,
            "baud": self.baud,
            "control_rate_hz": 1.0 / self.fw.dt,
            "boots": self.fw.boots,
            "states_sent": st.states_sent,
            "cmd_accepted": st.cmd_accepted,
            "cmd_rejected": st.cmd_rejected,
            "cmd_clipped": st.cmd_clipped,
            "armed_ticks": st.armed_ticks,
            "missed_ticks": st.missed_ticks,
            "tx_overruns": st.tx_overruns,
            "tx_bytes": self.tx_bytes,
            "rx_bytes": self.rx_bytes,
            "latency_ms": {
                "n": int(lat.size),
                "p50": pct(50),
                "p99": pct(99),
                "max": pct(100),
            },
            "link_rx": {
                k: n + self.fw.rx_earlier.get(k, 0)
                for k, n in self.fw.endpoint.counters.as_dict().items()
            },
            "garbage_sent": dict(self.garbage_sent),
            "events": st.events,
        }

    def write_results(self) -> None:
        """Write :meth:`results` to ``stats_path`` (atomically), if given."""
        if self.stats_path is None:
            return
        tmp = self.stats_path.with_name(self.stats_path.name + ".part")
        tmp.write_text(json.dumps(self.results(), indent=1))
        os.replace(tmp, self.stats_path)

    def close(self) -> None:
        """Close the pty and remove the symlink."""
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass
        if self.link is not None and self.link.is_symlink():
            self.link.unlink()


def build_firmware(
    node_sections: Mapping[str, Mapping[str, Any]] | None,
    params: FishParams,
    key: bytes,
    *,
    disturbances: bool = True,
    cmd_timeout: float = CMD_TIMEOUT_S,
) -> Firmware:
    """The firmware of a run's parameters (``fish_system.ros_params`` sections), or defaults.

    The plant starts at ``/fish/plant`` ``initial_pose`` / ``initial_twist``; the scenario's
    disturbances (``/fish/disturbance``) act on it unless ``disturbances`` is False.
    """
    sections = node_sections or {}
    plant_values = node_values(sections, "plant")
    plant_values.setdefault("initial_pose", [0.0, 0.0, 0.0])
    plant_values.setdefault("initial_twist", [0.0, 0.0, 0.0])
    rate = float(plant_values.get("control_rate", 100.0))
    plant = build_plant(plant_values, params)
    injector = None
    dist_values = node_values(sections, "disturbance")
    if disturbances and "disturbances" in dist_values:
        injector = build_injector(dist_values)
    return Firmware(params, plant, injector, key, rate=rate, cmd_timeout=cmd_timeout)
