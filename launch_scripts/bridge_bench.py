"""Issue 14's closed-loop figures: bridge + emulator against the same run with fish-plant.

docs/serial_protocol.md, "Figures".

  python -m launch_scripts.bridge_bench [--duration 60] [--scenario sine] [--baud 115200]
                                        [--out DIR]

Runs ``fish-run --realtime --bridge emulator`` and ``fish-run --realtime`` one after the other
(same scenario and seed) and prints: the state-to-command latency measured at the fish (from the
state's sample to the last byte of its command: both directions of the link included) and the
ticks whose command came too late there; the graph-side figures of both runs (recorder);
the tracking RMS of both and their ratio; the bridge's link counters; the 1-minute load
before and after (real-time figures need a quiet machine). Writes ``summary.json`` into DIR.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any


def _load() -> float:
    return os.getloadavg()[0]


def _fish_run(args: list[str], env: dict[str, str]) -> dict[str, Any]:
    r = subprocess.run(
        [sys.executable, "-m", "launch_scripts.run", "--quiet", *args],
        env=env,
        capture_output=True,
        text=True,
    )
    if r.returncode != 0:
        raise SystemExit(f"fish-run {' '.join(args)} failed ({r.returncode}):\n{r.stderr}")
    out = Path(args[args.index("--out") + 1])
    metrics: dict[str, Any] = json.loads((out / "metrics.json").read_text())
    return metrics


def main(argv: list[str] | None = None) -> int:
    """Run both, print the figures; returns 0."""
    p = argparse.ArgumentParser(prog="bridge_bench", description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=60.0, help="run length [s]")
    p.add_argument("--scenario", default="sine", help="scenario (default sine)")
    p.add_argument("--baud", type=int, default=115200, help="emulated line rate [bit/s]")
    p.add_argument("--out", type=Path, default=None, help="directory of the bags and summary")
    args = p.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="bridge-bench-"))
    out.mkdir(parents=True, exist_ok=True)
    common = ["--realtime", "--scenario", args.scenario, "--duration", str(args.duration)]
    env = dict(os.environ)
    env["FISH_EMULATOR_ARGS"] = f"--stats {out / 'emulator.json'} --baud {args.baud}"
    env["FISH_BRIDGE_STATS"] = str(out / "bridge.json")
    load0 = _load()
    bridge = _fish_run([*common, "--bridge", "emulator", "--out", str(out / "bridge_bag")], env)
    load1 = _load()
    plant = _fish_run([*common, "--out", str(out / "plant_bag")], dict(os.environ))
    load2 = _load()
    emu = json.loads((out / "emulator.json").read_text())
    br = json.loads((out / "bridge.json").read_text())
    rms_b, rms_p = bridge["tracking_rms_m"], plant["tracking_rms_m"]
    summary = {
        "duration_s": args.duration,
        "baud": args.baud,
        "load_1min": [load0, load1, load2],
        "fish_latency_ms": emu["latency_ms"],
        "fish_missed_ticks": emu["missed_ticks"],
        "fish_armed_ticks": emu["armed_ticks"],
        "fish_cmd_rejected": emu["cmd_rejected"],
        "bridge_graph": bridge["realtime"],
        "plant_graph": plant["realtime"],
        "tracking_rms_m": {"bridge": rms_b, "plant": rms_p},
        "tracking_ratio": (rms_b / rms_p) if rms_b and rms_p else None,
        "tracking_rms_after_settling_m": {
            "bridge": bridge.get("tracking_rms_after_settling_m"),
            "plant": plant.get("tracking_rms_after_settling_m"),
        },
        "bridge_link_rx": br["link_rx"],
        "bridge_states_published": br["states_published"],
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    lat = emu["latency_ms"]
    print(f"load (1 min) before / between / after: {load0:.2f} / {load1:.2f} / {load2:.2f}")
    print(
        f"at the fish, link included: latency p50 {lat['p50']:.2f} ms, p99 {lat['p99']:.2f} ms, "
        f"max {lat['max']:.2f} ms over {lat['n']} commands; missed ticks {emu['missed_ticks']} "
        f"of {emu['armed_ticks']}"
    )
    for name, m in (("bridge", bridge), ("fish-plant", plant)):
        rt = m["realtime"]
        print(
            f"graph ({name}): recorder latency p50 {rt['latency_p50_ms']:.2f} ms, p99 "
            f"{rt['latency_p99_ms']:.2f} ms; missed deadlines {rt['missed_deadlines']} of "
            f"{rt['states']}; tracking RMS {m['tracking_rms_m'] * 1e3:.2f} mm"
        )
    if summary["tracking_ratio"] is not None:
        print(f"tracking RMS ratio bridge / fish-plant: {summary['tracking_ratio']:.3f}")
    print(f"bridge link counters: {br['link_rx']}")
    print(f"summary: {out / 'summary.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
