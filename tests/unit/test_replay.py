"""Playback schedule and re-run comparison of fish-replay (issue 15), without ROS."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from fish_msgs_py.cdr import PlanarCodec, stamp_ns
from fish_msgs_py.errors import FishConfigError
from fish_msgs_py.topics import CURRENT_TRUE, FIN, POSE, REF_POSE, TAIL_STATE, TWIST
from fish_system.bag import BagRecorder
from fish_system.replay import (
    RERUN_PREFIX,
    BagMessage,
    RerunInputs,
    compare_outputs,
    playback_offsets,
    read_messages,
    rerun_spec,
    timing_errors,
)

pytestmark = pytest.mark.unit


def _bag(path: Path, n: int = 20, rate: float = 100.0) -> Path:
    with BagRecorder(path) as bag:
        for k in range(n):
            t = k / rate
            bag.write_pose(POSE, t, 0.1 * k, 0.0, 0.0)
            bag.write_twist(TWIST, t, 0.2, 0.0, 0.0)
            bag.write_vector3(FIN, t, 1.0 + k, 0.0, 0.3)
    return path


def test_read_messages_in_log_time_order_with_start_and_topics(tmp_path: Path) -> None:
    bag = _bag(tmp_path / "b")
    msgs = read_messages(bag)
    assert len(msgs) == 60
    assert [m.log_ns for m in msgs] == sorted(m.log_ns for m in msgs)
    assert all(stamp_ns(m.data) == m.log_ns for m in msgs)
    late = read_messages(bag, topics=[FIN.name], start_s=0.1)
    assert [m.log_ns for m in late] == [k * 10_000_000 for k in range(10, 20)]
    with pytest.raises(FishConfigError, match="/nope"):
        read_messages(bag, topics=["/nope"])
    with pytest.raises(FishConfigError, match="beyond"):
        read_messages(bag, start_s=5.0)
    with pytest.raises(FishConfigError, match="-1"):
        read_messages(bag, start_s=-1.0)


def test_playback_offsets_scale_with_the_rate() -> None:
    msgs = [BagMessage(POSE.name, POSE.msg_type, ns, b"") for ns in (10**9, 2 * 10**9, 4 * 10**9)]
    assert playback_offsets(msgs, 1.0).tolist() == [0.0, 1.0, 3.0]
    assert playback_offsets(msgs, 2.0).tolist() == [0.0, 0.5, 1.5]
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(FishConfigError, match="rate"):
            playback_offsets(msgs, bad)


def test_timing_errors_remove_the_offset_and_keep_the_jitter() -> None:
    due = np.arange(1000) * 0.01
    actual = due + 0.050  # a constant delay is not a timing error
    actual[500] += 0.003
    e = timing_errors(due, actual)
    assert e["p50_ms"] == pytest.approx(0.0, abs=1e-9)
    assert e["max_ms"] == pytest.approx(3.0)


def test_rerun_inputs_restamp_onto_the_grid_and_hold_a_missing_command() -> None:
    pose, fin = PlanarCodec(POSE), PlanarCodec(FIN)
    stamps = [0, 10_000_100, 20_000_000]  # step 1 is 100 ns off the 100 Hz grid
    msgs = [
        BagMessage(POSE.name, POSE.msg_type, ns, pose.pack(ns, 1.0, 2.0, 0.5)) for ns in stamps
    ]
    msgs += [BagMessage(FIN.name, FIN.msg_type, 0, fin.pack(0, 1.5, 0.1, 0.3))]  # only step 0
    inputs = RerunInputs(sorted(msgs, key=lambda m: m.log_ns), [POSE, FIN], 100.0)
    assert inputs.n_steps == 3 and inputs.state_ns == stamps
    k1 = dict((s.name, raw) for s, raw in inputs.steps[1])
    assert stamp_ns(k1[POSE.name]) == 10_000_000  # on the grid now
    assert pose.unpack(k1[POSE.name])[1:] == pytest.approx((1.0, 2.0, 0.5))
    assert fin.unpack(k1[FIN.name]) == (10_000_000, 1.5, 0.1, 0.3)  # step 0's command held
    assert inputs.held == 2 and inputs.restamped == 3
    with pytest.raises(FishConfigError, match="/fish/truth/current"):
        RerunInputs(msgs, [CURRENT_TRUE], 100.0)


def test_compare_outputs_finds_the_first_divergence() -> None:
    codec = PlanarCodec(FIN)
    state_ns = [k * 10_000_000 for k in range(10)]
    recorded = [codec.pack(ns, 1.0, 0.1, 0.3) for ns in state_ns]
    same = {k: recorded[k] for k in range(10)}
    d = compare_outputs(FIN, recorded, same, state_ns, 1e-9)
    assert (d.steps, d.rms, d.max, d.first_divergence_s, d.missing) == (10, 0.0, 0.0, None, 0)
    changed = dict(same)
    changed[6] = codec.pack(state_ns[6], 1.0 + 2e-9, 0.1, 0.3)
    changed[8] = codec.pack(state_ns[8], 1.5, 0.1, 0.3)
    del changed[9]
    d = compare_outputs(FIN, recorded, changed, state_ns, 1e-9)
    assert d.first_divergence_s == pytest.approx(0.06)
    assert d.max == pytest.approx(0.5) and d.per_value["x"][1] == pytest.approx(0.5)
    assert d.per_value["y"] == (0.0, 0.0)
    assert d.missing == 1 and d.steps == 9
    assert "first divergence t = 0.060 s" in d.line()


def test_compare_outputs_wraps_a_yaw_difference() -> None:
    codec = PlanarCodec(REF_POSE)
    state_ns = [0]
    d = compare_outputs(
        REF_POSE,
        [codec.pack(0, 0.0, 0.0, math.pi - 1e-3)],
        {0: codec.pack(0, 0.0, 0.0, -math.pi + 1e-3)},
        state_ns,
        1e-9,
    )
    assert d.max == pytest.approx(2e-3, rel=1e-6)


def test_rerun_topics_sit_beside_the_recorded_ones() -> None:
    assert rerun_spec(FIN).name == RERUN_PREFIX + FIN.name == "/rerun/fish/fin/command"
    assert rerun_spec(FIN).msg_type == FIN.msg_type


def test_rerun_inputs_feed_a_sparse_topic_at_its_own_steps_with_its_age() -> None:
    # a real-time recording: states 5 ms off the grid, the measured tail 4 ms older than the
    # state after it, every third state; the tail goes to that step only, as old as it was
    pose, tail = PlanarCodec(POSE), PlanarCodec(TAIL_STATE)
    stamps = [k * 10_000_000 + 5_000_000 for k in range(7)]
    msgs = [
        BagMessage(POSE.name, POSE.msg_type, ns, pose.pack(ns, 0.0, 0.0, 0.0)) for ns in stamps
    ]
    tails = [stamps[k] - 4_000_000 for k in (0, 3, 6)]
    msgs += [
        BagMessage(TAIL_STATE.name, TAIL_STATE.msg_type, ns, tail.pack(ns, 1.0 + i, 2.0, 0.1))
        for i, ns in enumerate(tails)
    ]
    msgs.append(  # after the last state: no step to feed it at
        BagMessage(
            TAIL_STATE.name,
            TAIL_STATE.msg_type,
            stamps[-1] + 1,
            tail.pack(stamps[-1] + 1, 9.0, 0.0, 0.0),
        )
    )
    inputs = RerunInputs(sorted(msgs, key=lambda m: m.log_ns), [POSE], 100.0, sparse=[TAIL_STATE])
    assert inputs.sparse_fed == {TAIL_STATE.name: 3}
    fed = {
        k: [tail.unpack(raw) for s, raw in inputs.steps[k] if s is TAIL_STATE]
        for k in range(inputs.n_steps)
    }
    assert fed == {
        0: [(0, 1.0, 2.0, 0.1)],  # 4 ms before step 0's grid time: clamped at 0
        1: [],
        2: [],
        3: [(26_000_000, 2.0, 2.0, 0.1)],  # 4 ms before step 3 (30 ms), not held to 4, 5
        4: [],
        5: [],
        6: [(56_000_000, 3.0, 2.0, 0.1)],
    }
