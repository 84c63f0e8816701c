"""Vehicle description: REMUS 100 parameters loaded from TOML into frozen, typed dataclasses.

Every field carries its unit in ``metadata["unit"]``. The loader rejects missing, misspelt, extra and non-numeric
fields with a :class:`VehicleFileError` that names the file and the field (``section.key``).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from autopilot.textfile import read_utf8

G_M_S2 = 9.81  # gravity used to derive m = W/g in the thesis


def _f(unit: str, doc: str) -> Any:
    return field(metadata={"unit": unit, "doc": doc})


class VehicleFileError(ValueError):
    """A vehicle description file is unreadable or a field in it is wrong."""

    def __init__(self, path: str, field_name: str | None, message: str) -> None:
        where = f"{path}: {field_name}" if field_name else path
        super().__init__(f"{where}: {message}")
        self.path = path
        self.field_name = field_name


@dataclass(frozen=True)
class Mass:
    weight_n: float = _f("N", "weight W = m g")
    buoyancy_n: float = _f("N", "buoyancy B")
    mass_kg: float = _f("kg", "rigid-body mass m")
    ixx_kg_m2: float = _f("kg m^2", "roll inertia about the origin (CB)")
    iyy_kg_m2: float = _f("kg m^2", "pitch inertia about the origin (CB)")
    izz_kg_m2: float = _f("kg m^2", "yaw inertia about the origin (CB)")


@dataclass(frozen=True)
class Centres:
    xg_m: float = _f("m", "centre of gravity, body x (forward), from the CB origin")
    yg_m: float = _f("m", "centre of gravity, body y (starboard)")
    zg_m: float = _f("m", "centre of gravity, body z (down)")
    xb_m: float = _f("m", "centre of buoyancy, body x")
    yb_m: float = _f("m", "centre of buoyancy, body y")
    zb_m: float = _f("m", "centre of buoyancy, body z")


@dataclass(frozen=True)
class Hydrodynamics:
    """Prestero's hydrodynamic coefficients (SI, angles in rad). Names follow the thesis: X_uu is X_u|u|."""

    X_uu: float = _f("kg/m", "surge drag X_u|u|")
    Y_vv: float = _f("kg/m", "sway crossflow drag Y_v|v|")
    Y_rr: float = _f("kg m/rad^2", "Y_r|r|")
    Z_ww: float = _f("kg/m", "heave crossflow drag Z_w|w|")
    Z_qq: float = _f("kg m/rad^2", "Z_q|q|")
    K_pp: float = _f("kg m^2/rad^2", "roll drag K_p|p|")
    M_ww: float = _f("kg", "M_w|w|")
    M_qq: float = _f("kg m^2/rad^2", "pitch crossflow drag M_q|q|")
    N_vv: float = _f("kg", "N_v|v|")
    N_rr: float = _f("kg m^2/rad^2", "yaw crossflow drag N_r|r|")
    X_udot: float = _f("kg", "added mass X_u_dot")
    Y_vdot: float = _f("kg", "added mass Y_v_dot")
    Y_rdot: float = _f("kg m/rad", "added mass Y_r_dot")
    Z_wdot: float = _f("kg", "added mass Z_w_dot")
    Z_qdot: float = _f("kg m/rad", "added mass Z_q_dot")
    K_pdot: float = _f("kg m^2/rad", "added inertia K_p_dot")
    M_wdot: float = _f("kg m", "added mass M_w_dot")
    M_qdot: float = _f("kg m^2/rad", "added inertia M_q_dot")
    N_vdot: float = _f("kg m", "added mass N_v_dot")
    N_rdot: float = _f("kg m^2/rad", "added inertia N_r_dot")
    X_wq: float = _f("kg/rad", "added-mass cross term")
    X_qq: float = _f("kg m/rad^2", "added-mass cross term (X_qq q^2)")
    X_vr: float = _f("kg/rad", "added-mass cross term")
    X_rr: float = _f("kg m/rad^2", "added-mass cross term (X_rr r^2)")
    Y_ur: float = _f("kg/rad", "added mass cross term and fin lift")
    Y_wp: float = _f("kg/rad", "added-mass cross term")
    Y_pq: float = _f("kg m/rad^2", "added-mass cross term")
    Z_uq: float = _f("kg/rad", "added mass cross term and fin lift")
    Z_vp: float = _f("kg/rad", "added-mass cross term")
    Z_rp: float = _f("kg m/rad^2", "added-mass cross term")
    M_uq: float = _f("kg m/rad", "added mass cross term and fin lift")
    M_vp: float = _f("kg m/rad", "added-mass cross term")
    M_rp: float = _f("kg m^2/rad^2", "added-mass cross term")
    N_ur: float = _f("kg m/rad", "added mass cross term and fin lift")
    N_wp: float = _f("kg m/rad", "added-mass cross term")
    N_pq: float = _f("kg m^2/rad^2", "added-mass cross term")
    Y_uv: float = _f("kg/m", "body lift")
    Z_uw: float = _f("kg/m", "body lift")
    M_uw: float = _f("kg", "body lift and Munk moment")
    N_uv: float = _f("kg", "body lift and Munk moment")
    Y_uudr: float = _f("kg/(m rad)", "rudder lift, Y = Y_uudr u^2 delta_r")
    Z_uuds: float = _f("kg/(m rad)", "stern-plane lift, Z = Z_uuds u^2 delta_s")
    M_uuds: float = _f("kg/rad", "stern-plane moment, M = M_uuds u^2 delta_s")
    N_uudr: float = _f("kg/rad", "rudder moment, N = N_uudr u^2 delta_r")


@dataclass(frozen=True)
class Propeller:
    thrust_ref_n: float = _f("N", "reference thrust X_prop (1500 rpm)")
    torque_ref_n_m: float = _f("N m", "propeller roll torque K_prop at the reference thrust")

    @property
    def torque_per_thrust_m(self) -> float:
        """K_prop / X_prop: both scale as n^2, so the ratio is constant (m)."""
        return self.torque_ref_n_m / self.thrust_ref_n


@dataclass(frozen=True)
class Limits:
    fin_max_deg: float = _f("deg", "stern-plane and rudder deflection limit (symmetric)")
    fin_rate_max_deg_s: float = _f("deg/s", "fin slew-rate limit of the actuator model")
    thrust_min_n: float = _f("N", "lowest propeller thrust")
    thrust_max_n: float = _f("N", "highest propeller thrust")
    thrust_time_constant_s: float = _f("s", "first-order thrust lag of the actuator model")

    @property
    def fin_max_rad(self) -> float:
        return math.radians(self.fin_max_deg)


@dataclass(frozen=True)
class Vehicle:
    mass: Mass
    centres: Centres
    hydro: Hydrodynamics
    propeller: Propeller
    limits: Limits
    source: str = "built-in"

    def with_ballast(self, weight_minus_buoyancy_n: float) -> Vehicle:
        """Same vehicle with B set so that W - B equals the given value (N)."""
        m = dataclasses.replace(self.mass, buoyancy_n=self.mass.weight_n - weight_minus_buoyancy_n)
        return dataclasses.replace(self, mass=m)

    def scaled(self, factors: dict[str, float]) -> Vehicle:
        """Same vehicle with hydrodynamic coefficients multiplied by ``factors[name]`` (model-mismatch studies)."""
        unknown = set(factors) - {f.name for f in dataclasses.fields(Hydrodynamics)}
        if unknown:
            raise KeyError(f"unknown hydrodynamic coefficient(s): {sorted(unknown)}")
        h = dataclasses.replace(self.hydro, **{k: getattr(self.hydro, k) * v for k, v in factors.items()})
        return dataclasses.replace(self, hydro=h)


_SECTIONS: dict[str, type[Any]] = {
    "mass": Mass,
    "centres": Centres,
    "hydrodynamics": Hydrodynamics,
    "propeller": Propeller,
    "limits": Limits,
}
_ATTR = {
    "mass": "mass",
    "centres": "centres",
    "hydrodynamics": "hydro",
    "propeller": "propeller",
    "limits": "limits",
}


def _section(path: str, name: str, cls: type[Any], table: object) -> Any:
    if not isinstance(table, dict):
        raise VehicleFileError(path, name, "must be a table")
    names = [f.name for f in dataclasses.fields(cls)]
    extra = sorted(set(table) - set(names))
    if extra:
        raise VehicleFileError(path, f"{name}.{extra[0]}", "unknown field (misspelt or extra)")
    values: dict[str, float] = {}
    for key in names:
        if key not in table:
            raise VehicleFileError(path, f"{name}.{key}", "missing field")
        v = table[key]
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise VehicleFileError(path, f"{name}.{key}", f"must be a number, got {v!r}")
        if not math.isfinite(v):
            raise VehicleFileError(path, f"{name}.{key}", f"must be finite, got {v!r}")
        values[key] = float(v)
    return cls(**values)


def _check_physics(path: str, v: Vehicle) -> None:
    positive = {
        "mass.weight_n": v.mass.weight_n,
        "mass.buoyancy_n": v.mass.buoyancy_n,
        "mass.mass_kg": v.mass.mass_kg,
        "mass.ixx_kg_m2": v.mass.ixx_kg_m2,
        "mass.iyy_kg_m2": v.mass.iyy_kg_m2,
        "mass.izz_kg_m2": v.mass.izz_kg_m2,
        "limits.fin_max_deg": v.limits.fin_max_deg,
        "limits.fin_rate_max_deg_s": v.limits.fin_rate_max_deg_s,
        "limits.thrust_time_constant_s": v.limits.thrust_time_constant_s,
        "propeller.thrust_ref_n": v.propeller.thrust_ref_n,
    }
    for key, value in positive.items():
        if value <= 0.0:
            raise VehicleFileError(path, key, f"must be > 0, got {value}")
    if v.limits.thrust_max_n <= v.limits.thrust_min_n:
        raise VehicleFileError(path, "limits.thrust_max_n", "must be greater than limits.thrust_min_n")


def parse_vehicle(text: str, path: str = "<string>") -> Vehicle:
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise VehicleFileError(path, None, f"not valid TOML: {exc}") from exc
    extra = sorted(set(doc) - set(_SECTIONS))
    if extra:
        raise VehicleFileError(path, extra[0], "unknown section (misspelt or extra)")
    parts: dict[str, Any] = {}
    for name, cls in _SECTIONS.items():
        if name not in doc:
            raise VehicleFileError(path, name, "missing section")
        parts[_ATTR[name]] = _section(path, name, cls, doc[name])
    vehicle = Vehicle(**parts, source=path)
    _check_physics(path, vehicle)
    return vehicle


def load_vehicle(path: str | Path | None = None) -> Vehicle:
    """Load a vehicle file; ``None`` loads the built-in REMUS 100 (Prestero Appendix B)."""
    if path is None:
        text = resources.files("autopilot").joinpath("data/remus100.toml").read_text(encoding="utf-8")
        return parse_vehicle(text, "built-in remus100.toml")
    return parse_vehicle(read_utf8(path, VehicleFileError), str(Path(path)))
