"""Model watch (issue 11): notice that the fish responds very differently from its model.

The NDO (Eq 9) estimates everything the agent model does not explain: the water's forces and
the model's own error. On the right model its estimate is the disturbance, which averages out
over a few seconds (a wave) or stays a fraction of the fin's authority (the shipped scenarios
size every disturbance at about 20 % of it). On the wrong fish it is the model error, which
is a force of the size of the fin's own: a fish with twice the drag, half the fin or twice the
lever arm makes d_hat run at the size of the force the fin actually delivers. The watch
therefore compares the low-passed estimate with the fin's authority on the model,

    e_x   = LP(|d_hat_x|)   / max_thrust                        (surge)
    e_psi = LP(|d_hat_psi|) / (c_t max_thrust sin(bias_max))    (yaw)

(LP: first-order low-pass of time constant ``window``, which takes the mean out of a wave), and
the saturation of the fin, the fraction of time the command sits at f_max or +-bias_max (also
low-passed), for the laws without observer.

The watch also counts the bias's **full swings** (the command going from beyond
-``swing_level`` bias_max to beyond +``swing_level`` bias_max or back) within ``swing_window``
seconds and reports the largest count (``peak_swings``, in ``metrics.json``). It is a measure,
not a trigger: a fish less damped in yaw than its model (damping_x0.5) chatters its bias from
limit to limit (5-7 swings in 20 s) while tracking within the issue's 5 % of the body length,
and the nominal fish itself shows the same bias sawtooth late in the shipped runs (3-5 swings
in 20 s after 75-88 s of the sine and the cloverleaf), so no swing count separates them
(docs/bringing_up_a_fish.md, "The model watch").

**The yaw drag error** (2026-12-25; given the measured velocity). A fish whose yaw damping or
fin lever arm differs from the model's does not show it as a large estimate: in a steady turn
the fin's torque balances the yaw drag, so the estimate is the *error* of that drag, a fraction
of the authority that grows with the turn rate. It shows instead as a correlation: the yaw
estimate follows the yaw drag. The watch regresses d_hat_psi on the model's yaw drag
N(nu) = n_v v + (N_r + N_rr |r|) r at the beat-averaged velocity (the blocks' tail-beat
filter at the commanded frequency), both through a critically damped low-pass at
``drag_lowpass`` (below the swell band, 0.52 rad/s and up, which it passes at 13 %; the
paper's 1 rad/s wave at 4 %), exponentially weighted over ``drag_window`` seconds, centred, with
a ridge (``drag_ridge`` x the yaw authority)^2 > 0 on the drag's variance so that a run that
does not turn reads 0 (and nothing divides by zero):

    kappa_psi = cov(d_hat_psi, N) / (var(N) + ridge^2),   the fish's yaw drag = (1 - kappa) N.

|kappa_psi| is the fourth signal, bound ``drag_bound``. Measured (docs/bringing_up_a_fish.md,
"The yaw drag error"): the nominal fish reads at most 0.16 on all ten shipped scenarios
(offshore; 0.13 on the cloverleaf), the variants whose yaw differs by half (damping x0.5 and
x1.5, c_t x0.5, soft_x0.5, wide_turn, fin x0.5) at least 0.38. The bound 0.3 lies between.
(The same regression on the surge and sway axes was measured and is not used: a tether or the
second-order wave drift is a drag the observer is there for, and reads 0.5-0.6 there.)
What it cannot tell (measured 2026-12-25): a yaw torque of the water that changes on the
turns' time scale. Through the loop it turns the fish a little and the estimate reports it, so
the estimate follows the drag here too: the nominal fish on a racetrack with a yaw wave of 20 %
of the authority at 0.1-0.2 rad/s reads 0.47-0.60 and fires at 12-14 s. Its message therefore
names both causes (``DRAG_ADVICE``) and the test that separates them: identify in still water.

It fires when one of the low-passed signals stays above its bound for ``hold`` seconds, after
``start`` seconds (the observer's own transient). Once fired it
stays fired and names the signal, its value and the bound, with the advice to identify the
fish (``fish-identify``, docs/bringing_up_a_fish.md).

Defaults (docs/bringing_up_a_fish.md has the measured margins): ``bound`` 0.4, twice the
20 % that the shipped disturbances take of the authority; saturation 0.9 (only counted while
tracking: acquisition from rest drives the fin to f_max on any fish; the nominal fish flying
the sine has its bias at a limit up to about 70 % of a 5 s window in the bends); ``window``
5 s (five wave periods of the paper's 1 rad/s wave: its mean is attenuated to about 1/5);
``hold`` 2 s; ``start`` 5 s; swings counted beyond +-80 % of bias_max within 20 s; yaw drag
error bound 0.3 over a 10 s window (so it can fire from 12 s, within the issue's 20 s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fish_msgs_py.errors import FishConfigError
from fish_plant.filters import TailBeatFilter
from fish_plant.params import FishParams

ADVICE = "the fish does not respond like its model: identify it (fish-identify)"
#: The fin saturation's advice: a saturated fin is also what a fish that *is* its model shows
#: when the path and the water ask more than it has (the nominal fish in current_turning from
#: 36.5 s, in swell from 53.5 s), so it names both causes.
SATURATION_ADVICE = (
    "the fin is at its limits: the path and the water ask more than the fish has, or the fish "
    "does not respond like its model: check the path against the fish (fish-run --retime "
    "flies it slower) or identify it (fish-identify)"
)
#: The yaw drag error's advice: a yaw torque of the water that changes on the time scale of the
#: turns (a slow yaw wave, a wandering tether) makes the yaw estimate follow the yaw drag too,
#: through the loop (the torque turns the fish a little, the estimate reports the torque), and
#: within one 10 s window the regression cannot tell the two apart (measured on the nominal
#: fish: docs/bringing_up_a_fish.md, "What the yaw drag error cannot tell"), so it names both
#: causes and the test that separates them.
DRAG_ADVICE = (
    "the fish's yaw drag differs from its model's, or a slow yaw torque of the water acts in "
    "step with its turns: identify it in still water (fish-identify); if the fit returns the "
    "model, the water was the cause"
)


@dataclass(frozen=True)
class ModelWatchConfig:
    """Bounds and times of the model watch (module docstring for the defaults' reasons)."""

    bound: float = 0.4  # -, LP(|d_hat|) as a fraction of the fin's authority on that axis
    saturation_bound: float = 0.9  # -, LP(fraction of time the fin command is at a limit)
    window: float = 5.0  # s, low-pass time constant
    hold: float = 2.0  # s, a signal must stay above its bound this long
    start: float = 5.0  # s, no verdict before this time
    swing_level: float = 0.8  # -, a full swing goes beyond +-this fraction of bias_max
    swing_window: float = 20.0  # s, the swings are counted within this long (reported)
    drag_bound: float = 0.3  # -, |kappa_psi|, the yaw drag error (module docstring)
    drag_window: float = 10.0  # s, window of the yaw drag regression
    drag_lowpass: float = 0.2  # rad/s, low-pass on both sides of that regression
    drag_ridge: float = 0.05  # -, its ridge as a fraction of the yaw authority

    def __post_init__(self) -> None:
        """Every value finite and > 0 (``start`` >= 0), FishConfigError naming it."""
        if not (0.0 < self.swing_level <= 1.0):
            raise FishConfigError(
                f"model watch swing_level={self.swing_level!r} must be in (0, 1]"
            )
        names = ("bound", "saturation_bound", "window", "hold", "start", "swing_window")
        for name in (*names, "drag_bound", "drag_window", "drag_lowpass", "drag_ridge"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0.0):
                raise FishConfigError(f"model watch {name}={v!r} must be finite and >= 0")
        if self.window <= 0.0 or self.bound <= 0.0 or self.saturation_bound <= 0.0:
            raise FishConfigError(
                f"model watch window={self.window}, bound={self.bound}, "
                f"saturation_bound={self.saturation_bound} must be > 0"
            )
        for name in ("drag_bound", "drag_window", "drag_lowpass", "drag_ridge"):
            if getattr(self, name) <= 0.0:
                raise FishConfigError(f"model watch {name}={getattr(self, name)} must be > 0")


@dataclass(frozen=True)
class ModelWatchState:
    """Low-passed signals, since when each is above its bound, and the verdict."""

    e_x: float = 0.0
    e_psi: float = 0.0
    saturation: float = 0.0
    above_since: tuple[float | None, ...] = (None, None, None, None)
    fired_at: float | None = None
    message: str = ""
    #: largest value of each signal after start (the yaw drag error: |kappa_psi|)
    peak: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    bias_side: int = 0  # -1 / +1: the limit side the bias last went beyond, 0: not yet
    swings: tuple[float, ...] = ()  # s, times of the full swings within the last window
    peak_swings: int = 0  # the largest number of swings within one window after start
    kappa_psi: float = 0.0  # -, the yaw drag error of this step (0 without the velocity)


#: Names of the watched signals, in the order of ``ModelWatchState.above_since``.
SIGNALS = ("surge estimate", "yaw estimate", "fin saturation", "yaw drag error")


def yaw_drag(params: FishParams, v: float, r: float) -> float:
    """N(nu) [N m]: the model's yaw drag n_v v + (N_r + N_rr |r|) r.

    The damping share of the yaw row of agent_model.b_times_v; the regressor of
    :class:`YawDragError`.
    """
    p = params
    return p.n_v * v + (p.n_r + p.n_rr * abs(r)) * r


class YawDragError:
    """kappa_psi of the module docstring, one ``step`` per control period.

    Mutable: it holds the tail-beat filter and the regression's running sums; the watch's
    verdict stays in :class:`ModelWatchState`.
    """

    def __init__(self, params: FishParams, rate: float, config: ModelWatchConfig) -> None:
        """The regression for the model ``params`` at ``rate`` [Hz]."""
        self.params = params
        self.dt = 1.0 / rate
        self.window = config.drag_window
        self.alpha = 1.0 - math.exp(-self.dt / config.drag_window)
        self.beta = 1.0 - math.exp(-self.dt * config.drag_lowpass)
        torque = params.c_t * params.max_thrust * math.sin(params.bias_max)
        self.ridge = (config.drag_ridge * torque) ** 2
        self.filter = TailBeatFilter(3, rate)
        self._lp: list[float] | None = None  # two stages of (drag, d_hat_psi)
        self._m = [0.0, 0.0, 0.0, 0.0]  # weighted means of N, d, N^2, N d
        self._n = 0

    def step(self, nu: np.ndarray, d_hat_psi: float, freq_hz: float) -> float:
        """kappa_psi after this sample (0 for the first window)."""
        _, v, r = self.filter.step_values(nu, freq_hz)
        n_drag = yaw_drag(self.params, v, r)
        d = float(d_hat_psi)
        if self._lp is None:
            self._lp = [n_drag, d, n_drag, d]
        lp, b = self._lp, self.beta
        lp[0] += b * (n_drag - lp[0])
        lp[1] += b * (d - lp[1])
        lp[2] += b * (lp[0] - lp[2])
        lp[3] += b * (lp[1] - lp[3])
        x, y = lp[2], lp[3]
        m, a = self._m, self.alpha
        sample = (x, y, x * x, x * y)
        if self._n == 0:
            m[:] = sample
        else:
            for i in range(4):
                m[i] += a * (sample[i] - m[i])
        self._n += 1
        if self._n * self.dt < self.window:
            return 0.0
        var = max(m[2] - m[0] * m[0], 0.0)
        return (m[3] - m[0] * m[1]) / (var + self.ridge)


class ModelWatch:
    """The pure model watch: ``step`` per control period (module docstring)."""

    def __init__(
        self, params: FishParams, rate: float, config: ModelWatchConfig | None = None
    ) -> None:
        """The watch for the model ``params`` at ``rate`` [Hz]."""
        if not (math.isfinite(rate) and rate > 0.0):
            raise FishConfigError(f"model watch rate={rate} Hz must be > 0")
        self.params = params
        self.config = config or ModelWatchConfig()
        self.dt = 1.0 / rate
        self.alpha = self.dt / (self.config.window + self.dt)
        self.max_force = params.max_thrust
        self.max_torque = params.c_t * params.max_thrust * math.sin(params.bias_max)
        self.drag = YawDragError(params, rate, self.config)

    def step(
        self,
        state: ModelWatchState,
        t: float,
        d_hat: np.ndarray,
        fin: tuple[float, float],
        tracking: bool = True,
        nu: np.ndarray | None = None,
    ) -> ModelWatchState:
        """One step: the estimate d_hat (3,) [N, N, N m] and fin command (f [Hz], bias [rad]).

        ``tracking``: the reference clock runs (issue 9's phase); the fin saturation is only
        counted then (acquisition from rest drives the fin to its limits on any fish).
        ``nu`` (3,): the measured velocity (u, v, r) of this sample, for the yaw drag error
        (None: that signal stays 0).
        """
        c, p, a = self.config, self.params, self.alpha
        at_limit = fin[0] >= 0.98 * p.f_max or abs(fin[1]) >= 0.98 * p.bias_max
        sat = float(tracking and at_limit)
        e_x = state.e_x + a * (abs(float(d_hat[0])) / self.max_force - state.e_x)
        e_psi = state.e_psi + a * (abs(float(d_hat[2])) / self.max_torque - state.e_psi)
        s = state.saturation + a * (sat - state.saturation)
        kappa = 0.0 if nu is None else self.drag.step(nu, float(d_hat[2]), fin[0])
        values = (e_x, e_psi, s, abs(kappa))
        peak = state.peak
        if t >= c.start:
            peak = (
                max(peak[0], e_x),
                max(peak[1], e_psi),
                max(peak[2], s),
                max(peak[3], abs(kappa)),
            )
        side, swings = state.bias_side, state.swings
        level = c.swing_level * p.bias_max
        new_side = 1 if fin[1] > level else (-1 if fin[1] < -level else side)
        if new_side != side:
            if side != 0:
                swings = (*swings, t)
            side = new_side
        swings = tuple(x for x in swings if x > t - c.swing_window)
        peak_swings = state.peak_swings
        if t >= c.start:
            peak_swings = max(peak_swings, len(swings))
        if state.fired_at is not None:
            return ModelWatchState(
                e_x,
                e_psi,
                s,
                state.above_since,
                state.fired_at,
                state.message,
                peak,
                side,
                swings,
                peak_swings,
                kappa,
            )
        bounds = (c.bound, c.bound, c.saturation_bound, c.drag_bound)
        since: list[float | None] = []
        fired_at, message = None, ""
        for i, (v, b, was) in enumerate(zip(values, bounds, state.above_since)):
            if t < c.start or not v > b:
                since.append(None)
                continue
            start = t if was is None else was
            since.append(start)
            if fired_at is None and t - start >= c.hold:
                fired_at = t
                what = "of the model's yaw drag" if i == 3 else "of the fin's authority"
                if i == 2:
                    what = "of the time while tracking"
                advice = (ADVICE, ADVICE, SATURATION_ADVICE, DRAG_ADVICE)[i]
                message = (
                    f"model watch at t = {t:.1f} s: {SIGNALS[i]} {100 * v:.0f} % {what} "
                    f"(bound {100 * b:.0f} %) for {c.hold:g} s: {advice}"
                )
        return ModelWatchState(
            e_x,
            e_psi,
            s,
            tuple(since),
            fired_at,
            message,
            peak,
            side,
            swings,
            peak_swings,
            kappa,
        )


def run_model_watch(
    params: FishParams,
    t: np.ndarray,
    d_hat: np.ndarray,
    fin: np.ndarray,
    config: ModelWatchConfig | None = None,
    tracking: np.ndarray | None = None,
    nu: np.ndarray | None = None,
) -> ModelWatchState:
    """The watch over recorded arrays t (n,), d_hat (n, 3), fin (n, >= 2); the final state.

    ``tracking`` (n,) bool: the reference clock runs at that sample (default: always).
    ``nu`` (n, 3): the measured velocity at those samples (None: no yaw drag error).
    """
    rate = 1.0 / float(np.median(np.diff(t))) if len(t) > 1 else 100.0
    watch = ModelWatch(params, rate, config)
    state = ModelWatchState()
    for k in range(len(t)):
        on = True if tracking is None else bool(tracking[k])
        state = watch.step(
            state,
            float(t[k]),
            d_hat[k],
            (float(fin[k, 0]), float(fin[k, 1])),
            on,
            None if nu is None else nu[k],
        )
    return state


__all__ = [
    "ADVICE",
    "DRAG_ADVICE",
    "SATURATION_ADVICE",
    "SIGNALS",
    "ModelWatch",
    "ModelWatchConfig",
    "ModelWatchState",
    "YawDragError",
    "run_model_watch",
    "yaw_drag",
]
