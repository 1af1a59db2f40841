"""Playing a bag back and re-running blocks on it: the parts without ROS.

- :func:`read_messages`: every message of a bag as (topic, type, log time [ns], CDR bytes),
  in log-time order (the bag's order within one stamp), optionally from ``start_s`` on and for
  some topics only.
- :func:`playback_offsets`: when each message is due, in wall seconds from the start, at a
  rate; :func:`timing_errors` the measured lateness against that schedule.
- :class:`RerunInputs`: the recorded messages a re-run feeds its fresh nodes, one per control
  step and topic, restamped onto the control grid if the recording was not on it.
- :func:`compare_outputs`: per topic, how far the re-run's outputs are from the recorded ones
  (RMS and max difference over the planar values, the first step that differs by more than
  a tolerance).
- :data:`RERUN_PREFIX`: the re-run's outputs go into the new bag as ``/rerun/fish/...`` beside
  the recorded ``/fish/...``.

``launch_scripts/replay.py`` (``fish-replay``) puts these together with the nodes of
``fish_nodes.replay_node``; docs/watching.md has the workflows.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag2 import Reader

from fish_msgs_py.cdr import PlanarCodec, stamp_ns
from fish_msgs_py.errors import FishConfigError
from fish_msgs_py.lockstep import StepGrid
from fish_msgs_py.topics import (
    POSE,
    POSE_STAMPED,
    RECORDED_TOPICS,
    TopicSpec,
    topic_by_name,
)
from fish_system.bag import COLUMNS

#: Prefix of the re-run's output topics in the new bag.
RERUN_PREFIX = "/rerun"


@dataclass(frozen=True)
class BagMessage:
    """One recorded message.

    Attributes:
        topic: topic name.
        msg_type: ROS 2 interface name.
        log_ns: the bag's log time [ns] (in this project: the header stamp).
        data: the CDR bytes as recorded.
    """

    topic: str
    msg_type: str
    log_ns: int
    data: bytes


def read_messages(
    bag: str | Path, *, topics: Iterable[str] | None = None, start_s: float = 0.0
) -> list[BagMessage]:
    """Every message of ``bag`` (log-time order) from ``start_s`` [s after the first] on.

    Raises:
        FishConfigError: the bag cannot be opened, a topic of ``topics`` is not in it, or
            ``start_s`` is negative or beyond the bag's end (names the value and the limit).
    """
    path = Path(bag)
    if not math.isfinite(start_s) or start_s < 0.0:
        raise FishConfigError(f"--start {start_s} s must be >= 0 s")
    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:  # rosbags' own errors; also a missing directory
        raise FishConfigError(f"cannot open bag {path}: {exc}") from None
    try:
        present = {c.topic for c in reader.connections}
        wanted = set(present if topics is None else topics)
        missing = sorted(wanted - present)
        if missing:
            raise FishConfigError(
                f"bag {path} has no topic {', '.join(missing)}; "
                f"it has: {', '.join(sorted(present))}"
            )
        conns = [c for c in reader.connections if c.topic in wanted]
        first = reader.start_time
        duration_s = (reader.end_time - first) / 1e9
        if start_s > duration_s:
            raise FishConfigError(
                f"--start {start_s:g} s is beyond the bag's end "
                f"({duration_s:.3f} s after its start)"
            )
        begin = first + round(start_s * 1e9)
        return [
            BagMessage(c.topic, c.msgtype, int(t), bytes(raw))
            for c, t, raw in reader.messages(connections=conns, start=begin)
        ]
    finally:
        reader.close()


def playback_offsets(messages: Sequence[BagMessage], rate: float) -> np.ndarray:
    """Due time of each message [s after the first message] when played at ``rate``.

    Raises:
        FishConfigError: ``rate`` is not a finite value > 0.
    """
    if not (math.isfinite(rate) and rate > 0.0):
        raise FishConfigError(f"--rate {rate} must be a finite value > 0")
    if not messages:
        return np.zeros(0)
    t0 = messages[0].log_ns
    return np.array([(m.log_ns - t0) / 1e9 / rate for m in messages])


def timing_errors(due_s: np.ndarray, actual_s: np.ndarray) -> dict[str, float]:
    """Lateness of the actual times against the due times [ms] (both from one origin).

    The constant offset between the two clocks (the first message's delay) is removed: the
    figures are how far the spacing of the messages strays from the recording's.
    """
    err = (np.asarray(actual_s) - np.asarray(due_s)) * 1e3
    err = err - np.median(err)
    mag = np.abs(err)
    return {
        "n": int(err.size),
        "p50_ms": float(np.percentile(mag, 50)),
        "p99_ms": float(np.percentile(mag, 99)),
        "max_ms": float(np.max(mag)),
    }


def rerun_spec(spec: TopicSpec) -> TopicSpec:
    """The new bag's spec of a re-run output: the same topic under :data:`RERUN_PREFIX`."""
    return dataclasses.replace(spec, name=RERUN_PREFIX + spec.name)


class RerunInputs:
    """Recorded messages per control step k, for the topics a re-run feeds its nodes.

    States (the pose's stamps) define the steps: step k is the k-th recorded pose. Every other
    fed topic gives, for step k, its message with the same stamp, else the latest one before
    (a real-time recording may lack a command that came late), else none. A message whose
    stamp is not the grid's stamp of step k is repacked with it (the values unchanged), so the
    nodes, which join on the grid in lockstep, accept it; ``restamped`` counts those.

    A ``sparse`` topic (the measured tail, 10 Hz) is fed only at the steps that recorded it:
    each of its messages at the first step k whose state is not older than it, restamped by
    the grid's shift of that state (it stays as much older than state k as it was recorded:
    its age is what the tail-phase observer corrects for), and none held over to the steps
    between.

    Args:
        messages: the bag's messages (:func:`read_messages`).
        fed: the topics to feed.
        rate: control rate [Hz] of the re-run (the recorded run's).
        sparse: topics fed at their own steps only (may be empty in the bag).

    Raises:
        FishConfigError: the bag has no pose, or a fed topic is not in the bag.
    """

    def __init__(
        self,
        messages: Sequence[BagMessage],
        fed: Sequence[TopicSpec],
        rate: float,
        sparse: Sequence[TopicSpec] = (),
    ) -> None:
        self.grid = StepGrid(rate)
        by_topic: dict[str, list[BagMessage]] = {}
        for m in messages:
            by_topic.setdefault(m.topic, []).append(m)
        poses = by_topic.get(POSE.name, [])
        if not poses:
            raise FishConfigError(f"the bag has no {POSE.name}: nothing to re-run on")
        self.state_ns = [m.log_ns for m in poses]
        self.n_steps = len(poses)
        self.restamped = 0
        self.held = 0  # steps that got an older message of a topic (none with its stamp)
        self.steps: list[list[tuple[TopicSpec, bytes]]] = [[] for _ in range(self.n_steps)]
        for spec in fed:
            recorded = by_topic.get(spec.name)
            if not recorded:
                raise FishConfigError(f"the bag has no {spec.name}, which the re-run needs")
            codec = PlanarCodec(spec)
            stamps = np.array([stamp_ns(m.data) for m in recorded])
            for k, ns in enumerate(self.state_ns):
                j = int(np.searchsorted(stamps, ns, side="right")) - 1
                if j < 0:
                    continue
                raw = recorded[j].data
                if stamps[j] != ns:
                    self.held += 1
                want = self.grid.ns(k)
                if stamps[j] != want:
                    _, a, b, c = codec.unpack(raw)
                    raw = codec.pack(want, a, b, c)
                    self.restamped += 1
                self.steps[k].append((spec, raw))
        #: messages of the sparse topics fed, per topic name
        self.sparse_fed: dict[str, int] = {}
        states = np.array(self.state_ns)
        for spec in sparse:
            codec = PlanarCodec(spec)
            n_fed = 0
            for m in by_topic.get(spec.name, []):
                ns = stamp_ns(m.data)
                k = int(np.searchsorted(states, ns, side="left"))
                if k >= self.n_steps:
                    continue  # after the last state: no step left to feed it at
                raw = m.data
                want = max(0, self.grid.ns(k) - (int(states[k]) - ns))
                if ns != want:
                    _, a, b, c = codec.unpack(raw)
                    raw = codec.pack(want, a, b, c)
                    self.restamped += 1
                self.steps[k].append((spec, raw))
                n_fed += 1
            self.sparse_fed[spec.name] = n_fed


@dataclass(frozen=True)
class TopicDifference:
    """How far a re-run's output is from the recorded one on one topic.

    Attributes:
        topic: the recorded topic.
        steps: steps compared (both have a message).
        rms: RMS of the differences over every planar value and step (in the topic's units).
        max: largest absolute difference.
        per_value: column -> (rms, max) of each planar value.
        first_divergence_s: stamp [s] of the first step whose difference exceeds the
            tolerance, or None.
        missing: recorded steps the re-run has no message for (and the reverse).
    """

    topic: str
    steps: int
    rms: float
    max: float
    per_value: dict[str, tuple[float, float]]
    first_divergence_s: float | None
    missing: int

    def line(self) -> str:
        """One line of the report."""
        first = (
            "none" if self.first_divergence_s is None else f"t = {self.first_divergence_s:.3f} s"
        )
        return (
            f"{self.topic:28s} {self.steps:6d} steps  RMS {self.rms:.3e}  max {self.max:.3e}  "
            f"first divergence {first}" + (f"  ({self.missing} missing)" if self.missing else "")
        )


def compare_outputs(
    spec: TopicSpec,
    recorded: Sequence[bytes],
    rerun: dict[int, bytes],
    state_ns: Sequence[int],
    tolerance: float,
) -> TopicDifference:
    """Compare the re-run's messages (by step k) with the recorded ones (by stamp).

    ``recorded`` are the topic's recorded messages; the one stamped like state k is step k's.
    A yaw difference is wrapped into [-pi, pi].
    """
    codec = PlanarCodec(spec)
    rec_by_ns = {}
    for raw in recorded:
        ns, a, b, c = codec.unpack(raw)
        rec_by_ns[ns] = (a, b, c)
    diffs, stamps = [], []
    missing = 0
    for k, ns in enumerate(state_ns):
        old = rec_by_ns.get(ns)
        new = rerun.get(k)
        if old is None or new is None:
            missing += old is not None or new is not None
            continue
        _, a, b, c = codec.unpack(new)
        d = np.subtract((a, b, c), old)
        if spec.msg_type == POSE_STAMPED:
            d[2] = math.remainder(d[2], 2.0 * math.pi)
        diffs.append(d)
        stamps.append(ns)
    columns = list(codec_columns(spec))
    if not diffs:
        return TopicDifference(spec.name, 0, math.nan, math.nan, {}, None, missing)
    arr = np.abs(np.array(diffs))
    worst = arr.max(axis=1)
    over = np.flatnonzero(worst > tolerance)
    return TopicDifference(
        topic=spec.name,
        steps=len(diffs),
        rms=float(np.sqrt(np.mean(arr**2))),
        max=float(arr.max()),
        per_value={
            col: (float(np.sqrt(np.mean(arr[:, i] ** 2))), float(arr[:, i].max()))
            for i, col in enumerate(columns)
        },
        first_divergence_s=None if over.size == 0 else stamps[int(over[0])] / 1e9,
        missing=missing,
    )


def codec_columns(spec: TopicSpec) -> tuple[str, ...]:
    """The planar columns of ``spec`` (fish_system.bag.COLUMNS without ``t``)."""
    return COLUMNS[spec.msg_type][1:]


def contract_topics(names: Iterable[str]) -> list[TopicSpec]:
    """The contract specs of ``names`` that a bag records (RECORDED_TOPICS), in that order."""
    wanted = set(names)
    return [s for s in RECORDED_TOPICS if s.name in wanted]


def known_topic(name: str) -> TopicSpec | None:
    """The contract spec of topic ``name``, or None (not part of the contract)."""
    try:
        return topic_by_name(name)
    except KeyError:
        return None


def rerun_records(
    outputs: Iterable[TopicSpec], received: dict[str, dict[int, bytes]], state_ns: Sequence[int]
) -> list[tuple[TopicSpec, int, bytes]]:
    """The re-run's messages for the new bag: (renamed spec, log time = state k's stamp, bytes)."""
    out: list[tuple[TopicSpec, int, bytes]] = []
    for spec in outputs:
        renamed = rerun_spec(spec)
        for k, raw in sorted(received.get(spec.name, {}).items()):
            out.append((renamed, int(state_ns[k]), raw))
    return out


def summary(diffs: Sequence[TopicDifference]) -> dict[str, Any]:
    """The comparison as JSON-ready data (``rerun.json`` of the new bag)."""
    return {
        d.topic: {
            "steps": d.steps,
            "rms": d.rms,
            "max": d.max,
            "per_value": {k: {"rms": v[0], "max": v[1]} for k, v in d.per_value.items()},
            "first_divergence_s": d.first_divergence_s,
            "missing": d.missing,
        }
        for d in diffs
    }
