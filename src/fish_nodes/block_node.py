"""The declarative node: inputs with their step offset, outputs, one block call.

A node of the control graph (disturbance injector, observer, guidance, controller) declares:

- :meth:`BlockNode.inlets`: its input topics (:class:`Inlet`: which values it passes on, the
  step offset, the value before the first step, whether real time uses the latest value);
- ``OUTPUTS``: its output topics, in the order they are sent;
- :meth:`BlockNode.step_block`: the block call, ``(t, inputs) -> one (a, b, c) per output``;
- :meth:`BlockNode.initial_outputs`: what it sends before its first valid step.

This base does the rest once for every node: decoding, the finite check of every input and
output, the stamp join (``fish_msgs_py.lockstep.StampJoin``; lockstep: step k runs once all of
k's inputs are in, strictly in order; real time: the joined inputs of one stamp, the others at
their latest value), the continuous yaw of a pose, the hold of the last valid output when an
input is refused or the block fails (logged, counted in ``bad_inputs``), and the send with the
step's stamp.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, cast

from fish_msgs_py.cdr import PlanarCodec
from fish_msgs_py.lockstep import StampJoin, YawUnwrap
from fish_msgs_py.topics import TopicSpec
from fish_nodes.base import FishNode, Output

#: Three planar values of one message (the columns of the contract's field layout).
Triple = tuple[float, float, float]


@dataclass(frozen=True)
class Inlet:
    """One input topic of a block node.

    Attributes:
        topic: the contract topic.
        width: how many of the message's planar values the block gets (the fin command's
            frequency and bias: 2).
        offset: the message stamped t_(k - offset) feeds step k (the fin command that acted over
            the last interval: 1).
        initial: the value of the steps before the first message (needed when ``offset`` > 0).
        latest_in_realtime: in real time, use the latest valid value instead of joining on the
            stamp (the fin command: it answers the state before).
        unwrap_yaw: the third value is a yaw decoded into [-pi, pi]: make it continuous.
    """

    topic: TopicSpec
    width: int = 3
    offset: int = 0
    initial: tuple[float, ...] | None = None
    latest_in_realtime: bool = False
    unwrap_yaw: bool = False


class BlockNode(FishNode):
    """A node that answers every complete step of its inputs with one block call."""

    #: Output topics, in the order they are sent (a downstream node waiting on the first one
    #: finds the others already there).
    OUTPUTS: ClassVar[tuple[TopicSpec, ...]]

    def inlets(self) -> tuple[Inlet, ...]:
        """The node's inputs (may depend on its parameters)."""
        raise NotImplementedError

    def initial_outputs(self) -> tuple[Triple, ...]:
        """What the node sends for a step before its first valid one (default: zeros)."""
        return tuple((0.0, 0.0, 0.0) for _ in self.OUTPUTS)

    def step_block(self, t: float, inputs: Sequence[tuple[float, ...]]) -> tuple[Triple, ...]:
        """One control step of the block at t [s]; ``inputs`` in :meth:`inlets` order."""
        raise NotImplementedError

    def wire(self) -> None:
        """Create the outputs and the subscriptions; call at the end of ``__init__``."""
        self.held: tuple[Triple, ...] = self.initial_outputs()
        self._outputs: list[Output] = [self.add_output(spec) for spec in self.OUTPUTS]
        inlets = self.inlets()
        self._inlets = inlets
        joined = [
            i for i, inlet in enumerate(inlets) if self.lockstep or not inlet.latest_in_realtime
        ]
        self._slot = {i: n for n, i in enumerate(joined)}
        self._join = StampJoin(tuple(inlets[i].topic.name for i in joined), ordered=self.lockstep)
        self._latest: dict[int, tuple[float, ...] | None] = {}
        for i, inlet in enumerate(inlets):
            if inlet.offset and inlet.initial is None:
                raise ValueError(f"inlet {inlet.topic.name}: offset {inlet.offset} needs initial")
            if i in self._slot:
                for k in range(inlet.offset):  # steps before the first message (lockstep)
                    self._join.put(self._slot[i], k, inlet.initial)
            else:
                self._latest[i] = inlet.initial
        self._unwrap = {i: YawUnwrap() for i, inlet in enumerate(inlets) if inlet.unwrap_yaw}
        for i, inlet in enumerate(inlets):
            self.add_input(inlet.topic, self._callback(i, PlanarCodec(inlet.topic)))

    def _callback(self, i: int, codec: PlanarCodec) -> Any:
        inlet = self._inlets[i]

        def on_message(raw: bytes) -> None:
            ns, v = self.unpack(codec, raw)
            if ns < 0:
                return
            value: tuple[float, ...] | None = None if v is None else v[: inlet.width]
            if i in self._latest:  # real time, latest value
                if value is not None:
                    self._latest[i] = value
                return
            try:
                key = self.key_of(ns)
            except ValueError as exc:
                self.report(f"{codec.spec.name}: {exc}")
                return
            if self.lockstep:
                key += inlet.offset
            if value is not None and i in self._unwrap:
                value = (value[0], value[1], self._unwrap[i](value[2]))
            for key_, values in self._join.put(self._slot[i], key, value):
                self._run(key_, values)

        return on_message

    def _run(self, key: int, joined: list[Any]) -> None:
        inputs: list[tuple[float, ...] | None] = [
            joined[self._slot[i]] if i in self._slot else self._latest[i]
            for i in range(len(self._inlets))
        ]
        t = self.time_of(key)
        if all(v is not None for v in inputs):
            try:
                # every input checked not None just above
                out = self.step_block(t, cast("list[tuple[float, ...]]", inputs))
            except ValueError as exc:
                self.report(
                    f"{self.SPEC.name} step failed at t = {t:.3f} s: {exc}; "
                    f"{self.HOLD_ACTION} {self.held}"
                )
            else:
                if all(math.isfinite(x) for part in out for x in part):
                    self.held = out
                else:
                    self.report(
                        f"{self.SPEC.name} step gave {out} at t = {t:.3f} s; "
                        f"{self.HOLD_ACTION} {self.held}"
                    )
        ns = self.stamp_of(key)
        for output, (a, b, c) in zip(self._outputs, self.held, strict=True):
            output.send(ns, a, b, c)
