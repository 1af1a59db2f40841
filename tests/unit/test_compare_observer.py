"""fish-compare's fairness settings (issue 10): one observer for all, 60 s, offshore."""

from __future__ import annotations

import pytest

from fish_system import comparison as C
from fish_system.ros_params import node_values, run_parameters
from fish_system.scenario import load_scenario

pytestmark = pytest.mark.unit


def test_defaults_are_issue_10s() -> None:
    assert "offshore" in C.DEFAULT_SCENARIOS
    assert C.DEFAULT_DURATION == 60.0
    assert C.DEFAULT_OBSERVER == "internal_model"
    assert C.DEFAULT_ABLATION_SCENARIO == "offshore"


@pytest.mark.parametrize("kind", ["paper", "internal_model"])
def test_every_observer_controller_gets_the_same_observer(kind: str) -> None:
    sine = C.with_observer(load_scenario("sine"), kind)
    jobs = C.build_jobs(["dob_asmc", "dob_mpc", "dob_smc", "dob_pid"], [sine], 60.0)
    sections = [node_values(run_parameters(j.scenario), "observer") for j in jobs]
    assert all(s["observer_kind"] == kind for s in sections)
    keys = ("observer_kind", "observer_frequencies", "observer_bandwidth", "observer_gain")
    first = {k: sections[0][k] for k in keys}
    assert all({k: s[k] for k in keys} == first for s in sections)
    assert all(j.scenario.duration == 60.0 for j in jobs)


def test_scenario_observer_is_kept_with_none() -> None:
    off = load_scenario("offshore")
    assert C.with_observer(off, None) is off
    assert C.with_observer(off, "paper").observer_options["kind"] == "paper"
    # its frequencies stay
    assert C.with_observer(off, "paper").observer_options["frequencies"] == [0.314]


def test_fin_phase_reaches_every_observer_controller() -> None:
    """--fin-phase sets the tail-phase fin for every controller's observer; None keeps the
    scenario's own (off in the shipped ones)."""
    sine = C.with_observer(load_scenario("sine"), "internal_model", fin_phase=True)
    jobs = C.build_jobs(["dob_asmc", "dob_mpc"], [sine], 60.0)
    sections = [node_values(run_parameters(j.scenario), "observer") for j in jobs]
    assert len(sections) >= 2 and all(s["observer_fin_phase"] is True for s in sections)
    kept = C.with_observer(load_scenario("offshore"), "internal_model")
    assert node_values(run_parameters(kept), "observer")["observer_fin_phase"] is False
