"""The NMPC peer (CasADi + IPOPT): symbolic dynamics == the plant, the NLP is eq. 21 on Euler shooting, limits held."""

from __future__ import annotations

import importlib.util
import sys
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.control.base import Mode
from autopilot.control.factory import Kind, build_controller, mpc_settings
from autopilot.model.dynamics import derivative
from autopilot.model.state import TRACKED
from autopilot.model.vehicle import Vehicle, load_vehicle

needs_casadi = pytest.mark.skipif(importlib.util.find_spec("casadi") is None, reason="casadi not installed")

# The paper scenario's overrides (sitl/scenarios/paper.toml [controller.mpc]).
PAPER_MPC = {"S": [50.0, 10.0, 1.0], "R": [0.1, 0.1, 0.3]}


@pytest.fixture(scope="module")
def vehicle() -> Vehicle:
    return load_vehicle(None).with_ballast(0.0)


@pytest.fixture(scope="module")
def f_sym(vehicle: Vehicle) -> Any:
    from autopilot.control.nmpc import casadi_dynamics

    return casadi_dynamics(vehicle)


def _state(values: list[float]) -> np.ndarray:
    scale = np.array([2.0, 0.3, 0.3, 0.5, 0.5, 0.5, 1.0, 1.2, 3.0, 10.0, 10.0, 10.0])
    return np.array(values) * scale


@needs_casadi
@settings(max_examples=200)
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=12, max_size=12),
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
)
def test_casadi_dynamics_equal_plant(vehicle: Vehicle, f_sym: Any, xs: list[float], us: list[float]) -> None:
    f = f_sym
    x, U = _state(xs), np.array(us) * np.array([0.24, 0.24, 20.0])
    got = np.asarray(f(x[:9], U, np.zeros(9))).reshape(-1)
    want = derivative(x, U, vehicle)[:9]
    np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-10 * (1.0 + np.max(np.abs(want))))
    # In a current, with lumped biases: the LPV model's disturbance d = [current NED, biases].
    c, b = np.array(us) * 0.3, np.array(xs[:6]) * 0.1
    got = np.asarray(f(x[:9], U, np.concatenate([c, b]))).reshape(-1)
    want = derivative(x, U, vehicle, c)[:9] + np.concatenate([b, np.zeros(3)])
    np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-10 * (1.0 + np.max(np.abs(want))))


@needs_casadi
def test_nlp_is_eq21_on_euler_shooting_and_respects_limits(vehicle: Vehicle) -> None:
    from autopilot.control.nmpc import Nmpc, casadi_dynamics

    s = mpc_settings(vehicle, PAPER_MPC)
    nmpc = Nmpc(vehicle, s)
    f = casadi_dynamics(vehicle)
    Q, S, R = s.weights()
    x = np.zeros(12)
    x[0] = 1.2
    u_prev = np.array([0.0, 0.0, 5.0])
    nmpc.reset(u_prev)
    ref = np.array([1.5, np.radians(3.0), np.radians(-4.0)])  # far enough to saturate the increments
    lo, hi, dmax = np.array(s.u_min), np.array(s.u_max), np.array(s.du_max)
    for _ in range(30):
        out = nmpc.step(x, ref)
        dist = np.zeros(9)
        dist[3:] = nmpc.bias  # the observer's estimate the tick predicted with (it updates first)
        assert out.status.name in ("OK", "INACCURATE") and not out.fallback
        assert np.all(np.abs(out.u - u_prev) <= dmax * (1 + 1e-9))
        assert np.all(out.u >= lo) and np.all(out.u <= hi)
        # The plan held: Euler shooting closes, increments within limits, objective = eq. 21 at the plan.
        plan = nmpc._w.reshape(s.horizon, 12)
        xi, ul, J = x[:9], u_prev, 0.0
        for i in range(s.horizon):
            ui, xn = plan[i, :3], plan[i, 3:]
            np.testing.assert_allclose(xn, xi + s.dt_s * np.asarray(f(xi, ui, dist)).reshape(-1), atol=1e-6)
            du = ui - ul
            assert np.all(np.abs(du) <= dmax + 1e-8)
            e = ref - xn[list(TRACKED)]
            J += 0.5 * du @ R @ du + 0.5 * e @ (S if i == s.horizon - 1 else Q) @ e
            xi, ul = xn, ui
        assert out.cost == pytest.approx(J, rel=1e-6, abs=1e-12)
        x = x + s.dt_s * derivative(x, out.u, vehicle)
        u_prev = out.u
    assert nmpc.failures == 0


@needs_casadi
def test_build_controller_nmpc_engages_with_its_own_mode(vehicle: Vehicle) -> None:
    sup = build_controller(Kind.NMPC, vehicle, {"mpc": PAPER_MPC})
    sup.reset(np.array([0.0, 0.0, 4.0]))
    x = np.zeros(12)
    x[0] = 1.0
    tick = sup.step(x, np.array([1.0, 0.0, 0.0]))
    assert tick.mode is Mode.NMPC and sup.mode is Mode.NMPC
    assert np.all(np.isfinite(tick.u))


def test_missing_casadi_is_a_clear_error(vehicle: Vehicle, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "casadi", None)  # makes `import casadi` fail as if not installed
    monkeypatch.delitem(sys.modules, "autopilot.control.nmpc", raising=False)
    with pytest.raises(RuntimeError, match=r"pip install '\.\[bench\]'"):
        build_controller(Kind.NMPC, vehicle)


@pytest.fixture(scope="module")
def lag_nmpc(vehicle: Vehicle) -> Any:
    """An NMPC that predicts the thrust lag (MpcSettings.thrust_lag), built once (IPOPT set-up takes ~1 s)."""
    from autopilot.control.nmpc import Nmpc

    return Nmpc(vehicle, mpc_settings(vehicle, {"thrust_lag": True}))


@needs_casadi
@settings(max_examples=100, deadline=None)
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=12, max_size=12),
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
    st.floats(0.0, 1.0),
)
def test_nmpc_thrust_lag_steps_as_the_actuator_model_and_as_the_lpv_model(
    vehicle: Vehicle, lag_nmpc: Any, xs: list[float], us: list[float], t: float
) -> None:
    """The NMPC's prediction step with the thrust lag: the 10th state (actual thrust) steps exactly as the
    actuator model steps it, the 9 states by forward Euler of the plant driven by the stepped thrust (what the
    plant holds over the step), and the whole step equals the LPV-MPC's (RemusLpv(thrust_lag=True)) stage."""
    from autopilot.model.actuators import ActuatorModel
    from autopilot.model.lpv import RemusLpv

    act, dt = ActuatorModel.of(vehicle), lag_nmpc.settings.dt_s
    assert lag_nmpc.nx == 10
    lo, hi = vehicle.limits.thrust_min_n, vehicle.limits.thrust_max_n
    x = np.r_[_state(xs)[:9], lo + t * (hi - lo)]
    x[0] = 1.5 + xs[0]  # 0.5-2.5 m/s: above the LPV model's scheduling floor (lpv.U_SCHED_MIN), where it is exact
    U = np.array(us) * np.array([0.2, 0.2, 0.0]) + np.array([0.0, 0.0, lo + 0.5 * (1 + us[2]) * (hi - lo)])
    d = np.r_[np.array(us) * 0.3, np.array(xs[:6]) * 0.1]
    got = np.asarray(lag_nmpc.model_step(x, U, d)).reshape(-1)
    held = act.step(np.array([U[0], U[1], x[9]]), U, dt)  # fins within one step's slew follow at once
    want = np.r_[x[:9] + dt * (derivative(np.r_[x[:9], 0, 0, 0], held, vehicle, d[:3])[:9] + np.r_[d[3:], 0, 0, 0])]
    tol = 1e-10 * (1.0 + np.max(np.abs(want)))
    np.testing.assert_allclose(got[:9], want, rtol=0.0, atol=tol)
    assert got[9] == pytest.approx(held[2], abs=1e-12)
    lpv = RemusLpv(vehicle, thrust_lag=True)
    Ad, Bd, Ed = np.zeros((1, 10, 10)), np.zeros((1, 10, 3)), np.zeros((1, 10))
    lpv.schedule(x, U, np.zeros((1, 3)), dt, d, Ad, Bd, Ed)
    np.testing.assert_allclose(got, Ad[0] @ x + Bd[0] @ U + Ed[0], rtol=0.0, atol=tol)


@needs_casadi
def test_nmpc_keeps_the_actual_thrust_and_plans_through_the_lag(vehicle: Vehicle, lag_nmpc: Any) -> None:
    """Closed loop on the actuator-model plant: the NMPC's actual thrust is the plant's after every tick, and
    its plan's thrust states follow T_{i+1} = T_i + alpha (X_i - T_i) from that thrust."""
    from autopilot.model.plant import Plant

    plant = Plant(vehicle)
    x0 = np.zeros(12)
    x0[0] = 1.2
    state = plant.initial(x0)
    nmpc, s = lag_nmpc, lag_nmpc.settings
    nmpc.reset(state.actuators)
    alpha = nmpc.actuators.thrust_gain(s.dt_s)
    ref = np.array([1.6, 0.0, np.radians(2.0)])
    for _ in range(40):
        thrust = state.actuators[2]
        assert nmpc.actual_thrust_n == pytest.approx(thrust, abs=1e-9)
        out = nmpc.step(state.x, ref)
        assert not out.fallback
        plan = nmpc._w.reshape(s.horizon, 3 + 10)
        t_i = thrust
        for i in range(s.horizon):
            t_i = t_i + alpha * (plan[i, 2] - t_i)
            assert plan[i, 3 + 9] == pytest.approx(t_i, abs=1e-6)
        state = plant.step(state, out.u, s.dt_s)
    assert state.x[0] > x0[0]  # it speeds up towards the reference through the lag
