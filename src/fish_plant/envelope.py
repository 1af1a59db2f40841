"""The fish's speed and turning envelope, measured on the exact plant.

Eq 15 needs xi_0, the minimum radius of gyration (turning radius) of the fish. It is not a
parameter but a property of plant and fin, so it is measured: the exact plant is run at f_max
with the bias held at +bias_max from the cruise state until the turn is steady, and the radius
is U / |r| of the beat-averaged motion. The same run at zero bias gives the cruise speed.

The **manoeuvring envelope** (issue 9, :func:`manoeuvring_envelope`) is the whole steady map:
the exact plant run to steady state at every point of a frequency x bias grid gives the steady
surge u, sway v (the sideslip) and yaw rate r there; from the straight runs (bias 0) at each
frequency, one more short run at f_max and one at f = 0 give the acceleration and the
deceleration the fin can produce at that speed. The boundary of the reachable (u, r) set is
the full-bias curve over frequency plus the f_max curve over bias; :meth:`ManoeuvringEnvelope.
max_yaw_rate` interpolates it. About 15 s of computing, so the result is cached on disk per
parameter set and plant code (a fingerprint of every FishParams field and of fish_plant's
source) in ``$XDG_CACHE_HOME/robofish`` (or
``~/.cache/robofish``; ``FISH_CACHE_DIR`` overrides it), and in the process.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fish_plant.cache import cache_dir, read_json, source_fingerprint, write_text
from fish_plant.params import FishParams
from fish_plant.plant import ExactPlant

#: Margin on the cruise speed a reference may ask: the rest is authority for corrections
#: (position feedback, current and wave rejection). Engineering choice, docs/design.md.
SPEED_MARGIN = 0.9


@dataclass(frozen=True)
class Envelope:
    """What the exact plant can do at full fin authority (speeds, turn rate, turn radius)."""

    cruise_speed: float  # m/s, beat-averaged surge speed at f_max, zero bias
    turn_speed: float  # m/s, speed through the water in the tightest turn
    max_yaw_rate: float  # rad/s, beat-averaged |r| in the tightest turn
    min_turn_radius: float  # m, xi_0 of Eq 15
    max_curvature: float  # 1/m, 1 / xi_0
    max_reference_speed: float  # m/s, SPEED_MARGIN * cruise_speed


def _steady(plant: ExactPlant, bias: float, seconds: float = 40.0) -> tuple[float, float]:
    p = plant.params
    s = plant.initial_state([0.0, 0.0, 0.0], [0.1, 0.0, 0.0], freq0=p.f_max, bias0=bias)
    dt = 0.01
    n = int(seconds / dt)
    n_avg = int(round(10.0 * p.f_max)) * int(round(1.0 / (p.f_max * dt)))  # ~10 beats
    speeds = []
    rates = []
    for k in range(n):
        s = plant.step(s, (p.f_max, bias), np.zeros(3), np.zeros(2), dt)
        if k >= n - n_avg:
            speeds.append(math.hypot(s.x[3], s.x[4]))
            rates.append(s.x[5])
    return float(np.mean(speeds)), float(np.mean(rates))


@functools.lru_cache(maxsize=8)
def fish_envelope(params: FishParams) -> Envelope:
    """Cruise speed and tightest turn of the exact plant: from the disk cache, else computed.

    The computation (80 s of exact-plant swimming, ~0.5 s of CPU) ran in fish-run's precheck
    and again in the guidance node: a tenth of a processes run's start-up (issue 13). The
    cache file is keyed by the parameters and the plant's code (:func:`cache_key`); its floats
    are stored by ``repr``, so a cached envelope equals the computed one exactly.
    """
    path = cache_dir() / f"fish-envelope-{cache_key(params)}.json"
    cached = read_json(path)
    try:
        return Envelope(**{k: float(v) for k, v in cached.items()})
    except (AttributeError, TypeError, ValueError):
        pass  # absent, stale or damaged: computed again
    env = compute_fish_envelope(params)
    write_text(path, json.dumps(dataclasses.asdict(env)))
    return env


def compute_fish_envelope(params: FishParams) -> Envelope:
    """:func:`fish_envelope` without the cache."""
    plant = ExactPlant(params)
    cruise, _ = _steady(plant, 0.0)
    turn_speed, rate = _steady(plant, params.bias_max)
    radius = turn_speed / max(abs(rate), 1e-9)
    return Envelope(
        cruise_speed=cruise,
        turn_speed=turn_speed,
        max_yaw_rate=abs(rate),
        min_turn_radius=radius,
        max_curvature=1.0 / radius,
        max_reference_speed=SPEED_MARGIN * cruise,
    )


# --- the manoeuvring envelope (issue 9) ----------------------------------------------------------
#: Frequencies of the grid [Hz]: from the lowest the fish still steers at to f_max (3.3 Hz,
#: Fig. 11); the bias grid is these fractions of bias_max (pi/4, Fig. 11).
ENVELOPE_FREQS = (1.2, 1.6, 2.0, 2.4, 2.8, 3.3)
ENVELOPE_BIAS_FRACTIONS = (0.0, 0.25, 0.5, 0.75, 1.0)
#: Seconds to steady state (9 surge time constants of 4.5 s) and of the acceleration runs.
_STEADY_S = 40.0
_ACCEL_S = 2.0
#: Version of the cache format (bump when the computation changes).
_CACHE_VERSION = 1


@dataclass(frozen=True)
class ManoeuvringEnvelope:
    """The exact plant's steady (u, v, r) over frequency x bias, and its surge accelerations.

    See the module docstring. Arrays are indexed [frequency, bias].

    Attributes:
        freqs: (nf,) tail-beat frequencies [Hz].
        biases: (nb,) biases [rad], >= 0 (the map is symmetric: -bias mirrors v and r).
        u: (nf, nb) steady beat-averaged surge [m/s].
        v: (nf, nb) steady sway [m/s] (the sideslip is atan2(v, u)).
        r: (nf, nb) steady yaw rate [rad/s] (magnitude; its sign follows the bias).
        accel: (nf,) surge acceleration at u[:, 0] when the command jumps to f_max [m/s^2].
        decel: (nf,) surge deceleration at u[:, 0] when the tail stops (f = 0), > 0 [m/s^2].
        fingerprint: the FishParams it was computed for.
    """

    freqs: np.ndarray
    biases: np.ndarray
    u: np.ndarray
    v: np.ndarray
    r: np.ndarray
    accel: np.ndarray
    decel: np.ndarray
    fingerprint: str

    def boundary(self) -> tuple[np.ndarray, np.ndarray]:
        """The outer (u, |r|) boundary, sorted by u: full bias over f, then f_max over bias."""
        pts = [(float(self.u[i, -1]), abs(float(self.r[i, -1]))) for i in range(len(self.freqs))]
        pts += [(float(self.u[-1, j]), abs(float(self.r[-1, j]))) for j in range(len(self.biases))]
        pts.sort()
        uu = np.array([p[0] for p in pts])
        rr = np.array([p[1] for p in pts])
        return uu, rr

    @property
    def max_speed(self) -> float:
        """The largest steady speed [m/s] (f_max, zero bias)."""
        return float(np.max(self.u))

    @property
    def min_speed(self) -> float:
        """The smallest steady speed of the grid [m/s] (lowest frequency, full bias)."""
        return float(np.min(self.u))

    def max_yaw_rate(self, u: np.ndarray) -> np.ndarray:
        """The largest steady |r| at surge speed u [rad/s] (boundary interpolated; 0 outside)."""
        uu, rr = self.boundary()
        u = np.asarray(u, dtype=float)
        out = np.interp(u, uu, rr, left=np.nan, right=0.0)
        # below the grid's lowest speed: the tightest radius of the grid scaled down with u
        low = u < uu[0]
        out[low] = rr[0] * u[low] / uu[0]
        return np.asarray(out, dtype=float)

    def max_accel(self, u: np.ndarray) -> np.ndarray:
        """The surge acceleration available at speed u [m/s^2] (interpolated, clamped)."""
        return np.asarray(np.interp(np.asarray(u, dtype=float), self.u[:, 0], self.accel))

    def max_decel(self, u: np.ndarray) -> np.ndarray:
        """The surge deceleration (> 0) available at speed u [m/s^2] (interpolated)."""
        return np.asarray(np.interp(np.asarray(u, dtype=float), self.u[:, 0], self.decel))

    def to_json(self) -> str:
        """The envelope as JSON (the cache file)."""
        return json.dumps(
            {
                "version": _CACHE_VERSION,
                "fingerprint": self.fingerprint,
                **{
                    k: getattr(self, k).tolist()
                    for k in ("freqs", "biases", "u", "v", "r", "accel", "decel")
                },
            }
        )

    @staticmethod
    def from_json(text: str) -> ManoeuvringEnvelope:
        """The envelope of :meth:`to_json`."""
        d = json.loads(text)
        if d.get("version") != _CACHE_VERSION:
            raise ValueError(f"envelope cache version {d.get('version')} != {_CACHE_VERSION}")
        arrays = {
            k: np.asarray(d[k], dtype=float)
            for k in ("freqs", "biases", "u", "v", "r", "accel", "decel")
        }
        return ManoeuvringEnvelope(fingerprint=str(d["fingerprint"]), **arrays)


def params_fingerprint(params: FishParams) -> str:
    """A short hash of every FishParams field (the envelope cache key)."""
    text = json.dumps(dataclasses.asdict(params), sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@functools.cache
def code_fingerprint() -> str:
    """A short hash of this package's source (fish_plant/*.py): the plant the caches ran."""
    return source_fingerprint(Path(__file__).parent.glob("*.py"))


def cache_key(params: FishParams) -> str:
    """Key of a cached envelope: the parameters' and the plant code's fingerprints."""
    return f"{params_fingerprint(params)}-{code_fingerprint()}"


def _steady_point(plant: ExactPlant, freq: float, bias: float) -> tuple[float, float, float]:
    """Steady beat-averaged (u, v, r) at (freq, bias) from a start near cruise (~10 beats)."""
    p = plant.params
    u0 = max(0.02, p.cruise_speed * freq / p.f_max)
    s = plant.initial_state([0.0, 0.0, 0.0], [u0, 0.0, 0.0], freq0=freq, bias0=bias)
    dt = 0.01
    n = int(_STEADY_S / dt)
    n_avg = int(round(10.0 / (freq * dt)))  # ten beats
    acc = np.zeros(3)
    for k in range(n):
        s = plant.step(s, (freq, bias), np.zeros(3), np.zeros(2), dt)
        if k >= n - n_avg:
            acc += s.x[3:6]
    m = acc / n_avg
    return float(m[0]), float(m[1]), float(m[2])


def _surge_rate(plant: ExactPlant, u0: float, f0: float, f1: float) -> float:
    """Mean du/dt over _ACCEL_S after the command jumps from f0 to f1 at steady speed u0."""
    s = plant.initial_state([0.0, 0.0, 0.0], [u0, 0.0, 0.0], freq0=f0, bias0=0.0)
    dt = 0.01
    n = int(_ACCEL_S / dt)
    for _ in range(n):
        s = plant.step(s, (f1, 0.0), np.zeros(3), np.zeros(2), dt)
    return (float(s.x[3]) - u0) / _ACCEL_S


def compute_manoeuvring_envelope(params: FishParams) -> ManoeuvringEnvelope:
    """The envelope of the module docstring, computed now (about 15 s)."""
    plant = ExactPlant(params)
    freqs = np.array(ENVELOPE_FREQS)
    freqs[-1] = params.f_max
    biases = np.array([params.bias_max * b for b in ENVELOPE_BIAS_FRACTIONS])
    u = np.zeros((len(freqs), len(biases)))
    v = np.zeros_like(u)
    r = np.zeros_like(u)
    for i, f in enumerate(freqs):
        for j, b in enumerate(biases):
            u[i, j], v[i, j], r[i, j] = _steady_point(plant, float(f), float(b))
    accel = np.array([_surge_rate(plant, u[i, 0], f, params.f_max) for i, f in enumerate(freqs)])
    decel = np.array([-_surge_rate(plant, u[i, 0], f, 0.0) for i, f in enumerate(freqs)])
    return ManoeuvringEnvelope(
        freqs=freqs,
        biases=biases,
        u=u,
        v=v,
        r=np.abs(r),
        accel=np.maximum(accel, 0.0),
        decel=np.maximum(decel, 0.0),
        fingerprint=params_fingerprint(params),
    )


@functools.lru_cache(maxsize=4)
def manoeuvring_envelope(params: FishParams) -> ManoeuvringEnvelope:
    """The envelope of ``params``: from the disk cache if it is there, else computed and cached."""
    fp = params_fingerprint(params)
    path = cache_dir() / f"envelope-{cache_key(params)}.json"
    if path.is_file():
        try:
            env = ManoeuvringEnvelope.from_json(path.read_text())
            if env.fingerprint == fp:
                return env
        except (ValueError, KeyError, OSError):
            pass  # a stale or damaged cache is recomputed
    env = compute_manoeuvring_envelope(params)
    write_text(path, env.to_json())
    return env
