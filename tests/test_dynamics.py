"""Properties of the 6-DOF plant: mass matrix, kinematics, equilibria, finiteness, integrator order."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.model.dynamics import derivative, mass_matrix, saturate
from autopilot.model.integrate import rk4_step
from autopilot.model.kinematics import J1, J2, GimbalLockError
from autopilot.model.state import NX, PHI, PSI, THETA, P, Q, R, U
from autopilot.model.vehicle import load_vehicle

VEH = load_vehicle()
NEUTRAL = VEH.with_ballast(0.0)
angle = st.floats(-math.pi, math.pi)
pitch = st.floats(-math.radians(85), math.radians(85))


def test_mass_matrix_symmetric_positive_definite() -> None:
    M = mass_matrix(VEH)
    assert np.allclose(M, M.T, atol=0.0)
    assert np.all(np.linalg.eigvalsh(M) > 0.0)


@given(st.floats(0.5, 2.0), st.floats(0.5, 2.0), st.floats(0.5, 2.0))
def test_mass_matrix_spd_under_scaled_added_mass(a: float, b: float, c: float) -> None:
    v = VEH.scaled({"Y_vdot": a, "Z_wdot": a, "M_qdot": b, "N_rdot": b, "K_pdot": c, "X_udot": c})
    M = mass_matrix(v)
    assert np.allclose(M, M.T)
    assert np.all(np.linalg.eigvalsh(M) > 0.0)


@given(angle, pitch, angle)
def test_J1_is_a_rotation(phi: float, theta: float, psi: float) -> None:
    R_ = J1(phi, theta, psi)
    assert np.allclose(R_.T @ R_, np.eye(3), atol=1e-12)
    assert np.linalg.det(R_) == pytest.approx(1.0, abs=1e-12)


@given(angle, pitch, angle, st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1))
def test_J2_consistent_with_time_derivative_of_J1(
    phi: float, theta: float, psi: float, p: float, q: float, r: float
) -> None:
    # d/dt J1(eta2(t)) = J1 S(omega) when eta2_dot = J2 omega (Fossen eq. 2.56).
    w = np.array([p, q, r])
    eta = np.array([phi, theta, psi])
    rate = J2(phi, theta) @ w
    h = 1e-6
    dJ = (J1(*(eta + h * rate)) - J1(*(eta - h * rate))) / (2 * h)
    S = np.array([[0.0, -r, q], [r, 0.0, -p], [-q, p, 0.0]])
    assert np.allclose(J1(*eta).T @ dJ, S, atol=1e-6)


def test_J2_singularity_is_reported() -> None:
    with pytest.raises(GimbalLockError, match="90"):
        J2(0.0, math.pi / 2)
    x = np.zeros(NX)
    x[THETA] = -math.pi / 2
    with pytest.raises(GimbalLockError):
        derivative(x, np.zeros(3), VEH)


def test_rest_and_level_with_b_equal_w_is_an_equilibrium() -> None:
    assert np.all(derivative(np.zeros(NX), np.zeros(3), NEUTRAL) == 0.0)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_small_roll_or_pitch_at_rest_is_restored(sign: float) -> None:
    x = np.zeros(NX)
    x[PHI] = sign * math.radians(5)
    assert np.sign(derivative(x, np.zeros(3), NEUTRAL)[P]) == -sign
    x = np.zeros(NX)
    x[THETA] = sign * math.radians(5)
    assert np.sign(derivative(x, np.zeros(3), NEUTRAL)[Q]) == -sign


@settings(max_examples=300)
@given(
    st.lists(st.floats(-3.0, 3.0), min_size=6, max_size=6),
    angle,
    st.floats(-math.radians(89), math.radians(89)),
    angle,
    st.floats(-0.5, 0.5),
    st.floats(-0.5, 0.5),
    st.floats(-20.0, 20.0),
)
def test_derivative_finite_over_envelope(
    nu: list[float], phi: float, theta: float, psi: float, ds: float, dr: float, thrust: float
) -> None:
    """Envelope: |u v w| <= 3 m/s, |p q r| <= 3 rad/s, |theta| <= 89 deg, |fins| <= 0.5 rad, |X| <= 20 N."""
    x = np.zeros(NX)
    x[0:6] = nu
    x[PHI], x[THETA], x[PSI] = phi, theta, psi
    assert np.all(np.isfinite(derivative(x, np.array([ds, dr, thrust]), VEH)))


def test_simulated_from_rest() -> None:
    x = np.zeros(NX)
    Uin = np.array([0.0, 0.0, 3.86])
    assert np.all(np.isfinite(derivative(x, Uin, VEH)))
    for _ in range(500):
        x = rk4_step(lambda s: derivative(s, Uin, NEUTRAL), x, 0.01)
    assert 0.5 < x[U] < 1.6


def test_rk4_fourth_order() -> None:
    x0 = np.zeros(NX)
    x0[U] = 1.5
    Uin = np.array([math.radians(3), math.radians(5), 3.86])

    def run(dt: float) -> np.ndarray:
        x = x0.copy()
        for _ in range(round(2.0 / dt)):
            x = rk4_step(lambda s: derivative(s, Uin, VEH), x, dt)
        return x

    ref = run(0.0025)
    e1 = np.linalg.norm(run(0.08) - ref)
    e2 = np.linalg.norm(run(0.04) - ref)
    assert 12.0 < e1 / e2 < 20.0


def test_saturate_applies_limits_and_copies() -> None:
    Uin = np.array([1.0, -1.0, 50.0])
    out = saturate(Uin, VEH)
    assert out == pytest.approx([math.radians(13.6), -math.radians(13.6), 10.0])
    assert Uin[0] == 1.0
    assert saturate(np.array([0.0, 0.0, -3.0]), VEH)[2] == 0.0


def test_positive_rudder_turns_to_port_and_positive_stern_plane_pitches_nose_down() -> None:
    x = np.zeros(NX)
    x[U] = 1.5
    d = derivative(x, np.array([0.0, math.radians(5), 0.0]), NEUTRAL)
    assert d[R] < 0.0
    d = derivative(x, np.array([math.radians(5), 0.0, 0.0]), NEUTRAL)
    assert d[Q] < 0.0
