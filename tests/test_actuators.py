"""The actuator model and the one plant step every simulator uses."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.model.actuators import ActuatorModel, trim_position, trim_thrust_n
from autopilot.model.plant import Plant
from autopilot.model.plant_jit import JitPlant
from autopilot.model.vehicle import load_vehicle

VEH = load_vehicle()
ACT = ActuatorModel.of(VEH)
DT = 0.01
FIN = ACT.fin_max_rad
EPS = 1e-12

fins = st.floats(-FIN, FIN)
thrusts = st.floats(ACT.thrust_min_n, ACT.thrust_max_n)
any_cmd = st.floats(-1e3, 1e3)


def test_model_comes_from_the_vehicle_file() -> None:
    lim = VEH.limits
    assert ACT.fin_max_rad == pytest.approx(math.radians(lim.fin_max_deg))
    assert ACT.fin_rate_rad_s == pytest.approx(math.radians(lim.fin_rate_max_deg_s))
    assert (ACT.thrust_min_n, ACT.thrust_max_n) == (lim.thrust_min_n, lim.thrust_max_n)
    assert ACT.thrust_time_constant_s == lim.thrust_time_constant_s
    assert ACT.fin_step_rad(DT) == pytest.approx(math.radians(lim.fin_rate_max_deg_s) * DT)


@settings(max_examples=300, deadline=None)
@given(st.tuples(fins, fins, thrusts), st.tuples(any_cmd, any_cmd, any_cmd), st.floats(1e-4, 0.1))
def test_step_never_exceeds_slew_or_limits(pos: tuple[float, ...], cmd: tuple[float, ...], dt: float) -> None:
    p0, c = np.array(pos), np.array(cmd)
    before = (p0.copy(), c.copy())
    p1 = ACT.step(p0, c, dt)
    assert np.array_equal(p0, before[0]) and np.array_equal(c, before[1])  # arguments untouched
    assert np.all(np.abs(p1[:2] - p0[:2]) <= ACT.fin_step_rad(dt) + EPS)
    assert np.all(np.abs(p1[:2]) <= FIN + EPS)
    assert ACT.thrust_min_n - EPS <= p1[2] <= ACT.thrust_max_n + EPS


@settings(max_examples=100, deadline=None)
@given(st.tuples(fins, fins, thrusts), st.tuples(any_cmd, any_cmd, any_cmd))
def test_positions_reach_the_saturated_command(pos: tuple[float, ...], cmd: tuple[float, ...]) -> None:
    p, c = np.array(pos), np.array(cmd)
    slew_steps = math.ceil(2 * FIN / ACT.fin_step_rad(DT)) + 1
    lag_steps = math.ceil(30 * ACT.thrust_time_constant_s / DT)
    for _ in range(max(slew_steps, lag_steps)):
        p = ACT.step(p, c, DT)
    np.testing.assert_allclose(p, ACT.saturate(c), atol=1e-9)


def test_fin_slews_at_the_rate_limit() -> None:
    p = np.array([0.0, 0.0, 5.0])
    out = [p := ACT.step(p, np.array([1.0, -1.0, 5.0]), DT) for _ in range(200)]
    stern = np.array([o[0] for o in out])
    n_ramp = int(FIN / ACT.fin_step_rad(DT))
    np.testing.assert_allclose(stern[:n_ramp], ACT.fin_step_rad(DT) * np.arange(1, n_ramp + 1), rtol=1e-12)
    assert stern[-1] == FIN and out[-1][1] == -FIN


def test_thrust_lag_is_first_order() -> None:
    """A thrust step follows 1 - exp(-t / tau) exactly at the sample instants (zero-order hold)."""
    tau = ACT.thrust_time_constant_s
    p = np.array([0.0, 0.0, 0.0])
    thrust = []
    for _ in range(100):
        p = ACT.step(p, np.array([0.0, 0.0, 8.0]), DT)
        thrust.append(p[2])
    t = DT * np.arange(1, 101)
    np.testing.assert_allclose(thrust, 8.0 * (1.0 - np.exp(-t / tau)), rtol=1e-9)
    assert ActuatorModel(FIN, 1.0, 0.0, 10.0, 0.0).step(np.zeros(3), np.array([0.0, 0.0, 4.0]), DT)[2] == 4.0


def test_bad_limits_are_refused() -> None:
    with pytest.raises(ValueError):
        ActuatorModel(FIN, 0.0, 0.0, 10.0, 0.1)
    with pytest.raises(ValueError):
        ActuatorModel(FIN, 1.0, 5.0, 5.0, 0.1)


def test_trim_holds_the_speed() -> None:
    assert trim_thrust_n(VEH, 1.5) == pytest.approx(-VEH.hydro.X_uu * 2.25)
    assert trim_thrust_n(VEH, 100.0) == VEH.limits.thrust_max_n
    x0 = np.zeros(12)
    x0[0] = 1.5
    plant = Plant(VEH.with_ballast(0.0))  # neutral: nothing but drag acts on a straight run
    s = plant.initial(x0)
    np.testing.assert_array_equal(s.actuators, trim_position(VEH, 1.5))
    for _ in range(100):
        s = plant.step(s, s.actuators, DT)
    assert s.x[0] == pytest.approx(1.5, abs=1e-3)


def test_plant_step_is_actuators_then_rigid_body() -> None:
    cur = np.array([0.1, -0.2, 0.0])
    plant, body = Plant(VEH, cur), JitPlant(VEH)
    x0 = np.zeros(12)
    x0[0] = 1.5
    s = plant.initial(x0)
    cmd = np.array([0.2, -0.2, 9.0])
    s1 = plant.step(s, cmd, DT)
    applied = ACT.step(s.actuators, cmd, DT)
    np.testing.assert_array_equal(s1.actuators, applied)
    np.testing.assert_array_equal(s1.x, body.rk4_step(x0, applied, DT, cur))
    jammed = plant.step(s, cmd, DT, stuck_fin=(1, 0.05))
    assert jammed.actuators[1] == 0.05 and jammed.actuators[0] == applied[0]
