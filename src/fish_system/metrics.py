"""Run metrics computed from a bag (core run, node-graph run or the real fish alike).

Every figure is computed from the recorded topics of ``fish_msgs_py``; a topic that is absent
(the truth topics on the real fish) makes the metrics that need it ``None`` and adds a line to
``missing``, never an exception.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fish_msgs_py import topics as T

#: Window of the steady-state metrics (issue #2: t >= 5 s) and of the observer error (t >= 3 s).
STEADY_FROM = 5.0
OBSERVER_FROM = 3.0
#: Start of the late window [s]: after the catch-up from the paper's v0 = 0.05 m/s behind a
#: 0.08 m/s reference (docs/design.md), so its RMS shows the tracking, not the catch-up.
LATE_FROM = 20.0
#: A tracking error below this counts as settled (the paper's 2.2 % of 0.45 m).
SETTLED_ERROR = 0.0099


def _aligned(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> tuple[np.ndarray, ...]:
    """Indices of a and b with equal stamps (every message of a step shares its stamp)."""
    ta = np.round(a["t"] * 1e6).astype(np.int64)
    tb = np.round(b["t"] * 1e6).astype(np.int64)
    common, ia, ib = np.intersect1d(ta, tb, return_indices=True)
    return common / 1e6, ia, ib


def compute_metrics(data: Any, fish_params: Any | None = None) -> dict[str, Any]:
    """Metrics of one run from a ``BagData``; ``fish_params`` gives the fin limits."""
    out: dict[str, Any] = {"missing": []}
    f_max = fish_params.f_max if fish_params is not None else 3.3
    b_max = fish_params.bias_max if fish_params is not None else math.pi / 4
    has = data.has
    if has(T.POSE.name) and has(T.REF_POSE.name):
        pose, ref = data[T.POSE.name], data[T.REF_POSE.name]
        t, ia, ib = _aligned(pose, ref)
        err = np.hypot(pose["x"][ia] - ref["x"][ib], pose["y"][ia] - ref["y"][ib])
        steady = t >= STEADY_FROM
        out["duration_s"] = float(t[-1] - t[0]) if len(t) else 0.0
        if np.any(steady):
            out["tracking_rms_m"] = float(np.sqrt(np.mean(err[steady] ** 2)))
            out["tracking_max_m"] = float(np.max(err[steady]))
        else:
            out["tracking_rms_m"] = out["tracking_max_m"] = None
        late = t >= LATE_FROM
        out["tracking_rms_late_m"] = (
            float(np.sqrt(np.mean(err[late] ** 2))) if np.any(late) else None
        )
        out["tracking_final_m"] = float(err[-1]) if len(err) else None
        above = np.nonzero(err > SETTLED_ERROR)[0]
        if len(err) == 0:
            out["settling_time_s"] = None
        elif len(above) == 0:
            out["settling_time_s"] = float(t[0])
        elif above[-1] == len(err) - 1:
            out["settling_time_s"] = None  # never settled
        else:
            out["settling_time_s"] = float(t[above[-1] + 1])
    else:
        out["missing"].append("tracking error: needs /fish/state/pose and /fish/reference/pose")
    if has(T.DIST_HAT.name) and has(T.DIST_TRUE.name):
        dh, dt_ = data[T.DIST_HAT.name], data[T.DIST_TRUE.name]
        t, ia, ib = _aligned(dh, dt_)
        w = t >= OBSERVER_FROM
        per_axis = {}
        for axis in ("fx", "fy", "tz"):
            truth = dt_[axis][ib]
            amp = float(np.max(np.abs(truth))) if len(truth) else 0.0
            rms = float(np.sqrt(np.mean((dh[axis][ia][w] - truth[w]) ** 2))) if np.any(w) else None
            per_axis[axis] = {
                "rms_error": rms,
                "amplitude": amp,
                "rms_error_over_amplitude": (rms / amp) if (rms is not None and amp > 0) else None,
            }
        out["observer"] = per_axis
    else:
        out["missing"].append(
            "observer error: needs /fish/observer/disturbance and /fish/truth/disturbance"
        )
    if has(T.CURRENT_HAT.name) and has(T.CURRENT_TRUE.name):
        ch, ct = data[T.CURRENT_HAT.name], data[T.CURRENT_TRUE.name]
        t, ia, ib = _aligned(ch, ct)
        w = t >= STEADY_FROM
        err = np.hypot(ch["vx"][ia] - ct["vx"][ib], ch["vy"][ia] - ct["vy"][ib])
        mag = np.hypot(ct["vx"][ib], ct["vy"][ib])
        if np.any(w) and np.max(mag[w]) > 0.0:
            out["current_max_rel_error"] = float(np.max(err[w] / np.maximum(mag[w], 1e-12)))
            out["current_rms_error_mps"] = float(np.sqrt(np.mean(err[w] ** 2)))
        else:
            out["current_max_rel_error"] = None
            out["current_rms_error_mps"] = (
                float(np.sqrt(np.mean(err[w] ** 2))) if np.any(w) else None
            )
    else:
        out["missing"].append(
            "current error: needs /fish/observer/current and /fish/truth/current"
        )
    if has(T.FIN.name):
        fin = data[T.FIN.name]
        f, b = fin["x"], fin["y"]
        finite = bool(np.all(np.isfinite(f)) and np.all(np.isfinite(b)))
        out["fin_within_limits"] = bool(
            finite
            and np.all(f >= -1e-9)
            and np.all(f <= f_max + 1e-9)
            and np.all(np.abs(b) <= b_max + 1e-9)
        )
        out["freq_saturated_fraction"] = float(np.mean(f >= f_max - 1e-9))
        out["bias_saturated_fraction"] = float(np.mean(np.abs(b) >= b_max - 1e-9))
        db = np.diff(b)
        sign = np.sign(db[np.abs(db) > 1e-6])
        reversals = int(np.sum(sign[1:] != sign[:-1])) if len(sign) > 1 else 0
        dur = float(fin["t"][-1] - fin["t"][0]) if len(fin["t"]) > 1 else 0.0
        out["bias_reversals_per_s"] = reversals / dur if dur > 0 else None
        out["mean_freq_hz"] = float(np.mean(f))
    else:
        out["missing"].append("fin metrics: needs /fish/fin/command")
    if has(T.WRENCH.name):
        w_ = data[T.WRENCH.name]
        t = w_["t"]
        if len(t) > 1:
            dt = float(np.median(np.diff(t)))
            out["control_effort"] = float(np.sum(w_["fx"] ** 2 + w_["fy"] ** 2) * dt)
    return out


def format_summary(m: dict[str, Any]) -> str:
    """A few lines for the terminal."""

    def mm(v: float | None) -> str:
        return "n/a" if v is None else f"{v * 1000:.2f} mm"

    lines = [
        f"tracking error (t >= {STEADY_FROM:g} s): RMS {mm(m.get('tracking_rms_m'))}, "
        f"max {mm(m.get('tracking_max_m'))}, final {mm(m.get('tracking_final_m'))}",
    ]
    st = m.get("settling_time_s")
    lines.append(
        f"settled below {SETTLED_ERROR * 1000:.1f} mm from: "
        + ("never" if st is None else f"{st:.2f} s")
    )
    obs = m.get("observer")
    if obs:
        parts = []
        for axis, v in obs.items():
            r = v.get("rms_error_over_amplitude")
            parts.append(f"{axis} {'n/a' if r is None else f'{100 * r:.1f} %'}")
        lines.append(
            f"observer RMS error / amplitude (t >= {OBSERVER_FROM:g} s): " + ", ".join(parts)
        )
    if "current_max_rel_error" in m:
        c = m["current_max_rel_error"]
        lines.append(
            "current estimate max error (t >= 5 s): "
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
