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
from fish_plant.filters import IncrementAverage, TailBeatFilter
from fish_plant.fin import lighthill_wrench, mean_fin_wrench
from fish_plant.params import load_fish_params
from fish_plant.plant import ExactPlant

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
    assert not config_from_options(0.78, {"kind": "internal_model"}).fin_phase  # the default
    assert config_from_options(0.78, {"kind": "internal_model", "fin_phase": True}).fin_phase
    with pytest.raises(FishConfigError, match="fin_phase='yes' must be true or false"):
        config_from_options(0.78, {"fin_phase": "yes"})
    with pytest.raises(FishConfigError, match="fin_phase=true needs kind internal_model"):
        config_from_options(0.78, {"kind": "paper", "fin_phase": True})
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


# --- the measurement while the beat frequency swings (issue 10, offshore) ---------------------
D_CONST = np.array([-0.01, 0.0048, -0.0006])  # N, N, N m: a tether-like pull and offshore's
# fin asymmetry (offshore.yaml)


def _swinging_beat(seconds: float = 40.0) -> dict[str, np.ndarray]:
    """The exact plant, open loop, under D_CONST: the tail beat steps between 1.0 and 3.3 Hz
    every 3 s at the servo's slew limit (a fish slowing and speeding up in waves), bias 0.1 rad.

    Returns the samples a 100 Hz observer gets: t, nu, the command of the interval before,
    and the plant's instantaneous fin wrench (Eq 43 at its phase) at each sample.
    """
    plant = ExactPlant(P)
    st = plant.initial_state([0.0, 0.0, 0.0], [0.08, 0.0, 0.0])
    dt, f_cmd, prev = 0.01, 0.0, (0.0, 0.0)
    rows: dict[str, list[np.ndarray]] = {"t": [], "nu": [], "cmd": [], "fin": []}
    for k in range(int(seconds / dt)):
        target = 3.3 if (k * dt) % 6.0 < 3.0 else 1.0
        f_cmd += min(max(target - f_cmd, -P.f_slew * dt), P.f_slew * dt)
        w = 2.0 * math.pi * st.freq
        s_phi = math.sin(float(st.x[6]))
        fin = lighthill_wrench(P, st.bias + P.delta_a * s_phi, -P.delta_a * w * w * s_phi)
        rows["t"].append(np.array([k * dt]))
        rows["nu"].append(st.nu)
        rows["cmd"].append(np.array(prev))
        rows["fin"].append(np.array(fin))
        st = plant.step(st, (f_cmd, 0.1), D_CONST, np.zeros(2), dt)
        prev = (f_cmd, 0.1)
    return {k: np.array(v) for k, v in rows.items()}


def _late_rms(t: np.ndarray, d_hat: np.ndarray) -> np.ndarray:
    late = t[:, 0] >= 10.0
    rel: np.ndarray = np.sqrt(np.mean((d_hat[late] - D_CONST) ** 2, axis=0)) / np.abs(D_CONST)
    return rel


def test_averaged_increments_make_the_exact_lumped_model_exact() -> None:
    """With the exact plant's own fin wrench in the model (averaged over the beat like the
    damping), the only thing left between the observer and D_CONST is its measurement. The
    sum of the averaged velocity increments (IncrementAverage) gives < 12 % on every axis; the
    moving average of the velocity (the observer before) is > 30 % wrong on every axis: the
    window follows the beat frequency, and d/dt of an average over a changing window is not the
    average of v' (docs/design.md 5a)."""
    run = _swinging_beat()
    f = run["cmd"][:, 0]

    def estimate(measure: IncrementAverage | TailBeatFilter) -> np.ndarray:
        avg_u = TailBeatFilter(3, 100.0)
        im = InternalModelObserver(MODEL, [0.5], 0.8, 0.01)
        st = im.initial_state()
        out = []
        for nu, fin, fk in zip(run["nu"], run["fin"], f):
            u = avg_u.step(fin - MODEL.b_times_v(nu), fk)  # the averaged lumped input
            y = measure.step(nu, fk)
            # u already holds the damping: B(v) v at zero velocity is 0
            st, d_hat = im.step(st, y, u, delay=0.0, damping_nu=np.zeros(3))
            out.append(d_hat)
        return np.array(out)

    new = _late_rms(run["t"], estimate(IncrementAverage(3, 100.0)))
    old = _late_rms(run["t"], estimate(TailBeatFilter(3, 100.0)))
    assert np.all(new < 0.12), new
    assert np.all(old > 0.30), old


def _block_on_swinging_beat(fin_phase: bool) -> np.ndarray:
    run = _swinging_beat()
    cfg = ObserverConfig(kind="internal_model", frequencies=(0.5,), fin_phase=fin_phase)
    block = ObserverBlock(P, 0.78, 100.0, config=cfg)
    d_hat = np.array(
        [
            block.step(float(t[0]), nu, (float(c[0]), float(c[1])))
            for t, nu, c in zip(run["t"], run["nu"], run["cmd"])
        ]
    )
    return _late_rms(run["t"], d_hat)


def test_block_with_the_tail_phase_estimates_every_axis_on_a_swinging_beat() -> None:
    """The observer block with ``fin_phase`` (Eq 43 at the servo model's phase, B(v) v
    of the raw velocity, both beat-averaged) on the same run, from the commands alone: within
    5 / 5 / 15 % (surge / sway / yaw; issue 10's targets) of the true wrench (measured 2.3 /
    3.9 / 9.5 %). The block reconstructs the plant's phase itself (fish_plant.fin.
    TailPhaseModel); the test above gave the observer the plant's own wrench."""
    rel = _block_on_swinging_beat(fin_phase=True)
    assert np.all(rel < np.array([0.05, 0.05, 0.15])), rel


def test_block_on_the_fin_map_misses_sway_and_yaw_on_a_swinging_beat() -> None:
    """The block as shipped (``fin_phase: false``: the identified fin map, beat-averaged
    B(v) v) on the same run:
    surge within 10 % of the true force (the moving-average measurement gave 36 %), but sway
    and yaw 53 / 133 % wrong: the mean-wrench model misses the Lighthill wrench's beat average
    while the frequency swings within a beat (docs/design.md 5a), which no measurement can fix
    and the tail phase does (the test above)."""
    rel = _block_on_swinging_beat(fin_phase=False)
    assert rel[0] < 0.10, rel
    assert np.all(rel[1:] > 0.30), rel
