"""rosbag2 bags (metadata.yaml + one .mcap file) of the fish topics, without ROS.

Bags are written and read through ``rosbags`` (ROS 2 Jazzy message definitions), so a bag
written here is a normal rosbag2/MCAP bag: schemas are named ``geometry_msgs/msg/PoseStamped``
etc. with encoding ``ros2msg``, messages are ``cdr``.

- :class:`BagRecorder` writes typed values (``write_pose`` ...) or CDR bytes received from DDS
  (``write_raw``). Typed values are packed by the nodes' own codec
  (:class:`~fish_msgs_py.cdr.PlanarCodec`, generated from the field layouts of
  :mod:`fish_msgs_py.layouts`), so a bag of the core loop and a bag recorded from the node
  graph hold the same bytes by construction. Header stamps are the time since run start; the
  bag's log time is the same instant in integer nanoseconds. Nothing non-finite is ever
  written.
- :func:`read_bag` returns per-topic numpy columns (:class:`BagData`), the layouts' planar
  values of each message (decoded by the nodes' codec, equal to rosbags' deserializer);
  :meth:`BagRecorder.data` returns the same from the messages a recorder kept in memory.
- Speed (issue 13): messages are appended to rosbags' MCAP chunk by :class:`_ChunkAppender`
  (byte-identical to ``Writer.write``), and a bag opens without rosbags' typestore
  (:mod:`fish_system.bag_schemas`).
- :func:`recover_bag` rewrites what a killed recorder left (no metadata.yaml, no MCAP summary)
  into a complete bag.

Loss on SIGKILL: rosbags' MCAP writer keeps its current chunk in memory until it exceeds 1 MiB
(a fixed constant). :meth:`BagRecorder.flush` closes that chunk and pushes it to the OS, so a
kill loses only what was written since the last flush; ``flush_interval_s`` does that
automatically.

Micro-benchmark of 30,000 writes: ``python -m launch_scripts.bag_benchmark``.
"""

from __future__ import annotations

import datetime as _dt
import errno
import functools
import math
import re
import shutil
import struct
import time
from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from functools import cache
from io import BytesIO
from itertools import chain
from operator import itemgetter
from pathlib import Path
from types import TracebackType
from typing import Any, Final

import numpy as np
import yaml
from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag2,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import CompressionMode, Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from fish_msgs_py.cdr import PlanarCodec, StampedCodec
from fish_msgs_py.convert import MAX_STAMP_SEC, NS_PER_S, ns_from_seconds
from fish_msgs_py.errors import NonFiniteError
from fish_msgs_py.layouts import LAYOUTS, get_fields, layout_of
from fish_msgs_py.topics import (
    POSE_STAMPED,
    RECORDED_TOPICS,
    TWIST_STAMPED,
    VECTOR3_STAMPED,
    WRENCH_STAMPED,
    QosSpec,
    TopicSpec,
)
from fish_system.bag_schemas import schemas

__all__ = [
    "COLUMNS",
    "BagData",
    "BagMetadata",
    "BagRecorder",
    "read_bag",
    "recover_bag",
    "typestore",
]

#: Numpy columns :func:`read_bag` returns per message type; ``t`` = header stamp [s], then the
#: planar values of the type's layout (:mod:`fish_msgs_py.layouts`).
COLUMNS: dict[str, tuple[str, ...]] = {
    msg_type: layout.columns for msg_type, layout in LAYOUTS.items()
}

#: rmw's "infinite" duration as rosbag2 writes it into offered_qos_profiles.
_QOS_INFINITE = QosTime(sec=9223372036, nsec=854775807)
#: rosbags' rosbag2 metadata version (9 = offered_qos_profiles as a list, as Jazzy writes).
_BAG_VERSION: Final = 9


@cache
def typestore() -> Typestore:
    """The rosbags typestore with ROS 2 Jazzy definitions (Humble on rosbags without Jazzy)."""
    store = getattr(Stores, "ROS2_JAZZY", None) or Stores.ROS2_HUMBLE
    return get_typestore(store)


def _schema_of(msg_type: str) -> dict[str, Any]:
    """``add_connection`` keywords of a type: its shipped schema, else the typestore.

    The shipped table (:mod:`fish_system.bag_schemas`) holds the Jazzy definitions; with a
    rosbags that has no Jazzy store, or for a type outside the contract, the typestore
    generates them.
    """
    shipped = schemas().get(msg_type)
    if shipped is None or getattr(Stores, "ROS2_JAZZY", None) is None:
        return {"typestore": typestore()}
    return {"msgdef": shipped[0], "rihs01": shipped[1]}


def _qos_profile(qos: QosSpec) -> Qos:
    """The rosbags ``Qos`` (an offered_qos_profiles entry of the metadata) of a QosSpec."""
    if qos.deadline_s is None:
        deadline = _QOS_INFINITE
    else:
        sec, nsec = divmod(round(qos.deadline_s * 1e9), NS_PER_S)
        deadline = QosTime(sec=sec, nsec=nsec)
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=qos.writer_depth,  # offered: the publisher's side of the contract
        reliability=(
            QosReliability.RELIABLE
            if qos.reliability == "reliable"
            else QosReliability.BEST_EFFORT
        ),
        durability=QosDurability.VOLATILE,
        deadline=deadline,
        lifespan=_QOS_INFINITE,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=_QOS_INFINITE,
        avoid_ros_namespace_conventions=False,
    )


def _stamp_ns(spec: TopicSpec, t: float) -> int:
    """Integer nanoseconds of stamp ``t`` [s] (``round(t * 1e9)``), checked finite and >= 0."""
    if 0.0 <= t < MAX_STAMP_SEC:  # the common case, the same value as ns_from_seconds
        return round(t * 1e9)
    try:
        return ns_from_seconds(t)
    except ValueError as exc:  # also NonFiniteError: the same type, naming the topic
        raise type(exc)(f"{spec.name}: header {exc}; not written") from None


def _refuse_non_finite(spec: TopicSpec, names: Iterable[str], values: Iterable[float]) -> None:
    """Raise NonFiniteError naming the first non-finite value of a message about to be written."""
    for name, value in zip(names, values, strict=True):
        if not math.isfinite(value):
            msg = f"{spec.name}: field {name} = {value!r} is not finite; not written"
            raise NonFiniteError(msg)


#: An MCAP Message record's head: opcode 0x05, record length, channel id, sequence (0, as
#: rosbags writes it), log time and publish time [ns] (MCAP spec, "Message (op=0x05)").
_MESSAGE_HEAD: Final = struct.Struct("<BQHIQQ")
#: Bytes of a Message record's fields before its data (channel, sequence, two times).
_MESSAGE_FIELDS: Final = 2 + 4 + 8 + 8
#: rosbags' McapWriter closes its pending chunk once it holds more than this many bytes.
_CHUNK_BYTES: Final = 2**20


class _ChunkAppender:
    """``Writer.write`` of rosbags' MCAP storage without its per-call overhead.

    rosbags' ``Writer.write`` searches its connection list by equality and its MCAP storage
    builds each record through a fresh ``BytesIO`` and five small writes; at the core loop's
    11 messages per step that was a third of the loop's time. This appends the same Message
    record with one ``struct`` call and keeps the same bookkeeping (times, counts, the
    chunk's message index, the 1 MiB chunk limit), so the file is byte-identical to rosbags'
    (tests/unit/test_bag.py compares the two). Used only when the installed rosbags' writer
    has the internals this relies on (:meth:`of`); otherwise ``Writer.write`` is used.
    """

    def __init__(self, writer: Writer, storage: Any) -> None:
        """Append to ``writer``'s MCAP ``storage`` (use :meth:`of`)."""
        self._writer = writer
        self._storage = storage

    @staticmethod
    def of(writer: Writer) -> _ChunkAppender | None:
        """The appender of an open uncompressed rosbags MCAP writer, or None if unsupported."""
        storage = writer.storage
        chunk = getattr(storage, "chunk", None)
        supported = (
            type(storage).__name__ == "McapWriter"
            and getattr(writer, "compression_mode", None) == CompressionMode.NONE
            and all(
                hasattr(storage, a)
                for a in ("close_chunk", "message_start_time", "message_end_time", "channel_stats")
            )
            and all(hasattr(writer, a) for a in ("counts", "min_timestamp", "max_timestamp"))
            and all(
                hasattr(chunk, a)
                for a in ("bio", "msgs", "message_start_time", "message_end_time")
            )
            and all(hasattr(storage, a) for a in ("bio", "chunks", "compression", "compressor"))
        )
        return _ChunkAppender(writer, storage) if supported else None

    def append(self, cid: int, ns: int, data: bytes | memoryview) -> None:
        """Append one message of channel ``cid`` at log time ``ns`` [ns] (as Writer.write)."""
        st = self._storage
        w = self._writer
        chunk = st.chunk
        if ns < st.message_start_time:
            st.message_start_time = ns
        if ns > st.message_end_time:
            st.message_end_time = ns
        if ns < chunk.message_start_time:
            chunk.message_start_time = ns
        if ns > chunk.message_end_time:
            chunk.message_end_time = ns
        if ns < w.min_timestamp:
            w.min_timestamp = ns
        if ns > w.max_timestamp:
            w.max_timestamp = ns
        st.channel_stats[cid] += 1
        w.counts[cid] += 1
        bio = chunk.bio
        chunk.msgs[cid].append((ns, bio.tell()))
        bio.write(_MESSAGE_HEAD.pack(0x05, _MESSAGE_FIELDS + len(data), cid, 0, ns, ns))
        bio.write(data)
        if bio.tell() > _CHUNK_BYTES:
            self.close_chunk()

    def close_chunk(self) -> None:
        """Close the pending chunk as rosbags' ``McapWriter.close_chunk`` does.

        The same Chunk and MessageIndex records and chunk index, the message indexes packed
        by one ``struct`` call per channel (rosbags writes two 8-byte integers per message one
        by one: a tenth of the loop's bag time).
        """
        from rosbags.rosbag2.storage_mcap import PendingChunk

        st = self._storage
        chunk = st.chunk
        size = chunk.bio.tell()
        compressed = st.compressor(chunk.bio.getvalue())
        compression = st.compression.encode()
        bio = st.bio
        chunk_start = bio.tell()
        head = struct.pack(
            "<QQQII", chunk.message_start_time, chunk.message_end_time, size, 0, len(compression)
        )
        tail = struct.pack("<Q", len(compressed))
        length = len(head) + len(compression) + len(tail) + len(compressed)
        bio.write(b"\x06" + length.to_bytes(8, "little") + head + compression + tail)
        bio.write(compressed)
        chunk_end = bio.tell()
        offsets: list[tuple[int, int]] = []
        for cid, msgs in chunk.msgs.items():
            offsets.append((cid, bio.tell()))
            n = len(msgs)
            body = struct.pack(f"<HI{2 * n}Q", cid, 16 * n, *chain.from_iterable(msgs))
            bio.write(b"\x07" + len(body).to_bytes(8, "little") + body)
        index = BytesIO()
        index.write(
            struct.pack(
                "<QQQQI",
                chunk.message_start_time,
                chunk.message_end_time,
                chunk_start,
                chunk_end - chunk_start,
                len(offsets) * 10,
            )
        )
        for cid, offset in offsets:
            index.write(struct.pack("<HQ", cid, offset))
        index.write(struct.pack("<QI", bio.tell() - chunk_end, len(compression)))
        index.write(compression + struct.pack("<QQ", len(compressed), size))
        st.chunks.append(index)
        st.chunk = PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))

    def append_step(self, ns: int, records: list[tuple[int, bytes]]) -> None:
        """Append ``records`` (channel id, data), all at log time ``ns`` [ns], in order.

        The same bytes and bookkeeping as :meth:`append` called record by record: the
        writer's and the storage's times are updated once (one log time), a chunk's when its
        first record of the step goes in (a chunk opened by the 1 MiB limit after the last
        record keeps its initial times, as rosbags' writer leaves them).
        """
        if not records:
            return
        st = self._storage
        w = self._writer
        if ns < st.message_start_time:
            st.message_start_time = ns
        if ns > st.message_end_time:
            st.message_end_time = ns
        if ns < w.min_timestamp:
            w.min_timestamp = ns
        if ns > w.max_timestamp:
            w.max_timestamp = ns
        stats = st.channel_stats
        counts = w.counts
        head = _MESSAGE_HEAD.pack
        chunk = None
        for cid, data in records:
            if chunk is None:
                chunk = st.chunk
                if ns < chunk.message_start_time:
                    chunk.message_start_time = ns
                if ns > chunk.message_end_time:
                    chunk.message_end_time = ns
                bio = chunk.bio
                msgs = chunk.msgs
                pos = bio.tell()
            stats[cid] += 1
            counts[cid] += 1
            msgs[cid].append((ns, pos))
            size = _MESSAGE_FIELDS + len(data)
            bio.write(head(0x05, size, cid, 0, ns, ns))
            bio.write(data)
            pos += 9 + size  # opcode and record length, then the record
            if pos > _CHUNK_BYTES:
                self.close_chunk()
                chunk = None


_PLAIN_LINE: Final = re.compile(r"( *)((?:- )*)([A-Za-z_][A-Za-z0-9_]*):(?: (\S+))?")
_ITEM_LINE: Final = re.compile(r"( *)- (\S+)")
#: ruamel's emitter's line width (``best_width``), which rosbags' YAML(typ='safe') keeps.
_YAML_WIDTH: Final = 80


def _safe_dump(data: Any) -> str:
    """``ruamel.yaml.YAML(typ='safe')`` block-style dump of rosbags' metadata, through libyaml.

    rosbags writes metadata.yaml and the MCAP metadata record with ruamel's pure-Python
    emitter (about 15 ms per dump, a twentieth of a 30 s core run). PyYAML's C emitter gives
    the same text for this data (sorted keys, block style, plain scalars) except that ruamel
    puts a word that would end beyond column 80 on a line of its own, indented two more
    than its key and leaving the space after the colon (``type_description_hash: ``): that
    rule is applied here. Anything else (a value with a space, a long sequence item, no
    libyaml) goes through ruamel itself, so the text is always ruamel's
    (tests/unit/test_bag.py compares the two on the bags the project writes).
    """
    dumper = getattr(yaml, "CSafeDumper", None)
    if dumper is None or not _plain_words(data):
        return _ruamel_dump(data)
    text = yaml.dump(data, Dumper=dumper, default_flow_style=False, width=1_000_000)
    out = []
    for line in text.splitlines():
        m = _PLAIN_LINE.fullmatch(line)
        if m is None:
            item = _ITEM_LINE.fullmatch(line)
            if item is None or len(line) > _YAML_WIDTH:
                return _ruamel_dump(data)
            out.append(line)
            continue
        lead, dashes, value = m.group(1), m.group(2), m.group(4)
        if value is not None and len(line) > _YAML_WIDTH:
            if value[0] in "'\"":  # ruamel wraps quoted scalars by other rules
                return _ruamel_dump(data)
            key_col = len(lead) + len(dashes)  # the mapping's indent
            head = line[: len(line) - len(value)]  # "key: ", the space kept as ruamel does
            out.append(head)
            out.append(" " * (key_col + 2) + value)
            continue
        out.append(line)
    return "\n".join(out) + "\n"


_WORD: Final = re.compile(r"[A-Za-z0-9_/][A-Za-z0-9_./-]*")


def _plain_words(data: Any) -> bool:
    """True if every string in ``data`` is '' or a plain ASCII word (letters, digits, _ . / -).

    Topic names, types, hashes, QoS names and file names of the project's bags are; a bag
    directory named otherwise (a space, a quote, a non-ASCII letter) is dumped by ruamel.
    """
    if isinstance(data, str):
        return not data or _WORD.fullmatch(data) is not None
    if isinstance(data, dict):
        return all(_plain_words(k) and _plain_words(v) for k, v in data.items())
    if isinstance(data, list):
        return all(_plain_words(v) for v in data)
    return data is None or isinstance(data, (bool, int))


def _ruamel_dump(data: Any) -> str:
    """Rosbags' own YAML dump (``YAML(typ='safe')``, block style)."""
    from io import StringIO

    from ruamel.yaml import YAML

    dumper = YAML(typ="safe")
    dumper.default_flow_style = False
    stream = StringIO()
    dumper.dump(data, stream)
    return stream.getvalue()


def _add_connection(
    writer: Writer, topic: str, msgtype: str, qos: Sequence[Qos], **schema: Any
) -> Connection:
    """Rosbags' ``Writer.add_connection`` with the QoS YAML of :func:`_safe_dump`.

    The same Connection, the same duplicate check and the same storage calls; only the QoS
    profiles' YAML (a ruamel dump per topic, ~1 ms each) goes through libyaml. A writer or a
    call this does not know (no message definition given, rosbags internals missing) goes
    to rosbags itself. The bag is byte-identical either way (tests/unit/test_bag.py).
    """
    msgdef, rihs01 = schema.get("msgdef"), schema.get("rihs01")
    storage = writer.storage
    if (
        msgdef is None
        or rihs01 is None
        or storage is None
        or not all(hasattr(writer, a) for a in ("version", "added_types", "counts"))
    ):
        return writer.add_connection(topic, msgtype, offered_qos_profiles=list(qos), **schema)
    from rosbags.interfaces import MessageDefinition, MessageDefinitionFormat
    from rosbags.rosbag2.errors import WriterError
    from rosbags.rosbag2.metadata import dump_qos_v8, dump_qos_v9

    idl = msgdef.startswith("=" * 80 + "\nIDL: ")
    connection = Connection(
        id=len(writer.connections) + 1,
        topic=topic,
        msgtype=msgtype,
        msgdef=MessageDefinition(
            MessageDefinitionFormat.IDL if idl else MessageDefinitionFormat.MSG, msgdef
        ),
        digest=rihs01,
        msgcount=0,
        ext=ConnectionExtRosbag2(serialization_format="cdr", offered_qos_profiles=list(qos)),
        owner=writer,
    )
    for conn in writer.connections:
        if conn.topic == topic and conn.msgtype == msgtype and conn.ext == connection.ext:
            msg = f"Connection can only be added once: {connection!r}."
            raise WriterError(msg)
    dumped: Any = (dump_qos_v9 if writer.version >= 9 else dump_qos_v8)(list(qos))
    if not isinstance(dumped, str):
        dumped = _safe_dump(dumped).strip()
    if msgtype not in writer.added_types:
        storage.add_msgtype(connection)
        writer.added_types.add(msgtype)
    storage.add_connection(connection, dumped)
    writer.connections.append(connection)
    writer.counts[connection.id] = 0
    return connection


def _close_writer(writer: Writer) -> None:
    """Rosbags' ``Writer.close`` of an uncompressed bag, with the YAML of :func:`_safe_dump`.

    The same metadata dictionary, the same two dumps (metadata.yaml and the MCAP metadata
    record) and the same file operations as rosbags' ``Writer.close``; a writer this does not
    know (compression, another rosbags) is closed by rosbags itself. The bag is byte-identical
    either way (tests/unit/test_bag.py).
    """
    from rosbags.rosbag2.metadata import dump_qos_v8, dump_qos_v9

    storage = writer.storage
    if (
        storage is None
        or getattr(writer, "compression_mode", None) != CompressionMode.NONE
        or not all(
            hasattr(writer, a)
            for a in ("version", "storage_plugin", "custom_data", "metapath", "connections")
        )
    ):
        writer.close()
        return
    duration = max(0, writer.max_timestamp - writer.min_timestamp)
    start = writer.min_timestamp
    count = sum(writer.counts.values())
    dump_qos = dump_qos_v9 if writer.version >= 9 else dump_qos_v8
    name = storage.path.name
    info: dict[str, Any] = {
        "version": writer.version,
        "storage_identifier": writer.storage_plugin.name.lower(),
        "relative_file_paths": [name],
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": x.topic,
                    "type": x.msgtype,
                    "serialization_format": x.ext.serialization_format,
                    "offered_qos_profiles": dump_qos(x.ext.offered_qos_profiles),
                    "type_description_hash": x.digest,
                },
                "message_count": writer.counts[x.id],
            }
            for x in writer.connections
            if isinstance(x.ext, ConnectionExtRosbag2)
        ],
        "compression_format": "",
        "compression_mode": "",
        "files": [
            {
                "path": name,
                "starting_time": {"nanoseconds_since_epoch": start},
                "duration": {"nanoseconds": duration},
                "message_count": count,
            },
        ],
        "custom_data": writer.custom_data or None,
        "ros_distro": "rosbags",
    }
    metadata_text = _safe_dump({"rosbag2_bagfile_information": info})
    storage.close(writer.version, _safe_dump(info).strip())
    writer.storage = None
    tmp = writer.metapath.with_suffix(".yaml.tmp")
    tmp.write_text(metadata_text, "utf8")
    tmp.replace(writer.metapath)


class BagRecorder:
    """Writes the fish topics into a new rosbag2 bag (directory with metadata.yaml + .mcap).

    One connection per topic of ``topics`` is created up front, with the topic's type and
    offered QoS. Typed writers take the stamp ``t`` [s since run start]; the header carries
    ``t`` and the spec's ``frame_id``, the bag log time is ``round(t * 1e9)`` ns. Every value is
    checked finite first (:class:`~fish_msgs_py.errors.NonFiniteError` names the field).

    Use as a context manager; leaving the ``with`` block closes the bag also when an exception
    is propagating, so the bag of a failed run stays readable.

    Args:
        path: bag directory to create; must not exist.
        topics: topics to record (default: all of the contract, RECORDED_TOPICS).
        flush_interval_s: if set, a write that comes at least this long (wall clock) after the
            last flush flushes (see :meth:`flush`); bounds the loss on SIGKILL.

    Raises:
        FileExistsError: ``path`` exists.
        ValueError: two specs share a name, or ``flush_interval_s`` is not > 0.
    """

    def __init__(
        self,
        path: str | Path,
        topics: Iterable[TopicSpec] = RECORDED_TOPICS,
        *,
        flush_interval_s: float | None = None,
        keep_messages: bool = False,
    ) -> None:
        """Create the bag and one connection per topic (nothing is written yet)."""
        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(errno.EEXIST, "bag path exists, not overwriting", str(self.path))
        if flush_interval_s is not None and not flush_interval_s > 0.0:
            msg = f"flush_interval_s = {flush_interval_s!r} must be None or > 0 s"
            raise ValueError(msg)
        specs = tuple(topics)
        names = [spec.name for spec in specs]
        if len(set(names)) != len(names):
            msg = f"topics hold a name twice: {names}"
            raise ValueError(msg)

        self._flush_interval_s = flush_interval_s
        self._last_flush = time.monotonic()
        self._codecs = {
            spec.name: PlanarCodec(spec) for spec in specs if layout_of(spec.msg_type).planar
        }

        self._writer: Writer | None = Writer(
            self.path, version=_BAG_VERSION, storage_plugin=StoragePlugin.MCAP
        )
        self._writer.open()
        self._topics: dict[str, tuple[TopicSpec, Connection]] = {}
        try:
            for spec in specs:
                conn = _add_connection(
                    self._writer,
                    spec.name,
                    spec.msg_type,
                    [_qos_profile(spec.qos)],
                    **_schema_of(spec.msg_type),
                )
                self._topics[spec.name] = (spec, conn)
        except BaseException:
            self._writer.abort()
            self._writer = None
            raise
        self._appender = _ChunkAppender.of(self._writer)
        # write_planar_values' per-specs-tuple plans (BagRecorder._plan), by the tuple's id
        self._plans: dict[int, tuple[Any, ...]] = {}
        # write_planar_step's per-topic route: (type, connection, the codec's pack_split)
        self._routes: dict[str, tuple[str, Connection, Callable[..., bytes]]] = {
            name: (spec.msg_type, conn, self._codecs[name].pack_split)
            for name, (spec, conn) in self._topics.items()
            if name in self._codecs
        }
        self.message_count = 0
        # issue 13: (log time, bytes) of every message written, per topic, for data()
        self._kept: dict[str, list[tuple[int, bytes | memoryview]]] | None = (
            {name: [] for name in self._topics} if keep_messages else None
        )
        # --- hook (issue 15, live view): called with (topic, log time [ns], the bytes written)
        # for every message written; must not block (fish_system.live_view.LiveView.offer).
        self.tap: Callable[[str, int, bytes | memoryview], None] | None = None

    # --- context manager -------------------------------------------------------------------
    def __enter__(self) -> BagRecorder:
        """Return the (already open) recorder."""
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc_val: BaseException | None,
        exc_tb: TracebackType | None,
    ) -> None:
        """Close the bag, also when an exception propagates (that exception wins)."""
        if exc_type is None:
            self.close()
            return
        try:
            self.close()
        except Exception:  # the propagating exception is the one to report
            self._abort()

    # --- typed writers ---------------------------------------------------------------------
    def write_pose(self, spec: TopicSpec, t: float, x: float, y: float, psi: float) -> None:
        """Write a PoseStamped: position (x, y, 0) [m], yaw ``psi`` [rad] as a quaternion."""
        self._write_planar(spec, POSE_STAMPED, t, x, y, psi)

    def write_twist(self, spec: TopicSpec, t: float, vx: float, vy: float, wz: float) -> None:
        """Write a TwistStamped: linear (vx, vy, 0) [m/s], angular (0, 0, wz) [rad/s]."""
        self._write_planar(spec, TWIST_STAMPED, t, vx, vy, wz)

    def write_wrench(self, spec: TopicSpec, t: float, fx: float, fy: float, tz: float) -> None:
        """Write a WrenchStamped: force (fx, fy, 0) [N], torque (0, 0, tz) [N m]."""
        self._write_planar(spec, WRENCH_STAMPED, t, fx, fy, tz)

    def write_vector3(self, spec: TopicSpec, t: float, x: float, y: float, z: float) -> None:
        """Write a Vector3Stamped (x, y, z) in the spec's units (FIN: Hz, rad, rad)."""
        self._write_planar(spec, VECTOR3_STAMPED, t, x, y, z)

    def write_raw(self, topic_name: str, t_ns: int, cdr: bytes | memoryview) -> None:
        """Write CDR bytes as received from DDS (e.g. an rclpy ``raw=True`` subscription).

        The bytes are stored as they are (no re-encoding); the log time is ``t_ns``
        [ns since run start], normally the message's header stamp. The bytes are deserialized
        first (about 6 us) and refused if they do not decode as the topic's type or hold a
        non-finite float: no NaN reaches a bag.

        Raises:
            KeyError: ``topic_name`` is not recorded by this bag.
            ValueError: ``t_ns`` is not an int >= 0, or the bytes do not decode.
            NonFiniteError: a float in the message is NaN or inf.
        """
        spec, conn = self._lookup(topic_name)
        if isinstance(t_ns, bool) or not isinstance(t_ns, (int, np.integer)) or t_ns < 0:
            msg = f"{topic_name}: log time t_ns = {t_ns!r} must be an integer >= 0 ns"
            raise ValueError(msg)
        _check_cdr(typestore(), spec, cdr)
        self._write(conn, int(t_ns), cdr)

    # --- flushing and closing --------------------------------------------------------------
    def flush(self) -> bool:
        """Close rosbags' pending MCAP chunk and hand everything written so far to the OS.

        After a flush, a SIGKILL loses nothing written before it: the .mcap is then a valid
        MCAP prefix (no summary, no metadata.yaml) that :func:`recover_bag` rewrites into a
        complete bag. Costs one chunk record plus message indexes (~100 bytes per topic).

        Returns:
            True if a chunk was closed; False if nothing was pending.

        Raises:
            RuntimeError: the bag is closed, or the installed rosbags' MCAP writer lacks
                the ``close_chunk`` internals this relies on.
        """
        storage = self._storage()
        self._last_flush = time.monotonic()
        if not storage.chunk.msgs:  # only schema/channel records or nothing: keep them pending
            storage.bio.flush()
            return False
        if self._appender is not None:
            self._appender.close_chunk()
        else:
            storage.close_chunk()
        storage.bio.flush()
        return True

    def close(self) -> None:
        """Finish the bag: last chunk, MCAP summary and footer, metadata.yaml. Idempotent."""
        writer, self._writer = self._writer, None
        self._appender = None
        if writer is not None:
            _close_writer(writer)

    @property
    def keeps_messages(self) -> bool:
        """True if the recorder keeps its messages for :meth:`data` (``keep_messages``)."""
        return self._kept is not None

    def data(self) -> BagData:
        """What :func:`read_bag` of this bag returns, from the messages kept in memory.

        The same bytes through the same decoder in the same order (log time, then write
        order), without parsing the MCAP file: a 95 s core run's read-back took a fifth of
        the run. Needs ``keep_messages=True``; valid before and after :meth:`close`.

        Raises:
            RuntimeError: the recorder does not keep its messages.
        """
        if self._kept is None:
            msg = "BagRecorder(keep_messages=True) is needed for data(); use read_bag"
            raise RuntimeError(msg)
        topics: dict[str, dict[str, np.ndarray]] = {}
        counts: dict[str, int] = {}
        types: dict[str, str] = {}
        skipped: list[str] = []
        for name, (spec, _) in self._topics.items():
            kept = self._kept[name]
            counts[name] = len(kept)
            types[name] = spec.msg_type
            if spec.msg_type not in COLUMNS:
                skipped.append(
                    f"{name}: message type {spec.msg_type} has no column layout; skipped"
                )
                continue
            if not kept:
                continue
            ordered = sorted(kept, key=lambda m: m[0])  # stable: log time, then write order
            names = COLUMNS[spec.msg_type]
            table = _decode_table(spec.msg_type, [raw for _, raw in ordered])
            topics[name] = {col: table[:, i].copy() for i, col in enumerate(names)}
        if any(self._kept.values()):
            lo = min(ns for kept in self._kept.values() for ns, _ in kept)
            hi = max(ns for kept in self._kept.values() for ns, _ in kept)
        else:
            lo = hi = 0
        total = sum(counts.values())
        metadata = BagMetadata(
            duration_s=(hi - lo) / 1e9 if total else 0.0,
            start_s=lo / 1e9 if total else 0.0,
            message_count=total,
            topic_counts=counts,
            topic_types=types,
        )
        return BagData(path=self.path, topics=topics, metadata=metadata, skipped=tuple(skipped))

    @property
    def closed(self) -> bool:
        """True once :meth:`close` has run."""
        return self._writer is None

    @property
    def mcap_path(self) -> Path:
        """Path of the .mcap file inside the bag directory."""
        return self.path / f"{self.path.name}.mcap"

    # --- internals -------------------------------------------------------------------------
    def _abort(self) -> None:
        writer, self._writer = self._writer, None
        self._appender = None
        if writer is not None:
            writer.abort()

    def _lookup(self, topic_name: str) -> tuple[TopicSpec, Connection]:
        try:
            return self._topics[topic_name]
        except KeyError:
            msg = f"topic {topic_name!r} is not recorded by this bag; it has: {list(self._topics)}"
            raise KeyError(msg) from None

    def _target(self, spec: TopicSpec, msgtype: str) -> tuple[Connection, PlanarCodec]:
        known, conn = self._lookup(spec.name)
        if known.msg_type != msgtype:
            msg = f"{spec.name} carries {known.msg_type}, not {msgtype}"
            raise TypeError(msg)
        return conn, self._codecs[spec.name]

    def _write_planar(
        self, spec: TopicSpec, msgtype: str, t: float, a: float, b: float, c: float
    ) -> None:
        """Write the message of ``spec`` at ``t`` [s] with planar values a, b, c (checked).

        The bytes are those of the nodes' codec (:class:`~fish_msgs_py.cdr.PlanarCodec`), so
        this and :meth:`write_raw` of a node's message store the same bytes.
        """
        conn, codec = self._target(spec, msgtype)
        if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
            _refuse_non_finite(spec, COLUMNS[msgtype][1:], (a, b, c))
        ns = _stamp_ns(spec, t)
        self._write(conn, ns, codec.pack(ns, a, b, c))

    def write_planar_step(
        self, t: float, rows: Iterable[tuple[TopicSpec, float, float, float]]
    ) -> None:
        """Write one message per row ``(spec, a, b, c)``, all stamped ``t`` [s].

        The same messages as the typed writers (``write_pose`` for a PoseStamped spec, ...)
        called row by row, checked the same way; one call per control step of the core loop.

        Raises:
            KeyError: a spec is not recorded by this bag.
            NonFiniteError: a value of a row is not finite (the rows before it are written).
        """
        if self._writer is None:
            msg = f"bag {self.path} is closed"
            raise RuntimeError(msg)
        ns = -1  # the stamp, converted (and checked) at the first row
        sec = nanosec = 0
        routes = self._routes
        isfinite = math.isfinite
        conns: list[Connection] = []
        done: list[tuple[int, bytes]] = []  # (channel id, data) of each row, in order
        try:
            for spec, a, b, c in rows:
                route = routes.get(spec.name)
                if route is None or route[0] != spec.msg_type:
                    conn, codec = self._target(spec, spec.msg_type)  # raises, naming the topic
                    route = (spec.msg_type, conn, codec.pack_split)
                if not (isfinite(a) and isfinite(b) and isfinite(c)):
                    _refuse_non_finite(spec, COLUMNS[spec.msg_type][1:], (a, b, c))
                if ns < 0:
                    ns = _stamp_ns(spec, t)
                    sec, nanosec = divmod(ns, NS_PER_S)
                conn = route[1]
                conns.append(conn)
                done.append((conn.id, route[2](sec, nanosec, a, b, c)))
        finally:  # the rows before a refused one are written
            self._write_step(ns, conns, done)

    def write_planar_values(
        self, t: float, specs: tuple[TopicSpec, ...], values: Sequence[float]
    ) -> None:
        """:meth:`write_planar_step` with the rows flattened, one step of the core loop.

        Row i is ``specs[i]`` with ``values[3 i : 3 i + 3]``. The same messages, checks and
        errors; the per-topic work (connection, codec, kept list) is looked up once per
        ``specs`` tuple and the values are checked in one pass.

        Raises:
            ValueError: ``values`` does not hold three numbers per spec.
            KeyError, TypeError, NonFiniteError: as :meth:`write_planar_step`.
        """
        if len(values) != 3 * len(specs):
            msg = f"{len(values)} values for {len(specs)} topics (3 per topic expected)"
            raise ValueError(msg)
        plan = self._plans.get(id(specs))
        if plan is None or plan[0] is not specs:
            plan = self._plan(specs)
        if self._writer is None or not specs or not all(map(math.isfinite, values)):
            it = iter(values)  # the row-by-row writer names the refused value (and the topic)
            self.write_planar_step(
                t, [(spec, a, b, c) for spec, a, b, c in zip(specs, it, it, it)]
            )
            return
        ns = _stamp_ns(specs[0], t)
        sec, nanosec = divmod(ns, NS_PER_S)
        it = iter(values)
        done = [
            (cid, pack(sec, nanosec, a, b, c))
            for (cid, pack, _), a, b, c in zip(plan[1], it, it, it)
        ]
        conns = plan[2]
        if self._appender is not None:
            self._appender.append_step(ns, done)
        else:
            for conn, (_, data) in zip(conns, done):
                self._writer.write(conn, ns, data)
        tap = self.tap
        if self._kept is not None:
            for (_, _, kept), (_, data) in zip(plan[1], done):
                kept.append((ns, data))
        if tap is not None:  # hook (issue 15): the live view gets the same bytes
            for conn, (_, data) in zip(conns, done):
                tap(conn.topic, ns, data)
        self.message_count += len(done)
        if (
            self._flush_interval_s is not None
            and time.monotonic() - self._last_flush >= self._flush_interval_s
        ):
            self.flush()

    def _plan(self, specs: tuple[TopicSpec, ...]) -> tuple[Any, ...]:
        """(specs, [(channel id, pack_split, kept list)], [connection]) of a specs tuple.

        Raises:
            KeyError, TypeError: a spec is not recorded by this bag, or not with its type.
        """
        entries = []
        conns = []
        for spec in specs:
            conn, codec = self._target(spec, spec.msg_type)
            kept = self._kept[conn.topic] if self._kept is not None else []
            entries.append((conn.id, codec.pack_split, kept))
            conns.append(conn)
        plan = (specs, entries, conns)
        self._plans[id(specs)] = plan  # the tuple itself is kept in the plan: its id stays its
        return plan

    def _write_step(self, ns: int, conns: list[Connection], done: list[tuple[int, bytes]]) -> None:
        """:meth:`_write` of every row of one step, all at log time ``ns``.

        ``done`` holds (channel id, data) of each row, ``conns`` its connection.
        """
        if not done:
            return
        if self._appender is not None:
            self._appender.append_step(ns, done)
        else:
            assert self._writer is not None
            for conn, (_, data) in zip(conns, done):
                self._writer.write(conn, ns, data)
        kept = self._kept
        tap = self.tap
        if kept is not None or tap is not None:
            for conn, (_, data) in zip(conns, done):
                if kept is not None:
                    kept[conn.topic].append((ns, data))
                if tap is not None:  # hook (issue 15): the live view gets the same bytes
                    tap(conn.topic, ns, data)
        self.message_count += len(done)
        if (
            self._flush_interval_s is not None
            and time.monotonic() - self._last_flush >= self._flush_interval_s
        ):
            self.flush()

    def _write(self, conn: Connection, ns: int, data: bytes | memoryview) -> None:
        if self._writer is None:
            msg = f"bag {self.path} is closed"
            raise RuntimeError(msg)
        if self._appender is not None:
            self._appender.append(conn.id, ns, data)
        else:
            self._writer.write(conn, ns, data)
        if self._kept is not None:
            self._kept[conn.topic].append((ns, data))
        if self.tap is not None:  # hook (issue 15): the live view gets the same bytes
            self.tap(conn.topic, ns, data)
        self.message_count += 1
        if (
            self._flush_interval_s is not None
            and time.monotonic() - self._last_flush >= self._flush_interval_s
        ):
            self.flush()

    def _storage(self) -> Any:
        if self._writer is None:
            msg = f"bag {self.path} is closed"
            raise RuntimeError(msg)
        storage = self._writer.storage
        if not all(hasattr(storage, a) for a in ("close_chunk", "chunk", "bio")):
            msg = "this rosbags version's MCAP writer has no close_chunk(); flush unsupported"
            raise RuntimeError(msg)
        return storage


# --- reading ---------------------------------------------------------------------------------
def _is_utf8(raw: bytes) -> bool:
    try:
        raw.decode("utf-8")
    except UnicodeDecodeError:
        return False
    return True


@functools.cache
def _all_floats_codec(msg_type: str) -> StampedCodec | None:
    """A codec returning every float64 field of ``msg_type`` (None: not header + floats)."""
    try:
        return StampedCodec(msg_type, "", skip=())
    except ValueError:
        return None


def _check_cdr(store: Typestore, spec: TopicSpec, cdr: bytes | memoryview) -> None:
    """Deserialize ``cdr`` as ``spec.msg_type`` and refuse non-finite floats.

    Header-and-float64 types take a fast path (issue 13: rosbags' deserializer was a fifth of
    the recorder's CPU in a graph run, ~30 000 messages): the nodes' codec locates the fields
    (length and encapsulation checked), the frame_id must be NUL-terminated UTF-8 and the
    message end within the CDR padding; a message that passes all that is what rosbags
    decodes, so only the finite check remains. Anything else goes through rosbags, whose
    verdict stands.
    """
    codec = _all_floats_codec(spec.msg_type)
    if codec is not None:
        buf = bytes(cdr)
        try:
            order, _ns, off = codec.locate(buf)
        except ValueError:
            order = ""
        if order:
            (length,) = struct.unpack_from(order + "I", buf, 12)
            name = buf[16 : 16 + length]
            end = off + 8 * codec.n_floats
            if (
                buf[0] == 0
                and buf[1] in (0, 1)  # CDR_BE / CDR_LE, what rosbags reads
                and length >= 1
                and name[-1:] == b"\x00"
                and b"\x00" not in name[:-1]
                and _is_utf8(name[:-1])
                and end <= len(buf) <= end + 3
            ):
                values = codec.floats_at(buf, order, off)
                _refuse_non_finite(spec, codec.layout.floats, values)
                return
    try:
        msg = store.deserialize_cdr(cdr, spec.msg_type)
    except Exception as exc:  # rosbags SerdeError and friends
        text = f"{spec.name}: bytes do not decode as {spec.msg_type}: {exc}"
        raise ValueError(text) from exc
    layout = layout_of(spec.msg_type)
    _refuse_non_finite(spec, layout.floats, get_fields(msg, layout.floats))


@dataclass(frozen=True)
class BagMetadata:
    """Summary of a bag.

    Attributes:
        duration_s: time between the first and the last log time [s].
        start_s: first log time [s since run start].
        message_count: messages in the bag (all topics, also skipped ones).
        topic_counts: messages per topic.
        topic_types: message type per topic.
    """

    duration_s: float
    start_s: float
    message_count: int
    topic_counts: dict[str, int]
    topic_types: dict[str, str]


@dataclass(frozen=True)
class BagData:
    """Contents of a bag as numpy columns.

    Attributes:
        path: the bag directory.
        topics: ``topic -> column -> float64 array`` with the columns of :data:`COLUMNS`
            (``t`` = header stamp [s], or the clock time for /clock); topics without messages
            in the bag are absent.
        metadata: :class:`BagMetadata`.
        skipped: one warning line per topic that was not converted (unknown message type).
    """

    path: Path
    topics: dict[str, dict[str, np.ndarray]]
    metadata: BagMetadata
    skipped: tuple[str, ...] = field(default=())

    def has(self, topic: str) -> bool:
        """True if the bag holds converted messages of ``topic``."""
        return topic in self.topics

    def __getitem__(self, topic: str) -> dict[str, np.ndarray]:
        """Columns of ``topic`` (KeyError naming the topics present if absent)."""
        try:
            return self.topics[topic]
        except KeyError:
            msg = f"bag {self.path} has no topic {topic!r}; it has: {sorted(self.topics)}"
            raise KeyError(msg) from None


def _cdr_reader(msg_type: str) -> Callable[[bytes | memoryview], tuple[float, ...]]:
    """(stamp [s], planar values...) of a message's CDR bytes, as :func:`read_bag` stores it.

    Header-and-float64 types are decoded by the nodes' codec (fish_msgs_py.cdr, any frame_id
    and byte order) and their layout's ``decode``: the values rosbags' deserializer and
    ``layout.read`` give, at a tenth of the cost (tests/unit/test_bag.py compares them).
    Other types go through rosbags' typestore.
    """
    layout = LAYOUTS[msg_type]
    try:
        codec = StampedCodec(msg_type, "", skip=layout.constants)
    except ValueError:  # not a header and float64 fields (e.g. Clock): rosbags
        deserialize = typestore().deserialize_cdr

        def by_typestore(raw: bytes | memoryview) -> tuple[float, ...]:
            msg = deserialize(raw, msg_type)
            return (layout.stamp_ns(msg) / 1e9, *layout.read(msg))

        return by_typestore
    decode = layout.decode

    def by_codec(raw: bytes | memoryview) -> tuple[float, ...]:
        ns, carried = codec.unpack(bytes(raw))
        return (ns / 1e9, *decode(carried))

    return by_codec


@functools.cache
def _table_codec(msg_type: str) -> StampedCodec | None:
    """The codec of :func:`_cdr_reader` (carried fields only), or None for other types."""
    try:
        return StampedCodec(msg_type, "", skip=LAYOUTS[msg_type].constants)
    except ValueError:
        return None


def _uniform_table(msg_type: str, raws: Sequence[bytes | memoryview]) -> np.ndarray | None:
    """:func:`_cdr_reader` of every message at once, or None to decode one by one.

    Applies when every message is little-endian CDR of one length with the same frame_id
    (what one writer of one topic sends: a core bag, a graph node): then the stamps and the
    float64 fields are columns of one ``np.frombuffer`` view, and the stamp column is
    ``ns / 1e9`` as in the per-message reader. Planar values the layout takes from one field
    are those columns; the others (a pose's yaw from its quaternion) go through the layout's
    own decoder row by row, so every value equals the per-message reader's bit for bit
    (``tests/unit/test_bag.py``). A read-back of a 95 s run decoded 104 500 messages one by
    one, a tenth of a campaign run (issue 13).
    """
    codec = _table_codec(msg_type)
    if codec is None or not raws:
        return None
    first = bytes(raws[0])
    if first[:2] != b"\x00\x01":
        return None
    try:
        _order, _ns, off = codec.locate(first)
    except ValueError:
        return None
    size, n = len(first), len(raws)
    blob = b"".join(raws)
    if len(blob) != size * n:
        return None
    rows = np.frombuffer(blob, dtype=np.uint8).reshape(n, size)
    if not (rows[:, 0:4] == rows[0, 0:4]).all() or not (rows[:, 12:off] == rows[0, 12:off]).all():
        return None  # another encapsulation or frame_id somewhere: one by one
    layout = LAYOUTS[msg_type]
    floats = layout.floats
    index = {path: i for i, path in enumerate(floats)}
    carried = [path for path in floats if path not in layout.constants]
    sec = rows[:, 4:8].copy().view("<i4")[:, 0].astype(np.int64)
    nanosec = rows[:, 8:12].copy().view("<u4")[:, 0].astype(np.int64)
    values = rows[:, off : off + 8 * len(floats)].copy().view("<f8")
    columns = [values[:, index[path]] for path in carried]  # the carried fields, in order
    out = np.empty((n, 1 + len(layout.decoders)))
    out[:, 0] = (sec * NS_PER_S + nanosec) / 1e9
    for j, decode in enumerate(layout.decoders):
        if isinstance(decode, itemgetter):
            out[:, 1 + j] = decode(columns)
        else:
            table = np.column_stack(columns).tolist()
            out[:, 1 + j] = [decode(row) for row in table]
    return out


def _decode_table(msg_type: str, raws: Sequence[bytes | memoryview]) -> np.ndarray:
    """(n, columns) table of the messages of one topic (:data:`COLUMNS` of ``msg_type``)."""
    table = _uniform_table(msg_type, raws)
    if table is None:
        read = _cdr_reader(msg_type)
        table = np.array([read(raw) for raw in raws], dtype=np.float64)
    return table.reshape(len(raws), len(COLUMNS[msg_type]))


def read_bag(path: str | Path) -> BagData:
    """Read a rosbag2 bag (directory) into per-topic numpy columns.

    Topics of the types in :data:`COLUMNS` are converted; other types are listed in
    ``skipped``. Messages keep the order of the bag (log time).

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ValueError: the bag cannot be opened (e.g. metadata.yaml missing after a kill; use
            :func:`recover_bag`).
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(errno.ENOENT, "no such bag", str(path))
    raws: dict[str, list[bytes | memoryview]] = {}
    skipped: list[str] = []
    try:
        reader_cm = Reader(path)
        reader_cm.open()
    except Exception as exc:
        msg = f"cannot open bag {path}: {exc} (a killed recording needs recover_bag first)"
        raise ValueError(msg) from exc
    try:
        counts: dict[str, int] = {}
        types: dict[str, str] = {}
        wanted: list[Connection] = []
        for conn in reader_cm.connections:
            counts[conn.topic] = counts.get(conn.topic, 0) + conn.msgcount
            types[conn.topic] = conn.msgtype
            if conn.msgtype in COLUMNS:
                wanted.append(conn)
            else:
                skipped.append(
                    f"{conn.topic}: message type {conn.msgtype} has no column layout; skipped"
                )
        for conn, _log_ns, raw in reader_cm.messages(connections=wanted):
            raws.setdefault(conn.topic, []).append(raw)
        metadata = BagMetadata(
            # rosbags reports end - start + 1 ns; the bag's own duration is last - first
            duration_s=(reader_cm.duration - 1) / 1e9 if reader_cm.message_count else 0.0,
            start_s=reader_cm.start_time / 1e9 if reader_cm.message_count else 0.0,
            message_count=reader_cm.message_count,
            topic_counts=counts,
            topic_types=types,
        )
    finally:
        reader_cm.close()

    topics: dict[str, dict[str, np.ndarray]] = {}
    for topic, topic_raws in raws.items():
        names = COLUMNS[types[topic]]
        table = _decode_table(types[topic], topic_raws)
        topics[topic] = {name: table[:, i].copy() for i, name in enumerate(names)}
    return BagData(path=path, topics=topics, metadata=metadata, skipped=tuple(skipped))


def _channel_qos(metadata: dict[str, str]) -> list[Qos]:
    """offered_qos_profiles stored in an MCAP channel's metadata (empty if unreadable)."""
    from rosbags.rosbag2.metadata import parse_qos

    try:
        return parse_qos(metadata.get("offered_qos_profiles", ""))
    except Exception:  # QoS metadata is informative only
        return []


def recover_bag(src: str | Path, dst: str | Path) -> int:
    """Rewrite the readable part of a killed recording ``src`` into a complete bag ``dst``.

    A recorder killed by SIGKILL leaves a .mcap without summary and no metadata.yaml, which
    neither rosbags nor mcap's indexed readers open. This reads it front to back with mcap's
    NonSeekingReader, stops at the first incomplete record and writes every complete message
    (same topics, types, QoS metadata, log times and bytes) into ``dst``.

    Returns:
        number of messages recovered.

    Raises:
        FileNotFoundError: ``src`` holds no .mcap file.
        FileExistsError: ``dst`` exists.
    """
    from mcap.exceptions import McapError
    from mcap.reader import NonSeekingReader

    src, dst = Path(src), Path(dst)
    mcaps = sorted(src.glob("*.mcap")) if src.is_dir() else [src]
    if not mcaps or not mcaps[0].is_file():
        raise FileNotFoundError(errno.ENOENT, "no .mcap file in bag", str(src))
    if dst.exists():
        raise FileExistsError(errno.EEXIST, "bag path exists, not overwriting", str(dst))
    store = typestore()
    count = 0
    writer = Writer(dst, version=_BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    try:
        conns: dict[int, Connection] = {}
        with mcaps[0].open("rb") as stream:
            try:
                for schema, channel, message in NonSeekingReader(stream).iter_messages(
                    log_time_order=False
                ):
                    if schema is None or schema.name not in store.types:
                        continue  # not a ROS 2 type rosbags knows: the fish never records one
                    conn = conns.get(channel.id)
                    if conn is None:
                        conn = writer.add_connection(
                            channel.topic,
                            schema.name,
                            typestore=store,
                            serialization_format=channel.message_encoding,
                            offered_qos_profiles=_channel_qos(channel.metadata),
                        )
                        conns[channel.id] = conn
                    writer.write(conn, message.log_time, message.data)
                    count += 1
            except (McapError, EOFError, ValueError, OSError):
                pass  # the killed tail: everything before it is kept
    finally:
        writer.close()
    return count


@dataclass(frozen=True)
class BagStatus:
    """What a bag directory holds (``fish-bag info``).

    Attributes:
        path: the directory.
        complete: metadata.yaml is there and rosbags opens the bag.
        crashed: no metadata.yaml but a .mcap: a recording killed outright (recoverable).
        topic_counts: messages per topic (of the readable part, for a crashed bag).
        start_s, end_s: first and last log time [s] (None if there is no message).
        problem: why the bag is not complete ("" if it is).
    """

    path: Path
    complete: bool
    crashed: bool
    topic_counts: dict[str, int]
    start_s: float | None
    end_s: float | None
    problem: str = ""


def _scan_mcap(mcap: Path) -> tuple[dict[str, int], int | None, int | None]:
    """Topic counts and first/last log time [ns] of the readable part of an MCAP file."""
    from mcap.exceptions import McapError
    from mcap.reader import NonSeekingReader

    counts: dict[str, int] = {}
    first = last = None
    with mcap.open("rb") as stream:
        try:
            for _, channel, message in NonSeekingReader(stream).iter_messages(
                log_time_order=False
            ):
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
                first = message.log_time if first is None else min(first, message.log_time)
                last = message.log_time if last is None else max(last, message.log_time)
        except (McapError, EOFError, ValueError, OSError):
            pass  # the killed tail
    return counts, first, last


def bag_status(path: str | Path) -> BagStatus:
    """Inspect bag directory ``path``: complete, crashed (recoverable) or not a bag.

    Raises:
        FileNotFoundError: ``path`` is not a directory holding a bag (.mcap or metadata.yaml).
    """
    path = Path(path)
    mcaps = sorted(path.glob("*.mcap")) if path.is_dir() else []
    meta = path / "metadata.yaml"
    if not path.is_dir() or (not mcaps and not meta.is_file()):
        raise FileNotFoundError(errno.ENOENT, "not a bag directory (no .mcap file)", str(path))
    if meta.is_file():
        try:
            with Reader(path) as reader:
                counts = {c.topic: c.msgcount for c in reader.connections}
                has = reader.message_count > 0
                start = reader.start_time / 1e9 if has else None
                end = reader.end_time / 1e9 if has else None
            return BagStatus(path, True, False, counts, start, end)
        except Exception as exc:  # noqa: BLE001 - reported, not raised: that is the question
            problem = f"metadata.yaml is there but the bag does not open: {exc}"
            return BagStatus(path, False, False, {}, None, None, problem)
    counts, first, last = _scan_mcap(mcaps[0])
    return BagStatus(
        path,
        False,
        True,
        counts,
        None if first is None else first / 1e9,
        None if last is None else last / 1e9,
        "no metadata.yaml: the recording was killed (fish-bag recover makes it readable)",
    )


def recover_in_place(path: str | Path) -> int:
    """Repair a crashed bag directory in place; returns the messages recovered.

    The readable part is rewritten by :func:`recover_bag` into a complete bag (metadata.yaml
    and an indexed .mcap with the same name); the original file is kept beside it as
    ``<name>.mcap.crashed``. Other files of the directory (ros_params.yaml ...) stay.

    Raises:
        FileNotFoundError: not a bag directory.
        FileExistsError: the bag is complete already (nothing to do).
    """
    path = Path(path)
    status = bag_status(path)
    if not status.crashed:
        raise FileExistsError(errno.EEXIST, "the bag is complete, not recovering", str(path))
    staging = path.parent / f".{path.name}.recover"
    if staging.exists():
        shutil.rmtree(staging)
    staging.mkdir()
    try:
        dst = staging / path.name
        count = recover_bag(path, dst)
        for old in sorted(path.glob("*.mcap")):
            old.rename(old.with_name(old.name + ".crashed"))
        for f in dst.iterdir():
            f.rename(path / f.name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return count


def restamp_cdr(raw: bytes | memoryview, ns: int) -> bytes:
    """CDR bytes of a stamped message with its header stamp replaced by ``ns`` [ns, >= 0].

    The recorder writes a real-time run relative to the graph's time origin (docs/safety.md,
    time base); everything but the stamp stays byte for byte.

    Raises:
        ValueError: ``ns`` < 0, or the bytes are too short or of unknown encapsulation.
    """
    if ns < 0:
        raise ValueError(f"stamp {ns} ns must be >= 0 (a message before the time origin)")
    buf = bytearray(raw)
    if len(buf) < 12 or buf[1] not in (0, 1):
        raise ValueError(f"not a stamped CDR message ({len(buf)} bytes)")
    sec, nanosec = divmod(ns, NS_PER_S)
    struct.pack_into("<iI" if buf[1] == 1 else ">iI", buf, 4, sec, nanosec)
    return bytes(buf)


def default_out_dir(scenario_name: str, root: Path | None = None) -> Path:
    """bags/<date-time>_<scenario>/ (never an existing directory)."""
    root = root or Path("bags")
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    out = root / f"{stamp}_{scenario_name}"
    k = 1
    while out.exists():
        out = root / f"{stamp}_{scenario_name}_{k}"
        k += 1
    return out
