"""Bad input refused up front (issue 12, docs/safety.md rule I): before any process or bag.

- :func:`precheck_scenario`: every block built from the scenario and one zero-time step of the
  pure loop (plant, observer, guidance, controller at t = 0): a scenario that makes any of them
  non-finite is refused here with a message, not after five node processes have started.
- :func:`check_out_dir`: the bag directory can be created (not under a regular file, not on a
  read-only or virtual file system such as /proc), without creating anything.
- :func:`check_plant_cmd`: a ``--plant-cmd`` that parses (quotes closed) and names a program
  that exists.

Each raises :class:`fish_msgs_py.errors.FishConfigError` naming the value and the limit; the
command lines turn it into exit code 2.
"""

from __future__ import annotations

import os
import shlex
import shutil
import tempfile
from pathlib import Path

import numpy as np

from fish_msgs_py.errors import FishConfigError
from fish_system.closed_loop import ClosedLoop
from fish_system.scenario import Scenario


def precheck_scenario(scenario: Scenario) -> None:
    """Build the scenario's blocks and run step 0 of the pure loop; refuse anything non-finite.

    Raises:
        FishConfigError: a file of the scenario is not text, a CSV reference starts before
            t = 0, or step 0 gives a non-finite value (naming which).
    """
    try:
        loop = ClosedLoop(scenario)
    except UnicodeDecodeError as exc:
        raise FishConfigError(
            f"{scenario.source}: a file the scenario names (the trajectory CSV?) is not UTF-8 "
            f"text (byte {exc.start}: {exc.reason}); a CSV reference is text with header t,x,y"
        ) from None
    t0 = getattr(loop.system.trajectory, "t0", 0.0)
    if isinstance(t0, float) and t0 < 0.0:
        raise FishConfigError(
            f"{scenario.source}: the trajectory starts at t = {t0:g} s: must start at t >= 0 s "
            f"(the run starts at t = 0; shift the CSV's times)"
        )
    rec = loop.step()
    for name in ("eta", "nu", "fin", "tau", "d_hat", "ref_eta", "ref_twist"):
        value = np.asarray(getattr(rec, name), dtype=float)
        if not np.all(np.isfinite(value)):
            raise FishConfigError(
                f"{scenario.source}: step 0 of the run gives {name} = {value.tolist()}, which is "
                f"not finite: check the initial state, the gains and the disturbances"
            )
    x = np.asarray(loop.system.plant.state.x, dtype=float)
    if not np.all(np.isfinite(x)):
        raise FishConfigError(
            f"{scenario.source}: the plant's state after step 0 is {x.tolist()}, not finite"
        )


def check_out_dir(out: Path) -> None:
    """Refuse a bag directory that cannot be created; creates nothing.

    Raises:
        FishConfigError: ``out`` exists, lies under a regular file, or its nearest existing
            directory does not accept a new directory (read-only, /proc, no permission).
    """
    if out.exists():
        raise FishConfigError(f"output directory {out} exists already; choose another --out")
    parent = out.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise FishConfigError(
            f"--out {out}: {parent} is a file, not a directory: the bag cannot go under it"
        )
    try:  # the only reliable test: make (and remove) a directory where the bag's would go
        probe = tempfile.mkdtemp(prefix=".fish-probe-", dir=parent)
    except OSError as exc:
        raise FishConfigError(
            f"--out {out}: cannot create a directory in {parent} ({exc.strerror}); choose a "
            f"writable place"
        ) from None
    os.rmdir(probe)


def check_plant_cmd(cmd: str) -> list[str]:
    """The argv of ``--plant-cmd``; refuses unclosed quotes and a program that does not exist.

    Raises:
        FishConfigError: naming the command and what is wrong with it.
    """
    try:
        argv = shlex.split(cmd)
    except ValueError as exc:
        raise FishConfigError(f"--plant-cmd {cmd!r} does not parse: {exc}") from None
    if not argv:
        raise FishConfigError("--plant-cmd is empty: give the bridge's command line")
    program = argv[0]
    if os.sep in program:
        if not (os.path.isfile(program) and os.access(program, os.X_OK)):
            raise FishConfigError(f"--plant-cmd: {program} is not an executable file")
    elif shutil.which(program) is None:
        raise FishConfigError(f"--plant-cmd: program {program!r} is not found on PATH")
    return argv
