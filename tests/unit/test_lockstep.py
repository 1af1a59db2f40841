"""The lockstep bookkeeping (step grid, stamp join, yaw unwrap) and the graph table."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fish_msgs_py import graph
from fish_msgs_py import topics as tp
from fish_msgs_py.convert import stamp_from_seconds
from fish_msgs_py.lockstep import StampJoin, StepGrid, YawUnwrap

pytestmark = pytest.mark.unit


def test_grid_times_are_the_core_loops() -> None:
    grid = StepGrid(100.0)
    for k in (0, 1, 3, 7, 2999, 123456):
        assert grid.t(k) == k * (1.0 / 100.0)  # the float the core hands the blocks
        sec, nanosec = stamp_from_seconds(k * (1.0 / 100.0))
        assert grid.ns(k) == sec * 10**9 + nanosec
        assert grid.k(grid.ns(k)) == k


def test_grid_refuses_off_grid_stamps() -> None:
    grid = StepGrid(100.0)
    with pytest.raises(ValueError, match="not on the control grid"):
        grid.k(grid.ns(5) + 1)
    with pytest.raises(ValueError, match="must be > 0"):
        StepGrid(0.0)


def test_ordered_join_releases_each_step_once_in_order() -> None:
    j = StampJoin(("twist", "fin"), ordered=True)
    assert j.put(0, 0, "nu0") == []  # fin of step -1 missing
    assert j.put(1, 1, "f0") == []  # fin 0 feeds step 1, step 0 still incomplete
    assert j.put(0, 1, "nu1") == []
    assert j.put(1, 0, "init") == [(0, ["nu0", "init"]), (1, ["nu1", "f0"])]
    assert j.put(0, 1, "dup") == []  # already run
    assert j.dropped == 1
    assert j.missing(2) == ["twist", "fin"]
    j.put(1, 2, "f1")
    assert j.missing(2) == ["twist"]


def test_ordered_join_keeps_arrays_and_refused_inputs() -> None:
    j = StampJoin(("a", "b"), ordered=True)
    j.put(0, 0, np.zeros(3))
    out = j.put(1, 0, None)  # a refused input is released; the node holds its output
    assert out[0][0] == 0 and out[0][1][1] is None


def test_unordered_join_drops_older_incomplete_keys() -> None:
    j = StampJoin(("pose", "twist"), ordered=False)
    j.put(0, 100, "p100")
    j.put(0, 200, "p200")
    assert j.put(1, 200, "t200") == [(200, ["p200", "t200"])]
    assert j.pending == 0 and j.dropped == 1  # 100 never completed
    assert j.put(1, 100, "late") == []  # older than the last released


def test_join_bounds_its_memory() -> None:
    j = StampJoin(("a", "b"), ordered=False, max_pending=4)
    for k in range(10):
        j.put(0, k, k)
    assert j.pending == 4


def test_yaw_unwrap_follows_a_full_turn() -> None:
    unwrap = YawUnwrap()
    truth = np.linspace(0.0, 4 * math.pi, 400)
    wrapped = np.arctan2(np.sin(truth), np.cos(truth))
    out = np.array([unwrap(float(p)) for p in wrapped])
    np.testing.assert_allclose(out, truth, atol=1e-12)


def test_yaw_unwrap_passes_in_range_values_unchanged() -> None:
    unwrap = YawUnwrap()
    for psi in (0.3, 0.31, -0.2, 1.0):
        assert unwrap(psi) == psi


def test_graph_table_every_topic_one_writer_and_read() -> None:
    for spec in (*tp.ALL_TOPICS, tp.CLOCK):
        writers = [n for n in graph.NODES if spec in n.publishes]
        assert len(writers) == 1, spec.name
    for spec in tp.ALL_TOPICS:
        assert spec in graph.RECORDER.subscribes
    assert graph.readers(tp.TWIST, recorder=True, disturbance=True) == 4
    assert graph.readers(tp.POSE, recorder=False, disturbance=True) == 2
    assert graph.readers(tp.POSE, recorder=False, disturbance=False) == 1
    assert graph.readers(tp.FIN, recorder=True, disturbance=False) == 4
    assert graph.relative_name(tp.POSE) == "state/pose"
    assert graph.relative_name(tp.CLOCK) == "/clock"
