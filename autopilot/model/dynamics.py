"""REMUS 100 6-DOF nonlinear dynamics (Prestero 2001, Ch. 3 force summation), as pure functions.

``derivative(x, U, vehicle)`` returns dx/dt for the 12-state plant of :mod:`autopilot.model.state`. The equations are
the thesis' rigid-body equations about the CB origin with the CG offset r_G, with Prestero's hydrodynamic force
sums moved to the right-hand side and the acceleration-dependent terms collected in the constant mass matrix M:

    M nu_dot = f(nu, eta2) + g(u) U,     eta_dot = J(eta2) nu                    (paper eq. 7)

The paper's eqs. 3 and 8-10 restate these with errors (J1 misses a cos(phi), several f-terms and the column
order of g differ); this module follows the thesis form and is the authority for the rest of the product.
Nothing here divides by u, so the vehicle can be simulated from rest.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from autopilot.model.kinematics import J1, J2
from autopilot.model.state import NX
from autopilot.model.vehicle import Vehicle

Array = NDArray[np.float64]


@lru_cache(maxsize=32)
def _mass_matrix_cached(vehicle: Vehicle) -> tuple[Array, Array]:
    m = vehicle.mass.mass_kg
    xg, yg, zg = vehicle.centres.xg_m, vehicle.centres.yg_m, vehicle.centres.zg_m
    h = vehicle.hydro
    ms = vehicle.mass
    # Rigid body M_RB about the origin (Fossen eq. 3.44 with I_xy = I_xz = I_yz = 0) minus added mass M_A.
    M = np.array(
        [
            [m - h.X_udot, 0.0, 0.0, 0.0, m * zg, -m * yg],
            [0.0, m - h.Y_vdot, 0.0, -m * zg, 0.0, m * xg - h.Y_rdot],
            [0.0, 0.0, m - h.Z_wdot, m * yg, -m * xg - h.Z_qdot, 0.0],
            [0.0, -m * zg, m * yg, ms.ixx_kg_m2 - h.K_pdot, 0.0, 0.0],
            [m * zg, 0.0, -m * xg - h.M_wdot, 0.0, ms.iyy_kg_m2 - h.M_qdot, 0.0],
            [-m * yg, m * xg - h.N_vdot, 0.0, 0.0, 0.0, ms.izz_kg_m2 - h.N_rdot],
        ]
    )
    M_inv = np.linalg.inv(M)
    M.setflags(write=False)
    M_inv.setflags(write=False)
    return M, M_inv


def mass_matrix(vehicle: Vehicle) -> Array:
    """Total mass matrix M = M_RB + M_A (6x6, SI). Read-only; symmetric positive definite for physical data."""
    return _mass_matrix_cached(vehicle)[0]


def mass_matrix_inv(vehicle: Vehicle) -> Array:
    """M^-1, cached per vehicle. Read-only."""
    return _mass_matrix_cached(vehicle)[1]


def hydrostatics(phi: float, theta: float, vehicle: Vehicle) -> tuple[float, float, float, float, float, float]:
    """Restoring forces and moments from W and B (Prestero eq. 3.6), body frame, N and N m."""
    W, B = vehicle.mass.weight_n, vehicle.mass.buoyancy_n
    c = vehicle.centres
    cf, sf, ct, st = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
    return (
        -(W - B) * st,
        (W - B) * ct * sf,
        (W - B) * ct * cf,
        -(c.yg_m * W - c.yb_m * B) * ct * cf - (c.zg_m * W - c.zb_m * B) * ct * sf,
        -(c.zg_m * W - c.zb_m * B) * st - (c.xg_m * W - c.xb_m * B) * ct * cf,
        -(-c.xg_m * W + c.xb_m * B) * ct * sf - (c.yg_m * W - c.yb_m * B) * st,
    )


def forces(x: Array, U: Array, vehicle: Vehicle, current_body: Array | None = None) -> Array:
    """Right-hand side f(nu, eta2) + g(u) U of M nu_dot = ... (N, N m), everything but the mass matrix.

    Rigid-body Coriolis terms use the absolute velocity; hydrodynamic terms use the velocity relative to the
    water, nu_r = nu - [current_body, 0] (an irrotational current; the small term M_A d(nu_c)/dt is neglected).
    """
    u, v, w, p, q, r = (float(x[i]) for i in range(6))
    phi, theta = float(x[6]), float(x[7])
    if current_body is None:
        ur, vr, wr = u, v, w
    else:
        ur, vr, wr = u - float(current_body[0]), v - float(current_body[1]), w - float(current_body[2])
    ds, dr, xprop = float(U[0]), float(U[1]), float(U[2])
    m = vehicle.mass.mass_kg
    Ixx, Iyy, Izz = vehicle.mass.ixx_kg_m2, vehicle.mass.iyy_kg_m2, vehicle.mass.izz_kg_m2
    c = vehicle.centres
    xg, yg, zg = c.xg_m, c.yg_m, c.zg_m
    h = vehicle.hydro
    XHS, YHS, ZHS, KHS, MHS, NHS = hydrostatics(phi, theta, vehicle)
    uu = ur * ur

    # Rigid body (Prestero eq. 3.4, Fossen 3.45), acceleration terms removed (they sit in M).
    X_rb = -m * (wq := w * q) + m * v * r + m * xg * (q * q + r * r) - m * yg * p * q - m * zg * p * r
    Y_rb = -m * (u * r - w * p) + m * yg * (r * r + p * p) - m * zg * q * r - m * xg * q * p
    Z_rb = -m * (v * p - u * q) + m * zg * (p * p + q * q) - m * xg * r * p - m * yg * r * q
    K_rb = -(Izz - Iyy) * q * r - m * (yg * (v * p - u * q) - zg * (u * r - w * p))
    M_rb = -(Ixx - Izz) * r * p - m * (zg * (wq - v * r) - xg * (v * p - u * q))
    N_rb = -(Iyy - Ixx) * p * q - m * (xg * (u * r - w * p) - yg * (wq - v * r))

    # Hydrodynamics (Prestero eqs. 3.30-3.35), relative velocities.
    X_h = h.X_uu * ur * abs(ur) + h.X_wq * wr * q + h.X_qq * q * q + h.X_vr * vr * r + h.X_rr * r * r
    Y_h = (
        h.Y_vv * vr * abs(vr)
        + h.Y_rr * r * abs(r)
        + h.Y_ur * ur * r
        + h.Y_wp * wr * p
        + h.Y_pq * p * q
        + h.Y_uv * ur * vr
    )
    Z_h = (
        h.Z_ww * wr * abs(wr)
        + h.Z_qq * q * abs(q)
        + h.Z_uq * ur * q
        + h.Z_vp * vr * p
        + h.Z_rp * r * p
        + h.Z_uw * ur * wr
    )
    K_h = h.K_pp * p * abs(p)
    M_h = (
        h.M_ww * wr * abs(wr)
        + h.M_qq * q * abs(q)
        + h.M_uq * ur * q
        + h.M_vp * vr * p
        + h.M_rp * r * p
        + h.M_uw * ur * wr
    )
    N_h = (
        h.N_vv * vr * abs(vr)
        + h.N_rr * r * abs(r)
        + h.N_ur * ur * r
        + h.N_wp * wr * p
        + h.N_pq * p * q
        + h.N_uv * ur * vr
    )

    # Control inputs g(u) U: fin lift ~ u^2 delta, propeller thrust and its roll torque.
    K_prop = vehicle.propeller.torque_per_thrust_m * xprop
    return np.array(
        [
            X_rb + XHS + X_h + xprop,
            Y_rb + YHS + Y_h + h.Y_uudr * uu * dr,
            Z_rb + ZHS + Z_h + h.Z_uuds * uu * ds,
            K_rb + KHS + K_h + K_prop,
            M_rb + MHS + M_h + h.M_uuds * uu * ds,
            N_rb + NHS + N_h + h.N_uudr * uu * dr,
        ]
    )


def derivative(x: Array, U: Array, vehicle: Vehicle, current_ned: Array | None = None) -> Array:
    """dx/dt of the 12-state plant for inputs U = [delta_s, delta_r, X_prop] (rad, rad, N), no saturation.

    ``current_ned``: ocean current velocity in NED (m/s), constant in space and time; None for still water.
    Raises GimbalLockError at theta = +-90 deg.
    """
    phi, theta, psi = float(x[6]), float(x[7]), float(x[8])
    R = J1(phi, theta, psi)
    T = J2(phi, theta)
    current_body = None if current_ned is None else R.T @ current_ned
    nu_dot = mass_matrix_inv(vehicle) @ forces(x, U, vehicle, current_body)
    out = np.empty(NX)
    out[0:6] = nu_dot
    out[6:9] = T @ x[3:6]
    out[9:12] = R @ x[0:3]
    return out


def saturate(U: Array, vehicle: Vehicle) -> Array:
    """Clip U to the actuator limits (fins +-fin_max, thrust in [thrust_min, thrust_max]). Returns a new array."""
    lim = vehicle.limits
    fmax = lim.fin_max_rad
    return np.array(
        [
            min(max(float(U[0]), -fmax), fmax),
            min(max(float(U[1]), -fmax), fmax),
            min(max(float(U[2]), lim.thrust_min_n), lim.thrust_max_n),
        ]
    )
