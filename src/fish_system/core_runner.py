"""`fish-run --engine core`: the closed loop in one Python loop, recorded as a rosbag2 bag."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from fish_msgs_py import topics as T
from fish_system.bag import BagRecorder, read_bag
from fish_system.closed_loop import ClosedLoop, StepRecord
from fish_system.metrics import compute_metrics, fin_residual_rms, timing_metrics
from fish_system.ros_params import BAG_PARAMS_FILE, run_parameters, write_params_file


def write_step(bag: BagRecorder, r: StepRecord) -> None:
    """The ten topics of one control step, all stamped r.t."""
    t = r.t
    bag.write_pose(T.POSE, t, r.eta[0], r.eta[1], r.eta[2])
    bag.write_twist(T.TWIST, t, r.nu[0], r.nu[1], r.nu[2])
    bag.write_pose(T.REF_POSE, t, r.ref_eta[0], r.ref_eta[1], r.ref_eta[2])
    bag.write_twist(T.REF_TWIST, t, r.ref_twist[0], 0.0, r.ref_twist[1])
    bag.write_wrench(T.WRENCH, t, r.tau[0], r.tau[1], r.tau[2])
    bag.write_vector3(T.FIN, t, r.fin[0], r.fin[1], r.fin[2])
    bag.write_wrench(T.DIST_HAT, t, r.d_hat[0], r.d_hat[1], r.d_hat[2])
    bag.write_twist(T.CURRENT_HAT, t, r.v_f_hat[0], r.v_f_hat[1], 0.0)
    bag.write_wrench(T.DIST_TRUE, t, r.d_true[0], r.d_true[1], r.d_true[2])
    bag.write_twist(T.CURRENT_TRUE, t, r.v_f_true[0], r.v_f_true[1], 0.0)


def run_core(
    scenario: Any, out: Path, progress: bool = True, stream: Any = None
) -> dict[str, Any]:
    """Run the scenario in-process, write the bag to ``out`` and return its metrics."""
    stream = stream or sys.stderr
    loop = ClosedLoop(scenario)
    n = loop.n_steps
    t_wall = time.perf_counter()
    tick = max(1, n // 10)
    residuals = []
    compute_times = np.empty(n)
    solve_times: list[float] = []
    with BagRecorder(out) as bag:
        # the bag keeps the parameters a graph run of this scenario would start its nodes with
        write_params_file(out / BAG_PARAMS_FILE, run_parameters(scenario, lockstep=True))
        for k in range(n):
            rec = loop.step()
            write_step(bag, rec)
            if rec.residual is not None:
                residuals.append(rec.residual)
            compute_times[k] = rec.compute_time
            if rec.solve_time is not None:
                solve_times.append(rec.solve_time)
            if progress and (k + 1) % tick == 0:
                print(
                    f"  sim t = {rec.t + loop.dt:6.2f} s / {scenario.duration:g} s",
                    file=stream,
                    flush=True,
                )
    wall = time.perf_counter() - t_wall
    metrics = compute_metrics(read_bag(out), loop.params)
    metrics["engine"] = "core"
    metrics["controller"] = loop.controller
    metrics["scenario"] = scenario.name
    if residuals:
        metrics["fin_residual_rms"] = fin_residual_rms(residuals)
    metrics.update(timing_metrics(compute_times, solve_times, 1.0 / float(scenario.control_rate)))
    metrics["wall_time_s"] = wall
    metrics["real_time_factor"] = scenario.duration / wall if wall > 0 else None
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    return metrics
