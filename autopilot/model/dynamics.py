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

from autopilot.model.forces import body_forces, param_tuple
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


def forces(x: Array, U: Array, vehicle: Vehicle, current_body: Array | None = None) -> Array:
    """Right-hand side f(nu, eta2) + g(u) U of M nu_dot = ... (N, N m), everything but the mass matrix: the terms
    of :func:`autopilot.model.forces.body_forces`.

    Rigid-body Coriolis terms use the absolute velocity; hydrodynamic terms use the velocity relative to the
    water, nu_r = nu - [current_body, 0] (an irrotational current; the small term M_A d(nu_c)/dt is neglected).
    """
    u, v, w, p, q, r = (float(x[i]) for i in range(6))
    phi, theta = float(x[6]), float(x[7])
    if current_body is None:
        ur, vr, wr = u, v, w
    else:
        ur, vr, wr = u - float(current_body[0]), v - float(current_body[1]), w - float(current_body[2])
    trig = (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta))
    U3 = (float(U[0]), float(U[1]), float(U[2]))
    return np.array(body_forces(param_tuple(vehicle), (u, v, w, p, q, r), (ur, vr, wr), trig, U3))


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
