"""`python -m launch_scripts.observer_decomposition [--scenario NAME]`: isolate the NDO's error.

Runs one DOB-ASMC run the way ``fish-compare`` does (internal-model observer, acquisition
start, 60 s, core engine) and decomposes the observer's error RMS(d_hat - d) / max |d| over
t >= 10 s (surge / sway / yaw) on it; docs/design.md 5a ("The offshore error, isolated")
quotes its output. The observer is linear, so the recorded run's inputs can be replayed
through the same observer (same frequencies, bandwidth, delay advance) with other models:

* ``closed loop``: the run's own estimate (as in ``metrics.json``, key ``observer_late``;
  with ``--fin-phase`` the run's observer uses the tail-phase fin, docs/design.md 5a);
* ``injected d alone``: the observer's response to the truth through an exact model (the
  error its frequencies and bandwidth leave);
* ``exact fin, moving average`` / ``exact fin, averaged increments``: the plant's own
  instantaneous fin wrench (Eq 43 at the plant's phase) and the damping B(v) v of the raw
  velocity, both beat-averaged, with the velocity measured by its moving average (the observer
  before 2026-12-18) or by its averaged increments (``IncrementAverage``, the shipped one);
* ``map + recoil ripple`` / ``map + Fx, Fy ripple``: the shipped model (identified fin map,
  B(v) v at the averaged velocity) plus one part of the Lighthill wrench's ripple (Eq 43 minus
  its cycle average) at the plant's phase.

It also prints the frequency command's RMS per band and how often the beat is below 1 Hz.
The plant and the disturbances are the scenario's, unchanged.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable

import numpy as np
from scipy import signal

from fish_msgs_py.errors import FishConfigError, InfeasibleTrajectoryError
from fish_observer.internal_model import InternalModelObserver
from fish_plant.filters import IncrementAverage, TailBeatFilter
from fish_plant.fin import lighthill_wrench, mean_fin_wrench
from fish_system.closed_loop import ClosedLoop
from fish_system.comparison import build_jobs, with_observer, with_start
from fish_system.metrics import OBSERVER_LATE_FROM
from fish_system.scenario import load_scenario

Array = np.ndarray
#: Bands of the frequency command [rad/s] (the chop of offshore.yaml is at 5.2 rad/s).
BANDS = ((0.0, 0.45), (0.45, 1.5), (1.5, 4.0), (4.0, 7.0), (7.0, 25.0))


def record(name: str, fin_phase: bool | None = None) -> tuple[ClosedLoop, dict[str, Array]]:
    """Run the scenario as fish-compare's DOB-ASMC row and keep what the observer saw.

    ``fin_phase`` True: the run as ``fish-compare --fin-phase`` makes it.
    """
    base = with_start(with_observer(load_scenario(name), "internal_model", fin_phase), "acquire")
    job = build_jobs(["dob_asmc"], [base], 60.0, None, ablations=False)[0]
    loop = ClosedLoop(job.scenario)
    p = loop.params
    rows: dict[str, list[Array]] = {k: [] for k in ("t", "dh", "d", "nu", "cmd", "fin", "phi")}
    for _ in range(loop.n_steps):
        st = loop.system.plant.state
        w = 2.0 * math.pi * st.freq
        s_phi = math.sin(float(st.x[6]))
        fin = lighthill_wrench(p, st.bias + p.delta_a * s_phi, -p.delta_a * w * w * s_phi)
        cmd = loop.fin_prev
        rec = loop.step()
        for key, value in (
            ("t", [rec.t]),
            ("dh", rec.d_hat),
            ("d", rec.d_true),
            ("nu", rec.nu),
            ("cmd", cmd),
            ("fin", fin),
            ("phi", [float(st.x[6]), st.freq]),
        ):
            rows[key].append(np.asarray(value, dtype=float))
        if rec.message:
            print(f"run ended early at {rec.t:.2f} s: {rec.message}")
            break
    return loop, {k: np.array(v) for k, v in rows.items()}


def averaged(x: Array, freq: Array, rate: float) -> Array:
    """The one-beat moving average the observer applies (window from the command)."""
    flt = TailBeatFilter(x.shape[1], rate)
    return np.array([flt.step(s, float(f)) for s, f in zip(x, freq)])


def increments(x: Array, freq: Array, rate: float) -> Array:
    """The sum of the averaged increments (``IncrementAverage``)."""
    flt = IncrementAverage(x.shape[1], rate)
    return np.array([flt.step(s, float(f)) for s, f in zip(x, freq)])


def replay(loop: ClosedLoop, y: Array, u: Array, delay: Array) -> Array:
    """The observer of the run (frequencies, bandwidth) on measurement y and model input u."""
    obs = loop.system.observer
    im = InternalModelObserver(obs.im.model, obs.config.frequencies, obs.config.bandwidth, obs.dt)
    st = im.initial_state()
    zero = np.zeros(3)
    out = []
    for yk, uk, dk in zip(y, u, delay):
        st, d_hat = im.step(st, yk, uk, float(dk), damping_nu=zero)  # u holds B(v) v
        out.append(d_hat)
    return np.array(out)


def main(argv: list[str] | None = None) -> int:
    """Record the run, print the decomposition table and the command's spectrum."""
    ap = argparse.ArgumentParser(
        prog="python -m launch_scripts.observer_decomposition", description=__doc__
    )
    ap.add_argument("--scenario", default="offshore", help="shipped name or YAML file")
    ap.add_argument(
        "--fin-phase", action="store_true", help="the run as fish-compare --fin-phase makes it"
    )
    args = ap.parse_args(argv)
    try:
        loop, r = record(args.scenario, True if args.fin_phase else None)
    except (FishConfigError, InfeasibleTrajectoryError) as exc:
        print(f"observer_decomposition: error: {exc}", file=sys.stderr)
        return 2
    p, obs, rate = loop.params, loop.system.observer, loop.system.rate
    t, d, nu, cmd = r["t"][:, 0], r["d"], r["nu"], r["cmd"]
    f = cmd[:, 0]
    model = obs.im.model
    # the delay the block advances the oscillators by: half a window at the lagged command
    lag, fl, delay = obs.filter.freq_lag, 0.0, []
    for fk in f:
        fl += obs.dt / (lag + obs.dt) * (fk - fl)
        delay.append(obs.average_delay(fl))
    dl = np.array(delay)
    bv = np.array([model.b_times_v(v) for v in nu])
    nu_avg = averaged(nu, f, rate)
    b_at_avg = np.array([model.b_times_v(v) for v in nu_avg])
    fmap = np.array([obs.fin_wrench(float(c[0]), float(c[1])) for c in cmd])
    mean = np.array([mean_fin_wrench(p, float(c[0]), float(c[1])) for c in cmd])
    ripple = r["fin"] - mean
    recoil = np.zeros_like(ripple)
    w_servo = 2.0 * math.pi * r["phi"][:, 1]
    # -K_t m_t L^3 / 3 delta'' of Eq 43 with delta'' = -delta_A w^2 sin(phi): zero-mean per beat
    k_recoil = p.fin_gain * p.tail_length / 3.0 * p.delta_a
    recoil[:, 2] = k_recoil * w_servo**2 * np.sin(r["phi"][:, 0])
    y_inc = increments(nu, f, rate)
    exact_u = averaged(r["fin"] - bv, f, rate)
    shipped_u = averaged(fmap, f, rate) - b_at_avg
    # the truth alone through an exact model: v integrated from the beat-averaged d, u = 0
    d_avg = averaged(d, f, rate)
    v_true = np.vstack([np.zeros((1, 3)), np.cumsum(obs.dt * d_avg[:-1] / obs.im.masses, axis=0)])
    cases: list[tuple[str, Callable[[], Array]]] = [
        ("closed loop (the run's own estimate)", lambda: r["dh"]),
        ("injected d alone, exact model", lambda: replay(loop, v_true, np.zeros_like(d), dl)),
        ("exact fin, moving average", lambda: replay(loop, nu_avg, exact_u, dl)),
        ("exact fin, averaged increments", lambda: replay(loop, y_inc, exact_u, dl)),
        ("shipped model, replayed", lambda: replay(loop, y_inc, shipped_u, dl)),
        (
            "map + recoil ripple -(K_t m_t L^3/3) delta''",
            lambda: replay(loop, y_inc, shipped_u + averaged(recoil, f, rate), dl),
        ),
        (
            "map + Fx, Fy (and -c_t Fy) ripple",
            lambda: replay(loop, y_inc, shipped_u + averaged(ripple - recoil, f, rate), dl),
        ),
    ]
    late = t >= OBSERVER_LATE_FROM
    amp = np.abs(d[late]).max(axis=0)
    print(f"{args.scenario}: RMS(d_hat - d) / max |d| over t >= {OBSERVER_LATE_FROM:g} s")
    print(f"max |d|: {1e3 * amp[0]:.2f} mN, {1e3 * amp[1]:.2f} mN, {1e3 * amp[2]:.3f} mN m")
    for label, estimate in cases:
        err = np.sqrt(np.mean((estimate() - d)[late] ** 2, axis=0)) / amp
        print(f"  {label:46s} " + " / ".join(f"{100 * e:5.1f}" for e in err) + " %")
    fq, psd = signal.welch(f[late] - f[late].mean(), fs=rate, nperseg=min(2048, int(late.sum())))
    om, df = 2.0 * math.pi * fq, fq[1] - fq[0]
    parts = [
        f"{lo:g}-{hi:g}: {math.sqrt(float(psd[(om >= lo) & (om < hi)].sum() * df)):.3f}"
        for lo, hi in BANDS
    ]
    print("frequency command RMS per band [rad/s: Hz]: " + ", ".join(parts))
    print(f"beat below 1 Hz: {100 * float(np.mean(f[late] < 1.0)):.1f} % of t >= 10 s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
