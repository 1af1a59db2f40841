"""Beat-synchronous averaging: the mean of a signal over exactly one tail beat *in phase*.

The tail makes the yaw rate ripple at the beat frequency by as much as steering needs
(NOTES.md). :class:`fish_plant.filters.TailBeatFilter` averages over one beat period *in
time*, at a lagged copy of the commanded frequency; when the frequency changes (a bend, a
speed change) the window is a few per cent off the real beat and the residue of the ripple
reaches the bias as a line at the beat frequency (issue 9: 0.02-0.05 rad, 2-5 reversals/s).

This filter removes that residue at its source. The fin's phase obeys phi' = 2 pi f_s with
f_s the servo's frequency, which follows the command through the slew limit ``f_slew``
(``fish_plant.plant``); the filter runs the same servo model on the commands it is given and
so knows how much phase each sample interval advanced, dphi_k. The average is taken over the
most recent samples whose phase advances add up to exactly one cycle, each weighted by its
dphi (the rectangle rule *in phase*, the last one fractional):

    x_avg = sum_k x_k dphi_k / (2 pi),   sum_k dphi_k = 2 pi.

A ripple that is a periodic function of the fin phase (the Lighthill wrench of Eq 43 and the
motion it causes) then averages to zero whatever the frequency does within the beat, and its
harmonics with it. Like every one-beat average it delays the signal by about half a beat.
Below ``min_freq`` (one beat longer than the buffer) it falls back to the plain mean of the
buffer. Angles (``angle_index``) are unwrapped before averaging.
"""

from __future__ import annotations

import math

import numpy as np

from fish_msgs_py.errors import FishConfigError


class BeatAverage:
    """Average over one tail beat in fin phase of a vector signal sampled at ``rate`` Hz."""

    def __init__(
        self,
        size: int,
        rate: float,
        f_slew: float,
        min_freq: float = 1.0,
        angle_index: tuple[int, ...] = (),
    ) -> None:
        """A filter of ``size`` components at ``rate`` [Hz], servo slew ``f_slew`` [Hz/s].

        Raises:
            FishConfigError: a rate, slew or minimum frequency that is not finite and > 0.
        """
        for name, value in (("rate", rate), ("f_slew", f_slew), ("min_freq", min_freq)):
            if not (math.isfinite(value) and value > 0.0):
                raise FishConfigError(f"beat average {name}={value!r} must be finite and > 0")
        self.size = int(size)
        self.dt = 1.0 / float(rate)
        self.f_slew = float(f_slew)
        self.capacity = int(math.ceil(rate / min_freq)) + 2
        self.angle_index = tuple(angle_index)
        self._x = np.zeros((self.capacity, self.size))
        self._dphi = np.zeros(self.capacity)  # cycles advanced over each sample's interval
        self._n = 0  # samples held (<= capacity); the newest is at index _n - 1 after a roll
        self._f_servo = 0.0
        self._last_raw: np.ndarray | None = None
        self._unwrapped: np.ndarray | None = None
        #: Half the length of the last window [s] (the average's delay, to first order).
        self.half_window = 0.0

    def _unwrap(self, x: np.ndarray) -> np.ndarray:
        if not self.angle_index:
            return x
        if self._last_raw is None or self._unwrapped is None:
            self._unwrapped = x.copy()
        else:
            un = x.copy()
            for i in self.angle_index:
                un[i] = self._unwrapped[i] + math.remainder(
                    x[i] - self._last_raw[i], 2.0 * math.pi
                )
            self._unwrapped = un
        self._last_raw = x
        return np.array(self._unwrapped, dtype=float)

    def step(self, sample: np.ndarray, freq_cmd: float) -> np.ndarray:
        """Push one sample and return its beat average.

        Args:
            sample: (size,) the signal at this step.
            freq_cmd: the fin frequency command that acted over the interval ending at this
                sample [Hz] (the command of the step before).
        """
        x = self._unwrap(np.array(sample, dtype=float).reshape(self.size))
        f_old = self._f_servo
        if math.isfinite(freq_cmd):
            lim = self.f_slew * self.dt
            self._f_servo = f_old + min(max(float(freq_cmd) - f_old, -lim), lim)
        dphi = 0.5 * (f_old + self._f_servo) * self.dt  # cycles over this interval
        if self._n < self.capacity:
            self._x[self._n] = x
            self._dphi[self._n] = dphi
            self._n += 1
        else:
            self._x = np.roll(self._x, -1, axis=0)
            self._dphi = np.roll(self._dphi, -1)
            self._x[-1] = x
            self._dphi[-1] = dphi
        n = self._n
        dp = self._dphi[:n][::-1]  # newest first
        cyc = np.cumsum(dp)
        full = int(np.searchsorted(cyc, 1.0))  # index of the sample that completes a cycle
        xs = self._x[:n][::-1]
        if full >= n:  # less than one beat in the buffer: plain mean
            self.half_window = 0.5 * n * self.dt
            return np.asarray(np.mean(xs, axis=0))
        w = dp[: full + 1].copy()
        w[full] -= cyc[full] - 1.0  # the oldest sample counts only for its share of the cycle
        share = w[full] / dp[full] if dp[full] > 0.0 else 1.0
        self.half_window = 0.5 * (full + share) * self.dt  # fractional: continuous in f
        return np.asarray(w @ xs[: full + 1])
