"""Identification of a fish's averaged agent model (issue 11): programme, data, fit, report.

The agent model (Eq 3 with the cycle-averaged fin of Eq 43, ``fish_plant.agent_model``) is
linear in its coefficients once the motion is known, so it is fitted by equation error:

  surge: m11 u'                = G A_c - X_u u - X_uu |u| u + m22 v r
  sway:  m22 v' + m11 u r      = G A_s - Y_v v - Y_vv |v| v
  yaw:   m33 r' - (m11-m22) u v = -(c_t G) A_s - N_r r - N_rr |r| r

with A_c = a(f) cos(delta_0), A_s = a(f) sin(delta_0), a(f) = 1/2 delta_A w^2 J1(delta_A) and
G = K_t m_t L^2 (``FishParams.fin_gain``); f and delta_0 are the fin servo's frequency and bias
(the command through the servo's slew limits). Every signal and every product is low-passed by
the same zero-phase filter (4th-order Butterworth at ``cutoff`` Hz, forward and backward), which
removes the tail-beat ripple and leaves each equation exact for the averaged motion, because the
filter is linear: filtering both sides of an equation keeps it an equation. The unknowns
theta = (G, X_u, X_uu, m22, Y_v, Y_vv, m33, c_t G, N_r, N_rr) then follow from one bounded
linear least-squares problem (every coefficient >= 0), each equation weighted by the inverse of
its residual's standard deviation (two passes).

Where the averaged fin does not hold (a bias slew, a frequency change: an *event*) the samples
are left out with a margin, but the beat's net impulse there is unknown (it depends on the
beat's phase, which is not measured) and leaks past the margin through the filter's tail. Each
event therefore gets free columns in each equation, the low-passed moments 0 .. 2 of a force
confined to it (``EVENT_MOMENTS``), fitted with theta and discarded. On most fish the leak is
small against the signals; on a fish whose turns are slow and whose yaw settles within a beat
(damping_x6: 0.04 m/s, 0.01 rad/s, m33/N_r = 0.06 s) it is larger than the one yardstick of the
yaw scale, the Munk moment's change with speed, and without the columns the fit slid along
(c_t G, N_r) -> 0.

One scale is not observable: multiplying every inertia, damping and G by the same factor leaves
every motion unchanged (all equations are homogeneous in them). The surge inertia is therefore
taken, not fitted: m11 = mass + X_udot with the weighed mass and the added mass of the base
parameters (Lamb's k1 = 0.098, 9 % of m11, so a 50 % error in it is a 4.5 % error of the scale).
The controller does not care: every one of its laws is homogeneous in the same way.

Confidences: the 1-sigma standard error of each coefficient from the covariance of the weighted
fit, inflated for the filter's correlation (a signal of bandwidth ``cutoff`` has about
2 ``cutoff`` independent samples per second, not ``rate``), and the relative residual of each
equation.

The excitation programme (``fish_controller.excitation``, a law of the controller registry
so that the node graph can fly it against any plant; documented in
docs/bringing_up_a_fish.md): straight runs at four frequencies (steps up from rest: surge
gain, damping and time constant), a release (the tail stops: the coast-down separates X_u,
X_uu from m11), steady turns at three biases each side at f_max and two at a lower frequency
(yaw authority c_t G, yaw and sway damping), bias reversals (yaw and sway transients: m33,
m22) and a release from a turn. 152 s of swimming in all.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import scipy.optimize
import scipy.signal
from scipy.special import j1

from fish_controller.excitation import (
    Segment,
    command_at,
    excitation_programme,
    programme_duration,
)
from fish_msgs_py import topics as T
from fish_msgs_py.errors import FishConfigError
from fish_plant.blocks import PlantBlock
from fish_plant.envelope import fish_envelope
from fish_plant.params import FishParams, load_fish_params
from fish_plant.plant import ExactPlant
from fish_system.bag import BagRecorder, read_bag
from fish_system.scenario import Scenario, scenario_from_dict

#: Hz, cut-off of the zero-phase low-pass applied to every signal of the fit: below the
#: lowest beat frequency of the programme (1.5 Hz, ripple attenuated (0.5/1.5)^8 ~ 1e-4 by
#: the 4th-order filter run twice) and above the fastest averaged dynamics (yaw, ~0.45 Hz).
CUTOFF_HZ = 0.6
#: s, samples dropped at each end of a record (the filter's edge transient).
EDGE_S = 1.0
#: rad/s, bias rate above which a sample is left out (see _averaging_fails).
SLEW_LIMIT = 0.05
#: Hz/s, frequency rate above which a sample is left out (see _averaging_fails).
FREQ_RATE_LIMIT = 0.05
#: Hz, beat frequencies in (0, MIN_BEAT_HZ) are left out: their ripple passes the low-pass.
MIN_BEAT_HZ = 1.2
#: s, margin around a left-out sample: the bulk of the zero-phase filter's response (its
#: envelope is down to ~20 % of its peak at 1 s, 3 % at 2.2 s, 1 % at 3 s); what leaks past it
#: is taken by the event columns (EVENT_MOMENTS).
MARGIN_S = 1.0
#: Moments (0 .. EVENT_MOMENTS - 1) of the unmodelled fin wrench of each event (a run of
#: samples where the averaged fin fails) fitted as free nuisance columns in each equation: the
#: filtered tail of any force confined to the event is, beyond the margin, the filter's response
#: to its net impulse, first and second moments (a Taylor series in event length / filter time).
#: 3, measured (docs/bringing_up_a_fish.md, section 5): with 0 the fit of damping_x6 fails
#: (c_t -97 %), with 2 stiff_x6's n_rdot is -11 %, with 3 every variant's worst identifiable
#: coefficient is within 2 %.
EVENT_MOMENTS = 3
#: An added-mass term (m22 v', m33 r') smaller than this many times its equation's residual
#: (RMS over the fitted samples) is reported as weakly determined: measured on the shipped
#: variants, damping_x6's m33 r' is 4.1 times (n_rdot -33 %), every other 18 to 440 times.
INERTIA_TERM_MIN = 10.0
#: Passes of the iteratively reweighted fit and the Huber constant (in robust sigmas): samples
#: the averaged model cannot explain (beat transients the masks miss) lose weight.
ROBUST_PASSES = 6
HUBER_K = 1.5
#: Names of the fitted unknowns, in the order of theta.
THETA = ("G", "x_u", "x_uu", "m22", "y_v", "y_vv", "m33", "c_t_G", "n_r", "n_rr")
#: FishParams fields the fit sets (the others come from the base parameters).
IDENTIFIED = ("k_t", "x_u", "x_uu", "y_v", "y_vv", "n_r", "n_rr", "c_t", "y_vdot", "n_rdot")
#: The servo's slew rates, fitted from the measured tail where a record has one (fit_servo).
SERVO_IDENTIFIED = ("f_slew", "bias_slew")


@dataclass(frozen=True)
class Record:
    """One identification run: twist samples and the fin command applied after each.

    Attributes:
        t: (n,) sample times [s] (control steps).
        nu: (n, 3) velocity u, v [m/s], r [rad/s] at t (body frame, through the water).
        fin: (n, 2) commanded frequency [Hz] and bias [rad] held over [t_k, t_k+1].
        source: where the record came from (for reports).
        tail: (m, 3) the servo's measured tail (/fish/fin/state, FISH_TAIL): time [s, on the
            axis of t], frequency [Hz], bias [rad]; None where the record has none (a bag of
            a plant that sends no tail). The servo's slew rates are fitted from it
            (:func:`fit_servo`).
    """

    t: np.ndarray
    nu: np.ndarray
    fin: np.ndarray
    source: str = ""
    tail: np.ndarray | None = None

    @property
    def rate(self) -> float:
        """Sample rate [Hz] (median step)."""
        return float(1.0 / np.median(np.diff(self.t)))

    @property
    def duration(self) -> float:
        """Length of the record [s]."""
        return float(self.t[-1] - self.t[0])


def run_core_excitation(
    params: FishParams, programme: Sequence[Segment] | None = None, rate: float = 100.0
) -> Record:
    """The programme flown open loop on the exact plant of ``params`` (calm water, from rest)."""
    prog = tuple(programme or excitation_programme(params))
    n = int(round(programme_duration(prog) * rate))
    dt = 1.0 / rate
    block = PlantBlock(params, np.zeros(3), np.zeros(3))
    t = np.arange(n) * dt
    nu = np.empty((n, 3))
    fin = np.empty((n, 2))
    every = T.tail_state_every(rate)  # the servo's tail as the plant node publishes it
    tail = []
    zero3, zero2 = np.zeros(3), np.zeros(2)
    for k in range(n):
        nu[k] = block.nu
        if k % every == 0:
            _, f_s, b_s = block.state.tail
            tail.append((float(t[k]), f_s, b_s))
        cmd = command_at(prog, float(t[k]))
        fin[k] = cmd
        block.step(cmd, zero3, zero2, dt)
    return Record(
        t, nu, fin, f"core exact plant ({n} steps at {rate:g} Hz)", np.array(tail, dtype=float)
    )


#: The reference the guidance publishes while the programme flies (it is not followed): a
#: gentle sine (curvature 0.05 1/m, 0.02 m/s) that any fish's feasibility check accepts.
EXCITATION_REFERENCE: dict[str, Any] = {"type": "sine", "amplitude": 20.0, "speed": 0.02}


#: s, the graph run lasts this much longer than the programme (the law holds the final
#: release, f = 0): a plant process that counts the run's steps from its own start (fish-plant
#: as a plant command) starts up to about 1 s before the graph arms (measured: 0.01-0.96 s),
#: and the end of its run must not cut the programme.
EXCITATION_MARGIN_S = 3.0


def excitation_scenario(
    base_file: Path | None = None,
    plant_file: Path | None = None,
    time_scale: float = 1.0,
    control_rate: float = 100.0,
    margin: float = 0.0,
) -> Scenario:
    """The scenario that flies the programme through the node graph (controller ``excitation``).

    The controller side's FishParams is ``base_file`` (the programme's fin limits come from
    it), the simulated plant's ``plant_file`` (ignored by a ``--plant-cmd`` process that is
    not a simulator). Calm water, from rest at the reference's start, the paper's start (the
    guidance does not acquire: the law follows no path), duration = the programme's plus
    ``margin`` [s] (the final release held; :data:`EXCITATION_MARGIN_S` in real time).
    """
    base = load_fish_params(base_file)
    prog = excitation_programme(base, time_scale)
    data: dict[str, Any] = {
        "name": "excitation",
        "description": "fish-identify's excitation programme, open loop (issue 11)",
        "duration": programme_duration(prog) + float(margin),
        "control_rate": float(control_rate),
        "seed": 0,
        "start": "paper",
        "trajectory": dict(EXCITATION_REFERENCE),
        "initial_state": {"offset": [0.0, 0.0, 0.0], "nu": [0.0, 0.0, 0.0]},
        "controller": {"type": "excitation", "gains": {"time_scale": float(time_scale)}},
        "disturbances": [],
    }
    if base_file is not None:
        data["params_file"] = str(Path(base_file).resolve())
    if plant_file is not None:
        data["plant_params_file"] = str(Path(plant_file).resolve())
    return scenario_from_dict(data)


def programme_flown(rec: Record, programme: Sequence[Segment]) -> tuple[Record, str]:
    """The part of ``rec`` that flew ``programme`` as commanded, and what is wrong if any.

    Returns the record cut at the programme's end and ``""`` when every recorded command up
    to the end is the programme's own and the record reaches the end; otherwise the record and
    a sentence naming the first departure (a failsafe's neutral command, a stop) or how far
    the record reaches.
    """
    end = programme_duration(programme)
    dt = 1.0 / rec.rate
    keep = rec.t <= end - 0.5 * dt
    tail = None if rec.tail is None else rec.tail[rec.tail[:, 0] <= end - 0.5 * dt]
    cut = Record(rec.t[keep], rec.nu[keep], rec.fin[keep], rec.source, tail)
    want = np.array([command_at(programme, float(t)) for t in cut.t]).reshape(-1, 2)
    off: np.ndarray = (
        np.flatnonzero(np.abs(cut.fin - want).max(axis=1) > 1e-9)
        if len(cut.t)
        else np.zeros(0, dtype=int)
    )
    if len(off):
        k = int(off[0])
        return cut, (
            f"the recorded fin command leaves the programme at t = {cut.t[k]:.2f} s "
            f"({cut.fin[k, 0]:.3g} Hz, {cut.fin[k, 1]:+.3g} rad instead of "
            f"{want[k, 0]:.3g} Hz, {want[k, 1]:+.3g} rad)"
        )
    if not len(cut.t) or cut.t[-1] < end - 1.5 * dt:
        reach = cut.t[-1] if len(cut.t) else 0.0
        return cut, f"the record ends at t = {reach:.2f} s, before the programme's {end:g} s"
    return cut, ""


def record_from_bag(path: str | Path) -> Record:
    """The twist and fin-command topics of a recorded bag, joined by stamp.

    Raises:
        FishConfigError: the bag lacks the twist or the fin command topic.
    """
    bag = read_bag(path)
    for spec in (T.TWIST, T.FIN):
        if not bag.has(spec.name):
            raise FishConfigError(f"bag {path} has no {spec.name}: cannot identify from it")
    tw, fc = bag[T.TWIST.name], bag[T.FIN.name]
    t = tw["t"]
    idx = np.clip(np.searchsorted(fc["t"], t, side="right") - 1, 0, len(fc["t"]) - 1)
    fin = np.column_stack([fc["x"][idx], fc["y"][idx]])
    fin[t < fc["t"][0]] = 0.0
    nu = np.column_stack([tw["vx"], tw["vy"], tw["wz"]])
    tail = None
    if bag.has(T.TAIL_STATE.name) and len(bag[T.TAIL_STATE.name]["t"]):
        ts = bag[T.TAIL_STATE.name]
        tail = np.column_stack([ts["t"] - t[0], ts["y"], ts["z"]])
    return Record(t - t[0], nu, fin, f"bag {path}", tail)


def write_record_bag(path: Path, rec: Record) -> Path:
    """``rec`` as a bag of /fish/state/twist and /fish/fin/command (``--bag`` reads it back).

    The fin amplitude column carries 0: the programme does not command it (delta_A is fixed).
    """
    with BagRecorder(path) as bag:
        for k in range(len(rec.t)):
            t = float(rec.t[k])
            bag.write_twist(
                T.TWIST, t, float(rec.nu[k, 0]), float(rec.nu[k, 1]), float(rec.nu[k, 2])
            )
            bag.write_vector3(T.FIN, t, float(rec.fin[k, 0]), float(rec.fin[k, 1]), 0.0)
    return path


def servo_response(fin: np.ndarray, params: FishParams, dt: float) -> np.ndarray:
    """The servo's (freq, bias) at each sample time t_k: the commands before it through its slews.

    The servo starts at rest (0 Hz, 0 rad); command k acts over [t_k, t_k+1].
    """
    out = np.empty_like(fin)
    f, b = 0.0, 0.0
    df, db = params.f_slew * dt, params.bias_slew * dt
    for k in range(len(fin)):
        out[k] = (f, b)
        f += min(df, max(-df, float(fin[k, 0]) - f))
        b += min(db, max(-db, float(fin[k, 1]) - b))
    return out


def fin_amplitude_factor(params: FishParams, freq_hz: np.ndarray) -> np.ndarray:
    """a(f) = 1/2 delta_A w^2 J1(delta_A) [rad/s^2]: mean thrust per unit G (Eq 43 averaged)."""
    w = 2.0 * math.pi * np.asarray(freq_hz, dtype=float)
    factor: np.ndarray = 0.5 * params.delta_a * w * w * float(j1(params.delta_a))
    return factor


def _averaging_fails(servo: np.ndarray, dt: float) -> np.ndarray:
    """Samples where the averaged fin (Eq 43 averaged at constant f, delta_0) is not valid.

    The bias slewing (its beat average then depends on the bias rate over w, about 10 % at the
    servo's 2 rad/s); the frequency changing (the beat torque -K_t m_t L^3/3 delta'' of Eq 43
    then leaves a net yaw impulse that depends on the phase at the change, a yaw-rate
    transient of the order of the beat ripple times the relative change, which decays with
    the yaw time constant); a beat frequency below the low-pass cut-off (its ripple passes).
    """
    bias_rate = np.abs(np.gradient(servo[:, 1], dt))
    freq_rate = np.abs(np.gradient(servo[:, 0], dt))
    f = servo[:, 0]
    out: np.ndarray = (
        (bias_rate > SLEW_LIMIT) | (freq_rate > FREQ_RATE_LIMIT) | ((f > 0.0) & (f < MIN_BEAT_HZ))
    )
    return out


def _dilate(mask: np.ndarray, n: int) -> np.ndarray:
    """``mask`` widened by ``n`` samples each side."""
    if n <= 0 or not mask.any():
        return mask
    c = np.convolve(mask.astype(float), np.ones(2 * n + 1), mode="same")
    out: np.ndarray = c > 0.5
    return out


def _events(fails: np.ndarray) -> list[tuple[int, int]]:
    """The runs [start, stop) of consecutive samples where ``fails`` is true."""
    d = np.diff(np.concatenate([[0], fails.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def _regression(
    rec: Record, base: FishParams, cutoff: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(Phi, y, equation index, event columns) rows of the three equations for one record.

    The event columns (rows as Phi's) carry, for each event where the averaged fin fails
    (:func:`_averaging_fails`: a bias slew, a frequency change), the low-passed moments of a
    force confined to it, once per equation: the unknown net impulse of the beat there (its
    phase is not measured) leaks past the margin through the filter's tail, and on a fish whose
    averaged signals are small (damping_x6: 0.04 m/s, 0.01 rad/s) that leak is larger than
    what separates c_t from N_r. They are fitted free and discarded.
    """
    dt = 1.0 / rec.rate
    sos = scipy.signal.butter(4, cutoff, fs=rec.rate, output="sos")

    def lp(x: np.ndarray) -> np.ndarray:
        y: np.ndarray = scipy.signal.sosfiltfilt(sos, x)
        return y

    u, v, r = rec.nu[:, 0], rec.nu[:, 1], rec.nu[:, 2]
    servo = servo_response(rec.fin, base, dt)
    a = fin_amplitude_factor(base, servo[:, 0])
    ac, as_ = lp(a * np.cos(servo[:, 1])), lp(a * np.sin(servo[:, 1]))
    uf, vf, rf = lp(u), lp(v), lp(r)
    du, dv, dr = np.gradient(uf, dt), np.gradient(vf, dt), np.gradient(rf, dt)
    uu, vv, rr = lp(u * np.abs(u)), lp(v * np.abs(v)), lp(r * np.abs(r))
    vr, ur, uv = lp(v * r), lp(u * r), lp(u * v)
    fails = _averaging_fails(servo, dt)
    keep = (rec.t >= rec.t[0] + EDGE_S) & (rec.t <= rec.t[-1] - EDGE_S)
    keep &= ~_dilate(fails, int(round(MARGIN_S / dt)))
    m11 = base.m11
    z = np.zeros_like(u)
    surge = np.column_stack([ac, -uf, -uu, vr, z, z, z, z, z, z])
    sway = np.column_stack([as_, z, z, -dv, -vf, -vv, z, z, z, z])
    yaw = np.column_stack([z, z, z, -uv, z, z, -dr, -as_, -rf, -rr])
    phi = np.vstack([surge[keep], sway[keep], yaw[keep]])
    y = np.concatenate([m11 * du[keep], m11 * ur[keep], -m11 * uv[keep]])
    n = int(keep.sum())
    eq = np.repeat(np.arange(3), n)
    cols = []
    for start, stop in _events(fails):
        centre = 0.5 * (rec.t[start] + rec.t[stop - 1])
        inside = np.zeros_like(u)
        inside[start:stop] = dt
        for k in range(EVENT_MOMENTS):
            col = lp(inside * (rec.t - centre) ** k)[keep]
            if np.max(np.abs(col)) > 0.0:  # an event whose whole response is masked adds none
                cols.append(col)
    ev = np.zeros((3 * n, 3 * len(cols)))
    for j, col in enumerate(cols):
        for e in range(3):
            ev[e * n : (e + 1) * n, 3 * j + e] = col
    return phi, y, eq, ev


@dataclass(frozen=True)
class Coefficient:
    """One identified value with its 1-sigma standard error (and the truth if known)."""

    name: str
    value: float
    sigma: float  # same unit as value
    truth: float | None = None

    @property
    def relative_sigma(self) -> float:
        """Sigma / |value| (inf for a zero value)."""
        return self.sigma / abs(self.value) if self.value != 0.0 else math.inf

    @property
    def error(self) -> float | None:
        """Relative error against the truth (None if the truth is unknown)."""
        if self.truth is None or self.truth == 0.0:
            return None
        return (self.value - self.truth) / abs(self.truth)


#: Fewest intervals between two measured tails, slewing throughout, that a servo slew rate is
#: fitted from (:func:`fit_servo`); the shipped programme gives 12-26 (frequency) and 54-116
#: (bias) on the fish measured (docs/bringing_up_a_fish.md).
SERVO_MIN_INTERVALS = 3
#: How far from its command the measured servo must still be at an interval's end for the
#: interval to count as slewing [Hz, rad]: two quanta of FISH_TAIL's resolution (1 mHz,
#: 1e-4 rad; docs/serial_protocol.md), so a servo that reached its command within the
#: measurement's rounding is not taken for one that stands still while slewing (measured
#: through the firmware emulator: 576 of 596 bias intervals had rate 0 without it).
SERVO_REACHED_TOL = {1: 2e-3, 2: 2e-4}


def slew_rates(rec: Record, column: int) -> np.ndarray:
    """The servo's measured rates [unit/s] in ``rec`` (:func:`slew_rates_of`; none without a tail).

    ``column`` 1: the frequency (commanded in ``fin[:, 0]``), 2: the bias (``fin[:, 1]``).
    """
    if rec.tail is None:
        return np.zeros(0)
    return slew_rates_of(rec.t, rec.fin, rec.tail, column)


def slew_rates_of(t_cmd: np.ndarray, fin: np.ndarray, tail: np.ndarray, column: int) -> np.ndarray:
    """The servo's measured rates [unit/s] over the intervals where it slewed throughout.

    ``t_cmd`` (n,) the commands' times, ``fin`` (n, 2) frequency and bias commanded, ``tail``
    (m, 3) the measured tail (time, frequency, bias) on the same time axis; ``column`` 1: the
    frequency, 2: the bias. An interval between two measured tails counts when the command
    is one value over all of it and the servo has not reached it at the interval's end (by
    more than SERVO_REACHED_TOL, the measurement's rounding), on the same side as at its
    start: a rate-limited servo then moved at its limit the whole time, so the measured change over
    the interval is its slew rate (a rate the command asked less of, or a command that
    changed within the interval, is left out).
    """
    if len(tail) < 2:
        return np.zeros(0)
    t, x = tail[:, 0], tail[:, column]
    cmd = fin[:, column - 1]
    lo = np.searchsorted(t_cmd, t[:-1] - 1e-9)
    hi = np.searchsorted(t_cmd, t[1:] - 1e-9)
    out = []
    for i in range(len(t) - 1):
        seg = cmd[lo[i] : hi[i]]
        if len(seg) == 0 or float(np.ptp(seg)) > 0.0 or t[i + 1] <= t[i]:
            continue
        before, after = float(seg[0] - x[i]), float(seg[0] - x[i + 1])
        if before * after <= 0.0 or abs(after) <= SERVO_REACHED_TOL[column]:
            continue
        out.append(abs(float(x[i + 1] - x[i])) / float(t[i + 1] - t[i]))
    return np.asarray(out, dtype=float)


def fit_servo(
    records: Sequence[Record], base: FishParams, truth: FishParams | None = None
) -> tuple[FishParams, tuple[Coefficient, ...], tuple[str, ...]]:
    """The servo's slew rates ``f_slew`` [Hz/s], ``bias_slew`` [rad/s] from the measured tail.

    Each is the median of :func:`slew_rates` over every record, with the standard error of
    the median (sqrt(pi / 2) sigma / sqrt(n), that of a normal sample) as its 1-sigma; with
    fewer than SERVO_MIN_INTERVALS slewing intervals (no tail in the records, a programme
    without steps) the base's value stays and a note says so. Returns (base with the fitted
    rates, their coefficients, notes).
    """
    fitted: dict[str, float] = {}
    coeffs = []
    notes = []
    for name, column in zip(SERVO_IDENTIFIED, (1, 2)):
        rates = np.concatenate([slew_rates(r, column) for r in records])
        if len(rates) < SERVO_MIN_INTERVALS:
            notes.append(
                f"{name} not identified ({len(rates)} slewing intervals in the measured tail, "
                f"fewer than {SERVO_MIN_INTERVALS}): the base's {getattr(base, name):g} is kept"
            )
            continue
        value = float(np.median(rates))
        if not value > 0.0:  # a servo measured standing still while slewing: not a rate
            notes.append(
                f"{name} not identified (the median of {len(rates)} slewing intervals is "
                f"{value:g}): the base's {getattr(base, name):g} is kept"
            )
            continue
        sigma = math.sqrt(0.5 * math.pi) * float(np.std(rates)) / math.sqrt(len(rates))
        fitted[name] = value
        coeffs.append(
            Coefficient(name, value, sigma, None if truth is None else float(getattr(truth, name)))
        )
    return (base.replace(**fitted) if fitted else base), tuple(coeffs), tuple(notes)


@dataclass(frozen=True)
class FitResult:
    """The identified parameters, each coefficient's confidence and the fit's residuals."""

    params: FishParams
    coefficients: tuple[Coefficient, ...]
    residual: dict[str, float]  # equation -> RMS residual / RMS of its left-hand side
    seconds: float  # s of swimming the fit used
    sources: tuple[str, ...]
    notes: tuple[str, ...] = field(default=())

    def coefficient(self, name: str) -> Coefficient:
        """The coefficient ``name`` (KeyError if not identified)."""
        for c in self.coefficients:
            if c.name == name:
                return c
        raise KeyError(name)


def fit_agent_model(
    records: Sequence[Record],
    base: FishParams,
    truth: FishParams | None = None,
    cutoff: float = CUTOFF_HZ,
) -> FitResult:
    """Fit the averaged agent model to ``records`` (module docstring).

    Args:
        records: identification runs (any programme rich enough; the shipped one is).
        base: parameters the fit does not touch (geometry, mass, I_zz, X_udot, fin limits)
            and whose fields it replaces (``IDENTIFIED``); its servo slews too, unless the
            records carry the measured tail (:func:`fit_servo`, fitted first, so that the
            agent model's fit sees the servo the fish has).
        truth: the plant's own parameters when they are known (simulated plants), to report
            the error of each coefficient.
        cutoff: low-pass cut-off [Hz].

    Raises:
        FishConfigError: no usable samples, or a fit that leaves the valid parameter range.
    """
    if not records:
        raise FishConfigError("identification needs at least one record")
    base, servo_coeffs, servo_notes = fit_servo(records, base, truth)
    parts = [_regression(r, base, cutoff) for r in records]
    phi = np.vstack([p[0] for p in parts])
    y = np.concatenate([p[1] for p in parts])
    eq = np.concatenate([p[2] for p in parts])
    # each record's event columns act on its own rows only (block-diagonal)
    n_ev = [p[3].shape[1] for p in parts]
    ev = np.zeros((len(y), sum(n_ev)))
    row = c0 = 0
    for p, k in zip(parts, n_ev):
        ev[row : row + len(p[1]), c0 : c0 + k] = p[3]
        row, c0 = row + len(p[1]), c0 + k
    n_par = len(THETA) + ev.shape[1]
    if len(y) < 10 * n_par:
        raise FishConfigError(f"identification has {len(y)} usable rows; needs a longer record")
    x = np.hstack([phi, ev])
    # every coefficient >= 0; the event columns' moments are free
    lower = np.concatenate([np.zeros(len(THETA)), np.full(ev.shape[1], -np.inf)])
    w = np.ones_like(y)
    for e in range(3):  # first pass: equal weight per equation, by the size of its terms
        scale = float(np.sqrt(np.mean(y[eq == e] ** 2)) + np.sqrt(np.mean(phi[eq == e] ** 2)))
        w[eq == e] = 1.0 / max(scale, 1e-12)
    beta = np.zeros(n_par)
    col = np.sqrt(np.mean(x**2, axis=0)) + 1e-300  # column scaling for conditioning
    huber = np.ones_like(y)
    for _ in range(ROBUST_PASSES):
        a = x * (w * huber)[:, None] / col
        sol = scipy.optimize.lsq_linear(a, y * w * huber, bounds=(lower, np.inf), method="bvls")
        beta = sol.x / col
        res = y - x @ beta
        for e in range(3):
            sd = float(1.4826 * np.median(np.abs(res[eq == e])))  # robust scale (MAD)
            w[eq == e] = 1.0 / max(sd, 1e-15)
        z = np.abs(res * w)
        huber = np.minimum(1.0, HUBER_K / np.maximum(z, 1e-12))  # Huber IRLS weights
    res = y - x @ beta
    theta = beta[: len(THETA)]
    rate = float(np.median([r.rate for r in records]))
    inflation = rate / (2.0 * cutoff)  # correlated samples (module docstring)
    a = x * (w * huber)[:, None]
    dof = max(1, len(y) - n_par)
    s2 = float(np.sum((res * w * huber) ** 2) / dof) * inflation
    cov = s2 * np.linalg.pinv(a.T @ a)[: len(THETA), : len(THETA)]
    sig = np.sqrt(np.maximum(np.diag(cov), 0.0))
    residual = {}
    for e, name in enumerate(("surge", "sway", "yaw")):
        lhs = np.sqrt(np.mean((phi[eq == e] @ theta) ** 2)) + 1e-300
        residual[name] = float(np.sqrt(np.mean(res[eq == e] ** 2)) / lhs)
    g, x_u, x_uu, m22, y_v, y_vv, m33, ctg, n_r, n_rr = (float(x) for x in theta)
    notes = list(servo_notes)
    if g <= 0.0:
        raise FishConfigError("identification: the fin gain came out 0: no thrust in the data")
    c_t = ctg / g
    var_ct = (c_t**2) * (cov[7, 7] / ctg**2 + cov[0, 0] / g**2 - 2 * cov[0, 7] / (g * ctg))
    gain_per_kt = base.m_t * base.tail_length**2
    y_vdot, n_rdot = m22 - base.mass, m33 - base.izz
    if y_vdot < 0.0 or n_rdot < 0.0:
        notes.append(
            f"fitted inertia below the rigid body's (m22 = {m22:.4g} kg vs mass {base.mass}, "
            f"m33 = {m33:.4g} kg m^2 vs I_zz {base.izz}): added mass set to 0"
        )
    for j, e, name, term in ((3, 1, "y_vdot", "m22 v'"), (6, 2, "n_rdot", "m33 r'")):
        share = float(np.sqrt(np.mean((phi[eq == e, j] * theta[j]) ** 2)))
        spread = float(np.sqrt(np.mean(res[eq == e] ** 2))) + 1e-300
        if share < INERTIA_TERM_MIN * spread:
            notes.append(
                f"{name} weakly determined: the term {term} is only {share / spread:.1f} times "
                f"its equation's residual in these records (the fish's transients are faster "
                f"than the averaged fin holds); its 1-sigma assumes white residuals and "
                f"understates the error"
            )
    values = {
        "k_t": g / gain_per_kt,
        "x_u": x_u,
        "x_uu": x_uu,
        "y_v": y_v,
        "y_vv": y_vv,
        "n_r": n_r,
        "n_rr": n_rr,
        "c_t": c_t,
        "y_vdot": max(0.0, y_vdot),
        "n_rdot": max(0.0, n_rdot),
    }
    sigmas = {
        "k_t": sig[0] / gain_per_kt,
        "x_u": sig[1],
        "x_uu": sig[2],
        "y_v": sig[4],
        "y_vv": sig[5],
        "n_r": sig[8],
        "n_rr": sig[9],
        "c_t": math.sqrt(max(var_ct, 0.0)),
        "y_vdot": sig[3],
        "n_rdot": sig[6],
    }
    seconds = float(sum(r.duration for r in records))
    params = base.replace(**values)
    env = fish_envelope(params)
    params = params.replace(cruise_speed=float(env.cruise_speed))
    coeffs = (
        tuple(
            Coefficient(
                k,
                float(values[k]),
                float(sigmas[k]),
                None if truth is None else float(_truth_value(truth, k)),
            )
            for k in IDENTIFIED
        )
        + servo_coeffs
    )
    return FitResult(
        params, coeffs, residual, seconds, tuple(r.source for r in records), tuple(notes)
    )


def _truth_value(p: FishParams, name: str) -> float:
    return p.thrust_efficiency if name == "k_t" else float(getattr(p, name))


# --- steady maps ------------------------------------------------------------------------------
#: The grid of the steady maps: fractions of f_max and of bias_max.
MAP_FREQS = (0.45, 0.67, 0.85, 1.0)
MAP_BIASES = (0.0, 0.3, 0.6, 1.0)


def agent_steady(params: FishParams, freq: float, bias: float) -> tuple[float, float]:
    """Steady speed through the water [m/s] and yaw rate [rad/s] of the agent model (Eq 3)."""
    a = float(fin_amplitude_factor(params, np.array(freq)))
    g = params.fin_gain
    fx, fy = g * a * math.cos(bias), g * a * math.sin(bias)
    p = params

    def f(x: np.ndarray) -> np.ndarray:
        u, v, r = x
        return np.array(
            [
                fx + p.m22 * v * r - (p.x_u + p.x_uu * abs(u)) * u,
                fy - p.m11 * u * r - (p.y_v + p.y_vv * abs(v)) * v - p.y_r * r,
                -p.c_t * fy + (p.m11 - p.m22) * u * v - p.n_v * v - (p.n_r + p.n_rr * abs(r)) * r,
            ]
        )

    u0 = math.sqrt(max(fx, 0.0) / p.x_uu) if p.x_uu > 0 else 0.1
    x, _info, ier, _msg = scipy.optimize.fsolve(f, np.array([u0, 0.0, 0.0]), full_output=True)
    return float(math.hypot(x[0], x[1])), float(x[2])


def exact_steady(params: FishParams, freq: float, bias: float) -> tuple[float, float]:
    """Steady beat-averaged speed [m/s] and yaw rate [rad/s] of the exact plant (40 s run)."""
    plant = ExactPlant(params)
    s = plant.initial_state([0.0, 0.0, 0.0], [0.05, 0.0, 0.0], freq0=freq, bias0=bias)
    dt = 0.01
    n = 4000
    n_avg = int(round(10.0 / max(freq, 0.5) / dt))  # ~10 beats
    sp, rt = [], []
    for k in range(n):
        s = plant.step(s, (freq, bias), np.zeros(3), np.zeros(2), dt)
        if k >= n - n_avg:
            sp.append(math.hypot(s.x[3], s.x[4]))
            rt.append(s.x[5])
    return float(np.mean(sp)), float(np.mean(rt))


@dataclass(frozen=True)
class SteadyMaps:
    """Speed and yaw-rate maps of the identified fish against the plant's (freq x bias).

    ``*_model``: the exact plant simulated with the identified parameters (the identified fish
    as the simulator would fly it); ``*_agent``: the averaged agent model of the identified
    parameters (what the controller's model predicts; its gap to the exact plant at small
    biases is the beat ripple's rectification through the quadratic damping, present with the
    true parameters too); ``*_plant``: the plant itself.
    """

    freqs: tuple[float, ...]
    biases: tuple[float, ...]
    speed_model: np.ndarray  # (nf, nb) m/s
    speed_plant: np.ndarray
    rate_model: np.ndarray  # (nf, nb) rad/s
    rate_plant: np.ndarray
    speed_agent: np.ndarray
    rate_agent: np.ndarray

    @property
    def agent_speed_error(self) -> float:
        """Largest relative speed error of the averaged agent model over the grid."""
        return float(np.max(np.abs(self.speed_agent - self.speed_plant) / self.speed_plant))

    @property
    def agent_rate_error(self) -> float:
        """Largest relative turning-rate error of the averaged agent model (turning points)."""
        turning = np.array(self.biases) != 0.0
        num = np.abs(self.rate_agent - self.rate_plant)[:, turning]
        return float(np.max(num / np.abs(self.rate_plant)[:, turning]))

    @property
    def speed_error(self) -> float:
        """Largest |speed_model - speed_plant| / speed_plant over the grid."""
        return float(np.max(np.abs(self.speed_model - self.speed_plant) / self.speed_plant))

    @property
    def rate_error(self) -> float:
        """Largest |rate_model - rate_plant| over the turning points, / |rate_plant| there.

        Zero-bias points (no turn) are left out: their yaw rate is zero on both.
        """
        turning = np.array(self.biases) != 0.0
        num = np.abs(self.rate_model - self.rate_plant)[:, turning]
        den = np.abs(self.rate_plant)[:, turning]
        return float(np.max(num / den))


def steady_maps(model: FishParams, plant: FishParams) -> SteadyMaps:
    """The steady maps of ``model`` (agent model) and of the exact plant of ``plant``."""
    freqs = tuple(round(plant.f_max * k, 3) for k in MAP_FREQS)
    biases = tuple(plant.bias_max * k for k in MAP_BIASES)
    shape = (len(freqs), len(biases))
    sm, sp, rm, rp, sa, ra = (np.empty(shape) for _ in range(6))
    for i, f in enumerate(freqs):
        for j, b in enumerate(biases):
            sm[i, j], rm[i, j] = exact_steady(model, f, b)
            sp[i, j], rp[i, j] = exact_steady(plant, f, b)
            sa[i, j], ra[i, j] = agent_steady(model, f, b)
    return SteadyMaps(freqs, biases, sm, sp, rm, rp, sa, ra)


def weighed_base(
    base: FishParams, mass: float | None = None, izz: float | None = None
) -> FishParams:
    """``base`` with the weighed mass (and yaw inertia) of the fish to identify.

    The surge added mass, the scale anchor of the fit (module docstring), follows the mass by
    the base's Lamb coefficient k1 = X_udot / mass.
    """
    ch: dict[str, float] = {}
    if mass is not None:
        ch["mass"] = float(mass)
        ch["x_udot"] = base.x_udot / base.mass * float(mass)
    if izz is not None:
        ch["izz"] = float(izz)
    return base.replace(**ch) if ch else base


def maps_from_model_only(model: FishParams) -> dict[str, Any]:
    """The identified model's own steady maps (for a fish without a known truth)."""
    freqs = tuple(round(model.f_max * k, 3) for k in MAP_FREQS)
    biases = tuple(model.bias_max * k for k in MAP_BIASES)
    speed = [[agent_steady(model, f, b)[0] for b in biases] for f in freqs]
    rate = [[agent_steady(model, f, b)[1] for b in biases] for f in freqs]
    return {"freqs": freqs, "biases": biases, "speed": speed, "yaw_rate": rate}


# --- output -----------------------------------------------------------------------------------
def write_params_file(path: Path, result: FitResult, maps: SteadyMaps | None = None) -> Path:
    """A FishParams YAML file with each identified value's confidence as a comment.

    A ``<path>.fit.json`` beside it holds the same confidences, the residuals and the maps.
    """
    p = result.params
    by_name = {c.name: c for c in result.coefficients}
    lines = [
        "# FishParams identified by fish-identify (fish_system.identify); load with",
        "# fish-run --params THIS. Identified values carry '# fit: value +- 1 sigma (rel.)';",
        "# every other value comes from the base parameters.",
        "# fit residual / signal RMS: "
        + ", ".join(f"{k} {v:.3f}" for k, v in result.residual.items()),
        f"# data: {result.seconds:.1f} s of swimming from {'; '.join(result.sources)}",
    ]
    lines += [f"# note: {n}" for n in result.notes]
    for f in dataclasses.fields(p):
        if f.name.startswith("_"):
            continue
        value = float(getattr(p, f.name))
        line = f"{f.name}: {value!r}"
        c = by_name.get(f.name)
        if c is not None:
            line += f"  # fit: +- {c.sigma:.3g} ({100 * c.relative_sigma:.1f} %)"
            if c.truth is not None and c.error is not None:
                line += f", truth {c.truth:.6g} (error {100 * c.error:+.1f} %)"
        lines.append(line)
    path.write_text("\n".join(lines) + "\n")
    side = {
        "coefficients": {
            c.name: {
                "value": c.value,
                "sigma": c.sigma,
                "relative_sigma": c.relative_sigma,
                "truth": c.truth,
                "error": c.error,
            }
            for c in result.coefficients
        },
        "residual": result.residual,
        "seconds": result.seconds,
        "sources": list(result.sources),
        "notes": list(result.notes),
    }
    if maps is not None:
        side["maps"] = {
            "freqs": list(maps.freqs),
            "biases": list(maps.biases),
            "speed_model": maps.speed_model.tolist(),
            "speed_plant": maps.speed_plant.tolist(),
            "rate_model": maps.rate_model.tolist(),
            "rate_plant": maps.rate_plant.tolist(),
            "speed_error": maps.speed_error,
            "rate_error": maps.rate_error,
            "speed_agent": maps.speed_agent.tolist(),
            "rate_agent": maps.rate_agent.tolist(),
            "agent_speed_error": maps.agent_speed_error,
            "agent_rate_error": maps.agent_rate_error,
        }
    Path(str(path) + ".fit.json").write_text(json.dumps(side, indent=2))
    return path


def format_fit(result: FitResult, maps: SteadyMaps | None = None) -> str:
    """The fit as a table: value, 1-sigma, and the error against the truth where known."""
    rows = [f"{'coefficient':<10} {'value':>12} {'1-sigma':>9} {'truth':>12} {'error':>8}"]
    for c in result.coefficients:
        truth = "" if c.truth is None else f"{c.truth:12.5g}"
        err = "" if c.error is None else f"{100 * c.error:+7.1f}%"
        rows.append(
            f"{c.name:<10} {c.value:12.5g} {100 * c.relative_sigma:8.1f}% {truth:>12} {err:>8}"
        )
    rows.append(
        "residual / signal: "
        + ", ".join(f"{k} {100 * v:.1f} %" for k, v in result.residual.items())
        + f"; {result.seconds:.1f} s of swimming"
    )
    rows += [f"note: {n}" for n in result.notes]
    if maps is not None:
        rows.append(
            f"steady maps vs plant ({len(maps.freqs)} x {len(maps.biases)} grid): speed "
            f"max error {100 * maps.speed_error:.1f} %, turning rate max error "
            f"{100 * maps.rate_error:.1f} % (the averaged agent model of the same parameters: "
            f"{100 * maps.agent_speed_error:.1f} % / {100 * maps.agent_rate_error:.1f} %)"
        )
    return "\n".join(rows)


def plot_fit(path: Path, records: Sequence[Record], result: FitResult) -> Path:
    """Measured (low-passed) u, v, r against the identified agent model flown open loop."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec = records[0]
    sim = simulate_agent(result.params, rec)
    exact = simulate_exact(result.params, rec)
    sos = scipy.signal.butter(4, CUTOFF_HZ, fs=rec.rate, output="sos")
    fig, axes = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    for i, (ax, label) in enumerate(zip(axes, ("u [m/s]", "v [m/s]", "r [rad/s]"))):
        ax.plot(rec.t, scipy.signal.sosfiltfilt(sos, rec.nu[:, i]), label="measured (low-passed)")
        ax.plot(
            rec.t,
            scipy.signal.sosfiltfilt(sos, exact[:, i]),
            ":",
            label="identified fish, exact plant (low-passed)",
        )
        ax.plot(rec.t, sim[:, i], "--", label="identified averaged agent model")
        ax.set_ylabel(label)
        ax.grid(True)
    axes[0].legend(loc="upper right")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("fish-identify: the identified model flown with the recorded fin commands")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def simulate_exact(params: FishParams, rec: Record) -> np.ndarray:
    """The exact plant of ``params`` driven by the record's fin commands from its first state."""
    dt = 1.0 / rec.rate
    block = PlantBlock(params, np.zeros(3), np.asarray(rec.nu[0], dtype=float))
    out = np.empty_like(rec.nu)
    zero3, zero2 = np.zeros(3), np.zeros(2)
    for k in range(len(rec.t)):
        out[k] = block.nu
        block.step((float(rec.fin[k, 0]), float(rec.fin[k, 1])), zero3, zero2, dt)
    return out


def simulate_agent(params: FishParams, rec: Record) -> np.ndarray:
    """The agent model (Eq 3, averaged fin) driven by the record's fin commands (RK2)."""
    dt = 1.0 / rec.rate
    servo = servo_response(rec.fin, params, dt)
    p = params
    out = np.empty_like(rec.nu)
    x = np.array(rec.nu[0], dtype=float)
    minv = np.array([1.0 / p.m11, 1.0 / p.m22, 1.0 / p.m33])

    def rhs(x: np.ndarray, fx: float, fy: float) -> np.ndarray:
        u, v, r = x
        acc: np.ndarray = minv * np.array(
            [
                fx + p.m22 * v * r - (p.x_u + p.x_uu * abs(u)) * u,
                fy - p.m11 * u * r - (p.y_v + p.y_vv * abs(v)) * v,
                -p.c_t * fy + (p.m11 - p.m22) * u * v - (p.n_r + p.n_rr * abs(r)) * r,
            ]
        )
        return acc

    for k in range(len(rec.t)):
        out[k] = x
        a = float(fin_amplitude_factor(p, np.array(servo[k, 0])))
        fx, fy = p.fin_gain * a * math.cos(servo[k, 1]), p.fin_gain * a * math.sin(servo[k, 1])
        k1 = rhs(x, fx, fy)
        x = x + dt * rhs(x + 0.5 * dt * k1, fx, fy)
    return out


__all__ = [
    "CUTOFF_HZ",
    "EXCITATION_MARGIN_S",
    "EXCITATION_REFERENCE",
    "IDENTIFIED",
    "Coefficient",
    "FitResult",
    "Record",
    "SteadyMaps",
    "agent_steady",
    "exact_steady",
    "excitation_scenario",
    "fit_agent_model",
    "format_fit",
    "maps_from_model_only",
    "plot_fit",
    "programme_flown",
    "record_from_bag",
    "run_core_excitation",
    "servo_response",
    "simulate_agent",
    "simulate_exact",
    "steady_maps",
    "weighed_base",
    "write_params_file",
    "write_record_bag",
]
