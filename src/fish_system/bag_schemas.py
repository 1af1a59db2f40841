"""The rosbag2 schemas of the contract's message types, so a bag opens without the typestore.

Importing rosbags' ROS 2 Jazzy typestore (some 600 message classes) costs about 0.1 s, a
tenth of a 30 s core run's loop: :class:`fish_system.bag.BagRecorder` takes each
connection's message definition and RIHS01 type hash from ``bag_schemas.json`` instead and
builds the typestore only when it must deserialize (``write_raw``, ``read_bag``). The file is
generated from that typestore by ``python -m fish_system.bag_schemas``;
tests/unit/test_bag.py checks that it still equals the typestore's.
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path
from typing import Final

from fish_msgs_py import topics

#: The generated table: message type -> [msgdef as rosbags generates it for ROS 2, RIHS01].
SCHEMAS_FILE: Final = Path(__file__).with_name("bag_schemas.json")


@cache
def schemas() -> dict[str, tuple[str, str]]:
    """Message type -> (msgdef, RIHS01 hash) of the contract's types (ROS 2 Jazzy)."""
    raw = json.loads(SCHEMAS_FILE.read_text())
    return {msg_type: (str(d), str(h)) for msg_type, (d, h) in raw.items()}


def generate() -> dict[str, tuple[str, str]]:
    """The schemas of every message type of :mod:`fish_msgs_py.topics`, from the typestore."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types = sorted({v.msg_type for v in vars(topics).values() if isinstance(v, topics.TopicSpec)})
    out: dict[str, tuple[str, str]] = {}
    for msg_type in types:
        msgdef, _ = store.generate_msgdef(msg_type, ros_version=2)
        out[msg_type] = (msgdef, store.hash_rihs01(msg_type))
    return out


def main() -> None:
    """Rewrite ``bag_schemas.json`` from the typestore."""
    SCHEMAS_FILE.write_text(json.dumps(generate(), indent=1) + "\n")


if __name__ == "__main__":
    main()
