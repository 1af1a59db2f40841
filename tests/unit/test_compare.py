"""fish-compare (launch_scripts/compare.py): tables, ranking, ablation jobs, errors."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from fish_system import comparison as C
from fish_system.metrics import SCORED_WINDOW, STEADY_FROM, reduction_pct
from fish_system.scenario import load_scenario
from launch_scripts import compare as compare_cli

pytestmark = pytest.mark.unit


def test_two_controllers_one_short_scenario(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cmp"
    rc = compare_cli.main(
        [
            "--controllers",
            "pid,dob_asmc",
            "--scenarios",
            "tuning",
            "--duration",
            "6",
            "--start",
            "paper",  # 6 s end before an acquisition would: the paper's start scores them
            "--no-ablations",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    with (out / "results.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == [c[0] for c in C.COLUMNS]
    assert [(r["scenario"], r["controller"]) for r in rows] == [
        ("tuning", "pid"),
        ("tuning", "dob_asmc"),
    ]
    for r in rows:
        assert float(r["rms_mm"]) > 0.0 and float(r["max_mm"]) >= float(r["rms_mm"])
        assert float(r["ctrl_ms"]) > 0.0
        assert r["solve_ms"] == ""  # no optimiser in these two
    assert rows[0]["obs_fx_mN"] == ""  # pid has no observer
    assert float(rows[1]["obs_fx_mN"]) >= 0.0
    md = (out / "results.md").read_text()
    for key, header, _ in C.COLUMNS:
        if key not in ("ended", "error"):  # those two only where some run has one
            assert f" {header} |" in md
    assert "| tuning | pid |" in md and "| tuning | dob_asmc |" in md
    assert "## Ranking" in md and "**tuning**" in md
    summary = json.loads((out / "summary.json").read_text())
    # 6 s cannot hold the fixed 25 s window: nothing is ranked, both are listed as unranked
    assert summary["ranking"]["tuning"] == []
    assert sorted(summary["unranked"]["tuning"]) == ["dob_asmc", "pid"]
    assert all(r["win_rms_mm"] == "" for r in rows)
    assert (out / "fig_tuning.png").stat().st_size > 10_000
    assert (out / "runs" / "tuning__pid" / "metrics.json").is_file()
    assert "tuning:" in capsys.readouterr().out


def test_ablations_end_to_end(tmp_path: Path) -> None:
    """Fig. 4 and Fig. 5 over the fixed window: the jobs, the reductions and the figures."""
    out = tmp_path / "abl"
    duration = STEADY_FROM + SCORED_WINDOW + 1.0  # the shortest run that holds the window
    summary = C.compare(
        controllers=["dob_asmc"],
        scenarios=["tuning"],
        out=out,
        duration=duration,
        switch_time=1.5,
        ablation_scenario="tuning",
        start="paper",  # the clock at 0, so the window fits the short run
    )
    abl = summary["ablations"]
    assert abl["window_s"] == [STEADY_FROM, STEADY_FROM + SCORED_WINDOW]
    f4, f5 = abl["fig4"], abl["fig5"]
    assert f4["runs"]["on"] == "tuning__dob_asmc"  # the table's run is reused
    assert f5["runs"]["asmc"] == "tuning__dob_asmc"
    for v in (*f4["rms_mm"].values(), *f5["rms_mm"].values()):
        assert v is not None and v > 0.0
    assert f4["reduction_pct"] == pytest.approx(
        100.0 * (1.0 - f4["rms_mm"]["on"] / f4["rms_mm"]["off"])
    )
    assert f5["reduction_pct"] == pytest.approx(
        100.0 * (1.0 - f5["rms_mm"]["asmc"] / f5["rms_mm"]["smc"])
    )
    for name in ("fig04_observer_ablation.png", "fig05_smc_vs_asmc.png", "fig_tuning.png"):
        assert (out / name).is_file()
    md = (out / "results.md").read_text()
    assert "Fig. 4" in md and "paper 95.6 %" in md and "paper 82.3 %" in md


def test_ablation_jobs_switch_observer_and_disturbance() -> None:
    sine = load_scenario("sine")
    jobs = C.build_jobs(["dob_smc"], [sine], switch_time=15.0)
    roles = {j.role: j.scenario for j in jobs}
    # dob_smc's table run is Fig. 5's: no extra job for it
    assert set(roles) == {"table", "fig4_switch", "fig4_off", "fig4_on", "fig5_asmc"}
    sw = roles["fig4_switch"]
    assert sw.controller == "dob_asmc" and sw.seed == sine.seed
    assert not sw.observer_active(14.99) and sw.observer_active(15.0)
    assert not roles["fig4_off"].observer_active(sine.duration)
    assert roles["fig4_on"].observer_active(0.0)
    five = roles["fig5_asmc"]  # the same disturbances throughout, from t = 0
    assert five.controller == "dob_asmc" and five.disturbance_specs() == sine.disturbance_specs()
    assert five.gains["acq_timeout"] == C.acquisition_timeout(sine.duration)
    with pytest.raises(C.CompareError, match="steady window"):
        C.build_jobs(["pid"], [sine], duration=18.0, switch_time=15.0)


def test_ranking_and_paper_differences() -> None:
    rows = [
        {"scenario": "s", "controller": c, "win_rms_mm": v}
        for c, v in (
            ("pid", 5.0),
            ("dob_asmc", 3.0),
            ("dob_mpc", 4.0),
            ("dob_pid", 6.0),
            ("smc", None),
        )
    ]
    order = C.ranking(rows)["s"]
    assert order == ["dob_asmc", "dob_mpc", "pid", "dob_pid"]  # smc has no score: not ranked
    assert C.unranked(rows)["s"] == ["smc"]
    assert C.paper_differences(order) == ["PID beats DOB-PID"]
    assert C.paper_differences(["dob_asmc", "dob_mpc", "dob_pid", "smc", "pid"]) == []
    assert reduction_pct(1.0, 4.0) == pytest.approx(75.0)
    assert reduction_pct(1.0, None) is None


def test_unknown_controller_and_bad_options(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc = compare_cli.main(
        ["--controllers", "pid,lqr", "--scenarios", "tuning", "--out", str(tmp_path / "x")]
    )
    assert rc == 2
    err = capsys.readouterr().err
    assert "unknown controller(s) ['lqr']" in err and "dob_mpc" in err
    assert not (tmp_path / "x").exists()
    assert compare_cli.main(["--scenarios", "nosuch", "--out", str(tmp_path / "y")]) == 2
    assert "scenario 'nosuch' not found" in capsys.readouterr().err
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "f").write_text("x")
    assert (
        compare_cli.main(["--controllers", "pid", "--scenarios", "tuning", "--out", str(busy)])
        == 2
    )
    assert "not empty" in capsys.readouterr().err
