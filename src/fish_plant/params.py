"""One immutable parameter object for plant, observer, controller and nodes.

All values are SI. ``FishParams`` is built from one YAML file
(``fish_plant/data/fish_params.yaml`` by default); the source of every value is given in the
field comments below and, as a table, in ``docs/parameters.md``.

Sources: "Table 1" is the paper's Table 1; "Sec. 3.4" its fin section; "NOTES" the project's
reading notes (``shared/paper/NOTES.md``); everything else is an engineering estimate whose
derivation is stated next to it.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import math
import re
from dataclasses import dataclass, field
from functools import cache, cached_property
from importlib import metadata, resources
from pathlib import Path
from typing import Any

import yaml

from fish_msgs_py.errors import FishConfigError
from fish_plant.cache import cache_dir, read_json, write_text


@cache
def j1(x: float) -> float:
    """J1(x), the Bessel function of the first kind of order one (``scipy.special.j1``).

    Cached per argument in the process and on disk (:mod:`fish_plant.cache`, keyed by
    scipy's version): importing scipy.special costs ~0.25 s of CPU, and every process of a
    graph run needs J1 of the fin amplitude (K_t's calibration builds every FishParams). The
    disk entry holds scipy's own value (``float.hex``), so the result is scipy's bit for bit;
    only the first process to need an argument imports scipy.
    """
    x = float(x)
    path = cache_dir() / f"j1-scipy-{_scipy_version()}.json"
    table = read_json(path)
    if not isinstance(table, dict):
        table = {}
    hit = table.get(x.hex())
    if isinstance(hit, str):
        try:
            return float.fromhex(hit)
        except ValueError:
            pass  # damaged: computed again
    from scipy.special import j1 as scipy_j1

    value = float(scipy_j1(x))
    table[x.hex()] = value.hex()
    write_text(path, json.dumps(table, sort_keys=True))
    return value


@cache
def _scipy_version() -> str:
    try:
        return metadata.version("scipy")
    except metadata.PackageNotFoundError:  # pragma: no cover - scipy is a dependency
        return "unknown"


#: Default parameter file shipped with the package.
DEFAULT_PARAMS_FILE = "fish_params.yaml"


@dataclass(frozen=True)
class FishParams:
    """Physical parameters of the fish, its caudal fin and the plant integrator (SI units)."""

    # --- body (Table 1 unless stated) -----------------------------------------------------
    rho: float = 1025.0  # kg/m^3, sea water (the paper's offshore setting)
    mass: float = 3.68  # kg, Table 1 m
    length: float = 0.45  # m, Table 1 l
    width: float = 0.08  # m, Table 1 w
    height: float = 0.195  # m, neutral buoyancy: spheroid volume pi/6 l w h = m / rho
    izz: float = 0.0123  # kg m^2, Table 1 I_zz ("kg/m^2" in the paper is a typo)
    ixx: float = 0.0019  # kg m^2, Table 1 (not used in 3-DOF)
    iyy: float = 0.042  # kg m^2, Table 1 (not used in 3-DOF)
    fin_area: float = 0.0062  # m^2, Table 1 S_cf
    tail_length: float = 0.258  # m, Table 1 l_d, used as L of Eq 36-43 (NOTES)
    tail_mass: float = 0.98  # kg, Table 1 (informational, part of mass)
    # --- added mass (Lamb's coefficients, prolate spheroid of axis ratio l / sqrt(w h) = 3.6)
    x_udot: float = 0.36  # kg, k1 = 0.098 times mass
    y_vdot: float = 3.08  # kg, k2 = 0.837 times mass
    n_rdot: float = 0.0229  # kg m^2, k' = 0.57 times the spheroid's yaw inertia m (a^2+b^2)/5
    # --- damping: force = -(D_L + D_Q(|nu|)) nu ------------------------------------------
    x_u: float = 0.10  # kg/s, laminar skin friction (Re = 5.6e4) linearised at cruise
    x_uu: float = 4.9  # kg/m, 1/2 rho C_D A_front, C_D = 0.8 incl. swimming drag augmentation
    y_v: float = 2.5  # kg/s, caudal fin lift 1/2 rho U S_cf 2 pi at U = 0.1 m/s, plus body
    y_vv: float = 34.0  # kg/m, cross-flow drag 1/2 rho C_D l h pi/4, C_D = 1.0
    y_r: float = 0.0  # kg m/s, sway-yaw coupling of the fin's lift not modelled (docs/design.md)
    n_v: float = 0.0  # kg m/s, idem (a steady-foil weathercock would forbid any turn)
    n_r: float = 0.10  # kg m^2/s, flapping fin at 35 % of its steady lift (0.256) plus body
    n_rr: float = 0.25  # kg m^2, cross-flow drag of the rotating body, C_D = 1.0
    # --- caudal fin (Sec. 3.4) ---------------------------------------------------------
    delta_a: float = math.pi / 4  # rad, fixed beat amplitude delta_A = pi/4, Sec. 3.4
    c_t: float = 0.10  # m, CoM to peduncle joint (estimate: 0.192 m front body)
    fin_depth: float = 0.10  # m, span d in m_t = rho pi d^2/4 (Eq 37): sqrt(1.6 S_cf)
    k_t: float = 0.0  # -, thrust efficiency K_t (Eq 2); <= 0 means "calibrate to cruise"
    cruise_speed: float = 0.125  # m/s, calibration target at f_max, zero bias (Fig. 9)
    f_max: float = 3.3  # Hz, Fig. 11 saturation (NOTES: the text's 50 Hz is not used)
    f_min: float = 0.0  # Hz, the tail may stop
    bias_max: float = math.pi / 4  # rad, |delta_0| <= 45 deg, Sec. 3.4 and Fig. 11
    f_slew: float = 10.0  # Hz/s, servo limit on frequency change (estimate)
    bias_slew: float = 2.0  # rad/s, servo limit on bias change on top of the beat (estimate)
    # --- integrator --------------------------------------------------------------------
    plant_dt: float = 0.002  # s, RK4 sub-step; 150 steps per beat at 3.3 Hz
    _k_t_effective: float = field(default=0.0, repr=False, compare=False)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if f.name.startswith("_"):
                continue
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or not math.isfinite(float(value)):
                raise FishConfigError(f"fish parameter {f.name}={value!r} must be a finite number")
        positive = (
            "rho mass length width height izz fin_area tail_length delta_a c_t fin_depth "
            "cruise_speed f_max bias_max f_slew bias_slew plant_dt x_uu y_vv n_rr"
        ).split()
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise FishConfigError(f"fish parameter {name}={getattr(self, name)} must be > 0")
        for name in "x_udot y_vdot n_rdot x_u y_v n_r f_min".split():
            if getattr(self, name) < 0.0:
                raise FishConfigError(f"fish parameter {name}={getattr(self, name)} must be >= 0")
        if self.f_min >= self.f_max:
            raise FishConfigError(f"f_min={self.f_min} Hz must be below f_max={self.f_max} Hz")
        if self.bias_max > math.pi / 2:
            raise FishConfigError(f"bias_max={self.bias_max} rad must be <= pi/2")
        if self.plant_dt > 0.05 / self.f_max:
            raise FishConfigError(
                f"plant_dt={self.plant_dt} s must be <= {0.05 / self.f_max:.4g} s "
                f"(20 sub-steps per tail beat at f_max={self.f_max} Hz)"
            )
        k_t = self.k_t if self.k_t > 0.0 else self._calibrated_k_t()
        object.__setattr__(self, "_k_t_effective", float(k_t))

    # --- derived quantities -------------------------------------------------------------
    @cached_property
    def m11(self) -> float:
        """Surge inertia incl. added mass [kg] (M of Eq 3)."""
        return self.mass + self.x_udot

    @cached_property
    def m22(self) -> float:
        """Sway inertia incl. added mass [kg] (M of Eq 3)."""
        return self.mass + self.y_vdot

    @cached_property
    def m33(self) -> float:
        """Yaw inertia incl. added inertia [kg m^2] (M of Eq 3)."""
        return self.izz + self.n_rdot

    @cached_property
    def m_t(self) -> float:
        """Virtual mass per unit length of the caudal fin [kg/m], m_t = rho pi d^2 / 4 (Eq 37)."""
        return 0.25 * self.rho * math.pi * self.fin_depth**2

    @property
    def thrust_efficiency(self) -> float:
        """K_t of Eq 2 actually used (given, or calibrated to ``cruise_speed``)."""
        return self._k_t_effective

    @cached_property
    def fin_gain(self) -> float:
        """K_t m_t L^2 [kg m]: every Lighthill force of Eq 43 scales with it."""
        return self.thrust_efficiency * self.m_t * self.tail_length**2

    @property
    def max_thrust(self) -> float:
        """Largest mean thrust [N]: exact cycle average of Eq 43 at f_max, zero bias."""
        w = 2.0 * math.pi * self.f_max
        return 0.5 * self.fin_gain * self.delta_a * w * w * float(j1(self.delta_a))

    def surge_drag(self, u: float) -> float:
        """Surge damping force at speed u [N] (diagonal of D_L + D_Q)."""
        return self.x_u * u + self.x_uu * abs(u) * u

    def _calibrated_k_t(self) -> float:
        """K_t such that the mean thrust at f_max, zero bias, balances drag at cruise_speed.

        The exact cycle average of Eq 43 (NOTES) is Fx = 1/2 K_t m_t L^2 dA w^2 J1(dA). The
        plant also loses a little thrust to the recoil of the beat (ripple in v and r times
        the Coriolis terms); ``tests/unit/test_plant.py`` checks the cruise speed this gives on
        the exact plant.
        """
        w = 2.0 * math.pi * self.f_max
        per_k = (
            0.5 * self.m_t * self.tail_length**2 * self.delta_a * w * w * float(j1(self.delta_a))
        )
        return self.surge_drag(self.cruise_speed) / per_k

    def replace(self, **changes: Any) -> FishParams:
        """A copy with some fields changed (validated again)."""
        changes.pop("_k_t_effective", None)
        return dataclasses.replace(self, **changes)


def _field_names() -> set[str]:
    return {f.name for f in dataclasses.fields(FishParams) if not f.name.startswith("_")}


def fish_params_from_dict(data: dict[str, Any]) -> FishParams:
    """Build FishParams from a mapping; unknown keys are an error that names them."""
    if not isinstance(data, dict):
        raise FishConfigError(f"fish parameters must be a mapping, got {type(data).__name__}")
    unknown = sorted(set(data) - _field_names())
    if unknown:
        raise FishConfigError(
            f"unknown fish parameter(s) {unknown}; known: {sorted(_field_names())}"
        )
    values = {}
    for key, value in data.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise FishConfigError(f"fish parameter {key}={value!r} must be a number")
        values[key] = float(value)
    return FishParams(**values)


def load_fish_params(path: str | Path | None = None) -> FishParams:
    """Load the one parameter file (default: the packaged ``fish_params.yaml``)."""
    if path is None:
        data_dir = resources.files("fish_plant").joinpath("data")
        text = data_dir.joinpath(DEFAULT_PARAMS_FILE).read_text()
        source = f"fish_plant/data/{DEFAULT_PARAMS_FILE}"
    else:
        p = Path(path)
        if not p.is_file():
            raise FishConfigError(f"fish parameter file {p} does not exist")
        text = p.read_text()
        source = str(p)
    try:
        data = yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        raise FishConfigError(f"{source}: not valid YAML: {exc}") from exc
    return fish_params_from_dict(data)


def parameter_table(params: FishParams | None = None) -> str:
    """Markdown table of every parameter: name, value, unit and source (docs/parameters.md).

    The unit and source are read from the field comments of this file, so the table cannot
    drift from the code.
    """
    params = params or load_fish_params()
    src = inspect.getsource(FishParams)
    rows = ["| parameter | value | unit, source |", "|---|---|---|"]
    for f in dataclasses.fields(FishParams):
        if f.name.startswith("_"):
            continue
        m = re.search(rf"^\s+{f.name}: float = [^#\n]+#\s*(.+)$", src, re.M)
        note = (m.group(1).strip() if m else "").replace("|", "\\|")
        rows.append(f"| `{f.name}` | {getattr(params, f.name):.6g} | {note} |")
    derived = [
        ("m11 = m + X_udot", params.m11, "kg, surge inertia (M of Eq 3)"),
        ("m22 = m + Y_vdot", params.m22, "kg, sway inertia"),
        ("m33 = I_zz + N_rdot", params.m33, "kg m^2, yaw inertia"),
        ("m_t = rho pi d^2 / 4", params.m_t, "kg/m, Eq 37"),
        ("K_t (calibrated)", params.thrust_efficiency, "-, Eq 2, from cruise_speed"),
        ("max mean thrust", params.max_thrust, "N, exact average of Eq 43 at f_max"),
    ]
    for name, value, note in derived:
        rows.append(f"| {name} | {value:.6g} | {note} |")
    return "\n".join(rows)


if __name__ == "__main__":
    print(parameter_table())
