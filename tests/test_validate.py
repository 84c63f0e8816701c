"""Every published validation case passes; the CLI prints the table and the JSON."""

from __future__ import annotations

import pytest

from autopilot.model.vehicle import load_vehicle
from sitl.validate import CaseResult, run_cases

EXPECTED = {
    "steady_surge",
    "rudder_turn_yaw_rate",
    "rudder_turn_surge",
    "roll_equilibrium",
    "roll_period",
    "stern_plane_step_up",
    "stern_plane_step_down",
}


@pytest.fixture(scope="module")
def results() -> dict[str, CaseResult]:
    return {r.name: r for r in run_cases(load_vehicle())}


def test_all_cases_present(results: dict[str, CaseResult]) -> None:
    assert set(results) == EXPECTED


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_case_passes(results: dict[str, CaseResult], name: str) -> None:
    r = results[name]
    assert r.passed, r
    assert abs(r.measured - r.expected) <= r.tolerance


def test_turn_sign_follows_convention(results: dict[str, CaseResult]) -> None:
    assert results["rudder_turn_yaw_rate"].measured < 0.0  # +rudder turns to port
