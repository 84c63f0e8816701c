"""`sitl run --plant-file`: the simulated vehicle flies another vehicle file while the controller keeps its own."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from autopilot.control.factory import Kind
from autopilot.model.vehicle import load_vehicle
from sitl.runner import run_in_process
from sitl.scenario import parse_scenario
from tests.support.scenarios import cruise

COEFF20 = Path(__file__).resolve().parents[1] / "sitl" / "plants" / "remus100_coeff20.toml"

SHORT = cruise("short", 4.0, "steps = [{ t_s = 1.0, amplitude = 3.0 }]")


def test_coeff20_file_is_every_coefficient_off_by_20_percent() -> None:
    nominal, plant = load_vehicle(), load_vehicle(COEFF20)
    for name, value in vars(nominal.hydro).items():
        assert value == 0.0 or abs(getattr(plant.hydro, name) / value - 1.0) == pytest.approx(0.2, abs=1e-4), name
    assert plant.mass == nominal.mass and plant.limits == nominal.limits


def test_in_process_plant_differs_and_the_controller_keeps_the_nominal_model() -> None:
    sc = parse_scenario(SHORT, "short.toml")
    nominal = run_in_process(sc, Kind.PID, progress=False)
    mismatch = run_in_process(sc, Kind.PID, progress=False, plant_vehicle=load_vehicle(COEFF20))
    assert mismatch.vehicle.hydro == load_vehicle(COEFF20).hydro
    assert mismatch.limits == nominal.limits
    assert not np.allclose(mismatch.log.states, nominal.log.states)
