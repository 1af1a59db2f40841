"""Safety rules of the graph as pure, ROS-free state machines (docs/safety.md states each rule).

- :class:`SafetyLimits`: every number of the rules in one place (state and command timeouts,
  the neutral command, the stamp-jump limit, the orchestrator's reaction time), read by the
  nodes, by the orchestrator and by any bridge to the real fish.
- :class:`StateValidator`: refuses non-finite and physically implausible states (speed, yaw
  rate, position, a position jump in one step beyond what the fish can swim) and counts each
  refusal by reason; bounds from :class:`fish_plant.params.FishParams`.
- :class:`StampTracker`: the time base of one stream: stamps that repeat, go backwards or jump
  ahead are refused and counted; any stamp convention (ROS-clock epoch, sim time, a bridge's
  monotonic clock) works because only differences are checked.
- :class:`StateWatchdog`: the controller's failsafe: no fresh valid state for
  ``state_timeout`` (a dead, frozen or garbage-emitting upstream) -> a latched fault, answered
  with the neutral command until :meth:`StateWatchdog.arm`.
- :class:`CommandWatchdog`: the plant side (the simulator and every bridge): no valid command
  for ``cmd_timeout``, or one older than that by its stamp -> neutral, latched until armed.

Times are seconds of a monotonic wall clock (``time.monotonic()``) passed in by the caller, so
every rule is tested without sleeping. None of this runs in lockstep (simulated time): there
the loop waits for its inputs by construction, and a wall-clock watchdog would only fire on a
slow machine.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

from fish_plant.params import FishParams

# --- the numbers -------------------------------------------------------------------------------


@dataclass(frozen=True)
class SafetyLimits:
    """Every number of the safety rules (docs/safety.md); one instance is the contract.

    Attributes:
        state_timeout: the controller's failsafe trips when no fresh valid state has arrived
            for this long [s] (issue 12: 0.1 s, ten periods at 100 Hz).
        cmd_timeout: the plant side goes neutral when no valid command has arrived for this
            long, or when the latest command is older than this by its stamp [s] (issue 12).
        stop_reaction: the orchestrator sends the neutral command within this time of a node's
            death or a signal [s] (issue 12: 50 ms).
        controller_silence: the orchestrator stops a real-time run whose controller sent no fin
            command for this long [s] (a stopped or hung process: the stop makes the plant
            neutral before its own ``cmd_timeout``, 0.4 + 0.05 <= 0.5 s; four state timeouts,
            so a scheduling gap of a loaded 2-core machine, measured up to 0.25 s at load 9,
            is not taken for a dead controller).
        max_stamp_jump: a state stamped more than this after the last one is a jump ahead and
            refused [s] (a bridge's clock reset; ten state timeouts: far beyond any gap a live
            stream has without the failsafe tripping first).
        neutral_freq: tail-beat frequency of the neutral command [Hz] (the tail stops).
        neutral_bias: bias of the neutral command [rad] (straight tail).
        speed_factor: the largest plausible speed through the water is this many body lengths
            a second (burst speed of fish, about 10 L/s: Videler 1993, "Fish Swimming", ch. 9;
            the robot's cruise is 0.28 L/s).
        yaw_rate_beats: the largest plausible yaw rate is this many full turns per tail beat
            at f_max [rad/s = beats * 2 pi f_max] (a C-start turns a fish by about 1 rad in one
            beat; one full turn a beat is six times that).
        max_position: the largest plausible |x|, |y| [m] (a test tank to a coastal site; a
            1e12 m sample is a sensor fault, not a position).
        position_noise: a pose may move this much more than the speed bound allows between
            two stamps [m] (measurement noise of a tracking camera; a tenth of a body length).
    """

    state_timeout: float = 0.1
    cmd_timeout: float = 0.5
    stop_reaction: float = 0.05
    controller_silence: float = 0.4
    max_stamp_jump: float = 1.0
    neutral_freq: float = 0.0
    neutral_bias: float = 0.0
    speed_factor: float = 10.0
    yaw_rate_beats: float = 1.0
    max_position: float = 1.0e4
    position_noise: float = 0.045

    def __post_init__(self) -> None:
        """Refuse non-positive or non-finite limits."""
        for name in (
            "state_timeout",
            "cmd_timeout",
            "stop_reaction",
            "controller_silence",
            "max_stamp_jump",
            "speed_factor",
            "yaw_rate_beats",
            "max_position",
            "position_noise",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"SafetyLimits.{name} = {value!r} must be finite and > 0")

    def max_speed(self, params: FishParams) -> float:
        """Largest plausible |u|, |v| [m/s]: ``speed_factor`` body lengths a second."""
        return self.speed_factor * params.length

    def max_yaw_rate(self, params: FishParams) -> float:
        """Largest plausible |r| [rad/s]: ``yaw_rate_beats`` full turns per beat at f_max."""
        return self.yaw_rate_beats * 2.0 * math.pi * params.f_max


#: The limits every node, the orchestrator and the bridges use.
LIMITS = SafetyLimits()

#: Refusal reasons, as counted in ``/diagnostics`` (the keys of the counters).
MALFORMED = "malformed"  # does not decode (short, unknown encoding, no quaternion) or stamp < 0
NON_FINITE = "non_finite"
IMPLAUSIBLE = "implausible"
POSITION_JUMP = "position_jump"
STAMP_REPEATED = "stamp_repeated"
STAMP_BACKWARDS = "stamp_backwards"
STAMP_JUMP = "stamp_jump"
#: Reasons that concern the stamp: such a sample names no step and is dropped, not answered.
STAMP_REASONS = (STAMP_REPEATED, STAMP_BACKWARDS, STAMP_JUMP)
REASONS = (
    MALFORMED,
    NON_FINITE,
    IMPLAUSIBLE,
    POSITION_JUMP,
    STAMP_REPEATED,
    STAMP_BACKWARDS,
    STAMP_JUMP,
)


# --- state validation --------------------------------------------------------------------------
class StampTracker:
    """The time base of one stream: each stamp must advance, by at most ``max_jump``.

    Only differences of stamps are checked, so epoch (ROS clock), simulated and monotonic
    stamps all work. A refused stamp leaves the last accepted one in place; :meth:`reset`
    forgets it (re-arming after a fault accepts a new time base).
    """

    def __init__(self, max_jump_ns: int) -> None:
        """Track stamps; a step ahead of more than ``max_jump_ns`` [ns] is a jump."""
        self.max_jump_ns = max_jump_ns
        self.last_ns: int | None = None

    def check(self, ns: int) -> str | None:
        """None if ``ns`` [ns] is acceptable (and then remembered), else the reason refused."""
        last = self.last_ns
        if last is not None:
            if ns == last:
                return STAMP_REPEATED
            if ns < last:
                return STAMP_BACKWARDS
            if ns - last > self.max_jump_ns:
                return STAMP_JUMP
        self.last_ns = ns
        return None

    def reset(self) -> None:
        """Forget the last stamp (the next one starts a new time base)."""
        self.last_ns = None


@dataclass
class StateValidator:
    """Refuses implausible pose and twist samples and counts each refusal by reason.

    Pose (x, y, psi) and twist (u, v, r) are checked apart, as they arrive on two topics:
    finite; |x|, |y| <= ``max_position``; |u|, |v| <= :meth:`SafetyLimits.max_speed`;
    |r| <= :meth:`SafetyLimits.max_yaw_rate`; the stamp of each stream must advance
    (:class:`StampTracker`); a pose may not move farther from the last accepted one than the
    speed bound over the stamp difference plus ``position_noise``.

    Attributes:
        params: the fish (bounds).
        limits: the numbers.
        counts: refusals so far by reason (keys of :data:`REASONS`).
        accepted: samples accepted so far.
    """

    params: FishParams
    limits: SafetyLimits = LIMITS
    counts: Counter[str] = field(default_factory=Counter)
    accepted: int = 0

    def __post_init__(self) -> None:
        """Derive the bounds and the two stamp trackers."""
        self.max_speed = self.limits.max_speed(self.params)
        self.max_yaw_rate = self.limits.max_yaw_rate(self.params)
        jump = int(self.limits.max_stamp_jump * 1e9)
        self._pose_stamps = StampTracker(jump)
        self._twist_stamps = StampTracker(jump)
        self._last_xy: tuple[int, float, float] | None = None

    @property
    def rejected(self) -> int:
        """Refusals so far, all reasons."""
        return sum(self.counts.values())

    def _refuse(self, reason: str) -> str:
        self.counts[reason] += 1
        return reason

    def check_pose(self, ns: int, x: float, y: float, psi: float) -> str | None:
        """None if the pose stamped ``ns`` is plausible (and then remembered), else why not."""
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(psi)):
            return self._refuse(NON_FINITE)
        bound = self.limits.max_position
        if abs(x) > bound or abs(y) > bound:
            return self._refuse(IMPLAUSIBLE)
        last = self._last_xy
        if last is not None and ns > last[0]:
            reach = self.max_speed * (ns - last[0]) * 1e-9 + self.limits.position_noise
            if math.hypot(x - last[1], y - last[2]) > reach:
                return self._refuse(POSITION_JUMP)
        stamp = self._pose_stamps.check(ns)
        if stamp is not None:
            return self._refuse(stamp)
        self._last_xy = (ns, x, y)
        self.accepted += 1
        return None

    def check_twist(self, ns: int, u: float, v: float, r: float) -> str | None:
        """None if the twist stamped ``ns`` is plausible (and then remembered), else why not."""
        if not (math.isfinite(u) and math.isfinite(v) and math.isfinite(r)):
            return self._refuse(NON_FINITE)
        if abs(u) > self.max_speed or abs(v) > self.max_speed or abs(r) > self.max_yaw_rate:
            return self._refuse(IMPLAUSIBLE)
        stamp = self._twist_stamps.check(ns)
        if stamp is not None:
            return self._refuse(stamp)
        self.accepted += 1
        return None

    def limit_text(self) -> str:
        """The bounds in one line (for messages and /diagnostics)."""
        return (
            f"|x|, |y| <= {self.limits.max_position:g} m, |u|, |v| <= {self.max_speed:.3g} m/s, "
            f"|r| <= {self.max_yaw_rate:.3g} rad/s, jump <= speed bound * dt + "
            f"{self.limits.position_noise:g} m, stamps advancing by <= "
            f"{self.limits.max_stamp_jump:g} s"
        )

    def reset_time_base(self) -> None:
        """Forget the last stamps and position (re-arming accepts a new time base)."""
        self._pose_stamps.reset()
        self._twist_stamps.reset()
        self._last_xy = None


# --- watchdogs ---------------------------------------------------------------------------------
class StateWatchdog:
    """The controller's latched failsafe on its state stream (docs/safety.md, rule C).

    Disarmed until :meth:`arm` (or the first fresh state after construction with
    ``arm_on_first``). Armed, every :meth:`fresh` call (a valid state with an advancing
    stamp) feeds it; :meth:`check` trips it when the last one is older than
    ``state_timeout``. A fault (also :meth:`trip` for an external stop) latches: the node
    answers with the neutral command until :meth:`arm` is called again.

    Attributes:
        fault: the reason of the latched fault, None while healthy.
        trips: how many faults so far.
    """

    def __init__(self, limits: SafetyLimits = LIMITS, *, arm_on_first: bool = True) -> None:
        """A disarmed watchdog; ``arm_on_first``: arm at the first fresh state."""
        self.limits = limits
        self.arm_on_first = arm_on_first
        self.armed = False
        self.fault: str | None = None
        self.fault_at: float | None = None
        self.trips = 0
        self.last_fresh: float | None = None

    @property
    def neutral(self) -> bool:
        """True while the node must send the neutral command (a latched fault)."""
        return self.fault is not None

    def fresh(self, now: float) -> None:
        """A valid state with an advancing stamp arrived at wall time ``now`` [s]."""
        self.last_fresh = now
        if not self.armed and self.fault is None and self.arm_on_first:
            self.armed = True

    def check(self, now: float) -> str | None:
        """Trip if armed and no fresh state for ``state_timeout``; returns a new fault only."""
        if not self.armed or self.fault is not None or self.last_fresh is None:
            return None
        age = now - self.last_fresh
        if age > self.limits.state_timeout:
            return self.trip(
                now,
                f"no fresh valid state for {age:.3f} s (state_timeout "
                f"{self.limits.state_timeout:g} s)",
            )
        return None

    def trip(self, now: float, reason: str) -> str | None:
        """Latch a fault (None if one is latched already)."""
        if self.fault is not None:
            return None
        self.fault = reason
        self.fault_at = now
        self.armed = False
        self.trips += 1
        return reason

    def arm(self, now: float) -> str:
        """Clear the latched fault and arm; the state must then be fresh within the timeout.

        Returns a one-line account for the arm service's reply.
        """
        before = self.fault
        self.fault = None
        self.fault_at = None
        self.armed = True
        self.last_fresh = now
        return f"armed (cleared: {before})" if before else "armed"


class CommandWatchdog:
    """The plant side's latched neutral (docs/safety.md, rule P): the simulator and bridges.

    :meth:`command` with every valid fin command (its stamp and the wall time); :meth:`output`
    gives what to apply now: the latest command while healthy, the neutral command once no
    valid command arrived for ``cmd_timeout`` or the latest is older than that by its stamp
    (``stamp_age`` given), and from then on (latched) until :meth:`arm`. Arms itself on the
    first valid command: before it the plant holds the neutral command anyway.

    Attributes:
        fault: the reason of the latched neutral, None while healthy.
    """

    def __init__(self, limits: SafetyLimits = LIMITS) -> None:
        """Disarmed, neutral until the first command."""
        self.limits = limits
        self.armed = False
        self.fault: str | None = None
        self.trips = 0
        self.last_command: tuple[float, float] = (limits.neutral_freq, limits.neutral_bias)
        self.last_at: float | None = None
        self.fault_at: float | None = None

    @property
    def neutral_command(self) -> tuple[float, float]:
        """(f [Hz], bias [rad]) of the neutral command."""
        return (self.limits.neutral_freq, self.limits.neutral_bias)

    def command(
        self, now: float, cmd: tuple[float, float], stamp_age: float | None = None
    ) -> None:
        """A valid command (f [Hz], bias [rad]) arrived at ``now``; ``stamp_age``: now - stamp."""
        if self.fault is not None:
            return
        if stamp_age is not None and stamp_age > self.limits.cmd_timeout:
            self.trip(
                f"a command {stamp_age:.3f} s old by its stamp (cmd_timeout "
                f"{self.limits.cmd_timeout:g} s)",
                now,
            )
            return
        self.last_command = cmd
        self.last_at = now
        self.armed = True

    def output(self, now: float, horizon: float = 0.0) -> tuple[float, float]:
        """The command to apply from ``now`` for ``horizon`` [s]: the latest, or neutral.

        A plant that applies one command per tick passes its tick period as ``horizon``: it
        goes neutral at the tick whose interval would end past ``cmd_timeout``, so the fin is
        neutral within ``cmd_timeout`` of the last command, never a tick later.
        """
        if self.fault is None and self.armed and self.last_at is not None:
            age = now - self.last_at
            if age + horizon > self.limits.cmd_timeout:
                self.trip(
                    f"no valid command for {age:.3f} s "
                    f"(cmd_timeout {self.limits.cmd_timeout:g} s)",
                    now,
                )
        if self.fault is not None or not self.armed:
            return self.neutral_command
        return self.last_command

    def trip(self, reason: str, now: float | None = None) -> str | None:
        """Latch the neutral command (None if latched already); ``now``: when [s]."""
        if self.fault is not None:
            return None
        self.fault = reason
        self.fault_at = now
        self.trips += 1
        self.armed = False
        return reason

    def arm(self) -> str:
        """Clear the latch; neutral until the next valid command. Returns the service reply."""
        before = self.fault
        self.fault = None
        self.armed = False
        self.last_at = None
        self.last_command = self.neutral_command
        return f"armed (cleared: {before})" if before else "armed"
