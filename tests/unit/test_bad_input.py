"""Bad input refused up front (issue 12): exit 2, one message naming value and limit, no files.

``fish-run``'s ``main`` in this process (no ROS needed: every check runs before the engine
starts); each case runs in an empty directory that must still be empty afterwards.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import yaml

from fish_system.scenario import SCENARIO_DIR
from launch_scripts import run

pytestmark = pytest.mark.unit

SINE = yaml.safe_load((SCENARIO_DIR / "sine.yaml").read_text())


def _scenario(tmp: Path, **changes: object) -> Path:
    data = {**SINE, "duration": 2.0, **changes}
    path = tmp / "inputs" / "bad.yaml"
    path.parent.mkdir(exist_ok=True)
    path.write_text(yaml.safe_dump(data))
    return path


def _run(tmp: Path, capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    """fish-run ARGV in ``tmp``: must exit 2 with no traceback and leave no file but inputs."""
    work = tmp / "work"
    work.mkdir(exist_ok=True)
    before = set(tmp.rglob("*"))
    cwd = os.getcwd()
    os.chdir(work)
    try:
        code = run.main(["--engine", "core", "--quiet", *argv])
    finally:
        os.chdir(cwd)
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and err.startswith("fish-run: error: "), err
    assert set(tmp.rglob("*")) == before, "files were written"
    return err


def test_binary_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "inputs" / "bin.yaml"
    p.parent.mkdir()
    p.write_bytes(bytes(range(256)))
    assert "not a text file" in _run(tmp_path, capsys, "--scenario", str(p))


def test_binary_csv(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "inputs" / "bin.csv"
    p.parent.mkdir()
    p.write_bytes(b"t,x,y\n" + bytes(range(128, 256)))
    err = _run(tmp_path, capsys, "--trajectory", str(p))
    assert "not UTF-8 text" in err


def test_csv_starting_before_zero(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "inputs" / "early.csv"
    p.parent.mkdir()
    rows = "\n".join(f"{t:.1f},{0.08 * (t + 5):.4f},0.0" for t in range(-5, 40))
    p.write_text("t,x,y\n" + rows + "\n")
    err = _run(tmp_path, capsys, "--trajectory", str(p), "--duration", "2")
    assert "t = -5 s" in err and "t >= 0" in err


@pytest.mark.parametrize(
    "out", ["/proc/fish-bag", "FILE/bag"], ids=["under-proc", "under-a-regular-file"]
)
def test_out_that_cannot_be_created(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], out: str
) -> None:
    if out.startswith("FILE"):
        (tmp_path / "inputs").mkdir()
        f = tmp_path / "inputs" / "a_file"
        f.write_text("x")
        out = str(f / "bag")
    err = _run(tmp_path, capsys, "--duration", "2", "--out", out)
    assert "--out" in err


@pytest.mark.parametrize(
    ("cmd", "expect"),
    [("no-such-bridge-program --port x", "not found on PATH"), ("bridge 'open", "does not parse")],
)
def test_bad_plant_cmd(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], cmd: str, expect: str
) -> None:
    work = tmp_path / "work"
    work.mkdir()
    code = run.main(["--engine", "processes", "--realtime", "--plant-cmd", cmd, "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and expect in err and "Traceback" not in err, err
    assert not any(work.iterdir())


@pytest.mark.parametrize(
    ("changes", "expect"),
    [
        ({"observer": {"K": 1e9}}, "observer.K=1000000000.0 is outside its limits: must be > 0"),
        (
            {"disturbances": [{"type": "current_constant", "velocity": [100.0, 0.0]}]},
            "must be <= 3 m/s",
        ),
        (
            {"initial_state": {"offset": [1e9, 0.0, 0.0], "nu": [0.05, 0.0, 0.0]}},
            "initial_state.offset[0]=1000000000.0 is outside its limits: |x| must be <= 100 m",
        ),
        (
            {"initial_state": {"offset": [0.0, 0.0, 0.0], "nu": [50.0, 0.0, 0.0]}},
            "|u| must be <= 4.5 m/s",
        ),
        ({"events": [{"t": 5.0, "action": "observer_off"}]}, "must be < 2 s (the duration)"),
        ({"duration": 0.001}, "gives 0 control steps at 100 Hz: must be >= 0.02 s"),
    ],
    ids=["observer-gain", "current", "offset", "twist", "event-after-end", "empty-bag"],
)
def test_physical_limits(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], changes: dict[str, object], expect: str
) -> None:
    err = _run(tmp_path, capsys, "--scenario", str(_scenario(tmp_path, **changes)))
    assert expect in err, err


def test_duplicate_yaml_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = _scenario(tmp_path)
    p.write_text(p.read_text() + "seed: 7\nseed: 8\n")
    err = _run(tmp_path, capsys, "--scenario", str(p))
    assert "duplicate key 'seed'" in err


def test_a_good_scenario_still_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The checks refuse only bad input: the same scenario file runs (exit 0, a bag)."""
    p = _scenario(tmp_path)
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        code = run.main(["--engine", "core", "--quiet", "--scenario", str(p), "--out", "bag"])
    finally:
        os.chdir(cwd)
    assert code == 0, capsys.readouterr().err
    assert (tmp_path / "bag" / "metadata.yaml").is_file()
