"""`fish-run --engine core`: the closed loop in one Python loop, recorded as a rosbag2 bag."""

from __future__ import annotations

import gc
import json
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from fish_controller.registry import REGISTRY  # issue 11 hook
from fish_msgs_py import topics as T
from fish_plant.vec import floats
from fish_system.bag import BagRecorder
from fish_system.closed_loop import ClosedLoop, StepRecord
from fish_system.metrics import compute_metrics, fin_residual_rms, timing_metrics
from fish_system.model_check import model_watch_metrics  # issue 11 hook
from fish_system.ros_params import BAG_PARAMS_FILE, run_parameters, write_params_file


@contextmanager
def cyclic_gc_paused() -> Iterator[None]:
    """Python's cyclic garbage collector off for a block, as it was again after (also on error).

    The core loop allocates and frees a few hundred small objects per step and makes next to
    no reference cycles (20 to 80 objects of cyclic garbage in 3000 steps of ``sine`` and
    ``offshore``, counted by ``gc.collect()`` after a paused loop; reference counting frees
    everything else). The collector's passes over the run's growing list of kept messages
    cost about 2 % of the loop. Values are not affected.
    """
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


#: The eleven topics of a control step, in the order write_step gives their values.
STEP_TOPICS = (
    T.POSE,
    T.TWIST,
    T.REF_POSE,
    T.REF_TWIST,
    T.WRENCH,
    T.FIN,
    T.DIST_HAT,
    T.CURRENT_HAT,
    T.DIST_TRUE,
    T.CURRENT_TRUE,
    T.REF_PHASE,
)


def write_step(bag: BagRecorder, r: StepRecord) -> None:
    """The eleven topics of one control step (:data:`STEP_TOPICS`), all stamped r.t.

    And the servo's tail (/fish/fin/state) on the steps that measure it (``r.tail``), before
    the step's topics, as the plant node publishes it before its state.
    """
    if r.tail is not None:
        bag.write_vector3(T.TAIL_STATE, r.t, *r.tail)
    # the values as Python floats (the same values as the arrays' elements, cheaper to check
    # and to pack), three per topic
    ref_twist, v_f_hat, v_f_true = floats(r.ref_twist), floats(r.v_f_hat), floats(r.v_f_true)
    bag.write_planar_values(
        r.t,
        STEP_TOPICS,
        [
            *floats(r.eta),
            *floats(r.nu),
            *floats(r.ref_eta),
            ref_twist[0],
            0.0,
            ref_twist[1],
            *floats(r.tau),
            *floats(r.fin),
            *floats(r.d_hat),
            v_f_hat[0],
            v_f_hat[1],
            0.0,
            *floats(r.d_true),
            v_f_true[0],
            v_f_true[1],
            0.0,
            *floats(r.phase),
        ],
    )


def run_core(
    scenario: Any,
    out: Path,
    progress: bool = True,
    stream: Any = None,
    tap: Any = None,  # hook (issue 15): BagRecorder.tap, e.g. a LiveView's offer
) -> dict[str, Any]:
    """Run the scenario in-process, write the bag to ``out`` and return its metrics.

    ``tap`` (if given) gets every message written to the bag (``BagRecorder.tap``).
    """
    stream = stream or sys.stderr
    loop = ClosedLoop(scenario)
    n = loop.n_steps
    t_wall = time.perf_counter()
    tick = max(1, n // 10)
    residuals = []
    compute_times = np.empty(n)
    solve_times: list[float] = []
    stop: tuple[float, int, str] | None = None  # (t, phase, message) of an early end
    with BagRecorder(out, keep_messages=True) as bag, cyclic_gc_paused():
        bag.tap = tap  # hook (issue 15): the live view
        # the bag keeps the parameters a graph run of this scenario would start its nodes with:
        # those the loop's blocks were built from (run_parameters(scenario, lockstep=True))
        sections = loop.system.sections
        write_params_file(
            out / BAG_PARAMS_FILE,
            sections if sections is not None else run_parameters(scenario, lockstep=True),
        )
        for k in range(n):
            rec = loop.step()
            write_step(bag, rec)
            if rec.residual is not None:
                residuals.append(rec.residual)
            compute_times[k] = rec.compute_time
            if rec.solve_time is not None:
                solve_times.append(rec.solve_time)
            if rec.message:  # the divergence watch fired or acquisition failed: end here
                stop = (rec.t, int(rec.phase[0]), rec.message)
                compute_times = compute_times[: k + 1]
                break
            if progress and (k + 1) % tick == 0:
                print(
                    f"  sim t = {rec.t + loop.dt:6.2f} s / {scenario.duration:g} s",
                    file=stream,
                    flush=True,
                )
    wall = time.perf_counter() - t_wall
    bag_data = bag.data()  # what read_bag(out) returns, without parsing the file again
    metrics = compute_metrics(bag_data, loop.params)
    metrics["model_watch"] = (  # issue 11 hook (an open-loop programme has no model watch)
        {"fired_at_s": None, "message": "not run: open-loop programme", "peak": None}
        if REGISTRY[loop.controller].open_loop
        else model_watch_metrics(bag_data, loop.params)
    )
    metrics["engine"] = "core"
    metrics["controller"] = loop.controller
    metrics["scenario"] = scenario.name
    if residuals:
        metrics["fin_residual_rms"] = fin_residual_rms(residuals)
    metrics.update(timing_metrics(compute_times, solve_times, 1.0 / float(scenario.control_rate)))
    if stop is not None:
        metrics["stopped"] = {"t_s": stop[0], "phase": stop[1], "message": stop[2]}
    metrics["wall_time_s"] = wall
    metrics["real_time_factor"] = scenario.duration / wall if wall > 0 else None
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    return metrics
