"""`fish-firmware-emulator`: the fish's firmware on a pseudo-terminal (prints its path).

  fish-firmware-emulator --key-file KEY [--params-file RUN_PARAMS] [--plant-params FISH_YAML]
      [--baud N] [--link PATH] [--fault KIND@T[:DURATION][=VALUE]]... [--fault-clock arm|start]
      [--seed N] [--no-disturbances] [--cmd-timeout S] [--stats FILE] [--state-log FILE]

The first line on stdout is the pty's path (like socat); the bridge opens it
(``fish-serial-bridge --port PATH``). Fault times count from the first arm (``--fault-clock
start``: from the start). Link faults:
``byte_errors@T:D=P`` (bit flips with probability P per byte, both directions),
``drop@T:D=P`` and ``duplicate@T:D=P`` (per frame), ``stall@T:D`` (no byte either way),
``reboot@T`` (firmware restart), ``garbage@T:D=N`` (N corrupted, random, unsigned,
foreign-key or replayed frames). SIGINT / SIGTERM stop it (exit 0) after writing ``--stats``.
Exit code 2: bad option (the message names the value and its limit).
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path
from typing import Any

from fish_msgs_py.wire.link import read_key
from fish_plant.params import load_fish_params
from fish_system.firmware_emulator import (
    CMD_TIMEOUT_S,
    DEFAULT_BAUD,
    Emulator,
    LinkFault,
    build_firmware,
)
from fish_system.ros_params import node_values, read_params_file


def build_parser() -> argparse.ArgumentParser:
    """The command line (synopsis in the module docstring)."""
    p = argparse.ArgumentParser(prog="fish-firmware-emulator", description=__doc__.splitlines()[0])
    p.add_argument("--key-file", required=True, help="shared signing key (64 hex digits)")
    p.add_argument("--params-file", type=Path, default=None, help="the run's parameters file")
    p.add_argument("--plant-params", type=Path, default=None, help="FishParams YAML (variant)")
    p.add_argument("--baud", type=int, default=DEFAULT_BAUD, help="line rate [bit/s], 8N1")
    p.add_argument("--link", type=Path, default=None, help="symlink to the pty (re-plug tests)")
    p.add_argument("--fault", action="append", default=[], help="KIND@T[:DURATION][=VALUE]")
    p.add_argument("--seed", type=int, default=0, help="seed of the fault injection")
    p.add_argument(
        "--fault-clock",
        choices=("arm", "start"),
        default="arm",
        help="fault times count from the first arm (default) or from the start",
    )
    p.add_argument("--no-disturbances", action="store_true", help="calm water")
    p.add_argument("--cmd-timeout", type=float, default=CMD_TIMEOUT_S, help="failsafe [s]")
    p.add_argument("--stats", type=Path, default=None, help="JSON results at the end")
    p.add_argument("--state-log", type=Path, default=None, help="CSV of every state sent")
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``fish-firmware-emulator``; returns the exit code."""
    raw = list(sys.argv[1:] if argv is None else argv)
    if "--ros-args" in raw:  # started as a --plant-cmd: take the parameters file from ROS args
        raw.remove("--ros-args")
    args = build_parser().parse_args(raw)
    stop = {"flag": False}

    def on_signal(_signum: int, _frame: Any) -> None:
        stop["flag"] = True

    try:
        key = read_key(args.key_file)
        sections = read_params_file(args.params_file) if args.params_file else {}
        fish_file = args.plant_params or node_values(sections, "plant").get("fish_params_file")
        params = load_fish_params(str(fish_file) if fish_file else None)
        faults = tuple(LinkFault.parse(f) for f in args.fault)
        firmware = build_firmware(
            sections,
            params,
            key,
            disturbances=not args.no_disturbances,
            cmd_timeout=args.cmd_timeout,
        )
        emulator = Emulator(
            firmware,
            baud=args.baud,
            faults=faults,
            seed=args.seed,
            link=args.link,
            stats_path=args.stats,
            state_log=args.state_log,
            fault_clock=args.fault_clock,
        )
    except ValueError as exc:  # FishConfigError and the parameter loaders' errors
        print(f"fish-firmware-emulator: error: {exc}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    print(emulator.path, flush=True)
    print(
        f"fish-firmware-emulator: {emulator.path}"
        + (f" (link {args.link})" if args.link else "")
        + f", {args.baud} baud, {1.0 / firmware.dt:g} Hz, cmd_timeout {firmware.cmd_timeout:g} s"
        + (f", faults: {', '.join(args.fault)}" if args.fault else ""),
        file=sys.stderr,
        flush=True,
    )
    try:
        emulator.run(lambda: stop["flag"])
    finally:
        emulator.write_results()
        emulator.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
