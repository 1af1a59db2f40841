"""`fish-campaign`: many closed-loop runs on Dask, one table and one summary.

  fish-campaign NAME|FILE [--scheduler tcp://HOST:PORT] [--out DIR] [--limit N]
                [--sample N] [--engine core|inprocess] [--workers N] [--docs DIR]
  fish-campaign --list

The campaign file format and the result layout are in :mod:`fish_system.campaign` and
docs/campaigns.md. Without ``--scheduler`` a LocalCluster with one single-threaded worker
process per core runs the campaign; ``--workers 0`` runs it in this process, one run after
another. Started again with the same ``--out``, a campaign resumes where it stopped.

Exit codes: 0 every run recorded (failed runs included: they are rows); 2 bad input;
130 / 143 stopped by SIGINT / SIGTERM (the runs finished so far are kept: the same command
resumes; the local cluster's workers are closed).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import yaml

from fish_msgs_py.errors import FishConfigError
from fish_system.campaign import (
    CAMPAIGN_DIR,
    export_summary,
    list_campaigns,
    load_campaign,
    run_campaign,
    summarize_recorded,
)
from fish_system.scenario import Scenario


def inprocess_runner(scenario: Scenario, out: Path) -> dict[str, Any]:
    """The in-process graph engine in lockstep, as a ``fish-run`` child process.

    A child, because a Dask task runs in a worker thread and the graph runner installs signal
    handlers (main thread only); it also gives each run its own DDS participant. A
    module-level function, so that Dask pickles it by name.

    Raises:
        RuntimeError: the child failed (its exit code and the end of its stderr).
    """
    out.parent.mkdir(parents=True, exist_ok=True)
    scenario_file = out.parent / f"{out.name}_scenario.yaml"
    scenario_file.write_text(yaml.safe_dump(scenario.to_dict(), sort_keys=False))
    cmd = [sys.executable, "-m", "launch_scripts.run", "--engine", "inprocess"]
    cmd += ["--scenario", str(scenario_file), "--out", str(out), "--quiet"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=3600)
    if r.returncode != 0:
        raise RuntimeError(f"fish-run --engine inprocess exited {r.returncode}: {r.stderr[-800:]}")
    metrics: dict[str, Any] = json.loads((out / "metrics.json").read_text())
    return metrics


ENGINES = {"core": None, "inprocess": inprocess_runner}


class _Stopped(BaseException):
    """SIGINT / SIGTERM during a campaign: unwinds through the cluster's cleanup."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum
        self.name = signal.Signals(signum).name


def _stop(signum: int, _frame: Any) -> None:
    raise _Stopped(signum)


def build_parser() -> argparse.ArgumentParser:
    """The command line."""
    p = argparse.ArgumentParser(prog="fish-campaign", description=__doc__.splitlines()[0])
    p.add_argument("campaign", nargs="?", help="shipped campaign name or campaign YAML file")
    p.add_argument("--list", action="store_true", help="list the shipped campaigns and exit")
    p.add_argument("--scheduler", default=None, help="address of a running Dask scheduler")
    p.add_argument("--out", type=Path, default=None, help="output dir (default bags/<date>_NAME)")
    p.add_argument("--limit", type=int, default=None, help="run only the first N grid points")
    p.add_argument(
        "--sample", type=int, default=None, help="a seeded random sample of N grid points"
    )
    p.add_argument("--engine", choices=sorted(ENGINES), default="core")
    p.add_argument(
        "--docs",
        type=Path,
        default=None,
        help="also write DOCS/campaign_NAME.md and its figures (e.g. docs/results)",
    )
    p.add_argument(
        "--summary-only",
        action="store_true",
        help="run nothing: summarise the runs recorded in --out so far (a partial campaign)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local worker processes (default: one per core; 0: no Dask, one run at a time)",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    """Run a campaign; 0 when every run is recorded, 2 on bad input."""
    args = build_parser().parse_args(argv)
    if args.list:
        for name in list_campaigns():
            camp = load_campaign(name)
            first = camp.description.strip().splitlines()[0] if camp.description else ""
            print(f"{name:<14} {first}")
        print(f"(files in {CAMPAIGN_DIR})")
        return 0
    if not args.campaign:
        print("fish-campaign: error: give a campaign name or file (or --list)", file=sys.stderr)
        return 2
    if args.limit is not None and args.limit < 1:
        print(f"fish-campaign: error: --limit {args.limit} must be >= 1", file=sys.stderr)
        return 2
    previous = signal.signal(signal.SIGTERM, _stop)
    # SIGINT keeps an ignored disposition (a background job) and is ours otherwise
    previous_int = (
        None
        if signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        else signal.signal(signal.SIGINT, _stop)
    )
    out = args.out
    try:
        camp = load_campaign(args.campaign)
        stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        out = args.out or Path("bags") / f"{stamp}_campaign_{camp.name}"
        if args.summary_only and args.out is None:
            raise FishConfigError("--summary-only needs the --out DIR of the campaign")
        res = (
            summarize_recorded(camp, out, engine=args.engine, limit=args.limit, sample=args.sample)
            if args.summary_only
            else run_campaign(
                camp,
                out,
                scheduler=args.scheduler,
                workers=args.workers,
                limit=args.limit,
                sample=args.sample,
                engine=args.engine,
                runner=ENGINES[args.engine],
            )
        )
        if args.docs is not None:
            print(f"summary for the docs: {export_summary(camp, out, args.docs)}")
    except FishConfigError as exc:
        print(f"fish-campaign: error: {exc}", file=sys.stderr)
        return 2
    except _Stopped as stop:  # the cluster was closed on the way out (run_specs' finally)
        print(
            f"fish-campaign: stopped by {stop.name}; the runs finished so far are in {out}/runs "
            f"and the same command resumes",
            file=sys.stderr,
        )
        return 128 + stop.signum
    finally:
        signal.signal(signal.SIGTERM, previous)
        if previous_int is not None:
            signal.signal(signal.SIGINT, previous_int)
    ok = sum(bool(r.get("ok")) for r in res.rows)
    good = sum(bool(r.get("success")) for r in res.rows)
    print(
        f"{len(res.rows)} runs: {ok} ran to the end, {good} successes; "
        f"table {res.paths['csv']}, summary {res.paths['html']}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
