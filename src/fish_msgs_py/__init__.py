"""fish_msgs_py: the topic contract of the fish graph, defined once for both ends of a topic.

- :mod:`fish_msgs_py.topics`: topic names, message types, frames, QoS, content and units.
- :mod:`fish_msgs_py.convert`: yaw <-> quaternion, seconds <-> stamps, finiteness checks.
- :mod:`fish_msgs_py.bag`: rosbag2/MCAP recording and reading of those topics, without ROS.

No module here imports rclpy except those named ``*_node.py``. The bag names are loaded on
first use, so a node importing the contract does not pay for importing rosbags.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from fish_msgs_py import blas_threads  # noqa: F401  (one BLAS thread, before numpy loads)
from fish_msgs_py.convert import (
    check_finite,
    quaternion_to_yaw,
    seconds_from_stamp,
    stamp_from_seconds,
    yaw_to_quaternion,
)
from fish_msgs_py.topics import (
    ALL_TOPICS,
    BASE_LINK,
    CAUDAL_FIN,
    CLOCK,
    CURRENT_HAT,
    CURRENT_TRUE,
    DIST_HAT,
    DIST_TRUE,
    FIN,
    POSE,
    REF_POSE,
    REF_TWIST,
    TWIST,
    WORLD,
    WRENCH,
    QosSpec,
    TopicSpec,
    topic_by_name,
)

if TYPE_CHECKING:
    from fish_msgs_py.bag import BagData, BagMetadata, BagRecorder, read_bag, recover_bag

_LAZY_BAG_NAMES = ("BagData", "BagMetadata", "BagRecorder", "read_bag", "recover_bag")


def __getattr__(name: str) -> Any:
    """Import :mod:`fish_msgs_py.bag` (rosbags, numpy) only when one of its names is used."""
    if name in _LAZY_BAG_NAMES:
        from fish_msgs_py import bag

        return getattr(bag, name)
    msg = f"module 'fish_msgs_py' has no attribute {name!r}"
    raise AttributeError(msg)


__all__ = [
    "ALL_TOPICS",
    "BASE_LINK",
    "CAUDAL_FIN",
    "CLOCK",
    "CURRENT_HAT",
    "CURRENT_TRUE",
    "DIST_HAT",
    "DIST_TRUE",
    "FIN",
    "POSE",
    "REF_POSE",
    "REF_TWIST",
    "TWIST",
    "WORLD",
    "WRENCH",
    "BagData",
    "BagMetadata",
    "BagRecorder",
    "QosSpec",
    "TopicSpec",
    "check_finite",
    "quaternion_to_yaw",
    "read_bag",
    "recover_bag",
    "seconds_from_stamp",
    "stamp_from_seconds",
    "topic_by_name",
    "yaw_to_quaternion",
]
