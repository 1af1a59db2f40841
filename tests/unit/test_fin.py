"""Unit tests of fish_plant.fin: Lighthill's fin (Eq 43), its exact average, Eq 44 and Eq 46."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.special import j1

from fish_msgs_py.errors import FishConfigError, NonFiniteError
from fish_plant.fin import (
    TailPhaseModel,
    fin_angle,
    lighthill_wrench,
    mean_fin_wrench,
    numeric_cycle_average,
    taylor_fin_wrench,
)
from fish_plant.params import FishParams, load_fish_params
from fish_plant.plant import ExactPlant

pytestmark = pytest.mark.unit

P = load_fish_params()
A_DELTA = P.delta_a  # pi/4
FREQS = np.linspace(0.5, 3.3, 9)
BIASES = np.linspace(-math.pi / 4, math.pi / 4, 11)


def _taylor_scale(p: FishParams, freq: float) -> float:
    """A = 1/4 K_t m_t L^2 dA^2 w^2, the common factor of Eq 46 [N]."""
    return 0.25 * p.fin_gain * p.delta_a**2 * (2.0 * math.pi * freq) ** 2


# --- Eq 43 at a hand-computed point ----------------------------------------------------------
def test_lighthill_wrench_hand_computed() -> None:
    p = FishParams(k_t=1.0)  # K_t = 1: the forces are the paper's Eq 43 as printed
    m_t = 1025.0 * math.pi * 0.10**2 / 4.0  # Eq 37, 8.0503 kg/m
    g = m_t * 0.258**2  # m_t L^2 = 0.535862 kg m
    assert_allclose(p.fin_gain, g, rtol=1e-14)
    delta, dd = math.pi / 6, -2.0  # sin = 1/2, cos = sqrt(3)/2
    fx, fy, tz = lighthill_wrench(p, delta, dd)
    # Fx = -1/2 g dd sin = -1/2 g (-2)(1/2) = g/2
    # Fy = 1/2 g dd cos = -g sqrt(3)/2
    # Tz = -1/2 g c_t dd cos - g L/3 dd = g c_t sqrt(3)/2 + 2 g L / 3
    expected = [0.5 * g, -g * math.sqrt(3) / 2, g * 0.10 * math.sqrt(3) / 2 + 2 * g * 0.258 / 3]
    assert_allclose([fx, fy, tz], expected, rtol=1e-14)
    assert_allclose([fx, fy, tz], [0.267931, -0.464070, 0.138575], rtol=1e-5)


def test_lighthill_wrench_scales_with_k_t() -> None:
    w1 = np.array(lighthill_wrench(FishParams(k_t=1.0), 0.3, 5.0))
    w2 = np.array(lighthill_wrench(FishParams(k_t=0.25), 0.3, 5.0))
    assert_allclose(w2, 0.25 * w1, rtol=1e-14)
    assert np.all(np.abs(w1) > 0)


def test_lighthill_wrench_zero_without_acceleration() -> None:
    assert_allclose(lighthill_wrench(P, 0.7, 0.0), [0.0, 0.0, 0.0], atol=0)


def test_fin_angle_eq36() -> None:
    assert_allclose(fin_angle(math.pi / 2, 0.1, A_DELTA), 0.1 + A_DELTA, rtol=1e-15)
    assert_allclose(fin_angle(0.0, -0.2, A_DELTA), -0.2, rtol=1e-15)


# --- exact cycle average == numeric average of Eq 43 (Eq 44) ---------------------------------
@pytest.mark.parametrize("freq", FREQS)
def test_mean_equals_numeric_cycle_average(freq: float) -> None:
    """Bessel closed form (NOTES) == trapezoid average of Eq 43 over one beat (Eq 44).

    rtol 1e-6; atol 1e-12 of the thrust scale for components that vanish (Fy, Tz at zero bias).
    """
    for bias in BIASES:
        exact = mean_fin_wrench(P, freq, bias)
        numeric = numeric_cycle_average(P, freq, bias)
        scale = abs(exact[0])
        assert_allclose(
            exact, numeric, rtol=1e-6, atol=1e-12 * scale, err_msg=f"f={freq} Hz, bias={bias} rad"
        )


def test_numeric_average_converges_from_coarse_grid() -> None:
    """The trapezoid rule on a periodic integrand is spectrally accurate: n = 64 suffices."""
    exact = mean_fin_wrench(P, 2.7, 0.4)
    assert_allclose(numeric_cycle_average(P, 2.7, 0.4, n=64), exact, rtol=1e-10)


def test_mean_wrench_closed_form_values() -> None:
    f, b = 2.0, 0.3
    w = 2 * math.pi * f
    amp = 0.5 * P.fin_gain * A_DELTA * w * w * j1(A_DELTA)
    assert_allclose(
        mean_fin_wrench(P, f, b),
        [amp * math.cos(b), amp * math.sin(b), -P.c_t * amp * math.sin(b)],
        rtol=1e-14,
    )
    # quadratic in the frequency
    assert_allclose(
        mean_fin_wrench(P, 3.0, b), (3.0 / 2.0) ** 2 * mean_fin_wrench(P, 2.0, b), rtol=1e-14
    )


# --- sign conventions ------------------------------------------------------------------------
@pytest.mark.parametrize("fn", [mean_fin_wrench, taylor_fin_wrench, numeric_cycle_average])
def test_sign_convention_positive_bias_turns_right(
    fn: Callable[[FishParams, float, float], np.ndarray],
) -> None:
    for bias in (0.05, 0.3, math.pi / 4):
        fx, fy, tz = fn(P, 2.5, bias)
        assert fx > 0.0, "the tail always pushes forward"
        assert fy > 0.0, f"positive bias {bias} must give Fy > 0 (leftward)"
        assert tz < 0.0, f"positive bias {bias} must give Tz < 0 (clockwise)"
        assert_allclose(tz, -P.c_t * fy, rtol=1e-9)
        fx_m, fy_m, tz_m = fn(P, 2.5, -bias)
        assert_allclose([fx_m, fy_m, tz_m], [fx, -fy, -tz], rtol=1e-9)


def test_zero_bias_has_no_side_force() -> None:
    w = mean_fin_wrench(P, 3.3, 0.0)
    assert_allclose(w[1:], [0.0, 0.0], atol=0)
    assert w[0] > 0.0


# --- Eq 46 (Taylor) against the exact average -------------------------------------------------
@pytest.mark.parametrize("freq", [0.8, 2.0, 3.3])
@pytest.mark.parametrize("bias", [0.0, 0.02, -0.05, 0.1, -0.2])
def test_taylor_error_is_the_expected_expansion_remainder(freq: float, bias: float) -> None:
    """Eq 46 minus exact, in units of A = 1/4 K_t m_t L^2 dA^2 w^2.

    With 2 J1(a)/a = 1 - a^2/8 + a^4/192 - ... and cos d = 1 - d^2/2 + d^4/24:
      Fx: (Eq46 - exact)/A = -(a^4/192 + a^2 d0^2/16 + d0^4/24) + O(6)
      Fy: (Eq46 - exact)/A = d0 (a^2/8 + d0^2/6) + O(5)   (Eq 46 keeps no a^2/8 in Fy)
    The sixth-order remainder is < 1e-4 of A for |d0| <= 0.2 (a = pi/4: a^6/9216 = 2.5e-5).
    """
    a = A_DELTA
    big_a = _taylor_scale(P, freq)
    exact = mean_fin_wrench(P, freq, bias)
    taylor = taylor_fin_wrench(P, freq, bias)
    dx = (taylor[0] - exact[0]) / big_a
    dy = (taylor[1] - exact[1]) / big_a
    assert_allclose(dx, -(a**4 / 192 + a**2 * bias**2 / 16 + bias**4 / 24), atol=1e-4)
    assert_allclose(dy, bias * (a**2 / 8 + bias**2 / 6), atol=1e-4 + 1e-2 * abs(bias))
    assert_allclose(taylor[2], -P.c_t * taylor[1], rtol=1e-14)


def test_taylor_close_to_exact_for_small_bias() -> None:
    """Small bias: thrust within 0.3 % (J1 term a^4/192 = 0.2 % plus a^2 d0^2/16); side force
    too large by a^2/8 + d0^2/6 <= 7.9 % (the J1(a) ~ a/2 (1 - a^2/8) factor Eq 46 drops
    in Fy)."""
    a = A_DELTA
    for freq in FREQS:
        for bias in np.linspace(-0.1, 0.1, 9):
            exact = mean_fin_wrench(P, freq, bias)
            taylor = taylor_fin_wrench(P, freq, bias)
            assert_allclose(taylor[0], exact[0], rtol=3e-3)
            if bias != 0.0:
                rel = taylor[1] / exact[1] - 1.0
                assert a**2 / 8 - 5e-3 < rel < a**2 / 8 + bias**2 / 6 + 5e-3, rel
            else:
                assert taylor[1] == 0.0 and exact[1] == 0.0


def test_taylor_equals_exact_in_the_small_amplitude_limit() -> None:
    """For a tiny beat amplitude both forms agree to O(a^2, d0^2)."""
    p = FishParams(delta_a=0.01)
    for bias in (0.0, 0.005, -0.01):
        assert_allclose(
            taylor_fin_wrench(p, 2.0, bias),
            mean_fin_wrench(p, 2.0, bias),
            rtol=1e-4,
            atol=1e-12 * mean_fin_wrench(p, 2.0, 0.0)[0],
        )


# --- the tail phase of the servo model (issue 10, the observer's fin_phase) -------------------
def test_tail_phase_model_follows_the_exact_plants_servo() -> None:
    """Run on the plant's commands (random, some beyond the limits, one NaN that the plant
    would refuse and is not given), the model's servo frequency, bias and phase stay those of
    the exact plant to rounding, and its wrench is Eq 43 at the plant's own phase."""
    p = load_fish_params()
    plant = ExactPlant(p)
    st = plant.initial_state([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    model = TailPhaseModel(p, 0.01)
    rng = np.random.default_rng(7)
    worst = 0.0
    for k in range(2000):
        cmd = (float(rng.uniform(-0.5, 4.0)), float(rng.uniform(-1.2, 1.2)))
        st = plant.step(st, cmd, np.zeros(3), np.zeros(2), 0.01)
        model.step(cmd)
        if k == 1000:
            before = (model.phi, model.freq, model.bias)
            model.step((math.nan, 0.0))  # held where it is: the phase does not move
            assert (model.phi, model.freq, model.bias) == before
        gap = abs(math.remainder(float(st.x[6]) - model.phi, 2.0 * math.pi))
        worst = max(worst, gap, abs(st.freq - model.freq), abs(st.bias - model.bias))
    assert worst < 1e-9, worst
    w = 2.0 * math.pi * st.freq
    s_phi = math.sin(float(st.x[6]))
    exact = lighthill_wrench(p, st.bias + p.delta_a * s_phi, -p.delta_a * w * w * s_phi)
    assert_allclose(model.wrench(), exact, rtol=1e-7, atol=1e-12)


def test_tail_phase_model_refuses_bad_values() -> None:
    p = load_fish_params()
    with pytest.raises(FishConfigError, match="dt=0.0 s must be finite and > 0"):
        TailPhaseModel(p, 0.0)
    model = TailPhaseModel(p, 0.01)
    with pytest.raises(NonFiniteError, match="phi=nan"):
        model.sync(math.nan, 1.0, 0.0)
    model.sync(7.0, 2.0, 0.1)  # a measured phase (FISH_TAIL) wraps into [0, 2 pi)
    assert model.phi == pytest.approx(7.0 - 2.0 * math.pi)
    assert (model.freq, model.bias) == (2.0, 0.1)


# --- the measured tail corrects the servo model (issue 10: FISH_TAIL -> /fish/fin/state) -------
def _lagging_servo_run(every: int | None, delay_steps: int = 0) -> tuple[float, float]:
    """A plant whose servo slews at half the model's rate, commanded with steps between 1 and
    3.3 Hz; the model gets the plant's tail every ``every`` steps (None: never), ``delay_steps``
    old. Returns the worst phase gap after 5 s and the worst frequency gap [rad, Hz]."""
    p = load_fish_params()
    slow = p.replace(f_slew=0.5 * p.f_slew, bias_slew=0.5 * p.bias_slew)
    plant = ExactPlant(slow)
    st = plant.initial_state([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    model = TailPhaseModel(p, 0.01)
    model.stamp(0.0)
    past: list[tuple[float, float, float, float]] = [(0.0, 0.0, 0.0, 0.0)]
    worst_phi = worst_f = 0.0
    for k in range(1, 2001):
        t = k * 0.01
        cmd = (3.3 if t % 4.0 < 2.0 else 1.0, 0.3 if t % 3.0 < 1.5 else -0.3)
        st = plant.step(st, cmd, np.zeros(3), np.zeros(2), 0.01)
        model.advance(cmd)
        model.stamp(t)
        past.append((t, float(st.x[6]), st.freq, st.bias))
        if every is not None and k % every == 0 and k > delay_steps:
            model.measured(*past[k - delay_steps])
        if t >= 5.0:
            gap = abs(math.remainder(float(st.x[6]) - model.phi, 2 * math.pi))
            worst_phi = max(worst_phi, gap)
            worst_f = max(worst_f, abs(st.freq - model.freq))
    return worst_phi, worst_f


def test_a_lagging_servo_takes_the_model_off_without_the_measured_tail() -> None:
    """The model of the servo (the commands through the model's slew limits) drifts from a
    servo that slews at half the rate: after 5 s the phase is off by more than a radian (it
    wraps: 0.5 rad already took the offshore observer error from 4 to 10 % in surge,
    docs/design.md 5a) and the frequency by more than 0.5 Hz (measured 3.1 rad, 1.15 Hz)."""
    worst_phi, worst_f = _lagging_servo_run(None)
    assert worst_phi > 1.0 and worst_f > 0.5, (worst_phi, worst_f)


def test_the_measured_tail_at_10_hz_holds_the_model_to_the_servo() -> None:
    """The same servo with its tail measured every 0.1 s (FISH_TAIL's rate): applied at once,
    the phase stays within 0.2 rad (measured 0.16) and the frequency within the slew mismatch
    over one period, 5 Hz/s x 0.1 s (measured 0.50 Hz; without the measurement 3.1 rad and
    1.15 Hz). 30 ms late (a link's delay, corrected against the model's own past), within
    0.4 rad (0.23) and 5 Hz/s x 0.13 s (0.60 Hz)."""
    worst_phi, worst_f = _lagging_servo_run(10, 0)
    assert worst_phi < 0.2 and worst_f <= 0.5 + 1e-9, (worst_phi, worst_f)
    worst_phi, worst_f = _lagging_servo_run(10, 3)
    assert worst_phi < 0.4 and worst_f <= 0.65 + 1e-9, (worst_phi, worst_f)
    worst_phi, worst_f = _lagging_servo_run(1, 0)  # every step: one step's slew mismatch
    assert worst_phi < 0.01 and worst_f <= 0.05 + 1e-9, (worst_phi, worst_f)


def test_a_measurement_is_applied_at_the_next_step_whichever_arrives_first() -> None:
    """A measured tail of step k waits (``pending``) until the model's step k + 1, whether it
    arrives before the model's step k (as the plant publishes it first) or after it (as the
    core loop gives it): the two orders end in the same state, bit for bit (the graph's topics
    have no order, the lockstep graph must record the core's bag)."""
    p = load_fish_params()
    early, late, never = (TailPhaseModel(p, 0.01) for _ in range(3))
    for m in (early, late, never):
        m.stamp(0.0)
        m.advance((2.0, 0.1))
        m.stamp(0.01)
    measurement = (0.02, 1.0, 1.5, 0.05)
    assert early.measured(*measurement) is None and early.pending == 1
    for m in (early, late, never):
        m.advance((2.0, 0.1))
        m.stamp(0.02)
    assert late.measured(*measurement) is None and late.pending == 1
    assert early.pending == 1  # t_m = 0.02 is not before the stamp 0.02 yet
    for m in (early, late, never):
        m.advance((2.0, 0.1))
        m.stamp(0.03)
    assert early.pending == late.pending == 0
    assert early.corrections == late.corrections == 1 and never.corrections == 0
    assert early.last_correction == late.last_correction
    assert (early.phi, early.freq, early.bias) == (late.phi, late.freq, late.bias)
    # the measured state at 0.02, run on one step by the servo model
    step = TailPhaseModel(p, 0.01)
    step.sync(1.0, 1.5, 0.05)
    step.advance((2.0, 0.1))
    assert (early.phi, early.freq, early.bias) == pytest.approx((step.phi, step.freq, step.bias))
    assert abs(never.phi - early.phi) > 0.1


def test_a_stale_or_bad_measurement_changes_nothing() -> None:
    p = load_fish_params()
    model = TailPhaseModel(p, 0.01)
    assert model.measured(0.0, 1.0, 1.0, 0.0) is None  # nothing remembered yet
    for k in range(200):  # 2 s: the history keeps the last second
        model.advance((2.0, 0.0))
        model.stamp(0.01 * (k + 1))
    before = (model.phi, model.freq, model.bias)
    assert model.measured(0.5, 1.0, 1.0, 0.0) is None  # older than the remembered second
    assert (model.phi, model.freq, model.bias) == before
    with pytest.raises(NonFiniteError, match="measured tail freq=nan"):
        model.measured(1.9, 1.0, math.nan, 0.0)
    assert (model.phi, model.freq, model.bias) == before
