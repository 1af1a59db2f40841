"""The plant's stepping rules without ROS: lockstep join, flow control, real time, refusals."""

from __future__ import annotations

import numpy as np
import pytest

from fish_msgs_py import topics as tp
from fish_msgs_py.lockstep import StepGrid
from fish_plant.blocks import PlantBlock
from fish_plant.params import load_fish_params
from fish_system.plant_driver import CURRENT, DISTURBANCE, FIN, PlantDriver, may_step

pytestmark = pytest.mark.unit

GRID = StepGrid(100.0)
FIN_CMD = (3.0, 0.1)


def _driver(n_steps: int = 10, **kw: object) -> PlantDriver:
    block = PlantBlock(load_fish_params(), np.zeros(3), np.array([0.05, 0.0, 0.0]))
    return PlantDriver(block, GRID, n_steps, **kw)  # type: ignore[arg-type]


def _inputs(d: PlantDriver, k: int, fin: object = FIN_CMD) -> list[bool]:
    ns = GRID.ns(k)
    return [
        d.put(FIN, ns, fin),
        d.put(DISTURBANCE, ns, np.zeros(3)),
        d.put(CURRENT, ns, np.zeros(2)),
    ]


def test_lockstep_steps_only_when_all_inputs_of_the_step_are_in() -> None:
    d = _driver(lockstep=True)
    assert d.start() is True and d.k == 0
    x0 = d.block.state.x.copy()
    due = _inputs(d, 0)
    assert due == [False, False, True]  # the third input completes step 0
    assert d.k == 1
    assert not np.array_equal(d.block.state.x, x0)


def test_lockstep_inputs_in_any_order_and_duplicates_are_dropped() -> None:
    d = _driver(lockstep=True)
    d.start()
    ns = GRID.ns(0)
    assert not d.put(CURRENT, ns, np.zeros(2))
    assert not d.put(FIN, ns, FIN_CMD)
    assert d.put(DISTURBANCE, ns, np.zeros(3))
    assert d.k == 1
    assert not d.put(FIN, ns, FIN_CMD)  # step 0 again: stale
    assert d.join.dropped == 1 and d.k == 1


def test_lockstep_finishes_after_n_steps_without_publishing_more() -> None:
    d = _driver(n_steps=3, lockstep=True)
    d.start()
    for k in range(2):
        assert _inputs(d, k)[-1] is True
    assert _inputs(d, 2)[-1] is False
    assert d.finished and d.k == 3


def test_off_grid_stamp_is_refused_with_a_message() -> None:
    d = _driver(lockstep=True)
    d.start()
    with pytest.raises(ValueError, match="not on the control grid"):
        d.put(FIN, GRID.ns(0) + 3, FIN_CMD)


def test_refused_input_is_replaced_by_the_last_valid_one() -> None:
    a, b = _driver(lockstep=True), _driver(lockstep=True)
    for d in (a, b):
        d.start()
        _inputs(d, 0)
    _inputs(a, 1, fin=FIN_CMD)
    _inputs(b, 1, fin=None)  # refused (NaN): the fin of step 0 is held
    np.testing.assert_array_equal(a.block.state.x, b.block.state.x)
    assert b.fin == FIN_CMD


def test_flow_control_holds_a_state_until_the_recorder_catches_up() -> None:
    d = _driver(n_steps=100, lockstep=True, gated=True, max_ahead=2)
    assert d.start()  # k = 0, recorder at -1: 1 step ahead
    assert _inputs(d, 0)[-1] is True  # k = 1: 2 ahead
    assert _inputs(d, 1)[-1] is False  # k = 2: 3 ahead -> held
    assert d.held
    assert d.progress(-1) is False
    assert d.progress(0) is True and not d.held
    assert may_step(5, 3, gated=True, max_ahead=2)
    assert not may_step(6, 3, gated=True, max_ahead=2)
    assert may_step(600, 0, gated=False)


def test_halted_driver_publishes_nothing_more() -> None:
    d = _driver(lockstep=True)
    d.start()
    d.halted = True
    assert _inputs(d, 0)[-1] is False
    assert d.k == 1  # the step itself still ran


def test_realtime_ticks_use_the_latest_inputs_and_count_stale_commands() -> None:
    d = _driver(n_steps=3, lockstep=False)
    assert d.start() is False  # real time: the node's timer drives it
    assert d.tick() is True  # state 0, nothing integrated yet
    x0 = d.block.state.x.copy()
    d.ticked()
    assert d.put(FIN, GRID.ns(0), FIN_CMD) is False  # latest value, no step
    assert d.tick() is True
    d.ticked()
    assert not np.array_equal(d.block.state.x, x0)
    assert d.missed_ticks == 0
    assert d.tick() is True  # no command answered state 1: stale
    d.ticked()
    assert d.missed_ticks == 1
    assert d.finished and d.tick() is False


def test_flow_control_bounds_against_the_writer_history() -> None:
    """At most RECORD_MAX_AHEAD steps ahead of the recorder in lockstep with a recorder, never
    gated otherwise; the bound fits in the writers' history (nothing is overwritten)."""
    assert may_step(tp.RECORD_MAX_AHEAD - 1, -1, gated=True)
    assert not may_step(tp.RECORD_MAX_AHEAD, -1, gated=True)
    assert may_step(1000, 500, gated=True) and not may_step(1001, 500, gated=True)
    assert may_step(10**6, -1, gated=False)
    assert tp.RECORD_MAX_AHEAD + tp.RECORD_PROGRESS_EVERY < tp.DEFAULT_QOS.writer_depth
