"""The fish MAVLink dialect: ``fish.xml`` (shipped) turned into a pymavlink module on first use.

``fish.xml`` is the contract; the Python module is generated from it by pymavlink's own
``mavgen`` (with ``common.xml`` and what it includes, taken from the installed pymavlink) the
first time a process needs it, and cached under a name made of the hash of every XML file and
the pymavlink version. So the shipped XML and the code that speaks it cannot drift apart, no
1.8 MB generated file sits in the repository, and a firmware author runs the same ``mavgen`` on
the same XML for C headers (docs/serial_protocol.md). Generating takes about 0.2 s; concurrent
processes write the same bytes and rename atomically.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import io
import os
import shutil
import sys
import tempfile
from functools import cache
from importlib import metadata
from pathlib import Path
from types import ModuleType

#: The dialect shipped beside this module.
DIALECT_XML = Path(__file__).with_name("fish.xml")
#: The XML files of pymavlink that fish.xml includes (common.xml includes the other two).
INCLUDED_XML = ("common.xml", "standard.xml", "minimal.xml")
#: Environment variable that overrides the cache directory.
CACHE_ENV = "FISH_WIRE_CACHE"


def _pymavlink_xml_dir() -> Path:
    spec = importlib.util.find_spec("pymavlink")
    if spec is None or spec.origin is None:
        raise ModuleNotFoundError("pymavlink is not installed (pip install pymavlink)")
    return Path(spec.origin).parent / "dialects" / "v20"


def dialect_hash() -> str:
    """Hash of fish.xml, the included XML files and the pymavlink version (16 hex digits)."""
    h = hashlib.sha256(DIALECT_XML.read_bytes())
    src = _pymavlink_xml_dir()
    for name in INCLUDED_XML:
        h.update((src / name).read_bytes())
    h.update(metadata.version("pymavlink").encode())
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    """Where the generated module is kept: $FISH_WIRE_CACHE, else ~/.cache/robofish-wire."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "robofish-wire"


def generate(out: Path) -> Path:
    """Run mavgen on fish.xml (wire protocol 2.0, Python 3) into the file ``out``."""
    from pymavlink.generator import mavgen  # third party, loaded only to generate

    src = _pymavlink_xml_dir()
    with tempfile.TemporaryDirectory(prefix="fish-wire-") as tmp:
        work = Path(tmp)
        shutil.copyfile(DIALECT_XML, work / "fish.xml")
        for name in INCLUDED_XML:
            shutil.copyfile(src / name, work / name)
        opts = mavgen.Opts(
            str(work / "fish.py"), wire_protocol="2.0", language="Python3", validate=False
        )
        with contextlib.redirect_stdout(io.StringIO()):  # mavgen reports on stdout
            mavgen.mavgen(opts, [str(work / "fish.xml")])
        out.parent.mkdir(parents=True, exist_ok=True)
        part = out.with_name(f"{out.name}.{os.getpid()}.part")
        shutil.copyfile(work / "fish.py", part)
        os.replace(part, out)  # atomic: a concurrent process sees the old or the new file
    return out


def _module_path() -> Path:
    name = f"fish_dialect_{dialect_hash()}.py"
    for base in (cache_dir(), Path(tempfile.gettempdir()) / "robofish-wire"):
        path = base / name
        if path.exists():
            return path
        try:
            return generate(path)
        except OSError:
            continue  # not writable: try the next place
    raise OSError(f"cannot write the generated dialect module {name} anywhere")


@cache
def load() -> ModuleType:
    """The generated pymavlink module of the fish dialect (generated on first use)."""
    path = _module_path()
    spec = importlib.util.spec_from_file_location("fish_msgs_py.wire._fish_dialect", path)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot load the generated dialect module {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module
