"""Run metrics: the one place that turns bag data into errors, windows and figures.

``fish-run`` (core runner and graph runner: ``metrics.json``), ``fish-analyze`` (the figures'
numbers, :mod:`fish_system.analysis`) and ``fish-compare`` (the table and the ablations,
:mod:`fish_system.comparison`) all take their numbers from here; those modules only draw,
tabulate and report.

Scoring rule (house standard):

1. **Metrics come from the recorded bag.** Every figure is computed from the topics of
   :mod:`fish_msgs_py.topics` as a bag holds them, whichever engine wrote it (core run, node
   graph, the real fish). The only numbers a bag cannot carry are the loop's measurements of
   itself (:func:`timing_metrics`, :func:`fin_residual_rms`); they are reported next to the
   bag's, never mixed into them.
2. **Tracking is scored from a fixed time after the reference clock starts**: the steady
   window ``t >= STEADY_FROM`` (and the late window ``t >= LATE_FROM``), the same for every
   controller and run; no window moves with how the run went.
3. **A start-up transient is reported as its own figure**, the settling time
   (:func:`settling_time`: from when ``|e|`` stays below ``SETTLED_ERROR`` to the end), never
   hidden in or out of a score.

A topic that is absent (the truth topics on the real fish) makes the metrics that need it
``None`` (or leaves them out) and adds a line to ``missing``, never an exception.

Layout: sample helpers (:func:`join`, :func:`rms`, :func:`window_rms`, :func:`stays_below`,
...), error series (:class:`TrackingError`, :func:`tracking_error`,
:func:`estimate_and_truth`, :func:`observer_error`, :func:`current_error`,
:func:`fin_saturation`), the figures of each quantity (``*_scores`` for ``metrics.json``,
``*_figures`` for fish-analyze's figures), :func:`compute_metrics`, :func:`timing_metrics` and
:func:`format_summary`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from fish_msgs_py import topics as T
from fish_plant.params import FishParams
from fish_system.bag import BagData

__all__ = [
    "CURRENT_TOL",
    "LATE_FROM",
    "LIMIT_TOL",
    "OBSERVER_FROM",
    "OBSERVER_TOL",
    "SETTLED_ERROR",
    "SCORED_WINDOW",
    "STEADY_FROM",
    "TRACKING_FROM",
    "TrackingError",
    "after_switch_from",
    "aligned",
    "bias_beat_line",
    "bias_reversals_per_s",
    "compute_metrics",
    "control_effort",
    "current_error",
    "current_figures",
    "estimate_and_truth",
    "fin_figures",
    "fin_residual_rms",
    "fin_saturation",
    "fin_scores",
    "finite",
    "format_summary",
    "guidance_end",
    "freq_total_variation_per_s",
    "forward_velocity_error",
    "join",
    "longest_run_s",
    "max_relative_error",
    "observer_error",
    "observer_figures",
    "peak",
    "reduction_pct",
    "reference_clock",
    "rms",
    "settling_time",
    "stats",
    "stays_below",
    "switch_window_rms",
    "timing_metrics",
    "tracking_error",
    "tracking_error_figures",
    "tracking_scores",
    "trajectory_figures",
    "velocity_error_figures",
    "velocity_figures",
    "window_rms",
    "wrap_angle",
]

Array = npt.NDArray[np.float64]
Mask = npt.NDArray[np.bool_]
Index = npt.NDArray[np.intp]
#: One topic's columns (``t`` and the fields of :data:`fish_system.bag.COLUMNS`).
Columns = Mapping[str, Array]

#: Start of the steady window of the tracking and current scores [s] (issue #2: t >= 5 s).
STEADY_FROM = 5.0
#: Start of the observer-error window [s] (issue #2: t >= 3 s).
OBSERVER_FROM = 3.0
#: Start of issue 10's observer-error window [s] (after the observer's transient).
OBSERVER_LATE_FROM = 10.0
#: Start of the late window [s]: after the catch-up from the paper's v0 = 0.05 m/s behind a
#: 0.08 m/s reference (docs/design.md), so its RMS shows the tracking, not the catch-up.
LATE_FROM = 20.0
#: Length of the fixed scoring window [s] (issue 10): every run of a comparison is scored over
#: reference-clock time [STEADY_FROM, STEADY_FROM + SCORED_WINDOW], the same span whatever the
#: acquisition took. 25 s: a 60 s run leaves 60 - 5 - 25 = 30 s for the acquisition (the
#: paper's law needs 22-25 s on the sine, about five surge time constants of 4.5 s).
SCORED_WINDOW = 25.0
#: A tracking error below this counts as settled [m] (the paper's 2.2 % of 0.45 m).
SETTLED_ERROR = 0.0099
#: Start of Fig. 8's window [s]: the paper's tracking claim holds "after 2 s" (Fig. 8).
TRACKING_FROM = 2.0
#: The observer "reaches steady state" when its error stays below 5 % of the amplitude (Fig. 6).
OBSERVER_TOL = 0.05
#: The current estimate has converged when its error stays below 10 % of |v_f| (Fig. 7).
CURRENT_TOL = 0.10
#: Float slack of the fin limit tests [Hz, rad]: a command clipped to its limit counts as at it.
LIMIT_TOL = 1e-9
#: A bias change smaller than this in one step is no move for the reversal count [rad]
#: (below the rounding of a clipped command, well below any real bias step).
REVERSAL_STEP = 1e-6
#: The components of the lumped disturbance d = (X, Y, N) that the NDO estimates (Fig. 6).
OBSERVER_AXES = ("fx", "fy", "tz")
#: The observer figures that ``metrics.json`` keeps (Fig. 6 adds peak, mean and tolerance time).
OBSERVER_SCORES = ("rms_error", "amplitude", "rms_error_over_amplitude")


# --- samples ----------------------------------------------------------------------------------
def finite(x: Any) -> float | None:
    """A plain float, or None for None and non-finite values."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def rms(x: Array) -> float | None:
    """Root mean square of ``x`` (None if empty)."""
    return float(np.sqrt(np.mean(x**2))) if len(x) else None


def peak(x: Array) -> float | None:
    """Largest value of ``x`` (None if empty)."""
    return float(np.max(x)) if len(x) else None


def stats(x: Array) -> dict[str, float | None]:
    """min, max, mean and rms of ``x`` (all None if empty; non-finite ones None)."""
    if len(x) == 0:
        return {"min": None, "max": None, "mean": None, "rms": None}
    return {
        "min": finite(np.min(x)),
        "max": finite(np.max(x)),
        "mean": finite(np.mean(x)),
        "rms": finite(np.sqrt(np.mean(x**2))),
    }


def window_rms(t: Array, e: Array, t0: float, t1: float = math.inf) -> float | None:
    """RMS of ``e`` over ``t0 <= t <= t1`` (None if no sample lies there)."""
    return rms(e[(t >= t0) & (t <= t1)])


def stays_below(t: Array, err: Array, tol: float) -> float | None:
    """First time from which ``err <= tol`` to the end (None if it never stays below)."""
    if len(err) == 0:
        return None
    above = np.nonzero(err > tol)[0]
    if len(above) == 0:
        return float(t[0])
    if above[-1] == len(err) - 1:
        return None
    return float(t[above[-1] + 1])


def settling_time(t: Array, err: Array) -> float | None:
    """The start-up transient as its own figure: from when ``|e| <= SETTLED_ERROR`` holds.

    Args:
        t: instants [s].
        err: tracking error ``|p - p_d|`` at ``t`` [m].

    Returns:
        The first instant from which the error stays below :data:`SETTLED_ERROR` to the end
        [s], or None if it never settles (or there are no samples).
    """
    return stays_below(t, err, SETTLED_ERROR)


def longest_run_s(flag: Mask, t: Array) -> float:
    """Duration of the longest run of consecutive True samples [s] (samples x median step)."""
    if len(flag) == 0 or not np.any(flag):
        return 0.0
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    padded = np.concatenate(([0], flag.astype(np.int8), [0]))
    edges = np.diff(padded)
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
    return float(np.max(ends - starts)) * dt


def wrap_angle(a: Array) -> Array:
    """Angles wrapped into [-pi, pi) [rad]."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def aligned(a: Columns, b: Columns) -> tuple[Array, Index, Index]:
    """Stamps that ``a`` and ``b`` share (to the microsecond) and the indices of each.

    Every message of a control step carries that step's stamp (core run, lockstep graph), so an
    equal stamp is the same instant.

    Returns:
        ``(t, ia, ib)``: common stamps [s] and their indices into ``a`` and ``b``.
    """
    ta = np.round(a["t"] * 1e6).astype(np.int64)
    tb = np.round(b["t"] * 1e6).astype(np.int64)
    common, ia, ib = np.intersect1d(ta, tb, return_indices=True)
    return common / 1e6, ia, ib


def join(
    a: Columns, b: Columns, *, interpolate: bool = True, angles: tuple[str, ...] = ("psi",)
) -> tuple[Array, dict[str, Array], dict[str, Array], bool]:
    """Samples of ``a`` and ``b`` at the same instants.

    Equal stamps first (:func:`aligned`). With ``interpolate``, if fewer than half the samples
    match (e.g. a real fish's pose from a tracker, stamped apart from the reference), ``b`` is
    linearly interpolated onto the stamps of ``a`` inside ``b``'s time span (the ``angles``
    columns unwrapped first).

    Args:
        a: columns of the topic whose stamps are kept.
        b: columns of the topic brought onto them.
        interpolate: allow the interpolation; False keeps equal stamps only.
        angles: columns of ``b`` that are angles [rad].

    Returns:
        ``(t, a_cols, b_cols, interpolated)``.
    """
    t, ia, ib = aligned(a, b)
    n_min = min(len(a["t"]), len(b["t"]))
    if not interpolate or len(t) >= 0.5 * n_min or n_min < 2:
        return t, {k: v[ia] for k, v in a.items()}, {k: v[ib] for k, v in b.items()}, False
    order = np.argsort(b["t"], kind="stable")
    tb = b["t"][order]
    sel = (a["t"] >= tb[0]) & (a["t"] <= tb[-1])
    ta = a["t"][sel]
    b_cols = {"t": ta}
    for k, v in b.items():
        if k == "t":
            continue
        vb = np.unwrap(v[order]) if k in angles else v[order]
        b_cols[k] = np.interp(ta, tb, vb)
    return ta, {k: v[sel] for k, v in a.items()}, b_cols, True


def _path_length(cols: Columns) -> float:
    """Length of the x-y polyline of a pose topic [m]."""
    return float(np.sum(np.hypot(np.diff(cols["x"]), np.diff(cols["y"]))))


# --- tracking ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrackingError:
    """Tracking error ``e = p - p_d`` of a run where pose and reference meet.

    Attributes:
        t: instants [s] (bag stamps).
        norm: ``|p - p_d|`` [m].
        ex: world-frame x component [m].
        ey: world-frame y component [m].
        along: along-track component, ``e`` rotated by ``-psi_d`` [m].
        cross: cross-track component [m].
        heading: ``psi - psi_d`` wrapped into [-pi, pi) [rad].
        interpolated: the reference was interpolated onto the pose stamps (:func:`join`).
    """

    t: Array
    norm: Array
    ex: Array
    ey: Array
    along: Array
    cross: Array
    heading: Array
    interpolated: bool


def tracking_error(data: BagData, *, interpolate: bool = False) -> TrackingError | None:
    """The tracking error series of a bag: ``/fish/state/pose`` against the reference pose.

    Args:
        data: the bag.
        interpolate: False (the scores of fish-run and fish-compare) pairs equal stamps only;
            True (fish-analyze's figures) interpolates the reference onto the pose stamps
            when they are apart (:func:`join`).

    Returns:
        The series, or None if either topic is absent.
    """
    if not (data.has(T.POSE.name) and data.has(T.REF_POSE.name)):
        return None
    t, p, r, interp = join(data[T.POSE.name], data[T.REF_POSE.name], interpolate=interpolate)
    ex, ey = p["x"] - r["x"], p["y"] - r["y"]
    c, s = np.cos(r["psi"]), np.sin(r["psi"])
    return TrackingError(
        t=t,
        norm=np.hypot(ex, ey),
        ex=ex,
        ey=ey,
        along=c * ex + s * ey,
        cross=-s * ex + c * ey,
        heading=wrap_angle(p["psi"] - r["psi"]),
        interpolated=interp,
    )


def reference_clock(data: BagData) -> float | None:
    """When the reference clock started [s], from ``/fish/reference/phase`` (issue 9).

    A bag without the phase topic (a paper-start run recorded before the topic existed, a
    tracker on the real fish) has its clock at 0. None: the clock never started (the
    acquisition did not finish).
    """
    if not data.has(T.REF_PHASE.name):
        return 0.0
    ph = data[T.REF_PHASE.name]
    started = np.nonzero(ph["y"] >= 0.0)[0]
    return float(ph["y"][started[0]]) if len(started) else None


def guidance_end(data: BagData, e: TrackingError | None) -> dict[str, Any] | None:
    """When the guidance ended the run (phase 2 diverged, 3 acquisition failed), from the bag.

    Returns:
        ``{t_s, phase, message}`` (the message names the time and the error), or None.
    """
    if not data.has(T.REF_PHASE.name):
        return None
    ph = data[T.REF_PHASE.name]
    end = np.nonzero(ph["x"] >= 2.0)[0]
    if not len(end):
        return None
    i = int(end[0])
    t, phase = float(ph["t"][i]), int(round(float(ph["x"][i])))
    err = None
    if e is not None and len(e.t):
        err = float(e.norm[int(np.argmin(np.abs(e.t - t)))])
    what = "the divergence watch fired" if phase == 2 else "acquisition did not finish"
    where = "" if err is None else f", tracking error {err:.3f} m"
    return {"t_s": t, "phase": phase, "message": f"{what} at t={t:.2f} s{where}"}


def tracking_scores(e: TrackingError, t_clock: float | None = 0.0) -> dict[str, Any]:
    """The run's tracking scores (``metrics.json``, fish-compare's table).

    Tracking is scored from a fixed time after the reference clock starts (``t_clock``, from
    :func:`reference_clock`); the acquisition before it is its own figure,
    ``acquisition_time_s`` (= ``t_clock``), never part of a score.

    Returns:
        ``duration_s``; ``acquisition_time_s``; ``tracking_rms_m`` and ``tracking_max_m``
        over the steady window ``t >= t_clock + STEADY_FROM``; ``tracking_rms_late_m`` over
        ``t >= t_clock + LATE_FROM``; ``tracking_final_m`` (last sample);
        ``settling_time_s`` (:func:`settling_time` after the clock started, measured from
        it) and ``tracking_rms_after_settling_m``; ``scored_window_s``;
        ``tracking_rms_window_m`` over the fixed window (issue 10) ``t_clock + STEADY_FROM <= t
        <= t_clock + STEADY_FROM + SCORED_WINDOW``, None unless the run covers it whole. A
        window without samples (or a clock that never started) gives None.
    """
    t, err = e.t, e.norm
    out: dict[str, Any] = {
        "duration_s": float(t[-1] - t[0]) if len(t) else 0.0,
        "acquisition_time_s": t_clock,
        "tracking_final_m": float(err[-1]) if len(err) else None,
    }
    if t_clock is None:
        out.update(
            {
                "tracking_rms_m": None,
                "tracking_max_m": None,
                "tracking_rms_late_m": None,
                "tracking_rms_window_m": None,
                "settling_time_s": None,
                "tracking_rms_after_settling_m": None,
                "scored_window_s": 0.0,
            }
        )
        return out
    steady = t >= t_clock + STEADY_FROM
    run = t >= t_clock
    settled = settling_time(t[run], err[run])
    w0, w1 = t_clock + STEADY_FROM, t_clock + STEADY_FROM + SCORED_WINDOW
    covered = len(t) > 1 and float(t[-1]) >= w1 - 1.5 * float(np.median(np.diff(t)))
    out.update(
        {
            "tracking_rms_window_m": window_rms(t, err, w0, w1) if covered else None,
            "tracking_rms_m": rms(err[steady]),
            "tracking_max_m": peak(err[steady]),
            "tracking_rms_late_m": window_rms(t, err, t_clock + LATE_FROM),
            "settling_time_s": None if settled is None else settled - t_clock,
            "tracking_rms_after_settling_m": (
                None if settled is None else window_rms(t, err, settled)
            ),
            "scored_window_s": float(t[-1] - t_clock - STEADY_FROM) if np.any(steady) else 0.0,
        }
    )
    return out


def tracking_error_figures(
    e: TrackingError, body_length: float, t_clock: float | None = 0.0
) -> dict[str, Any]:
    """What Fig. 8 (tracking error) measures, on the run metrics' time base.

    Args:
        e: the series (fish-analyze's: :func:`tracking_error` with ``interpolate=True``).
        body_length: the fish's length l [m] (Table 1), to state the limit relative to it.
        t_clock: when the reference clock started [s] (:func:`reference_clock`; 0 for a
            paper start, None if the acquisition never finished).

    Returns:
        The limit; RMS / max / fraction below the limit over ``t >= t_clock + TRACKING_FROM``;
        the settling time counted from the clock's start, as the run metrics count it (it
        counted from t = 0 before, so an acquisition start's 20 s of approach were in it);
        along-track / cross-track / heading RMS over ``t >= t_clock + STEADY_FROM``. With no
        clock every windowed figure is None and ``note`` says why.
    """
    out: dict[str, Any] = {
        "limit_m": SETTLED_ERROR,
        "limit_fraction_of_body": SETTLED_ERROR / body_length,
        "clock_s": t_clock,
        "window_from_s": None if t_clock is None else t_clock + STEADY_FROM,
        "interpolated_reference": e.interpolated,
    }
    keys = (
        f"rms_after_{TRACKING_FROM:g}s_m",
        f"max_after_{TRACKING_FROM:g}s_m",
        f"fraction_below_limit_after_{TRACKING_FROM:g}s",
        "settling_time_s",
        "along_track_rms_m",
        "cross_track_rms_m",
        "heading_error_rms_rad",
    )
    if t_clock is None:
        return {**out, **dict.fromkeys(keys), "note": "the reference clock never started"}
    after = e.t >= t_clock + TRACKING_FROM
    steady = e.t >= t_clock + STEADY_FROM
    run = e.t >= t_clock
    settled = settling_time(e.t[run], e.norm[run])
    values = (
        rms(e.norm[after]),
        peak(e.norm[after]),
        float(np.mean(e.norm[after] <= SETTLED_ERROR)) if np.any(after) else None,
        None if settled is None else settled - t_clock,
        rms(e.along[steady]),
        rms(e.cross[steady]),
        rms(e.heading[steady]),
    )
    return {**out, **dict(zip(keys, values, strict=True))}


def trajectory_figures(data: BagData, last_s: float) -> dict[str, Any]:
    """What Figs. 4/5 (trajectory) measure; needs ``/fish/state/pose``.

    Args:
        data: the bag.
        last_s: the zoomed tail [s]: the RMS tracking error over the last ``last_s`` seconds.

    Returns:
        Path length, start and end of the path; with the reference pose also the reference's
        path length and ``inset_rms_error_m``.
    """
    pose = data[T.POSE.name]
    out: dict[str, Any] = {
        "path_length_m": _path_length(pose),
        "start_xy_m": [float(pose["x"][0]), float(pose["y"][0])],
        "end_xy_m": [float(pose["x"][-1]), float(pose["y"][-1])],
        "inset_last_s": last_s,
    }
    e = tracking_error(data, interpolate=True)
    if e is not None:
        out["reference_path_length_m"] = _path_length(data[T.REF_POSE.name])
        out["inset_rms_error_m"] = (
            window_rms(e.t, e.norm, float(np.max(e.t)) - last_s) if len(e.t) else None
        )
    return out


def after_switch_from(switch_time: float) -> float:
    """Start of the steady window after a mid-run switch [s]: the switch plus STEADY_FROM."""
    return switch_time + STEADY_FROM


def switch_window_rms(
    t: Array, err: Array, switch_time: float
) -> tuple[float | None, float | None]:
    """RMS tracking error after and before a mid-run switch (the ablations of Figs. 4, 5).

    Args:
        t: instants [s].
        err: ``|p - p_d|`` [m].
        switch_time: when the observer or the disturbance is switched on [s].

    Returns:
        ``(after, before)``: over ``t >= switch_time + STEADY_FROM`` and over
        ``STEADY_FROM <= t <= switch_time`` [m] (None where no sample lies).
    """
    return (
        window_rms(t, err, after_switch_from(switch_time)),
        window_rms(t, err, STEADY_FROM, switch_time),
    )


def reduction_pct(with_: float | None, without: float | None) -> float | None:
    """100 (1 - with / without): how much a feature reduces the error [%]."""
    if with_ is None or without is None or without <= 0.0:
        return None
    return 100.0 * (1.0 - with_ / without)


# --- estimates --------------------------------------------------------------------------------
def estimate_and_truth(
    data: BagData, estimate: str, truth: str
) -> tuple[Array, dict[str, Array], dict[str, Array] | None]:
    """An estimate topic and its truth topic at the same instants (truth interpolated if apart).

    Args:
        data: the bag; it must hold ``estimate``.
        estimate: topic name of the estimate.
        truth: topic name of the truth (absent on the real fish).

    Returns:
        ``(t, estimate_cols, truth_cols)``; ``truth_cols`` is None without the truth topic.
    """
    est = data[estimate]
    if not data.has(truth):
        return est["t"], dict(est), None
    t, e, tr, _ = join(est, data[truth])
    return t, e, tr


def observer_error(t: Array, hat: Columns, truth: Columns) -> dict[str, dict[str, Any]]:
    """The NDO's error ``d_hat - d`` per axis of d = (X, Y, N), over ``t >= OBSERVER_FROM``.

    Args:
        t: instants [s].
        hat: the observer's estimate (``/fish/observer/disturbance``) at ``t``.
        truth: the lumped disturbance (``/fish/truth/disturbance``) at ``t``.

    Returns:
        ``axis -> {rms_error, peak_error, mean_error, amplitude, rms_error_over_amplitude,
        peak_error_over_amplitude, within_tolerance_from_s}`` [N, N m, s]; the amplitude is
        ``max |d|`` over the whole run, the tolerance ``OBSERVER_TOL`` of it.
    """
    w = t >= OBSERVER_FROM
    out: dict[str, dict[str, Any]] = {}
    for axis in OBSERVER_AXES:
        e = hat[axis] - truth[axis]
        amp = float(np.max(np.abs(truth[axis]))) if len(t) else 0.0
        r, pk = rms(e[w]), peak(np.abs(e[w]))
        out[axis] = {
            "rms_error": r,
            "peak_error": pk,
            "mean_error": stats(e[w])["mean"],
            "amplitude": amp,
            "rms_error_over_amplitude": (r / amp) if (r is not None and amp > 0) else None,
            "peak_error_over_amplitude": (pk / amp) if (pk is not None and amp > 0) else None,
            "within_tolerance_from_s": (
                stays_below(t, np.abs(e), OBSERVER_TOL * amp) if amp > 0 else None
            ),
        }
    return out


def observer_figures(t: Array, hat: Columns, truth: Columns | None) -> dict[str, Any]:
    """What Fig. 6 (d vs d_hat) measures.

    Returns:
        :func:`observer_error` per axis; without truth (``truth`` None) the estimate's
        statistics over ``t >= OBSERVER_FROM`` instead.
    """
    out: dict[str, Any] = {"window_from_s": OBSERVER_FROM, "tolerance_of_amplitude": OBSERVER_TOL}
    if truth is None:
        w = t >= OBSERVER_FROM
        out.update({axis: {"estimate": stats(hat[axis][w])} for axis in OBSERVER_AXES})
    else:
        out.update(observer_error(t, hat, truth))
    return out


def current_error(hat: Columns, truth: Columns) -> tuple[Array, Array]:
    """Error of the water-current estimate at common samples.

    Returns:
        ``(|v_f_hat - v_f|, |v_f|)`` [m/s].
    """
    err = np.hypot(hat["vx"] - truth["vx"], hat["vy"] - truth["vy"])
    return err, np.hypot(truth["vx"], truth["vy"])


def max_relative_error(err: Array, magnitude: Array) -> float | None:
    """``max(err / |v|)`` (None without samples or with a zero true magnitude throughout)."""
    if len(magnitude) == 0 or not np.max(magnitude) > 0.0:
        return None
    return float(np.max(err / np.maximum(magnitude, 1e-12)))


def current_figures(t: Array, hat: Columns, truth: Columns | None) -> dict[str, Any]:
    """What Fig. 7 (water current) measures over ``t >= STEADY_FROM``.

    Returns:
        With truth: RMS and max of :func:`current_error`, the mean error per component, the
        largest true magnitude and when the error stays below ``CURRENT_TOL`` of it; without
        truth: the estimate's statistics.
    """
    w = t >= STEADY_FROM
    out: dict[str, Any] = {"window_from_s": STEADY_FROM, "tolerance_of_magnitude": CURRENT_TOL}
    if truth is None:
        out["estimate_vx"] = stats(hat["vx"][w])
        out["estimate_vy"] = stats(hat["vy"][w])
        return out
    err, mag = current_error(hat, truth)
    mag_max = float(np.max(mag)) if len(mag) else 0.0
    out.update(
        {
            "rms_error_mps": rms(err[w]),
            "max_error_mps": peak(err[w]),
            "vx_mean_error_mps": stats((hat["vx"] - truth["vx"])[w])["mean"],
            "vy_mean_error_mps": stats((hat["vy"] - truth["vy"])[w])["mean"],
            "true_magnitude_max_mps": mag_max,
            "converged_from_s": (
                stays_below(t, err, CURRENT_TOL * mag_max) if mag_max > 0 else None
            ),
        }
    )
    return out


# --- velocity ---------------------------------------------------------------------------------
def velocity_figures(twist: Columns) -> dict[str, Any]:
    """What Fig. 9 (velocity) measures: u and v over the run and over ``t >= STEADY_FROM``."""
    w = twist["t"] >= STEADY_FROM
    return {
        "u_mps": stats(twist["vx"]),
        "v_mps": stats(twist["vy"]),
        "u_steady_mps": stats(twist["vx"][w]),
        "v_steady_mps": stats(twist["vy"][w]),
        "window_from_s": STEADY_FROM,
    }


def forward_velocity_error(twist: Columns, ref_twist: Columns) -> tuple[Array, Array]:
    """``(t, u - u_r)`` [s, m/s] (reference interpolated onto the state stamps if apart)."""
    t, s, r, _ = join(twist, ref_twist)
    return t, s["vx"] - r["vx"]


def velocity_error_figures(twist: Columns, u_error: tuple[Array, Array] | None) -> dict[str, Any]:
    """What Fig. 10 (velocity error) measures, over ``t >= STEADY_FROM`` and the whole run.

    Args:
        twist: ``/fish/state/twist``; the lateral error is ``v - v_r`` with ``v_r = 0``.
        u_error: :func:`forward_velocity_error`, or None without the reference twist.
    """
    out: dict[str, Any] = {"window_from_s": STEADY_FROM}
    if u_error is not None:
        t, eu = u_error
        out["u_error_mps"] = stats(eu[t >= STEADY_FROM])
        out["u_error_all_mps"] = stats(eu)
    out["v_error_mps"] = stats(twist["vy"][twist["t"] >= STEADY_FROM])
    out["v_error_all_mps"] = stats(twist["vy"])
    return out


# --- fin --------------------------------------------------------------------------------------
def fin_saturation(fin: Columns, f_max: float, bias_max: float) -> tuple[Mask, Mask]:
    """Samples of ``/fish/fin/command`` at the frequency limit and at the bias limit.

    Returns:
        ``(f >= f_max, |delta_0| >= bias_max)`` (Fig. 11), to :data:`LIMIT_TOL`.
    """
    return fin["x"] >= f_max - LIMIT_TOL, np.abs(fin["y"]) >= bias_max - LIMIT_TOL


def bias_reversals_per_s(fin: Columns) -> float | None:
    """Sign changes of the bias rate per second (chattering; None for a run of no duration)."""
    db = np.diff(fin["y"])
    sign = np.sign(db[np.abs(db) > REVERSAL_STEP])
    reversals = int(np.sum(sign[1:] != sign[:-1])) if len(sign) > 1 else 0
    t = fin["t"]
    dur = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    return reversals / dur if dur > 0 else None


def freq_total_variation_per_s(fin: Columns) -> float | None:
    """Total variation of the frequency command per second, sum |f_k+1 - f_k| / T [Hz/s].

    Chattering measure of the fin's frequency (issue 9): a command that jumps between 0 and
    3.3 Hz several times a second scores tens of Hz/s; a smooth manoeuvre a few tenths.
    """
    t = fin["t"]
    dur = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    return float(np.sum(np.abs(np.diff(fin["x"])))) / dur if dur > 0 else None


def bias_beat_line(fin: Columns, t_from: float = 0.0) -> dict[str, float | None]:
    """The largest line of the bias spectrum in the tail-beat band [rad] (issue 9).

    The single-sided amplitude spectrum of the bias command over ``t >= t_from`` (mean
    removed, Hann window, amplitude-corrected: a sinusoid of amplitude A shows as A), searched
    over the band of the commanded beat frequencies (5th to 95th percentile of f over the
    window, widened by 0.2 Hz, the Hann main lobe at a 10 s window). A bias fed the raw
    heading shows a line there of about k_psi times the heading ripple.

    Returns:
        ``bias_beat_line_rad`` and ``bias_beat_line_hz`` (None without enough samples).
    """
    w = fin["t"] >= t_from
    t, b, f = fin["t"][w], fin["y"][w], fin["x"][w]
    if len(t) < 64:
        return {"bias_beat_line_rad": None, "bias_beat_line_hz": None}
    dt = float(np.median(np.diff(t)))
    win = np.hanning(len(b))
    spec = np.abs(np.fft.rfft((b - np.mean(b)) * win)) * 2.0 / float(np.sum(win))
    freqs = np.fft.rfftfreq(len(b), dt)
    lo, hi = float(np.percentile(f, 5)) - 0.2, float(np.percentile(f, 95)) + 0.2
    band = (freqs >= max(lo, 0.5)) & (freqs <= hi)
    if not np.any(band):
        return {"bias_beat_line_rad": None, "bias_beat_line_hz": None}
    i = int(np.argmax(np.where(band, spec, -1.0)))
    return {"bias_beat_line_rad": float(spec[i]), "bias_beat_line_hz": float(freqs[i])}


def fin_scores(fin: Columns, f_max: float, bias_max: float) -> dict[str, Any]:
    """The run's fin scores (``metrics.json``, fish-compare's table).

    Returns:
        ``fin_within_limits`` (finite, ``0 <= f <= f_max``, ``|delta_0| <= bias_max``), the
        fractions of samples at each limit, :func:`bias_reversals_per_s`, the mean frequency.
    """
    f, b = fin["x"], fin["y"]
    finite_ = bool(np.all(np.isfinite(f)) and np.all(np.isfinite(b)))
    f_sat, b_sat = fin_saturation(fin, f_max, bias_max)
    return {
        "fin_within_limits": bool(
            finite_
            and np.all(f >= -LIMIT_TOL)
            and np.all(f <= f_max + LIMIT_TOL)
            and np.all(np.abs(b) <= bias_max + LIMIT_TOL)
        ),
        "freq_saturated_fraction": float(np.mean(f_sat)),
        "bias_saturated_fraction": float(np.mean(b_sat)),
        "bias_reversals_per_s": bias_reversals_per_s(fin),
        "freq_total_variation_hz_per_s": freq_total_variation_per_s(fin),
        "mean_freq_hz": float(np.mean(f)),
    }


def fin_figures(fin: Columns, f_max: float, bias_max: float) -> dict[str, Any]:
    """What Fig. 11 (fin inputs) measures: limits, statistics, saturation and its longest run."""
    t = fin["t"]
    f_sat, b_sat = fin_saturation(fin, f_max, bias_max)
    return {
        "f_max_hz": f_max,
        "bias_max_rad": bias_max,
        "frequency_hz": stats(fin["x"]),
        "bias_rad": stats(fin["y"]),
        "amplitude_rad": stats(fin["z"]),
        "freq_saturated_fraction": float(np.mean(f_sat)),
        "bias_saturated_fraction": float(np.mean(b_sat)),
        "longest_freq_saturation_s": longest_run_s(f_sat, t),
        "longest_bias_saturation_s": longest_run_s(b_sat, t),
    }


def control_effort(wrench: Columns) -> float | None:
    """Integral of Fx^2 + Fy^2 of the requested wrench [N^2 s] (None with under two samples)."""
    t = wrench["t"]
    if len(t) <= 1:
        return None
    dt = float(np.median(np.diff(t)))
    return float(np.sum(wrench["fx"] ** 2 + wrench["fy"] ** 2) * dt)


# --- the run's metrics ------------------------------------------------------------------------
def compute_metrics(data: BagData, fish_params: FishParams | None = None) -> dict[str, Any]:
    """Metrics of one run from its bag (``metrics.json`` of fish-run, fish-compare's rows).

    Scores pair equal stamps only (:func:`aligned`); see the scoring rule of this module.

    Args:
        data: the bag.
        fish_params: gives the fin limits (default: :class:`FishParams`' defaults).

    Returns:
        ``missing`` (one line per group of metrics a topic is missing for), then
        :func:`tracking_scores`, ``observer`` (``axis ->`` :data:`OBSERVER_SCORES` of
        :func:`observer_error`), ``current_max_rel_error`` and ``current_rms_error_mps``
        (over ``t >= STEADY_FROM``), :func:`fin_scores` and ``control_effort``, each where
        its topics are present.
    """
    out: dict[str, Any] = {"missing": []}
    fp = fish_params if fish_params is not None else FishParams()
    has = data.has
    e = tracking_error(data)
    t_clock = reference_clock(data)
    if e is not None:
        out.update(tracking_scores(e, t_clock))
    else:
        out["missing"].append("tracking error: needs /fish/state/pose and /fish/reference/pose")
    end = guidance_end(data, e)
    if end is not None:
        out["guidance_end"] = end
    if has(T.DIST_HAT.name) and has(T.DIST_TRUE.name):
        t, dh, dt_, _ = join(data[T.DIST_HAT.name], data[T.DIST_TRUE.name], interpolate=False)
        out["observer"] = {
            axis: {k: v[k] for k in OBSERVER_SCORES}
            for axis, v in observer_error(t, dh, dt_).items()
        }
        # --- issue 10 hook: the same scores over t >= OBSERVER_LATE_FROM (issue 10's window;
        # the amplitude is max |d| over that window) ---
        lw = t >= OBSERVER_LATE_FROM
        out["observer_late"] = {
            axis: {k: v[k] for k in OBSERVER_SCORES}
            for axis, v in observer_error(
                t[lw],
                {a: dh[a][lw] for a in OBSERVER_AXES},
                {a: dt_[a][lw] for a in OBSERVER_AXES},
            ).items()
        }
        # --- end of issue 10 hook ---
    else:
        out["missing"].append(
            "observer error: needs /fish/observer/disturbance and /fish/truth/disturbance"
        )
    if has(T.CURRENT_HAT.name) and has(T.CURRENT_TRUE.name):
        t, ch, ct, _ = join(data[T.CURRENT_HAT.name], data[T.CURRENT_TRUE.name], interpolate=False)
        err, mag = current_error(ch, ct)
        w = t >= STEADY_FROM
        out["current_max_rel_error"] = max_relative_error(err[w], mag[w])
        out["current_rms_error_mps"] = rms(err[w])
    else:
        out["missing"].append(
            "current error: needs /fish/observer/current and /fish/truth/current"
        )
    if has(T.FIN.name):
        out.update(fin_scores(data[T.FIN.name], fp.f_max, fp.bias_max))
        out.update(bias_beat_line(data[T.FIN.name], (t_clock or 0.0) + STEADY_FROM))
    else:
        out["missing"].append("fin metrics: needs /fish/fin/command")
    if has(T.WRENCH.name):
        effort = control_effort(data[T.WRENCH.name])
        if effort is not None:
            out["control_effort"] = effort
    return out


# --- the loop's own measurements (not in a bag) -----------------------------------------------
def timing_metrics(
    compute_times: Any, solve_times: Any, period: float | None = None
) -> dict[str, Any]:
    """Controller compute time per step and optimiser time per solve [ms].

    Measured with ``time.perf_counter`` in the loop (``ClosedLoop.step``); a bag carries no
    wall time, so these are the one exception to "metrics come from the bag".

    Args:
        compute_times: the controller block's time of every control step [s].
        solve_times: the optimiser's time of every solve [s] (the MPC; empty for the others).
        period: the control period [s]; with it also the fraction of steps whose controller
            took longer than one period (in real time those would be late commands).

    Returns:
        ``controller_time_mean_ms``, ``_p99_ms``, ``_max_ms`` (if any step),
        ``controller_over_period_fraction`` (with ``period``), ``solve_time_mean_ms``,
        ``solve_time_max_ms`` (None without solves) and ``solves``.
    """
    out: dict[str, Any] = {}
    c = np.asarray(compute_times, dtype=float)
    if c.size:
        out["controller_time_mean_ms"] = float(1e3 * np.mean(c))
        out["controller_time_p99_ms"] = float(1e3 * np.percentile(c, 99))
        out["controller_time_max_ms"] = float(1e3 * np.max(c))
        if period is not None:
            out["controller_over_period_fraction"] = float(np.mean(c > period))
    s = np.asarray(solve_times, dtype=float)
    out["solve_time_mean_ms"] = float(1e3 * np.mean(s)) if s.size else None
    out["solve_time_max_ms"] = float(1e3 * np.max(s)) if s.size else None
    out["solves"] = int(s.size)
    return out


def fin_residual_rms(residuals: Sequence[Any]) -> dict[str, float]:
    """RMS of the requested minus the achieved mean fin wrench per component.

    Args:
        residuals: one ``(fx, fy, tz)`` residual per control step that has one [N, N, N m]
            (``StepRecord.residual`` of the loop; not in a bag).
    """
    res = np.asarray(residuals, dtype=float)
    return {
        "fx_N": float(np.sqrt(np.mean(res[:, 0] ** 2))),
        "fy_N": float(np.sqrt(np.mean(res[:, 1] ** 2))),
        "tz_Nm": float(np.sqrt(np.mean(res[:, 2] ** 2))),
    }


def format_summary(m: Mapping[str, Any]) -> str:
    """A few lines for the terminal from a :func:`compute_metrics` result."""

    def mm(v: float | None) -> str:
        return "n/a" if v is None else f"{v * 1000:.2f} mm"

    acq = m.get("acquisition_time_s", 0.0)
    lines = [
        "acquisition: "
        + ("did not finish" if acq is None else f"reference clock started at t = {acq:.2f} s"),
        f"tracking error (t >= clock + {STEADY_FROM:g} s): RMS {mm(m.get('tracking_rms_m'))}, "
        f"max {mm(m.get('tracking_max_m'))}, final {mm(m.get('tracking_final_m'))}",
    ]
    st = m.get("settling_time_s")
    lines.append(
        f"settled below {SETTLED_ERROR * 1000:.1f} mm from: "
        + ("never" if st is None else f"{st:.2f} s after the clock started")
        + (
            f" (RMS after it {mm(m.get('tracking_rms_after_settling_m'))})"
            if st is not None
            else ""
        )
    )
    if m.get("bias_reversals_per_s") is not None:
        line = m.get("bias_beat_line_rad")
        lines.append(
            f"chatter: bias reversals {m['bias_reversals_per_s']:.2f} /s, frequency command "
            f"total variation {m.get('freq_total_variation_hz_per_s') or 0.0:.2f} Hz/s, "
            "bias beat line " + ("n/a" if line is None else f"{line:.4f} rad")
        )
    stopped = m.get("stopped")
    if stopped:
        lines.append(f"run ended early: {stopped['message']}")
    obs = m.get("observer")
    if obs:
        # both windows: from 3 s (with the observer's start-up) and issue 10's from 10 s
        windows = [(OBSERVER_FROM, obs), (OBSERVER_LATE_FROM, m.get("observer_late") or {})]
        texts = []
        for start, scores in windows:
            if not scores:
                continue
            parts = []
            for axis, v in scores.items():
                r = v.get("rms_error_over_amplitude")
                parts.append(f"{axis} {'n/a' if r is None else f'{100 * r:.1f} %'}")
            texts.append(f"t >= {start:g} s: " + ", ".join(parts))
        lines.append("observer RMS error / amplitude, " + "; ".join(texts))
    if "current_max_rel_error" in m:
        c = m["current_max_rel_error"]
        lines.append(
            f"current estimate max error (t >= {STEADY_FROM:g} s): "
            + ("n/a" if c is None else f"{100 * c:.1f} % of the true current")
        )
    if "freq_saturated_fraction" in m:
        lines.append(
            f"fin within limits: {m['fin_within_limits']}; frequency saturated "
            f"{100 * m['freq_saturated_fraction']:.1f} % of the time, bias "
            f"{100 * m['bias_saturated_fraction']:.1f} %"
        )
    for line in m.get("missing", []):
        lines.append(f"missing: {line}")
    return "\n".join(lines)
