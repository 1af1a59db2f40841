"""`fish-run --engine core` as a user runs it: a real process, exit codes, clear errors."""

from __future__ import annotations

import importlib.util
import math
import subprocess
import sys
from pathlib import Path

import pytest

from fish_system.bag import read_bag
from launch_scripts import run

pytestmark = pytest.mark.unit

SINE = Path(__file__).resolve().parents[2] / "src" / "fish_system" / "scenarios" / "sine.yaml"


def fish_run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "launch_scripts.run", "--engine", "core", "--quiet", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


def scenario_with(tmp_path: Path, old: str, new: str) -> Path:
    text = SINE.read_text()
    assert old in text
    path = tmp_path / "s.yaml"
    path.write_text(text.replace(old, new))
    return path


def test_short_run_writes_a_bag(tmp_path: Path) -> None:
    out = tmp_path / "bag"
    r = fish_run("--duration", "2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "tracking error" in r.stdout
    data = read_bag(out)
    assert len(data["/fish/fin/command"]["t"]) == 200
    assert (out / "metrics.json").is_file()


def test_existing_out_refused(tmp_path: Path) -> None:
    r = fish_run("--duration", "1", "--out", str(tmp_path))
    assert r.returncode == 2
    assert str(tmp_path) in r.stderr and "exists" in r.stderr


def test_unknown_scenario_key(tmp_path: Path) -> None:
    path = scenario_with(tmp_path, "control_rate: 100.0", "control_rate: 100.0\nspeeed: 3")
    r = fish_run("--scenario", str(path), "--out", str(tmp_path / "b"))
    assert r.returncode == 2
    assert "speeed" in r.stderr


def test_negative_gain_named(tmp_path: Path) -> None:
    path = scenario_with(tmp_path, "    acq_window:", "    k_x: -1.0\n    acq_window:")
    r = fish_run("--scenario", str(path), "--out", str(tmp_path / "b"))
    assert r.returncode == 2
    assert "k_x" in r.stderr and "-1" in r.stderr


def test_nan_in_scenario(tmp_path: Path) -> None:
    path = scenario_with(tmp_path, "omega: 1.0", "omega: .nan")
    r = fish_run("--scenario", str(path), "--out", str(tmp_path / "b"))
    assert r.returncode == 2
    assert "omega" in r.stderr


def test_infeasible_trajectory_refused_before_the_run(tmp_path: Path) -> None:
    # a circle of radius 0.3 m at 0.08 m/s: curvature 3.3 1/m, the fish turns at 1.08 1/m
    csv = tmp_path / "tight.csv"
    rows = ["t,x,y"]
    for k in range(0, 401):
        t = 0.1 * k
        a = 0.08 * t / 0.3
        rows.append(f"{t},{0.3 * math.sin(a)},{0.3 * (1 - math.cos(a))}")
    csv.write_text("\n".join(rows) + "\n")
    out = tmp_path / "b"
    r = fish_run("--trajectory", str(csv), "--duration", "30", "--out", str(out))
    assert r.returncode == 2
    assert "infeasible at t=" in r.stderr and "curvature" in r.stderr and "limit" in r.stderr
    assert not out.exists()  # refused before the run: nothing half-written


def test_malformed_csv(tmp_path: Path) -> None:
    csv = tmp_path / "bad.csv"
    csv.write_text("time,x,y\n0,0,0\n")
    r = fish_run("--trajectory", str(csv), "--out", str(tmp_path / "b"))
    assert r.returncode == 2
    assert "t,x,y" in r.stderr


def test_graph_engine_without_ros_is_refused_with_the_install_hint(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Without the `ros` extra, a graph engine names what is missing and how to get it."""
    real = importlib.util.find_spec
    monkeypatch.setattr(
        run.importlib.util, "find_spec", lambda name: None if name == "rclpy" else real(name)
    )
    out = tmp_path / "bag"
    assert run.main(["--engine", "processes", "--duration", "1", "--out", str(out)]) == 2
    assert "pip install -e '.[ros]'" in capsys.readouterr().err
    assert not out.exists()


def test_stall_timeout_is_checked(tmp_path: Path) -> None:
    r = fish_run("--stall-timeout", "0.1", "--out", str(tmp_path / "b"))
    assert r.returncode == 2
    assert "--stall-timeout 0.1 s must be within 0.5..3600 s" in r.stderr
    r = fish_run("--stall-timeout", "5", "--out", str(tmp_path / "c"))  # fish_run: --engine core
    assert r.returncode == 2 and "graph engine" in r.stderr and "not core" in r.stderr
    assert not (tmp_path / "b").exists() and not (tmp_path / "c").exists()
