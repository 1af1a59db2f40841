"""The safety rules without ROS: state validation, time base, the two latched watchdogs."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fish_msgs_py.topics import TAIL_STATE_RATE
from fish_plant.params import load_fish_params
from fish_system import safety as sf
from fish_system.safety import TAIL_SILENCE_S, tail_silence

pytestmark = pytest.mark.unit

PARAMS = load_fish_params()
MS = 1_000_000  # ns


def _validator() -> sf.StateValidator:
    return sf.StateValidator(PARAMS)


def test_limits_are_derived_from_fish_params() -> None:
    assert sf.LIMITS.max_speed(PARAMS) == pytest.approx(10 * PARAMS.length)
    assert sf.LIMITS.max_yaw_rate(PARAMS) == pytest.approx(2 * math.pi * PARAMS.f_max)
    assert sf.LIMITS.state_timeout == 0.1 and sf.LIMITS.cmd_timeout == 0.5
    with pytest.raises(ValueError, match="state_timeout"):
        sf.SafetyLimits(state_timeout=0.0)


def test_validator_accepts_a_swimming_fish_and_counts_nothing() -> None:
    v = _validator()
    for k in range(1000):
        t = k * 10 * MS
        x = 0.1 * k * 0.01
        assert v.check_pose(t, x, 0.0, 0.1) is None
        assert v.check_twist(t, 0.1, 0.01, 0.5) is None
    assert v.rejected == 0 and v.accepted == 2000


@pytest.mark.parametrize(
    ("pose", "twist", "reason"),
    [
        ((math.nan, 0.0, 0.0), None, sf.NON_FINITE),
        ((0.0, math.inf, 0.0), None, sf.NON_FINITE),
        ((1e12, 0.0, 0.0), None, sf.IMPLAUSIBLE),
        (None, (math.nan, 0.0, 0.0), sf.NON_FINITE),
        (None, (1e12, 0.0, 0.0), sf.IMPLAUSIBLE),
        (None, (0.0, 0.0, 100.0), sf.IMPLAUSIBLE),
        ((1.0, 0.0, 0.0), None, sf.POSITION_JUMP),
    ],
)
def test_validator_refuses_and_counts(
    pose: tuple[float, float, float] | None,
    twist: tuple[float, float, float] | None,
    reason: str,
) -> None:
    v = _validator()
    assert v.check_pose(0, 0.0, 0.0, 0.0) is None
    assert v.check_twist(0, 0.0, 0.0, 0.0) is None
    got = v.check_pose(10 * MS, *pose) if pose else v.check_twist(10 * MS, *twist)  # type: ignore[misc]
    assert got == reason
    assert v.counts[reason] == 1 and v.rejected == 1


def test_time_base_any_convention_and_bad_stamps_refused() -> None:
    epoch = 1_765_800_000 * 1_000_000_000  # a ROS-clock stamp of 2025
    for base in (0, 5 * MS, epoch):
        tr = sf.StampTracker(int(sf.LIMITS.max_stamp_jump * 1e9))
        assert tr.check(base) is None
        assert tr.check(base + 10 * MS) is None
        assert tr.check(base + 10 * MS) == sf.STAMP_REPEATED
        assert tr.check(base + 5 * MS) == sf.STAMP_BACKWARDS
        assert tr.check(base + 10 * MS + 2_000 * MS) == sf.STAMP_JUMP
        assert tr.check(base + 20 * MS) is None  # the stream goes on from the last good stamp
        tr.reset()
        assert tr.check(base) is None  # re-armed: a new time base


def test_state_watchdog_trips_latches_and_rearms() -> None:
    w = sf.StateWatchdog()
    assert w.check(100.0) is None  # disarmed before the first state
    w.fresh(0.0)
    assert w.armed and not w.neutral
    assert w.check(0.1) is None  # exactly the timeout: still fine
    reason = w.check(0.1001)
    assert reason is not None and "state_timeout 0.1 s" in reason
    assert w.neutral and w.trips == 1
    w.fresh(0.2)  # fresh states do not clear a latched fault
    assert w.neutral and w.check(10.0) is None  # a latched fault is reported once
    assert "cleared" in w.arm(0.3)
    assert not w.neutral
    assert w.check(0.35) is None
    assert w.check(0.37) is None and w.check(0.39) is None  # every check period (20 ms)
    assert w.check(0.41) is not None and w.trips == 2


def test_state_watchdog_names_the_stale_input_not_the_state() -> None:
    """A stopped guidance: the state keeps flowing, the reference does not (issue 12 defect)."""
    ref, d_hat, twist = "/fish/reference/twist", "/fish/observer/disturbance", "/fish/state/twist"
    w = sf.StateWatchdog(inputs=(ref, d_hat, twist))
    t = 0.0
    for _ in range(10):  # a healthy stream at 100 Hz
        for name in (ref, d_hat, twist):
            w.input_fresh(t, name)
        w.fresh(t)
        t += 0.01
    last_ref = t - 0.01
    for _ in range(15):  # the guidance stops: state and estimate go on, no step completes
        w.input_fresh(t, d_hat)
        w.input_fresh(t, twist)
        reason = w.check(t)
        t += 0.01
        if reason is not None:
            break
    assert reason is not None and w.neutral
    assert ref in reason and twist not in reason and d_hat not in reason
    assert "no fresh valid state" not in reason
    assert f"{w.fault_at - last_ref:.3f} s" in reason  # the reference's own age
    # a frozen stamp: the twist arrives but is refused; the refusal is named
    w.arm(1.0)
    w.input_fresh(1.0, ref)
    w.input_fresh(1.0, d_hat)
    w.refused(twist, sf.STAMP_REPEATED)
    assert all(w.check(t) is None for t in (1.02, 1.04, 1.06, 1.08, 1.095))
    reason = w.check(1.11)
    assert reason is not None and twist in reason and sf.STAMP_REPEATED in reason
    # every input fresh, but the stamps never join
    w.arm(2.0)
    for name in (ref, d_hat, twist):
        w.input_fresh(2.1, name)
    assert all(w.check(t) is None for t in (2.02, 2.04, 2.06, 2.08, 2.095))
    reason = w.check(2.11)
    assert reason is not None and "do not join" in reason


def test_state_watchdog_defers_a_late_verdict_once() -> None:
    """The node's own scheduling gap is not the upstream's silence (issue 12, spurious latch).

    Replayed from the 2 of 20 real-time trials that latched rule C before the kill: the
    controller did not run for 111 ms; its timer came first when it woke, ahead of the states
    waiting in its queue, and found every input 0.111 s old.
    """
    twist = "/fish/state/twist"
    w = sf.StateWatchdog(inputs=(twist,))
    assert w.check_period == pytest.approx(0.02)
    t = 0.0
    for _ in range(10):  # healthy at 100 Hz, checked every 20 ms
        w.input_fresh(t, twist)
        w.fresh(t)
        if round(t * 100) % 2 == 0:
            assert w.check(t) is None
        t = round(t + 0.01, 6)
    last = t - 0.01
    # the node sleeps 111 ms; it wakes with the timer first: a stale verdict, deferred
    wake = last + 0.111
    assert w.check(wake) is None and w.deferrals == 1 and not w.neutral
    # then the executor takes the states that waited in its queue: healthy again
    w.input_fresh(wake + 0.0005, twist)
    w.fresh(wake + 0.0005)
    assert w.check(wake + 0.02) is None and not w.neutral
    assert w.worst_check_gap == pytest.approx(0.111 + 0.01, abs=1e-9)
    # a real silence found by an on-time check is not deferred
    t = wake + 0.02
    while (reason := w.check(t)) is None:
        t += 0.02
    assert t - (wake + 0.0005) <= 0.1 + 0.02 + 1e-9 and "deferred" not in reason
    # a silence found by a late check trips at the next check, which says so
    w.arm(5.0)
    assert w.check(5.15) is None and w.deferrals == 2  # late by 150 ms: deferred
    reason = w.check(5.17)
    assert reason is not None and "deferred once" in reason and "150 ms" in reason
    # a node late at every check still trips, one (late) check later at most
    w.arm(10.0)
    assert w.check(10.15) is None
    assert w.check(10.30) is not None  # late again: never deferred twice in a row


def test_stalled_node_names_the_upstream_node_that_stopped() -> None:
    """fish-run's attribution: who the silent controller waits for (issue 12 defect)."""
    from fish_msgs_py import graph
    from fish_msgs_py import topics as tp

    members = graph.members(recorder=False, disturbance=True)

    def seen(silent_since: dict[str, float], now: float) -> dict[str, float]:
        # every topic carried something until ``now``, except those silent since a time
        out = {t.name: now for n in members for t in n.publishes}
        for node in members:
            if node.name in silent_since:
                for t in node.publishes:
                    out[t.name] = silent_since[node.name]
        return out

    now = 10.0
    # guidance stopped at 9.5; the controller (starved) sent its last fin just after
    node, via = sf.stalled_node(
        graph.CONTROLLER, seen({"guidance": 9.5, "controller": 9.5005}, now), now, 0.2, members
    )
    assert node is graph.GUIDANCE and via is tp.REF_TWIST
    # the controller itself stopped: the guidance and observer go on (they use the latest fin)
    node, via = sf.stalled_node(
        graph.CONTROLLER, seen({"controller": 9.5}, now), now, 0.2, members
    )
    assert node is graph.CONTROLLER and via is None
    # the observer stopped
    node, via = sf.stalled_node(
        graph.CONTROLLER, seen({"observer": 9.5, "controller": 9.5004}, now), now, 0.2, members
    )
    assert node is graph.OBSERVER and via is tp.DIST_HAT
    # the plant stopped: everything downstream fell silent after it; the plant is named
    stopped = {"plant": 9.5, "disturbance": 9.5002, "observer": 9.5003, "guidance": 9.5003}
    node, via = sf.stalled_node(
        graph.CONTROLLER, seen({**stopped, "controller": 9.5006}, now), now, 0.2, members
    )
    assert node is graph.PLANT and via is tp.TWIST


def test_state_watchdog_external_trip() -> None:
    w = sf.StateWatchdog()
    w.fresh(0.0)
    assert w.trip(0.01, "stop from fish-run") == "stop from fish-run"
    assert w.trip(0.02, "again") is None
    assert w.neutral


def test_command_watchdog_timeout_stamp_age_latch_arm() -> None:
    c = sf.CommandWatchdog()
    assert c.output(0.0) == (0.0, 0.0)  # neutral before the first command
    c.command(0.0, (3.0, 0.4))
    assert c.output(0.5) == (3.0, 0.4)
    assert c.output(0.5001) == (0.0, 0.0)
    assert c.fault is not None and "cmd_timeout 0.5 s" in c.fault
    c.command(0.6, (3.0, 0.4))  # latched: a new command does not restart the fin
    assert c.output(0.6) == (0.0, 0.0)
    c.arm()
    assert c.output(0.7) == (0.0, 0.0)  # neutral until the next command
    c.command(0.7, (2.0, -0.1), stamp_age=0.01)
    assert c.output(0.71) == (2.0, -0.1)
    c.command(0.72, (2.0, -0.1), stamp_age=0.6)  # too old by its stamp
    assert c.output(0.72) == (0.0, 0.0) and c.trips == 2


def test_command_watchdog_is_not_fed_by_neutral_commands() -> None:
    """The flaky trial's cause (issue 12): a neutral command restarted the plant's timer.

    The controller stops at t = 0 (its last swimming command); fish-run's neutral command
    (its stop lost or late) or the controller's own failsafe arrive at 0.4 s. The plant must
    still latch within cmd_timeout of the last swimming command, not 0.5 s after the neutral
    one (0.9 s; with fish-run's detection under load 1.0 s, the 1.01 s trial).
    """
    dt = 0.01
    c = sf.CommandWatchdog()
    c.output(-1.0)
    t = -0.5
    while t < 0.0:  # swimming at 100 Hz
        c.command(t, (3.0, 0.4), stamp_age=0.0)
        assert c.output(t, horizon=dt) == (3.0, 0.4)
        t += dt
    c.command(0.0, (3.0, 0.4), stamp_age=0.0)  # the last one
    tripped_at = None
    t = 0.0
    while t < 1.5 and tripped_at is None:  # the plant's ticks
        if 0.4 <= t < 0.4 + dt / 2 or 0.1 <= t < 0.1 + dt / 2:  # neutral from upstream
            c.command(t, (0.0, 0.0), stamp_age=0.0)
            assert c.output(t, horizon=dt) == (0.0, 0.0)  # applied at once
        c.output(t, horizon=dt)
        if c.fault is not None:
            tripped_at = t
        t += dt
    assert tripped_at is not None and tripped_at <= sf.LIMITS.cmd_timeout, tripped_at
    assert c.fault is not None and "no valid command" in c.fault
    # a neutral command before the first swimming one does not arm: neutral, no fault
    d = sf.CommandWatchdog()
    d.command(0.0, (0.0, 0.0))
    assert d.output(5.0) == (0.0, 0.0) and d.fault is None and not d.armed


def test_command_watchdog_is_fed_by_a_live_stream_of_neutral_commands() -> None:
    """A controller that commands neutral on purpose (the identification programme's 2 s
    releases) answers every state: that stream is a live controller, the plant must not latch
    (it did: the real-time fish-identify test fitted c_t = 0 after a latch at t = 29 s)."""
    dt = 0.01
    c = sf.CommandWatchdog()
    t = 0.0
    for cmd, length in (((3.0, 0.4), 0.5), ((0.0, 0.0), 2.0), ((2.0, -0.3), 0.5)):
        end = t + length
        while t < end - 1e-9:
            c.command(t, cmd, stamp_age=0.0)
            assert c.output(t, horizon=dt) == cmd, (t, c.fault)
            t += dt
    assert c.fault is None and c.trips == 0
    # the same release with one gap beyond neutral_stream_gap: that neutral feeds nothing,
    # so a silence after it still latches within cmd_timeout of the last fed command
    d = sf.CommandWatchdog()
    d.command(0.0, (3.0, 0.4), stamp_age=0.0)
    d.command(0.3, (0.0, 0.0), stamp_age=0.0)  # a single neutral after 0.3 s of silence
    assert d.output(0.3, horizon=dt) == (0.0, 0.0) and d.fault is None
    d.output(0.5, horizon=dt)
    assert d.fault is not None and "no valid command" in d.fault


@pytest.mark.parametrize("phase", [0.0, 0.0003, 0.0051, 0.0099])
@pytest.mark.parametrize("late", [0.0, 0.0003, 0.004])
def test_command_watchdog_latches_in_time_with_late_ticks(phase: float, late: float) -> None:
    """Ticks every 10 ms; those near the timeout run ``late`` (executor jitter): in time.

    With a one-period horizon a tick due at 499.9 ms that ran 0.3 ms late latched at 500.2 ms
    (the plant test measured 500.3 ms under load); the half-period allowance covers it.
    """
    dt = 0.01
    c = sf.CommandWatchdog()
    c.command(0.0, (3.0, 0.4))
    n, fault_at = 0, None
    while fault_at is None:
        nominal = phase + n * dt
        now = nominal + (late if nominal >= sf.LIMITS.cmd_timeout - dt else 0.0)
        c.output(now, horizon=sf.tick_horizon(dt))
        if c.fault is not None:
            fault_at = now
        n += 1
    assert sf.LIMITS.cmd_timeout - 2 * dt <= fault_at <= sf.LIMITS.cmd_timeout, fault_at


_VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e12, -1e12, 0.0, 0.1]),
    st.floats(min_value=-1.0, max_value=1.0),
)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.integers(min_value=-5, max_value=300),  # stamp step in ms: repeats, reorders
            _VALUES,
            _VALUES,
            _VALUES,
        ),
        min_size=1,
        max_size=50,
    )
)
def test_fuzz_validator_passes_only_plausible_states(
    samples: list[tuple[int, float, float, float]],
) -> None:
    v = _validator()
    ns = 0
    for step, a, b, c in samples:
        ns += step * MS
        pose_ok = v.check_pose(ns, a, b, c) is None
        twist_ok = v.check_twist(ns, a, b, c) is None
        if pose_ok:
            assert all(math.isfinite(x) for x in (a, b, c))
            assert abs(a) <= sf.LIMITS.max_position and abs(b) <= sf.LIMITS.max_position
        if twist_ok:
            assert abs(a) <= v.max_speed and abs(b) <= v.max_speed and abs(c) <= v.max_yaw_rate
    assert v.accepted + v.rejected == 2 * len(samples)


def test_contract_of_the_safety_topics() -> None:
    from fish_msgs_py import graph
    from fish_msgs_py import topics as tp

    for spec in (tp.DIAGNOSTICS, tp.SAFETY_STOP, tp.ARM):
        assert spec not in tp.ALL_TOPICS  # not recorded: bag completeness unchanged
        assert tp.topic_by_name(spec.name) is spec
    assert tp.LATCHED_TOPICS == (tp.ARM,)
    assert graph.expected_writers(tp.FIN) == ("controller", "recorder")
    assert graph.expected_writers(tp.POSE) == ("plant",)


def test_restamp_keeps_every_byte_but_the_stamp() -> None:
    from fish_msgs_py import topics as tp
    from fish_msgs_py.cdr import PlanarCodec, stamp_ns
    from fish_system.bag import restamp_cdr

    codec = PlanarCodec(tp.TWIST)
    epoch = 1_765_800_000_123_456_789
    raw = codec.pack(epoch, 0.1, -0.2, 0.3)
    out = restamp_cdr(raw, 2_500_000_000)
    assert stamp_ns(out) == 2_500_000_000
    assert out[12:] == raw[12:] and out[:4] == raw[:4]
    assert codec.unpack(out)[1:] == (0.1, -0.2, 0.3)
    with pytest.raises(ValueError, match=">= 0"):
        restamp_cdr(raw, -1)


def test_tail_silence_warns_after_a_second_without_a_measured_tail() -> None:
    """The tail-phase observer in real time: no /fish/fin/state for more than TAIL_SILENCE_S
    (ten FISH_TAIL periods) after the arm or after the last one -> a message that names the
    topic, the time and the limit; before the arm, or with tails coming, nothing."""
    assert tail_silence(100.0, None, None) == ""  # not armed: no time base yet
    assert tail_silence(100.9, 100.0, None) == ""
    why = tail_silence(101.5, 100.0, None)
    assert why.startswith("no measured tail yet on /fish/fin/state for 1.5 s (limit 1 s)"), why
    assert tail_silence(101.5, 100.0, 101.0) == ""  # one came 0.5 s ago
    why = tail_silence(103.0, 100.0, 101.0)
    assert why.startswith("no measured tail on /fish/fin/state for 2.0 s"), why
    assert tail_silence(100.5, 100.0, 95.0) == ""  # a tail from before the arm: from the arm
    assert TAIL_SILENCE_S == pytest.approx(10.0 / TAIL_STATE_RATE)
