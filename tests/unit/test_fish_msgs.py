"""Topic contract (fish_msgs_py.topics) and ROS-free conversions (fish_msgs_py.convert)."""

from __future__ import annotations

import ast
import dataclasses
import math
import types
from importlib import resources

import numpy as np
import pytest

import fish_msgs_py
from fish_msgs_py import convert, topics
from fish_msgs_py.convert import (
    check_finite,
    ns_from_seconds,
    quaternion_to_yaw,
    seconds_from_stamp,
    stamp_from_seconds,
    yaw_to_quaternion,
)
from fish_msgs_py.errors import NonFiniteError
from fish_msgs_py.layouts import (
    Field,
    MessageLayout,
    PlanarValue,
    get_fields,
    layout_of,
    set_field,
)
from fish_msgs_py.topics import ALL_TOPICS, CLOCK, QosSpec, TopicSpec, topic_by_name

pytestmark = pytest.mark.unit

# constant -> (topic, type, frame_id), the table of the contract
CONTRACT = {
    "POSE": ("/fish/state/pose", "geometry_msgs/msg/PoseStamped", "world"),
    "TWIST": ("/fish/state/twist", "geometry_msgs/msg/TwistStamped", "base_link"),
    "REF_POSE": ("/fish/reference/pose", "geometry_msgs/msg/PoseStamped", "world"),
    "REF_TWIST": ("/fish/reference/twist", "geometry_msgs/msg/TwistStamped", "base_link"),
    "WRENCH": ("/fish/control/wrench", "geometry_msgs/msg/WrenchStamped", "base_link"),
    "FIN": ("/fish/fin/command", "geometry_msgs/msg/Vector3Stamped", "caudal_fin"),
    "DIST_HAT": ("/fish/observer/disturbance", "geometry_msgs/msg/WrenchStamped", "base_link"),
    "CURRENT_HAT": ("/fish/observer/current", "geometry_msgs/msg/TwistStamped", "world"),
    "DIST_TRUE": ("/fish/truth/disturbance", "geometry_msgs/msg/WrenchStamped", "base_link"),
    "CURRENT_TRUE": ("/fish/truth/current", "geometry_msgs/msg/TwistStamped", "world"),
    # issue 9 hook: the guidance's phase and reference clock
    "REF_PHASE": ("/fish/reference/phase", "geometry_msgs/msg/Vector3Stamped", "world"),
}


# --- topics ----------------------------------------------------------------------------------
def test_constants_match_contract_table() -> None:
    for constant, (name, msg_type, frame_id) in CONTRACT.items():
        spec = getattr(topics, constant)
        assert (spec.name, spec.msg_type, spec.frame_id) == (name, msg_type, frame_id), constant
        assert spec.content and spec.units, constant


def test_all_topics_order_and_clock_excluded() -> None:
    assert isinstance(ALL_TOPICS, tuple)
    assert [s.name for s in ALL_TOPICS] == [v[0] for v in CONTRACT.values()]
    assert CLOCK not in ALL_TOPICS
    assert (CLOCK.name, CLOCK.msg_type) == ("/clock", "rosgraph_msgs/msg/Clock")


def test_frames() -> None:
    assert (topics.WORLD, topics.BASE_LINK, topics.CAUDAL_FIN) == (
        "world",
        "base_link",
        "caudal_fin",
    )


def test_all_qos_reliable_volatile_depth_10_writers_1000() -> None:
    for spec in (*ALL_TOPICS, CLOCK):
        assert spec.qos == QosSpec("reliable", "volatile", 10, None, 1000), spec.name
    with pytest.raises(ValueError, match="writer_depth 0 must be an integer >= 1"):
        QosSpec(writer_depth=0)


def test_topic_by_name() -> None:
    for spec in (*ALL_TOPICS, CLOCK):
        assert topic_by_name(spec.name) is spec
    with pytest.raises(KeyError, match="/fish/nope"):
        topic_by_name("/fish/nope")


def test_specs_are_frozen_plain_data() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        topics.POSE.name = "/x"  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        topics.POSE.qos.depth = 1  # type: ignore[misc]
    assert hash(topics.POSE) == hash(dataclasses.replace(topics.POSE))


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"reliability": "sometimes"}, "reliability"),
        ({"durability": "transient_local"}, "durability"),
        ({"depth": 0}, "depth"),
        ({"depth": 1.5}, "depth"),
        ({"deadline_s": 0.0}, "deadline_s"),
        ({"deadline_s": math.inf}, "deadline_s"),
    ],
)
def test_qos_spec_rejects_bad_values(kwargs: dict, word: str) -> None:
    with pytest.raises(ValueError, match=word):
        QosSpec(**kwargs)


def test_topic_spec_rejects_relative_name() -> None:
    with pytest.raises(ValueError, match="fish/state"):
        TopicSpec("fish/state", "geometry_msgs/msg/PoseStamped", "world", QosSpec(), "", "")


def _imported_roots(source: str) -> set[str]:
    """Top-level package names a module's source imports (anywhere, also inside functions)."""
    imported: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            imported |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            imported.add(node.module.split(".")[0])
    return imported


def test_no_module_imports_rclpy_except_nodes() -> None:
    package = resources.files(fish_msgs_py)
    modules = [p for p in package.iterdir() if p.name.endswith(".py")]
    assert len(modules) >= 4
    for module in modules:
        if module.name.endswith("_node.py"):
            continue
        imported = _imported_roots(module.read_text())
        assert not imported & {"rclpy", "geometry_msgs", "rosgraph_msgs", "std_msgs"}, module.name


# --- yaw <-> quaternion ----------------------------------------------------------------------
ANGLES = [*np.linspace(-math.pi, math.pi, 721), -math.pi, math.pi, 0.0, -0.0, 1e-12, -1e-12]


def test_quaternion_round_trip() -> None:
    for psi in ANGLES:
        q = yaw_to_quaternion(psi)
        assert q[0] == 0.0 and q[1] == 0.0
        assert math.isclose(math.hypot(*q), 1.0, rel_tol=0, abs_tol=1e-15), psi
        assert quaternion_to_yaw(*q) == pytest.approx(psi, abs=1e-15), psi


def test_quaternion_round_trip_pi_exact() -> None:
    assert quaternion_to_yaw(*yaw_to_quaternion(math.pi)) == math.pi
    assert quaternion_to_yaw(*yaw_to_quaternion(-math.pi)) == -math.pi


@pytest.mark.parametrize("psi", [1.5 * math.pi, -2.5 * math.pi, 7.0, -100.0])
def test_quaternion_wraps_to_pi(psi: float) -> None:
    wrapped = math.atan2(math.sin(psi), math.cos(psi))
    assert quaternion_to_yaw(*yaw_to_quaternion(psi)) == pytest.approx(wrapped, abs=1e-13)


def test_quaternion_to_yaw_ignores_norm() -> None:
    x, y, z, w = yaw_to_quaternion(0.7)
    assert quaternion_to_yaw(3 * x, 3 * y, 3 * z, 3 * w) == pytest.approx(0.7, abs=1e-15)
    assert quaternion_to_yaw(-x, -y, -z, -w) == pytest.approx(0.7, abs=1e-15)


def test_quaternion_rejects_nan_and_zero() -> None:
    with pytest.raises(NonFiniteError, match="psi"):
        yaw_to_quaternion(math.nan)
    with pytest.raises(NonFiniteError, match="quaternion"):
        quaternion_to_yaw(0.0, 0.0, math.inf, 1.0)
    with pytest.raises(ValueError, match="no orientation"):
        quaternion_to_yaw(0.0, 0.0, 0.0, 0.0)


# --- stamps ----------------------------------------------------------------------------------
def test_stamp_exact() -> None:
    assert stamp_from_seconds(1.23) == (1, 230000000)
    assert stamp_from_seconds(0.0) == (0, 0)
    assert stamp_from_seconds(0.1) == (0, 100000000)
    assert stamp_from_seconds(29.99) == (29, 990000000)
    assert stamp_from_seconds(0.9999999999) == (1, 0)  # rounds up and carries
    assert ns_from_seconds(1.23) == 1_230_000_000
    sec, nanosec = stamp_from_seconds(12.5)
    assert isinstance(sec, int) and isinstance(nanosec, int)


def test_stamp_round_trip_of_control_steps() -> None:
    for k in range(0, 30001, 7):
        t = k / 100
        assert seconds_from_stamp(*stamp_from_seconds(t)) == t


def test_stamp_refuses_negative_and_nan() -> None:
    with pytest.raises(ValueError, match=r"-0\.5"):
        stamp_from_seconds(-0.5)
    with pytest.raises(NonFiniteError, match="nan"):
        stamp_from_seconds(math.nan)
    with pytest.raises(ValueError, match="int32"):
        stamp_from_seconds(2.0**31)


def test_seconds_from_stamp() -> None:
    assert seconds_from_stamp(1, 230000000) == 1.23
    with pytest.raises(ValueError, match="nanosec"):
        seconds_from_stamp(1, 1_000_000_000)
    with pytest.raises(ValueError, match="nanosec"):
        seconds_from_stamp(1, -1)


# --- check_finite ----------------------------------------------------------------------------
def test_check_finite_accepts_finite() -> None:
    check_finite("a", 1.0)
    check_finite("a", 3)
    check_finite("a", [1.0, -2.0, 0.0])
    check_finite("a", np.zeros(3))
    check_finite("a", np.float64(2.0))
    check_finite("a", np.array(2.0))


@pytest.mark.parametrize(
    ("values", "pattern"),
    [
        (math.nan, r"fin\.x = nan"),
        (math.inf, r"fin\.x = inf"),
        ([0.0, -math.inf], r"fin\.x\[1\] = -inf"),
        (np.array([1.0, np.nan]), r"fin\.x\[1\] = .*nan"),
        (np.array(np.nan), r"fin\.x = .*nan"),
    ],
)
def test_check_finite_names_field_and_value(values: object, pattern: str) -> None:
    with pytest.raises(NonFiniteError, match=pattern):
        check_finite("fin.x", values)  # type: ignore[arg-type]


def test_convert_has_no_message_imports() -> None:
    names = _imported_roots(resources.files(fish_msgs_py).joinpath("convert.py").read_text())
    assert names <= {"__future__", "math", "collections", "fish_msgs_py"}, names
    assert convert.NS_PER_S == 10**9


def test_package_documents_its_modules_and_reexports_nothing() -> None:
    doc = fish_msgs_py.__doc__ or ""
    assert "topic contract" in doc
    for module in ("topics", "convert", "graph", "layouts", "cdr", "lockstep", "errors"):
        assert f"fish_msgs_py.{module}" in doc, module
    assert not hasattr(fish_msgs_py, "POSE")


# --- layouts ---------------------------------------------------------------------------------
def test_layout_of_every_contract_type() -> None:
    for spec in (*ALL_TOPICS, CLOCK):
        assert layout_of(spec.msg_type).msg_type == spec.msg_type
    with pytest.raises(ValueError, match="std_msgs/msg/String"):
        layout_of("std_msgs/msg/String")


_STAMP = (Field("header.stamp.sec", "int32"), Field("header.stamp.nanosec", "uint32"))


@pytest.mark.parametrize(
    ("fields", "planar", "word"),
    [
        ((*_STAMP, Field("a", "float64"), Field("a", "float64")), (), "twice"),
        ((Field("header.stamp.sec", "int32"), Field("a", "float64")), (), "nanosec"),
        ((*_STAMP, Field("s", "string")), (PlanarValue("s", "s", ("s",)),), "float64"),
        ((*_STAMP, Field("a", "float64")), (PlanarValue("a", "a", ("b",)),), "float64"),
        (
            (*_STAMP, Field("a", "float64"), Field("b", "float64")),
            (PlanarValue("b", "b", ("b",)), PlanarValue("a", "a", ("a",))),
            "order",
        ),
        (
            (*_STAMP, Field("a", "float64")),
            (PlanarValue("a", "a", ("a",)), PlanarValue("a2", "a", ("a",))),
            "distinct",
        ),
    ],
)
def test_layout_rejects_what_no_codec_can_build(
    fields: tuple[Field, ...], planar: tuple[PlanarValue, ...], word: str
) -> None:
    with pytest.raises(ValueError, match=word):
        MessageLayout("pkg/msg/Bad", fields, planar)


def test_planar_value_encoding_takes_its_fields() -> None:
    with pytest.raises(ValueError, match="takes 4 fields"):
        PlanarValue("psi", "yaw", ("q.z",), "yaw")


def test_layout_encode_decode_and_columns() -> None:
    pose = layout_of(topics.POSE_STAMPED)
    assert pose.columns == ("t", "x", "y", "psi") and pose.body == "pose"
    fields = pose.encode((1.0, -2.0, 0.5))
    assert fields == (1.0, -2.0, *yaw_to_quaternion(0.5))
    assert pose.decode(fields) == pytest.approx((1.0, -2.0, 0.5), abs=1e-15)
    with pytest.raises(ValueError, match="2 values for 3"):
        pose.encode((1.0, 2.0))
    with pytest.raises(NonFiniteError, match="psi"):
        pose.encode((0.0, 0.0, math.nan))
    twist = layout_of(topics.TWIST_STAMPED)
    assert twist.encode((0.1, 0.2, 0.3)) == (0.1, 0.2, 0.3)
    assert twist.columns == ("t", "vx", "vy", "wz") and twist.frame_id == "header.frame_id"


def test_layout_reads_and_sets_attribute_paths() -> None:
    ns = types.SimpleNamespace
    msg = ns(
        header=ns(stamp=ns(sec=3, nanosec=25), frame_id="w"),
        wrench=ns(force=ns(x=1.0, y=2.0, z=0.0), torque=ns(x=0.0, y=0.0, z=-3.0)),
    )
    wrench = layout_of(topics.WRENCH_STAMPED)
    assert wrench.read(msg) == (1.0, 2.0, -3.0)
    assert wrench.stamp_ns(msg) == 3_000_000_025
    set_field(msg, "wrench.torque.z", 4.0)
    assert get_fields(msg, ("wrench.torque.z", "header.frame_id")) == (4.0, "w")
    assert get_fields(msg, ("wrench.force.x",)) == (1.0,) and get_fields(msg, ()) == ()
