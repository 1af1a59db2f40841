"""The project's disk cache: values that are slow to compute and the same in every process.

``$FISH_CACHE_DIR``, else ``$XDG_CACHE_HOME/robofish`` (``~/.cache/robofish``). What lives
there: the manoeuvring and cruise envelopes (fish_plant.envelope), the first chunk of an
analytic reference's tau(t) table (fish_controller.trajectories) and J1 of the fin amplitude
(fish_plant.params). Each entry is keyed by what it depends on (parameters, code, scipy's
version) and holds exact floats, so a cached value equals the computed one bit for bit.
Every entry is written atomically (tmp file + rename: processes started together may race
to write it); a damaged entry is computed again, and a read-only cache directory only means
computing every time. Why it exists: a graph run starts six Python processes on two cores,
and each of them computed (or imported scipy for) the same values (issue 13).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any


def cache_dir() -> Path:
    """Where the cache lives: FISH_CACHE_DIR, else the user's cache dir/robofish."""
    if os.environ.get("FISH_CACHE_DIR"):
        return Path(os.environ["FISH_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "robofish"


def write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically; an unwritable cache directory is no error."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text(text)
        tmp.replace(path)
    except OSError:
        pass  # not cached: computed again next time


def read_json(path: Path) -> Any:
    """The JSON value in ``path``, or None if it is absent or damaged."""
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None
