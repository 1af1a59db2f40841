"""fish-identify (issue 11): the programme, the fit on the exact plant, bags and the file."""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from fish_controller.excitation import command_at, excitation_programme, programme_duration
from fish_msgs_py import topics as T
from fish_plant.params import load_fish_params
from fish_plant.variants import variant_path
from fish_system.bag import BagRecorder
from fish_system.identify import (
    IDENTIFIED,
    SERVO_IDENTIFIED,
    SERVO_MIN_INTERVALS,
    Record,
    agent_steady,
    excitation_scenario,
    fit_agent_model,
    fit_servo,
    format_fit,
    record_from_bag,
    run_core_excitation,
    servo_response,
    slew_rates,
    weighed_base,
    write_params_file,
)

pytestmark = pytest.mark.unit


@pytest.fixture(scope="module")
def nominal_record() -> Record:
    return run_core_excitation(load_fish_params())


def test_programme_is_under_three_minutes_and_has_every_kind_of_segment() -> None:
    prog = excitation_programme(load_fish_params())
    assert programme_duration(prog) < 180.0
    assert len({s.freq for s in prog if s.bias == 0.0 and s.freq > 0}) >= 4  # straight runs
    assert sum(1 for s in prog if s.freq == 0.0) >= 2  # releases
    assert len({s.bias for s in prog if s.bias != 0.0}) >= 6  # turns both ways
    assert command_at(prog, 0.0) == (prog[0].freq, 0.0)
    assert command_at(prog, 1e6) == (prog[-1].freq, prog[-1].bias)


def test_servo_response_is_the_command_through_the_slew_limits() -> None:
    p = load_fish_params()
    fin = np.tile([p.f_max, p.bias_max], (100, 1))
    out = servo_response(fin, p, 0.01)
    assert out[0].tolist() == [0.0, 0.0]  # at rest before the first command acts
    assert out[1, 0] == pytest.approx(p.f_slew * 0.01)
    assert out[1, 1] == pytest.approx(p.bias_slew * 0.01)
    assert out[-1, 0] == pytest.approx(p.f_max)
    assert out[-1, 1] == pytest.approx(p.bias_max)


def test_fit_recovers_every_nominal_coefficient_within_ten_percent(
    nominal_record: Record,
) -> None:
    truth = load_fish_params()
    result = fit_agent_model([nominal_record], truth, truth)
    # the servo's slew rates too: the record carries the measured tail
    assert {c.name for c in result.coefficients} == {*IDENTIFIED, *SERVO_IDENTIFIED}
    for c in result.coefficients:
        assert c.error is not None and abs(c.error) < 0.10, (c.name, c.error)
        assert math.isfinite(c.sigma) and c.sigma >= 0.0
    assert all(r < 0.05 for r in result.residual.values())
    assert "k_t" in format_fit(result)


def test_fit_of_a_strong_variant_is_not_the_nominal_fish() -> None:
    truth = load_fish_params(variant_path("stiff_x6"))
    base = weighed_base(load_fish_params(), truth.mass, truth.izz)
    result = fit_agent_model([run_core_excitation(truth)], base, truth)
    for name in ("k_t", "x_uu", "y_v", "c_t"):
        assert abs(result.coefficient(name).error or 1.0) < 0.10, name
    # the steady speed of the identified agent model matches the variant's, not the nominal's
    u_fit, _ = agent_steady(result.params, truth.f_max, 0.0)
    u_true, _ = agent_steady(truth, truth.f_max, 0.0)
    assert u_fit == pytest.approx(u_true, rel=0.02)


def test_fit_of_a_heavily_damped_fish_separates_yaw_authority_from_damping() -> None:
    # issue 11: damping_x6's yaw scale rests on a Munk moment smaller than the beat impulses
    # of the command changes; without the event columns c_t and N_r came out -97 %
    truth = load_fish_params(variant_path("damping_x6"))
    base = weighed_base(load_fish_params(), truth.mass, truth.izz)
    result = fit_agent_model([run_core_excitation(truth)], base, truth)
    for c in result.coefficients:
        if c.name != "n_rdot":  # m33/N_r = 0.06 s: not observable through the averaged fin
            assert c.error is not None and abs(c.error) < 0.02, (c.name, c.error)
    assert any(n.startswith("n_rdot weakly determined") for n in result.notes)


def test_record_from_bag_round_trip(tmp_path: Path, nominal_record: Record) -> None:
    rec = Record(nominal_record.t[:500], nominal_record.nu[:500], nominal_record.fin[:500])
    out = tmp_path / "bag"
    with BagRecorder(out) as bag:
        for k in range(len(rec.t)):
            t = float(rec.t[k])
            bag.write_twist(T.TWIST, t, *(float(x) for x in rec.nu[k]))
            bag.write_vector3(T.FIN, t, float(rec.fin[k, 0]), float(rec.fin[k, 1]), 0.785)
    back = record_from_bag(out)
    np.testing.assert_allclose(back.t, rec.t - rec.t[0], atol=1e-9)
    np.testing.assert_allclose(back.nu, rec.nu, atol=1e-12)
    np.testing.assert_allclose(back.fin, rec.fin, atol=1e-12)


def test_written_file_loads_as_fishparams_with_confidences(
    tmp_path: Path, nominal_record: Record
) -> None:
    truth = load_fish_params()
    result = fit_agent_model([nominal_record], truth, truth)
    path = write_params_file(tmp_path / "fish.yaml", result)
    loaded = load_fish_params(path)
    assert loaded.thrust_efficiency == pytest.approx(result.params.thrust_efficiency)
    text = path.read_text()
    assert text.count("# fit: +-") == len(IDENTIFIED) + len(SERVO_IDENTIFIED)
    assert loaded.f_slew == pytest.approx(truth.f_slew, rel=1e-9)  # from the measured tail
    side = json.loads(Path(str(path) + ".fit.json").read_text())
    assert set(side["coefficients"]) == {*IDENTIFIED, *SERVO_IDENTIFIED}


# --- the programme as a law of the registry (the node graph flies it) -------------------------
def test_excitation_block_is_the_programme_in_time_and_reads_nothing() -> None:
    from fish_controller.blocks import ControlInputs
    from fish_controller.excitation import ExcitationBlock, ExcitationGains

    p = load_fish_params()
    block = ExcitationBlock(p, ExcitationGains(time_scale=0.6), 100.0)
    prog = excitation_programme(p, 0.6)
    assert block.duration == pytest.approx(0.6 * programme_duration(excitation_programme(p)))
    for t in (0.0, 5.9, 6.0, 40.0, 75.9, 200.0):
        a = block.step(ControlInputs(t=t, nu=np.zeros(3), u_r=0.0, r_r=0.0, d_hat=np.zeros(3)))
        b = block.step(ControlInputs(t=t, nu=np.ones(3), u_r=0.1, r_r=0.3, d_hat=np.full(3, 0.01)))
        assert (
            (a.command.freq, a.command.bias)
            == command_at(prog, t)
            == (b.command.freq, b.command.bias)
        )
        assert a.command.amplitude == p.delta_a


def test_core_engine_run_of_the_excitation_law_is_the_direct_programme(tmp_path: Path) -> None:
    """fish-run's core loop with controller ``excitation`` records what run_core_excitation
    computes (same plant steps from rest, calm water): the bag path of the graph is the same
    data, so its fit is the same fit."""
    from fish_system.core_runner import run_core

    scenario = excitation_scenario(time_scale=0.6)
    assert scenario.controller == "excitation" and scenario.start == "paper"
    run_core(scenario, tmp_path / "bag", progress=False)
    rec = record_from_bag(tmp_path / "bag")
    p = load_fish_params()
    direct = run_core_excitation(p, excitation_programme(p, 0.6))
    assert len(rec.t) == len(direct.t)
    np.testing.assert_allclose(rec.fin, direct.fin, atol=1e-12)
    np.testing.assert_allclose(rec.nu, direct.nu, atol=1e-6)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--realtime"], "--realtime need a graph engine"),
        (["--plant-cmd", "true"], "--plant-cmd need a graph engine"),
        (["--engine", "processes", "--plant-cmd", "true"], "--plant-cmd needs --realtime"),
        (["--time-scale", "0.3"], r"--time-scale 0.3 must be within \[0.6, 4\]"),
        (["--engine", "processes", "--realtime", "--plant-cmd", "no-such-plant-x"], "not found"),
        (["--bag", "b", "--engine", "processes"], "--bag fits recorded runs"),
    ],
)
def test_fish_identify_refuses_contradictory_options(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], message: str
) -> None:
    """Exit 2 with a message naming the option, before anything runs or is written."""
    from launch_scripts import identify

    out = tmp_path / "fish.yaml"
    assert identify.main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "error:" in err and "Traceback" not in err
    assert re.search(message, err), err
    assert list(tmp_path.iterdir()) == []


def test_programme_flown_accepts_the_whole_programme_only(nominal_record: Record) -> None:
    """The graph path's criterion: every recorded command up to the end is the programme's."""
    from fish_system.identify import programme_flown

    prog = excitation_programme(load_fish_params())
    cut, why = programme_flown(nominal_record, prog)
    assert why == "" and len(cut.t) == len(nominal_record.t)
    fin = nominal_record.fin.copy()
    fin[3000:] = 0.0  # a failsafe's neutral command from t = 30 s on (a straight run)
    held = Record(nominal_record.t, nominal_record.nu, fin)
    assert "leaves the programme at t = 30.00 s" in programme_flown(held, prog)[1]
    short = Record(nominal_record.t[:9000], nominal_record.nu[:9000], nominal_record.fin[:9000])
    assert "ends at t = 89.99 s" in programme_flown(short, prog)[1]


def test_servo_slews_are_fitted_from_the_measured_tail_of_a_slow_servo() -> None:
    # a servo slewing at half the model's rates (the fish the base parameters do not know)
    base = load_fish_params()
    slow = base.replace(f_slew=0.5 * base.f_slew, bias_slew=0.5 * base.bias_slew)
    rec = run_core_excitation(slow)
    assert rec.tail is not None and len(rec.tail) == len(rec.t) // 10  # 10 Hz
    assert len(slew_rates(rec, 1)) >= SERVO_MIN_INTERVALS
    result = fit_agent_model([rec], base, slow)
    for name in SERVO_IDENTIFIED:
        c = result.coefficient(name)
        assert c.error is not None and abs(c.error) < 0.01, (name, c.value, c.truth)
        assert getattr(result.params, name) == pytest.approx(getattr(slow, name), rel=0.01)
    # the agent model's fit sees that servo: every coefficient within 10 % as on the nominal
    for c in result.coefficients:
        assert c.error is not None and abs(c.error) < 0.10, (c.name, c.error)
    # without the tail the base's slews stay, and the note says so
    blind = fit_agent_model([dataclasses.replace(rec, tail=None)], base, slow)
    assert blind.params.f_slew == base.f_slew and blind.params.bias_slew == base.bias_slew
    assert any("f_slew not identified (0 slewing intervals" in n for n in blind.notes)


def test_slew_rates_leave_out_intervals_that_reach_the_command() -> None:
    # a 0.1 s interval in which a servo at its limit reaches its command measures less than the
    # limit, and one whose command changes within it measures nothing the servo decided
    t = np.arange(100) * 0.01
    fin = np.zeros((100, 2))
    fin[:, 0] = 1.0  # one step to 1 Hz at t = 0; at 10 Hz/s reached at t = 0.1 s
    fin[50:, 1] = 0.3  # the bias command steps at t = 0.5 s
    tail_t = t[::10]
    tail = np.column_stack([tail_t, np.minimum(10.0 * tail_t, 1.0), 0.0 * tail_t])
    tail[6:, 2] = np.minimum(2.0 * (tail_t[6:] - 0.5), 0.3)  # 2 rad/s from 0.5 s on
    rec = Record(t, np.zeros((100, 3)), fin, "synthetic", tail)
    assert slew_rates(rec, 1).size == 0  # reached exactly at the end of the first interval
    rates = slew_rates(rec, 2)
    # [0.6, 0.7] (0.2 -> 0.3 reaches it: left out), [0.5, 0.6] the command starts at 0.5 s
    # but the measured bias starts there too, at 0 -> 0.2 (2 rad/s)
    assert rates.tolist() == pytest.approx([2.0])


def test_slew_rates_of_a_tail_rounded_like_fish_tail() -> None:
    # FISH_TAIL rounds the bias to 1e-4 rad: a servo that reached pi/4 reads 0.7854, 2e-6 short
    # of the command, for as long as it holds; those intervals are not slewing at rate 0
    t = np.arange(300) * 0.01
    fin = np.zeros((300, 2))
    fin[:, 1] = math.pi / 4
    tail_t = t[::10]
    exact = np.minimum(1.0 * tail_t, math.pi / 4)  # a 1 rad/s servo, reaching at 0.785 s
    rounded = np.round(exact, 4)
    tail = np.column_stack([tail_t, 0.0 * tail_t, rounded])
    rec = Record(t, np.zeros((300, 3)), fin, "rounded", tail)
    rates = slew_rates(rec, 2)
    assert len(rates) == 7 and np.all(np.abs(rates - 1.0) < 2e-3)  # [0, 0.7] in 0.1 s steps
    base = load_fish_params()
    fitted, coeffs, notes = fit_servo([rec], base)
    assert fitted.bias_slew == pytest.approx(1.0, abs=1e-3) and fitted.f_slew == base.f_slew
    assert [c.name for c in coeffs] == ["bias_slew"] and "f_slew not identified" in notes[0]
