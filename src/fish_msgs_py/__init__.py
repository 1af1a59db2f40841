"""fish_msgs_py: the topic contract of the fish graph, defined once for both ends of a topic.

- :mod:`fish_msgs_py.topics`: topic names, message types, frames, QoS, content and units.
- :mod:`fish_msgs_py.convert`: yaw <-> quaternion, seconds <-> stamps, finiteness checks.
- :mod:`fish_msgs_py.graph`: which node publishes and subscribes which topic.
- :mod:`fish_msgs_py.layouts`: the field layout of each message type, read by every codec.
- :mod:`fish_msgs_py.cdr`: the raw CDR codecs of those messages.
- :mod:`fish_msgs_py.lockstep`: the control-step grid and the join on header stamps.
- :mod:`fish_msgs_py.errors`: the errors every layer raises.

The bottom layer (docs/architecture.md): it imports no other project package and no rclpy.
Import the modules themselves (``from fish_msgs_py.topics import POSE``); the package
re-exports nothing, so there is one name for each thing.
"""

from __future__ import annotations

from fish_msgs_py import blas_threads  # noqa: F401  (one BLAS thread, before numpy loads)
