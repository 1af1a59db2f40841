"""Micro-benchmark of :mod:`fish_system.bag`: ``python -m launch_scripts.bag_benchmark``.

Writes a 30 s run at 100 Hz (3,000 control steps x 10 topics = 30,000 messages) with the typed
writers (with and without a 0.1 s flush interval) and with ``write_raw``, then reads the typed
bag back. Prints wall times; not a test.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from fish_msgs_py import topics as tp
from fish_system.bag import BagRecorder, read_bag, typestore


def sample_cdr() -> bytes:
    """CDR bytes of one TwistStamped on /fish/state/twist (input of the raw benchmark)."""
    types = typestore().types
    msg = types[tp.TWIST_STAMPED](
        header=types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id=tp.BASE_LINK
        ),
        twist=types["geometry_msgs/msg/Twist"](
            linear=types["geometry_msgs/msg/Vector3"](x=0.3, y=0.0, z=0.0),
            angular=types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.02),
        ),
    )
    return bytes(typestore().serialize_cdr(msg, tp.TWIST_STAMPED))


def write_run(bag: BagRecorder, n_steps: int) -> None:
    """Write ``n_steps`` control steps of all ten topics at 100 Hz, one stamp per step."""
    for k in range(n_steps):
        t = k / 100
        bag.write_pose(tp.POSE, t, 0.1 * k, 0.2, 0.3)
        bag.write_twist(tp.TWIST, t, 0.3, 0.01, 0.02)
        bag.write_pose(tp.REF_POSE, t, 0.1 * k, 0.2, 0.3)
        bag.write_twist(tp.REF_TWIST, t, 0.3, 0.0, 0.02)
        bag.write_wrench(tp.WRENCH, t, 1.0, 0.1, 0.01)
        bag.write_vector3(tp.FIN, t, 1.5, 0.1, 0.3)
        bag.write_wrench(tp.DIST_HAT, t, 0.1, 0.1, 0.01)
        bag.write_twist(tp.CURRENT_HAT, t, 0.05, 0.02, 0.0)
        bag.write_wrench(tp.DIST_TRUE, t, 0.1, 0.1, 0.01)
        bag.write_twist(tp.CURRENT_TRUE, t, 0.05, 0.02, 0.0)


def main(n_steps: int = 3000) -> None:
    """Run the benchmark and print one line per case."""
    typestore()  # build the typestore before timing
    with tempfile.TemporaryDirectory() as tmp:
        for label, interval in (("typed", None), ("typed, flush_interval_s=0.1", 0.1)):
            path = Path(tmp) / f"typed_{interval}"
            start = time.perf_counter()
            with BagRecorder(path, flush_interval_s=interval) as bag:
                write_run(bag, n_steps)
                writes = time.perf_counter() - start
            total = time.perf_counter() - start
            print(
                f"{label}: {bag.message_count} writes {writes:.3f} s "
                f"({writes / bag.message_count * 1e6:.1f} us each), incl. open+close {total:.3f} s"
            )
        raw = sample_cdr()
        start = time.perf_counter()
        with BagRecorder(Path(tmp) / "raw") as bag:
            for k in range(n_steps * 10):
                bag.write_raw(tp.TWIST.name, k * 1_000_000, raw)
        total = time.perf_counter() - start
        print(f"write_raw (decoded and checked): {bag.message_count} writes {total:.3f} s")
        start = time.perf_counter()
        data = read_bag(Path(tmp) / "typed_None")
        elapsed = time.perf_counter() - start
        print(f"read_bag: {data.metadata.message_count} messages {elapsed:.3f} s")


if __name__ == "__main__":
    main()
