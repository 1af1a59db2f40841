"""The failsafe with real processes (issue 12): a controller killed or stopped in real time.

Each trial runs ``fish-run --realtime`` (processes engine), watches the run's domain from
this process (state and ``/diagnostics``), kills (SIGKILL) or stops (SIGSTOP) the controller
at a random moment, and measures:

- kill -> the plant's neutral (its ``/diagnostics`` ERROR arrives here): target 0.5 s;
- kill -> fish-run names the node on stderr: target 0.2 s (SIGKILL; a stopped controller is
  named when it has sent no command for ``cmd_timeout``);
- fish-run exits 1 and leaves no process behind.

``FISH_SAFETY_TRIALS`` (default 2: one of each) sets the number of trials; docs/safety.md
gives the figures of 20.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from fish_msgs_py import topics as tp
from fish_nodes.base import make_executor
from fish_nodes.msgs import qos_profile, topic_qos_profile
from fish_system.bag import bag_status, read_bag
from fish_system.safety import LIMITS

pytestmark = [pytest.mark.integration, pytest.mark.slow]

TRIALS = int(os.environ.get("FISH_SAFETY_TRIALS", "2"))


class Watch:
    """fish-run as a process with time-stamped stderr lines, and a node on its domain."""

    def __init__(self, argv: list[str], env: dict[str, str], domain_id: int) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "launch_scripts.run", *argv],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.lines: list[tuple[float, str]] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self.ctx = rclpy.Context()
        rclpy.init(
            context=self.ctx, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO
        )
        self.node = rclpy.create_node("safety_watch", context=self.ctx)
        self.first_state: float | None = None
        self.last_state_ns: int | None = None
        #: arrival times [s, monotonic] of the plant's poses, here (an independent subscriber)
        self.pose_arrivals: list[float] = []
        self.origin_ns: int | None = None
        self.node.create_subscription(Clock, tp.ARM.name, self._on_arm, topic_qos_profile(tp.ARM))
        self.plant_error: float | None = None
        self.diag_seen: list[Any] = []
        self.node.create_subscription(
            PoseStamped, tp.POSE.name, self._on_pose, qos_profile(tp.POSE.qos)
        )
        self.node.create_subscription(
            DiagnosticArray, tp.DIAGNOSTICS.name, self._on_diag, qos_profile(tp.DIAGNOSTICS.qos)
        )
        self.ex = make_executor(self.ctx)
        self.ex.add_node(self.node)

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.lines.append((time.monotonic(), line.rstrip()))

    def _on_pose(self, m: PoseStamped) -> None:
        now = time.monotonic()
        self.pose_arrivals.append(now)
        if self.first_state is None:
            self.first_state = now
        self.last_state_ns = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec

    def _on_arm(self, m: Clock) -> None:
        self.origin_ns = m.clock.sec * 1_000_000_000 + m.clock.nanosec

    def _on_diag(self, m: DiagnosticArray) -> None:
        for s in m.status:
            self.diag_seen.append((s.name, s.level, [(kv.key, kv.value) for kv in s.values]))
            if s.name == "/fish/plant" and s.level == DiagnosticStatus.ERROR:
                if self.plant_error is None:  # when the plant switched (same host clock)
                    values = {kv.key: kv.value for kv in s.values}
                    self.plant_error = float(values["fault_at_monotonic"])

    def spin_until(self, cond: Any, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while not cond() and time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.005)
        return bool(cond())

    def pids(self) -> dict[str, int]:
        for _, line in self.lines:
            if "node processes:" in line:
                parts = line.split("node processes:")[1].split(",")
                return {p.split(" pid ")[0].strip(): int(p.split(" pid ")[1]) for p in parts}
        return {}

    def line_time(self, text: str) -> float | None:
        return next((t for t, line in self.lines if text in line), None)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self.ex.remove_node(self.node)
        self.node.destroy_node()
        self.ctx.try_shutdown()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie of a reaped-late child counts as gone
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except OSError:
        return False


def _trial(
    tmp: Path,
    env: dict[str, str],
    domain_id: int,
    sig: int,
    rng: random.Random,
    target: str = "controller",
) -> dict:
    """One trial; a run whose failsafe had latched before the kill is run once more.

    Such a run measured nothing: rule C latched on a gap of more than ``state_timeout`` in
    its inputs (every upstream node alive, on a loaded 2-core machine: docs/safety.md, "Rule
    C"), before the kill that the trial measures. So is a run in which the plant never latched
    because the controller itself was not scheduled for longer than ``state_timeout`` (its
    watchdog's worst check gap; fish-run then ends the run first). Either is reported
    (``early_retried``) and run once more; a second one fails the trial.
    """
    r = _one_trial(tmp, env, domain_id, sig, rng, target)
    if r.get("starved") or r["early"]:
        first = r.get("starved") or r["early"]
        r = _one_trial(tmp, env, domain_id, sig, rng, target)
        assert not r.get("starved"), f"two trials starved: {first}; {r['starved']}"
        r["early_retried"] = first
    return r


def _worst_check_gap(diags: list, name: str) -> float:
    """The longest gap between the watchdog checks of node ``name`` it reported [s] (0: none)."""
    gaps = [
        float(v)
        for n, _, values in diags
        if n == name
        for k, v in values
        if k == "watchdog_worst_check_gap_s" and v
    ]
    return max(gaps, default=0.0)


def _one_trial(
    tmp: Path,
    env: dict[str, str],
    domain_id: int,
    sig: int,
    rng: random.Random,
    target: str = "controller",
) -> dict:
    out = tmp / f"bag_{sig}_{rng.random():.6f}"
    w = Watch(
        ["--realtime", "--duration", "10", "--out", str(out), "--domain-id", str(domain_id)],
        env,
        domain_id,
    )
    try:
        assert w.spin_until(lambda: w.first_state is not None, 90.0), w.lines
        pids = w.pids()
        w.spin_until(lambda: False, rng.uniform(1.0, 2.5))  # a random moment of the run
        t_kill = time.monotonic()
        os.kill(pids[target], sig)
        got = w.spin_until(lambda: w.plant_error is not None, 10.0)
        if not got:
            # the controller's own watchdog says how long it was not scheduled at all: a gap
            # beyond state_timeout starved the whole graph (every input stale together) and
            # fish-run may end the run before the plant latches; that trial measured the
            # machine (reported and run once more by _trial), any other is a failure
            gap = _worst_check_gap(w.diag_seen, "/fish/controller")
            assert gap > LIMITS.state_timeout, (
                "\n".join(line for _, line in w.lines) + f"\n{w.diag_seen[-8:]}"
            )
            return {"starved": f"the controller went {gap:.3f} s between watchdog checks"}
        code = w.proc.wait(timeout=30)
        w._reader.join(timeout=5)
        key = f"node '{target}'" if sig == signal.SIGKILL else f"the {target} (pid"
        t_report = w.line_time(key)
        orphans = [name for name, pid in pids.items() if _alive(pid)]
        faults, early = {}, {}
        for name, level, values in w.diag_seen:
            if level != DiagnosticStatus.ERROR:
                continue
            kv = dict(values)
            faults.setdefault(name, kv.get("fault", ""))
            at = kv.get("fault_at_monotonic", "")
            if at and float(at) < t_kill:  # latched before the kill: the run had failed
                early.setdefault(name, f"{kv.get('fault', '')} ({float(at) - t_kill:+.3f} s)")
        # the longest silence of the plant's state seen here in the 0.3 s after the kill
        near = [t for t in w.pose_arrivals if t_kill - 0.05 <= t <= t_kill + 0.3]
        # (fewer than two poses in that window: silent for all of it, 0.35 s)
        state_gap = max((b - a for a, b in zip(near, near[1:], strict=False)), default=0.35)
        return {
            "faults": faults,
            "early": early,
            "state_gap_s": state_gap,
            "neutral_s": (w.plant_error or 0.0) - t_kill,
            "report_s": None if t_report is None else t_report - t_kill,
            "code": code,
            "orphans": orphans,
            "stderr": "\n".join(line for _, line in w.lines),
        }
    finally:
        w.close()


def test_controller_killed_or_stopped_plant_neutral_reported_no_orphans(
    tmp_path: Path, fish_env: dict[str, str], domain_id: int
) -> None:
    rng = random.Random(12)
    results = []
    for i in range(TRIALS):
        sig = signal.SIGKILL if i % 2 == 0 else signal.SIGSTOP
        r = _trial(tmp_path, fish_env, domain_id, sig, rng)
        r["signal"] = signal.Signals(sig).name
        results.append(r)
        report = "never" if r["report_s"] is None else f"{r['report_s'] * 1e3:.0f} ms"
        errors = [line for line in r["stderr"].splitlines() if "error" in line.lower()]
        print(
            f"trial {i}: {r['signal']}: plant neutral after {r['neutral_s'] * 1e3:.0f} ms, "
            f"reported after {report}, exit {r['code']}"
            + (f"; FAILED BEFORE THE KILL: {r['early']}" if r["early"] else "")
            + ("" if r["report_s"] is not None else f"; its errors: {errors[:3]}")
            + (
                f"; retried, a first run latched before the kill: {r['early_retried']}"
                if r.get("early_retried")
                else ""
            )
        )
    ok = [r for r in results if not r["early"] and 0.0 <= r["neutral_s"] <= 0.5]
    retried = sum(bool(r.get("early_retried")) for r in results)
    print(
        f"{len(ok)} of {len(results)} trials: plant neutral within 0.5 s of the kill "
        f"({retried} run(s) had latched before the kill and were run again; load "
        f"{os.getloadavg()[0]:.1f})"
    )
    for r in results:
        assert r["code"] == 1, r["stderr"]
        assert not r["orphans"], r
        assert r["neutral_s"] <= 0.5, r
        assert r["report_s"] is not None, r["stderr"]
        if r["signal"] == "SIGKILL":
            assert r["report_s"] <= 0.2, r
        assert "Traceback" not in r["stderr"]
    # a fault latched before the kill (a starved machine's scheduling gap) measured nothing
    early = [r["early"] for r in results if r["early"]]
    assert not early, f"{len(early)} of {len(results)} runs had failed before the kill: {early}"


def test_guidance_stopped_is_named_not_the_controller(
    tmp_path: Path, fish_env: dict[str, str], domain_id: int
) -> None:
    """SIGSTOP of the guidance: the controller names the silent reference, fish-run the guidance.

    Before the fix the controller said "no fresh valid state" and fish-run blamed the
    controller ("alive but not answering") although only the guidance had stopped.

    A trial in which the plant's state itself went silent for more than ``state_timeout``
    after the stop (seen by this test's own subscriber: the plant starved on a loaded
    machine, as in a CI run where every input was 0.116 s old together and the plant latched
    after 1.0 s) measures the machine, not the naming: the controller is right to name the
    state then. Such a trial is reported and run once more; a second one fails the test.
    """
    rng = random.Random(3)
    r = _trial(tmp_path, fish_env, domain_id, signal.SIGSTOP, rng, "guidance")
    starved = None
    if r["state_gap_s"] > LIMITS.state_timeout:
        starved = r
        r = _trial(tmp_path, fish_env, domain_id, signal.SIGSTOP, rng, "guidance")
    if starved is not None:
        print(
            f"a first trial was run again: the plant's state was silent for "
            f"{starved['state_gap_s'] * 1e3:.0f} ms after the stop (load "
            f"{os.getloadavg()[0]:.1f}); its controller: "
            f"{starved['faults'].get('/fish/controller')}"
        )
    assert r["state_gap_s"] <= LIMITS.state_timeout, (
        f"the plant's state was silent for {r['state_gap_s']:.3f} s after the stop in two "
        f"trials running: the machine is starved, the naming is not measured",
        r["faults"],
    )
    print(
        f"guidance SIGSTOP: plant neutral after {r['neutral_s'] * 1e3:.0f} ms, guidance named "
        f"after {r['report_s'] and r['report_s'] * 1e3:.0f} ms, exit {r['code']}; controller: "
        f"{r['faults'].get('/fish/controller')}"
    )
    assert r["code"] == 1, r["stderr"]
    assert not r["orphans"], r
    assert r["report_s"] is not None, r["stderr"]  # "the guidance (pid N) published nothing"
    assert "/fish/reference/twist" in r["stderr"], r["stderr"]
    assert "the controller (pid" not in r["stderr"], r["stderr"]
    ctl = r["faults"].get("/fish/controller", "")
    assert "/fish/reference/twist" in ctl and "/fish/state/twist" not in ctl, r["faults"]
    assert r["neutral_s"] <= 0.5, r
    assert "Traceback" not in r["stderr"]


CRASH_TRIALS = int(os.environ.get("FISH_CRASH_TRIALS", "3"))  # the issue asks 10: set it


def test_sigkill_of_every_process_loses_at_most_0_1_s_and_recovers(
    tmp_path: Path, fish_env: dict[str, str], domain_id: int
) -> None:
    """SIGKILL of fish-run and every node at a random moment; then fish-bag recover."""
    rng = random.Random(7)
    losses = []
    for i in range(CRASH_TRIALS):
        out = tmp_path / f"crash{i}"
        w = Watch(
            ["--realtime", "--duration", "20", "--out", str(out), "--domain-id", str(domain_id)],
            fish_env,
            domain_id,
        )
        try:
            assert w.spin_until(lambda w=w: w.first_state is not None, 90.0), w.lines
            pids = w.pids()
            w.spin_until(lambda: False, rng.uniform(0.5, 3.0))
            for pid in (w.proc.pid, *pids.values()):  # every process at once
                os.kill(pid, signal.SIGKILL)
            seen_ns, origin = w.last_state_ns, w.origin_ns
            w.proc.wait(timeout=10)
        finally:
            w.close()
        assert seen_ns is not None and origin is not None
        assert bag_status(out).crashed
        r = subprocess.run(
            [sys.executable, "-m", "launch_scripts.bag_tool", "recover", str(out)],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert r.returncode == 0, r.stderr
        data = read_bag(out)  # rosbags reads it
        last = float(data[tp.POSE.name]["t"][-1])
        loss = (seen_ns - origin) / 1e9 - last
        losses.append(loss)
        a = subprocess.run(
            [sys.executable, "-m", "launch_scripts.analyze", str(out)],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert a.returncode == 0, a.stderr
        print(f"crash {i}: lost {loss * 1e3:.0f} ms of states; fish-analyze exit 0")
    print(f"crash: worst loss {max(losses) * 1e3:.0f} ms over {len(losses)} trials")
    # issue 12's target: <= 0.1 s lost (flush period 0.08 s plus one control period for the
    # state in flight to this process, 0.09 s)
    assert max(losses) <= 0.1, losses
