"""The nodes of ``fish-replay``: bag playback onto DDS, and the driver of a re-run.

- :class:`PlaybackNode` publishes recorded CDR bytes on their topics as they are (raw
  publishers, the contract's QoS) and ``/clock``; ``launch_scripts/replay.py`` times them.
- :class:`RerunDriverNode` takes the plant's place for fresh observer, guidance and
  controller nodes (the current code, in lockstep): it publishes the recorded inputs of
  step k (:class:`fish_system.replay.RerunInputs`), collects every output of the re-run nodes
  stamped t_k, then publishes step k + 1. Before step 0 it waits until every node has
  subscribed, as the plant does; it also subscribes each output as often as the graph's
  readers missing from the re-run would (:func:`fish_msgs_py.graph.readers`), so the
  nodes' start gates open as in a full graph.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from rclpy.clock import Clock as RclClock
from rclpy.clock import ClockType
from rclpy.node import Node

from fish_msgs_py import graph
from fish_msgs_py.cdr import ClockCodec, stamp_ns
from fish_msgs_py.lockstep import StepGrid
from fish_msgs_py.topics import CLOCK, DEFAULT_QOS, TopicSpec
from fish_nodes.msgs import MSG_TYPES, qos_profile
from fish_system.replay import RerunInputs, known_topic


class PlaybackNode(Node):
    """Raw publishers of recorded topics plus ``/clock`` (see module docstring).

    Args:
        topics: topic name -> message type of every topic to publish; types without an rclpy
            class here are left out (listed in :attr:`skipped`).
        clock: also publish ``/clock`` (:meth:`publish_clock`).
    """

    def __init__(self, topics: dict[str, str], clock: bool = True, **kwargs: Any) -> None:
        super().__init__("replay", **kwargs)
        self._pubs: dict[str, Any] = {}
        self.skipped: list[str] = []
        for name, msg_type in topics.items():
            cls = MSG_TYPES.get(msg_type)
            if cls is None:
                self.skipped.append(f"{name} ({msg_type})")
                continue
            spec = known_topic(name)
            qos = spec.qos if spec is not None else DEFAULT_QOS
            self._pubs[name] = self.create_publisher(cls, name, qos_profile(qos, qos.writer_depth))
        self._clock_pub = (
            self.create_publisher(MSG_TYPES[CLOCK.msg_type], CLOCK.name, qos_profile(CLOCK.qos))
            if clock
            else None
        )
        self._clock_codec = ClockCodec()

    @property
    def topics(self) -> list[str]:
        """The topics published."""
        return list(self._pubs)

    def publish(self, topic: str, data: bytes) -> bool:
        """Publish CDR bytes on ``topic``; False if the topic is not published."""
        pub = self._pubs.get(topic)
        if pub is None:
            return False
        pub.publish(data)
        return True

    def publish_clock(self, ns: int) -> None:
        """Publish ``/clock`` = ``ns`` [ns] (if enabled)."""
        if self._clock_pub is not None:
            self._clock_pub.publish(self._clock_codec.pack(ns))

    def subscriber_counts(self) -> dict[str, int]:
        """Matched subscriptions per published topic."""
        return {name: pub.get_subscription_count() for name, pub in self._pubs.items()}

    def clock_subscriber_count(self) -> int | None:
        """Matched subscriptions of ``/clock`` (None when the clock is not published)."""
        return None if self._clock_pub is None else self._clock_pub.get_subscription_count()


class RerunDriverNode(Node):
    """Feeds recorded inputs step by step to re-run nodes, collects their outputs.

    Args:
        inputs: the recorded inputs per step.
        fed: the topics it publishes (the re-run nodes' inputs no re-run node writes).
        outputs: the re-run nodes' outputs it waits for at every step.
        members: the re-run nodes.
        pose_controller: the control law reads the pose (a baseline).
        readers: per fed topic name, the re-run readers to wait for where the graph's table
            does not list them (the measured tail, which only a tail-phase observer reads).
    """

    def __init__(
        self,
        inputs: RerunInputs,
        fed: Sequence[TopicSpec],
        outputs: Sequence[TopicSpec],
        members: Iterable[graph.NodeSpec],
        *,
        pose_controller: bool = False,
        readers: Mapping[str, int] | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__("rerun_driver", **kwargs)
        readers = dict(readers or {})
        self.inputs = inputs
        self.grid: StepGrid = inputs.grid
        self.members = tuple(members)
        self.outputs = tuple(outputs)
        self.k = 0
        self.started = False
        self.done = inputs.n_steps == 0
        self.received: dict[str, dict[int, bytes]] = {spec.name: {} for spec in outputs}
        self.off_grid = 0
        self._pubs: dict[str, Any] = {}
        self._expected: dict[str, int] = {}
        for spec in fed:
            self._pubs[spec.name] = self.create_publisher(
                MSG_TYPES[spec.msg_type], spec.name, qos_profile(spec.qos, spec.qos.writer_depth)
            )
            self._expected[spec.name] = readers.get(spec.name) or sum(
                graph.reads(m, spec, pose_controller=pose_controller) for m in self.members
            )
        self._subs = []
        for spec in outputs:
            wanted = graph.readers(
                spec, recorder=False, disturbance=True, pose_controller=pose_controller
            )
            inside = sum(
                graph.reads(m, spec, pose_controller=pose_controller) for m in self.members
            )
            for i in range(max(1, wanted - inside)):
                callback = self._collector(spec.name) if i == 0 else _ignore
                self._subs.append(
                    self.create_subscription(
                        MSG_TYPES[spec.msg_type],
                        spec.name,
                        callback,
                        qos_profile(spec.qos, 1000),
                        raw=True,
                    )
                )
        self.t_start: float | None = None
        self._timer = self.create_timer(
            0.01, self._check_start, clock=RclClock(clock_type=ClockType.STEADY_TIME)
        )

    def missing_subscribers(self) -> list[str]:
        """Fed topics whose re-run readers are not all matched yet."""
        return [
            f"{name}: {pub.get_subscription_count()} of {self._expected[name]}"
            for name, pub in self._pubs.items()
            if pub.get_subscription_count() < self._expected[name]
        ]

    def _check_start(self) -> None:
        if self.started or self.missing_subscribers():
            return
        self.started = True
        self._timer.cancel()
        self.t_start = time.monotonic()
        self._publish_step()

    def _publish_step(self) -> None:
        for spec, raw in self.inputs.steps[self.k]:
            self._pubs[spec.name].publish(raw)
        if not self.outputs:  # nothing to wait for
            self._advance()

    def _collector(self, name: str) -> Any:
        store = self.received[name]

        def on_message(raw: bytes) -> None:
            try:
                k = self.grid.k(stamp_ns(raw))
            except ValueError:
                self.off_grid += 1
                return
            store[k] = raw
            if k == self.k and all(self.k in self.received[s.name] for s in self.outputs):
                self._advance()

        return on_message

    def _advance(self) -> None:
        self.k += 1
        if self.k >= self.inputs.n_steps:
            self.done = True
            return
        self._publish_step()

    def missing_outputs(self) -> list[str]:
        """Outputs of the current step not received yet."""
        return [s.name for s in self.outputs if self.k not in self.received[s.name]]


def _ignore(_raw: bytes) -> None:
    """Callback of the subscriptions that only stand in for absent readers."""
