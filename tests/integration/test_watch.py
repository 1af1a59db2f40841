"""Live view and fish-replay as processes (issue 15): a WebSocket client watches a real run."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from launch_scripts.foxglove_probe import FoxgloveProbe

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _replay(args: list[str], env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "launch_scripts.replay", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=180,
    )


def test_a_client_receives_every_topic_of_a_real_time_run(
    tmp_path: Path, fish_env: dict[str, str]
) -> None:
    port = _free_port()
    out = tmp_path / "rt"
    proc = subprocess.Popen(
        [sys.executable, "-m", "launch_scripts.run", "--engine", "inprocess", "--realtime",
         "--duration", "5", "--quiet", "--out", str(out), "--foxglove", str(port)],
        env=fish_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    probe = FoxgloveProbe(f"ws://127.0.0.1:{port}", keep_payloads=False).start(timeout=60)
    try:
        assert probe.wait_for_channels(10, timeout=30)
        output, _ = proc.communicate(timeout=120)
    finally:
        received = probe.stop()
    assert proc.returncode == 0, output
    assert f"live view on ws://127.0.0.1:{port}" in output
    counts = json.loads((out / "metrics.json").read_text())["topic_counts"]
    for topic, n in counts.items():
        assert n > 400
        assert received.counts.get(topic, 0) >= 0.99 * n, (topic, received.counts.get(topic), n)


def test_fish_replay_reruns_a_bag_and_refuses_a_bad_one(
    tmp_path: Path,
    fish_env: dict[str, str],
    fish_run: Callable[..., subprocess.CompletedProcess[str]],
) -> None:
    bag = tmp_path / "core"
    done = fish_run(
        ["--engine", "core", "--duration", "1", "--quiet", "--out", str(bag)], fish_env
    )
    assert done.returncode == 0, done.stderr
    rerun = _replay([str(bag), "--rerun", "observer,guidance,controller"], fish_env)
    assert rerun.returncode == 0, rerun.stderr
    assert "/fish/fin/command" in rerun.stdout and "first divergence none" in rerun.stdout
    assert (tmp_path / "core_rerun" / "rerun.json").exists()
    bad = _replay([str(tmp_path / "nothing")], fish_env)
    assert bad.returncode == 2 and "cannot open bag" in bad.stderr
    wrong = _replay([str(bag), "--rerun", "plant"], fish_env)
    assert wrong.returncode == 2 and "plant" in wrong.stderr
    play = _replay([str(bag), "--rate", "4", "--delay", "0.1"], fish_env)
    assert play.returncode == 0, play.stderr
    assert "published" in play.stdout and "p99" in play.stdout
