"""Tuning sweep of the baseline controllers, on the ``tuning`` scenario only.

  python -m fish_system.tuning [--kinds pid,dob_pid,smc,dob_smc,dob_mpc]
         [--passes 6] [--workers 2] [--out FILE.md]

Every baseline starts from the paper's gains (Section 4) and is then improved in good faith by
the same procedure; the result is the default gains in fish_controller.baselines / .mpc, and
the printed table is the one in docs/baselines.md.

1. ``paper``: the paper's gains as they are, read per unit inertia (tau = M (...), so the
   PID's Kp 19.08 1/s^2 gives m11 Kp = 77 N/m here), the SMC's surface and reaching gains
   c1 = 1.25, h = 15, c2 = 1.06 on both axes, the MPC's K0, Kk, Nc, Np, rho.
2. ``scale``: the references are the paper's flown about 15x slower (NOTES.md "Speeds": the
   paper's sine needs 1.0-1.41 m/s, ours 0.07-0.08 m/s), so the paper's gains are tried
   time-scaled by lambda in {1, 2, 4, 8, 15, 30}: a gain of unit 1/s^n is divided by
   lambda^n (PID: Kp / lambda^2, Ki / lambda^3, Kd / lambda; SMC: lambda and h / lambda, the
   switching gain / lambda^2). For the MPC, whose weights have no time unit, the input
   weights Kk are scaled by 10^-m instead (m = 0..5).
3. ``pass N``: coordinate descent, one gain at a time over a grid around its current value
   (x 1/8, 1/4, 1/2, 2, 4, 8, and x 0 for the gains that may vanish; the MPC's weights
   x 0, 0.1, 0.3, 3, 10 (0 only for the integral weight q_int); the MPC's step h in
   {0.05, 0.1, 0.2, 0.3, 0.5} s; both values of a switch, the MPC's drift model (the shared
   current estimate, issue 10) included),
   keeping the best candidate if it lowers the cost; up to ``--passes`` passes (6), stopping
   early after a pass without improvement.

Cost: the steady-state RMS tracking error (t >= 5 s, metrics.STEADY_FROM) of the tuning
scenario run for TUNING_DURATION = 90 s instead of its 80 s; a run that raises (NaN, refused
input) costs inf. Runs are deterministic (seeded), so a gain is kept for any strict
improvement. Why long: in 40 s the tuning path never bends more than 0.30 1/m and a lateral
loop slower than ~40 s cannot show its drift under the cross current. A first sweep on the
40 s run chose a 3 s MPC horizon and a 2.8 m SMC lookahead, both of which drift off the path
when run longer (tuning scenario, 150 s: MPC 1128 mm, SMC 180 mm RMS) and on all three scored
paths (docs/baselines.md). Why 90 s and no longer (2026-12-18, eighth session): the earlier
sweeps ran 150 s, but since the manoeuvring-envelope check of issue 9 the tuning path is
refused from t = 94.2 s of its clock (turn demand 0.02076 rad/s against the envelope's
0.02072 rad/s at 0.054 m/s through the 0.012 m/s current), so every 150 s candidate cost inf
and a sweep kept its start unchanged. 90 s is the longest whole ten seconds the check
accepts; with the acquisition start (about 20 s) it flies about 70 s of the path's clock.
``tune`` checks the scenario once before the sweep and raises the refusal
(:func:`check_tuning_run`) instead of sweeping over infinite costs.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections.abc import Mapping
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from fish_controller.baselines import PAPER_PID
from fish_controller.registry import default_gains
from fish_system.closed_loop import ClosedLoop, build_system
from fish_system.metrics import STEADY_FROM
from fish_system.scenario import load_scenario

TUNING_SCENARIO = "tuning"
TUNING_DURATION = 90.0  # s, see the module docstring (the envelope refuses the path from 94.2 s)
TIME_SCALES = (1.0, 2.0, 4.0, 8.0, 15.0, 30.0)
MPC_INPUT_SCALES = (1.0, 0.1, 0.01, 1e-3, 1e-4, 1e-5)

#: Gains that may be switched off (0 is on their grid). The SMC's switching gains are not among
#: them: without the switching term it would no longer be a sliding-mode controller.
OPTIONAL = {"ki_x", "ki_psi", "kd_x", "k_iy", "q_int"}
#: Grid factors of the MPC's weights (they act through ratios, so a coarser, wider grid).
MPC_FACTORS = (0.1, 0.3, 3.0, 10.0)
#: Gains swept per family, in order (the others keep their defaults).
SWEPT = {
    "pid": (
        "kp_x",
        "kd_x",
        "ki_x",
        "kp_psi",
        "kd_psi",
        "ki_psi",
        "lookahead",
        "k_iy",
        "crab_feedforward",
        "model_feedforward",
    ),
    "smc": (
        "lambda_x",
        "h_x",
        "k_x",
        "lambda_psi",
        "h_psi",
        "k_psi",
        "lookahead",
        "crab_feedforward",
    ),
    "mpc": ("dt_pred", "drift_model", "r_x", "r_psi", "q_psi", "q_int", "crab_feedforward"),
}
#: Absolute grid for a gain whose current value is 0.
ZERO_START = {
    "k_iy": (0.02, 0.05, 0.1, 0.2),
    "ki_x": (0.001, 0.003, 0.01, 0.03),
    "ki_psi": (0.01, 0.03, 0.1, 0.3),
    "kd_x": (0.1, 0.3, 1.0),
    "q_int": (0.003, 0.01, 0.03, 0.1, 0.3),
}
#: Grid of the MPC's prediction step [s] (Np = 60 of them: 3 s .. 30 s of horizon).
DT_PRED_GRID = (0.05, 0.1, 0.2, 0.3, 0.5)


def family(kind: str) -> str:
    """The gain family of a controller kind: ``dob_smc`` -> ``smc``, ``dob_mpc`` -> ``mpc``."""
    return "mpc" if kind == "dob_mpc" else kind.removeprefix("dob_")


def paper_start(kind: str) -> dict[str, Any]:
    """The paper's gains (Section 4) in this project's gain names."""
    fam = family(kind)
    if fam == "pid":
        kp, ki, kd = PAPER_PID["kp"], PAPER_PID["ki"], PAPER_PID["kd"]
        return {
            "kp_x": kp,
            "ki_x": ki,
            "kd_x": kd,
            "kp_psi": kp,
            "ki_psi": ki,
            "kd_psi": kd,
            "lookahead": 0.35,
            "k_iy": 0.0,
            "crab_feedforward": False,
            "model_feedforward": False,
        }
    if fam == "smc":
        c1, h, c2 = 1.25, 15.0, 1.06  # paper Section 4
        return {
            "lambda_x": c1,
            "h_x": h,
            "k_x": c2,
            "lambda_psi": c1,
            "h_psi": h,
            "k_psi": c2,
            "lookahead": 0.35,
            "crab_feedforward": False,
        }
    return {
        "q_x": 2.0,
        "q_y": 2.0,
        "q_psi": 2.0,
        "r_x": 10.0,
        "r_psi": 10.0,
        "rho": 10.0,
        "n_c": 30,
        "n_p": 60,
        "dt_pred": 0.1,
        "crab_feedforward": False,
        "q_int": 0.0,
        "drift_model": True,
    }  # offset-free drift: the shared current estimate (the guidance's, issue 10)


def time_scaled(kind: str, start: Mapping[str, Any], lam: float) -> dict[str, Any]:
    """Stage 2 candidates: the paper's gains time-scaled by lam (MPC: input weights x lam)."""
    g = dict(start)
    fam = family(kind)
    if fam == "pid":
        for axis in ("x", "psi"):
            g[f"kp_{axis}"] = start[f"kp_{axis}"] / lam**2
            g[f"ki_{axis}"] = start[f"ki_{axis}"] / lam**3
            g[f"kd_{axis}"] = start[f"kd_{axis}"] / lam
    elif fam == "smc":
        for axis in ("x", "psi"):
            g[f"lambda_{axis}"] = start[f"lambda_{axis}"] / lam
            g[f"h_{axis}"] = start[f"h_{axis}"] / lam
            g[f"k_{axis}"] = start[f"k_{axis}"] / lam**2
    else:
        g["r_x"] = start["r_x"] * lam
        g["r_psi"] = start["r_psi"] * lam
    return g


def evaluate(kind: str, gains: Mapping[str, Any], duration: float | None = None) -> dict[str, Any]:
    """One tuning run (no bag): steady RMS / max tracking error, or inf if it fails."""
    t0 = time.perf_counter()
    scenario = load_scenario(TUNING_SCENARIO).with_overrides(
        duration=TUNING_DURATION if duration is None else duration,
        controller=kind,
        gains=dict(gains),
    )
    out: dict[str, Any] = {"kind": kind, "gains": dict(gains)}
    try:
        loop = ClosedLoop(scenario)
        n = loop.n_steps
        t = np.empty(n)
        err = np.empty(n)
        for k in range(n):
            r = loop.step()
            t[k] = r.t
            err[k] = math.hypot(r.eta[0] - r.ref_eta[0], r.eta[1] - r.ref_eta[1])
        w = t >= STEADY_FROM
        out["rms"] = float(np.sqrt(np.mean(err[w] ** 2)))
        out["max"] = float(np.max(err[w]))
        out["error"] = None
    except (ValueError, FloatingPointError) as exc:  # FishConfigError, NonFiniteError, ...
        out["rms"] = out["max"] = math.inf
        out["error"] = f"{type(exc).__name__}: {exc}"
    if not math.isfinite(out["rms"]):
        out["rms"] = out["max"] = math.inf
    out["wall_s"] = time.perf_counter() - t0
    return out


def check_tuning_run(kind: str, duration: float | None = None) -> None:
    """Raise if the tuning scenario of ``duration`` cannot be flown at all.

    A refusal of the scenario itself (the trajectory outside the fish's envelope, a bad
    duration) would otherwise cost every candidate inf, and the sweep would end at its start
    without saying why.

    Raises:
        InfeasibleTrajectoryError: the reference leaves the envelope within ``duration``.
        FishConfigError: a bad kind or duration.
    """
    scenario = load_scenario(TUNING_SCENARIO).with_overrides(
        duration=TUNING_DURATION if duration is None else duration,
        controller=kind,
    )
    build_system(scenario)


def _run_many(
    pool: ProcessPoolExecutor | None,
    kind: str,
    cands: list[dict[str, Any]],
    duration: float | None,
) -> list[dict[str, Any]]:
    if pool is None:
        return [evaluate(kind, c, duration) for c in cands]
    futures = [pool.submit(evaluate, kind, c, duration) for c in cands]
    return [f.result() for f in futures]


def grid(name: str, value: Any) -> list[Any]:
    """Candidate values of one gain around its current value."""
    if isinstance(value, bool):
        return [not value]
    if name == "dt_pred":
        return [v for v in DT_PRED_GRID if not math.isclose(v, value)]
    if value == 0.0:
        return list(ZERO_START.get(name, ()))
    if name in ("r_x", "r_psi", "q_psi", "q_int"):
        return [value * f for f in ((0.0, *MPC_FACTORS) if name in OPTIONAL else MPC_FACTORS)]
    factors: tuple[float, ...] = (0.125, 0.25, 0.5, 2.0, 4.0, 8.0)
    if name in OPTIONAL:
        factors = (0.0, *factors)
    return [value * f for f in factors]


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def tune(
    kind: str,
    passes: int = 6,
    workers: int = 2,
    duration: float | None = None,
    stream: Any = None,
    from_defaults: bool = False,
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Run the sweep for one kind; return (best gains, table rows).

    ``from_defaults`` resumes a sweep: it starts from the kind's current defaults (the last
    sweep's result) and skips the paper and time-scale stages.

    Raises:
        InfeasibleTrajectoryError: the tuning scenario itself is refused (check_tuning_run).
    """
    stream = stream or sys.stdout
    check_tuning_run(kind, duration)
    rows: list[dict[str, Any]] = []
    pool = ProcessPoolExecutor(max_workers=workers) if workers > 1 else None

    def log(stage: str, what: str, res: dict[str, Any], kept: bool) -> None:
        row = {
            "kind": kind,
            "stage": stage,
            "change": what,
            "rms_mm": 1e3 * res["rms"],
            "max_mm": 1e3 * res["max"],
            "kept": kept,
            "error": res.get("error"),
        }
        rows.append(row)
        print(
            f"{kind:8s} {stage:8s} {what:34s} rms {row['rms_mm']:8.2f} mm  max "
            f"{row['max_mm']:8.2f} mm {'<- kept' if kept else ''}"
            + (f"  [{res['error'][:60]}]" if res.get("error") else ""),
            file=stream,
            flush=True,
        )

    try:
        start = paper_start(kind)
        if from_defaults:
            defaults = dataclasses.asdict(default_gains(kind))
            start = {k: defaults[k] for k in start}
        best = (
            evaluate(kind, start, duration)
            if pool is None
            else _run_many(pool, kind, [start], duration)[0]
        )
        log(
            "defaults" if from_defaults else "paper",
            "current defaults" if from_defaults else "paper's gains (Section 4)",
            best,
            True,
        )
        best_gains = dict(start)
        scales = (
            ()
            if from_defaults
            else (MPC_INPUT_SCALES if family(kind) == "mpc" else TIME_SCALES)[1:]
        )
        cands = [time_scaled(kind, start, s) for s in scales]
        for s, res in zip(scales, _run_many(pool, kind, cands, duration)):
            kept = res["rms"] < best["rms"]
            label = f"Kk x {s:g}" if family(kind) == "mpc" else f"time scale lambda = {s:g}"
            if kept:
                best, best_gains = res, dict(res["gains"])
            log("scale", label, res, kept)
        for n in range(1, passes + 1):
            improved = False
            for name in SWEPT[family(kind)]:
                values = grid(name, best_gains[name])
                cands = [{**best_gains, name: v} for v in values]
                results = _run_many(pool, kind, cands, duration)
                winner = min(results, key=lambda r: (r["rms"], r["max"]))
                for v, res in zip(values, results):
                    kept = res is winner and res["rms"] < best["rms"]
                    log(f"pass {n}", f"{name} = {_fmt(v)}", res, kept)
                if winner["rms"] < best["rms"]:
                    best, best_gains = winner, dict(winner["gains"])
                    improved = True
            if not improved:
                break
    finally:
        if pool is not None:
            pool.shutdown()
    print(
        f"{kind:8s} best: rms {1e3 * best['rms']:.2f} mm, max {1e3 * best['max']:.2f} mm, "
        f"gains {{{', '.join(f'{k}: {_fmt(v)}' for k, v in best_gains.items())}}}",
        file=stream,
        flush=True,
    )
    return best_gains, rows


def markdown(results: Mapping[str, tuple[dict[str, Any], list[dict[str, Any]]]]) -> str:
    """The sweep tables and the chosen gains as Markdown."""
    lines = []
    for kind, (gains, rows) in results.items():
        lines += [
            f"### {kind}",
            "",
            "| stage | change | RMS [mm] | max [mm] | kept |",
            "|---|---|---:|---:|:-:|",
        ]
        for r in rows:
            lines.append(
                f"| {r['stage']} | {r['change']} | {r['rms_mm']:.2f} | "
                f"{r['max_mm']:.2f} | {'yes' if r['kept'] else ''} |"
            )
        defaults = dataclasses.asdict(default_gains(kind))
        lines += [
            "",
            "chosen: " + ", ".join(f"{k} = {_fmt(v)}" for k, v in gains.items() if k in defaults),
            "",
        ]
    return "\n".join(lines)
