"""The plant process of ``fish-run --realtime --bridge PATH|emulator``.

  python -m launch_scripts.bridge_run --port PATH|emulator [--baud N] [--ros-args ...]

``--port PATH``: the serial bridge on a real port (the signing key from
``$FISH_SIGNING_KEY_FILE``). ``--port emulator``: first ``fish-firmware-emulator`` with the
run's parameters file (the scenario's initial pose and disturbances) and a fresh signing key,
then the bridge on its pty; extra emulator options (faults, ``--stats``) come from
``$FISH_EMULATOR_ARGS``, the bridge's stats file from ``$FISH_BRIDGE_STATS``. On SIGINT /
SIGTERM the bridge stops the fish (neutral, disarm), then the emulator is stopped. Exit code:
the bridge's.
"""

from __future__ import annotations

import argparse
import os
import secrets
import shlex
import signal
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from fish_nodes import serial_bridge_node

EMULATOR_ARGS_ENV = "FISH_EMULATOR_ARGS"
#: The bridge's stats file (``fish-serial-bridge --stats``), for tests and measurements.
BRIDGE_STATS_ENV = "FISH_BRIDGE_STATS"


def _load_prctl() -> Any:
    try:
        import ctypes

        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None


_PRCTL = _load_prctl()


def _die_with_parent() -> None:  # between fork and exec: the emulator ends with this process
    if _PRCTL is not None:
        _PRCTL(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _params_file(ros_args: list[str]) -> str | None:
    """The ``--params-file`` of the ROS arguments, if any."""
    if "--params-file" in ros_args:
        i = ros_args.index("--params-file")
        if i + 1 < len(ros_args):
            return ros_args[i + 1]
    return None


def start_emulator(
    key_file: Path, params_file: str | None, baud: int | None
) -> tuple[subprocess.Popen[str], str]:
    """Start the emulator; returns the process and its pty path (its first line on stdout)."""
    argv = [sys.executable, "-m", "launch_scripts.firmware_emulator", "--key-file", str(key_file)]
    if params_file:
        argv += ["--params-file", params_file]
    if baud is not None:
        argv += ["--baud", str(baud)]
    argv += shlex.split(os.environ.get(EMULATOR_ARGS_ENV, ""))
    proc = subprocess.Popen(
        argv,
        stdout=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        text=True,
        preexec_fn=_die_with_parent,
    )
    assert proc.stdout is not None
    path = proc.stdout.readline().strip()
    if not path:
        proc.wait()
        raise RuntimeError(f"fish-firmware-emulator exited with code {proc.returncode}")
    return proc, path


def main(argv: list[str] | None = None) -> int:
    """Run the bridge (and the emulator when asked); returns the bridge's exit code."""
    args = list(sys.argv[1:] if argv is None else argv)
    ros = args[args.index("--ros-args") :] if "--ros-args" in args else []
    own = args[: len(args) - len(ros)]
    p = argparse.ArgumentParser(prog="fish-run --bridge", description=__doc__.splitlines()[0])
    p.add_argument("--port", required=True, help="serial port, or 'emulator'")
    p.add_argument("--baud", type=int, default=None, help="line rate [bit/s]")
    opts = p.parse_args(own)
    bridge_args = ["--port", opts.port]
    emulator: subprocess.Popen[str] | None = None
    tmp = tempfile.TemporaryDirectory(prefix="fish-bridge-")
    try:
        if opts.port == "emulator":
            key_file = Path(tmp.name) / "signing.key"
            key_file.write_text(secrets.token_hex(32) + "\n")
            key_file.chmod(0o600)
            try:
                emulator, path = start_emulator(key_file, _params_file(ros), opts.baud)
            except (OSError, RuntimeError) as exc:
                print(f"fish-run --bridge emulator: error: {exc}", file=sys.stderr)
                return 1
            bridge_args = ["--port", path, "--key-file", str(key_file)]
        if opts.baud is not None:
            bridge_args += ["--baud", str(opts.baud)]
        if os.environ.get(BRIDGE_STATS_ENV):
            bridge_args += ["--stats", os.environ[BRIDGE_STATS_ENV]]
        try:
            serial_bridge_node.main([*bridge_args, *ros])
        except SystemExit as done:
            return int(done.code or 0)
        return 0
    finally:
        if emulator is not None and emulator.poll() is None:
            emulator.send_signal(signal.SIGINT)
            try:
                emulator.wait(timeout=3.0)
            except subprocess.TimeoutExpired:
                emulator.kill()
                emulator.wait()
        tmp.cleanup()


if __name__ == "__main__":
    sys.exit(main())
