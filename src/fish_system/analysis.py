"""`fish-analyze`: the paper's result figures (Figs. 4-11), metrics.json and an HTML report.

  fish-analyze BAG_DIR [--out DIR] [--params FILE]

Reads any bag with the topics of :mod:`fish_msgs_py.topics` (a core run, a node-graph run or
the real fish, where the truth topics ``/fish/truth/*`` are absent) and writes into ``--out``
(default ``BAG_DIR/analysis/``):

- ``metrics.json``: :func:`~fish_system.metrics.compute_metrics` plus, under ``figures``,
  what each figure measured, ``missing`` (one line per figure or metric that lacks a topic)
  and ``missing_topics`` (contract topics absent from the bag);
- one PNG per figure the data allows (table below);
- ``report.html``: self-contained (PNGs embedded as base64 data URIs), with the metrics table
  and the list of what is missing.

=========================  ================  ==============================================
file                       paper             needs
=========================  ================  ==============================================
fig04_trajectory.png       Figs. 4, 5        state/pose (+ reference/pose)
fig06_disturbance.png      Fig. 6            observer/disturbance (+ truth/disturbance)
fig07_current.png          Fig. 7            observer/current (+ truth/current)
fig08_tracking_error.png   Fig. 8            state/pose, reference/pose
fig09_velocity.png         Fig. 9            state/twist (+ reference/twist for u_r)
fig10_velocity_error.png   Fig. 10           state/twist (+ reference/twist for u - u_r)
fig11_fin.png              Fig. 11           fin/command (+ fin/state: the servo check)
=========================  ================  ==============================================

Where the bag has the measured tail (/fish/fin/state), Fig. 11 plots it over the commands and
``figures.fin.servo`` (:func:`servo_check`) says how far it is from the servo model of the
parameters (the commands through f_slew and bias_slew) and which slew rates the bag shows.

Without a truth topic the estimate is plotted alone and the error numbers are absent. A topic
that is missing never raises: the figure is skipped or drawn with what there is, and a line in
``missing`` (printed on stderr by the CLI) says what is missing.

Figures are drawn on ``matplotlib.figure.Figure`` objects with the Agg canvas: no display and
no pyplot state, so the functions can be called from other commands (:func:`analyze_bag`,
:func:`plot_trajectories` for the comparisons of Figs. 12-14).

Exit codes of the CLI: 0 report written; 2 bad input (no such directory, not a bag, bad
parameter file, output not writable), with a one-line error naming the path.
"""

from __future__ import annotations

import base64
import dataclasses
import html
import io
import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fish_msgs_py import topics as T
from fish_msgs_py.errors import FishConfigError
from fish_plant.params import FishParams, load_fish_params
from fish_system.bag import COLUMNS, BagData, read_bag
from fish_system.identify import (
    SERVO_IDENTIFIED,
    SERVO_MIN_INTERVALS,
    servo_response,
    slew_rates_of,
)
from fish_system.metrics import (
    OBSERVER_FROM,
    SETTLED_ERROR,
    TRACKING_FROM,
    compute_metrics,
    current_figures,
    estimate_and_truth,
    fin_figures,
    finite,
    format_summary,
    forward_velocity_error,
    observer_figures,
    reference_clock,
    tracking_error,
    tracking_error_figures,
    trajectory_figures,
    velocity_error_figures,
    velocity_figures,
)

__all__ = [
    "AnalysisInputError",
    "FIGURES",
    "analyze_bag",
    "plot_trajectories",
]

#: Length of the zoomed tail of the trajectory in the inset [s].
INSET_LAST_S = 5.0
#: Resolution of the PNGs.
DPI = 100
HTML_NAME = "report.html"
JSON_NAME = "metrics.json"


class AnalysisInputError(ValueError):
    """The bag, parameter file or output directory cannot be used; the message names the path."""


@dataclass(frozen=True)
class FigureSpec:
    """One figure of the report: its key in ``figures``, file name, paper figure and title."""

    key: str
    file: str
    paper: str
    title: str


#: The figures, in the paper's order.
FIGURES: tuple[FigureSpec, ...] = (
    FigureSpec("trajectory", "fig04_trajectory.png", "Figs. 4, 5", "Trajectory vs reference"),
    FigureSpec(
        "disturbance",
        "fig06_disturbance.png",
        "Fig. 6",
        "Lumped disturbance d vs observer estimate d_hat",
    ),
    FigureSpec("current", "fig07_current.png", "Fig. 7", "Water current: estimate vs truth"),
    FigureSpec("tracking_error", "fig08_tracking_error.png", "Fig. 8", "Tracking error"),
    FigureSpec("velocity", "fig09_velocity.png", "Fig. 9", "Forward and lateral velocity"),
    FigureSpec(
        "velocity_error",
        "fig10_velocity_error.png",
        "Fig. 10",
        "Forward and lateral velocity error",
    ),
    FigureSpec("fin", "fig11_fin.png", "Fig. 11", "Caudal-fin frequency and bias"),
)
_SPEC = {f.key: f for f in FIGURES}
_NO_TRUTH = " (truth not recorded)"


@dataclass
class _Drawn:
    """What a figure builder returns: the figure (None if it cannot be drawn), its numbers."""

    fig: Any | None
    measured: dict[str, Any] = field(default_factory=dict)
    missing: list[str] = field(default_factory=list)


# --- matplotlib -------------------------------------------------------------------------------
def _new_figure(width: float, height: float, rows: int = 1) -> tuple[Any, list[Any]]:
    """A Figure on the Agg canvas with ``rows`` stacked axes sharing x."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=DPI)
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    return fig, list(axes)


def _png(fig: Any) -> bytes:
    """PNG bytes of ``fig``."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return buf.getvalue()


def _finish(fig: Any, axes: list[Any], title: str) -> None:
    """Title, grid, x label on the last axes, fixed margins."""
    fig.suptitle(title, fontsize=11)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.subplots_adjust(left=0.13, right=0.97, bottom=0.1, top=0.9, hspace=0.25)


def _xy(data: BagData, topic: str) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    if not data.has(topic):
        return None
    cols = data[topic]
    return cols["t"], cols["x"], cols["y"]


def _thin(*arrays: np.ndarray, n: int = 2000) -> list[np.ndarray]:
    """Every k-th sample so that at most about n remain (for the inset placement only)."""
    k = max(1, len(arrays[0]) // n)
    return [a[::k] for a in arrays]


def _fit_aspect(
    x0: float, x1: float, y0: float, y1: float, ratio: float, min_extent: float
) -> tuple[float, float, float, float]:
    """Limits holding [x0, x1] x [y0, y1], grown so that dy / dx = ``ratio`` (equal aspect)."""
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    dx, dy = max(x1 - x0, min_extent), max(y1 - y0, min_extent)
    if dy / dx < ratio:
        dy = dx * ratio
    else:
        dx = dy / ratio
    return cx - dx / 2, cx + dx / 2, cy - dy / 2, cy + dy / 2


def _display_ratio(ax: Any, frac_w: float = 1.0, frac_h: float = 1.0) -> float:
    """Height / width of (a fraction of) ``ax`` on the figure, in display units."""
    pos = ax.get_position()
    fw, fh = ax.figure.get_size_inches()
    return float((pos.height * fh * frac_h) / max(pos.width * fw * frac_w, 1e-9))


def plot_trajectories(
    ax: Any,
    runs: Mapping[str, BagData],
    *,
    reference: BagData | None = None,
    inset_last_s: float | None = INSET_LAST_S,
    inset_size: float = 0.4,
) -> list[str]:
    """Overlay the x-y paths of several runs over one reference trajectory on ``ax``.

    For the paper's comparison figures (Figs. 12-14) as well as the single-run Fig. 4/5 plot.
    The reference is ``/fish/reference/pose`` of ``reference`` or, if None, of the first run
    that has it. Axes get equal aspect; with ``inset_last_s`` an inset in the emptiest corner
    zooms on the last ``inset_last_s`` seconds of the reference's time span (the paper's
    "local magnification"). Call after the figure's layout is fixed (``subplots_adjust``)
    so that the inset's aspect is right.

    Args:
        ax: a matplotlib Axes.
        runs: label -> BagData; a run without ``/fish/state/pose`` is skipped.
        reference: bag to take the reference from (default: the runs).
        inset_last_s: zoom window [s], or None for no inset.
        inset_size: inset width and height as a fraction of ``ax``.

    Returns:
        One line per thing that could not be drawn (no reference, a run without pose).
    """
    missing: list[str] = []
    sources = [reference] if reference is not None else list(runs.values())
    ref = next((_xy(d, T.REF_POSE.name) for d in sources if d.has(T.REF_POSE.name)), None)
    if ref is None:
        missing.append(f"trajectory: no {T.REF_POSE.name} in the bag(s); reference not drawn")
    series: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    styles: list[dict[str, Any]] = []
    if ref is not None:
        ax.plot(ref[1], ref[2], "k--", lw=1.3, label="reference", zorder=3)
        series.append(ref)
        styles.append({"color": "k", "ls": "--", "lw": 1.3, "zorder": 3})
    colors = [f"C{i}" for i in range(10)]
    for i, (label, data) in enumerate(runs.items()):
        xy = _xy(data, T.POSE.name)
        if xy is None:
            missing.append(f"trajectory of {label!r}: no {T.POSE.name}; not drawn")
            continue
        color = colors[i % len(colors)]
        ax.plot(xy[1], xy[2], color=color, lw=1.1, label=str(label), zorder=2)
        ax.plot(xy[1][:1], xy[2][:1], "o", color=color, ms=4, zorder=4)
        series.append(xy)
        styles.append({"color": color, "lw": 1.1, "zorder": 2})
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if not series:
        return missing
    if ref is not None:
        ax.plot(ref[1][:1], ref[2][:1], "ks", ms=4, zorder=4)
    allx = np.concatenate([s[1] for s in series])
    ally = np.concatenate([s[2] for s in series])
    span = max(float(np.ptp(allx)), float(np.ptp(ally)), 0.05)
    pad = 0.05 * span
    lims = _fit_aspect(
        float(allx.min()) - pad,
        float(allx.max()) + pad,
        float(ally.min()) - pad,
        float(ally.max()) + pad,
        _display_ratio(ax),
        0.05,
    )
    ax.set_xlim(lims[0], lims[1])
    ax.set_ylim(lims[2], lims[3])
    ax.set_aspect("equal", adjustable="datalim")
    if inset_last_s is None or inset_last_s <= 0:
        ax.legend(loc="best", fontsize=8)
        return missing
    t_end = float((ref or series[0])[0].max())
    win = [
        (s[1][s[0] >= t_end - inset_last_s], s[2][s[0] >= t_end - inset_last_s]) for s in series
    ]
    wx = np.concatenate([w[0] for w in win])
    wy = np.concatenate([w[1] for w in win])
    if len(wx) == 0:
        ax.legend(loc="best", fontsize=8)
        return missing

    # emptiest corner (in axes fractions) for the inset; the zoomed window itself weighs 5x
    def frac(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (x - lims[0]) / (lims[1] - lims[0]), (y - lims[2]) / (lims[3] - lims[2])

    px, py = frac(*_thin(allx, ally))
    qx, qy = frac(*_thin(wx, wy, n=500))
    # inset box shaped like the padded window (equal aspect), its larger side inset_size
    wpad = 0.15 * max(float(np.ptp(wx)), float(np.ptp(wy)), 4 * SETTLED_ERROR)
    x0, x1 = float(wx.min()) - wpad, float(wx.max()) + wpad
    y0, y1 = float(wy.min()) - wpad, float(wy.max()) + wpad
    q = (y1 - y0) / (x1 - x0) / _display_ratio(ax)
    w_, h_ = (
        (max(inset_size / q, 0.12), inset_size)
        if q >= 1
        else (inset_size, max(inset_size * q, 0.12))
    )
    h_ = min(h_, 0.8)

    def crowd(r: tuple[float, float, float, float]) -> float:
        def share(u: np.ndarray, v: np.ndarray) -> float:
            inside = (u >= r[0]) & (u <= r[0] + r[2]) & (v >= r[1]) & (v <= r[1] + r[3])
            return float(np.mean(inside))

        return share(px, py) + 5.0 * share(qx, qy)

    # room left of and below the inset for its tick labels, above it for its title
    cols, rows = (0.1, 0.98 - w_, 0.54 - w_ / 2), (0.08, 0.93 - h_, 0.5 - h_ / 2)
    spots = [(c, r, w_, h_) for r in rows for c in cols][:-1]  # corners first, not the centre
    spot = min(spots, key=crowd)
    ins = ax.inset_axes(list(spot))
    for (x, y), style in zip(win, styles, strict=True):
        ins.plot(x, y, **style)
    ilims = _fit_aspect(x0, x1, y0, y1, _display_ratio(ax, w_, h_), 4 * SETTLED_ERROR)
    ins.set_xlim(ilims[0], ilims[1])
    ins.set_ylim(ilims[2], ilims[3])
    ins.set_aspect("equal", adjustable="datalim")
    lw_, lh_ = 0.25, 0.14  # about the legend's size
    legend_spots = {
        "upper right": (1 - lw_, 1 - lh_, lw_, lh_),
        "upper left": (0.0, 1 - lh_, lw_, lh_),
        "lower right": (1 - lw_, 0.0, lw_, lh_),
        "lower left": (0.0, 0.0, lw_, lh_),
    }

    def clear(r: tuple[float, float, float, float]) -> bool:
        m = 0.02
        return (
            r[0] > spot[0] + spot[2] + m
            or r[0] + r[2] < spot[0] - m
            or r[1] > spot[1] + spot[3] + m
            or r[1] + r[3] < spot[1] - m
        )

    free = [k for k, r in legend_spots.items() if clear(r)]
    ax.legend(loc=min(free, key=lambda k: crowd(legend_spots[k])) if free else "best", fontsize=8)
    ins.tick_params(labelsize=7)
    ins.set_title(f"last {inset_last_s:g} s", fontsize=8)
    ins.grid(True, alpha=0.3)
    ax.indicate_inset_zoom(ins, edgecolor="0.35")
    return missing


# --- figure builders: they draw; every number comes from fish_system.metrics -----------------
def _fig_trajectory(data: BagData, fp: FishParams) -> _Drawn:
    """Figs. 4/5: the path over the reference with the zoomed tail."""
    if not data.has(T.POSE.name):
        return _Drawn(None, missing=[f"Figs. 4/5 trajectory: needs {T.POSE.name}"])
    pose = data[T.POSE.name]
    # figure height from the path's aspect, so that an equal-aspect plot fills the page
    xs = [pose["x"]] + ([data[T.REF_POSE.name]["x"]] if data.has(T.REF_POSE.name) else [])
    ys = [pose["y"]] + ([data[T.REF_POSE.name]["y"]] if data.has(T.REF_POSE.name) else [])
    ratio = max(float(np.ptp(np.concatenate(ys))), 0.05) / max(
        float(np.ptp(np.concatenate(xs))), 0.05
    )
    height = min(max(1.0 + 6.0 * 1.4 * ratio, 4.0), 7.0)
    fig, (ax,) = _new_figure(7.0, height)
    fig.subplots_adjust(left=0.11, right=0.97, bottom=0.6 / height, top=1.0 - 0.45 / height)
    missing = plot_trajectories(ax, {"actual": data})
    ax.grid(True, alpha=0.3)
    fig.suptitle(_SPEC["trajectory"].title, fontsize=11)
    if not data.has(T.REF_POSE.name):
        missing = [
            f"Figs. 4/5 trajectory: needs {T.REF_POSE.name} for the reference "
            "(actual path drawn alone)"
        ]
    return _Drawn(fig, trajectory_figures(data, INSET_LAST_S), missing)


def _fig_tracking_error(data: BagData, fp: FishParams) -> _Drawn:
    """Fig. 8: |e| against the settling limit, and e in the path frame."""
    e = tracking_error(data, interpolate=True)
    if e is None:
        need = [s.name for s in (T.POSE, T.REF_POSE) if not data.has(s.name)]
        return _Drawn(None, missing=[f"Fig. 8 tracking error: needs {', '.join(need)}"])
    t_clock = reference_clock(data)
    fig, (a0, a1) = _new_figure(7.0, 5.2, rows=2)
    pct = 100.0 * SETTLED_ERROR / fp.length
    a0.plot(e.t, e.norm, "C0", lw=1.0, label="|e| = |p - p_d|")
    a0.axhline(
        SETTLED_ERROR,
        color="C3",
        ls="--",
        lw=1.0,
        label=f"{SETTLED_ERROR:g} m = {pct:.1f} % of the {fp.length:g} m body",
    )
    if t_clock is not None:  # the scored windows count from the reference clock's start
        if t_clock > 0.0:
            a0.axvline(t_clock, color="0.3", ls="-.", lw=1.0, label="reference clock starts")
        a0.axvline(t_clock + TRACKING_FROM, color="0.5", ls=":", lw=1.0)
    a0.set_ylabel("tracking error [m]")
    a0.set_ylim(bottom=0.0)
    a0.legend(fontsize=8, loc="best")
    a1.plot(e.t, e.along, "C1", lw=1.0, label="along-track")
    a1.plot(e.t, e.cross, "C2", lw=1.0, label="cross-track")
    a1.axhline(0.0, color="0.3", lw=0.6)
    a1.set_ylabel("error in path frame [m]")
    a1.legend(fontsize=8, loc="best")
    _finish(fig, [a0, a1], _SPEC["tracking_error"].title)
    return _Drawn(fig, tracking_error_figures(e, fp.length, t_clock))


@dataclass(frozen=True)
class _EstimatePlot:
    """How an estimate-vs-truth figure (Figs. 6, 7) is drawn: topics, panels, labels."""

    key: str  # in FIGURES
    what: str  # start of its missing lines
    estimate: str  # topic
    truth: str  # topic
    error: str  # the error that needs the truth, for the missing line
    panels: tuple[tuple[str, str], ...]  # (column, y label)
    labels: tuple[str, str]  # (truth, estimate)
    color: str
    height: float
    mark_from: float | None  # a dotted line at the start of the error window [s]


_DISTURBANCE_PLOT = _EstimatePlot(
    "disturbance",
    "Fig. 6 d vs d_hat",
    T.DIST_HAT.name,
    T.DIST_TRUE.name,
    "observer error",
    (("fx", "X [N]"), ("fy", "Y [N]"), ("tz", "N [N m]")),
    ("d (truth)", "d_hat (observer)"),
    "C0",
    6.4,
    OBSERVER_FROM,
)
_CURRENT_PLOT = _EstimatePlot(
    "current",
    "Fig. 7 current estimate",
    T.CURRENT_HAT.name,
    T.CURRENT_TRUE.name,
    "current error",
    (("vx", "v_f,x [m/s]"), ("vy", "v_f,y [m/s]")),
    ("true current", "estimate"),
    "C1",
    5.2,
    None,
)


def _fig_estimate(
    data: BagData,
    how: _EstimatePlot,
    figures: Callable[[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray] | None], Any],
) -> _Drawn:
    """An estimate over its truth, one panel per component; without truth, the estimate alone.

    ``figures(t, estimate, truth_or_None)`` gives what the figure measures.
    """
    if not data.has(how.estimate):
        return _Drawn(None, missing=[f"{how.what}: needs {how.estimate}"])
    t, est, truth = estimate_and_truth(data, how.estimate, how.truth)
    missing: list[str] = []
    if truth is None:
        missing.append(
            f"{how.what}: needs {how.truth} (absent, e.g. real fish): estimate drawn alone, "
            f"no {how.error}"
        )
    fig, axes = _new_figure(7.0, how.height, rows=len(how.panels))
    for ax, (col, ylabel) in zip(axes, how.panels, strict=True):
        if truth is not None:
            ax.plot(t, truth[col], "k", lw=1.2, label=how.labels[0])
        ax.plot(t, est[col], how.color, lw=1.0, label=how.labels[1])
        if how.mark_from is not None:
            ax.axvline(how.mark_from, color="0.5", ls=":", lw=1.0)
        ax.set_ylabel(ylabel)
        ax.legend(fontsize=8, loc="best")
    _finish(fig, axes, _SPEC[how.key].title + _NO_TRUTH * (truth is None))
    return _Drawn(fig, figures(t, est, truth), missing)


def _fig_disturbance(data: BagData, fp: FishParams) -> _Drawn:
    """Fig. 6: the lumped disturbance d and the NDO's estimate d_hat."""
    return _fig_estimate(data, _DISTURBANCE_PLOT, observer_figures)


def _fig_current(data: BagData, fp: FishParams) -> _Drawn:
    """Fig. 7: the water current and its estimate."""
    return _fig_estimate(data, _CURRENT_PLOT, current_figures)


def _fig_velocity(data: BagData, fp: FishParams) -> _Drawn:
    """Fig. 9: forward velocity u against u_r, lateral velocity v."""
    if not data.has(T.TWIST.name):
        return _Drawn(None, missing=[f"Fig. 9 velocity: needs {T.TWIST.name}"])
    tw = data[T.TWIST.name]
    missing: list[str] = []
    fig, (a0, a1) = _new_figure(7.0, 5.2, rows=2)
    a0.plot(tw["t"], tw["vx"], "C0", lw=1.0, label="u")
    if data.has(T.REF_TWIST.name):
        rt = data[T.REF_TWIST.name]
        a0.plot(rt["t"], rt["vx"], "k--", lw=1.1, label="u_r (reference)")
    else:
        missing.append(f"Fig. 9 velocity: needs {T.REF_TWIST.name} for u_r (u drawn alone)")
    a0.set_ylabel("forward u [m/s]")
    a0.legend(fontsize=8, loc="best")
    _lateral(a1, tw["t"], tw["vy"], "v", "lateral v [m/s]")
    _finish(fig, [a0, a1], _SPEC["velocity"].title)
    return _Drawn(fig, velocity_figures(tw), missing)


def _fig_velocity_error(data: BagData, fp: FishParams) -> _Drawn:
    """Fig. 10: u - u_r and v - v_r (v_r = 0)."""
    if not data.has(T.TWIST.name):
        return _Drawn(None, missing=[f"Fig. 10 velocity error: needs {T.TWIST.name}"])
    tw = data[T.TWIST.name]
    missing: list[str] = []
    u_error = None
    fig, (a0, a1) = _new_figure(7.0, 5.2, rows=2)
    if data.has(T.REF_TWIST.name):
        u_error = forward_velocity_error(tw, data[T.REF_TWIST.name])
        a0.plot(*u_error, "C0", lw=1.0, label="u - u_r")
        a0.legend(fontsize=8, loc="best")
    else:
        missing.append(f"Fig. 10 forward velocity error: needs {T.REF_TWIST.name} (u_r)")
        a0.text(
            0.5,
            0.5,
            f"no {T.REF_TWIST.name}: u_r unknown",
            ha="center",
            va="center",
            transform=a0.transAxes,
            color="0.4",
        )
    a0.axhline(0.0, color="0.3", lw=0.6)
    a0.set_ylabel("forward error [m/s]")
    _lateral(a1, tw["t"], tw["vy"], "v - v_r (v_r = 0)", "lateral error [m/s]")
    _finish(fig, [a0, a1], _SPEC["velocity_error"].title)
    return _Drawn(fig, velocity_error_figures(tw, u_error), missing)


def _lateral(ax: Any, t: np.ndarray, v: np.ndarray, label: str, ylabel: str) -> None:
    """The lateral-velocity panel of Figs. 9 and 10 (its reference is v_r = 0)."""
    ax.plot(t, v, "C2", lw=1.0, label=label)
    ax.axhline(0.0, color="0.3", lw=0.6)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=8, loc="best")


def servo_check(data: BagData, fp: FishParams) -> dict[str, Any] | None:
    """The measured tail (/fish/fin/state) against the servo model of ``fp`` on the commands.

    The model (``fish_system.identify.servo_response``: the commands through f_slew and
    bias_slew, from rest at the first command, each held until the next on the control grid,
    so a gap in a real-time recording lasts as long in the model) gives the servo's frequency
    and bias at each grid time; each measured tail up to the last command is compared with the
    model at the first grid time at or after its stamp (in real time the fish applies a
    command a tick after its state, so the first beat shows that delay; a failsafe's neutral
    command carries the stamp of the last state, not the time it went out). Also the slew
    rates the bag itself shows (``slew_rates_of``: intervals with one command value
    throughout, where the servo was still short of it), with how many intervals each median
    rests on; a closed-loop run, whose command changes every step, has few or none. None when
    the bag has no measured tail within its commands, or fewer than two commands.
    """
    if not (data.has(T.TAIL_STATE.name) and data.has(T.FIN.name)):
        return None
    tail, fin = data[T.TAIL_STATE.name], data[T.FIN.name]
    t_cmd = fin["t"]
    # the tails within the commands' span: after the last command the fin goes to neutral
    # (the end of the run, a failsafe), which the commands do not say
    keep = tail["t"] <= (t_cmd[-1] if len(t_cmd) else -np.inf)
    t_tail, f_tail, b_tail = tail["t"][keep], tail["y"][keep], tail["z"][keep]
    if len(t_tail) == 0 or len(t_cmd) < 2:
        return None
    cmd = np.column_stack([fin["x"], fin["y"]])
    # the servo model runs in time: on the control grid, each command held until the next (a
    # real-time bag has gaps where a node stalled; the plant holds its last command there)
    dt = float(np.median(np.diff(t_cmd)))
    grid = t_cmd[0] + dt * np.arange(int(round((t_cmd[-1] - t_cmd[0]) / dt)) + 1)
    held = np.clip(np.searchsorted(t_cmd, grid + 1e-9, side="right") - 1, 0, len(t_cmd) - 1)
    model = servo_response(cmd[held], fp, dt)
    idx = np.clip(np.searchsorted(grid, t_tail - 1e-9), 0, len(grid) - 1)
    d_f, d_b = f_tail - model[idx, 0], b_tail - model[idx, 1]
    measured = np.column_stack([t_tail, f_tail, b_tail])
    out: dict[str, Any] = {
        "tails": int(len(t_tail)),
        "freq_error_rms_hz": float(np.sqrt(np.mean(d_f**2))),
        "freq_error_max_hz": float(np.max(np.abs(d_f))),
        "bias_error_rms_rad": float(np.sqrt(np.mean(d_b**2))),
        "bias_error_max_rad": float(np.max(np.abs(d_b))),
        "model_f_slew": fp.f_slew,
        "model_bias_slew": fp.bias_slew,
    }
    for name, column in zip(SERVO_IDENTIFIED, (1, 2)):
        rates = slew_rates_of(t_cmd, cmd, measured, column)
        out[f"{name}_intervals"] = int(len(rates))
        out[f"{name}_measured"] = (
            float(np.median(rates)) if len(rates) >= SERVO_MIN_INTERVALS else None
        )
    return out


def _fig_fin(data: BagData, fp: FishParams) -> _Drawn:
    """Fig. 11: fin frequency and bias against their limits, and the measured tail if any."""
    if not data.has(T.FIN.name):
        return _Drawn(None, missing=[f"Fig. 11 fin inputs: needs {T.FIN.name}"])
    fin = data[T.FIN.name]
    t, f, b = fin["t"], fin["x"], fin["y"]
    servo = servo_check(data, fp)
    fig, (a0, a1) = _new_figure(7.0, 5.2, rows=2)
    a0.plot(t, f, "C0", lw=1.0, label="frequency f")
    if servo is not None:
        tail = data[T.TAIL_STATE.name]
        a0.plot(tail["t"], tail["y"], "k.", ms=2.0, label="measured (/fish/fin/state)")
        a1.plot(tail["t"], tail["z"], "k.", ms=2.0, label="measured (/fish/fin/state)")
    a0.axhline(fp.f_max, color="C3", ls="--", lw=1.0, label=f"f_max = {fp.f_max:g} Hz")
    if fp.f_min > 0:
        a0.axhline(fp.f_min, color="C3", ls=":", lw=1.0, label=f"f_min = {fp.f_min:g} Hz")
    a0.set_ylabel("frequency [Hz]")
    a0.legend(fontsize=8, loc="lower right")
    a1.plot(t, b, "C1", lw=1.0, label="bias delta_0")
    for sgn in (1, -1):
        a1.axhline(
            sgn * fp.bias_max,
            color="C3",
            ls="--",
            lw=1.0,
            label=f"+-bias_max = {fp.bias_max:.4g} rad" if sgn > 0 else None,
        )
    a1.set_ylabel("bias [rad]")
    a1.legend(fontsize=8, loc="lower right")
    _finish(fig, [a0, a1], _SPEC["fin"].title)
    measured = fin_figures(fin, fp.f_max, fp.bias_max)
    if servo is not None:
        measured["servo"] = servo
    return _Drawn(fig, measured)


_BUILDERS = {
    "trajectory": _fig_trajectory,
    "disturbance": _fig_disturbance,
    "current": _fig_current,
    "tracking_error": _fig_tracking_error,
    "velocity": _fig_velocity,
    "velocity_error": _fig_velocity_error,
    "fin": _fig_fin,
}


# --- input, output ----------------------------------------------------------------------------
def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _load_params(params: FishParams | str | Path | None) -> FishParams:
    if isinstance(params, FishParams):
        return params
    try:
        return load_fish_params(params)
    except (FishConfigError, OSError) as exc:
        raise AnalysisInputError(f"parameter file {params}: {_one_line(exc)}") from exc


def _read(bag_dir: Path) -> BagData:
    if not bag_dir.exists():
        raise AnalysisInputError(f"no such bag directory: {bag_dir}")
    if not bag_dir.is_dir():
        raise AnalysisInputError(f"{bag_dir} is not a directory (a rosbag2 bag is a directory)")
    try:
        return read_bag(bag_dir)
    except Exception as exc:  # rosbags/mcap raise many types for a broken or foreign directory
        raise AnalysisInputError(
            f"{bag_dir} is not a readable rosbag2 bag: {_one_line(exc)}"
        ) from exc


def _usable(data: BagData) -> tuple[BagData, list[str]]:
    """``data`` without contract topics recorded with another message type, and notes."""
    notes: list[str] = []
    keep: dict[str, dict[str, np.ndarray]] = {}
    expected = {s.name: s.msg_type for s in T.ALL_TOPICS}
    for name, cols in data.topics.items():
        want = expected.get(name)
        if want is not None and set(cols) != set(COLUMNS[want]):
            got = data.metadata.topic_types.get(name, "?")
            notes.append(f"{name} is recorded as {got}, expected {want}; ignored")
            continue
        keep[name] = cols
    return dataclasses.replace(data, topics=keep), notes


def _jsonable(x: Any) -> Any:
    """Plain JSON values: numpy scalars to Python, non-finite floats to None, paths to str."""
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return [_jsonable(v) for v in x.tolist()]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return finite(x)
    if isinstance(x, Path):
        return str(x)
    return x


def _run_info(bag_dir: Path) -> dict[str, Any]:
    """scenario/controller/engine from the metrics.json fish-run leaves in the bag (if any)."""
    try:
        saved = json.loads((bag_dir / JSON_NAME).read_text())
    except (OSError, ValueError):
        return {}
    if not isinstance(saved, dict):
        return {}
    return {k: saved[k] for k in ("scenario", "controller", "engine") if k in saved}


def analyze_bag(
    bag_dir: str | Path,
    out_dir: str | Path | None = None,
    params: FishParams | str | Path | None = None,
) -> dict[str, Any]:
    """Analyse one bag: write the figures, ``metrics.json`` and ``report.html`` into ``out_dir``.

    Args:
        bag_dir: rosbag2 bag directory with topics of :mod:`fish_msgs_py.topics`.
        out_dir: output directory (created; existing files are overwritten); default
            ``bag_dir/analysis``.
        params: :class:`~fish_plant.params.FishParams`, a parameter YAML file, or None for the
            packaged one (fin limits, body length).

    Returns:
        The content of ``metrics.json``: every key of
        :func:`~fish_system.metrics.compute_metrics` (``missing`` extended by the figures'
        lines), plus ``figures`` (key -> ``file``, ``paper_figure``, ``title`` and what the
        figure measured), ``missing_topics``, ``notes``, ``topic_counts``, ``run``, ``bag``,
        ``out_dir``, ``report`` (HTML path), ``f_max_hz``, ``bias_max_rad``.

    Raises:
        AnalysisInputError: no such directory, not a readable bag, bad parameter file, or the
            output directory cannot be written; the message names the path.
    """
    bag_dir = Path(bag_dir)
    data = _read(bag_dir)
    fp = _load_params(params)
    out = Path(out_dir) if out_dir is not None else bag_dir / "analysis"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise AnalysisInputError(
            f"cannot create output directory {out}: {_one_line(exc)}"
        ) from exc
    data, notes = _usable(data)
    notes.extend(data.skipped)
    result: dict[str, Any] = compute_metrics(data, fp)
    missing: list[str] = list(result.get("missing", []))
    figures: dict[str, Any] = {}
    pngs: dict[str, bytes] = {}
    for spec in FIGURES:
        try:
            drawn = _BUILDERS[spec.key](data, fp)
        except Exception as exc:  # a figure must never take the report down with it
            drawn = _Drawn(
                None,
                missing=[
                    f"{spec.paper} {spec.title}: not drawn "
                    f"({type(exc).__name__}: {_one_line(exc)})"
                ],
            )
        missing.extend(line for line in drawn.missing if line not in missing)
        if drawn.fig is None:
            continue
        png = _png(drawn.fig)
        path = out / spec.file
        try:
            path.write_bytes(png)
        except OSError as exc:
            raise AnalysisInputError(f"cannot write {path}: {_one_line(exc)}") from exc
        pngs[spec.key] = png
        figures[spec.key] = {
            "file": spec.file,
            "paper_figure": spec.paper,
            "title": spec.title,
            **drawn.measured,
        }
    present = set(data.topics)
    result.update(
        {
            "missing": missing,
            "missing_topics": [s.name for s in T.ALL_TOPICS if s.name not in present],
            "notes": notes,
            "figures": figures,
            "f_max_hz": fp.f_max,
            "bias_max_rad": fp.bias_max,
            "topic_counts": dict(data.metadata.topic_counts),
            "run": _run_info(bag_dir),
            "bag": str(bag_dir),
            "out_dir": str(out),
            "report": str(out / HTML_NAME),
        }
    )
    report: dict[str, Any] = _jsonable(result)
    try:
        (out / JSON_NAME).write_text(json.dumps(report, indent=2, allow_nan=False))
        (out / HTML_NAME).write_text(_html(report, pngs), encoding="utf-8")
    except OSError as exc:
        raise AnalysisInputError(f"cannot write into {out}: {_one_line(exc)}") from exc
    return report


# --- HTML -------------------------------------------------------------------------------------
def _fmt(v: Any) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list) and all(isinstance(u, (int, float)) or u is None for u in v):
        return ", ".join(_fmt(u) for u in v)
    return str(v)


def _flatten(d: Mapping[str, Any], prefix: str = "") -> list[tuple[str, str]]:
    rows: list[tuple[str, str]] = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            rows.extend(_flatten(v, key + "."))
        else:
            rows.append((key, _fmt(v)))
    return rows


def _table(rows: list[tuple[str, str]], head: tuple[str, str] = ("quantity", "value")) -> str:
    body = "".join(f"<tr><td>{html.escape(k)}</td><td>{html.escape(v)}</td></tr>" for k, v in rows)
    return (
        f"<table><tr><th>{html.escape(head[0])}</th><th>{html.escape(head[1])}</th></tr>"
        f"{body}</table>"
    )


_CSS = """
body { font-family: sans-serif; max-width: 960px; margin: 1em auto; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.9em; }
td, th { border: 1px solid #ccc; padding: 2px 8px; text-align: left; }
td:last-child { font-family: monospace; }
figure { margin: 1.5em 0; } img { max-width: 100%; }
.missing li { color: #a40; } pre { background: #f4f4f4; padding: 0.5em; }
"""

_NOT_TABLED = {"missing", "missing_topics", "notes", "figures", "topic_counts", "run", "report"}


def _html(result: Mapping[str, Any], pngs: Mapping[str, bytes]) -> str:
    name = Path(result["bag"]).name or result["bag"]
    run = result.get("run") or {}
    run_line = ", ".join(f"{k} {v}" for k, v in run.items())
    summary = format_summary({**result, "missing": []})
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>fish-analyze: {html.escape(name)}</title><style>{_CSS}</style></head><body>",
        f"<h1>Bag analysis: {html.escape(name)}</h1>",
        f"<p>bag <code>{html.escape(result['bag'])}</code>"
        + (f"; {html.escape(run_line)}" if run_line else "")
        + f"; fin limits f_max = {result['f_max_hz']:g} Hz, bias_max = "
        f"{result['bias_max_rad']:.4g} rad</p>",
        f"<h2>Summary</h2><pre>{html.escape(summary)}</pre>",
        "<h2>Missing</h2>",
    ]
    if result["missing"]:
        parts.append(
            '<ul class="missing">'
            + "".join(f"<li>{html.escape(x)}</li>" for x in result["missing"])
            + "</ul>"
        )
    else:
        parts.append("<p>Nothing missing: every figure and metric could be computed.</p>")
    if result["missing_topics"]:
        parts.append(
            "<p>Topics absent from the bag: "
            + ", ".join(f"<code>{html.escape(x)}</code>" for x in result["missing_topics"])
            + "</p>"
        )
    if result["notes"]:
        parts.append(
            "<ul>" + "".join(f"<li>{html.escape(x)}</li>" for x in result["notes"]) + "</ul>"
        )
    parts.append("<h2>Metrics</h2>")
    parts.append(_table(_flatten({k: v for k, v in result.items() if k not in _NOT_TABLED})))
    parts.append("<h2>Figures</h2>")
    for spec in FIGURES:
        if spec.key not in pngs:
            continue
        measured = {
            k: v
            for k, v in result["figures"][spec.key].items()
            if k not in ("file", "paper_figure", "title")
        }
        b64 = base64.b64encode(pngs[spec.key]).decode("ascii")
        parts.append(
            f'<figure id="{spec.key}"><img src="data:image/png;base64,{b64}" '
            f'alt="{html.escape(spec.title)}"><figcaption><b>{html.escape(spec.paper)} '
            f"analogue: {html.escape(spec.title)}</b> ({html.escape(spec.file)})"
            f"{_table(_flatten(measured))}</figcaption></figure>"
        )
    parts.append("<h2>Topics</h2>")
    counts = result.get("topic_counts") or {}
    parts.append(_table([(k, str(v)) for k, v in counts.items()], ("topic", "messages")))
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
