"""Variant fish for the simulated plant (issue 11): model error you can fly against.

Each variant is a complete FishParams file in ``fish_plant/data/variants/<name>.yaml`` whose
first line is a one-line description (``# <text>``) and whose second line states its factors
against the packaged fish (``# factors: fin=6 damping=6 ...``). A variant is meant for the
plant side only (``fish-run --plant-params NAME``, scenario key ``plant_params_file``): the
controller side keeps the nominal parameters, or those ``fish-identify`` found.

Factors: ``fin`` scales the thrust efficiency K_t (every fin force, Eq 43) from the calibrated
nominal value; ``damping`` scales every damping coefficient (X_u, X_uu, Y_v, Y_vv, N_r, N_rr),
``surge_sway_damping`` and ``yaw_damping`` only their axes; ``inertia`` scales the mass, I_zz and
the three added masses; ``c_t`` scales the fin's lever arm (the yaw authority).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from fish_msgs_py.errors import FishConfigError
from fish_plant.params import FishParams, load_fish_params

#: Directory of the variants inside the package data.
VARIANT_DIR = "variants"
#: Factor names a variant file may state (module docstring).
FACTOR_NAMES = ("fin", "damping", "surge_sway_damping", "yaw_damping", "inertia", "c_t")

_SURGE_SWAY = ("x_u", "x_uu", "y_v", "y_vv")
_YAW = ("n_r", "n_rr")
_INERTIA = ("mass", "izz", "x_udot", "y_vdot", "n_rdot")


@dataclass(frozen=True)
class Variant:
    """One shipped variant fish: its name, file, description and factors."""

    name: str
    path: Path
    description: str
    factors: dict[str, float]

    def params(self) -> FishParams:
        """The variant's FishParams."""
        return load_fish_params(self.path)

    def max_deviation(self) -> float:
        """Largest |factor - 1| as a fraction (0.5 means "within +-50 % of nominal")."""
        return max((abs(f - 1.0) for f in self.factors.values()), default=0.0)


def _directory() -> Path:
    return Path(str(resources.files("fish_plant").joinpath("data").joinpath(VARIANT_DIR)))


def _read(path: Path) -> Variant:
    lines = path.read_text().splitlines()
    if len(lines) < 2 or not lines[0].startswith("# ") or not lines[1].startswith("# factors:"):
        raise FishConfigError(
            f"variant file {path}: line 1 must be '# <description>', line 2 '# factors: ...'"
        )
    factors: dict[str, float] = {}
    for item in lines[1][len("# factors:") :].split():
        key, _, value = item.partition("=")
        if key not in FACTOR_NAMES:
            raise FishConfigError(f"variant file {path}: factor {key!r} not one of {FACTOR_NAMES}")
        factors[key] = float(value)
    return Variant(path.stem, path, lines[0][2:].strip(), factors)


def list_variants() -> list[Variant]:
    """The shipped variants, by name."""
    return [_read(p) for p in sorted(_directory().glob("*.yaml"))]


def variant_path(name: str) -> Path:
    """The file of the shipped variant ``name``.

    Raises:
        FishConfigError: no such variant (the message lists the shipped ones).
    """
    path = _directory() / f"{name}.yaml"
    if not path.is_file():
        names = ", ".join(v.name for v in list_variants())
        raise FishConfigError(f"no variant fish {name!r} (and no such file); shipped: {names}")
    return path


def scaled_params(base: FishParams, factors: dict[str, float]) -> FishParams:
    """``base`` with the factors of the module docstring applied (K_t made explicit)."""
    unknown = sorted(set(factors) - set(FACTOR_NAMES))
    if unknown:
        raise FishConfigError(f"unknown variant factor(s) {unknown}; known: {FACTOR_NAMES}")
    for key, value in factors.items():
        if not (math.isfinite(value) and value > 0.0):
            raise FishConfigError(f"variant factor {key}={value} must be finite and > 0")
    ch: dict[str, float] = {"k_t": base.thrust_efficiency * factors.get("fin", 1.0)}
    d = factors.get("damping", 1.0)
    for n in _SURGE_SWAY:
        ch[n] = getattr(base, n) * d * factors.get("surge_sway_damping", 1.0)
    for n in _YAW:
        ch[n] = getattr(base, n) * d * factors.get("yaw_damping", 1.0)
    for n in _INERTIA:
        ch[n] = getattr(base, n) * factors.get("inertia", 1.0)
    ch["c_t"] = base.c_t * factors.get("c_t", 1.0)
    return base.replace(**ch)


__all__ = ["FACTOR_NAMES", "Variant", "list_variants", "scaled_params", "variant_path"]
