"""`fish-run --engine processes`: real processes over real DDS, Ctrl-C, failures, exit codes."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader

from fish_msgs_py import topics as tp
from fish_system.bag import read_bag
from fish_system.core_runner import run_core
from fish_system.scenario import load_scenario

pytestmark = [pytest.mark.integration, pytest.mark.slow]

#: The ``fish_run`` fixture: ``fish_run(args, env)`` runs fish-run as a child process.
FishRun = Callable[..., subprocess.CompletedProcess[str]]


def _pids(text: str) -> dict[str, int]:
    """Node name -> pid from fish-run's start line."""
    return {name: int(pid) for name, pid in re.findall(r"(\w+) pid (\d+)", text)}


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def _wait_gone(pids: list[int], timeout: float = 5.0) -> list[int]:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        alive = [p for p in pids if not _gone(p)]
        if not alive:
            return []
        time.sleep(0.05)
    return [p for p in pids if not _gone(p)]


def test_processes_lockstep_equals_core(
    tmp_path: Path, fish_env: dict[str, str], domain_id: int, fish_run: FishRun
) -> None:
    out = tmp_path / "graph"
    r = fish_run(
        ["--duration", "4", "--out", str(out), "--domain-id", str(domain_id), "--quiet"], fish_env
    )
    assert r.returncode == 0, r.stderr
    pids = _pids(r.stderr)
    assert set(pids) == {"plant", "disturbance", "observer", "guidance", "controller"}
    assert _wait_gone(list(pids.values())) == []
    assert "tracking error" in r.stdout and "x real time" in r.stdout
    core = tmp_path / "core"
    run_core(load_scenario("sine").with_overrides(duration=4.0), core, progress=False)
    g, c = read_bag(out), read_bag(core)
    # every control topic every step, the plant's measured tail every tenth (10 Hz)
    assert g.metadata.topic_counts == {
        **{spec.name: 400 for spec in tp.ALL_TOPICS},
        tp.TAIL_STATE.name: 40,
    }
    for topic, cols in c.topics.items():
        for name, col in cols.items():
            np.testing.assert_allclose(
                g[topic][name], col, rtol=0.0, atol=1e-9, err_msg=f"{topic}.{name}"
            )


def _start(
    out: Path, env: dict[str, str], domain_id: int, duration: float = 60.0, *extra: str
) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "launch_scripts.run",
            "--duration",
            repr(duration),
            "--out",
            str(out),
            "--domain-id",
            str(domain_id),
            *extra,
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _read_until(proc: subprocess.Popen[str], pattern: str) -> tuple[list[str], re.Match[str]]:
    assert proc.stderr is not None
    lines = []
    for line in proc.stderr:
        lines.append(line)
        m = re.search(pattern, line)
        if m:
            return lines, m
    raise AssertionError("fish-run ended before " + pattern + ":\n" + "".join(lines))


@pytest.mark.parametrize(
    ("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["SIGINT", "SIGTERM"]
)
def test_signal_mid_run_stops_every_node_and_closes_the_bag(
    tmp_path: Path, fish_env: dict[str, str], domain_id: int, sig: int, code: int
) -> None:
    """Ctrl-C (or SIGTERM) to fish-run in the middle: exit code 128 + signal, no child left,
    a bag rosbags opens, complete up to the last step."""
    out = tmp_path / "bag"
    proc = _start(out, fish_env, domain_id)
    try:
        lines, _ = _read_until(proc, r"sim t =\s+6\.00 s")
        proc.send_signal(sig)
        stdout, rest = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    stderr = "".join(lines) + rest
    assert proc.returncode == code, stderr
    assert f"stopped by {signal.Signals(sig).name}" in stderr
    pids = _pids(stderr)
    assert len(pids) == 5
    assert _wait_gone(list(pids.values()), timeout=1.0) == [], "a node outlived fish-run"
    with Reader(out) as reader:  # rosbags opens it: metadata.yaml and summary are there
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert set(counts) == {spec.name for spec in tp.RECORDED_TOPICS}
    tails = counts.pop(tp.TAIL_STATE.name)  # the plant's measured tail, every tenth state
    n = counts[tp.POSE.name]
    assert 600 <= n < 6000
    assert all(n - 1 <= c <= n for c in counts.values()), counts  # up to the last step
    assert n // 10 - 1 <= tails <= n // 10 + 1
    assert "tracking error" in stdout


def test_killed_recorder_loses_at_most_the_last_flush(
    tmp_path: Path, fish_env: dict[str, str], domain_id: int
) -> None:
    """SIGKILL of fish-run (the recorder's process): the nodes follow (SIGTERM from the
    kernel), and recover_bag gets back everything up to the last 0.1 s flush."""
    from fish_system.bag import recover_bag

    out = tmp_path / "bag"
    proc = _start(out, fish_env, domain_id)
    try:
        lines, m = _read_until(proc, r"sim t =\s+(6\.00) s")
        proc.kill()
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    pids = _pids("".join(lines))
    assert _wait_gone(list(pids.values()), timeout=5.0) == [], "nodes outlived a killed fish-run"
    assert not (out / "metadata.yaml").exists()
    n = recover_bag(out, tmp_path / "recovered")
    data = read_bag(tmp_path / "recovered")
    assert data.metadata.message_count == n
    last = data[tp.POSE.name]["t"][-1]
    # 6 s of sim time had been recorded when the line was printed; a flush every 0.1 s of wall
    # time at < 10x real time loses < 1 s of sim time
    assert last >= float(m.group(1)) - 1.0, f"recovered up to {last} s only"


def _fault_mid_run(
    out: Path,
    env: dict[str, str],
    domain_id: int,
    fault: Callable[[subprocess.Popen[str], dict[str, int]], list[str]],
    *extra: str,
) -> tuple[subprocess.Popen[str], str, dict[str, int]]:
    """A 60 s run (``extra``: more fish-run arguments); once it prints progress,
    ``fault(proc, pids)`` (it returns the stderr lines it read); then wait for fish-run's end.
    Returns the process, its stderr and the node pids."""
    proc = _start(out, env, domain_id, 60.0, *extra)
    try:
        lines, _ = _read_until(proc, r"sim t =")
        pids = _pids("".join(lines))
        lines += fault(proc, pids)
        _, rest = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc, "".join(lines) + rest, pids


def test_a_dying_node_is_named_and_fails_the_run(
    tmp_path: Path, fish_env: dict[str, str], domain_id: int
) -> None:
    out = tmp_path / "bag"

    def kill(proc: subprocess.Popen[str], pids: dict[str, int]) -> list[str]:
        os.kill(pids["controller"], signal.SIGKILL)
        return []

    proc, stderr, pids = _fault_mid_run(out, fish_env, domain_id, kill)
    assert proc.returncode == 1, stderr
    assert re.search(r"node 'controller' \(pid \d+.*was killed by SIGKILL at sim t", stderr), (
        stderr
    )
    assert _wait_gone(list(pids.values()), timeout=1.0) == []
    assert read_bag(out).metadata.message_count > 0  # the bag was closed


def test_a_stalled_node_in_lockstep_is_named(
    tmp_path: Path, fish_env: dict[str, str], domain_id: int
) -> None:
    """SIGSTOP of the observer in a lockstep run: after the stall timeout (``--stall-timeout
    3``, default 15 s) fish-run names the observer, not the controller that waits for its
    d_hat, and leaves no process."""
    out = tmp_path / "bag"
    stall: list[str] = []

    def stop(proc: subprocess.Popen[str], pids: dict[str, int]) -> list[str]:
        os.kill(pids["observer"], signal.SIGSTOP)
        t0 = time.monotonic()
        more, m = _read_until(proc, r"no message for 3 s.*")
        stall.append(f"{time.monotonic() - t0:.2f}")
        stall.append(m.group(0))
        stall.append(f"{time.monotonic():.3f}")  # the observer stays stopped: fish-run resumes it
        return more

    proc, stderr, pids = _fault_mid_run(out, fish_env, domain_id, stop, "--stall-timeout", "3")
    assert proc.returncode == 1, stderr
    waited, message = float(stall[0]), stall[1]
    # the option's 3 s after the last message (which came at most a step before the stop),
    # not the default 15 s
    assert 2.5 <= waited < 6.0, waited
    assert f"the observer (pid {pids['observer']}) is stopped (process state T" in message
    # the stopped observer was resumed with the stop and ended (not killed after stop_timeout,
    # which fish-run reports as "did not stop within 5 s of SIGINT: killed"); the stop itself
    # took 2.6-4.8 s in 3 probes (the plant, the drain, the others' acknowledgements)
    assert f"node 'observer' (pid {pids['observer']}) did not stop" not in stderr, stderr
    print(f"stall message to exit: {time.monotonic() - float(stall[2]):.2f} s")
    assert _wait_gone(list(pids.values()), timeout=1.0) == []
    assert read_bag(out).metadata.message_count > 0  # the bag was closed


def test_node_process_refuses_out_of_range_parameter(fish_env: dict[str, str]) -> None:
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "fish_nodes.plant_node",
            "--ros-args",
            "-p",
            "control_rate:=5000.0",
        ],
        env=fish_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2
    assert (
        "fish-plant: error: /fish/plant: parameter control_rate = 5000.0 Hz is outside "
        "its range: must be within [10, 1000] Hz" in r.stderr
    )


def test_bad_option_exit_code(tmp_path: Path, fish_env: dict[str, str], fish_run: FishRun) -> None:
    r = fish_run(["--realtime", "--engine", "core", "--out", str(tmp_path / "x")], fish_env)
    assert r.returncode == 2 and "need a graph engine" in r.stderr


def test_the_stall_names_a_stopped_node_first_else_the_first_that_lags() -> None:
    """fish-run's lockstep stall naming on real processes (two ``sleep`` children), no graph.

    A stopped process (state T) is named even when its outputs reached the recorder and only
    a node downstream lags (the CI case: the observer stopped between its sends named the
    controller); without one, the most upstream node whose outputs lag.
    """
    from types import SimpleNamespace

    from fish_msgs_py import graph
    from launch_scripts.graph_runner import _Run, process_state

    procs = [subprocess.Popen(["sleep", "60"]) for _ in range(2)]
    try:
        observer, controller = procs
        kids = [
            SimpleNamespace(name="observer", pid=observer.pid),
            SimpleNamespace(name="controller", pid=controller.pid),
        ]
        run = SimpleNamespace(children=kids)
        ctl = {t.name for t in graph.CONTROLLER.publishes}
        guid = {t.name for t in graph.GUIDANCE.publishes}
        assert process_state(observer.pid) in ("S", "R")
        assert "the guidance is the first node of the step whose outputs lag" in (
            _Run._stalled_in_lockstep(run, guid | ctl)  # type: ignore[arg-type]
        )
        assert f"the controller (pid {controller.pid}) is the first node" in (
            _Run._stalled_in_lockstep(run, ctl)  # type: ignore[arg-type]
        )
        assert "the plant published no next state" in _Run._stalled_in_lockstep(run, set())  # type: ignore[arg-type]
        os.kill(observer.pid, signal.SIGSTOP)
        deadline = time.monotonic() + 5.0
        while process_state(observer.pid) != "T" and time.monotonic() < deadline:
            time.sleep(0.01)
        said = _Run._stalled_in_lockstep(run, ctl)  # type: ignore[arg-type]
        assert f"the observer (pid {observer.pid}) is stopped (process state T" in said, said
        assert process_state(2**22 + 7) is None  # no such process
    finally:
        for p in procs:
            p.kill()
            p.wait()
