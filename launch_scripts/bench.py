"""Benchmark of the three engines and of the real-time graph (not a test; prints one table).

  python -m launch_scripts.bench [--duration 30] [--realtime-duration 60] [--keep DIR]
  python -m launch_scripts.bench --core-vs /tmp/base [--repeats 3]
  python -m launch_scripts.bench --scaling 200 [--campaign paper]

1. Real-time factor of the default scenario (sine, 100 Hz, ``--duration`` s of simulated
   time) for ``--engine core``, ``inprocess`` and ``processes``, recording on: simulated time
   over the wall time of the control loop (first state to last message, startup excluded;
   the startup is printed separately).
2. ``--realtime`` with the processes engine for ``--realtime-duration`` s: state-to-fin-command
   latency p50 / p99 / max and missed control deadlines (a command not received within one
   control period of its state), measured in the recorder (fish_nodes.recorder_node).

3. ``--core-vs TREE [TREE ...]``: the core engine of each source tree (a checkout, e.g. the
   /tmp/base worktree of an older commit) against this one, side by side in one run:
   ``--repeats`` runs of each, interleaved, the median real-time factor and its ratio
   (``PYTHONPATH=TREE/src:TREE``, started in TREE). Only this section runs when it is given.
4. ``--scaling N``: the first N runs of campaign ``--campaign`` (default ``paper``) one after
   another in one process, then on the local Dask cluster (one worker per core); prints the
   parallel efficiency T_serial / (cores x T_cluster) (issue 13 target >= 85 %).

Each run is a separate ``fish-run`` process with its own ROS_DOMAIN_ID. Run it on an otherwise
idle machine: the load average is printed first, since other processes share the two cores.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from fish_system.campaign import Store, expand, load_campaign, run_specs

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


def _core_rtf(tree: Path | None, out: Path, duration: float) -> tuple[float, float, float]:
    """Real-time factor, wall time [s] and CPU time [s] of one core ``fish-run`` of a tree.

    ``tree`` None: this one. The CPU time (user + system of the process) is the least
    load-sensitive of the three on a shared machine.
    """
    env = dict(os.environ)
    cwd = None
    if tree is not None:
        env["PYTHONPATH"] = f"{tree / 'src'}{os.pathsep}{tree}"
        cwd = str(tree)
    cmd = [sys.executable, "-m", "launch_scripts.run", "--engine", "core", "--out", str(out)]
    cmd += ["--duration", repr(duration), "--quiet"]
    t0 = time.perf_counter()
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env, cwd=cwd)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if r.returncode != 0:
        raise SystemExit(f"bench: {' '.join(cmd)} in {cwd} failed ({r.returncode}):\n{r.stderr}")
    return float(json.loads((out / "metrics.json").read_text())["real_time_factor"]), wall, cpu


def core_versus(trees: list[Path], root: Path, duration: float, repeats: int) -> None:
    """Print the core engine's real-time factor of each tree against this one (interleaved)."""
    labels = ["this tree", *[str(t) for t in trees]]
    runs: dict[str, list[float]] = {k: [] for k in labels}
    walls: dict[str, list[float]] = {k: [] for k in labels}
    cpus: dict[str, list[float]] = {k: [] for k in labels}
    for i in range(repeats):
        for j, (label, tree) in enumerate(zip(labels, [None, *trees])):
            rtf, wall, cpu = _core_rtf(tree, root / f"core_{i}_{j}", duration)
            runs[label].append(rtf)
            walls[label].append(wall)
            cpus[label].append(cpu)
    mine = statistics.median(runs["this tree"])
    print(f"\ncore engine, sine {duration:g} s, {repeats} interleaved runs each (median)")
    for label in labels:
        med = statistics.median(runs[label])
        each = " ".join(f"{x:.1f}" for x in runs[label])
        print(
            f"  {label:<32} {med:6.1f}x real time, start to prompt "
            f"{statistics.median(walls[label]):5.2f} s, process CPU "
            f"{statistics.median(cpus[label]):5.2f} s  (runs: {each})"
        )
    for label in labels[1:]:
        ratio = mine / statistics.median(runs[label])
        print(
            f"  this tree / {label}: {ratio:.2f}x "
            f"(issue 13 target >= 2x: {'met' if ratio >= 2.0 else 'MISSED'})"
        )


def scaling(campaign: str, n: int, root: Path) -> None:
    """The parallel efficiency of a campaign's first n runs (serial vs the local cluster).

    Only the runs are timed (no summary, no re-runs of the worst for their bags).
    """
    camp = load_campaign(campaign)
    specs = expand(camp, limit=n).specs
    cores = os.cpu_count() or 1
    rows: dict[str, list[dict[str, Any]]] = {}
    took: dict[str, float] = {}
    loads: dict[str, tuple[float, float]] = {}
    with open(os.devnull, "w") as quiet:
        for mode, workers in (("serial", 0), ("cluster", None)):
            before = os.getloadavg()[0]
            t0 = time.perf_counter()  # the cluster's start-up counts: a user waits for it too
            rows[mode] = run_specs(specs, Store(root / mode), workers=workers, stream=quiet)
            took[mode] = time.perf_counter() - t0
            loads[mode] = (before, os.getloadavg()[0])
    serial, cluster = took["serial"], took["cluster"]
    eff = serial / (cores * cluster)
    print(f"\nscaling, campaign {campaign}, first {n} runs, {cores} cores")
    for mode in ("serial", "cluster"):
        walls = sum(float(r.get("wall_time_s") or 0.0) for r in rows[mode])
        cpus = sum(float(r.get("cpu_time_s") or 0.0) for r in rows[mode])
        print(
            f"  {'one after another' if mode == 'serial' else 'local cluster'}: "
            f"{took[mode]:.1f} s ({n / took[mode]:.2f} runs/s); sum over runs: wall "
            f"{walls:.1f} s, CPU {cpus:.1f} s; load average {loads[mode][0]:.1f} -> "
            f"{loads[mode][1]:.1f}"
        )
    print(
        f"  efficiency T_serial / (cores x T_cluster) = {100 * eff:.0f} % "
        f"(target >= 85 %: {'met' if eff >= 0.85 else 'MISSED'})"
    )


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
    p.add_argument("--core-vs", type=Path, nargs="+", default=None, metavar="TREE")
    p.add_argument("--repeats", type=int, default=3, help="runs per tree for --core-vs")
    p.add_argument("--scaling", type=int, default=None, metavar="N", help="campaign runs")
    p.add_argument("--campaign", default="paper", help="campaign of --scaling")
    args = p.parse_args(argv)

    load = os.getloadavg()
    print(
        f"machine: {os.cpu_count()} CPUs, load average {load[0]:.2f} {load[1]:.2f} "
        f"{load[2]:.2f}" + ("  (not idle: figures will be low)" if load[0] > 0.7 else "")
    )
    with tempfile.TemporaryDirectory(prefix="fish-bench-") as tmp:
        root = args.keep or Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        if args.core_vs or args.scaling:
            if args.core_vs:
                core_versus(args.core_vs, root, args.duration, args.repeats)
            if args.scaling:
                scaling(args.campaign, args.scaling, root)
            return 0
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
