"""Tail-beat averaging of measured motion.

The un-averaged tail makes the yaw rate ripple at the beat frequency by about as much as
steering needs (NOTES.md, docs/design.md). Controller and observer act on the motion averaged
over one tail beat: a moving average whose window is one beat period at the frequency the fin
was commanded. A moving average over exactly one period removes the beat and all its harmonics;
its price is a delay of half a period (0.15 s at 3.3 Hz).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fish_msgs_py.errors import FishConfigError

_FLOAT64 = np.dtype(np.float64)
#: The sequential cumulative sum (np.cumsum's ufunc, without its dispatch: a third the cost)
_accumulate = np.add.accumulate


class TailBeatFilter:
    """Moving average over one tail-beat period of a vector signal sampled at ``rate`` Hz.

    ``angle_index`` lists components that are angles: they are unwrapped before averaging
    and the average is returned unwrapped (continuous).
    """

    def __init__(
        self, size: int, rate: float, min_freq: float = 1.0, angle_index: tuple[int, ...] = ()
    ) -> None:
        if rate <= 0.0 or not math.isfinite(rate):
            raise FishConfigError(f"filter rate {rate} Hz must be > 0")
        if min_freq <= 0.0:
            raise FishConfigError(f"filter min_freq {min_freq} Hz must be > 0")
        self.size = int(size)
        self.rate = float(rate)
        self.max_window = max(2, int(math.ceil(rate / min_freq)) + 1)
        self.angle_index = tuple(angle_index)
        # the last max_window samples, newest first, at rows _head .. _head + max_window - 1:
        # each sample is written twice, max_window rows apart, so the window is one slice
        self._buf = np.zeros((2 * self.max_window, self.size))
        self._head = self.max_window
        self._filled = 0
        self._last_raw: list[float] | None = None
        self._unwrapped: list[float] | None = None
        self._freq: float | None = None
        self.freq_lag = 0.3  # s, lag of the window frequency behind the command

    def window(self, freq_hz: float) -> float:
        """Length of one beat period at freq_hz in samples (fractional, in [1, max_window]).

        Fractional so that the average is continuous in the frequency: an integer window
        would jump when the commanded frequency crosses a rounding boundary and feed that
        jump back into the command (a period-2 chatter seen in the closed loop).
        """
        if freq_hz <= 0.0 or not math.isfinite(freq_hz):
            return float(self.max_window - 1)
        return float(min(self.max_window - 1, max(1.0, self.rate / freq_hz)))

    def step(self, sample: np.ndarray, freq_hz: float) -> np.ndarray:
        """Push one sample and return the average over the last beat period.

        The window follows the commanded frequency through a first-order lag of
        ``freq_lag`` seconds (the servo's own slew makes the real beat lag the command too),
        which also keeps the command from feeding back into its own filter at 100 Hz.
        """
        return np.array(self.step_values(sample, freq_hz))

    def step_values(self, sample: Any, freq_hz: float) -> list[float]:
        """:meth:`step` as a list of floats (the same values, no array): for per-step callers.

        ``sample`` is an array, list or tuple of ``size`` numbers.
        """
        rate = self.rate
        isfinite = math.isfinite
        if isfinite(freq_hz):
            if self._freq is None:
                self._freq = float(freq_hz)
            else:
                a = (1.0 / rate) / (self.freq_lag + 1.0 / rate)
                self._freq += a * (float(freq_hz) - self._freq)
        freq_hz = self._freq if self._freq is not None else 0.0
        kind = type(sample)
        if (
            kind is np.ndarray
            and (sample.dtype is _FLOAT64 or sample.dtype == _FLOAT64)
            and sample.shape == (self.size,)
        ):
            x = sample.tolist()  # the common cases, as the conversion below gives them
        elif (kind is list or kind is tuple) and len(sample) == self.size:
            x = [float(v) for v in sample]
        else:
            x = np.asarray(sample, dtype=float).reshape(self.size).tolist()
        if self.angle_index:
            if self._last_raw is None:
                self._unwrapped = list(x)
            else:
                assert self._unwrapped is not None
                un = list(x)
                for i in self.angle_index:
                    dpsi = math.remainder(x[i] - self._last_raw[i], 2.0 * math.pi)
                    un[i] = self._unwrapped[i] + dpsi
                self._unwrapped = un
            self._last_raw = x
            x = self._unwrapped
        m = self.max_window
        head = self._head - 1 if self._head > 0 else m - 1
        self._head = head
        buf = self._buf
        buf[head] = x
        buf[head + m] = x
        filled = self._filled = self._filled + 1 if self._filled < m else m
        # self.window(freq_hz), inlined (the min and max as comparisons, the same values)
        if freq_hz <= 0.0 or not isfinite(freq_hz):
            win = float(m - 1)
        else:
            q = rate / freq_hz
            q = q if q > 1.0 else 1.0
            win = q if q < m - 1 else float(m - 1)
        w = win if win < filled else float(filled)
        n = int(w)
        frac = w - n
        # Newest first, one addition at a time (a cumulative sum is sequential, unlike a
        # numpy sum's pairwise reduction): the same additions in the same order as summing
        # the sample vectors from 0.0, so the result is bit-identical to the vector sum (a
        # running sum would differ in the last bits and cannot follow a moving window
        # length). The + 0.0 is the start value's: it only turns a sum of -0.0 into 0.0.
        sums = _accumulate(buf[head : head + n])[n - 1].tolist()  # along axis 0
        if frac > 1e-12 and n < filled:
            return [(acc + 0.0 + frac * v) / w for acc, v in zip(sums, buf[head + n].tolist())]
        w = float(n)
        return [(acc + 0.0) / w for acc in sums]


class IncrementAverage:
    """A level whose every increment is the one-beat average of the signal's increments.

    An observer built on ``M v' = tau - B(v) v + d`` differentiates its velocity measurement
    through the model. Fed the moving average of the velocity, it needs
    ``d/dt avg(v) = avg(v')``, and that holds only while the window length is constant: with a
    window W(t) that follows the commanded beat frequency,

        d/dt avg(v) = avg(v') + (W' / W) (v(t - W) - avg(v)),

    and the second term, the tail-beat ripple at the window's edge times the window's rate of
    change, is reported as disturbance. At low beat frequencies the window (rate / f samples)
    changes by several samples per step as the frequency slews, and the fin command's own
    beat-locked residue rectifies the term into a slowly varying error (docs/design.md 5a).

    This filter averages the per-sample increments x_k - x_(k-1) over the same window
    (:class:`TailBeatFilter`, the same frequency lag) and sums them: every increment of the
    output is the window average of the signal's increments, whatever the window does, so
    ``d/dt`` of the output is ``avg(v')`` exactly (in the rectangle rule of the samples). For
    a constant window the output is the moving average itself (after the first window); when
    the window changes, the two differ by a slowly varying offset that an observer absorbs
    into its velocity state (a constant measurement offset does not move its estimate).
    """

    def __init__(self, size: int, rate: float, min_freq: float = 1.0) -> None:
        """``size`` components at ``rate`` [Hz]; the window as :class:`TailBeatFilter`'s."""
        self.size = int(size)
        self.increments = TailBeatFilter(size, rate, min_freq)
        self._last: np.ndarray | None = None
        self._level: np.ndarray | None = None

    def step(self, sample: np.ndarray, freq_hz: float) -> np.ndarray:
        """Push one sample; returns the level (the first sample itself at the first call)."""
        x = np.asarray(sample, dtype=float).reshape(self.size)
        if self._last is None or self._level is None:
            self.increments.step(np.zeros(self.size), freq_hz)  # keep the window in step
            self._level = x.copy()
        else:
            self._level = self._level + self.increments.step(x - self._last, freq_hz)
        self._last = x.copy()
        level: np.ndarray = self._level.copy()
        return level
