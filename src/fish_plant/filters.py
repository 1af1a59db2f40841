"""Tail-beat averaging of measured motion.

The un-averaged tail makes the yaw rate ripple at the beat frequency by about as much as
steering needs (NOTES.md, docs/design.md). Controller and observer act on the motion averaged
over one tail beat: a moving average whose window is one beat period at the frequency the fin
was commanded. A moving average over exactly one period removes the beat and all its harmonics;
its price is a delay of half a period (0.15 s at 3.3 Hz).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from fish_msgs_py.errors import FishConfigError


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
        self._buf: deque[np.ndarray] = deque(maxlen=self.max_window)
        self._last_raw: np.ndarray | None = None
        self._unwrapped: np.ndarray | None = None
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
        if math.isfinite(freq_hz):
            if self._freq is None:
                self._freq = float(freq_hz)
            else:
                a = (1.0 / self.rate) / (self.freq_lag + 1.0 / self.rate)
                self._freq += a * (float(freq_hz) - self._freq)
        freq_hz = self._freq if self._freq is not None else 0.0
        x = np.array(sample, dtype=float).reshape(self.size)
        if self.angle_index:
            if self._last_raw is None:
                self._unwrapped = x.copy()
            else:
                assert self._unwrapped is not None
                un = x.copy()
                for i in self.angle_index:
                    dpsi = math.remainder(x[i] - self._last_raw[i], 2.0 * math.pi)
                    un[i] = self._unwrapped[i] + dpsi
                self._unwrapped = un
            self._last_raw = x
            x = self._unwrapped.copy()
        self._buf.append(x)
        w = min(float(len(self._buf)), self.window(freq_hz))
        n = int(w)
        frac = w - n
        acc = np.zeros(self.size)
        for k in range(1, n + 1):
            acc += self._buf[-k]
        if frac > 1e-12 and n < len(self._buf):
            acc += frac * self._buf[-(n + 1)]
        else:
            w = float(n)
        return acc / w
