"""The tuning sweep's starting points and grids (fish_system.tuning)."""

from __future__ import annotations

import dataclasses

import pytest

from fish_controller.registry import default_gains
from fish_msgs_py.errors import InfeasibleTrajectoryError
from fish_system import tuning as tb
from launch_scripts import tune_baselines as tune_cli

pytestmark = pytest.mark.unit


def test_paper_start_is_section_4() -> None:
    pid = tb.paper_start("pid")
    assert (pid["kp_x"], pid["ki_x"], pid["kd_x"]) == (19.08, 1.02, 0.1)
    smc = tb.paper_start("dob_smc")
    assert (smc["lambda_x"], smc["h_x"], smc["k_x"]) == (1.25, 15.0, 1.06)
    mpc = tb.paper_start("dob_mpc")
    assert (mpc["q_x"], mpc["q_y"], mpc["q_psi"], mpc["r_x"], mpc["r_psi"]) == (2, 2, 2, 10, 10)
    assert (mpc["n_c"], mpc["n_p"], mpc["rho"]) == (30, 60, 10.0)
    for kind in ("pid", "smc", "dob_mpc"):  # every start is a valid gains object
        dataclasses.replace(default_gains(kind), **tb.paper_start(kind))


def test_time_scaling_divides_by_lambda_to_the_unit_power() -> None:
    start = tb.paper_start("pid")
    g = tb.time_scaled("pid", start, 2.0)
    assert g["kp_psi"] == pytest.approx(19.08 / 4) and g["ki_psi"] == pytest.approx(1.02 / 8)
    assert g["kd_psi"] == pytest.approx(0.1 / 2)
    m = tb.time_scaled("dob_mpc", tb.paper_start("dob_mpc"), 0.01)
    assert m["r_x"] == pytest.approx(0.1) and m["q_psi"] == 2.0


def test_grids() -> None:
    assert 0.0 in tb.grid("k_iy", 0.1) and 0.0 in tb.grid("q_int", 0.01)
    assert 0.0 not in tb.grid("k_x", 0.033)  # the switching gain stays (sliding mode)
    assert tb.grid("crab_feedforward", True) == [False]
    assert 0.2 not in tb.grid("dt_pred", 0.2) and 0.5 in tb.grid("dt_pred", 0.2)
    assert tb.grid("k_iy", 0.0) == list(tb.ZERO_START["k_iy"])


def test_the_tuning_run_is_accepted_at_its_duration() -> None:
    # every baseline's sweep flies the tuning scenario for TUNING_DURATION: refused, every
    # candidate would cost inf and the sweep would keep its start without saying why
    for kind in ("pid", "dob_smc", "dob_mpc"):
        tb.check_tuning_run(kind)


def test_a_refused_tuning_run_is_named_before_the_sweep(
    capsys: pytest.CaptureFixture[str],
) -> None:
    # 150 s, the earlier sweeps' length: the path's crest at t = 94.2 s is outside the envelope
    with pytest.raises(InfeasibleTrajectoryError, match=r"t=94\.\d+ s"):
        tb.check_tuning_run("dob_mpc", 150.0)
    assert tune_cli.main(["--kinds", "pid", "--duration", "150"]) == 2
    err = capsys.readouterr().err
    assert "tuning scenario cannot be flown" in err and "94.2" in err
