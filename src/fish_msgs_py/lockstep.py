"""The lockstep protocol's bookkeeping: the control-step grid and the join on header stamps.

No ROS imports; the nodes wrap these. DDS orders the samples of one writer, not those of
different writers, so a node that needs inputs from several writers buffers them by step and
runs step k once all of k's inputs are in (docs/node_graph.md, "Lockstep protocol").
"""

from __future__ import annotations

import math
from collections.abc import Hashable
from typing import Any

from fish_msgs_py.convert import ns_from_seconds


class StepGrid:
    """Control step k <-> time t_k = k * dt [s] <-> stamp round(t_k * 1e9) [ns].

    ``t_k`` is computed exactly as the core loop computes it (``k * dt`` with ``dt = 1 / rate``)
    so every block sees the same float time in the graph and in ``--engine core``.
    """

    def __init__(self, rate: float) -> None:
        if not rate > 0.0:
            raise ValueError(f"control rate {rate!r} Hz must be > 0")
        self.rate = float(rate)
        self.dt = 1.0 / self.rate

    def t(self, k: int) -> float:
        """t_k [s]."""
        return k * self.dt

    def ns(self, k: int) -> int:
        """Stamp of step k [ns]."""
        return ns_from_seconds(k * self.dt)

    def k(self, ns: int) -> int:
        """The step whose stamp is ``ns``.

        Raises:
            ValueError: ``ns`` is not the stamp of a step (off the grid by >= 1 ns).
        """
        k = round(ns * 1e-9 * self.rate)
        if k < 0 or self.ns(k) != ns:
            raise ValueError(
                f"stamp {ns} ns is not on the control grid of {self.rate:g} Hz "
                f"(nearest step {k} is stamped {self.ns(max(k, 0))} ns)"
            )
        return k


_MISSING: Any = object()


def _incomplete(slot: list[Any]) -> bool:
    """True if an input of ``slot`` is still missing (by identity: values may be arrays)."""
    for v in slot:
        if v is _MISSING:
            return True
    return False


class StampJoin:
    """Collects one value per input name for each key; releases keys whose inputs are all in.

    Args:
        names: input names; :meth:`put` takes the index into this tuple.
        ordered: lockstep: release keys strictly in order from ``first_key`` on (an integer step
            index), each exactly once. Otherwise (real time): release a key as soon as it is
            complete if it is newer than the last one released; older incomplete keys are
            dropped.
        first_key: the first key released in ordered mode.
        max_pending: keys kept at most (the oldest are dropped beyond it).

    A value may be ``None`` (the node's marker for an input it refused, e.g. a NaN); such a key
    is still released, and the node decides what to do.
    """

    def __init__(
        self, names: tuple[str, ...], *, ordered: bool, first_key: int = 0, max_pending: int = 64
    ) -> None:
        self.names = names
        self.ordered = ordered
        self.next_key = first_key
        self.last_key: Hashable | None = None
        self.max_pending = max_pending
        self.dropped = 0
        self._pending: dict[Any, list[Any]] = {}
        self._n = len(names)

    def put(self, index: int, key: Any, value: Any) -> list[tuple[Any, list[Any]]]:
        """Store input ``index`` of ``key``; return the keys now complete, oldest first."""
        if self.ordered:
            if key < self.next_key:
                self.dropped += 1  # a duplicate or a stale sample: already run
                return []
        elif self.last_key is not None and key <= self.last_key:
            self.dropped += 1
            return []
        slot = self._pending.get(key)
        if slot is None:
            if len(self._pending) >= self.max_pending:
                del self._pending[min(self._pending)]
                self.dropped += 1
            slot = self._pending[key] = [_MISSING] * self._n
        slot[index] = value
        if self.ordered:
            out: list[tuple[Any, list[Any]]] = []
            while True:
                slot = self._pending.get(self.next_key)
                if slot is None or _incomplete(slot):
                    return out
                out.append((self.next_key, self._pending.pop(self.next_key)))
                self.next_key += 1
        if _incomplete(slot):
            return []
        del self._pending[key]
        for old in [k for k in self._pending if k < key]:
            del self._pending[old]
            self.dropped += 1
        self.last_key = key
        return [(key, slot)]

    def missing(self, key: Any) -> list[str]:
        """Names of the inputs ``key`` still waits for (all of them if nothing came)."""
        slot = self._pending.get(key)
        if slot is None:
            return list(self.names)
        return [name for name, v in zip(self.names, slot) if v is _MISSING]

    @property
    def pending(self) -> int:
        """Keys waiting for inputs."""
        return len(self._pending)


class YawUnwrap:
    """Continuous yaw from wrapped samples (a quaternion only knows psi modulo 2 pi).

    The core loop hands the blocks the plant's continuous psi; a pose message carries it as a
    quaternion, decoded into [-pi, pi]. This adds the multiple of 2 pi that keeps successive
    samples less than pi apart. While the fish stays within (-pi, pi] the offset is 0 and the
    decoded yaw passes unchanged.
    """

    def __init__(self) -> None:
        self._last: float | None = None
        self._offset = 0.0

    def __call__(self, psi: float) -> float:
        """The continuous yaw [rad] for the wrapped sample psi [rad]."""
        if self._last is not None:
            jump = psi + self._offset - self._last
            while jump > math.pi:
                self._offset -= 2.0 * math.pi
                jump -= 2.0 * math.pi
            while jump < -math.pi:
                self._offset += 2.0 * math.pi
                jump += 2.0 * math.pi
        out = psi + self._offset if self._offset != 0.0 else psi
        self._last = out
        return out
