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
  for ``cmd_timeout``, or one older than that by its stamp -> neutral, latched until armed;
  a neutral command is applied but does not feed the timer (:func:`tick_horizon`: how far a
  ticking plant looks ahead).
- :data:`SAFETY_PARAMS`, :func:`limits_of`: the tunable numbers as ROS parameters
  ``safety.*`` with ranges and their reasons (docs/parameters.md).
- :func:`stalled_node`: the orchestrator's attribution of a silent controller to the node it
  waits for (a stopped guidance is named, not the controller).

Times are seconds of a monotonic wall clock (``time.monotonic()``) passed in by the caller, so
every rule is tested without sleeping. None of this runs in lockstep (simulated time): there
the loop waits for its inputs by construction, and a wall-clock watchdog would only fire on a
slow machine.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from fish_msgs_py.graph import NodeSpec, reads
from fish_msgs_py.topics import TAIL_STATE, TAIL_STATE_RATE, TopicSpec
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
        neutral_stream_gap: a neutral command feeds the plant's command timer only when it
            continues a live command stream, the previous valid command having arrived at most
            this long before [s] (five periods at 100 Hz: a controller commanding f = 0, bias 0
            on purpose, e.g. the identification programme's releases, answers every state; a
            single neutral command after a silence, fish-run's with its stop or a failsafe's,
            is no sign of a live controller and does not restart the timer).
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
    neutral_stream_gap: float = 0.05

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
            "neutral_stream_gap",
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


#: The limits every node, the orchestrator and the bridges use (the defaults: a run's
#: parameters file may set the tunable ones, :data:`SAFETY_PARAMS`).
LIMITS = SafetyLimits()


@dataclass(frozen=True)
class SafetyParam:
    """One tunable field of :class:`SafetyLimits` as a ROS parameter ``safety.<field>``.

    Attributes:
        field: the SafetyLimits field.
        nodes: which nodes declare it: ``"*"`` every node (the ``/**`` section of the run's
            parameters file), else the node's name (its own section).
        lo: smallest accepted value (its reason in ``why``).
        hi: largest accepted value.
        unit: the unit.
        why: what the value means, and the reason of the range.
    """

    field: str
    nodes: str
    lo: float
    hi: float
    unit: str
    why: str

    @property
    def name(self) -> str:
        """The parameter's name (``safety.<field>``)."""
        return f"safety.{self.field}"

    @property
    def default(self) -> float:
        """The default: the field of :data:`LIMITS`."""
        return float(getattr(LIMITS, self.field))


#: The thresholds a user tunes on a real fish, as typed, ranged ROS parameters
#: (docs/parameters.md, docs/safety.md). The others (neutral command, the orchestrator's
#: reaction and silence times) are the contract or fish-run's options, not the fish's.
SAFETY_PARAMS: tuple[SafetyParam, ...] = (
    SafetyParam(
        "state_timeout",
        "controller",
        0.01,
        1.0,
        "s",
        "rule C: no fresh valid input for this long -> neutral, latched; at least 2 control "
        "periods (one late sample is no fault), at most the orchestrator's 1 s plant-silence "
        "rule (beyond it the controller would be the last to notice)",
    ),
    SafetyParam(
        "cmd_timeout",
        "plant",
        0.02,
        5.0,
        "s",
        "rule P: no valid fin command for this long, or one this old by its stamp -> neutral, "
        "latched; at least 2 control periods, at most 5 s (a fin beating blind for longer is "
        "no failsafe)",
    ),
    SafetyParam(
        "max_stamp_jump",
        "*",
        0.05,
        10.0,
        "s",
        "rule T: a stamp this far ahead of the last one is a jump and refused; at least 5 "
        "periods at 100 Hz, at most 10 s (a clock reset)",
    ),
    SafetyParam(
        "speed_factor",
        "*",
        1.0,
        30.0,
        "body lengths/s",
        "rule V: plausible |u|, |v| <= this x FishParams.length; 1 L/s is below cruise of most "
        "fish, 30 L/s three times the burst speed of rule V's default (Videler 1993)",
    ),
    SafetyParam(
        "yaw_rate_beats",
        "*",
        0.1,
        10.0,
        "turns/beat",
        "rule V: plausible |r| <= this x 2 pi f_max; 0.1 .. 10 full turns per tail beat",
    ),
    SafetyParam(
        "max_position",
        "*",
        1.0,
        1.0e6,
        "m",
        "rule V: plausible |x|, |y|; from a 1 m tank to 1000 km of sea",
    ),
    SafetyParam(
        "position_noise",
        "*",
        1.0e-4,
        10.0,
        "m",
        "rule V: a pose may move this much beyond the speed bound between two stamps "
        "(tracking noise); 0.1 mm .. 10 m (a GNSS fix at sea)",
    ),
)


def limits_of(values: Mapping[str, object], control_rate: float | None = None) -> SafetyLimits:
    """:data:`LIMITS` with the ``safety.*`` parameters found in ``values`` (a node's).

    ``control_rate`` [Hz] given (real time): the two timeouts must span 2 control periods.

    Raises:
        ValueError: a value is outside its range (names the parameter, value and limit).
    """
    changes: dict[str, float] = {}
    for p in SAFETY_PARAMS:
        if p.name not in values:
            continue
        raw = values[p.name]
        if not isinstance(raw, (int, float)) or isinstance(raw, bool):
            raise ValueError(f"parameter {p.name} = {raw!r} must be a number [{p.unit}]")
        v = float(raw)
        if not (math.isfinite(v) and p.lo <= v <= p.hi):
            raise ValueError(
                f"parameter {p.name} = {v!r} {p.unit} is outside its range: must be within "
                f"[{p.lo:g}, {p.hi:g}] {p.unit} ({p.why})"
            )
        if control_rate and p.field in ("state_timeout", "cmd_timeout"):
            least = 2.0 / control_rate
            if v < least:
                raise ValueError(
                    f"parameter {p.name} = {v!r} s is shorter than 2 control periods: must be "
                    f">= {least:g} s at control_rate {control_rate:g} Hz ({p.why})"
                )
        changes[p.field] = v
    return dataclasses.replace(LIMITS, **changes) if changes else LIMITS


def safety_parameters(node: str) -> dict[str, float]:
    """Defaults of the ``safety.*`` parameters of ``node`` (``"*"``: the ``/**`` ones)."""
    return {p.field: p.default for p in SAFETY_PARAMS if p.nodes == node}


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
#: the controller's watchdog checks its inputs this many times per ``state_timeout``
#: (20 ms at 0.1 s: the failsafe acts within a fifth of the timeout after it)
CHECKS_PER_TIMEOUT = 5
#: a check that comes more than this many check periods after the previous one is late: the
#: node did not run in between (1.5: a timer's jitter is a few ms of its 20 ms period; a
#: missed tick is 40 ms)
LATE_CHECK = 1.5


class StateWatchdog:
    """The controller's latched failsafe on its inputs (docs/safety.md, rule C).

    Disarmed until :meth:`arm` (or the first fresh step after construction with
    ``arm_on_first``). Armed, every :meth:`fresh` call (a step whose inputs were all valid)
    feeds it, and every :meth:`input_fresh` call (a valid message with an advancing stamp on
    one of the ``inputs`` the step joins) keeps that input's own age; :meth:`check` trips it
    when the last fresh step is older than ``state_timeout`` and names the input(s) that are
    that stale (a stopped upstream node is then named by its topic, not taken for a missing
    state). A fault (also :meth:`trip` for an external stop) latches: the node answers with
    the neutral command until :meth:`arm` is called again.

    Attributes:
        inputs: the topics a step joins (in the node's order).
        fault: the reason of the latched fault, None while healthy.
        trips: how many faults so far.
    """

    def __init__(
        self,
        limits: SafetyLimits = LIMITS,
        *,
        arm_on_first: bool = True,
        inputs: tuple[str, ...] = (),
    ) -> None:
        """A disarmed watchdog; ``arm_on_first``: arm at the first fresh step."""
        self.limits = limits
        self.arm_on_first = arm_on_first
        self.inputs = inputs
        self.armed = False
        self.fault: str | None = None
        self.fault_at: float | None = None
        self.trips = 0
        self.last_fresh: float | None = None
        #: wall time [s] of the previous :meth:`check` (the timer's own heartbeat)
        self.last_check: float | None = None
        #: the previous check found a stale verdict but deferred it (its own lateness)
        self.deferred = False
        #: how many verdicts were deferred so far, and the longest own gap seen [s]
        self.deferrals = 0
        self.deferred_gap = 0.0
        self.worst_check_gap = 0.0
        #: per input: wall time [s] of its last valid message (None: none since the arm)
        self.input_at: dict[str, float | None] = dict.fromkeys(inputs)
        #: per input: why its last refused message was refused (a REASONS key), if any
        self.input_refused: dict[str, str] = {}

    @property
    def neutral(self) -> bool:
        """True while the node must send the neutral command (a latched fault)."""
        return self.fault is not None

    def fresh(self, now: float) -> None:
        """A step with valid inputs was answered at wall time ``now`` [s]."""
        self.last_fresh = now
        if not self.armed and self.fault is None and self.arm_on_first:
            self.armed = True

    def input_fresh(self, now: float, name: str) -> None:
        """Input ``name`` delivered a valid message with an advancing stamp at ``now`` [s]."""
        self.input_at[name] = now
        self.input_refused.pop(name, None)

    def refused(self, name: str, reason: str) -> None:
        """Input ``name``'s latest message was refused for ``reason`` (named if it goes stale)."""
        self.input_refused[name] = reason

    def stale_inputs(self, now: float) -> list[tuple[str, float | None]]:
        """(input, age [s] or None if nothing since the arm) older than ``state_timeout``."""
        out = []
        for name, at in self.input_at.items():
            if at is None or now - at > self.limits.state_timeout:
                out.append((name, None if at is None else now - at))
        return out

    @property
    def check_period(self) -> float:
        """Period [s] at which the node calls :meth:`check`: ``state_timeout`` / 5."""
        return self.limits.state_timeout / CHECKS_PER_TIMEOUT

    def check(self, now: float) -> str | None:
        """Trip if armed and no fresh step for ``state_timeout``; returns a new fault only.

        Call it every :attr:`check_period`. The reason names the stale inputs (each with its
        age and, if its last message was refused, why), or says that every input is fresh but
        their stamps do not join.

        **A late check defers its verdict once.** When this check comes more than
        ``LATE_CHECK`` periods after the previous one, the node itself was not running (its
        process descheduled, or a long callback): the inputs' messages that arrived meanwhile
        wait in the executor's queue behind this timer, so "no fresh input" is the node's
        own lateness, not the upstream's. The stale verdict is then deferred to the next
        check, after the executor has taken those messages; never twice in a row, so a node
        that is late at every check still trips, one check period later at most.
        """
        gap = None if self.last_check is None else now - self.last_check
        self.last_check = now
        if gap is not None:
            self.worst_check_gap = max(self.worst_check_gap, gap)
        if not self.armed or self.fault is not None or self.last_fresh is None:
            return None
        age = now - self.last_fresh
        limit = f"state_timeout {self.limits.state_timeout:g} s"
        if age <= self.limits.state_timeout:
            self.deferred = False
            return None
        if gap is not None and gap > LATE_CHECK * self.check_period and not self.deferred:
            self.deferred = True
            self.deferred_gap = gap
            self.deferrals += 1
            return None
        own = ""
        if self.deferred:
            own = (
                f"; deferred once, this node's own check having come "
                f"{self.deferred_gap * 1e3:.0f} ms after the previous one"
            )
        self.deferred = False
        stale = self.stale_inputs(now)
        if not self.inputs:
            what = f"no fresh valid state for {age:.3f} s ({limit})"
        elif stale:
            parts = []
            for name, a in stale:
                since = "nothing since the arm" if a is None else f"{a:.3f} s"
                why = self.input_refused.get(name)
                parts.append(f"{name} ({since}" + (f"; last refused: {why})" if why else ")"))
            what = f"no fresh valid input on {', '.join(parts)} ({limit})"
        else:
            what = (
                f"no complete step for {age:.3f} s although every input is fresh: their "
                f"stamps do not join ({limit})"
            )
        return self.trip(now, what + own)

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
        """Clear the latched fault and arm; the inputs must then be fresh within the timeout.

        Returns a one-line account for the arm service's reply.
        """
        before = self.fault
        self.fault = None
        self.fault_at = None
        self.armed = True
        self.last_fresh = now
        self.last_check = now
        self.deferred = False
        self.input_at = dict.fromkeys(self.inputs, now)
        self.input_refused.clear()
        return f"armed (cleared: {before})" if before else "armed"


class CommandWatchdog:
    """The plant side's latched neutral (docs/safety.md, rule P): the simulator and bridges.

    :meth:`command` with every valid fin command (its stamp and the wall time); :meth:`output`
    gives what to apply now: the latest command while healthy, the neutral command once no
    valid swimming command arrived for ``cmd_timeout`` or the latest is older than that by its
    stamp (``stamp_age`` given), and from then on (latched) until :meth:`arm`. Arms itself on
    the first valid swimming command: before it the plant holds the neutral command anyway. A
    neutral command (f = 0, bias 0) is applied at once; it feeds the timer only as part of a
    live stream (the previous valid command at most ``neutral_stream_gap`` before): a single
    neutral command after a silence is what a failsafe upstream sends, not a sign of a live
    controller, while a controller that commands neutral on purpose (the identification
    programme's releases) answers every state.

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
        self.last_at: float | None = None  # the last command that fed the timer
        self.last_any_at: float | None = None  # the last valid command of any kind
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
        previous, self.last_any_at = self.last_any_at, now
        if cmd == self.neutral_command and (
            previous is None or now - previous > self.limits.neutral_stream_gap
        ):
            # applied, but no sign of a live controller: the single neutral command of a
            # failsafe upstream (the controller's, or fish-run's with its stop) after a silence
            # must not restart the timer, or the plant's own rule would latch up to cmd_timeout
            # later than the last swimming command (a stop that came late gave 0.4 + 0.5 s)
            self.last_command = cmd
            return
        if cmd == self.neutral_command and not self.armed:
            self.last_command = cmd  # neutral before the first swimming command: no arm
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

        A plant that applies one command per tick passes its tick period as ``horizon``
        (:func:`tick_horizon`: plus half a period for the timer's jitter): it goes neutral at
        the tick whose interval would end past ``cmd_timeout``, so the fin is neutral within
        ``cmd_timeout`` of the last command, never a tick later.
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
        self.last_any_at = None
        self.last_command = self.neutral_command
        return f"armed (cleared: {before})" if before else "armed"


# --- the orchestrator: who stalled --------------------------------------------------------------
def stalled_node(
    start: NodeSpec,
    last_seen: Mapping[str, float],
    now: float,
    silence: float,
    members: Sequence[NodeSpec],
    *,
    pose_controller: bool = False,
) -> tuple[NodeSpec, TopicSpec | None]:
    """The node a silent ``start`` (the controller) is waiting for, and the topic that says so.

    ``last_seen``: topic name -> wall time [s] its last message was seen (a topic never seen
    is silent since 0). A topic is silent when it has carried nothing for more than
    ``silence`` [s]. From ``start``, the walk goes upstream along a silent input to its
    writer if that writer fell silent no later than the node it came from (a node starved
    by its own silent input falls silent after it, never before), and stops at a node none
    of whose inputs leads further: that node stalled. Returns (that node, the silent topic
    through which it was reached; None if ``start`` itself stalled).

    Example: the guidance SIGSTOPped: the controller's /fish/reference/twist is silent, its
    writer (the guidance) fell silent first, and the guidance's own joined inputs (pose,
    twist) still flow: the guidance is named, not the controller.
    """

    def since(node: NodeSpec) -> float:  # when its outputs last carried something
        return max((last_seen.get(t.name, 0.0) for t in node.publishes), default=0.0)

    def silent(topic: TopicSpec) -> bool:
        return now - last_seen.get(topic.name, 0.0) > silence

    writer = {t.name: n for n in members for t in n.publishes}
    node, via = start, None
    visited = {start.name}
    while True:
        options = []
        for topic in (*node.subscribes, *node.pose_inputs):
            if not reads(node, topic, pose_controller=pose_controller) or not silent(topic):
                continue
            up = writer.get(topic.name)
            if up is None or up.name in visited or since(up) > since(node):
                continue
            options.append((since(up), up, topic))
        if not options:
            return node, via
        _, node, via = min(options, key=lambda o: o[0])
        visited.add(node.name)


def tick_horizon(dt: float) -> float:
    """The ``horizon`` [s] a plant ticking every ``dt`` [s] passes to CommandWatchdog.output.

    One period (the command applied now acts until the next tick) plus half a period: a
    wall-clock timer fires late by a fraction of a period (jitter of the executor), and a tick
    due just before ``cmd_timeout`` but run just after it would latch the neutral past the
    timeout (measured: 500.3 ms for a 500 ms timeout at load 6.7 with a one-period horizon).
    """
    return 1.5 * dt


# --- the tail-phase observer's measured tail (docs/design.md 5a) ------------------------------
#: s, real time: how long the tail-phase observer waits for a measured tail (/fish/fin/state)
#: after the arm, or after the last one, before /diagnostics warns that its servo model runs
#: open loop: ten FISH_TAIL periods at 10 Hz.
TAIL_SILENCE_S = 10.0 / TAIL_STATE_RATE


def tail_silence(now: float, armed_at: float | None, last_tail: float | None) -> str:
    """Why the servo model runs unmeasured ('' if it does not): times are monotonic [s]."""
    if armed_at is None:
        return ""
    since = now - (armed_at if last_tail is None else max(last_tail, armed_at))
    if since <= TAIL_SILENCE_S:
        return ""
    what = "no measured tail yet" if last_tail is None else "no measured tail"
    return (
        f"{what} on {TAIL_STATE.name} for {since:.1f} s (limit {TAIL_SILENCE_S:g} s): the "
        "tail-phase servo model runs open loop on the fin commands; does the fish send FISH_TAIL?"
    )
