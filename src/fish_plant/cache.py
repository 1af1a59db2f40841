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

import hashlib
import json
import os
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any


def cache_dir() -> Path:
    """Where the cache lives: FISH_CACHE_DIR, else the user's cache dir/robofish."""
    if os.environ.get("FISH_CACHE_DIR"):
        return Path(os.environ["FISH_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "robofish"


def write_atomic(path: Path, write: Callable[[Path], object]) -> None:
    """``write(tmp)`` then rename to ``path``; an unwritable cache directory is no error.

    The temporary name keeps ``path``'s suffix (``np.save`` would add ``.npy`` otherwise).
    """
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
        write(tmp)
        tmp.replace(path)
    except OSError:
        pass  # not cached: computed again next time


def write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (:func:`write_atomic`)."""
    write_atomic(path, lambda tmp: tmp.write_text(text))


def source_fingerprint(files: Iterable[Path], extra: str = "") -> str:
    """A short hash of the files' names and bytes plus ``extra``: the code a cache entry ran."""
    h = hashlib.sha256()
    for f in sorted(files):
        h.update(f.name.encode() + b"\0" + f.read_bytes())
    h.update(extra.encode())
    return h.hexdigest()[:12]


def read_json(path: Path) -> Any:
    """The JSON value in ``path``, or None if it is absent or damaged."""
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None
