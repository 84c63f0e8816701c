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
from autopilot.model.forces import body_forces, current_in_body, pack_params
from autopilot.model.kinematics import GimbalLockError
from autopilot.model.state import NU_IN, NX, THETA
from autopilot.model.vehicle import Vehicle

Array = NDArray[np.float64]

_COS_THETA_MIN = 1e-6  # same singularity threshold as kinematics.J2
_FD_STEP = 6e-6  # central-difference step relative to 1 + |x_j|: ~cbrt(machine eps), balances truncation/rounding
_N_DYN = 9  # f does not depend on the position x, y, z: those Jacobian columns are zero
# numba's on-disk cache of these kernels holds the force terms of model/forces.py compiled in, and is invalidated
# only when this file changes: bump the revision after a change there (tests/test_numba_cache.py checks the hash).
_FORCES_REVISION = 2  # 2: hydro_coefficients unpacks the hydrodynamic coefficients once
_FORCES_SOURCES = "53c00ae201767169"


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
    cf, sf, st = math.cos(phi), math.sin(phi), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    # Relative velocity nu_r = nu - J1^T v_c (irrotational current).
    uc, vc, wc = current_in_body(cf, sf, ct, st, cp, sp, cn, ce, cd)
    tau = body_forces(k, (u, v, w, p, q, r), (u - uc, v - vc, w - wc), (cf, sf, ct, st), (U[0], U[1], U[2]))
    for i in range(6):  # nu_dot = M^-1 tau
        acc = 0.0
        for j in range(6):
            acc += Minv[i, j] * tau[j]
        out[i] = acc
    # eta2_dot = J2(phi, theta) [p q r] (Fossen eq. 2.28); eta1_dot = J1 [u v w], J1 = R_zyx (Fossen eq. 2.18).
    tt = st / ct
    out[6] = p + sf * tt * q + cf * tt * r
    out[7] = cf * q - sf * r
    out[8] = sf / ct * q + cf / ct * r
    out[9] = cp * ct * u + (-sp * cf + cp * st * sf) * v + (sp * sf + cp * cf * st) * w
    out[10] = sp * ct * u + (cp * cf + sf * st * sp) * v + (-cp * sf + st * sp * cf) * w
    out[11] = -st * u + ct * sf * v + ct * cf * w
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
def _rk4_stage(
    x: Array,
    slope: Array,
    h: float,
    U: Array,
    k: Array,
    Minv: Array,
    cn: float,
    ce: float,
    cd: float,
    xs: Array,
    out: Array,
) -> bool:  # pragma: no cover - compiled
    """One RK4 stage: the derivative at xs = x + h * slope into ``out``."""
    for i in range(12):
        xs[i] = x[i] + h * slope[i]
    return _derivative(xs, U, k, Minv, cn, ce, cd, out)


@njit(cache=True)
def rk4_into(
    x: Array, U: Array, k: Array, Minv: Array, current_ned: Array, dt: float, out: Array
) -> bool:  # pragma: no cover - compiled
    """One classical RK4 step of length dt (s), inputs held, into ``out`` (same arithmetic as integrate.rk4_step)."""
    cn, ce, cd = current_ned[0], current_ned[1], current_ned[2]
    k1, k2, k3, k4, xs = np.empty(12), np.empty(12), np.empty(12), np.empty(12), np.empty(12)
    h = 0.5 * dt
    if not (
        _derivative(x, U, k, Minv, cn, ce, cd, k1)
        and _rk4_stage(x, k1, h, U, k, Minv, cn, ce, cd, xs, k2)
        and _rk4_stage(x, k2, h, U, k, Minv, cn, ce, cd, xs, k3)
        and _rk4_stage(x, k3, dt, U, k, Minv, cn, ce, cd, xs, k4)
    ):
        return False
    for i in range(12):
        out[i] = x[i] + (dt / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return True


@njit(cache=True)
def _central_differences(
    xp: Array, Up: Array, z: Array, ncols: int, k: Array, Minv: Array, current_ned: Array, out: Array
) -> bool:  # pragma: no cover - compiled
    """out[:, j] = df/dz_j for j < ncols by central differences at (xp, Up), where z is xp or Up (a copy the
    caller made: each entry is moved by +-h and put back)."""
    cn, ce, cd = current_ned[0], current_ned[1], current_ned[2]
    fp, fm = np.empty(12), np.empty(12)
    for j in range(ncols):
        zj = z[j]
        h = _FD_STEP * (1.0 + abs(zj))
        z[j] = zj + h
        ok = _derivative(xp, Up, k, Minv, cn, ce, cd, fp)
        z[j] = zj - h
        ok = ok and _derivative(xp, Up, k, Minv, cn, ce, cd, fm)
        z[j] = zj
        if not ok:
            return False
        inv = 1.0 / (2.0 * h)
        for i in range(12):
            out[i, j] = (fp[i] - fm[i]) * inv
    return True


@njit(cache=True)
def jacobian_x_into(
    x: Array, U: Array, k: Array, Minv: Array, current_ned: Array, F: Array
) -> bool:  # pragma: no cover - compiled
    """F = df/dx (12x12) by central differences; columns for x, y, z are exactly zero."""
    F[:, :] = 0.0
    xp = x.copy()
    return _central_differences(xp, U, xp, _N_DYN, k, Minv, current_ned, F)


@njit(cache=True)
def jacobian_u_into(
    x: Array, U: Array, k: Array, Minv: Array, current_ned: Array, G: Array
) -> bool:  # pragma: no cover - compiled
    """G = df/dU (12x3) by central differences."""
    Up = U.copy()
    return _central_differences(x, Up, Up, 3, k, Minv, current_ned, G)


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
