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
