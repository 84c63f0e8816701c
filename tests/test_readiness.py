"""Estimator convergence, sensor freshness and the pre-arm checks built on them (autopilot/estimation/readiness)."""

from __future__ import annotations

import numpy as np

from autopilot.estimation.readiness import CONVERGE_WINDOW_S, Convergence, SensorAges, prearm_failure

GOOD_STD = np.full(12, 0.01)
INITIAL_STD = np.array([0.5, 0.5, 0.5, 0.1, 0.1, 0.1, 0.1, 0.1, np.pi, 10.0, 10.0, 1.0])


def test_converged_only_after_the_criteria_held_for_the_window() -> None:
    c = Convergence()
    c.reset(5.0)
    c.observe(5.0, INITIAL_STD, healthy=True)  # initialised without a DVL: speed unknown
    assert not c.converged
    t = 5.01
    while t < 5.01 + CONVERGE_WINDOW_S - 0.02:
        c.observe(t, GOOD_STD, healthy=True)
        assert not c.converged, t
        t += 0.01
    for _ in range(3):
        c.observe(t, GOOD_STD, healthy=True)
        t += 0.01
    assert c.converged


def test_an_unhealthy_step_or_a_reinitialisation_starts_the_window_again() -> None:
    c = Convergence(window_s=0.05)
    c.reset(0.0)
    for k in range(10):
        c.observe(k * 0.01, GOOD_STD, healthy=True)
    assert c.converged
    c.observe(0.10, GOOD_STD, healthy=False)
    assert not c.converged
    c.observe(0.11, GOOD_STD, healthy=True)
    assert not c.converged
    c.reset(0.12)
    c.observe(0.13, GOOD_STD, healthy=True)
    assert not c.converged


def test_a_vehicle_held_at_one_step_is_converged_from_its_first_good_update() -> None:
    c = Convergence()
    c.reset(0.0)
    c.observe(0.0, GOOD_STD, healthy=True)  # lockstep --wait-armed: step 0 re-sent until armed
    assert c.converged
    c.observe(0.0, GOOD_STD, healthy=True)
    assert c.converged
    c.observe(0.01, GOOD_STD, healthy=True)  # time moves: now the window counts
    assert not c.converged


def test_sensor_ages_name_the_stale_sensor() -> None:
    ages = SensorAges()
    assert ages.stale(0.0) == "gyro"  # nothing seen yet
    ages.observe(0.0, {"gyro": True, "attitude": True, "depth": True, "dvl": True})
    assert ages.stale(0.05) is None
    ages.observe(0.5, {"gyro": True, "attitude": True, "depth": True, "dvl": False})
    assert ages.stale(0.5) is None  # the DVL may be 1 s old
    ages.observe(1.5, {"gyro": True, "attitude": False, "depth": True, "dvl": False})
    assert ages.stale(1.5) == "attitude"


def test_prearm_names_the_first_failed_check() -> None:
    assert prearm_failure(False, None, True, True) == "PreArm: vehicle link down"
    assert prearm_failure(True, "dvl", True, True) == "PreArm: dvl not fresh"
    assert prearm_failure(True, None, False, False) == "PreArm: estimator not initialised"
    assert prearm_failure(True, None, True, False) == "PreArm: estimator not converged"
    assert prearm_failure(True, None, True, True) is None


def test_settled_needs_the_whole_window_even_at_the_initialisation_step() -> None:
    c = Convergence(window_s=0.05)
    c.reset(3.0)
    c.observe(3.0, GOOD_STD, healthy=True)
    assert c.converged and not c.settled  # pre-arm may pass on a held vehicle; a failsafe does not clear
    for k in range(1, 7):
        c.observe(3.0 + 0.01 * k, GOOD_STD, healthy=True)
    assert c.settled


def test_a_held_vehicle_needs_a_good_attitude_but_not_yet_a_velocity() -> None:
    c = Convergence()
    c.reset(0.0)
    no_dvl_yet = GOOD_STD.copy()
    no_dvl_yet[:3] = 0.5  # the DVL comes at 5 Hz: not in step 0
    c.observe(0.0, no_dvl_yet, healthy=True)
    assert c.converged and not c.settled
    bad_attitude = no_dvl_yet.copy()
    bad_attitude[8] = 1.0
    c.reset(0.0)
    c.observe(0.0, bad_attitude, healthy=True)
    assert not c.converged
