"""Field layout of every message type of the contract, declared once (no ROS imports).

A :class:`MessageLayout` lists the fields of a message's CDR body in declaration order, each as
a dotted path from the message (``pose.position.x``) with its CDR type, and says which fields
carry the three planar values ``(a, b, c)`` a topic holds (the columns of a bag) and which are
constant (``0.0`` whenever the fish writes the message). Three readers build on it:

- :mod:`fish_msgs_py.cdr`: the raw codecs of the nodes (one ``struct`` format per topic);
- :mod:`fish_system.bag`: the bag's columns, its typed writers and its reader;
- :mod:`fish_nodes.msgs`: rclpy messages <-> planar values (``setattr`` along the paths).

So a bag written from the core loop and a bag recorded from the node graph hold the same bytes
by construction. The planar values (bag columns in brackets; README, "Topics"):

- PoseStamped: position.x [x, m], position.y [y, m], orientation [psi, rad]; position.z = 0.
- TwistStamped: linear.x [vx, m/s], linear.y [vy, m/s], angular.z [wz, rad/s]; linear.z,
  angular.x, angular.y = 0.
- WrenchStamped: force.x [fx, N], force.y [fy, N], torque.z [tz, N m]; force.z, torque.x,
  torque.y = 0.
- Vector3Stamped: vector.x, vector.y, vector.z [x, y, z; the fin's f in Hz, delta0 and deltaA
  in rad]; no constant.

The yaw ``psi`` [rad] is the quaternion ``(0, 0, sin(psi/2), cos(psi/2))`` on the wire
(:func:`~fish_msgs_py.convert.yaw_to_quaternion`); read back, any quaternion gives its ZYX yaw
in ``[-pi, pi]`` (:func:`~fish_msgs_py.convert.quaternion_to_yaw`). ``rosgraph_msgs/Clock``
carries only its time and has no planar values.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cache
from operator import attrgetter, itemgetter
from typing import Any, Final, Literal

from fish_msgs_py.convert import NS_PER_S, quaternion_to_yaw, yaw_to_quaternion
from fish_msgs_py.topics import (
    CLOCK_MSG,
    POSE_STAMPED,
    TWIST_STAMPED,
    VECTOR3_STAMPED,
    WRENCH_STAMPED,
)

#: CDR types of the fields (``string`` is a uint32 length, the bytes and a NUL).
Dtype = Literal["int32", "uint32", "string", "float64"]
#: How a planar value sits in its fields: ``float`` one float64 field holds it; ``yaw`` a
#: yaw angle [rad] as a quaternion ``(x, y, z, w)`` about z in four float64 fields.
Encoding = Literal["float", "yaw"]
#: The encodings but ``float``: encoding -> (value -> field values, field values -> value).
CODINGS: Final[dict[str, tuple[Callable[[float], tuple[float, ...]], Callable[..., float]]]] = {
    "yaw": (yaw_to_quaternion, quaternion_to_yaw),
}
#: float64 fields each encoding takes.
_N_FIELDS: Final[dict[str, int]] = {"float": 1, "yaw": 4}
#: Field values of one planar value (None: the value is its one field, as it is).
Encoder = Callable[[float], tuple[float, ...]] | None
#: One planar value of the values of a layout's carried fields (in declaration order).
Decoder = Callable[[Sequence[float]], float]


@dataclass(frozen=True)
class Field:
    """One field of a message's CDR body.

    Attributes:
        path: dotted attribute path from the message, e.g. ``pose.position.x``.
        dtype: its CDR type.
    """

    path: str
    dtype: Dtype


@dataclass(frozen=True)
class PlanarValue:
    """One of the three planar values ``(a, b, c)`` of a message and the fields carrying it.

    Attributes:
        column: its column in a bag (:data:`fish_system.bag.COLUMNS`), e.g. ``psi``.
        label: its name in error messages, e.g. ``position.x`` or ``yaw``.
        paths: the float64 fields that carry it, in declaration order.
        encoding: how those fields hold it (:data:`Encoding`).
    """

    column: str
    label: str
    paths: tuple[str, ...]
    encoding: Encoding = "float"

    def __post_init__(self) -> None:
        """Reject a number of fields that does not fit the encoding."""
        wanted = _N_FIELDS[self.encoding]
        if len(self.paths) != wanted:
            msg = f"{self.column}: encoding {self.encoding!r} takes {wanted} fields: {self.paths}"
            raise ValueError(msg)


@dataclass(frozen=True)
class MessageLayout:
    """The fields of one message type and where its planar values sit.

    Attributes:
        msg_type: ROS 2 interface name, e.g. ``geometry_msgs/msg/PoseStamped``.
        fields: every field of the CDR body in declaration order.
        planar: the values ``(a, b, c)`` in column order, or ``()`` (Clock).
        stamp: path of the ``builtin_interfaces/Time`` holding the message's time.
        floats: (derived) paths of every float64 field, in declaration order.
        carried: (derived) paths of the float64 fields carrying the planar values.
        constants: (derived) paths of the other float64 fields (written as 0.0).
        frame_id: (derived) path of the ``frame_id`` string, or None (no header).
        columns: (derived) bag columns: ``t`` (the stamp [s]), then one per planar value.
        body: (derived) the field after the header, e.g. ``pose``: names values in messages.
        encoders: (derived) per planar value, its value -> its fields' values, or None for
            a value that is its one field.
        decoders: (derived) per planar value, the values of all :attr:`carried` fields -> the
            value (``itemgetter`` of its one field for a ``float``); a codec unpacks the
            carried fields once and applies these.

    Raises:
        ValueError: a path twice, a stamp without int32 ``sec`` and uint32 ``nanosec``, a
            planar value on a field that is not float64 (or on one field twice), or planar
            values out of the fields' order.
    """

    msg_type: str
    fields: tuple[Field, ...]
    planar: tuple[PlanarValue, ...] = ()
    stamp: str = "header.stamp"
    floats: tuple[str, ...] = field(init=False, repr=False, compare=False)
    carried: tuple[str, ...] = field(init=False, repr=False, compare=False)
    constants: tuple[str, ...] = field(init=False, repr=False, compare=False)
    frame_id: str | None = field(init=False, repr=False, compare=False)
    columns: tuple[str, ...] = field(init=False, repr=False, compare=False)
    body: str = field(init=False, repr=False, compare=False)
    encoders: tuple[Encoder, ...] = field(init=False, repr=False, compare=False)
    decoders: tuple[Decoder, ...] = field(init=False, repr=False, compare=False)
    _get_carried: Callable[[Any], tuple[Any, ...]] = field(init=False, repr=False, compare=False)
    _get_stamp: Callable[[Any], Any] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        """Check the layout against the rules every codec relies on; derive the rest."""
        dtypes = {f.path: f.dtype for f in self.fields}
        if len(dtypes) != len(self.fields):
            msg = f"{self.msg_type}: a field path appears twice in {self.fields}"
            raise ValueError(msg)
        stamp = (dtypes.get(f"{self.stamp}.sec"), dtypes.get(f"{self.stamp}.nanosec"))
        if stamp != ("int32", "uint32"):
            msg = f"{self.msg_type}: stamp {self.stamp!r} needs int32 .sec and uint32 .nanosec"
            raise ValueError(msg)
        floats = tuple(f.path for f in self.fields if f.dtype == "float64")
        carried = tuple(path for value in self.planar for path in value.paths)
        if not set(carried) <= set(floats) or len(set(carried)) != len(carried):
            msg = f"{self.msg_type}: planar values {carried} must be distinct float64 fields"
            raise ValueError(msg)
        if carried != tuple(path for path in floats if path in carried):
            msg = f"{self.msg_type}: planar values {carried} must follow the fields' order"
            raise ValueError(msg)
        encoders, decoders = _coders(self.planar)
        derived = {
            "floats": floats,
            "carried": carried,
            "constants": tuple(path for path in floats if path not in carried),
            "frame_id": next((f.path for f in self.fields if f.dtype == "string"), None),
            "columns": ("t", *(value.column for value in self.planar)),
            "body": floats[0].split(".")[0] if floats else self.stamp,
            "encoders": encoders,
            "decoders": decoders,
            "_get_carried": fields_getter(carried),
            "_get_stamp": attrgetter(self.stamp),
        }
        for name, value in derived.items():
            object.__setattr__(self, name, value)  # frozen: set once, here

    def encode(self, values: Sequence[float]) -> tuple[float, ...]:
        """Values of the :attr:`carried` fields that hold the planar values ``values``.

        Raises:
            ValueError: not one value per planar value.
            NonFiniteError: a non-finite yaw (no quaternion).
        """
        if len(values) != len(self.encoders):
            msg = f"{self.msg_type}: {len(values)} values for {len(self.encoders)} planar values"
            raise ValueError(msg)
        out: list[float] = []
        for encode, value in zip(self.encoders, values, strict=True):
            out.extend((value,) if encode is None else encode(value))
        return tuple(out)

    def decode(self, carried: Sequence[float]) -> tuple[float, ...]:
        """The planar values held by the values of the :attr:`carried` fields.

        Raises:
            NonFiniteError: a quaternion component is not finite (no yaw).
            ValueError: the quaternion is zero (no yaw).
        """
        return tuple([decode(carried) for decode in self.decoders])

    def read(self, msg: Any) -> tuple[float, ...]:
        """Planar values of a message object along the paths (an rclpy or rosbags message).

        Raises:
            NonFiniteError, ValueError: as :meth:`decode`.
        """
        return self.decode(self._get_carried(msg))

    def stamp_ns(self, msg: Any) -> int:
        """Stamp [ns] of a message object: ``sec * 10**9 + nanosec`` of :attr:`stamp`."""
        stamp = self._get_stamp(msg)
        ns: int = stamp.sec * NS_PER_S + stamp.nanosec
        return ns


def _coders(planar: tuple[PlanarValue, ...]) -> tuple[tuple[Encoder, ...], tuple[Decoder, ...]]:
    """Encoder and decoder of each planar value, from its encoding and its fields' position."""
    encoders: list[Encoder] = []
    decoders: list[Decoder] = []
    start = 0
    for value in planar:
        stop = start + len(value.paths)
        if value.encoding == "float":
            encoders.append(None)
            decoders.append(itemgetter(start))
        else:
            encode, decode = CODINGS[value.encoding]
            encoders.append(encode)
            decoders.append(_sliced(decode, start, stop))
        start = stop
    return tuple(encoders), tuple(decoders)


def _sliced(decode: Callable[..., float], start: int, stop: int) -> Decoder:
    """``decode`` applied to the field values ``v[start:stop]``."""
    return lambda v: decode(*v[start:stop])


def fields_getter(paths: Sequence[str]) -> Callable[[Any], tuple[Any, ...]]:
    """A function of a message object giving the values at ``paths`` (``getattr`` along each).

    Works on any object with those attributes: rclpy messages, rosbags messages.
    """
    if len(paths) > 1:
        return attrgetter(*paths)
    if paths:
        one = attrgetter(paths[0])
        return lambda msg: (one(msg),)
    return lambda msg: ()


@cache
def _cached_getter(paths: tuple[str, ...]) -> Callable[[Any], tuple[Any, ...]]:
    return fields_getter(paths)


def get_fields(msg: Any, paths: tuple[str, ...]) -> tuple[Any, ...]:
    """Values of the fields at ``paths`` of a message object (getters cached per ``paths``)."""
    return _cached_getter(paths)(msg)


def set_field(msg: Any, path: str, value: Any) -> None:
    """Set the field at ``path`` of a message object (``setattr`` at the end of the path)."""
    parent, _, name = path.rpartition(".")
    setattr(get_fields(msg, (parent,))[0] if parent else msg, name, value)


# --- the contract's layouts ----------------------------------------------------------------------
def _float64(*paths: str) -> tuple[Field, ...]:
    return tuple(Field(path, "float64") for path in paths)


def _axes(prefix: str, axes: str = "xyz") -> tuple[str, ...]:
    return tuple(f"{prefix}.{axis}" for axis in axes)


def _float(column: str, path: str) -> PlanarValue:
    """A planar value held by one float64 field, labelled by its last two path segments."""
    return PlanarValue(column, ".".join(path.split(".")[-2:]), (path,))


#: std_msgs/Header: stamp (builtin_interfaces/Time), frame_id.
_HEADER = (
    Field("header.stamp.sec", "int32"),
    Field("header.stamp.nanosec", "uint32"),
    Field("header.frame_id", "string"),
)


def _vector_pair(
    msg_type: str, body: str, first: str, second: str, columns: tuple[str, str, str]
) -> MessageLayout:
    """Twist / Wrench stamped: two Vector3s; a, b in the first's x, y, c in the second's z."""
    a, b, c = columns
    return MessageLayout(
        msg_type,
        (*_HEADER, *_float64(*_axes(f"{body}.{first}"), *_axes(f"{body}.{second}"))),
        (
            _float(a, f"{body}.{first}.x"),
            _float(b, f"{body}.{first}.y"),
            _float(c, f"{body}.{second}.z"),
        ),
    )


POSE_LAYOUT = MessageLayout(
    POSE_STAMPED,
    (*_HEADER, *_float64(*_axes("pose.position"), *_axes("pose.orientation", "xyzw"))),
    (
        _float("x", "pose.position.x"),
        _float("y", "pose.position.y"),
        PlanarValue("psi", "yaw", _axes("pose.orientation", "xyzw"), "yaw"),
    ),
)
TWIST_LAYOUT = _vector_pair(TWIST_STAMPED, "twist", "linear", "angular", ("vx", "vy", "wz"))
WRENCH_LAYOUT = _vector_pair(WRENCH_STAMPED, "wrench", "force", "torque", ("fx", "fy", "tz"))
VECTOR3_LAYOUT = MessageLayout(
    VECTOR3_STAMPED,
    (*_HEADER, *_float64(*_axes("vector"))),
    tuple(_float(axis, f"vector.{axis}") for axis in "xyz"),
)
CLOCK_LAYOUT = MessageLayout(
    CLOCK_MSG,
    (Field("clock.sec", "int32"), Field("clock.nanosec", "uint32")),
    stamp="clock",
)

#: Layout of every message type of the contract.
LAYOUTS: dict[str, MessageLayout] = {
    layout.msg_type: layout
    for layout in (POSE_LAYOUT, TWIST_LAYOUT, WRENCH_LAYOUT, VECTOR3_LAYOUT, CLOCK_LAYOUT)
}


def layout_of(msg_type: str) -> MessageLayout:
    """The layout of message type ``msg_type``.

    Raises:
        ValueError: the type is not part of the contract; the message lists the known ones.
    """
    try:
        return LAYOUTS[msg_type]
    except KeyError:
        msg = f"no field layout for {msg_type!r}; known: {list(LAYOUTS)}"
        raise ValueError(msg) from None
