"""Unit tests of the internal-model observer, its FLL and the observer block's kinds (issue 10)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fish_msgs_py.errors import FishConfigError
from fish_observer.block import ObserverBlock, ObserverConfig
from fish_observer.internal_model import (
    FrequencyLockedLoop,
    InternalModelObserver,
    ackermann_gain,
    oscillator_model,
)
from fish_observer.ndo import DisturbanceObserver
from fish_observer.options import config_from_options
from fish_plant.agent_model import AgentModel
from fish_plant.fin import mean_fin_wrench
from fish_plant.params import load_fish_params

pytestmark = pytest.mark.unit

P = load_fish_params()
MODEL = AgentModel(P)
TAU = mean_fin_wrench(P, 2.5, 0.2)
AMP = np.array([0.02, 0.02, 0.0013])  # N, N, N m: the default scenario's wave (sine.yaml)
BIAS = np.array([0.01, -0.005, 0.0005])  # N, N, N m: a constant part on top


def _d(t: float) -> np.ndarray:
    return BIAS + AMP * np.sin(t + np.array([0.0, 0.5, 1.0]))


def _run(observer: str, seconds: float = 30.0) -> tuple[np.ndarray, np.ndarray]:
    """Times and estimation errors of an observer fed every 10 ms by the agent model (RK4)."""
    im = InternalModelObserver(MODEL, [1.0], 1.5, 0.01)
    st = im.initial_state()
    ndo = DisturbanceObserver(MODEL, 0.78)
    nst = ndo.initial_state()
    nu = np.array([0.05, 0.0, 0.0])
    ts, errs = [], []
    h = 0.001
    for k in range(int(seconds / 0.01)):
        t = k * 0.01
        if observer == "im":
            st, d_hat = im.step(st, nu, TAU, delay=0.005)  # the zero-order hold's half step
        else:
            nst, d_hat = ndo.step(nst, nu, TAU, 0.01)
        ts.append(t)
        errs.append((d_hat - _d(t)) / AMP)
        for s in range(10):
            tt = t + s * h

            def f(n: np.ndarray, tq: float) -> np.ndarray:
                return MODEL.acceleration(n, TAU, _d(tq))

            k1 = f(nu, tt)
            k2 = f(nu + h / 2 * k1, tt + h / 2)
            k3 = f(nu + h / 2 * k2, tt + h / 2)
            k4 = f(nu + h * k3, tt + h)
            nu = nu + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.array(ts), np.array(errs)


def test_ackermann_places_every_pole() -> None:
    """A - L C has exactly the requested characteristic polynomial."""
    a, c = oscillator_model(P.m22, [1.0, 0.3])
    poles = [-0.8, -1.0, -1.2, -1.4, -1.6, -1.8]
    gain = ackermann_gain(a, c, poles)
    eig = np.sort(np.linalg.eigvals(a - np.outer(gain, c[0])).real)
    assert_allclose(eig, np.sort(poles), atol=1e-6)


def test_unobservable_model_is_refused() -> None:
    with pytest.raises(FishConfigError, match="distinct"):
        InternalModelObserver(MODEL, [1.0, 1.0], 1.0, 0.01)
    with pytest.raises(FishConfigError, match="> 0"):
        InternalModelObserver(MODEL, [0.0], 1.0, 0.01)


def test_internal_model_tracks_bias_plus_wave_without_lag() -> None:
    """On the agent model the bias-plus-oscillator observer has no steady error (< 1 %)."""
    t, e = _run("im")
    late = t >= 15.0
    rms = np.sqrt(np.mean(e[late] ** 2, axis=0))
    assert np.all(rms < 0.01), rms


def test_paper_ndo_lags_the_same_wave() -> None:
    """The paper's first-order NDO on the same signals: |j / (j + K)| ~ 79 % amplitude error."""
    t, e = _run("ndo")
    late = t >= 15.0
    rms = np.sqrt(np.mean(e[late] ** 2, axis=0))
    # a sinusoid of relative error amplitude 0.79 has RMS 0.56 (the bias is removed exactly)
    assert_allclose(rms, 0.79 / math.sqrt(2.0), rtol=0.05)


def test_fll_locks_onto_the_wave_frequency_despite_a_bias() -> None:
    for w_true, w0 in ((1.0, 0.6), (0.7, 1.6)):
        fll = FrequencyLockedLoop(w0, 0.01)
        w = w0
        for k in range(6000):
            w = fll.step(0.02 * math.sin(w_true * k * 0.01) + 0.01)
        assert abs(w - w_true) < 0.01 * w_true


def test_block_internal_model_is_zero_while_off_and_then_estimates() -> None:
    cfg = ObserverConfig(kind="internal_model", frequencies=(1.0,), fin_map=False)
    block = ObserverBlock(P, 0.78, 100.0, active=lambda t: t >= 1.0, config=cfg)
    out = [block.step(k * 0.01, np.array([0.06, 0.001, 0.01]), (2.0, 0.1)) for k in range(200)]
    assert np.all(np.array(out[:100]) == 0.0)
    assert np.any(np.array(out[100:]) != 0.0)
    assert block.frequencies == (1.0,)


def test_block_paper_kind_is_the_reference_ndo() -> None:
    """kind paper (the default) gives exactly what the NDO of Eq 9-10 gives."""
    a = ObserverBlock(P, 0.78, 100.0)
    b = ObserverBlock(P, 0.78, 100.0, config=ObserverConfig(kind="paper", gain=0.78))
    for k in range(50):
        nu = np.array([0.05 + 1e-3 * k, 0.001, 0.01])
        assert np.array_equal(a.step(k * 0.01, nu, (2.0, 0.1)), b.step(k * 0.01, nu, (2.0, 0.1)))


def test_options_are_checked() -> None:
    cfg = config_from_options(0.78, {"kind": "internal_model", "frequencies": 0.5})
    assert cfg.frequencies == (0.5,)
    with pytest.raises(FishConfigError, match="kind"):
        config_from_options(0.78, {"kind": "kalman"})
    with pytest.raises(FishConfigError, match="unknown observer key"):
        config_from_options(0.78, {"poles": 3})
    with pytest.raises(FishConfigError, match="one frequency"):
        config_from_options(
            0.78,
            {"kind": "internal_model", "frequencies": [1.0, 0.3], "estimate_frequency": True},
        )


def test_gain_matches_the_closed_form_of_docs_design() -> None:
    """One oscillator, all four poles at -lambda: L of docs/design.md section 5a."""
    m, w, lam = P.m22, 1.0, 0.8
    a, c = oscillator_model(m, [w])
    gain = ackermann_gain(a, c, [-lam] * 4)
    l2 = m * lam**4 / w**2
    expected = [4 * lam, l2, m * (6 * lam**2 - w**2) - l2, 4 * m * lam * (lam**2 - w**2) / w]
    assert_allclose(gain, expected, rtol=1e-9)
