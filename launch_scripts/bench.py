"""Benchmark of the three engines and of the real-time graph (not a test; prints one table).

  python -m launch_scripts.bench [--duration 30] [--realtime-duration 60] [--keep DIR]

1. Real-time factor of the default scenario (sine, 100 Hz, ``--duration`` s of simulated
   time) for ``--engine core``, ``inprocess`` and ``processes``, recording on: simulated time
   over the wall time of the control loop (first state to last message, startup excluded;
   the startup is printed separately).
2. ``--realtime`` with the processes engine for ``--realtime-duration`` s: state-to-fin-command
   latency p50 / p99 / max and missed control deadlines (a command not received within one
   control period of its state), measured in the recorder (fish_nodes.recorder_node).

Each run is a separate ``fish-run`` process with its own ROS_DOMAIN_ID. Run it on an otherwise
idle machine: the load average is printed first, since other processes share the two cores.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

TARGETS = {"processes": 5.0, "inprocess": 12.0}  # x real time
LATENCY_P99_TARGET_MS = 5.0


def _run(
    engine: str, out: Path, duration: float, realtime: bool = False, extra: list[str] | None = None
) -> dict[str, Any]:
    from launch_scripts.graph_runner import pick_domain_id

    cmd = [
        sys.executable,
        "-m",
        "launch_scripts.run",
        "--engine",
        engine,
        "--out",
        str(out),
        "--duration",
        repr(duration),
        "--quiet",
    ]
    if realtime:
        cmd.append("--realtime")
    cmd += extra or []
    if engine != "core":
        cmd += ["--domain-id", str(pick_domain_id())]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    total = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"bench: {' '.join(cmd)} failed ({r.returncode}):\n{r.stderr}")
    m: dict[str, Any] = json.loads((out / "metrics.json").read_text())
    m["process_wall_s"] = total
    return m


def main(argv: list[str] | None = None) -> int:
    """Run the benchmarks and print their table; the exit code is 0 (targets are reported)."""
    p = argparse.ArgumentParser(prog="bench", description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=30.0, help="lockstep runs [s of sim time]")
    p.add_argument("--realtime-duration", type=float, default=60.0, help="real-time run [s]")
    p.add_argument("--engines", default="core,inprocess,processes")
    p.add_argument("--keep", type=Path, default=None, help="keep the bags in this directory")
    p.add_argument(
        "--rt-priority",
        type=int,
        default=None,
        help="also pass --rt-priority N to the real-time run",
    )
    args = p.parse_args(argv)

    load = os.getloadavg()
    print(
        f"machine: {os.cpu_count()} CPUs, load average {load[0]:.2f} {load[1]:.2f} "
        f"{load[2]:.2f}" + ("  (not idle: figures will be low)" if load[0] > 0.7 else "")
    )
    with tempfile.TemporaryDirectory(prefix="fish-bench-") as tmp:
        root = args.keep or Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        print(f"\nlockstep, scenario sine, {args.duration:g} s at 100 Hz, recording on")
        print(
            f"{'engine':<10} {'x real time':>12} {'loop wall':>10} {'startup':>9} "
            f"{'process':>9}  target"
        )
        for engine in [e for e in args.engines.split(",") if e]:
            m = _run(engine, root / f"{stamp}_{engine}", args.duration)
            rtf = m["real_time_factor"]
            target = TARGETS.get(engine)
            verdict = (
                ""
                if target is None
                else (f">= {target:g}x {'met' if rtf >= target else 'MISSED'}")
            )
            startup = m.get("startup_s")
            print(
                f"{engine:<10} {rtf:>11.1f}x {m['wall_time_s']:>9.2f}s "
                f"{'' if startup is None else f'{startup:.2f}s':>9} "
                f"{m['process_wall_s']:>8.2f}s  {verdict}"
            )
        print(
            f"\nreal time, processes engine, {args.realtime_duration:g} s at 100 Hz"
            + ("" if args.rt_priority is None else f", SCHED_FIFO {args.rt_priority}")
        )
        extra = [] if args.rt_priority is None else ["--rt-priority", str(args.rt_priority)]
        m = _run(
            "processes",
            root / f"{stamp}_realtime",
            args.realtime_duration,
            realtime=True,
            extra=extra,
        )
        rt = m["realtime"]
        print(f"  states {rt['states']}, commands matched {rt['commands_matched']}")
        print(
            f"  state-to-fin-command latency: p50 {rt['latency_p50_ms']:.2f} ms, "
            f"p99 {rt['latency_p99_ms']:.2f} ms, max {rt['latency_max_ms']:.2f} ms "
            f"(target p99 <= {LATENCY_P99_TARGET_MS:g} ms: "
            f"{'met' if rt['latency_p99_ms'] <= LATENCY_P99_TARGET_MS else 'MISSED'})"
        )
        print(
            f"  missed control deadlines ({rt['deadline_ms']:g} ms): {rt['missed_deadlines']}"
            + (f" at t = {rt['late_commands_at_s']} s" if rt["late_commands_at_s"] else "")
            + f" (target 0: {'met' if rt['missed_deadlines'] == 0 else 'MISSED'})"
        )
        print(
            f"  state period p1 / p99: {rt['state_period_p01_ms']:.2f} / "
            f"{rt['state_period_p99_ms']:.2f} ms"
        )
        if args.keep:
            print(f"\nbags kept in {root}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
