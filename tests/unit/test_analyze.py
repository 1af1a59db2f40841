"""fish-analyze (fish_system.analysis) on synthetic bags with known errors, through tmp_path."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fish_msgs_py import topics as tp
from fish_system.analysis import FIGURES, analyze_bag, plot_trajectories
from fish_system.bag import BagRecorder, read_bag
from launch_scripts.analyze import main

pytestmark = pytest.mark.unit

DT = 0.01
N = 1000  # 10 s at 100 Hz
Y_OFFSET = 0.01  # pose = reference + (0, 0.01) m
D_OFFSET = (0.0005, -0.002, 0.0001)  # d_hat = d + this
D_AMP = (0.02, 0.02, 0.0013)
CURRENT = (0.0, -0.02)
CURRENT_OFFSET = (0.001, 0.0)  # current estimate = truth + this
U_OFFSET = 0.002  # u = u_r + this
V_LATERAL = 0.003  # v = this (v_r = 0)
F_LOW = 2.8  # Hz in the second half; the first half sits at f_max


def _signals(t: float, n: int, f_max: float) -> dict[str, tuple[float, ...]]:
    """Every topic's values at t of an n-step bag, with the known errors of the constants."""
    xd, yd = 0.08 * t, 0.2 * math.sin(0.2 * t)
    psid = math.atan2(0.04 * math.cos(0.2 * t), 0.08)
    ur = 0.08 + 0.01 * math.sin(t)
    d = (D_AMP[0] * math.sin(t), D_AMP[1] * math.cos(t), D_AMP[2] * math.sin(t))
    first_half = t < n * DT / 2 - DT / 2
    first_quarter = t < n * DT / 4 - DT / 2
    return {
        tp.POSE.name: (xd, yd + Y_OFFSET, psid),
        tp.TWIST.name: (ur + U_OFFSET, V_LATERAL, 0.01),
        tp.REF_POSE.name: (xd, yd, psid),
        tp.REF_TWIST.name: (ur, 0.0, 0.01),
        tp.WRENCH.name: (0.1, 0.01, 0.001),
        tp.FIN.name: (
            f_max if first_half else F_LOW,
            math.pi / 4 if first_quarter else 0.3 * math.sin(t),
            math.pi / 4,
        ),
        tp.DIST_HAT.name: tuple(a + b for a, b in zip(d, D_OFFSET, strict=True)),
        tp.CURRENT_HAT.name: (CURRENT[0] + CURRENT_OFFSET[0], CURRENT[1] + CURRENT_OFFSET[1], 0.0),
        tp.DIST_TRUE.name: d,
        tp.CURRENT_TRUE.name: (*CURRENT, 0.0),
        tp.REF_PHASE.name: (1.0, 0.0, t),  # tracking, the reference clock started at t = 0
    }


def _write(bag: BagRecorder, spec: tp.TopicSpec, t: float, values: tuple[float, ...]) -> None:
    writer = {
        tp.POSE_STAMPED: bag.write_pose,
        tp.TWIST_STAMPED: bag.write_twist,
        tp.WRENCH_STAMPED: bag.write_wrench,
        tp.VECTOR3_STAMPED: bag.write_vector3,
    }[spec.msg_type]
    writer(spec, t, *map(float, values))


def make_bag(
    path: Path,
    topics: tuple[tp.TopicSpec, ...] = tp.ALL_TOPICS,
    n: int = N,
    f_max: float = 3.3,
    pose_shift: float = 0.0,
) -> Path:
    """A synthetic bag of ``n`` control steps; ``pose_shift`` [s] stamps the pose apart."""
    with BagRecorder(path, topics) as bag:
        for k in range(n):
            t = k * DT
            sig = _signals(t, n, f_max)
            for spec in topics:
                stamp = t + pose_shift if spec.name == tp.POSE.name else t
                _write(bag, spec, stamp, sig[spec.name])
    return path


@pytest.fixture(scope="module")
def full(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    root = tmp_path_factory.mktemp("full")
    bag = make_bag(root / "bag")
    return root / "out", analyze_bag(bag, root / "out")


@pytest.fixture(scope="module")
def no_truth(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    root = tmp_path_factory.mktemp("no_truth")
    topics = tuple(s for s in tp.ALL_TOPICS if not s.name.startswith("/fish/truth/"))
    bag = make_bag(root / "bag", topics)
    return bag / "analysis", analyze_bag(bag, None)


# --- numbers --------------------------------------------------------------------------------
def test_tracking_error_is_the_constant_offset(full: tuple[Path, dict[str, Any]]) -> None:
    _, r = full
    assert_allclose(r["tracking_rms_m"], Y_OFFSET, rtol=1e-9)
    assert_allclose(r["tracking_max_m"], Y_OFFSET, rtol=1e-9)
    fig = r["figures"]["tracking_error"]
    assert_allclose(fig["rms_after_2s_m"], Y_OFFSET, rtol=1e-9)
    assert_allclose(fig["max_after_2s_m"], Y_OFFSET, rtol=1e-9)
    assert fig["fraction_below_limit_after_2s"] == 0.0  # 0.01 m > 0.0099 m
    assert fig["settling_time_s"] is None
    assert r["settling_time_s"] is None
    assert_allclose(
        math.hypot(fig["along_track_rms_m"], fig["cross_track_rms_m"]), Y_OFFSET, rtol=1e-9
    )
    assert_allclose(fig["heading_error_rms_rad"], 0.0, atol=1e-12)
    assert_allclose(fig["limit_m"], 0.0099)
    assert fig["interpolated_reference"] is False
    assert_allclose(r["figures"]["trajectory"]["inset_rms_error_m"], Y_OFFSET, rtol=1e-9)


def test_observer_error_is_the_known_constant(full: tuple[Path, dict[str, Any]]) -> None:
    _, r = full
    fig = r["figures"]["disturbance"]
    for axis, off, amp in zip(("fx", "fy", "tz"), D_OFFSET, D_AMP, strict=True):
        assert_allclose(r["observer"][axis]["rms_error"], abs(off), rtol=1e-6)
        assert_allclose(fig[axis]["rms_error"], abs(off), rtol=1e-6)
        assert_allclose(fig[axis]["peak_error"], abs(off), rtol=1e-6)
        assert_allclose(fig[axis]["mean_error"], off, rtol=1e-6)
        assert_allclose(fig[axis]["rms_error_over_amplitude"], abs(off) / amp, rtol=1e-3)
    # fx: 0.0005 <= 5 % of 0.02 from the start; fy: 0.002 > 0.001 never
    assert fig["fx"]["within_tolerance_from_s"] == 0.0
    assert fig["fy"]["within_tolerance_from_s"] is None


def test_current_error_is_the_known_constant(full: tuple[Path, dict[str, Any]]) -> None:
    _, r = full
    assert_allclose(r["current_rms_error_mps"], CURRENT_OFFSET[0], rtol=1e-6)
    fig = r["figures"]["current"]
    assert_allclose(fig["rms_error_mps"], CURRENT_OFFSET[0], rtol=1e-6)
    assert_allclose(fig["vx_mean_error_mps"], CURRENT_OFFSET[0], rtol=1e-6)
    assert_allclose(fig["vy_mean_error_mps"], 0.0, atol=1e-12)
    assert_allclose(fig["true_magnitude_max_mps"], 0.02)
    assert fig["converged_from_s"] == 0.0  # 0.001 <= 10 % of 0.02 throughout


def test_velocity_errors_are_the_known_constants(full: tuple[Path, dict[str, Any]]) -> None:
    _, r = full
    err = r["figures"]["velocity_error"]
    for key in ("u_error_mps", "u_error_all_mps"):
        assert_allclose([err[key][s] for s in ("min", "max", "mean", "rms")], U_OFFSET, rtol=1e-6)
    for key in ("v_error_mps", "v_error_all_mps"):
        assert_allclose(err[key]["rms"], V_LATERAL, rtol=1e-9)
    vel = r["figures"]["velocity"]
    assert_allclose(vel["v_mps"]["max"], V_LATERAL)
    assert_allclose(vel["u_mps"]["max"], 0.08 + 0.01 + U_OFFSET, atol=1e-4)
    assert_allclose(vel["u_mps"]["min"], 0.08 - 0.01 + U_OFFSET, atol=1e-4)


def test_fin_saturation_fractions(full: tuple[Path, dict[str, Any]]) -> None:
    _, r = full
    assert_allclose(r["freq_saturated_fraction"], 0.5)
    assert_allclose(r["bias_saturated_fraction"], 0.25)
    assert r["fin_within_limits"] is True
    fin = r["figures"]["fin"]
    assert_allclose(fin["freq_saturated_fraction"], 0.5)
    assert_allclose(fin["bias_saturated_fraction"], 0.25)
    assert_allclose(fin["longest_freq_saturation_s"], N / 2 * DT, rtol=1e-6)
    assert_allclose(fin["longest_bias_saturation_s"], N / 4 * DT, rtol=1e-6)
    assert_allclose(fin["frequency_hz"]["max"], 3.3)
    assert_allclose(fin["frequency_hz"]["min"], F_LOW)
    assert_allclose([fin["f_max_hz"], fin["bias_max_rad"]], [3.3, math.pi / 4])


def test_params_file_sets_the_fin_limits(tmp_path: Path) -> None:
    params = tmp_path / "fish.yaml"
    params.write_text("f_max: 3.0\n")
    bag = make_bag(tmp_path / "bag", (tp.FIN,), n=200, f_max=3.0)
    r = analyze_bag(bag, tmp_path / "out", params=params)
    assert_allclose(r["freq_saturated_fraction"], 0.5)
    assert_allclose(r["figures"]["fin"]["f_max_hz"], 3.0)
    assert_allclose(r["f_max_hz"], 3.0)


def test_stamps_apart_use_interpolation(tmp_path: Path) -> None:
    """A pose stamped half a step off the reference (a tracker) still gets a tracking error."""
    bag = make_bag(tmp_path / "bag", (tp.POSE, tp.REF_POSE), n=600, pose_shift=DT / 2)
    r = analyze_bag(bag, tmp_path / "out")
    fig = r["figures"]["tracking_error"]
    assert fig["interpolated_reference"] is True
    # pose(t + dt/2) = ref(t) + offset: the interpolated error is the offset plus the
    # reference's motion over half a step (0.08 m/s * 5 ms = 0.4 mm along track)
    assert_allclose(fig["rms_after_2s_m"], math.hypot(Y_OFFSET, 0.08 * DT / 2), rtol=0.05)


# --- files ----------------------------------------------------------------------------------
def test_outputs_are_written(full: tuple[Path, dict[str, Any]]) -> None:
    out, r = full
    assert json.loads((out / "metrics.json").read_text()) == r
    for spec in FIGURES:
        png = out / spec.file
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", spec.file
        assert r["figures"][spec.key]["file"] == spec.file
    assert r["missing"] == []
    assert r["missing_topics"] == []
    assert Path(r["report"]) == out / "report.html"


def test_html_is_self_contained(full: tuple[Path, dict[str, Any]]) -> None:
    out, r = full
    text = (out / "report.html").read_text()
    assert text.count('src="data:image/png;base64,') == len(FIGURES)
    assert 'src="fig' not in text and "http" not in text
    assert "tracking_rms_m" in text  # metrics table
    assert "Nothing missing" in text


def test_bag_without_truth_still_gets_its_report(no_truth: tuple[Path, dict[str, Any]]) -> None:
    out, r = no_truth
    assert out.name == "analysis"  # default BAG_DIR/analysis
    assert r["missing_topics"] == [tp.DIST_TRUE.name, tp.CURRENT_TRUE.name]
    for name in (tp.DIST_TRUE.name, tp.CURRENT_TRUE.name):
        assert any(name in line for line in r["missing"]), name
    text = (out / "report.html").read_text()
    assert tp.DIST_TRUE.name in text and tp.CURRENT_TRUE.name in text
    for spec in FIGURES:  # the estimates are drawn alone
        assert (out / spec.file).is_file(), spec.file
    assert "observer" not in r  # no truth, no observer error
    assert "rms_error" not in r["figures"]["disturbance"]["fx"]
    assert "rms_error_mps" not in r["figures"]["current"]
    assert_allclose(r["tracking_rms_m"], Y_OFFSET, rtol=1e-9)  # the rest is computed
    assert_allclose(r["freq_saturated_fraction"], 0.5)


def test_pose_only_bag_gets_what_it_can(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "bag", (tp.POSE,), n=100)
    r = analyze_bag(bag, tmp_path / "out")
    assert list(r["figures"]) == ["trajectory"]
    assert (tmp_path / "out" / "fig04_trajectory.png").is_file()
    assert not (tmp_path / "out" / "fig08_tracking_error.png").exists()
    assert r["missing_topics"] == [s.name for s in tp.ALL_TOPICS[1:]]
    joined = "\n".join(r["missing"])
    for spec in (tp.REF_POSE, tp.TWIST, tp.FIN, tp.DIST_HAT, tp.CURRENT_HAT):
        assert spec.name in joined, spec.name
    assert "tracking_rms_m" not in r and "freq_saturated_fraction" not in r
    assert (tmp_path / "out" / "report.html").is_file()


def test_topic_of_the_wrong_type_is_ignored(tmp_path: Path) -> None:
    wrong = tp.TopicSpec(tp.POSE.name, tp.VECTOR3_STAMPED, "world", tp.DEFAULT_QOS, "", "")
    with BagRecorder(tmp_path / "bag", (wrong, tp.FIN)) as bag:
        for k in range(50):
            bag.write_vector3(wrong, k * DT, 1.0, 2.0, 3.0)
            bag.write_vector3(tp.FIN, k * DT, 3.0, 0.0, 0.7)
    r = analyze_bag(tmp_path / "bag", tmp_path / "out")
    assert any(tp.POSE.name in n and "expected" in n for n in r["notes"])
    assert list(r["figures"]) == ["fin"]


def test_plot_trajectories_overlays_runs(
    full: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    from matplotlib.figure import Figure

    data = read_bag(Path(full[1]["bag"]))
    pose_only = read_bag(make_bag(tmp_path / "other", (tp.REF_POSE,), n=50))
    fig = Figure(figsize=(6, 4))
    ax = fig.add_subplot()
    missing = plot_trajectories(ax, {"a": data, "b": data, "none": pose_only})
    labels = [str(line.get_label()) for line in ax.get_lines()]
    assert [label for label in labels if not label.startswith("_")] == ["reference", "a", "b"]
    assert missing == [f"trajectory of 'none': no {tp.POSE.name}; not drawn"]
    assert len(ax.child_axes) == 1  # the zoom inset
    assert ax.get_aspect() == 1.0
    fig.savefig(tmp_path / "cmp.png")
    assert np.isfinite(ax.get_xlim()).all()


# --- CLI ------------------------------------------------------------------------------------
def test_cli_missing_directory_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nope"
    assert main([str(missing)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(missing) in err


def test_cli_not_a_bag_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "empty").mkdir()
    (tmp_path / "file.txt").write_text("x")
    for path in (tmp_path / "empty", tmp_path / "file.txt"):
        assert main([str(path)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and str(path) in err


def test_cli_bad_params_exits_2(
    no_truth: tuple[Path, dict[str, Any]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "missing.yaml"
    bag = no_truth[1]["bag"]
    assert main([bag, "--out", str(tmp_path / "o"), "--params", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(bad) in err


def test_cli_reports_missing_on_stderr(
    no_truth: tuple[Path, dict[str, Any]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main([no_truth[1]["bag"], "--out", str(tmp_path / "o")]) == 0
    cap = capsys.readouterr()
    assert tp.DIST_TRUE.name in cap.err and tp.CURRENT_TRUE.name in cap.err
    assert "report:" in cap.out
    assert (tmp_path / "o" / "report.html").is_file()


def test_module_entry_point_exits_2(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "launch_scripts.analyze", str(tmp_path / "absent")],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 2
    assert str(tmp_path / "absent") in proc.stderr


def test_late_window_rms(tmp_path: Path) -> None:
    """The late-window RMS (t >= LATE_FROM) is the offset on a long enough bag, None on a
    short one."""
    from fish_system.bag import read_bag
    from fish_system.metrics import LATE_FROM, compute_metrics

    n = int(round((LATE_FROM + 2.0) / DT))
    topics = (tp.POSE, tp.REF_POSE)
    long = compute_metrics(read_bag(make_bag(tmp_path / "long", topics, n=n)))
    assert_allclose(long["tracking_rms_late_m"], Y_OFFSET, rtol=1e-9)
    short = compute_metrics(read_bag(make_bag(tmp_path / "short", topics, n=100)))
    assert short["tracking_rms_late_m"] is None


def _servo_bag(path: Path, servo_rate: float) -> Path:
    """A 2 s bag: one frequency step to 2 Hz at t = 0 (then held), and the measured tail of a
    servo slewing at ``servo_rate`` Hz/s, every tenth step (the model's is 10 Hz/s)."""
    with BagRecorder(path) as bag:
        for k in range(200):
            t = k / 100.0
            bag.write_vector3(tp.FIN, t, 2.0, 0.0, 0.3)
            if k % 10 == 0:
                bag.write_vector3(tp.TAIL_STATE, t, 0.0, min(servo_rate * t, 2.0), 0.0)
    return path


def test_the_measured_tail_is_checked_against_the_servo_model(tmp_path: Path) -> None:
    same = analyze_bag(_servo_bag(tmp_path / "same", 10.0))["figures"]["fin"]["servo"]
    assert same["tails"] == 20 and same["freq_error_max_hz"] < 1e-9
    assert same["model_f_slew"] == 10.0
    slow = analyze_bag(_servo_bag(tmp_path / "slow", 2.5))["figures"]["fin"]["servo"]
    # at 2.5 Hz/s the servo is 0.75 Hz behind the model at 0.1 s, 1.5 Hz at 0.2 s (the model
    # is at 2 Hz there), then closes the gap by 0.25 Hz every 0.1 s
    assert slow["freq_error_max_hz"] == pytest.approx(1.5)
    assert slow["f_slew_measured"] == pytest.approx(2.5) and slow["f_slew_intervals"] == 7
    assert slow["bias_slew_measured"] is None  # the bias never moved: nothing to measure
    no_tail = analyze_bag(make_bag(tmp_path / "none", n=50))["figures"]["fin"]
    assert "servo" not in no_tail


def test_the_servo_check_holds_a_command_through_a_gap_of_the_recording(tmp_path: Path) -> None:
    # a real-time bag whose commands stop for 0.49 s after a step to 0 Hz (a stalled node): the
    # plant held that command meanwhile and slewed to 0 at 10 Hz/s, so the model must too
    path = tmp_path / "gap"
    with BagRecorder(path) as bag:
        for k in range(200):
            t = k / 100.0
            if not 51 <= k < 100:
                bag.write_vector3(tp.FIN, t, 2.0 if k < 50 else 0.0, 0.0, 0.3)
            if k % 10 == 0:
                f = min(10.0 * t, 2.0) if t <= 0.5 else max(2.0 - 10.0 * (t - 0.5), 0.0)
                bag.write_vector3(tp.TAIL_STATE, t, 0.0, f, 0.0)
    servo = analyze_bag(path)["figures"]["fin"]["servo"]
    assert servo["tails"] == 20 and servo["freq_error_max_hz"] < 1e-9
