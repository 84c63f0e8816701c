"""The REMUS 100 force terms (Prestero 2001, Ch. 3), written once for every form of the plant.

Each function takes the packed parameter vector ``k`` (:func:`pack_params`; indexable: a float64 array in the
compiled kernels, a tuple of floats in Python, a list of floats under CasADi) and scalars, and returns a tuple,
using nothing but + - * and the builtin ``abs``. So the same source serves three callers, and the plant is the same
arithmetic, to the last bit, in each:

- :mod:`autopilot.model.dynamics`, the Python reference (floats);
- :mod:`autopilot.model.plant_jit` and :mod:`autopilot.model.lpv`, compiled by numba (``register_jitable``: each
  kernel compiles them in; numba's cache of those kernels does not see a change here, hence plant_jit's and lpv's
  ``_FORCES_REVISION``, checked against this file's hash by tests/test_numba_cache.py);
- :func:`autopilot.control.nmpc.casadi_dynamics`, with CasADi SX symbols for the scalars (``abs`` is SX's fabs).

Trigonometric values come in as arguments (cf, sf = cos, sin phi; ct, st of theta; cp, sp of psi): each caller
takes them from its own math (``math``, ``np``, ``ca``).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
from numba.extending import register_jitable
from numpy.typing import NDArray

from autopilot.model.vehicle import Vehicle

Array = NDArray[np.float64]
Scalar = Any  # a float, a numba float64 inside a kernel, or a CasADi SX expression
Six = tuple[Scalar, Scalar, Scalar, Scalar, Scalar, Scalar]

# Layout of the packed parameter vector.
PARAM_NAMES = (
    "m Ixx Iyy Izz xg yg zg W B xb yb zb kq "
    "X_uu X_wq X_qq X_vr X_rr Y_vv Y_rr Y_ur Y_wp Y_pq Y_uv Z_ww Z_qq Z_uq Z_vp Z_rp Z_uw K_pp "
    "M_ww M_qq M_uq M_vp M_rp M_uw N_vv N_rr N_ur N_wp N_pq N_uv Y_uudr Z_uuds M_uuds N_uudr"
).split()


def pack_params(vehicle: Vehicle) -> Array:
    """Vehicle parameters as a flat float64 vector in the kernels' order (a new, writable array)."""
    ms, c, h = vehicle.mass, vehicle.centres, vehicle.hydro
    scalar = {
        "m": ms.mass_kg,
        "Ixx": ms.ixx_kg_m2,
        "Iyy": ms.iyy_kg_m2,
        "Izz": ms.izz_kg_m2,
        "xg": c.xg_m,
        "yg": c.yg_m,
        "zg": c.zg_m,
        "W": ms.weight_n,
        "B": ms.buoyancy_n,
        "xb": c.xb_m,
        "yb": c.yb_m,
        "zb": c.zb_m,
        "kq": vehicle.propeller.torque_per_thrust_m,
    }
    return np.array([scalar[n] if n in scalar else getattr(h, n) for n in PARAM_NAMES], dtype=np.float64)


@lru_cache(maxsize=32)
def param_tuple(vehicle: Vehicle) -> tuple[float, ...]:
    """``pack_params`` as Python floats, cached per vehicle (for the Python and CasADi callers)."""
    return tuple(float(v) for v in pack_params(vehicle))


@register_jitable
def current_in_body(cf: Scalar, sf: Scalar, ct: Scalar, st: Scalar, cp: Scalar, sp: Scalar, cn: Scalar,
                    ce: Scalar, cd: Scalar) -> tuple[Scalar, Scalar, Scalar]:  # fmt: skip
    """J1^T v_c: the NED current (cn, ce, cd) in the body frame (kinematics.J1 = R_zyx, Fossen eq. 2.18)."""
    uc = cp * ct * cn + sp * ct * ce - st * cd
    vc = (-sp * cf + cp * st * sf) * cn + (cp * cf + sf * st * sp) * ce + ct * sf * cd
    wc = (sp * sf + cp * cf * st) * cn + (-cp * sf + st * sp * cf) * ce + ct * cf * cd
    return uc, vc, wc


@register_jitable
def restoring(k: Any, cf: Scalar, sf: Scalar, ct: Scalar, st: Scalar) -> Six:
    """Restoring forces and moments from W and B (Prestero eq. 3.6), body frame, N and N m."""
    xg, yg, zg, W, B, xb, yb, zb = k[4], k[5], k[6], k[7], k[8], k[9], k[10], k[11]
    return (
        -(W - B) * st,
        (W - B) * ct * sf,
        (W - B) * ct * cf,
        -(yg * W - yb * B) * ct * cf - (zg * W - zb * B) * ct * sf,
        -(zg * W - zb * B) * st - (xg * W - xb * B) * ct * cf,
        -(-xg * W + xb * B) * ct * sf - (yg * W - yb * B) * st,
    )


@register_jitable
def rigid_body(k: Any, u: Scalar, v: Scalar, w: Scalar, p: Scalar, q: Scalar, r: Scalar) -> Six:
    """Rigid-body Coriolis terms about the origin with the CG offset (Prestero eq. 3.4, Fossen 3.45), the
    acceleration terms removed (they sit in the mass matrix); absolute velocities."""
    m, Ixx, Iyy, Izz, xg, yg, zg = k[0], k[1], k[2], k[3], k[4], k[5], k[6]
    wq = w * q
    return (
        -m * wq + m * v * r + m * xg * (q * q + r * r) - m * yg * p * q - m * zg * p * r,
        -m * (u * r - w * p) + m * yg * (r * r + p * p) - m * zg * q * r - m * xg * q * p,
        -m * (v * p - u * q) + m * zg * (p * p + q * q) - m * xg * r * p - m * yg * r * q,
        -(Izz - Iyy) * q * r - m * (yg * (v * p - u * q) - zg * (u * r - w * p)),
        -(Ixx - Izz) * r * p - m * (zg * (wq - v * r) - xg * (v * p - u * q)),
        -(Iyy - Ixx) * p * q - m * (xg * (u * r - w * p) - yg * (wq - v * r)),
    )


@register_jitable
def hydro_coefficients(k: Any) -> tuple[Scalar, ...]:
    """The 30 coefficients of Prestero eqs. 3.30-3.35 from the packed vector, in PARAM_NAMES' order (X_uu ..
    N_uv); the hydrodynamic forces and the LPV factorisation unpack them from here."""
    return (k[13], k[14], k[15], k[16], k[17],  # X_uu X_wq X_qq X_vr X_rr
            k[18], k[19], k[20], k[21], k[22], k[23],  # Y_vv Y_rr Y_ur Y_wp Y_pq Y_uv
            k[24], k[25], k[26], k[27], k[28], k[29],  # Z_ww Z_qq Z_uq Z_vp Z_rp Z_uw
            k[30],  # K_pp
            k[31], k[32], k[33], k[34], k[35], k[36],  # M_ww M_qq M_uq M_vp M_rp M_uw
            k[37], k[38], k[39], k[40], k[41], k[42])  # N_vv N_rr N_ur N_wp N_pq N_uv  # fmt: skip


@register_jitable
def hydrodynamic(k: Any, ur: Scalar, vr: Scalar, wr: Scalar, p: Scalar, q: Scalar, r: Scalar) -> Six:
    """Hydrodynamic forces and moments (Prestero eqs. 3.30-3.35) on the velocity relative to the water."""
    (X_uu, X_wq, X_qq, X_vr, X_rr, Y_vv, Y_rr, Y_ur, Y_wp, Y_pq, Y_uv, Z_ww, Z_qq, Z_uq, Z_vp, Z_rp, Z_uw, K_pp,
     M_ww, M_qq, M_uq, M_vp, M_rp, M_uw, N_vv, N_rr, N_ur, N_wp, N_pq, N_uv) = hydro_coefficients(k)  # fmt: skip
    return (
        X_uu * ur * abs(ur) + X_wq * wr * q + X_qq * q * q + X_vr * vr * r + X_rr * r * r,
        Y_vv * vr * abs(vr) + Y_rr * r * abs(r) + Y_ur * ur * r + Y_wp * wr * p + Y_pq * p * q + Y_uv * ur * vr,
        Z_ww * wr * abs(wr) + Z_qq * q * abs(q) + Z_uq * ur * q + Z_vp * vr * p + Z_rp * r * p + Z_uw * ur * wr,
        K_pp * p * abs(p),
        M_ww * wr * abs(wr) + M_qq * q * abs(q) + M_uq * ur * q + M_vp * vr * p + M_rp * r * p + M_uw * ur * wr,
        N_vv * vr * abs(vr) + N_rr * r * abs(r) + N_ur * ur * r + N_wp * wr * p + N_pq * p * q + N_uv * ur * vr,
    )


@register_jitable
def body_forces(k: Any, nu: Six, nu_r: tuple[Scalar, Scalar, Scalar], trig: tuple[Scalar, Scalar, Scalar, Scalar],
                U: tuple[Scalar, Scalar, Scalar]) -> Six:  # fmt: skip
    """tau = f(nu, eta2) + g(u) U, the right-hand side of M nu_dot = tau: rigid body (absolute velocities nu =
    (u, v, w, p, q, r)), restoring (trig = (cf, sf, ct, st)), hydrodynamics on nu_r = (ur, vr, wr), and the
    inputs U = (delta_s, delta_r, X_prop): fin lift ~ ur^2 delta, propeller thrust and its roll torque."""
    u, v, w, p, q, r = nu
    ur, vr, wr = nu_r
    cf, sf, ct, st = trig
    ds, dr, xprop = U
    X_rb, Y_rb, Z_rb, K_rb, M_rb, N_rb = rigid_body(k, u, v, w, p, q, r)
    XHS, YHS, ZHS, KHS, MHS, NHS = restoring(k, cf, sf, ct, st)
    X_h, Y_h, Z_h, K_h, M_h, N_h = hydrodynamic(k, ur, vr, wr, p, q, r)
    kq, Y_uudr, Z_uuds, M_uuds, N_uudr = k[12], k[43], k[44], k[45], k[46]
    uu = ur * ur
    return (
        X_rb + XHS + X_h + xprop,
        Y_rb + YHS + Y_h + Y_uudr * uu * dr,
        Z_rb + ZHS + Z_h + Z_uuds * uu * ds,
        K_rb + KHS + K_h + kq * xprop,
        M_rb + MHS + M_h + M_uuds * uu * ds,
        N_rb + NHS + N_h + N_uudr * uu * dr,
    )
