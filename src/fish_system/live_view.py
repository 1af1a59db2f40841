"""The live view: every topic of a run served over the Foxglove WebSocket protocol.

A :class:`LiveView` wraps a ``foxglove-sdk`` WebSocket server (``ws://HOST:PORT``, default
8765) with one channel per topic a bag records (:data:`fish_msgs_py.topics.RECORDED_TOPICS`):
the schema is the topic's ROS 2 message definition (encoding ``ros2msg``, the same text a
rosbag2 MCAP file holds) and every message is sent as the CDR bytes the bag gets, so nothing
is re-encoded and Foxglove decodes a live run exactly as it decodes its bag. For the panels
it adds four viewer topics, derived from the pose and the reference pose (not recorded):

- ``/fish/view/reference_path`` (``nav_msgs/msg/Path``, frame ``world``): the whole reference
  x_d, y_d of the run, sampled every 0.1 s, re-sent every second (late viewers get it too);
- ``/fish/view/trail`` (``nav_msgs/msg/Path``, ``world``): where the fish has been, one pose
  every 0.1 s of run time (halved when it reaches ``trail_points``), sent twice a second;
- ``/fish/view/tracking_error`` (``geometry_msgs/msg/Vector3Stamped``, ``world``): x - x_d,
  y - y_d and the distance (x, y, z) [m] of every state (``fish_system.metrics.tracking_error``
  computes the same from a bag);
- ``/tf`` (``tf2_msgs/msg/TFMessage``): ``world`` -> ``base_link`` of every state, so the 3D
  panel can follow the fish (``/fish/state/pose`` is the pose it draws).

Never in the way of the loop: :meth:`LiveView.offer` (what the bag's tap calls for every
message written) only appends to a bounded deque, which drops its oldest entry when full. A
daemon thread sends at most ``max_rate`` messages a second in small batches, so the thread
holds the interpreter lock for at most about 0.3 ms at a time; a lockstep run faster than that
is thinned for the viewer, never slowed. The SDK server itself drops the oldest message of a
client whose backlog is full (``message_backlog_size``). Nothing is decoded or sent while no
viewer is subscribed. docs/watching.md has the workflows and the measured figures.
"""

from __future__ import annotations

import math
import struct
import threading
import time
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from functools import cache
from typing import Any, Final

import numpy as np

from fish_msgs_py.cdr import PlanarCodec
from fish_msgs_py.convert import NS_PER_S
from fish_msgs_py.errors import FishConfigError
from fish_msgs_py.topics import (
    BASE_LINK,
    POSE,
    RECORDED_TOPICS,
    REF_POSE,
    VECTOR3_STAMPED,
    WORLD,
    TopicSpec,
)
from fish_system.bag import typestore
from fish_system.ros_params import node_values, trajectory_of

#: Default port of ``--foxglove`` (Foxglove's own default for a WebSocket connection).
DEFAULT_PORT: Final = 8765
PATH_MSG: Final = "nav_msgs/msg/Path"
TF_MSG: Final = "tf2_msgs/msg/TFMessage"

#: Viewer topics (not part of the contract, never recorded).
REFERENCE_PATH = "/fish/view/reference_path"
TRAIL = "/fish/view/trail"
TRACKING_ERROR = "/fish/view/tracking_error"
TF = "/tf"
VIEW_TOPICS: Final[dict[str, str]] = {
    REFERENCE_PATH: PATH_MSG,
    TRAIL: PATH_MSG,
    TRACKING_ERROR: VECTOR3_STAMPED,
    TF: TF_MSG,
}

#: Spacing of the points of the reference path and of the trail [s of run time]: 10 points a
#: second draw the sine's and the spiral's curvature (period >= 10 s) as a smooth line.
PATH_STEP_S: Final = 0.1
#: Wall-clock periods of the drain thread, the trail and the reference path [s].
DRAIN_PERIOD_S: Final = 0.01
TRAIL_PERIOD_S: Final = 0.5
REFERENCE_PERIOD_S: Final = 1.0
#: Messages sent per batch before the drain thread lets the interpreter lock go (a batch of
#: 16 takes about 0.1 ms on the project's machine).
BATCH: Final = 16

_ENCAPSULATION: Final = b"\x00\x01\x00\x00"  # CDR little endian (XCDR1), as Fast DDS sends


# --- CDR of the viewer topics ----------------------------------------------------------------
def _cdr_string(text: str, offset: int) -> tuple[bytes, int]:
    """A CDR string at body offset ``offset``: uint32 length (with NUL), bytes, NUL."""
    data = text.encode() + b"\x00"
    return struct.pack("<I", len(data)) + data, offset + 4 + len(data)


def _pad(offset: int, align: int) -> bytes:
    return b"\x00" * (-offset % align)


def _header(ns: int, frame_id: str) -> tuple[bytes, int]:
    """std_msgs/Header at body offset 0: stamp, frame_id; returns bytes and the end offset."""
    sec, nsec = divmod(int(ns), NS_PER_S)
    head = struct.pack("<iI", sec, nsec)
    text, end = _cdr_string(frame_id, 8)
    return head + text, end


class PathPacker:
    """``nav_msgs/msg/Path`` CDR of poses in frame ``world``, one 80-byte element per pose.

    Each ``geometry_msgs/PoseStamped`` element starts 8-aligned (the sequence starts at body
    offset 24) and is 80 bytes long, so elements are packed once each and joined: sending a
    trail of n points costs one copy, not n packs.
    """

    #: stamp sec, nanosec, frame_id "world" (length 6 with the NUL), padding to 8, the pose
    _ELEMENT: Final = struct.Struct("<iII6s6x7d")

    def __init__(self, frame_id: str = WORLD) -> None:
        if len(frame_id) != 5:
            raise FishConfigError(f"frame_id {frame_id!r}: the packed element assumes 5 chars")
        self.frame_id = frame_id

    def element(self, ns: int, x: float, y: float, psi: float) -> bytes:
        """One PoseStamped element: position (x, y, 0), yaw psi [rad] about z."""
        sec, nsec = divmod(int(ns), NS_PER_S)
        half = 0.5 * psi
        return self._ELEMENT.pack(
            sec, nsec, 6, self.frame_id.encode(), x, y, 0.0, 0.0, 0.0, math.sin(half),
            math.cos(half),
        )  # fmt: skip

    def message(self, ns: int, elements: bytes | bytearray) -> bytes:
        """The Path stamped ``ns`` holding the packed ``elements``."""
        head, end = _header(ns, self.frame_id)
        count = len(elements) // self._ELEMENT.size
        body = head + _pad(end, 4) + struct.pack("<I", count)
        return _ENCAPSULATION + body + _pad(len(body), 8) + bytes(elements)


def tf_message(ns: int, x: float, y: float, psi: float) -> bytes:
    """``tf2_msgs/msg/TFMessage`` with one transform ``world`` -> ``base_link`` at (x, y, psi)."""
    head, end = _header(ns, WORLD)
    body = struct.pack("<I", 1) + head  # sequence of one TransformStamped, header at offset 4
    end += 4
    body += _pad(end, 4)
    child, end = _cdr_string(BASE_LINK, end + (-end % 4))
    body += child + _pad(end, 8)
    half = 0.5 * psi
    body += struct.pack("<7d", x, y, 0.0, 0.0, 0.0, math.sin(half), math.cos(half))
    return _ENCAPSULATION + body


@cache
def ros2msg_schema(msg_type: str) -> bytes:
    """The ROS 2 message definition of ``msg_type`` with its dependencies (``ros2msg``)."""
    text, _ = typestore().generate_msgdef(msg_type, ros_version=2)
    return text.encode()


def reference_xy(sections: Mapping[str, Mapping[str, Any]]) -> np.ndarray:
    """Reference positions (n, 2) [m] of a run's parameters file, every PATH_STEP_S seconds.

    Sampled from the guidance's ``trajectory`` over the run's ``duration``.
    """
    values = node_values(sections, "guidance")
    trajectory = trajectory_of(values)
    duration = float(values["duration"])
    times = np.arange(0.0, duration + 1e-9, PATH_STEP_S)
    return np.array([trajectory.sample(float(t)).p[:2] for t in times], dtype=float)


@dataclass
class ViewStats:
    """What the live view did (all counts since start).

    Attributes:
        offered: messages offered by the run (every message written to the bag).
        sent: messages handed to the server while a viewer was subscribed (viewer topics too).
        dropped: offered messages dropped from the full queue (the loop was faster than the
            viewer's budget), never sent.
    """

    offered: int = 0
    sent: int = 0
    dropped: int = 0


class LiveView:
    """A Foxglove WebSocket server of the run's topics (see module docstring).

    Args:
        port: TCP port (0: any free one, see :attr:`port`).
        host: address to bind; ``127.0.0.1`` (default) serves this machine only (reach it from
            elsewhere through an SSH tunnel, docs/watching.md).
        reference: reference positions (n, 2) [m] for ``/fish/view/reference_path``, or None.
        topics: the run's topics (default the contract's ten).
        max_rate: messages per second the drain thread sends at most (the viewer's budget);
            the default is four times a real-time run's 1200 (ten topics and two viewer topics
            at 100 Hz).
        queue_size: messages kept waiting at most (the oldest are dropped beyond it).
        trail_points: points of the trail before it is thinned to every second one.

    Raises:
        FishConfigError: the port is outside 0..65535 or cannot be bound (names it).
    """

    def __init__(
        self,
        port: int = DEFAULT_PORT,
        host: str = "127.0.0.1",
        *,
        reference: np.ndarray | None = None,
        topics: Iterable[TopicSpec] = RECORDED_TOPICS,
        max_rate: float = 5000.0,
        queue_size: int = 4096,
        trail_points: int = 4000,
        name: str = "robotic fish",
    ) -> None:
        import foxglove  # third-party, loaded only when a live view is asked for

        if not 0 <= int(port) <= 65535:
            raise FishConfigError(f"--foxglove port {port} must be within 0..65535")
        if not max_rate > 0.0:
            raise FishConfigError(f"max_rate {max_rate!r} must be > 0 messages/s")
        self._fox = foxglove
        self.context = foxglove.Context()
        # Every channel exists before the server starts: a channel added while a client is
        # in its handshake was never advertised to it (measured: one topic of ten missing
        # for a whole run when the client connected during start-up).
        self._channels: dict[str, Any] = {}
        for spec in topics:
            self._channels[spec.name] = self._channel(spec.name, spec.msg_type)
        for topic, msg_type in VIEW_TOPICS.items():
            self._channels[topic] = self._channel(topic, msg_type)
        try:
            self.server = foxglove.start_server(
                name=name, host=host, port=int(port), context=self.context
            )
        except Exception as exc:  # the SDK raises its own error type for a busy port
            raise FishConfigError(f"--foxglove: cannot serve on {host}:{port}: {exc}") from None
        self.port: int = int(self.server.port)
        self.host = host
        self.stats = ViewStats()
        self._pose_codec = PlanarCodec(POSE)
        self._ref_codec = PlanarCodec(REF_POSE)
        self._error_codec = PlanarCodec(
            TopicSpec(
                TRACKING_ERROR, VECTOR3_STAMPED, WORLD, POSE.qos, "x - x_d, y - y_d, |e|", "m"
            )
        )
        self._path = PathPacker()
        self._reference: bytes | None = None
        if reference is not None:
            ref = np.asarray(reference, dtype=float).reshape(-1, 2)
            elements = b"".join(
                self._path.element(round(i * PATH_STEP_S * NS_PER_S), x, y, 0.0)
                for i, (x, y) in enumerate(ref)
            )
            self._reference = self._path.message(0, elements)
        self._trail = bytearray()
        self._trail_points = int(trail_points)
        self._trail_step_ns = round(PATH_STEP_S * NS_PER_S)
        self._next_trail_ns = 0
        self._last_ns = 0
        self._pose: tuple[int, float, float] | None = None
        self._processed = 0
        self._queue: deque[tuple[str, int, Any]] = deque(maxlen=int(queue_size))
        self._budget = max(1, round(max_rate * DRAIN_PERIOD_S))
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._drain_loop, name="fish-live-view", daemon=True
        )
        self._thread.start()

    def _channel(self, topic: str, msg_type: str) -> Any:
        schema = self._fox.Schema(name=msg_type, encoding="ros2msg", data=ros2msg_schema(msg_type))
        return self._fox.Channel(
            topic, schema=schema, message_encoding="cdr", context=self.context
        )

    @property
    def url(self) -> str:
        """The address a Foxglove viewer opens (``ws://host:port``)."""
        return f"ws://{self.host}:{self.port}"

    # --- the hot path -----------------------------------------------------------------------
    def offer(self, topic: str, ns: int, data: Any) -> None:
        """Queue one message (CDR bytes stamped ``ns``) for the viewer; never blocks.

        The signature of :attr:`fish_system.bag.BagRecorder.tap`. A full queue drops its oldest
        message.
        """
        self.stats.offered += 1
        self._queue.append((topic, ns, data))

    # --- the drain thread -------------------------------------------------------------------
    def _drain_loop(self) -> None:
        next_trail = next_ref = time.monotonic()
        while not self._stop.wait(DRAIN_PERIOD_S):
            self._drain(self._budget)
            now = time.monotonic()
            if now >= next_trail:
                next_trail = now + TRAIL_PERIOD_S
                self._send_trail()
            if now >= next_ref:
                next_ref = now + REFERENCE_PERIOD_S
                self._send_reference()

    def _drain(self, budget: int) -> int:
        """Send up to ``budget`` queued messages, BATCH at a time; returns how many."""
        queue = self._queue
        done = 0
        while done < budget and queue:
            for _ in range(min(BATCH, budget - done)):
                try:
                    topic, ns, data = queue.popleft()
                except IndexError:
                    break
                self._send(topic, ns, data)
                done += 1
            time.sleep(0)  # let the loop's thread take the interpreter lock
        return done

    def _log(self, topic: str, ns: int, data: bytes) -> None:
        channel = self._channels.get(topic)
        if channel is not None and channel.has_sinks():
            channel.log(data, log_time=ns)
            self.stats.sent += 1

    def _send(self, topic: str, ns: int, data: Any) -> None:
        self._processed += 1
        raw = data if isinstance(data, bytes) else bytes(data)
        self._last_ns = max(self._last_ns, ns)
        self._log(topic, ns, raw)
        if topic == POSE.name:
            _, x, y, psi = self._pose_codec.unpack(raw)
            self._pose = (ns, x, y)
            if ns >= self._next_trail_ns:
                self._next_trail_ns = ns + self._trail_step_ns
                self._add_trail(ns, x, y, psi)
            if self._channels[TF].has_sinks():
                self._log(TF, ns, tf_message(ns, x, y, psi))
        elif topic == REF_POSE.name and self._pose is not None and self._pose[0] == ns:
            if self._channels[TRACKING_ERROR].has_sinks():
                _, xd, yd, _ = self._ref_codec.unpack(raw)
                ex, ey = self._pose[1] - xd, self._pose[2] - yd
                self._log(
                    TRACKING_ERROR, ns, self._error_codec.pack(ns, ex, ey, math.hypot(ex, ey))
                )

    def _add_trail(self, ns: int, x: float, y: float, psi: float) -> None:
        self._trail += self._path.element(ns, x, y, psi)
        size = PathPacker._ELEMENT.size
        if len(self._trail) >= self._trail_points * size:  # keep every second point
            kept = np.frombuffer(bytes(self._trail), dtype=np.dtype((np.void, size)))[::2]
            self._trail = bytearray(kept.tobytes())

    def _send_trail(self) -> None:
        if self._trail and self._channels[TRAIL].has_sinks():
            self._log(TRAIL, self._last_ns, self._path.message(self._last_ns, self._trail))

    def _send_reference(self) -> None:
        if self._reference is not None:
            self._log(REFERENCE_PATH, 0, self._reference)

    # --- end --------------------------------------------------------------------------------
    def close(self, linger_s: float = 0.2, drain_s: float = 1.0) -> ViewStats:
        """Send what is queued and the last trail, wait ``linger_s`` [s], stop the server.

        The queue is sent at the viewer's budget (a burst would overflow the server's backlog
        of a client, which drops the oldest), for at most ``drain_s`` [s]; what is left then
        counts as dropped. Idempotent. Returns the final counts (``dropped``: never sent).
        """
        if self._stop.is_set():
            return self.stats
        self._stop.set()
        self._thread.join()
        deadline = time.monotonic() + drain_s
        while self._queue and time.monotonic() < deadline:
            self._drain(self._budget)
            time.sleep(DRAIN_PERIOD_S)
        self._queue.clear()
        self._send_trail()
        self._send_reference()
        self.stats.dropped = self.stats.offered - self._processed
        time.sleep(max(0.0, linger_s))
        self.server.stop()
        return self.stats

    def __enter__(self) -> LiveView:
        """The (already serving) view."""
        return self

    def __exit__(self, *exc: object) -> None:
        """Stop serving."""
        self.close()


__all__ = [
    "DEFAULT_PORT",
    "REFERENCE_PATH",
    "TF",
    "TRACKING_ERROR",
    "TRAIL",
    "VIEW_TOPICS",
    "LiveView",
    "PathPacker",
    "ViewStats",
    "reference_xy",
    "ros2msg_schema",
    "tf_message",
]
