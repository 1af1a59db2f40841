"""The real fish's serial link end to end: emulator on a pty, bridge, the whole graph.

Every process is started here and ended by its PID; each graph run has its own ROS_DOMAIN_ID
(fixtures of conftest.py). Timing figures are asserted with the slack a loaded 2-core machine
needs; docs/serial_protocol.md gives the figures measured on a quiet one.
"""

from __future__ import annotations

import csv
import json
import os
import secrets
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from fish_controller.guidance import LINK_POSE_FILTER
from fish_msgs_py import topics as tp
from fish_msgs_py.wire import codec, link
from fish_system.bag import read_bag

pytestmark = pytest.mark.integration

BYTE_S = 10 / 115200  # one byte on the line at 115200 baud, 8N1


@pytest.fixture
def key_file(tmp_path: Path) -> Path:
    path = tmp_path / "signing.key"
    path.write_text(secrets.token_hex(32) + "\n")
    return path


def start_emulator(key_file: Path, *args: str) -> tuple[subprocess.Popen[str], str]:
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "launch_scripts.firmware_emulator",
            "--key-file",
            str(key_file),
            *args,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    path = proc.stdout.readline().strip()
    assert path.startswith("/dev/"), proc.communicate(timeout=5)
    return proc, path


def start_bridge(
    port: str | Path,
    key_file: Path,
    stats: Path,
    env: dict[str, str],
    *ros_args: str,
    stderr: bool = True,
) -> subprocess.Popen[str]:
    """``fish-serial-bridge`` on ``port`` as its own process (stderr piped, or discarded)."""
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "fish_nodes.serial_bridge_node",
            "--port",
            str(port),
            "--key-file",
            str(key_file),
            "--stats",
            str(stats),
            *(("--ros-args", *ros_args) if ros_args else ()),
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE if stderr else subprocess.DEVNULL,
        text=True,
    )


def stop(proc: subprocess.Popen[Any], timeout: float = 10.0) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        raise


def genuine_poses(state_log: Path) -> set[tuple[int, int, int]]:
    """The (x mm, y mm, psi 1e-4 rad) of every state the emulator sent."""
    out = set()
    with state_log.open() as f:
        for row in csv.DictReader(f):
            out.add(
                (
                    round(float(row["x"]) / codec.POS_SCALE),
                    round(float(row["y"]) / codec.POS_SCALE),
                    round(codec.wrap_angle(float(row["psi"])) / codec.ANGLE_SCALE),
                )
            )
    return out


def assert_only_genuine_states(bag: Path, state_log: Path) -> int:
    """Every pose in the bag is one the emulator sent (the bridge published nothing else)."""
    pose = read_bag(bag)[tp.POSE.name]
    sent = genuine_poses(state_log)
    foreign = [
        (x, y, p)
        for x, y, p in zip(pose["x"], pose["y"], pose["psi"])
        if not any(
            (
                round(x / codec.POS_SCALE),
                round(y / codec.POS_SCALE),
                round(p / codec.ANGLE_SCALE) + d,
            )
            in sent
            for d in (-1, 0, 1)
        )
    ]
    assert not foreign, f"{len(foreign)} published poses were never sent: {foreign[:3]}"
    return len(pose["t"])


# --- the emulator alone (no ROS) -----------------------------------------------------------------
@pytest.mark.slow
def test_emulator_paces_the_line_and_fails_safe(key_file: Path, tmp_path: Path) -> None:
    import serial

    stats = tmp_path / "emu.json"
    emu, path = start_emulator(key_file, "--stats", str(stats), "--fault", "stall@1.5:0.8")
    try:
        host = link.host_endpoint(link.read_key(str(key_file)))
        ser = serial.Serial(path, 115200, timeout=0)
        ser.reset_input_buffer()
        arrivals: list[tuple[float, codec.FishState]] = []
        t0, last_hb, armed_at = time.monotonic(), 0.0, None
        while time.monotonic() - t0 < 4.0:
            data = ser.read(4096)
            now = time.monotonic()
            for m in host.feed(data):
                if m.get_type() == "FISH_STATE":
                    s = codec.state_from_fields(m)
                    arrivals.append((now, s))
                    cmd = codec.FinCommand(s.time_boot_ms, 2.5, 0.1, 0.785, 100)
                    ser.write(host.command(cmd))
            if now - last_hb > 0.1:
                ser.write(host.heartbeat(fish=False))
                last_hb = now
            if armed_at is None and now - t0 > 0.3:
                ser.write(host.arm(True))
                armed_at = now
            time.sleep(0.0003)
        ser.close()
    finally:
        assert stop(emu) == 0
    r = json.loads(stats.read_text())
    times = np.array([a for a, _ in arrivals])
    gaps = np.diff(times)
    assert 0.0095 < np.median(gaps) < 0.0105  # 100 Hz
    assert gaps.max() > 0.75  # the stall: nothing arrives
    assert r["tx_bytes"] / 4.0 < 115200 / 10  # never faster than the line
    lat = r["latency_ms"]
    assert lat["p50"] >= (50 + 36) * BYTE_S * 1e3  # a state and its command cross the wire
    ev = {e["kind"]: e for e in r["events"]}
    print(
        f"FIGURE pty: latency {lat}; stall -> failsafe "
        f"{ev['failsafe']['t_mono'] - ev['stall_start']['t_mono']:.3f} s (since last valid "
        f"{ev['failsafe']['since_last_valid_s']:.3f} s, servo at 0 Hz after a further "
        f"{ev['failsafe']['servo_neutral_after_s']:.2f} s)"
    )
    assert ev["failsafe"]["since_last_valid_s"] == pytest.approx(0.5, abs=0.005)
    assert ev["failsafe"]["t_mono"] - ev["stall_start"]["t_mono"] <= 0.505
    after = [s for t, s in arrivals if t > times[np.argmax(gaps) + 1] - 1e-6]
    assert after and all(s.failsafe for s in after)  # latched: no command releases it


# --- through the graph ---------------------------------------------------------------------------
def assert_run_done(r: subprocess.CompletedProcess[str]) -> None:
    """fish-run ended by itself: exit 0, or 1 because a node latched its failsafe.

    A link fault that leaves the graph without a state for its state_timeout (0.1 s) latches
    the controller's failsafe and the bridge's "link lost", and fish-run then exits 1 naming the
    fault (docs/safety.md); so can a controller starved for 0.1 s on a loaded machine. Neither is
    a failure of the link: what the link did is asserted by each test. A node that died or a
    traceback is a failure.
    """
    assert r.returncode in (0, 1), r.stderr
    assert "Traceback" not in r.stderr and "exited with code" not in r.stderr, r.stderr
    if r.returncode == 1:
        assert "fault reported by /fish/controller" in r.stderr, r.stderr


def fish_run_bridge(
    fish_run: Callable[..., subprocess.CompletedProcess[str]],
    env: dict[str, str],
    out: Path,
    domain_id: int,
    duration: float,
    emulator_args: str,
    tmp: Path,
) -> tuple[subprocess.CompletedProcess[str], dict[str, Any], dict[str, Any]]:
    env = dict(env)
    env["FISH_EMULATOR_ARGS"] = (
        f"--stats {tmp / 'emu.json'} --state-log {tmp / 'states.csv'} {emulator_args}"
    )
    env["FISH_BRIDGE_STATS"] = str(tmp / "bridge.json")
    r = fish_run(
        [
            "--realtime",
            "--bridge",
            "emulator",
            "--duration",
            str(duration),
            "--out",
            str(out),
            "--domain-id",
            str(domain_id),
            "--quiet",
        ],
        env,
        timeout=120.0 + duration,
    )
    emu = json.loads((tmp / "emu.json").read_text())
    bridge = json.loads((tmp / "bridge.json").read_text())
    return r, emu, bridge


@pytest.mark.slow
def test_bridge_end_to_end_through_the_graph(
    tmp_path: Path,
    fish_env: dict[str, str],
    domain_id: int,
    fish_run: Callable[..., subprocess.CompletedProcess[str]],
) -> None:
    out = tmp_path / "bag"
    r, emu, bridge = fish_run_bridge(fish_run, fish_env, out, domain_id, 5.0, "", tmp_path)
    assert_run_done(r)
    data = read_bag(out)
    assert tp.POSE.name in data.topics and tp.FIN.name in data.topics
    pose, fin = data[tp.POSE.name], data[tp.FIN.name]
    assert 450 <= len(pose["t"]) <= 700  # 5 s at 100 Hz; the stop takes a moment
    assert np.isin(np.round(fin["t"] * 1e9), np.round(pose["t"] * 1e9)).mean() > 0.99
    assert assert_only_genuine_states(out, tmp_path / "states.csv") == len(pose["t"])
    assert bridge["link_rx"]["rejected"] == 0 and bridge["reboots"] == 0
    # the link's whole-millimetre pose goes through the guidance's pose filter (design.md 6.2)
    params = yaml.safe_load((out / "ros_params.yaml").read_text())
    gains = params["/fish/guidance"]["ros__parameters"]["gains"]
    assert gains["pose_filter"] == LINK_POSE_FILTER, gains
    assert f"gains.pose_filter = {LINK_POSE_FILTER:g} rad/s" in r.stderr, r.stderr
    # every FISH_TAIL (10 Hz) after the first state went out on /fish/fin/state
    assert 30 <= bridge["tails_published"] <= 70, bridge["tails_published"]
    counters = {k: v for k, v in emu.items() if isinstance(v, int)}  # for a failure's message
    assert emu["cmd_accepted"] >= 0.9 * emu["armed_ticks"], counters  # it followed the graph
    assert emu["latency_ms"]["p50"] >= (50 + 36) * BYTE_S * 1e3
    kinds = [e["kind"] for e in emu["events"]]
    assert kinds[0] == "arm" and kinds[-1] == "disarm"  # armed with the graph, disarmed at stop
    a = subprocess.run(
        [sys.executable, "-m", "launch_scripts.analyze", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert a.returncode == 0, a.stderr
    assert (out / "analysis" / "report.html").exists()


@pytest.mark.slow
def test_link_faults_are_counted_reported_and_recovered(
    tmp_path: Path,
    fish_env: dict[str, str],
    domain_id: int,
    fish_run: Callable[..., subprocess.CompletedProcess[str]],
) -> None:
    # a gap well below the orchestrator's 0.4 s without a command: the controller latches its
    # failsafe (issue 12) and answers with the neutral command, the run goes on (a longer stall
    # or a reboot ends it; those are the standalone tests' subject, the fish's own failsafe the
    # first test's and the last test's)
    faults = (
        "--fault byte_errors@1.5:1.5=0.002 --fault drop@3.5:1=0.05 --fault duplicate@5:1=0.1 "
        "--fault stall@6.5:0.2"
    )
    out = tmp_path / "bag"
    r, emu, bridge = fish_run_bridge(fish_run, fish_env, out, domain_id, 9.0, faults, tmp_path)
    assert_run_done(r)
    rx = bridge["link_rx"]
    assert rx["crc_errors"] + rx["bad_signature"] > 0  # byte errors, up
    assert emu["link_rx"]["crc_errors"] + emu["link_rx"]["bad_signature"] > 0  # ... and down
    assert rx["seq_gaps"] > 0 and rx["replayed"] > 0  # drops, duplicates
    ev_emu = {e["kind"]: e for e in emu["events"]}
    ev_br = bridge["events"]

    def first_after(kind: str, t: float) -> float:
        return min(e["t_mono"] for e in ev_br if e["kind"] == kind and e["t_mono"] >= t)

    stall = ev_emu["stall_start"]["t_mono"]
    print(
        f"FIGURE stall -> link lost {first_after('link_lost', stall) - stall:.3f} s; "
        f"bridge rx {bridge['link_rx']}; fish rx {emu['link_rx']}"
    )
    assert first_after("link_lost", stall) - stall <= 0.2  # reported within 0.2 s
    assert first_after("link_up", stall) - stall < 0.5  # and back after the 0.2 s stall
    pose = read_bag(out)[tp.POSE.name]
    t_stall_run = ev_emu["stall_start"]["t_run"]
    assert np.sum(pose["t"] > t_stall_run + 0.5) > 100  # states flow again
    assert_only_genuine_states(out, tmp_path / "states.csv")


@pytest.mark.slow
def test_ten_thousand_garbage_frames_are_refused_and_counted(
    tmp_path: Path,
    fish_env: dict[str, str],
    domain_id: int,
    fish_run: Callable[..., subprocess.CompletedProcess[str]],
) -> None:
    out = tmp_path / "bag"
    r, emu, bridge = fish_run_bridge(
        fish_run,
        fish_env,
        out,
        domain_id,
        9.0,
        "--baud 921600 --fault garbage@1:6=10000",
        tmp_path,
    )
    assert_run_done(r)
    sent = sum(emu["garbage_sent"].values())
    assert sent >= 9_900  # the last tick's share may fall past the fault window
    rx = bridge["link_rx"]
    assert rx["frames"] > 0
    refused = rx["rejected"] + bridge["states_rejected_repeated"]
    assert refused >= sent - emu["garbage_sent"].get("truncated", 0) - emu["garbage_sent"].get(
        "random", 0
    )
    print(f"FIGURE garbage sent {emu['garbage_sent']} ({sent}); bridge rx {rx}")
    n = assert_only_genuine_states(out, tmp_path / "states.csv")
    assert n >= 0.9 * 9.0 * 100 * 0.9


@pytest.mark.slow
class Listener:
    """Receive times of the bridge's poses and its /diagnostics (levels) in this process."""

    def __init__(self, domain_id: int) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        from fish_nodes.msgs import qos_profile

        self.ctx = rclpy.Context()
        rclpy.init(
            context=self.ctx, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO
        )
        self.node = rclpy.create_node("listener", context=self.ctx)
        self.poses: list[float] = []
        self.diags: list[tuple[float, int, str]] = []
        self.node.create_subscription(
            PoseStamped,
            tp.POSE.name,
            lambda _m: self.poses.append(time.monotonic()),
            qos_profile(tp.POSE.qos),
        )

        def on_diag(msg: Any) -> None:
            for st in msg.status:
                if st.name.startswith("fish/serial_bridge"):
                    self.diags.append(
                        (
                            time.monotonic(),
                            st.level[0] if isinstance(st.level, bytes) else int(st.level),
                            st.message,
                        )
                    )

        self.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.running = True
        self.thread.start()

    def _spin(self) -> None:
        while self.running:
            self.executor.spin_once(timeout_sec=0.02)

    def arm_bridge(self) -> None:
        """Call the bridge's ``/fish/plant/arm`` (std_srvs/Trigger) and wait for the answer."""
        from std_srvs.srv import Trigger

        client = self.node.create_client(Trigger, "/fish/plant/arm")
        assert client.wait_for_service(timeout_sec=30)
        future = client.call_async(Trigger.Request())
        t_end = time.monotonic() + 10
        while not future.done() and time.monotonic() < t_end:
            time.sleep(0.05)
        assert future.done()

    def close(self) -> None:
        self.running = False
        self.thread.join(timeout=2)
        self.node.destroy_node()
        self.ctx.try_shutdown()


def test_bridge_reconnects_after_a_replug_and_disarms_on_shutdown(
    tmp_path: Path, key_file: Path, fish_env: dict[str, str], domain_id: int
) -> None:
    listener = Listener(domain_id)
    port = tmp_path / "ttyFISH"
    stats_b, stats_br = tmp_path / "b.json", tmp_path / "br.json"
    emu_a, _ = start_emulator(key_file, "--link", str(port))
    bridge = start_bridge(port, key_file, stats_br, fish_env)
    lines: list[str] = []
    threading.Thread(
        target=lambda: lines.extend(iter(bridge.stderr.readline, "")), daemon=True
    ).start()  # type: ignore[union-attr]

    def wait_link_up(n: int) -> None:
        t_end = time.monotonic() + 60
        while sum("link up" in x for x in lines) < n and time.monotonic() < t_end:
            time.sleep(0.05)
        assert sum("link up" in x for x in lines) >= n, lines

    emu_b = None
    try:
        wait_link_up(1)
        t_end = time.monotonic() + 30
        while len(listener.poses) < 50 and time.monotonic() < t_end:
            time.sleep(0.05)
        assert stop(emu_a) == 0  # unplugged
        time.sleep(0.5)
        emu_b, _ = start_emulator(key_file, "--link", str(port), "--stats", str(stats_b))
        wait_link_up(2)  # re-plugged: the bridge found the new port by itself
        time.sleep(0.5)
        assert stop(bridge) == 0
    finally:
        for p in (bridge, emu_a, emu_b):
            if p is not None and p.poll() is None:
                stop(p)
        listener.close()
    # /diagnostics said "link lost" (ERROR) within 0.2 s of the last pose of the old port
    gaps = np.diff(listener.poses)
    last_before = listener.poses[int(np.argmax(gaps))]
    lost = [t for t, level, msg in listener.diags if level == 2 and t > last_before]
    assert lost and lost[0] - last_before <= 0.2, (lost[:1], last_before)
    print(
        f"FIGURE unplug -> /diagnostics ERROR after the last pose: {lost[0] - last_before:.3f} s"
    )
    br = json.loads(stats_br.read_text())
    kinds = [e["kind"] for e in br["events"]]
    assert kinds.count("port_open") >= 2 and br["reconnects"] >= 1
    assert "port_closed" in kinds and "link_lost" in kinds
    assert br["reboots"] == 1  # a new fish: its clock restarted
    b = json.loads(stats_b.read_text())
    assert b["link_rx"]["frames"] > 0  # the bridge talks to the new fish
    assert "disarm" in [e["kind"] for e in b["events"]]  # sent on SIGINT


@pytest.mark.slow
def test_reboot_and_long_stall_reported_and_recovered_without_a_restart(
    tmp_path: Path, key_file: Path, fish_env: dict[str, str], domain_id: int
) -> None:
    """The bridge alone (no graph): armed through its service, the fish stalls and reboots."""
    stats_e, stats_br = tmp_path / "e.json", tmp_path / "br.json"
    emu, path = start_emulator(  # the fault times count from the arm below
        key_file, "--stats", str(stats_e), "--fault", "stall@1.5:1", "--fault", "reboot@4"
    )
    listener = Listener(domain_id)
    bridge = start_bridge(path, key_file, stats_br, fish_env, stderr=False)
    try:
        listener.arm_bridge()
        time.sleep(7.0)
        assert stop(bridge) == 0
    finally:
        for p in (bridge, emu):
            if p.poll() is None:
                stop(p)
        listener.close()
    assert stop(emu) == 0
    e = json.loads(stats_e.read_text())
    br = json.loads(stats_br.read_text())
    ev = {x["kind"]: x["t_mono"] for x in reversed(e["events"])}  # the first of each kind

    def first_error_after(t: float) -> float:
        lost = [tt for tt, level, m in listener.diags if level == 2 and "link lost" in m]
        return min(tt for tt in lost if tt >= t) - t

    stall, boot = ev["stall_start"], ev["reboot_start"]
    late = [(x["kind"], round(x["t_mono"] - boot, 3)) for x in br["events"] if x["t_mono"] > boot]
    print(
        f"FIGURE stall -> /diagnostics ERROR {first_error_after(stall):.3f} s; "
        f"reboot -> ERROR {first_error_after(boot):.3f} s; bridge events "
        f"{late[:6]}"
    )
    assert first_error_after(stall) <= 0.2
    assert first_error_after(boot) <= 0.2
    assert br["reboots"] == 1 and e["boots"] == 2
    re_armed = [x for x in e["events"] if x["kind"] == "arm" and x["t_mono"] > boot]
    assert re_armed, "the bridge did not re-arm the rebooted fish"
    after = [t for t in listener.poses if t > boot + 1.0]
    assert len(after) > 100  # states flow again: recovered without a restart


@pytest.mark.slow
def test_controller_killed_the_fish_goes_neutral_over_the_link(
    tmp_path: Path,
    key_file: Path,
    fish_env: dict[str, str],
    domain_id: int,
) -> None:
    """The safety rules hold through the bridge: a dead controller -> neutral within 0.5 s."""
    stats = tmp_path / "emu.json"
    emu, path = start_emulator(key_file, "--stats", str(stats))
    env = {**fish_env, "FISH_SIGNING_KEY_FILE": str(key_file)}
    run = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "launch_scripts.run",
            "--realtime",
            "--bridge",
            path,
            "--duration",
            "30",
            "--out",
            str(tmp_path / "bag"),
            "--domain-id",
            str(domain_id),
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert run.stderr is not None
        pid = None
        t_end = time.monotonic() + 60
        while pid is None and time.monotonic() < t_end:
            line = run.stderr.readline()
            if "controller pid" in line:
                pid = int(line.split("controller pid")[1].split(",")[0].split()[0])
        assert pid is not None
        while time.monotonic() < t_end:  # wait until the fish follows commands
            line = run.stderr.readline()
            if "sim t =" in line or not line:
                break
        time.sleep(3.0)
        t_kill = time.monotonic()
        os.kill(pid, signal.SIGKILL)
        run.communicate(timeout=60)
        assert run.returncode == 1
    finally:
        if run.poll() is None:
            stop(run)
        assert stop(emu) == 0
    ev = json.loads(stats.read_text())["events"]
    after = [(e["kind"], round(e["t_mono"] - t_kill, 3)) for e in ev if e["t_mono"] > t_kill]
    print(f"FIGURE controller SIGKILL -> fish events {after}")
    neutral = [
        e["t_mono"] for e in ev if e["kind"] in ("disarm", "failsafe") and e["t_mono"] > t_kill
    ]
    assert neutral and neutral[0] - t_kill <= 0.5


class FinDriver(Listener):
    """A controller stand-in: answers every pose of the bridge with a swimming fin command."""

    def __init__(self, domain_id: int) -> None:
        super().__init__(domain_id)
        from geometry_msgs.msg import PoseStamped, Vector3Stamped

        from fish_nodes.msgs import qos_profile

        self.sending = True
        self.last_sent: float | None = None
        pub = self.node.create_publisher(Vector3Stamped, tp.FIN.name, qos_profile(tp.FIN.qos))

        def answer(msg: PoseStamped) -> None:
            if not self.sending:
                return
            cmd = Vector3Stamped()
            cmd.header = msg.header
            cmd.vector.x, cmd.vector.y, cmd.vector.z = 2.0, 0.1, 0.3
            pub.publish(cmd)
            self.last_sent = time.monotonic()

        self.node.create_subscription(PoseStamped, tp.POSE.name, answer, qos_profile(tp.POSE.qos))


def test_bridge_keeps_the_runs_cmd_timeout_on_the_host(
    tmp_path: Path, key_file: Path, fish_env: dict[str, str], domain_id: int
) -> None:
    """Rule P on the host: the run's safety.cmd_timeout (0.3 s here) stops the fish before the
    firmware's own (1 s here), which the bridge does not change (issue 12 gap: the parameter
    was declared and ignored). The margins leave the stand-in controller, a Python thread on
    a loaded machine, up to 0.3 s of lag before its commands count as too old."""
    stats_e, stats_br = tmp_path / "e.json", tmp_path / "br.json"
    emu, path = start_emulator(key_file, "--stats", str(stats_e), "--cmd-timeout", "1.0")
    driver = FinDriver(domain_id)
    bridge = start_bridge(path, key_file, stats_br, fish_env, "-p", "safety.cmd_timeout:=0.3")
    lines: list[str] = []
    threading.Thread(
        target=lambda: lines.extend(iter(bridge.stderr.readline, "")), daemon=True
    ).start()  # type: ignore[union-attr]
    try:
        driver.arm_bridge()
        time.sleep(2.0)  # the fish swims on the driver's commands
        driver.sending = False  # the controller stops answering
        time.sleep(1.5)
        assert stop(bridge) == 0
    finally:
        for p in (bridge, emu):
            if p.poll() is None:
                stop(p)
        driver.close()
    assert stop(emu) == 0
    last = driver.last_sent
    assert last is not None
    e = json.loads(stats_e.read_text())
    br = json.loads(stats_br.read_text())
    host = [x for x in br["events"] if x["kind"] == "host_failsafe"]
    assert host, (br["events"][-6:], lines[-5:])
    assert "cmd_timeout 0.3 s" in host[0]["reason"] and "no valid command" in host[0]["reason"]
    fish = [(x["kind"], x["t_mono"] - last) for x in e["events"] if x["t_mono"] > last]
    disarm = [t for kind, t in fish if kind == "disarm"]
    firmware = [t for kind, t in fish if kind == "failsafe"]
    print(
        f"FIGURE last command -> bridge host failsafe {host[0]['t_mono'] - last:.3f} s, fish "
        f"disarmed {disarm[:1]} s (firmware failsafe {firmware[:1]})"
    )
    assert 0.25 <= host[0]["t_mono"] - last <= 0.45, host
    assert disarm and disarm[0] <= 0.6, fish  # the fish stopped well before its own 1 s
    assert not [t for t in firmware if t < disarm[0]], fish
    assert any("host failsafe" in x or "neutral fin command" in x for x in lines), lines[-5:]
