"""Numba-compiled REMUS 100 plant: the physics of :mod:`autopilot.model.dynamics`, fast enough for the SITL and EKF.

The kernels take the packed parameter vector of :func:`autopilot.model.lpv.pack_params` (``k``) and the inverse mass
matrix ``Minv`` (6x6) and write into caller-provided arrays. State and input order are those of
:mod:`autopilot.model.state`: x = [u v w p q r phi theta psi x y z] (body FRD m/s, rad/s; ZYX Euler rad; NED m),
U = [delta_s, delta_r, X_prop] (rad, rad, N). Every kernel returns False, leaving its output unspecified, when it
met |cos(theta)| < 1e-6 (the Euler-rate singularity); :class:`JitPlant` turns that into a GimbalLockError.

Property (tested): ``JitPlant.derivative(x, U, c) == dynamics.derivative(x, U, vehicle, c)`` to 1e-12 relative.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from autopilot.model.dynamics import mass_matrix_inv
from autopilot.model.kinematics import GimbalLockError
from autopilot.model.lpv import pack_params
from autopilot.model.state import NU_IN, NX, THETA
from autopilot.model.vehicle import Vehicle

Array = NDArray[np.float64]

_COS_THETA_MIN = 1e-6  # same singularity threshold as kinematics.J2
_FD_STEP = 6e-6  # central-difference step relative to 1 + |x_j|: ~cbrt(machine eps), balances truncation/rounding
_N_DYN = 9  # f does not depend on the position x, y, z: those Jacobian columns are zero


@njit(cache=True)
def _derivative(
    x: Array, U: Array, k: Array, Minv: Array, cn: float, ce: float, cd: float, out: Array
) -> bool:  # pragma: no cover - compiled
    """dx/dt into ``out`` for a constant NED current (cn, ce, cd) m/s. Mirrors dynamics.forces/derivative."""
    u, v, w, p, q, r = x[0], x[1], x[2], x[3], x[4], x[5]
    phi, theta, psi = x[6], x[7], x[8]
    ct = math.cos(theta)
    if abs(ct) < 1e-6:
        return False
    # Parameter layout of lpv.pack_params.
    m, Ixx, Iyy, Izz, xg, yg, zg = k[0], k[1], k[2], k[3], k[4], k[5], k[6]
    W, B, xb, yb, zb, kq = k[7], k[8], k[9], k[10], k[11], k[12]
    X_uu, X_wq, X_qq, X_vr, X_rr = k[13], k[14], k[15], k[16], k[17]
    Y_vv, Y_rr, Y_ur, Y_wp, Y_pq, Y_uv = k[18], k[19], k[20], k[21], k[22], k[23]
    Z_ww, Z_qq, Z_uq, Z_vp, Z_rp, Z_uw = k[24], k[25], k[26], k[27], k[28], k[29]
    K_pp = k[30]
    M_ww, M_qq, M_uq, M_vp, M_rp, M_uw = k[31], k[32], k[33], k[34], k[35], k[36]
    N_vv, N_rr, N_ur, N_wp, N_pq, N_uv = k[37], k[38], k[39], k[40], k[41], k[42]
    Y_uudr, Z_uuds, M_uuds, N_uudr = k[43], k[44], k[45], k[46]
    ds, dr, xprop = U[0], U[1], U[2]

    cf, sf, st = math.cos(phi), math.sin(phi), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    # J1 = R_zyx (Fossen eq. 2.18), row-major.
    R00, R01, R02 = cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st
    R10, R11, R12 = sp * ct, cp * cf + sf * st * sp, -cp * sf + st * sp * cf
    R20, R21, R22 = -st, ct * sf, ct * cf
    # Relative velocity nu_r = nu - J1^T v_c (irrotational current).
    ur = u - (R00 * cn + R10 * ce + R20 * cd)
    vr = v - (R01 * cn + R11 * ce + R21 * cd)
    wr = w - (R02 * cn + R12 * ce + R22 * cd)
    uu = ur * ur

    # Hydrostatics (Prestero eq. 3.6).
    XHS = -(W - B) * st
    YHS = (W - B) * ct * sf
    ZHS = (W - B) * ct * cf
    KHS = -(yg * W - yb * B) * ct * cf - (zg * W - zb * B) * ct * sf
    MHS = -(zg * W - zb * B) * st - (xg * W - xb * B) * ct * cf
    NHS = -(-xg * W + xb * B) * ct * sf - (yg * W - yb * B) * st

    # Rigid body (Prestero eq. 3.4), acceleration terms in M; absolute velocities.
    wq = w * q
    X_rb = -m * wq + m * v * r + m * xg * (q * q + r * r) - m * yg * p * q - m * zg * p * r
    Y_rb = -m * (u * r - w * p) + m * yg * (r * r + p * p) - m * zg * q * r - m * xg * q * p
    Z_rb = -m * (v * p - u * q) + m * zg * (p * p + q * q) - m * xg * r * p - m * yg * r * q
    K_rb = -(Izz - Iyy) * q * r - m * (yg * (v * p - u * q) - zg * (u * r - w * p))
    M_rb = -(Ixx - Izz) * r * p - m * (zg * (wq - v * r) - xg * (v * p - u * q))
    N_rb = -(Iyy - Ixx) * p * q - m * (xg * (u * r - w * p) - yg * (wq - v * r))

    # Hydrodynamics (Prestero eqs. 3.30-3.35), relative velocities.
    X_h = X_uu * ur * abs(ur) + X_wq * wr * q + X_qq * q * q + X_vr * vr * r + X_rr * r * r
    Y_h = Y_vv * vr * abs(vr) + Y_rr * r * abs(r) + Y_ur * ur * r + Y_wp * wr * p + Y_pq * p * q + Y_uv * ur * vr
    Z_h = Z_ww * wr * abs(wr) + Z_qq * q * abs(q) + Z_uq * ur * q + Z_vp * vr * p + Z_rp * r * p + Z_uw * ur * wr
    K_h = K_pp * p * abs(p)
    M_h = M_ww * wr * abs(wr) + M_qq * q * abs(q) + M_uq * ur * q + M_vp * vr * p + M_rp * r * p + M_uw * ur * wr
    N_h = N_vv * vr * abs(vr) + N_rr * r * abs(r) + N_ur * ur * r + N_wp * wr * p + N_pq * p * q + N_uv * ur * vr

    # tau = f(nu, eta2) + g(u) U: fin lift ~ u_r^2 delta, propeller thrust and its roll torque.
    tau = (
        X_rb + XHS + X_h + xprop,
        Y_rb + YHS + Y_h + Y_uudr * uu * dr,
        Z_rb + ZHS + Z_h + Z_uuds * uu * ds,
        K_rb + KHS + K_h + kq * xprop,
        M_rb + MHS + M_h + M_uuds * uu * ds,
        N_rb + NHS + N_h + N_uudr * uu * dr,
    )
    for i in range(6):  # nu_dot = M^-1 tau
        acc = 0.0
        for j in range(6):
            acc += Minv[i, j] * tau[j]
        out[i] = acc
    # eta2_dot = J2(phi, theta) [p q r] (Fossen eq. 2.28); eta1_dot = J1 [u v w].
    tt = st / ct
    out[6] = p + sf * tt * q + cf * tt * r
    out[7] = cf * q - sf * r
    out[8] = sf / ct * q + cf / ct * r
    out[9] = R00 * u + R01 * v + R02 * w
    out[10] = R10 * u + R11 * v + R12 * w
    out[11] = R20 * u + R21 * v + R22 * w
    return True


@njit(cache=True)
def derivative_into(x: Array, U: Array, k: Array, Minv: Array, out: Array) -> bool:  # pragma: no cover
    """Still-water dx/dt (12,) into ``out``. False at gimbal lock."""
    return _derivative(x, U, k, Minv, 0.0, 0.0, 0.0, out)


@njit(cache=True)
def derivative_current_into(
    x: Array, U: Array, k: Array, Minv: Array, current_ned: Array, out: Array
) -> bool:  # pragma: no cover - compiled
    """dx/dt (12,) into ``out`` with a constant ocean current ``current_ned`` (3,) m/s in NED. False at gimbal lock."""
    return _derivative(x, U, k, Minv, current_ned[0], current_ned[1], current_ned[2], out)


@njit(cache=True)
def rk4_into(
    x: Array, U: Array, k: Array, Minv: Array, current_ned: Array, dt: float, out: Array
) -> bool:  # pragma: no cover - compiled
    """One classical RK4 step of length dt (s), inputs held, into ``out`` (same arithmetic as integrate.rk4_step)."""
    cn, ce, cd = current_ned[0], current_ned[1], current_ned[2]
    k1, k2, k3, k4, xs = np.empty(12), np.empty(12), np.empty(12), np.empty(12), np.empty(12)
    h = 0.5 * dt
    if not _derivative(x, U, k, Minv, cn, ce, cd, k1):
        return False
    for i in range(12):
        xs[i] = x[i] + h * k1[i]
    if not _derivative(xs, U, k, Minv, cn, ce, cd, k2):
        return False
    for i in range(12):
        xs[i] = x[i] + h * k2[i]
    if not _derivative(xs, U, k, Minv, cn, ce, cd, k3):
        return False
    for i in range(12):
        xs[i] = x[i] + dt * k3[i]
    if not _derivative(xs, U, k, Minv, cn, ce, cd, k4):
        return False
    for i in range(12):
        out[i] = x[i] + (dt / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return True


@njit(cache=True)
def jacobian_x_into(
    x: Array, U: Array, k: Array, Minv: Array, current_ned: Array, F: Array
) -> bool:  # pragma: no cover - compiled
    """F = df/dx (12x12) by central differences; columns for x, y, z are exactly zero."""
    cn, ce, cd = current_ned[0], current_ned[1], current_ned[2]
    xp, fp, fm = x.copy(), np.empty(12), np.empty(12)
    F[:, :] = 0.0
    for j in range(_N_DYN):
        h = _FD_STEP * (1.0 + abs(x[j]))
        xp[j] = x[j] + h
        ok = _derivative(xp, U, k, Minv, cn, ce, cd, fp)
        xp[j] = x[j] - h
        ok = ok and _derivative(xp, U, k, Minv, cn, ce, cd, fm)
        xp[j] = x[j]
        if not ok:
            return False
        inv = 1.0 / (2.0 * h)
        for i in range(12):
            F[i, j] = (fp[i] - fm[i]) * inv
    return True


@njit(cache=True)
def jacobian_u_into(
    x: Array, U: Array, k: Array, Minv: Array, current_ned: Array, G: Array
) -> bool:  # pragma: no cover - compiled
    """G = df/dU (12x3) by central differences."""
    cn, ce, cd = current_ned[0], current_ned[1], current_ned[2]
    Up, fp, fm = U.copy(), np.empty(12), np.empty(12)
    for j in range(3):
        h = _FD_STEP * (1.0 + abs(U[j]))
        Up[j] = U[j] + h
        ok = _derivative(x, Up, k, Minv, cn, ce, cd, fp)
        Up[j] = U[j] - h
        ok = ok and _derivative(x, Up, k, Minv, cn, ce, cd, fm)
        Up[j] = U[j]
        if not ok:
            return False
        inv = 1.0 / (2.0 * h)
        for i in range(12):
            G[i, j] = (fp[i] - fm[i]) * inv
    return True


@njit(cache=True)
def rk4_linearised_into(
    x: Array, U: Array, k: Array, Minv: Array, current_ned: Array, dt: float, x_next: Array, Phi: Array
) -> bool:  # pragma: no cover - compiled
    """x_next = RK4 step of x, Phi = I + (df/dx at x) dt (the EKF's transition Jacobian)."""
    if not jacobian_x_into(x, U, k, Minv, current_ned, Phi):
        return False
    for i in range(12):
        for j in range(12):
            Phi[i, j] *= dt
        Phi[i, i] += 1.0
    return rk4_into(x, U, k, Minv, current_ned, dt, x_next)


@njit(cache=True)
def rk4_transition_into(
    x: Array, U: Array, k: Array, Minv: Array, c: Array, dt: float, dc: float, x_next: Array, Phi: Array, dx_dc: Array
) -> bool:  # pragma: no cover - compiled
    """What an EKF predict in an estimated current needs, in one call: x_next and Phi as rk4_linearised_into, and
    dx_dc (12x2) = d x_next / d (current north, east), central differences of step dc (m/s), each perturbed
    current c + d computed as numpy's c + d (so c - dc is c + (-dc)). False (nothing else computed) at gimbal
    lock."""
    if not rk4_linearised_into(x, U, k, Minv, c, dt, x_next, Phi):
        return False
    cp, hi, lo = np.empty(3), np.empty(12), np.empty(12)
    for j in range(2):
        for sign in range(2):
            d = dc if sign == 0 else -dc
            for i in range(3):
                cp[i] = c[i] + (d if i == j else 0.0)
            rk4_into(x, U, k, Minv, cp, dt, hi if sign == 0 else lo)
        for i in range(12):
            dx_dc[i, j] = (hi[i] - lo[i]) / (2.0 * dc)
    return True


class Jacobian(NamedTuple):
    """Continuous-time linearisation of the plant at (x, U): F = df/dx (12x12), G = df/dU (12x3), SI units."""

    F: Array
    G: Array


class JitPlant:
    """Compiled plant for one vehicle. Methods return new arrays and never modify their arguments."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.vehicle = vehicle
        self.params = pack_params(vehicle)
        self.Minv = np.ascontiguousarray(mass_matrix_inv(vehicle), dtype=np.float64)
        self._zero = np.zeros(3)

    def _args(self, x: Array, U: Array, current_ned: Array | None) -> tuple[Array, Array, Array]:
        xa = np.ascontiguousarray(x, dtype=np.float64)
        Ua = np.ascontiguousarray(U, dtype=np.float64)
        ca = self._zero if current_ned is None else np.ascontiguousarray(current_ned, dtype=np.float64)
        if xa.shape != (NX,) or Ua.shape != (NU_IN,) or ca.shape != (3,):
            raise ValueError(f"expected x (12,), U (3,), current (3,); got {xa.shape}, {Ua.shape}, {ca.shape}")
        _check_pitch(float(xa[THETA]))
        return xa, Ua, ca

    def derivative(self, x: Array, U: Array, current_ned: Array | None = None) -> Array:
        """dx/dt (12,) for inputs U; ``current_ned`` (3,) m/s NED or None for still water."""
        xa, Ua, ca = self._args(x, U, current_ned)
        out = np.empty(NX)
        _raise_if(not derivative_current_into(xa, Ua, self.params, self.Minv, ca, out), xa)
        return out

    def rk4_step(self, x: Array, U: Array, dt: float, current_ned: Array | None = None) -> Array:
        """State after one RK4 step of dt seconds with U and the current held constant."""
        xa, Ua, ca = self._args(x, U, current_ned)
        out = np.empty(NX)
        _raise_if(not rk4_into(xa, Ua, self.params, self.Minv, ca, float(dt), out), xa)
        return out

    def jacobian(self, x: Array, U: Array, current_ned: Array | None = None) -> Jacobian:
        """F = df/dx (12x12) and G = df/dU (12x3) at (x, U), central differences (relative error ~1e-9)."""
        xa, Ua, ca = self._args(x, U, current_ned)
        F, G = np.empty((NX, NX)), np.empty((NX, NU_IN))
        ok = jacobian_x_into(xa, Ua, self.params, self.Minv, ca, F)
        _raise_if(not (ok and jacobian_u_into(xa, Ua, self.params, self.Minv, ca, G)), xa)
        return Jacobian(F, G)


def _check_pitch(theta: float) -> None:
    if abs(math.cos(theta)) < _COS_THETA_MIN:
        raise GimbalLockError(f"pitch theta = {math.degrees(theta):.4f} deg: Euler-rate transform J2 is singular")


def _raise_if(failed: bool, x: Array) -> None:
    """A kernel reported the singularity at an intermediate point (RK4 stage or difference step)."""
    if failed:
        raise GimbalLockError(
            f"pitch theta = {math.degrees(float(x[THETA])):.4f} deg: the step reached the Euler-rate singularity"
        )
