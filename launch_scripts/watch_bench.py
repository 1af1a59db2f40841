"""Measure the targets of issue 15 (live view, playback, re-run); prints one JSON document.

  python -m launch_scripts.watch_bench [live] [lockstep] [playback] [rerun]
         [--duration S] [--out DIR]

- ``live``: a real-time run (processes engine, ``--duration``, default 60 s) with
  ``--foxglove`` and a WebSocket client (:mod:`launch_scripts.foxglove_probe`) subscribed to
  every channel: the share of each topic's messages the client received; then the same run
  without the viewer: latency p99 of both.
- ``lockstep``: the 30 s sine in lockstep on every engine, with a client connected to the
  viewer and without: the real-time factors.
- ``playback``: ``fish-replay`` of the real-time bag at 1x (30 s of it) while a DDS
  subscriber in this process takes the receive times: the timing error against the bag's
  log times (median offset removed).
- ``rerun``: ``fish-replay --rerun observer,guidance,controller`` on the lockstep bag and on
  the real-time bag.

Needs a quiet machine (real-time figures): check ``uptime`` first. docs/watching.md has the
figures and what they mean.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from fish_msgs_py.topics import ALL_TOPICS
from fish_system.replay import read_messages, timing_errors
from launch_scripts.foxglove_probe import FoxgloveProbe

BIN = Path(sys.executable).parent


def free_port() -> int:
    """A TCP port nobody listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def fish_run(out: Path, *extra: str, probe: bool = False) -> tuple[dict[str, Any], Any]:
    """Run ``fish-run --out out extra...``; with ``probe`` a client watches ``--foxglove``."""
    argv = [str(BIN / "fish-run"), "--quiet", "--out", str(out), *extra]
    port = None
    if probe:
        port = free_port()
        argv += ["--foxglove", str(port)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    client = None
    if port is not None:
        client = FoxgloveProbe(f"ws://127.0.0.1:{port}", keep_payloads=False).start(timeout=60)
        client.wait_for_channels(len(ALL_TOPICS))
    output, _ = proc.communicate(timeout=900)
    received = client.stop() if client is not None else None
    if proc.returncode != 0:
        raise RuntimeError(f"fish-run {' '.join(extra)} failed ({proc.returncode}):\n{output}")
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    metrics = json.loads((out / "metrics.json").read_text())
    # CPU seconds of fish-run and its node processes: far less sensitive to other load than
    # the wall clock (a loaded machine stretches wall time, not the work done)
    metrics["cpu_s"] = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return metrics, received


def measure_live(root: Path, duration: float, rt_priority: int | None = None) -> dict[str, Any]:
    """Real time with the viewer and a client, then without: received share, latency p99."""
    rt = ["--engine", "processes", "--realtime", "--duration", f"{duration:g}"]
    if rt_priority is not None:
        rt += ["--rt-priority", str(rt_priority)]
    with_view, rec = fish_run(root / "rt_view", *rt, probe=True)
    without, _ = fish_run(root / "rt_plain", *rt)
    counts = with_view["topic_counts"]
    share = {t: rec.counts.get(t, 0) / n for t, n in counts.items() if n}
    return {
        "duration_s": duration,
        "rt_priority": rt_priority,
        "received_share_min": min(share.values()),
        "received_share": share,
        "received_total": sum(rec.counts.get(t, 0) for t in counts),
        "recorded_total": sum(counts.values()),
        "latency_p99_ms_with_view": with_view["realtime"]["latency_p99_ms"],
        "latency_p99_ms_without": without["realtime"]["latency_p99_ms"],
        "missed_deadlines_with_view": with_view["realtime"]["missed_deadlines"],
        "missed_deadlines_without": without["realtime"]["missed_deadlines"],
        "bag": str(root / "rt_view"),
    }


def measure_lockstep(root: Path, repeats: int = 3) -> dict[str, Any]:
    """Real-time factor of a 30 s lockstep sine per engine, with a watched viewer and without."""
    out: dict[str, Any] = {}
    for engine in ("core", "inprocess", "processes"):
        rtf: dict[str, list[float]] = {"with_view": [], "without": []}
        cpu: dict[str, list[float]] = {"with_view": [], "without": []}
        for r in range(repeats):
            for key, probe in (("without", False), ("with_view", True)):
                m, rec = fish_run(root / f"ls_{engine}_{key}_{r}", "--engine", engine, probe=probe)
                rtf[key].append(float(m["real_time_factor"]))
                cpu[key].append(float(m["cpu_s"]))
                if rec is not None:
                    rtf.setdefault("client_received", []).append(
                        float(sum(rec.counts.get(s.name, 0) for s in ALL_TOPICS))
                    )
        w, wo = float(np.median(rtf["with_view"])), float(np.median(rtf["without"]))
        cw, cwo = float(np.median(cpu["with_view"])), float(np.median(cpu["without"]))
        out[engine] = {
            **rtf,
            "ratio": w / wo,
            "cpu_s_with_view": cpu["with_view"],
            "cpu_s_without": cpu["without"],
            "cpu_ratio": cw / cwo,
        }
    return out


def measure_playback(bag: Path, seconds: float = 30.0) -> dict[str, Any]:
    """Play ``seconds`` of ``bag`` at 1x into a subscriber here; timing error of the arrivals."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from fish_msgs_py.cdr import stamp_ns
    from fish_nodes.base import make_executor
    from fish_nodes.msgs import MSG_TYPES, qos_profile

    messages = read_messages(bag)
    end = messages[0].log_ns + round(seconds * 1e9)
    messages = [m for m in messages if m.log_ns <= end]
    domain = 150 + os.getpid() % 50
    env = {
        **os.environ,
        "ROS_DOMAIN_ID": str(domain),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
    }
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
    executor = make_executor(context)
    node = rclpy.create_node("playback_probe", context=context)
    arrivals: dict[tuple[str, int], int] = {}
    for spec in ALL_TOPICS:

        def cb(raw: bytes, name: str = spec.name) -> None:
            arrivals[(name, stamp_ns(raw))] = time.perf_counter_ns()

        node.create_subscription(
            MSG_TYPES[spec.msg_type], spec.name, cb, qos_profile(spec.qos, 1000), raw=True
        )
    executor.add_node(node)
    with tempfile.TemporaryDirectory() as tmp:
        cut = Path(tmp) / "cut"
        from fish_system.bag import BagRecorder
        from fish_system.replay import known_topic

        specs = [s for s in ALL_TOPICS if any(m.topic == s.name for m in messages)]
        with BagRecorder(cut, topics=specs) as b:
            for m in messages:
                if known_topic(m.topic):
                    b.write_raw(m.topic, m.log_ns, m.data)
        proc = subprocess.Popen(
            [str(BIN / "fish-replay"), str(cut), "--wait-for-subscribers"],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        while proc.poll() is None:
            executor.spin_once(timeout_sec=0.01)
        t_end = time.monotonic() + 0.5
        while time.monotonic() < t_end:
            executor.spin_once(timeout_sec=0.01)
        output = proc.stdout.read() if proc.stdout else ""
    node.destroy_node()
    context.try_shutdown()
    due, got = [], []
    for m in messages:
        key = (m.topic, stamp_ns(m.data))
        if key in arrivals:
            due.append((m.log_ns - messages[0].log_ns) / 1e9)
            got.append(arrivals[key] / 1e9)
    got_arr = np.array(got) - got[0]
    return {
        "messages": len(messages),
        "received": len(got),
        "timing": timing_errors(np.array(due), got_arr),
        "fish_replay_output": output.strip().splitlines()[-1:],
    }


def measure_rerun(bag: Path) -> dict[str, Any]:
    """``fish-replay --rerun observer,guidance,controller`` on ``bag``: its rerun.json."""
    out = bag.parent / f"{bag.name}_rerun"
    proc = subprocess.run(
        [str(BIN / "fish-replay"), str(bag), "--rerun", "observer,guidance,controller"],
        capture_output=True,
        text=True,
        timeout=900,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"fish-replay --rerun failed:\n{proc.stdout}{proc.stderr}")
    info = json.loads((out / "rerun.json").read_text())
    return {"output": proc.stdout.strip().splitlines(), "differences": info["differences"]}


def _save(root: Path, result: dict[str, Any]) -> None:
    """Keep what is measured so far (``ROOT/watch_bench.json``), in case a later part fails."""
    (root / "watch_bench.json").write_text(json.dumps(result, indent=2))


def main(argv: list[str] | None = None) -> int:
    """Entry point (module docstring)."""
    p = argparse.ArgumentParser(prog="watch_bench", description=__doc__.splitlines()[0])
    p.add_argument("what", nargs="*", default=["live", "lockstep", "playback", "rerun"])
    p.add_argument("--duration", type=float, default=60.0, help="real-time run length [s]")
    p.add_argument("--out", type=Path, default=None, help="keep the bags here")
    p.add_argument(
        "--rt-priority", type=int, default=None, help="live: run both with --rt-priority N"
    )
    p.add_argument("--repeats", type=int, default=3, help="lockstep: runs per engine and case")
    args = p.parse_args(argv)
    root = args.out or Path(tempfile.mkdtemp(prefix="watch_bench_"))
    root.mkdir(parents=True, exist_ok=True)
    result: dict[str, Any] = {"load_average": os.getloadavg(), "root": str(root)}
    if "live" in args.what:
        result["live"] = measure_live(root, args.duration, args.rt_priority)
        _save(root, result)
    if "lockstep" in args.what:
        result["lockstep"] = measure_lockstep(root, args.repeats)
        _save(root, result)
    rt_bag = root / "rt_view"
    if "playback" in args.what and rt_bag.exists():
        result["playback"] = measure_playback(rt_bag)
        _save(root, result)
    if "rerun" in args.what:
        ls_bag = root / "ls_core_without_0"
        if not ls_bag.exists():
            fish_run(ls_bag, "--engine", "core")
        result["rerun_lockstep"] = measure_rerun(ls_bag)
        _save(root, result)
        if rt_bag.exists():
            result["rerun_realtime"] = measure_rerun(rt_bag)
            _save(root, result)
    result["load_average_end"] = os.getloadavg()
    print(json.dumps(result, indent=2), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
