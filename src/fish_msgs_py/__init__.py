"""fish_msgs_py: the topic contract of the fish graph, defined once for both ends of a topic.

- :mod:`fish_msgs_py.topics`: topic names, message types, frames, QoS, content and units.
- :mod:`fish_msgs_py.convert`: yaw <-> quaternion, seconds <-> stamps, finiteness checks.
- :mod:`fish_msgs_py.graph`: which node publishes and subscribes which topic.
- :mod:`fish_msgs_py.cdr`: the raw CDR codecs of those messages.
- :mod:`fish_msgs_py.errors`: the errors every layer raises.

The bottom layer (docs/architecture.md): it imports no other project package and no rclpy.
"""

from __future__ import annotations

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
    "QosSpec",
    "TopicSpec",
    "check_finite",
    "quaternion_to_yaw",
    "seconds_from_stamp",
    "stamp_from_seconds",
    "topic_by_name",
    "yaw_to_quaternion",
]
