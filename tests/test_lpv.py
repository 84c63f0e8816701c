"""The quasi-LPV model equals the plant: A(x) x + B(x) U == derivative(x, U) for |u| >= 0.2 m/s."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.model.dynamics import derivative
from autopilot.model.lpv import U_SCHED_MIN, RemusLpv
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
    A, B = model.matrices(x)
    lhs = A @ x[:9] + B @ Uin
    rhs = derivative(x, Uin, veh)[:9]
    assert np.allclose(lhs, rhs, rtol=1e-12, atol=1e-11), lhs - rhs


def test_input_columns_are_in_plant_order() -> None:
    x = np.zeros(9)
    x[0] = 1.5
    _, B = MODEL.matrices(x)
    # Stern plane (col 0) acts in heave/pitch, rudder (col 1) in sway/yaw, thrust (col 2) in surge/roll.
    assert B[4, 0] < 0.0 and B[5, 0] == 0.0
    assert B[5, 1] < 0.0 and B[4, 1] == 0.0
    assert B[0, 2] > 0.0 and B[3, 2] < 0.0


def test_schedule_is_forward_euler_of_the_model() -> None:
    N, dt = 5, 0.01
    x0 = np.array([1.5, 0.01, -0.02, 0.05, 0.03, -0.04, 0.1, 0.05, 0.3])
    u_prev = np.array([0.05, -0.02, 4.0])
    du = np.tile([0.01, 0.005, 0.1], (N, 1))
    Ad, Bd = np.zeros((N, 9, 9)), np.zeros((N, 9, 3))
    MODEL.schedule(x0, u_prev, du, dt, Ad, Bd)
    x, u = x0.copy(), u_prev.copy()
    for i in range(N):
        A, B = MODEL.matrices(x)
        assert np.allclose(Ad[i], np.eye(9) + A * dt)
        assert np.allclose(Bd[i], B * dt)
        u = u + du[i]
        x = Ad[i] @ x + Bd[i] @ u
