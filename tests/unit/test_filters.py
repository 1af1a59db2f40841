"""Unit tests of fish_plant.filters.TailBeatFilter (moving average over one tail beat)."""

from __future__ import annotations

import cmath
import math
from collections.abc import Iterable
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fish_msgs_py.errors import FishConfigError
from fish_plant.filters import IncrementAverage, TailBeatFilter

pytestmark = pytest.mark.unit

RATE = 100.0  # Hz, control rate
DT = 1.0 / RATE


def _beat(t: float, f: float, a1: float = 1.0, a2: float = 0.5) -> float:
    """Beat frequency plus its 2nd harmonic (phases arbitrary)."""
    return a1 * math.sin(2 * math.pi * f * t + 0.3) + a2 * math.cos(4 * math.pi * f * t - 1.1)


def _run(flt: TailBeatFilter, xs: Iterable[Any], freqs: Iterable[float]) -> np.ndarray:
    return np.array([flt.step(np.atleast_1d(x), f) for x, f in zip(xs, freqs)])


def _gain(window: float, theta: float) -> float:
    """|H| of the FIR the filter is: weights 1 (n newest samples) and frac (next), over W."""
    n = int(window)
    frac = window - n
    h = sum(cmath.exp(-1j * theta * k) for k in range(n)) + frac * cmath.exp(-1j * theta * n)
    return abs(h) / window


# --- removal of the beat -----------------------------------------------------------------------
@pytest.mark.parametrize("freq", [2.0, 2.5, 3.125, 1.25])  # windows of 50, 40, 32, 80 samples
def test_integer_window_removes_beat_and_harmonic(freq: float) -> None:
    """Window = exactly one beat (an integer number of samples): the beat and its 2nd
    harmonic are removed to < 1e-9 of their amplitude once the window is full."""
    flt = TailBeatFilter(1, RATE)
    w = flt.window(freq)
    assert w == RATE / freq and w == int(w)
    ts = np.arange(400) * DT
    out = _run(flt, [_beat(t, freq) for t in ts], [freq] * len(ts))[:, 0]
    full = int(w)  # from the w-th sample on the window holds one full beat
    assert np.abs(out[full - 1 :]).max() < 1e-9 * 1.5
    assert np.abs(out[: full // 2]).max() > 0.1  # before that it does not (test is not vacuous)


def test_fractional_window_leaves_the_fir_residue() -> None:
    """At f_max = 3.3 Hz the window is 30.30 samples; the fractional weight cannot cancel a
    sampled sinusoid exactly. The steady residue equals the FIR gain |H(2 pi f / rate)|
    (1.4e-3 at 3.3 Hz), the same formula that is 0 for integer windows."""
    freq = 3.3
    flt = TailBeatFilter(1, RATE)
    w = flt.window(freq)
    assert_allclose(w, RATE / freq, rtol=1e-15)
    ts = np.arange(600) * DT
    out = _run(flt, [math.sin(2 * math.pi * freq * t + 0.3) for t in ts], [freq] * len(ts))
    residue = np.abs(out[100:, 0]).max()
    g1 = _gain(w, 2 * math.pi * freq * DT)
    assert_allclose(residue, g1, rtol=1e-2)
    assert residue < 2e-3
    assert _gain(40.0, 2 * math.pi * 2.5 * DT) < 1e-15  # the same FIR at an integer window


def test_passes_constant_exactly() -> None:
    """Exact to rounding (a sum of <= 100 samples: rtol 1e-14), also while filling."""
    c = np.array([0.123, -4.5, 1e3])
    for freq in (2.5, 3.3, 0.0, math.nan):
        flt = TailBeatFilter(3, RATE)
        for k in range(150):
            y = flt.step(c, freq)
            assert_allclose(y, c, rtol=1e-14, atol=0, err_msg=f"f={freq}, k={k}")


def test_constant_plus_beat_leaves_the_constant() -> None:
    flt = TailBeatFilter(2, RATE)
    freq = 2.5
    ts = np.arange(200) * DT
    xs = [np.array([0.08 + 0.02 * _beat(t, freq), -0.3 + 0.1 * _beat(t, freq)]) for t in ts]
    out = _run(flt, xs, [freq] * len(ts))
    assert_allclose(out[40:], np.tile([0.08, -0.3], (160, 1)), rtol=0, atol=1e-12)


# --- angles -----------------------------------------------------------------------------------
@pytest.mark.parametrize("rate_sign", [1.0, -1.0])
def test_angle_unwrap_across_pi(rate_sign: float) -> None:
    """psi(t) = +-(3.0 + 0.4 t) wrapped to (-pi, pi]: the average is of the unwrapped angle
    (a ramp delayed by (W - 1)/2 samples), continuous across +-pi; the other component is
    averaged as it is."""
    freq = 2.5  # W = 40 samples
    flt = TailBeatFilter(2, RATE, angle_index=(0,))
    ts = np.arange(300) * DT
    psi = rate_sign * (3.0 + 0.4 * ts)
    raw = [np.array([math.remainder(p, 2 * math.pi), 0.01 * k]) for k, p in enumerate(psi)]
    assert max(abs(np.diff([r[0] for r in raw]))) > 6.0  # the input does wrap
    out = _run(flt, raw, [freq] * len(ts))
    w = 40
    delayed = psi[w - 1 :] - rate_sign * 0.4 * (w - 1) / 2 * DT
    assert_allclose(out[w - 1 :, 0], delayed, rtol=0, atol=1e-12)
    assert np.abs(np.diff(out[:, 0])).max() <= 0.4 * DT + 1e-12
    assert_allclose(out[w - 1 :, 1], 0.01 * (np.arange(w - 1, 300) - (w - 1) / 2), atol=1e-12)


def test_non_angle_component_is_not_unwrapped() -> None:
    flt = TailBeatFilter(1, RATE)
    for _ in range(40):
        flt.step(np.array([3.1]), 2.5)
    y = flt.step(np.array([-3.1]), 2.5)
    assert_allclose(y, (39 * 3.1 - 3.1) / 40, rtol=1e-14)


# --- window and its frequency ---------------------------------------------------------------
def test_window_length() -> None:
    flt = TailBeatFilter(1, RATE, min_freq=1.0)
    assert flt.window(2.5) == 40.0
    assert_allclose(flt.window(3.3), 30.303030303030305, rtol=1e-15)
    assert flt.window(0.5) == 100.0  # clipped at one period of min_freq
    assert flt.window(0.0) == 100.0 and flt.window(math.nan) == 100.0
    assert flt.window(1e4) == 1.0


def test_window_frequency_follows_command_through_lag() -> None:
    """A ramp x = t through the filter comes out delayed by D(W) = (n(n-1)/2 + frac n)/W
    samples; W follows the command through a first-order lag of 0.3 s."""
    flt = TailBeatFilter(1, RATE)
    f_old, f_new = 2.0, 3.0
    a = DT / (flt.freq_lag + DT)
    f_win = f_old
    for k in range(400):
        cmd = f_old if k < 100 else f_new
        if k > 0:
            f_win += a * (cmd - f_win)
        y = flt.step(np.array([k * DT]), cmd)[0]
        if k >= 100:
            w = min(float(k + 1), flt.window(f_win))
            n = int(w)
            frac = w - n
            delay = (n * (n - 1) / 2 + frac * n) / w
            assert_allclose(y, (k - delay) * DT, rtol=0, atol=1e-12, err_msg=f"k={k}")
    # 3 s after the change (10 lags) the window is one beat at the new frequency
    assert_allclose(f_win, f_new, atol=1e-4)


def test_output_continuous_when_frequency_changes_slowly() -> None:
    """f: 2 -> 3 Hz over 10 s on x = 0.1 t + 0.5: each output step is 0.1 dt to 2 %. (An
    integer window would jump the delay by 1/2 sample, a 50 % step, at each rounding.)"""
    flt = TailBeatFilter(1, RATE)
    n = 1200
    freqs = 2.0 + np.clip(np.arange(n) * DT - 1.0, 0.0, 10.0) / 10.0
    ts = np.arange(n) * DT
    out = _run(flt, 0.1 * ts + 0.5, freqs)[:, 0]
    steps = np.diff(out[60:])
    assert_allclose(steps, 0.1 * DT, rtol=0.02)
    # the window did sweep through several integers
    assert flt.window(freqs[60]) - flt.window(freqs[-1]) > 10


def test_non_finite_frequency_keeps_last_window() -> None:
    a = TailBeatFilter(1, RATE)
    b = TailBeatFilter(1, RATE)
    ts = np.arange(120) * DT
    for k, t in enumerate(ts):
        x = np.array([_beat(t, 2.5) + t])
        ya = a.step(x, 2.5)
        yb = b.step(x, 2.5 if k < 60 else math.nan)
        assert_allclose(yb, ya, rtol=0, atol=1e-15)


def test_bad_construction() -> None:
    with pytest.raises(FishConfigError, match="rate"):
        TailBeatFilter(1, 0.0)
    with pytest.raises(FishConfigError, match="rate"):
        TailBeatFilter(1, math.inf)
    with pytest.raises(FishConfigError, match="min_freq"):
        TailBeatFilter(1, RATE, min_freq=0.0)


# --- the per-component sums equal the vector sums of commit 468fd3d bit for bit (issue 13) -----
def _reference_average(buf: list[np.ndarray], w: float) -> np.ndarray:
    """The average of 468fd3d: numpy vector adds newest first, then the fractional sample."""
    n = int(w)
    frac = w - n
    acc = np.zeros(buf[0].shape)
    for k in range(1, n + 1):
        acc += buf[-k]
    if frac > 1e-12 and n < len(buf):
        acc += frac * buf[-(n + 1)]
    else:
        w = float(n)
    return acc / w


@pytest.mark.parametrize("angles", [(), (2,)])
def test_average_is_bit_identical_to_vector_sums(angles: tuple[int, ...]) -> None:
    """Random samples and frequencies (NaN now and then: the window holds): every output
    equals the reference's to the last bit, while filling and after."""
    rng = np.random.default_rng(5)
    flt = TailBeatFilter(3, RATE, angle_index=angles)
    fed: list[np.ndarray] = []
    raw_prev: float | None = None
    for k in range(600):
        x = rng.normal(size=3) * np.array([0.1, 0.05, 4.0])  # yaw steps of up to ~2 pi
        f = math.nan if k % 50 == 25 else float(rng.uniform(0.5, 4.0))
        y = flt.step(x, f)
        v = x.copy()
        if angles:  # the filter's unwrap, recomputed
            if raw_prev is not None:
                v[2] = fed[-1][2] + math.remainder(x[2] - raw_prev, 2 * math.pi)
            raw_prev = float(x[2])
        fed.append(v)
        buf = fed[-flt.max_window :]
        assert flt._freq is not None
        ref = _reference_average(buf, min(float(len(buf)), flt.window(flt._freq)))
        assert y.tolist() == ref.tolist(), f"step {k}"


# --- IncrementAverage: the average of the increments, re-integrated (issue 10) ----------------
def test_increment_average_is_the_moving_average_for_a_constant_window() -> None:
    """Window constant (one command frequency): once the window is full the level differs
    from the moving average by a constant (the start), so its increments are the average's."""
    rng = np.random.default_rng(3)
    inc = IncrementAverage(2, RATE)
    avg = TailBeatFilter(2, RATE)
    diffs = []
    for _ in range(400):
        x = rng.normal(size=2)
        diffs.append(inc.step(x, 2.5) - avg.step(x, 2.5))
    late = np.array(diffs[avg.max_window :])
    assert np.ptp(late, axis=0).max() < 1e-12


def test_increment_average_keeps_the_derivative_when_the_window_changes() -> None:
    """A beat ripple x = sin(phi) whose beat frequency (and so the window) swings between 1 and
    3.3 Hz at the servo's slew limit, as a fish's does in waves. Every increment of the level is
    the window average of the increments (the mean of x' over the window, the identity an
    observer on M v' = tau + d needs); the moving average's own increments are not: they carry
    (W'/W) (x(t - W) - avg x), here as large as the ripple's averaged rate itself."""
    inc = IncrementAverage(1, RATE)
    avg = TailBeatFilter(1, RATE)
    ref = TailBeatFilter(1, RATE)  # the window average of the increments, recomputed
    phi, f_servo = 0.0, 1.0
    x_prev: float | None = None
    lvl_prev = avg_prev = 0.0
    err_inc, err_avg, size = [], [], []
    for k in range(2000):
        t = k * DT
        target = 3.3 if (t % 4.0) < 2.0 else 1.0
        f_servo += min(max(target - f_servo, -10.0 * DT), 10.0 * DT)  # f_slew 10 Hz/s
        x = math.sin(phi)
        lvl, a = inc.step(np.array([x]), f_servo)[0], avg.step(np.array([x]), f_servo)[0]
        r = ref.step(np.array([0.0 if x_prev is None else x - x_prev]), f_servo)[0]
        if k >= 200:
            err_inc.append(lvl - lvl_prev - r)
            err_avg.append(a - avg_prev - r)
            size.append(r)
        x_prev, lvl_prev, avg_prev = x, lvl, a
        phi += 2.0 * math.pi * f_servo * DT
    assert np.abs(err_inc).max() < 1e-12
    assert np.sqrt(np.mean(np.square(err_avg))) > 0.5 * np.sqrt(np.mean(np.square(size)))
