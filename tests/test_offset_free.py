"""Offset-free, actuator-aware LPV-MPC (issue 12), in-process on the actuator-model plant.

A constant ocean current, a ballast error or a ±20 % coefficient mismatch leaves no steady tracking error: the
current enters the prediction (relative velocity in the quasi-LPV model), the lumped body-acceleration biases
are estimated by the controller's observer. The fin increments never exceed what the fins can slew in a tick.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.control.base import Array, Disturbance, Supervisor, Tick
from autopilot.control.factory import Kind, actuator_du_max, build_controller, mpc_settings
from autopilot.model.actuators import ActuatorModel
from autopilot.model.vehicle import Vehicle, load_vehicle
from sitl.runner import run_in_process
from sitl.scenario import Scenario, parse_scenario
from tests.support.scenarios import cruise

NOMINAL = load_vehicle().with_ballast(0.0)


def constant_scenario(r_deg_s: float, current_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Scenario:
    """Constant references after a gentle 5 s ramp into a steady turn (or a straight run)."""
    ramp = f"table = [{{ t_s = 0.0, value = 0.0 }}, {{ t_s = 5.0, value = {r_deg_s} }}]"
    sc = parse_scenario(cruise("constant", 30.0, ramp))
    return dataclasses.replace(sc, current_ned_m_s=current_ned)


class Untold:
    """The controller without the disturbance information (the current is then only seen by the observer)."""

    def __init__(self, inner: Supervisor) -> None:
        self.inner = inner
        self.mode = inner.mode

    def reset(self, u_prev: Array) -> None:
        self.inner.reset(u_prev)

    def step(self, x: Array, ref: Array, disturbance: Disturbance | None = None, preview: Array | None = None) -> Tick:
        return self.inner.step(x, ref, None, preview)


def steady_error(
    scenario: Scenario,
    plant: Vehicle,
    observer_tau_s: float | None = 0.5,
    told: bool = True,
    thrust_lag: bool = False,
) -> tuple[float, float, float]:
    """Mean tracking error [u m/s, q deg/s, r deg/s] over the last 5 s, the controller on the nominal model."""
    mpc = {"observer_tau_s": observer_tau_s, "thrust_lag": thrust_lag}
    sup = build_controller(Kind.LPV_MPC, NOMINAL, {"mpc": mpc})
    ctrl = sup if told else Untold(sup)
    res = run_in_process(
        scenario,
        Kind.LPV_MPC,
        vehicle=NOMINAL,
        plant_vehicle=plant,
        controller=ctrl,  # type: ignore[arg-type]  # Untold has the Supervisor's interface
        progress=False,
    )
    e = (res.log.refs - res.log.states[:, [0, 4, 5]])[-500:].mean(axis=0)
    return float(e[0]), math.degrees(float(e[1])), math.degrees(float(e[2]))


def mismatched_plant(seed: int) -> Vehicle:
    """Every hydrodynamic coefficient scaled by a factor drawn from [0.8, 1.2]."""
    rng = np.random.default_rng(seed)
    names = [f.name for f in dataclasses.fields(NOMINAL.hydro)]
    return NOMINAL.scaled({n: float(rng.uniform(0.8, 1.2)) for n in names})


def assert_offset_free(err: tuple[float, float, float]) -> None:
    assert abs(err[0]) < 2e-3, err  # m/s
    assert abs(err[1]) < 2e-3 and abs(err[2]) < 2e-3, err  # deg/s


def test_known_current_leaves_no_steady_error() -> None:
    assert_offset_free(steady_error(constant_scenario(0.0, (0.0, 0.3, 0.0)), NOMINAL, observer_tau_s=None))


def test_untold_current_is_taken_out_by_the_observer() -> None:
    # Slower: the untold current excites a slow roll oscillation (period ~40 s) that the biases follow.
    sc = dataclasses.replace(constant_scenario(0.0, (0.2, -0.2, 0.0)), duration_s=60.0)
    assert_offset_free(steady_error(sc, NOMINAL, told=False))


def test_ballast_error_leaves_no_steady_error() -> None:
    plant = NOMINAL.with_ballast(5.0)
    sc = constant_scenario(3.0)
    without = steady_error(sc, plant, observer_tau_s=None)
    assert abs(without[1]) > 1e-2  # the model error shows as a pitch-rate offset without the observer
    assert_offset_free(steady_error(sc, plant))


def test_coefficient_mismatch_leaves_no_steady_error() -> None:
    plant = mismatched_plant(3)
    sc = constant_scenario(3.0)
    without = steady_error(sc, plant, observer_tau_s=None)
    assert abs(without[2]) > 3e-2  # a yaw-rate offset without the observer
    assert_offset_free(steady_error(sc, plant))


def test_the_lag_aware_prediction_is_offset_free_too() -> None:
    # A straight run: in a turn the current turns in the body frame, and nothing is steady.
    sc = constant_scenario(0.0, (0.0, 0.2, 0.0))
    assert_offset_free(steady_error(sc, mismatched_plant(4).with_ballast(3.0), thrust_lag=True))


@settings(max_examples=50, deadline=None)
@given(st.floats(1.0, 200.0), st.floats(1e-3, 0.1), st.lists(st.floats(1e-4, 0.1), min_size=3, max_size=3))
def test_increment_limit_is_the_tighter_of_du_max_and_rate_times_ts(
    rate_deg_s: float, dt_s: float, du: list[float]
) -> None:
    veh = dataclasses.replace(NOMINAL, limits=dataclasses.replace(NOMINAL.limits, fin_rate_max_deg_s=rate_deg_s))
    got = actuator_du_max(veh, tuple(du), dt_s)
    step = math.radians(rate_deg_s) * dt_s
    assert got == (min(du[0], step), min(du[1], step), du[2])


def test_commanded_fin_increments_never_exceed_rate_times_ts() -> None:
    s = mpc_settings(NOMINAL)
    step = ActuatorModel.of(NOMINAL).fin_step_rad(s.dt_s)
    assert s.du_max[0] == s.du_max[1] == pytest.approx(step)  # 30 deg/s x 10 ms = 0.3 deg < Table 1's 1.6 deg
    # Yaw- and pitch-rate steps that saturate the increments: the commands (and so the fins) move <= rate x Ts.
    sc = parse_scenario(
        'name = "steps"\nduration_s = 6.0\n[initial]\nu_m_s = 1.5\n[reference.u_m_s]\noffset = 1.5\n'
        "[reference.q_deg_s]\nsteps = [{ t_s = 1.0, amplitude = 3.0 }]\n"
        "[reference.r_deg_s]\nsteps = [{ t_s = 1.0, amplitude = -5.0 }, { t_s = 3.5, amplitude = 10.0 }]\n"
    )
    res = run_in_process(sc, Kind.LPV_MPC, vehicle=NOMINAL, progress=False)
    du = np.abs(np.diff(res.log.inputs[:, :2], axis=0))
    assert du.max() == pytest.approx(step, rel=1e-6)  # the limit is reached, and never exceeded
    assert np.all(du <= step * (1.0 + 1e-9))


def test_stagewise_backend_predicts_with_the_disturbance_as_the_condensed_one() -> None:
    """The Riccati backend has no affine terms: it tracks r − y_E instead, the same problem (same plan as GI)."""
    from autopilot.control.mpc import Backend, LpvMpc
    from autopilot.model.lpv import RemusLpv
    from autopilot.model.state import TRACKED

    x = np.array([1.4, 0.02, -0.01, 0.0, 0.01, 0.02, 0.02, 0.05, 0.3])
    d = np.array([0.2, -0.25, 0.0, 0.02, 0.01, -0.03, 0.001, 0.004, -0.006])
    ref = np.array([1.5, 0.02, -0.03])
    plans = []
    for backend in (Backend.GI, Backend.RICCATI):
        mpc = LpvMpc(RemusLpv(NOMINAL), mpc_settings(NOMINAL, {"backend": backend, "observer_tau_s": None}), TRACKED)
        mpc.reset(np.array([0.01, -0.01, 4.0]))
        plans.append(mpc.step(x, ref, disturbance=d, with_plan=True).plan)
    assert plans[0] is not None and plans[1] is not None
    np.testing.assert_allclose(plans[1], plans[0], atol=1e-7)
    assert np.max(np.abs(plans[0])) > 1e-4  # a plan that moves, not zeros on both sides
