"""The model watch over a recorded bag (issue 11): the core engine's metrics entry.

Runs :class:`fish_controller.model_watch.ModelWatch` over the bag's disturbance estimate, fin
command and measured velocity (for the yaw drag error), counting the fin saturation only while
the reference clock runs (issue 9's /fish/reference/phase). The graph runs the same watch in
the controller node and reports it on /diagnostics.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fish_controller.acquisition import PHASE_TRACKING
from fish_controller.model_watch import ModelWatchConfig, ModelWatchState, run_model_watch
from fish_msgs_py import topics as T
from fish_plant.params import FishParams
from fish_system.bag import BagData


def watch_bag(
    bag: BagData, params: FishParams, config: ModelWatchConfig | None = None
) -> ModelWatchState | None:
    """The watch's final state over ``bag`` (None if it lacks the estimate or the command)."""
    if not (bag.has(T.DIST_HAT.name) and bag.has(T.FIN.name)):
        return None
    dh, fin = bag[T.DIST_HAT.name], bag[T.FIN.name]
    n = min(len(dh["t"]), len(fin["t"]))
    if n < 2:
        return None
    d_hat = np.column_stack([dh["fx"][:n], dh["fy"][:n], dh["tz"][:n]])
    cmd = np.column_stack([fin["x"][:n], fin["y"][:n]])
    nu = None  # the measured velocity at the estimate's samples, for the yaw drag error
    if bag.has(T.TWIST.name) and len(bag[T.TWIST.name]["t"]) > 1:
        tw = bag[T.TWIST.name]
        ts = fin["t"][:n]
        nu = np.column_stack([np.interp(ts, tw["t"], tw[c]) for c in ("vx", "vy", "wz")])
    tracking = None
    if bag.has(T.REF_PHASE.name):
        ph = bag[T.REF_PHASE.name]["x"]
        tracking = np.zeros(n, dtype=bool)
        m = min(n, len(ph))
        tracking[:m] = np.round(ph[:m]) == PHASE_TRACKING
    return run_model_watch(params, fin["t"][:n], d_hat, cmd, config, tracking, nu)


def model_watch_metrics(bag: BagData, params: FishParams) -> dict[str, Any]:
    """``metrics.json``'s ``model_watch`` entry: fired at [s] (or None), message, peaks."""
    state = watch_bag(bag, params)
    if state is None:
        return {"fired_at_s": None, "message": "", "peak": None}
    return {
        "fired_at_s": state.fired_at,
        "message": state.message,
        "peak": {
            "surge_estimate": state.peak[0],
            "yaw_estimate": state.peak[1],
            "fin_saturation": state.peak[2],
            "yaw_drag_error": state.peak[3],  # |kappa_psi| (fish_controller.model_watch)
            "bias_swings_in_window": state.peak_swings,  # full swings within swing_window
        },
    }


__all__ = ["model_watch_metrics", "watch_bag"]
