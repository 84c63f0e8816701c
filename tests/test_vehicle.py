"""Vehicle description loading: the built-in file, a second file, and every kind of bad file."""

from __future__ import annotations

import dataclasses
from importlib import resources
from pathlib import Path

import pytest

from autopilot.model.vehicle import Hydrodynamics, VehicleFileError, load_vehicle, parse_vehicle

DEFAULT_TEXT = resources.files("autopilot").joinpath("data/remus100.toml").read_text(encoding="utf-8")


def test_builtin_is_prestero_appendix_b() -> None:
    v = load_vehicle()
    assert v.mass.weight_n == 299.0
    assert v.mass.buoyancy_n == v.mass.weight_n  # trimmed neutral: what the SITL's scenarios fly by default
    assert v.hydro.Z_ww == -131.0
    assert v.hydro.Y_vv == -1310.0
    assert v.limits.fin_max_deg == 13.6
    assert v.propeller.torque_per_thrust_m == pytest.approx(-0.543 / 3.86)


def test_every_field_has_a_unit() -> None:
    v = load_vehicle()
    for part in (v.mass, v.centres, v.hydro, v.propeller, v.limits):
        for f in dataclasses.fields(part):
            assert f.metadata.get("unit"), f"{type(part).__name__}.{f.name} has no unit"


def test_second_file_loads_in_place_of_default(tmp_path: Path) -> None:
    p = tmp_path / "heavy.toml"
    p.write_text(DEFAULT_TEXT.replace("Z_ww = -131.0", "Z_ww = -1310.0"))
    v = load_vehicle(p)
    assert v.hydro.Z_ww == -1310.0
    assert v.source == str(p)


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda t: t.replace("Z_ww = -131.0", ""), "hydrodynamics.Z_ww"),
        (lambda t: t.replace("Z_ww = -131.0", "Z_vw = -131.0"), "hydrodynamics.Z_vw"),
        (lambda t: t.replace("M_qq = -188.0", "M_qq = -188.0\nM_qqq = 1.0"), "hydrodynamics.M_qqq"),
        (lambda t: t.replace("mass_kg = 30.48", 'mass_kg = "heavy"'), "mass.mass_kg"),
        (lambda t: t.replace("mass_kg = 30.48", "mass_kg = true"), "mass.mass_kg"),
        (lambda t: t.replace("mass_kg = 30.48", "mass_kg = nan"), "mass.mass_kg"),
        (lambda t: t.replace("mass_kg = 30.48", "mass_kg = -1.0"), "mass.mass_kg"),
        (lambda t: t.replace("[limits]", "[limitz]"), "limitz"),
        (lambda t: t.replace("thrust_max_n = 10.0", "thrust_max_n = -1.0"), "limits.thrust_max_n"),
    ],
)
def test_bad_field_is_named(tmp_path: Path, edit: object, field: str) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(edit(DEFAULT_TEXT))  # type: ignore[operator]
    with pytest.raises(VehicleFileError) as info:
        load_vehicle(p)
    assert info.value.field_name == field
    assert str(p) in str(info.value)
    assert field in str(info.value)


def test_not_toml_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(VehicleFileError, match="not valid TOML"):
        parse_vehicle("[mass\nweight_n = 1", "x.toml")
    with pytest.raises(VehicleFileError, match="cannot read"):
        load_vehicle(tmp_path / "absent.toml")


def test_scaled_rejects_unknown_coefficient() -> None:
    v = load_vehicle()
    assert v.scaled({"M_qq": 0.5}).hydro.M_qq == pytest.approx(-94.0)
    with pytest.raises(KeyError):
        v.scaled({"M_qqq": 0.5})
    assert {f.name for f in dataclasses.fields(Hydrodynamics)} >= {"X_uu", "N_uudr"}
