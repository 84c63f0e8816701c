"""The quasi-LPV model equals the plant: A(x) x + B(x) U + e(x, d) == derivative(x, U, current) + [b; 0] for
|u| >= 0.2 m/s, in still water (e = 0) and in an ocean current with lumped biases b."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.model.dynamics import derivative
from autopilot.model.lpv import ND, U_SCHED_MIN, RemusLpv
from autopilot.model.vehicle import load_vehicle

VEH = load_vehicle()
MODEL = RemusLpv(VEH)
speed = st.one_of(st.floats(U_SCHED_MIN, 3.0), st.floats(-3.0, -U_SCHED_MIN))
vel = st.floats(-1.5, 1.5)
rate = st.floats(-2.0, 2.0)


@settings(max_examples=500)
@given(
    speed,
    vel,
    vel,
    rate,
    rate,
    rate,
    st.floats(-math.pi, math.pi),
    st.floats(-1.4, 1.4),
    st.floats(-math.pi, math.pi),
    st.floats(-0.3, 0.3),
    st.floats(-0.3, 0.3),
    st.floats(-5.0, 15.0),
    st.sampled_from([0.0, 7.0, -6.63]),
)
def test_factorisation_is_exact(
    u: float,
    v: float,
    w: float,
    p: float,
    q: float,
    r: float,
    phi: float,
    theta: float,
    psi: float,
    ds: float,
    dr: float,
    thrust: float,
    ballast: float,
) -> None:
    veh = VEH.with_ballast(ballast)
    model = RemusLpv(veh)
    x = np.array([u, v, w, p, q, r, phi, theta, psi, 0.0, 0.0, 0.0])
    Uin = np.array([ds, dr, thrust])
    A, B, e = model.matrices(x)
    assert not np.any(e)
    lhs = A @ x[:9] + B @ Uin
    rhs = derivative(x, Uin, veh)[:9]
    assert np.allclose(lhs, rhs, rtol=1e-12, atol=1e-11), lhs - rhs


current = st.floats(-0.5, 0.5)
bias = st.lists(st.floats(-0.2, 0.2), min_size=6, max_size=6)


@settings(max_examples=500)
@given(
    speed,
    st.tuples(vel, vel, rate, rate, rate),
    st.tuples(st.floats(-math.pi, math.pi), st.floats(-1.4, 1.4), st.floats(-math.pi, math.pi)),
    st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-5.0, 15.0)),
    st.tuples(current, current, st.floats(-0.1, 0.1)),
    bias,
    st.sampled_from([0.0, 7.0, -6.63]),
)
def test_factorisation_is_exact_in_a_current_with_biases(
    u: float,
    vw_pqr: tuple[float, ...],
    angles: tuple[float, float, float],
    inputs: tuple[float, float, float],
    current_ned: tuple[float, float, float],
    b: list[float],
    ballast: float,
) -> None:
    veh = VEH.with_ballast(ballast)
    model = RemusLpv(veh)
    x = np.array([u, *vw_pqr, *angles, 0.0, 0.0, 0.0])
    Uin, c = np.array(inputs), np.array(current_ned)
    d = np.concatenate([c, b])
    A, B, e = model.matrices(x, d)
    lhs = A @ x[:9] + B @ Uin + e
    rhs = derivative(x, Uin, veh, c)[:9] + np.concatenate([b, np.zeros(3)])
    assert np.allclose(lhs, rhs, rtol=1e-12, atol=1e-11), lhs - rhs


def test_input_columns_are_in_plant_order() -> None:
    x = np.zeros(9)
    x[0] = 1.5
    _, B, _ = MODEL.matrices(x)
    # Stern plane (col 0) acts in heave/pitch, rudder (col 1) in sway/yaw, thrust (col 2) in surge/roll.
    assert B[4, 0] < 0.0 and B[5, 0] == 0.0
    assert B[5, 1] < 0.0 and B[4, 1] == 0.0
    assert B[0, 2] > 0.0 and B[3, 2] < 0.0


def test_schedule_is_forward_euler_of_the_model() -> None:
    N, dt = 5, 0.01
    x0 = np.array([1.5, 0.01, -0.02, 0.05, 0.03, -0.04, 0.1, 0.05, 0.3])
    u_prev = np.array([0.05, -0.02, 4.0])
    du = np.tile([0.01, 0.005, 0.1], (N, 1))
    Ad, Bd, Ed = np.zeros((N, 9, 9)), np.zeros((N, 9, 3)), np.zeros((N, 9))
    d = np.array([0.2, -0.1, 0.0, 0.01, 0.0, -0.02, 0.0, 0.003, -0.004])
    assert d.size == ND
    MODEL.schedule(x0, u_prev, du, dt, d, Ad, Bd, Ed)
    x, u = x0.copy(), u_prev.copy()
    for i in range(N):
        A, B, e = MODEL.matrices(x, d)
        assert np.allclose(Ad[i], np.eye(9) + A * dt)
        assert np.allclose(Bd[i], B * dt)
        assert np.allclose(Ed[i], e * dt)
        u = u + du[i]
        x = Ad[i] @ x + Bd[i] @ u + Ed[i]


def test_thrust_lag_state_is_the_actuator_model_and_euler_of_the_plant() -> None:
    """With thrust_lag the 10th state is the actual thrust: T+ = T + alpha (T_cmd - T) as the actuator model steps
    it, and the 9 states step by forward Euler of the plant driven by T+ (what the plant holds over the step)."""
    from autopilot.model.actuators import ActuatorModel

    model = RemusLpv(VEH, thrust_lag=True)
    assert model.nx == 10 and RemusLpv(VEH).nx == 9
    N, dt = 4, 0.01
    x = np.array([1.5, 0.01, -0.02, 0.05, 0.03, -0.04, 0.1, 0.05, 0.3, 2.5])
    u_prev = np.array([0.05, -0.02, 4.0])
    du = np.tile([0.001, 0.002, 0.3], (N, 1))
    d = np.array([0.1, 0.2, 0.0, 0.01, 0.0, -0.02, 0.0, 0.003, -0.004])
    Ad, Bd, Ed = np.zeros((N, 10, 10)), np.zeros((N, 10, 3)), np.zeros((N, 10))
    model.schedule(x, u_prev, du, dt, d, Ad, Bd, Ed)
    act = ActuatorModel.of(VEH)
    u = u_prev.copy()
    for i in range(N):
        u = u + du[i]
        held = act.step(np.array([u[0], u[1], x[9]]), u, dt)  # fins within their step: they follow at once
        A, B, e = MODEL.matrices(x[:9], d)
        want = np.r_[x[:9] + dt * (A @ x[:9] + B @ held + e), held[2]]
        x = Ad[i] @ x + Bd[i] @ u + Ed[i]
        np.testing.assert_allclose(x, want, rtol=1e-12, atol=1e-12)
