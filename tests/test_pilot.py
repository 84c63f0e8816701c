"""The mode in force and the failsafe actions (autopilot/manager/pilot.py)."""

from __future__ import annotations

import numpy as np

from autopilot.manager.modes import FlightMode, Sticks
from autopilot.manager.pilot import FailsafeAction, Pilot
from autopilot.model.state import PSI, THETA, U, Z

GUIDED_REF = np.array([1.3, 0.01, -0.02])


def _x(depth: float = 10.0, psi: float = 0.5) -> np.ndarray:
    x = np.zeros(12)
    x[U], x[Z], x[PSI], x[THETA] = 1.5, depth, psi, 0.05
    return x


def test_guided_follows_the_setpoints_and_manual_the_sticks() -> None:
    p = Pilot()
    assert p.mode is FlightMode.GUIDED and p.takes_setpoints and not p.takes_sticks
    assert np.array_equal(p.references(_x(), GUIDED_REF, 0.01), GUIDED_REF)
    p.set_mode(FlightMode.MANUAL, _x())
    p.on_sticks(Sticks(forward=0.5, yaw=1.0))
    ref = p.references(_x(), GUIDED_REF, 0.01)
    assert ref[0] > 0.0 and ref[2] > 0.0 and p.takes_sticks


def test_hold_failsafe_holds_depth_and_heading_at_its_speed_ignoring_sticks() -> None:
    p = Pilot()
    p.set_mode(FlightMode.MANUAL, _x())
    p.on_sticks(Sticks(forward=1.0, vertical=-1.0, yaw=1.0))
    p.failsafe(FailsafeAction.HOLD, 1.1, _x(depth=12.0, psi=0.3))
    assert p.mode is FlightMode.DEPTH_HOLD and p.intended is FlightMode.MANUAL and p.in_failsafe
    assert not p.takes_sticks
    assert p.hold is not None and p.hold.depth_m == 12.0 and p.hold.heading_rad == 0.3
    ref = p.references(_x(depth=12.0, psi=0.3), GUIDED_REF, 0.01)
    assert ref[0] == 1.1 and abs(ref[2]) < 1e-9  # on heading: no turn although the yaw stick is hard over
    assert p.hold.depth_m == 12.0  # the vertical stick moved nothing
    p.clear_failsafe(_x())
    assert p.mode is FlightMode.MANUAL and not p.in_failsafe


def test_surface_failsafe_and_latched_surfacing() -> None:
    p = Pilot()
    p.failsafe(FailsafeAction.SURFACE, 1.0, _x())
    assert p.mode is FlightMode.SURFACE and p.intended is FlightMode.GUIDED
    assert p.references(_x(), GUIDED_REF, 0.01)[1] > 0.0  # nose up
    p.clear_failsafe(_x())
    assert p.mode is FlightMode.GUIDED
    p.surface_latched(_x())
    p.clear_failsafe(_x())
    assert p.mode is FlightMode.SURFACE and p.intended is FlightMode.SURFACE
    p.set_mode(FlightMode.DEPTH_HOLD, _x())
    assert p.mode is FlightMode.DEPTH_HOLD
