"""fish_system.campaign: the grid, the keys, failures as rows, resuming, the table."""

from __future__ import annotations

import copy
import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from fish_system import campaign as C
from fish_system.scenario import Scenario, scenario_from_dict
from launch_scripts import campaign as cli

pytestmark = pytest.mark.unit


def _write(tmp_path: Path, **over: Any) -> Path:
    data: dict[str, Any] = {
        "name": "t",
        "description": "test",
        "duration": 3.0,
        "axes": {
            "scenarios": ["sine", {"scenario": "no_such_scenario", "optional": True}],
            "controllers": ["dob_asmc", "pid"],
            "disturbances": {"classes": ["scenario", "none"], "strengths": [0.5, 2.0]},
            "seeds": 2,
        },
        "randomize": {"wave_phase": True, "current_rotation_deg": 90.0},
        "keep": {"bags": "none", "worst": 0},
    }
    data.update(over)
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_grid_is_the_product_of_the_axes_and_optional_scenarios_are_noted(tmp_path: Path) -> None:
    exp = C.expand(C.load_campaign(_write(tmp_path)))
    assert exp.grid_size == 1 * 2 * 2 * 2 * 2
    assert any("no_such_scenario" in n for n in exp.notes)
    # "none" at two strengths is one run twice: same inputs, same key, run once
    assert len(exp.specs) == len({s.key for s in exp.specs}) == 16 - 4
    assert any("run once" in n for n in exp.notes)
    # the same file expands to the same keys (resuming relies on it)
    again = C.expand(C.load_campaign(_write(tmp_path)))
    assert [s.key for s in again.specs] == [s.key for s in exp.specs]


def test_strength_scales_magnitudes_and_none_removes_disturbances(tmp_path: Path) -> None:
    exp = C.expand(C.load_campaign(_write(tmp_path)))
    by = {(s.axes["disturbance"], s.axes["strength"], s.axes["seed"]): s for s in exp.specs}
    weak = by[("scenario", 0.5, 0)].scenario["disturbances"]
    strong = by[("scenario", 2.0, 0)].scenario["disturbances"]
    assert strong[0]["amplitude"] == pytest.approx([4 * a for a in weak[0]["amplitude"]])
    assert math.hypot(*strong[1]["velocity"]) == pytest.approx(0.04)
    assert by[("none", 0.5, 0)].scenario["disturbances"] == []
    # the seed draws the wave phase: two seeds, two phases
    assert weak[0]["phase"] != by[("scenario", 0.5, 1)].scenario["disturbances"][0]["phase"]


def test_unknown_key_and_bad_values_name_themselves(tmp_path: Path) -> None:
    with pytest.raises(C.CampaignError, match="bogus"):
        C.load_campaign(_write(tmp_path, bogus=1))
    with pytest.raises(C.CampaignError, match="rms_fraction_of_body"):
        C.load_campaign(_write(tmp_path, success={"rms_fraction_of_body": 2.0}))
    with pytest.raises(C.CampaignError, match="unknown controller"):
        C.expand(
            C.load_campaign(_write(tmp_path, axes={"scenarios": ["sine"], "controllers": ["x"]}))
        )
    with pytest.raises(C.CampaignError, match="exactly one"):
        C.load_campaign(_write(tmp_path, axes={"controllers": ["pid"]}))


def test_sample_and_limit(tmp_path: Path) -> None:
    camp = C.load_campaign(_write(tmp_path, sample={"n": 5, "seed": 3}))
    a, b = C.expand(camp), C.expand(camp)
    assert len(a.specs) <= 5 and a.grid_size == 16
    assert [s.key for s in a.specs] == [s.key for s in b.specs]
    assert len(C.expand(camp, limit=2).specs) == 2
    assert 5 <= len(C.expand(camp, sample=9).specs) <= 9


def test_shipped_campaigns_load_and_expand() -> None:
    assert {"paper", "robustness"} <= set(C.list_campaigns())
    paper = C.expand(C.load_campaign("paper"))
    n_scen = len({s.axes["scenario"] for s in paper.specs})
    assert len(paper.specs) == n_scen * len(C.CONTROLLERS) * 20
    rob = C.expand(C.load_campaign("robustness"), sample=6)
    assert len(rob.specs) == 6 and all(s.axes["path"] for s in rob.specs)
    assert rob.grid_size % (200 * 3) == 0
    assert not rob.notes  # the any-path family of issue 9 is flown, not the fallback


def test_any_path_members_are_seeded_random_paths_the_base_accepts() -> None:
    base = C.load_scenario("sine")
    a, b = C.any_path(2026, 0, base), C.any_path(2026, 1, base)
    assert a["type"] == b["type"] == "random" and a["seed"] != b["seed"]
    assert C.any_path(2026, 0, base) == a  # seeded
    d = base.to_dict()
    d["trajectory"] = a
    C.build_system(C.scenario_from_dict(d, base.path))  # raises if a run would refuse it


def _fake_runner(scenario: Scenario, out: Path) -> dict[str, Any]:
    """Fails on seed 1 (raises), NaN on pid seed 0, a good run otherwise; no bag."""
    if scenario.seed == 1:
        raise RuntimeError("boom on seed 1")
    rms = math.nan if scenario.controller == "pid" else 0.004
    return {"tracking_rms_m": rms, "observer": {"fx": {"rms_error": 0.1}}, "missing": []}


def test_failures_are_rows_and_a_second_start_resumes(tmp_path: Path) -> None:
    camp = C.load_campaign(_write(tmp_path))
    out = tmp_path / "out"
    res = C.run_campaign(camp, out, workers=0, runner=_fake_runner)
    rows = {r["key"]: r for r in res.rows}
    assert len(rows) == 12  # "none" x 2 strengths is one run (same key)
    for r in rows.values():
        if r["seed"] == 1:
            assert (
                not r["ok"] and "boom on seed 1" in r["error"] and "RuntimeError" in r["traceback"]
            )
        elif r["controller"] == "pid":
            assert not r["ok"] and "NonFiniteMetric" in r["error"]
        else:
            assert r["ok"] and r["success"] and r["observer.fx.rms_error"] == 0.1
            assert r["threshold_m"] == pytest.approx(0.03 * 0.45)
    with (out / "results.csv").open() as f:
        table = list(csv.DictReader(f))
    assert sorted(t["key"] for t in table) == sorted(rows)
    assert (out / "results.parquet").is_file() and (out / "summary.html").is_file()
    # one run's record removed (as if killed before it finished): only that one runs again
    victim = next(iter(rows))
    (out / "runs" / f"{victim}.json").unlink()
    calls: list[int] = []

    def counting(scenario: Scenario, o: Path) -> dict[str, Any]:
        calls.append(scenario.seed)
        return _fake_runner(scenario, o)

    again = C.run_campaign(camp, out, workers=0, runner=counting)
    assert len(calls) == 1 and len(again.rows) == 12
    assert json.loads((out / "runs" / f"{victim}.json").read_text())["key"] == victim
    # rows of another source (the code changed since) are run again, not mixed into the table
    assert {r["source"] for r in again.rows} == {C.source_fingerprint()}
    other = next(k for k in rows if k != victim)
    f = out / "runs" / f"{other}.json"
    f.write_text(json.dumps({**json.loads(f.read_text()), "source": "0123456789abcdef"}))
    calls.clear()
    C.run_campaign(camp, out, workers=0, runner=counting)
    assert len(calls) == 1
    assert json.loads(f.read_text())["source"] == C.source_fingerprint()


def test_source_fingerprint_follows_the_code(tmp_path: Path, monkeypatch: Any) -> None:
    """Same files, same fingerprint; one byte changed in one module, another one."""
    import importlib.util

    pkg = tmp_path / "fish_plant"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("x = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    real = importlib.util.find_spec

    def find(name: str, *a: Any) -> Any:
        if name == "fish_plant":
            return importlib.util.spec_from_file_location(
                name, pkg / "__init__.py", submodule_search_locations=[str(pkg)]
            )
        return real(name, *a)

    monkeypatch.setattr(importlib.util, "find_spec", find)
    C.source_fingerprint.cache_clear()
    first = C.source_fingerprint()
    C.source_fingerprint.cache_clear()
    assert C.source_fingerprint() == first
    (pkg / "__init__.py").write_text("x = 2\n")
    C.source_fingerprint.cache_clear()
    assert C.source_fingerprint() != first
    C.source_fingerprint.cache_clear()


def test_core_engine_run_gives_the_metrics_of_fish_run(tmp_path: Path) -> None:
    camp = C.load_campaign(
        _write(
            tmp_path,
            duration=2.0,
            axes={"scenarios": ["sine"], "controllers": ["pid"], "seeds": [4]},
            keep={"bags": "all", "worst": 0},
        )
    )
    (spec,) = C.expand(camp).specs
    row = C.execute(spec, str(tmp_path))
    assert row["ok"], row["error"]
    bag = tmp_path / row["bag"]
    metrics = json.loads((bag / "metrics.json").read_text())
    flat = C.flatten(metrics)
    for k in ("tracking_final_m", "control_effort", "mean_freq_hz"):
        assert row[k] == flat[k]


def test_command_line_list_and_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["--list"]) == 0
    listed = capsys.readouterr().out
    assert "paper" in listed and "robustness" in listed
    assert cli.main([str(_write(tmp_path, bogus=2))]) == 2
    assert "bogus" in capsys.readouterr().err
    assert cli.main(["no_such_campaign"]) == 2
    assert cli.main([]) == 2
    capsys.readouterr()
    assert cli.main(["paper", "--summary-only"]) == 2
    assert "--summary-only needs the --out DIR" in capsys.readouterr().err
    assert cli.main(["paper", "--summary-only", "--out", str(tmp_path / "none")]) == 2
    assert "no recorded runs of campaign paper" in capsys.readouterr().err


def test_a_seed_turns_the_whole_current_and_phases_every_wave(tmp_path: Path) -> None:
    """Offshore's seeds differ (they were 20 identical runs): issue 10's classes are drawn too."""
    camp = C.load_campaign(
        _write(
            tmp_path,
            axes={"scenarios": ["offshore", "sine"], "controllers": ["dob_asmc"], "seeds": 3},
            randomize={"wave_phase": True, "current_rotation_deg": 30.0},
        )
    )
    specs = C.expand(camp).specs
    offshore = [s.scenario for s in specs if s.axes["scenario"] == "offshore"]
    assert len(offshore) == 3
    angles = []
    for d in offshore:
        by = {}
        for comp in d["disturbances"]:
            by.setdefault(comp["type"], []).append(comp)
        turn = by["current_turning"][0]["heading"] - (-math.pi / 2)  # offshore.yaml's heading
        cx, cy = by["tether"][0]["current"]
        tether_turn = math.atan2(cy, cx) - math.atan2(-0.02, 0.0)
        assert abs(turn) <= math.radians(30.0) + 1e-12
        assert tether_turn == pytest.approx(turn, abs=1e-12)  # one current, one direction
        phases = [c["phase"] for c in by["wave_orbital"] + by["wave_drift"]]
        assert len(set(phases)) == 3 and all(0.0 <= p < 2 * math.pi for p in phases)
        angles.append(turn)
        scenario_from_dict(copy.deepcopy(d), None)  # the schema takes the drawn values
    assert len(set(angles)) == 3  # every seed its own water
    # the paper's sine: one wave phase and one current turn per seed, drawn as before
    sine = next(s.scenario for s in specs if s.axes["scenario"] == "sine" and s.axes["seed"] == 1)
    rng = np.random.default_rng([1, 13])
    ph = float(rng.uniform(0.0, 2.0 * math.pi))
    a = math.radians(float(rng.uniform(-30.0, 30.0)))
    wave = next(c for c in sine["disturbances"] if c["type"] == "wave")
    assert wave["phase"] == [ph, ph, ph]
    cur = next(c for c in sine["disturbances"] if c["type"] == "current_constant")
    assert math.atan2(cur["velocity"][1], cur["velocity"][0]) == pytest.approx(
        math.atan2(-0.02, 0.0) + a, abs=1e-9
    )


def _bag_runner(scenario: Scenario, out: Path) -> dict[str, Any]:
    """Every run fails the threshold with an RMS that grows with the seed, and writes a bag."""
    out.mkdir(parents=True)
    (out / "x.mcap").write_bytes(b"bag")
    return {"tracking_rms_m": 0.1 * (1 + scenario.seed), "missing": []}


def test_max_bags_keeps_the_worst_failures_bags_and_resumes(tmp_path: Path) -> None:
    axes = {"scenarios": ["sine"], "controllers": ["dob_asmc"], "seeds": 6}
    keep = {"bags": "failures", "worst": 0, "max_bags": 2}
    camp = C.load_campaign(_write(tmp_path, axes=axes, keep=keep, randomize={}))
    out = tmp_path / "out"
    rows = C.run_campaign(camp, out, workers=0, runner=_bag_runner).rows
    kept = sorted(r["seed"] for r in rows if r["bag"])
    assert kept == [4, 5]  # the two largest RMS
    assert sorted(p.name for p in (out / "bags").iterdir()) == sorted(
        r["key"] for r in rows if r["bag"]
    )
    dropped = [r for r in rows if not r["bag"]]
    assert len(dropped) == 4 and all("keep.max_bags = 2" in r["bag_note"] for r in dropped)
    # a resumed campaign counts the bags already kept: a worse new run replaces the least bad
    (out / "runs" / f"{next(r['key'] for r in rows if r['seed'] == 0)}.json").unlink()

    def worst(scenario: Scenario, o: Path) -> dict[str, Any]:
        return {**_bag_runner(scenario, o), "tracking_rms_m": 9.0}

    again = C.run_campaign(camp, out, workers=0, runner=worst).rows
    assert sorted(r["seed"] for r in again if r["bag"]) == [0, 5]
    assert len(list((out / "bags").iterdir())) == 2


def test_max_bags_must_be_a_count(tmp_path: Path) -> None:
    with pytest.raises(C.CampaignError, match=r"keep.max_bags=-1 must be an integer >= 0"):
        C.load_campaign(_write(tmp_path, keep={"max_bags": -1}))


def test_summary_only_reports_the_recorded_runs_of_a_partial_campaign(tmp_path: Path) -> None:
    camp = C.load_campaign(_write(tmp_path))
    out = tmp_path / "out"
    full = C.run_campaign(camp, out, workers=0, runner=_fake_runner).rows
    for r in full[:5]:  # as if the campaign had been stopped before these ran
        (out / "runs" / f"{r['key']}.json").unlink()
    part = C.summarize_recorded(camp, out)
    assert sorted(r["key"] for r in part.rows) == sorted(r["key"] for r in full[5:])
    summary = json.loads((out / "summary.json").read_text())
    assert (
        summary["info"]["recorded runs"]
        == f"{len(full) - 5} of {len(full)} (partial: 5 still to run)"
    )
    assert C.source_fingerprint() in summary["info"]["recorded by source"]
    with (out / "results.csv").open() as f:
        assert len(list(csv.DictReader(f))) == len(full) - 5
    empty = tmp_path / "empty"
    with pytest.raises(C.CampaignError, match="no recorded runs"):
        C.summarize_recorded(camp, empty)


def test_the_worst_flown_run_gets_its_bag_even_behind_many_refusals(tmp_path: Path) -> None:
    """keep.worst re-runs the worst runs that ran to the end for their bags; runs refused
    before their first step (no bag to show) no longer take all the places."""

    def runner(scenario: Scenario, out: Path) -> dict[str, Any]:
        if scenario.seed < 4:
            raise C.InfeasibleTrajectoryError("outside the envelope")
        return _bag_runner(scenario, out) | {"tracking_rms_m": 0.1 if scenario.seed == 4 else 1e-3}

    axes = {"scenarios": ["sine"], "controllers": ["dob_asmc"], "seeds": 6}
    camp = C.load_campaign(
        _write(tmp_path, axes=axes, keep={"bags": "none", "worst": 1}, randomize={})
    )
    out = tmp_path / "out"
    rows = {r["seed"]: r for r in C.run_campaign(camp, out, workers=0, runner=runner).rows}
    assert [s for s, r in rows.items() if r["bag"]] == [4]
    summary = (out / "summary.md").read_text()
    worst_table = summary.split("## Worst runs")[1]
    assert rows[4]["key"] in worst_table and "outside the envelope" in worst_table


def test_the_summary_says_why_flown_runs_have_no_score(tmp_path: Path) -> None:
    """Runs that ran to the end without a tracking score are counted by the acquisition's
    first unmet trim condition (or the watch), by disturbance strength, in both summaries."""

    def runner(scenario: Scenario, out: Path) -> dict[str, Any]:
        if scenario.seed == 0:  # a scored run
            return {"tracking_rms_m": 0.004, "missing": []}
        cond = "cross-track error 0.0215 m" if scenario.seed == 1 else "surge-speed error 0.01 m/s"
        stopped = {
            "t_s": 90.0,
            "phase": 3,
            "message": f"acquisition did not finish within 90 s (t=90.00 s): {cond} > tolerance",
        }
        return {"tracking_rms_m": None, "stopped": stopped, "missing": []}

    axes = {
        "scenarios": ["sine"],
        "controllers": ["dob_asmc"],
        "disturbances": {"classes": ["scenario"], "strengths": [0.5, 1.5]},
        "seeds": 3,
    }
    camp = C.load_campaign(_write(tmp_path, axes=axes, randomize={}))
    out = tmp_path / "out"
    rows = C.run_campaign(camp, out, workers=0, runner=runner).rows
    assert [C.no_score_reason(r) for r in rows if r["seed"] == 2] == [
        "acquisition: surge-speed error"
    ] * 2
    table = C.no_score_table(rows, "strength")
    assert [(t["reason"], t["runs"], t["by"]) for t in table] == [
        ("acquisition: cross-track error", 2, {"0.5": 1, "1.5": 1}),
        ("acquisition: surge-speed error", 2, {"0.5": 1, "1.5": 1}),
    ]
    md = (out / "summary.md").read_text().split("## Why flown runs have no tracking score")[1]
    assert "| acquisition: cross-track error | 2 | 1 | 1 |" in md
    assert "acquisition: surge-speed error" in (out / "summary.html").read_text()
