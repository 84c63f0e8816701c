"""The compiled plant equals autopilot.model.dynamics: derivative, RK4 step and Jacobian."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from autopilot.model.dynamics import derivative
from autopilot.model.integrate import rk4_step
from autopilot.model.kinematics import GimbalLockError
from autopilot.model.lpv import pack_params
from autopilot.model.plant_jit import JitPlant, derivative_into, rk4_into, rk4_linearised_into, rk4_transition_into
from autopilot.model.state import NX, THETA
from autopilot.model.vehicle import load_vehicle

VEH = load_vehicle()
BALLASTS = (0.0, -7.0, 2.26, -6.63)
PLANTS = {b: JitPlant(VEH.with_ballast(b)) for b in BALLASTS}


def _state(speed: float, vel: float, rate: float) -> st.SearchStrategy[np.ndarray]:
    lo = np.array([-speed, -vel, -vel, -rate, -rate, -rate, -math.pi, -1.5, -math.pi, -100.0, -100.0, -5.0])
    return st.tuples(*(st.floats(float(a), float(-a) if i != 11 else 200.0) for i, a in enumerate(lo))).map(np.array)


states = _state(3.0, 1.5, 2.0)
inputs = st.tuples(st.floats(-0.4, 0.4), st.floats(-0.4, 0.4), st.floats(-5.0, 15.0)).map(np.array)
currents = st.one_of(st.none(), arrays(np.float64, 3, elements=st.floats(-1.0, 1.0)))
ballasts = st.sampled_from(BALLASTS)


def _close(a: np.ndarray, b: np.ndarray, rtol: float) -> bool:
    return bool(np.allclose(a, b, rtol=rtol, atol=rtol * (1.0 + float(np.max(np.abs(b))))))


@settings(max_examples=400)
@given(states, inputs, currents, ballasts)
def test_derivative_equals_dynamics(x: np.ndarray, U: np.ndarray, c: np.ndarray | None, ballast: float) -> None:
    plant = PLANTS[ballast]
    got = plant.derivative(x, U, c)
    want = derivative(x, U, plant.vehicle, c)
    assert _close(got, want, 1e-12), got - want


@settings(max_examples=200)
@given(states, inputs, currents, ballasts, st.floats(1e-3, 0.1))
def test_rk4_equals_integrate_rk4(
    x: np.ndarray, U: np.ndarray, c: np.ndarray | None, ballast: float, dt: float
) -> None:
    x[THETA] = np.clip(x[THETA], -1.3, 1.3)  # keep the RK4 stages away from the singularity
    plant = PLANTS[ballast]
    got = plant.rk4_step(x, U, dt, c)
    want = rk4_step(lambda s: derivative(s, U, plant.vehicle, c), x, dt)
    assert _close(got, want, 1e-12), got - want


@settings(max_examples=100)
@given(_state(2.5, 1.0, 1.0), inputs, currents)
def test_jacobian_matches_numpy_finite_difference(x: np.ndarray, U: np.ndarray, c: np.ndarray | None) -> None:
    x[THETA] = np.clip(x[THETA], -1.3, 1.3)
    plant = PLANTS[-7.0]  # the thesis' 7 N of reserve buoyancy
    veh = plant.vehicle
    F, G = plant.jacobian(x, U, c)
    # Same step rule as the kernel (6e-6 (1 + |x_j|)): the x|x| drag terms make a plain h-independent
    # comparison differ by O(h) at exactly zero velocity.
    hx, hu = 6e-6 * (1.0 + np.abs(x)), 6e-6 * (1.0 + np.abs(U))
    F_ref = np.column_stack(
        [(derivative(x + e, U, veh, c) - derivative(x - e, U, veh, c)) / (2 * e[j]) for j, e in enumerate(np.diag(hx))]
    )
    G_ref = np.column_stack(
        [(derivative(x, U + e, veh, c) - derivative(x, U - e, veh, c)) / (2 * e[j]) for j, e in enumerate(np.diag(hu))]
    )
    assert _close(F, F_ref, 1e-7)
    assert _close(G, G_ref, 1e-7)
    assert np.all(F[:, 9:] == 0.0)  # f does not depend on the position


def test_kernel_uses_the_lpv_parameter_layout() -> None:
    x = np.array([1.5, 0.1, -0.05, 0.2, 0.1, -0.1, 0.1, 0.2, 0.3, 1.0, 2.0, 3.0])
    U = np.array([0.1, -0.05, 4.0])
    out = np.empty(NX)
    assert derivative_into(x, U, pack_params(VEH), PLANTS[-7.0].Minv, out)
    assert _close(out, derivative(x, U, VEH), 1e-12)


def test_arguments_are_not_modified() -> None:
    x, U, c = np.full(NX, 0.1), np.array([0.1, 0.1, 3.0]), np.array([0.2, 0.1, 0.0])
    x0, U0, c0 = x.copy(), U.copy(), c.copy()
    plant = PLANTS[0.0]
    plant.derivative(x, U, c)
    plant.rk4_step(x, U, 0.01, c)
    plant.jacobian(x, U, c)
    assert np.array_equal(x, x0) and np.array_equal(U, U0) and np.array_equal(c, c0)


def test_gimbal_lock_is_reported() -> None:
    x = np.zeros(NX)
    x[THETA] = math.pi / 2
    plant = PLANTS[0.0]
    for call in (
        lambda: plant.derivative(x, np.zeros(3)),
        lambda: plant.rk4_step(x, np.zeros(3), 0.01),
        lambda: plant.jacobian(x, np.zeros(3)),
    ):
        with pytest.raises(GimbalLockError, match="90"):
            call()
    assert not derivative_into(x, np.zeros(3), plant.params, plant.Minv, np.empty(NX))


def test_shape_errors() -> None:
    with pytest.raises(ValueError, match="expected"):
        PLANTS[0.0].derivative(np.zeros(9), np.zeros(3))


@given(states, inputs, arrays(np.float64, 3, elements=st.floats(-1.0, 1.0)), st.floats(0.001, 0.05))
@settings(max_examples=40, deadline=None)
def test_the_fused_transition_is_bit_for_bit_the_separate_kernels(
    x: np.ndarray, U: np.ndarray, c: np.ndarray, dt: float
) -> None:
    """rk4_transition_into (the EKF predict's one call) = rk4_linearised_into, then 4 rk4_into at c +- dc."""
    plant, dc = PLANTS[0.0], 1e-4
    k, Minv = plant.params, plant.Minv
    x_next, Phi, dx_dc = np.zeros(12), np.zeros((12, 12)), np.zeros((12, 2))
    ok = rk4_transition_into(x, U, k, Minv, c, dt, dc, x_next, Phi, dx_dc)
    x_ref, Phi_ref = np.zeros(12), np.zeros((12, 12))
    assert ok == rk4_linearised_into(x, U, k, Minv, c, dt, x_ref, Phi_ref)
    if not ok:
        return
    c4 = c + np.array([[dc, 0.0, 0.0], [-dc, 0.0, 0.0], [0.0, dc, 0.0], [0.0, -dc, 0.0]])
    hi, lo, cols = np.zeros(12), np.zeros(12), np.zeros((12, 2))
    for j in range(2):
        rk4_into(x, U, k, Minv, c4[2 * j], dt, hi)
        rk4_into(x, U, k, Minv, c4[2 * j + 1], dt, lo)
        cols[:, j] = (hi - lo) / (2.0 * dc)
    assert np.array_equal(x_next, x_ref) and np.array_equal(Phi, Phi_ref)
    assert np.array_equal(dx_dc, cols, equal_nan=True)
