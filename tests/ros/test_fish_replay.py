"""fish-replay (issue 15) over DDS in one process: playback and the re-run of the control side."""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest
import rclpy
import yaml

from fish_msgs_py.cdr import stamp_ns
from fish_msgs_py.topics import CLOCK, DIST_HAT, FIN, RECORDED_TOPICS
from fish_nodes.base import make_executor
from fish_nodes.msgs import MSG_TYPES, qos_profile
from fish_nodes.replay_node import PlaybackNode
from fish_system.bag import read_bag
from fish_system.core_runner import run_core
from fish_system.replay import read_messages
from fish_system.scenario import load_scenario
from launch_scripts import replay

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def core_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("core") / "bag"
    run_core(load_scenario("sine").with_overrides(duration=2.0), out, progress=False)
    return out


def test_playback_publishes_the_recorded_bytes_and_clock(
    core_bag: Path, ros_context: rclpy.Context
) -> None:
    messages = [m for m in read_messages(core_bag) if m.log_ns <= 300_000_000]  # 0.3 s
    node = PlaybackNode({m.topic: m.msg_type for m in messages}, context=ros_context)
    sub_node = rclpy.create_node("probe", context=ros_context)
    got: dict[str, list[bytes]] = {}
    clock: list[int] = []
    subs = []
    for spec in RECORDED_TOPICS:  # the measured tail is played back too
        if spec.name in node.topics:
            sub = sub_node.create_subscription(
                MSG_TYPES[spec.msg_type],
                spec.name,
                lambda raw, n=spec.name: got.setdefault(n, []).append(raw),
                qos_profile(spec.qos, 1000),
                raw=True,
            )
            subs.append(sub)
    subs.append(
        sub_node.create_subscription(
            MSG_TYPES[CLOCK.msg_type],
            CLOCK.name,
            lambda raw: clock.append(stamp_ns(raw)),
            qos_profile(CLOCK.qos, 1000),
            raw=True,
        )
    )
    executor = make_executor(ros_context)
    executor.add_node(sub_node)
    deadline = time.monotonic() + 10.0

    def matched() -> bool:
        """Both sides of every topic and /clock matched. The writer's count alone is not
        enough: CI once saw the /clock writer matched and its reader not yet, and every
        /clock sample of the play was dropped (2026-12-25)."""
        writers = min(node.subscriber_counts().values()) >= 1
        clock_writer = (node.clock_subscriber_count() or 0) >= 1
        return writers and clock_writer and all(s.get_publisher_count() >= 1 for s in subs)

    while not matched() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    assert matched() and node.clock_subscriber_count() == 1
    time.sleep(0.3)
    t0 = time.perf_counter()
    result = replay.play(messages, node, rate=1.0)
    elapsed = time.perf_counter() - t0
    deadline = time.monotonic() + 3.0
    stamps = sorted({m.log_ns for m in messages})
    while (
        sum(map(len, got.values())) < len(messages) or len(clock) < len(stamps)
    ) and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    executor.remove_node(sub_node)
    sub_node.destroy_node()
    node.destroy_node()
    assert result["published"] == len(messages)
    for topic in node.topics:
        assert got[topic] == [m.data for m in messages if m.topic == topic]  # as recorded
    assert clock == stamps  # one /clock per stamp
    assert 0.29 <= elapsed < 1.0  # at 1x: 0.3 s of recording takes 0.3 s
    # the publish timing is a figure (fish-replay prints it), not a bound of a test: a loaded
    # machine gave p99 15 ms here against 1-2 ms idle
    p99 = result["publish_timing"]["p99_ms"]
    print(f"FIGURE replay publish timing p99 {p99:.2f} ms")
    assert math.isfinite(p99)


def _rerun(bag: Path, tmp: Path, params: Path | None = None) -> dict[str, float]:
    members = [replay.RERUNNABLE[n] for n in ("observer", "guidance", "controller")]
    diffs, out, info = replay.rerun(bag, members, params=params, out=tmp)
    assert info["steps"] == 200
    data = read_bag(out)
    assert data.has("/rerun" + FIN.name) and data.has(FIN.name)
    assert (out / "ros_params.yaml").exists() and (out / "rerun.json").exists()
    return {d.topic: d.max for d in diffs} | {
        f"{d.topic}@first": d.first_divergence_s or -1.0 for d in diffs
    }


def test_rerun_of_a_lockstep_bag_reproduces_the_fin_commands(
    core_bag: Path, tmp_path: Path, domain_id: int
) -> None:
    maxima = _rerun(core_bag, tmp_path / "same")
    assert maxima[FIN.name] <= 1e-9
    assert maxima[DIST_HAT.name] <= 1e-9
    assert all(v <= 1e-9 for k, v in maxima.items() if "@" not in k)


def test_rerun_with_other_parameters_shows_where_they_diverge(
    core_bag: Path, tmp_path: Path, domain_id: int
) -> None:
    doc = yaml.safe_load((core_bag / "ros_params.yaml").read_text())
    doc["/fish/observer"]["ros__parameters"]["observer_gain"] = 3.0  # not the recorded 0.78
    params = tmp_path / "other.yaml"
    params.write_text(yaml.safe_dump(doc))
    maxima = _rerun(core_bag, tmp_path / "other", params=params)
    assert maxima[DIST_HAT.name] > 1e-6
    assert maxima[f"{DIST_HAT.name}@first"] >= 0.0  # a first divergence is named
    assert maxima[FIN.name] > 1e-9  # the commands follow the new estimate
