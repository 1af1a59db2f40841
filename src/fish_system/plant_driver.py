"""The simulated plant's stepping rules, without ROS: lockstep, flow control and real time.

The plant node (``fish_nodes.plant_node``) only moves bytes: it hands every decoded input to a
:class:`PlantDriver` and publishes the block's state whenever the driver says so.

- Lockstep: :meth:`PlantDriver.start` publishes state 0 (stamp t_0 = 0). The plant integrates
  [t_k, t_k+1] only when the fin command, the truth disturbance and the truth current stamped
  t_k are all in (joined on stamps, :class:`~fish_msgs_py.lockstep.StampJoin`), then publishes
  state k+1. After ``n_steps`` states it stops.
- Flow control (lockstep with a recorder): state k is published only while k is at most
  ``max_ahead`` steps ahead of what the recorder has on every topic
  (``fish_msgs_py.topics.RECORD_PROGRESS``); a state held back goes out when progress comes.
- Real time: :meth:`PlantDriver.tick` at the control rate integrates the last interval with the
  latest inputs (zero until the first arrive) and publishes state k stamped k / rate.

A refused (non-finite) input is replaced by the last valid value of that input.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fish_msgs_py.lockstep import StampJoin, StepGrid
from fish_msgs_py.topics import RECORD_MAX_AHEAD
from fish_plant.blocks import PlantBlock

#: Inputs of the plant, in join order.
FIN, DISTURBANCE, CURRENT = 0, 1, 2
INPUT_NAMES = ("fin", "disturbance", "current")


def may_step(k: int, recorded_k: int, gated: bool, max_ahead: int = RECORD_MAX_AHEAD) -> bool:
    """Whether the lockstep plant may publish state ``k`` (recorder flow control).

    The recorder has every topic up to step ``recorded_k`` (fish_msgs_py.topics.RECORD_PROGRESS);
    a gated plant runs at most ``max_ahead`` steps ahead of it, an ungated one always may.
    """
    return not gated or k - recorded_k <= max_ahead


class PlantDriver:
    """When the plant block steps and when its state is published (module docstring).

    Args:
        block: the exact plant with its state.
        grid: the control-step grid.
        n_steps: states of the run.
        lockstep: simulated time (else real time).
        gated: flow control by the recorder's progress (lockstep with a recorder).
        max_ahead: steps the plant may run ahead of the recorder.

    Every method that can make a state due returns whether the node must publish the block's
    current state now, stamped ``grid.ns(driver.k)``.
    """

    def __init__(
        self,
        block: PlantBlock,
        grid: StepGrid,
        n_steps: int,
        *,
        lockstep: bool,
        gated: bool = False,
        max_ahead: int = RECORD_MAX_AHEAD,
    ) -> None:
        self.block = block
        self.grid = grid
        self.n_steps = n_steps
        self.lockstep = lockstep
        self.gated = gated and lockstep
        self.max_ahead = max_ahead
        self.k = 0  # the step whose state was published last (or is next, before start)
        self.finished = False
        self.halted = False  # no further state (an orderly stop of the whole graph)
        self.held = False  # a state is due but waits for the recorder
        self.recorded_k = -1  # last step the recorder has on every topic
        self.missed_ticks = 0  # real time: ticks whose fin command was not the latest state's
        #: last valid inputs: what a refused value is replaced by (and real time's "latest")
        self.fin: tuple[float, float] = (0.0, 0.0)
        self.d = np.zeros(3)
        self.v_f = np.zeros(2)
        self.join = StampJoin(INPUT_NAMES, ordered=True)
        self._latest_fin_ns = -1
        self._last_state_ns = -1

    # --- lockstep ------------------------------------------------------------------------------
    def start(self) -> bool:
        """The graph is matched: publish state 0 (lockstep) or start ticking (real time)."""
        return self.lockstep and self._due()

    def put(self, index: int, ns: int, value: Any) -> bool:
        """Input ``index`` stamped ``ns`` (None: refused, the last valid value is kept).

        Lockstep: joined on the step of ``ns`` (ValueError if off the grid); every step that
        becomes complete is integrated. Real time: stored as the latest value.
        """
        if value is None:
            value = (self.fin, self.d, self.v_f)[index]
        if not self.lockstep:
            self._set(index, value)
            if index == FIN:
                self._latest_fin_ns = ns
            return False
        due = False
        for _, (fin, d, v_f) in self.join.put(index, self.grid.k(ns), value):
            self.fin, self.d, self.v_f = fin, d, v_f
            self.block.step(fin, d, v_f, self.grid.dt)  # integrate [t_k, t_k+1]
            self.k += 1
            if self.k >= self.n_steps:
                self.finished = True
                due = False
            else:
                due = self._due()
        return due

    def progress(self, recorded_k: int) -> bool:
        """The recorder has every topic up to step ``recorded_k``: release a held state."""
        self.recorded_k = max(self.recorded_k, recorded_k)
        if self.held and may_step(self.k, self.recorded_k, self.gated, self.max_ahead):
            self.held = False
            return not self.halted
        return False

    def _due(self) -> bool:
        if self.halted:
            return False
        if may_step(self.k, self.recorded_k, self.gated, self.max_ahead):
            self._last_state_ns = self.grid.ns(self.k)
            return True
        self.held = True
        return False

    def _set(self, index: int, value: Any) -> None:
        if index == FIN:
            self.fin = (float(value[0]), float(value[1]))
        elif index == DISTURBANCE:
            self.d = np.asarray(value, dtype=float)
        else:
            self.v_f = np.asarray(value, dtype=float)

    def missing(self) -> list[str]:
        """Inputs the current step still waits for."""
        return self.join.missing(self.k)

    # --- real time -----------------------------------------------------------------------------
    def tick(self) -> bool:
        """One wall-clock tick: whether the node must publish the state of step ``k`` now.

        From the second tick on, the last interval is first integrated with the latest inputs.
        :meth:`ticked` then moves to the next step.
        """
        if self.finished:
            return False
        if self.k > 0:
            if self._latest_fin_ns != self._last_state_ns:
                self.missed_ticks += 1
            self.block.step(self.fin, self.d, self.v_f, self.grid.dt)
        return not self.halted

    def ticked(self) -> None:
        """After the tick's state was published: next step (finished after ``n_steps``)."""
        self._last_state_ns = self.grid.ns(self.k)
        self.k += 1
        if self.k >= self.n_steps:
            self.finished = True
