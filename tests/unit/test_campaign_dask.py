"""fish-campaign on a real Dask cluster: a scheduler and workers as separate processes.

The worker is killed (SIGKILL) mid-campaign and another one started: every run must be in
the table exactly once. Every process started here is ended by its PID.
"""

from __future__ import annotations

import csv
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from fish_system import campaign as C

pytestmark = [pytest.mark.unit, pytest.mark.slow]

BIN = Path(sys.executable).parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


def _worker(addr: str, log: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [str(BIN / "dask"), "worker", addr, "--nthreads", "1", "--no-nanny", "--no-dashboard"],
        stdout=log.open("ab"),
        stderr=subprocess.STDOUT,
    )


def _campaign_file(
    tmp_path: Path, name: str, controllers: list[str], seeds: int, duration: float, **extra: Any
) -> Path:
    """A small sine campaign file without bags (the tests' shared shape)."""
    path = tmp_path / f"{name}.yaml"
    data = {
        "name": name,
        "duration": duration,
        "axes": {"scenarios": ["sine"], "controllers": controllers, "seeds": seeds},
        **extra,
        "keep": {"bags": "none", "worst": 0},
    }
    path.write_text(yaml.safe_dump(data))
    return path


def test_kill_a_worker_mid_campaign_every_run_once(tmp_path: Path) -> None:
    camp_file = _campaign_file(
        tmp_path, "small", ["pid", "smc"], 5, 4.0, randomize={"wave_phase": True}
    )
    expected = {s.key for s in C.expand(C.load_campaign(camp_file)).specs}
    assert len(expected) == 10
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = {
        **os.environ,
        "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0",
        "DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION": "1.0",
    }
    log = tmp_path / "dask.log"
    procs: list[subprocess.Popen[bytes]] = []
    out = tmp_path / "out"
    try:
        sched = subprocess.Popen(
            [
                str(BIN / "dask"),
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                str(port),
                "--no-dashboard",
            ],
            env=env,
            stdout=log.open("ab"),
            stderr=subprocess.STDOUT,
        )
        procs.append(sched)
        first = _worker(addr, log)
        procs.append(first)
        runner = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "launch_scripts.campaign",
                str(camp_file),
                "--scheduler",
                addr,
                "--out",
                str(out),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
        )
        procs.append(runner)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:  # wait until some runs are recorded, not all
            n = len(list((out / "runs").glob("*.json"))) if (out / "runs").is_dir() else 0
            if n >= 2:
                break
            assert runner.poll() is None, runner.stdout.read() if runner.stdout else ""
            time.sleep(0.05)
        assert n < len(expected), "the campaign finished before the worker could be killed"
        first.send_signal(signal.SIGKILL)
        first.wait(timeout=10)
        procs.append(_worker(addr, log))
        text, _ = runner.communicate(timeout=240)
        assert runner.returncode == 0, text.decode()
    finally:
        for p in reversed(procs):
            _stop(p)
    with (out / "results.csv").open() as f:
        table = list(csv.DictReader(f))
    keys = [row["key"] for row in table]
    assert sorted(keys) == sorted(expected)  # every run, each exactly once
    assert len(list((out / "runs").glob("*.json"))) == len(expected)
    # the killed worker's run was submitted again and ran to the end on the new worker
    assert all(row["ok"] == "True" for row in table), [r["error"] for r in table]


def _dies_on_seed_1(scenario: Any, out: Path) -> dict[str, Any]:
    """A runner whose process dies on seed 1 (as a segfaulting extension would)."""
    if scenario.seed == 1:
        os._exit(3)
    return {"tracking_rms_m": 0.005, "missing": []}


def test_a_run_that_kills_its_worker_twice_is_an_error_row(tmp_path: Path) -> None:
    camp_file = _campaign_file(tmp_path, "deadly", ["pid"], 3, 2.0)
    camp = C.load_campaign(camp_file)
    specs = C.expand(camp).specs
    rows = C.run_specs(specs, C.Store(tmp_path / "out"), workers=1, runner=_dies_on_seed_1)
    by_seed = {r["seed"]: r for r in rows}
    assert sorted(by_seed) == [0, 1, 2]
    assert by_seed[0]["ok"] and by_seed[2]["ok"]
    assert not by_seed[1]["ok"] and "worker lost twice" in by_seed[1]["error"]
    assert "KilledWorker" in by_seed[1]["error"] and by_seed[1]["traceback"]


def _worker_settings() -> tuple[Any, str | None]:
    import dask

    return dask.config.get("distributed.worker.profile.enabled"), os.environ.get(
        "OPENBLAS_NUM_THREADS"
    )


def test_local_cluster_workers_are_single_threaded_without_profiler() -> None:
    from distributed import Client

    cluster = C.local_cluster(1)
    try:
        with Client(cluster) as client:
            (settings,) = client.run(_worker_settings).values()
            (threads,) = client.nthreads().values()
    finally:
        cluster.close()
    assert tuple(settings) == (False, "1")
    assert threads == 1


def test_sigterm_stops_the_campaign_cleanly_and_the_same_command_resumes(tmp_path: Path) -> None:
    """SIGTERM mid-campaign (a local cluster): exit 143 with the resume advice, no worker
    process left behind, the finished runs kept; the same command then runs only the rest."""
    camp_file = _campaign_file(tmp_path, "small", ["pid"], 8, 4.0, randomize={"wave_phase": True})
    expected = {s.key for s in C.expand(C.load_campaign(camp_file)).specs}
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "launch_scripts.campaign", str(camp_file), "--out", str(out)]
    runner = subprocess.Popen(
        [*cmd, "--workers", "1"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT
    )
    try:
        deadline = time.monotonic() + 120
        n = 0
        while time.monotonic() < deadline:
            n = len(list((out / "runs").glob("*.json"))) if (out / "runs").is_dir() else 0
            if n >= 1:
                break
            assert runner.poll() is None, runner.stdout.read() if runner.stdout else ""
            time.sleep(0.05)
        assert 1 <= n < len(expected), "the campaign finished before it could be stopped"
        children = _descendants(runner.pid)
        assert children, "the local cluster's worker processes were not found"
        runner.send_signal(signal.SIGTERM)
        text, _ = runner.communicate(timeout=60)
    finally:
        _stop(runner)
    assert runner.returncode == 128 + signal.SIGTERM, text.decode()
    assert "stopped by SIGTERM" in text.decode() and "the same command resumes" in text.decode()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(p) for p in children):
        time.sleep(0.1)
    assert not [p for p in children if _alive(p)], "worker processes outlived the campaign"
    kept = {p.stem for p in (out / "runs").glob("*.json")}
    again = subprocess.run([*cmd, "--workers", "0"], capture_output=True, text=True, timeout=240)
    assert again.returncode == 0, again.stderr
    assert f"resuming: {len(kept)} of {len(expected)} runs" in again.stderr
    assert {p.stem for p in (out / "runs").glob("*.json")} == expected


def _descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (from /proc)."""
    out: list[int] = []
    todo = [pid]
    while todo:
        p = todo.pop()
        kids = []
        for task in Path(f"/proc/{p}/task").glob("*"):  # children of every thread
            try:
                kids += (task / "children").read_text().split()
            except OSError:
                continue
        out.extend(int(k) for k in kids)
        todo.extend(int(k) for k in kids)
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"
