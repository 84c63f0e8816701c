"""Quasi-LPV form of the REMUS 100 plant (paper Sec. 3.1), derived from :mod:`autopilot.model.dynamics`.

For x = [u v w p q r phi theta psi] and U = [delta_s delta_r X_prop] (the plant's order):

    x_dot = A(x) x + B(x) U + e(x, d),   A = [[M^-1 A1(x)], [0  J2(phi, theta)  0]],   B = [[M^-1 B1(u)], [0]]
                                        e = [[M^-1 e1(x, v_c) + b], [0]]                              (eqs. 13-14)

equals the plant's derivative in an ocean current v_c, plus the lumped disturbance b, to rounding error wherever
|u| >= U_SCHED_MIN (property-tested against ``dynamics.derivative``). Every bilinear term of the force sums is
assigned to the column of one of its velocity factors; terms with no velocity in them (hydrostatics: functions of
phi and theta only) go into the u column divided by u, as the paper does. Why u: it is the one state that stays
away from zero in operation (the fins lose all authority as u -> 0, so the MPC only runs above an engage speed),
whereas v, w, p, q, r and the angles cross zero routinely and would put a pole in A. Below U_SCHED_MIN the
divisor is clamped, so A stays finite (and the factorisation is then only approximate) in predictions that dip
there.

The disturbance d = [v_c (3, NED m/s), b (6, body accelerations on u v w p q r, m/s^2 and rad/s^2)] (``ND``
entries) is what makes the MPC offset-free: the estimator and the MPC's observer estimate it; the paper's model
has neither (e = 0). The current enters through the relative velocity nu_r = nu - [J1^T v_c, 0] of every
hydrodynamic term: each term keeps its still-water column, its coefficient is evaluated with the relative
velocities, and what the column's own state does not carry (the current component of a relative-velocity
factor) is the affine term e1. With v_c = 0 and b = 0, A and B are exactly the still-water ones and e = 0.

The paper's printed A11..A22 and B1 are NOT used: B1's columns are in [delta_r, delta_s] order against its own
eq. 16, and several entries disagree with eq. 9 and with the thesis. This file is derived term by term from
``dynamics.forces``; the comments name the force row.

The kernels are numba-compiled: the MPC evaluates them N times per 10 ms tick.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

from autopilot.model.dynamics import mass_matrix_inv
from autopilot.model.forces import current_in_body, hydro_coefficients, pack_params, restoring
from autopilot.model.vehicle import Vehicle

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

# numba's on-disk cache of these kernels holds the force terms of model/forces.py compiled in, and is invalidated
# only when this file changes: bump the revision after a change there (tests/test_numba_cache.py checks the hash).
_FORCES_REVISION = 2  # 2: hydro_coefficients unpacks the hydrodynamic coefficients once
_FORCES_SOURCES = "53c00ae201767169"

U_SCHED_MIN = 0.2  # m/s: the factorisation is exact for |u| >= this
THRUST_STATE = 9  # index of the actual thrust (N) in the prediction state when the model has the thrust lag
ND = 9  # disturbance vector d: ocean current [north, east, down] (m/s), then 6 body-acceleration biases
CURRENT = slice(0, 3)
BIAS = slice(3, 9)
BIAS_ROWS = (0, 1, 2, 3, 4, 5)  # the state rows (u v w p q r) whose derivative carries b


@njit(cache=True)
def _a1_b1(x: Array, k: Array, d: Array, A1: Array, B1: Array, e1: Array) -> None:  # pragma: no cover - compiled
    """Fill A1 (6x9), B1 (6x3) and e1 (6) so that A1 x + B1 U + e1 = forces(x, U, J1^T v_c) with the current
    v_c = d[0:3] (NED). See the module docstring."""
    u, v, w, p, q, r, phi, theta, psi = x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8]
    m, Ixx, Iyy, Izz, xg, yg, zg, kq = k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[12]
    (X_uu, X_wq, X_qq, X_vr, X_rr, Y_vv, Y_rr, Y_ur, Y_wp, Y_pq, Y_uv, Z_ww, Z_qq, Z_uq, Z_vp, Z_rp, Z_uw, K_pp,
     M_ww, M_qq, M_uq, M_vp, M_rp, M_uw, N_vv, N_rr, N_ur, N_wp, N_pq, N_uv) = hydro_coefficients(k)  # fmt: skip
    Y_uudr, Z_uuds, M_uuds, N_uudr = k[43], k[44], k[45], k[46]

    cf, sf, ct, st = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)
    # Current in the body frame, J1^T v_c (dynamics.J1), and the relative velocities of the hydrodynamics.
    cn, ce, cd = d[0], d[1], d[2]
    uc, vc, wc = 0.0, 0.0, 0.0
    if cn != 0.0 or ce != 0.0 or cd != 0.0:
        uc, vc, wc = current_in_body(cf, sf, ct, st, np.cos(psi), np.sin(psi), cn, ce, cd)
    ur, vr, wr = u - uc, v - vc, w - wc
    # Restoring terms (forces.restoring), divided by u into the u column.
    us = u if abs(u) >= U_SCHED_MIN else (U_SCHED_MIN if u >= 0.0 else -U_SCHED_MIN)  # frozen at compile time
    XHS, YHS, ZHS, KHS, MHS, NHS = restoring(k, cf, sf, ct, st)

    A1[:, :] = 0.0
    # X row: m(vr - wq + xg(q^2+r^2) - yg pq - zg pr) + X_uu u|u| + X_wq wq + X_qq q^2 + X_vr vr + X_rr r^2 + XHS
    A1[0, 0] = X_uu * abs(ur) + XHS / us
    A1[0, 1] = (m + X_vr) * r
    A1[0, 2] = (X_wq - m) * q
    A1[0, 3] = -m * yg * q - m * zg * r
    A1[0, 4] = (m * xg + X_qq) * q
    A1[0, 5] = (m * xg + X_rr) * r
    # Y row: -m(ur - wp) + m yg(r^2+p^2) - m zg qr - m xg qp + Y_vv v|v| + Y_rr r|r| + Y_ur ur + Y_wp wp
    #        + Y_pq pq + Y_uv uv + YHS
    A1[1, 0] = (Y_ur - m) * r + Y_uv * vr + YHS / us
    A1[1, 1] = Y_vv * abs(vr)
    A1[1, 2] = (m + Y_wp) * p
    A1[1, 3] = m * yg * p + (Y_pq - m * xg) * q
    A1[1, 4] = -m * zg * r
    A1[1, 5] = Y_rr * abs(r) + m * yg * r
    # Z row: -m(vp - uq) + m zg(p^2+q^2) - m xg rp - m yg rq + Z_ww w|w| + Z_qq q|q| + Z_uq uq + Z_vp vp
    #        + Z_rp rp + Z_uw uw + ZHS
    A1[2, 0] = (m + Z_uq) * q + Z_uw * wr + ZHS / us
    A1[2, 1] = (Z_vp - m) * p
    A1[2, 2] = Z_ww * abs(wr)
    A1[2, 3] = m * zg * p + (Z_rp - m * xg) * r
    A1[2, 4] = Z_qq * abs(q) + m * zg * q - m * yg * r
    # K row: -(Izz-Iyy) qr - m(yg(vp - uq) - zg(ur - wp)) + K_pp p|p| + KHS
    A1[3, 0] = m * yg * q + m * zg * r + KHS / us
    A1[3, 1] = -m * yg * p
    A1[3, 2] = -m * zg * p
    A1[3, 3] = K_pp * abs(p)
    A1[3, 4] = -(Izz - Iyy) * r
    # M row: -(Ixx-Izz) rp - m(zg(wq - vr) - xg(vp - uq)) + M_ww w|w| + M_qq q|q| + M_uq uq + M_vp vp
    #        + M_rp rp + M_uw uw + MHS
    A1[4, 0] = (M_uq - m * xg) * q + M_uw * wr + MHS / us
    A1[4, 1] = (M_vp + m * xg) * p + m * zg * r
    A1[4, 2] = M_ww * abs(wr) - m * zg * q
    A1[4, 3] = (M_rp - (Ixx - Izz)) * r
    A1[4, 4] = M_qq * abs(q)
    # N row: -(Iyy-Ixx) pq - m(xg(ur - wp) - yg(wq - vr)) + N_vv v|v| + N_rr r|r| + N_ur ur + N_wp wp
    #        + N_pq pq + N_uv uv + NHS
    A1[5, 0] = (N_ur - m * xg) * r + N_uv * vr + NHS / us
    A1[5, 1] = N_vv * abs(vr) - m * yg * r
    A1[5, 2] = (N_wp + m * xg) * p + m * yg * q
    A1[5, 3] = (N_pq - (Iyy - Ixx)) * q
    A1[5, 5] = N_rr * abs(r)

    # g(u) U with U = [delta_s, delta_r, X_prop] (fin lift ~ u^2 delta; propeller thrust and roll torque).
    uu = ur * ur
    B1[:, :] = 0.0
    B1[0, 2] = 1.0
    B1[1, 1] = Y_uudr * uu
    B1[2, 0] = Z_uuds * uu
    B1[3, 2] = kq
    B1[4, 0] = M_uuds * uu
    B1[5, 1] = N_uudr * uu

    # What the columns' own states do not carry: minus the current component of every relative-velocity factor
    # (column u: -coef * uc, column v: -coef * vc, column w: -coef * wc), term by term as in A1 above.
    e1[0] = -X_uu * abs(ur) * uc - X_vr * r * vc - X_wq * q * wc
    e1[1] = -(Y_ur * r + Y_uv * vr) * uc - Y_vv * abs(vr) * vc - Y_wp * p * wc
    e1[2] = -(Z_uq * q + Z_uw * wr) * uc - Z_vp * p * vc - Z_ww * abs(wr) * wc
    e1[3] = 0.0
    e1[4] = -(M_uq * q + M_uw * wr) * uc - M_vp * p * vc - M_ww * abs(wr) * wc
    e1[5] = -(N_ur * r + N_uv * vr) * uc - N_vv * abs(vr) * vc - N_wp * p * wc


@njit(cache=True)
def _continuous(
    x: Array, k: Array, d: Array, Minv: Array, A1: Array, B1: Array, e1: Array, A: Array, B: Array, e: Array
) -> None:  # pragma: no cover
    _a1_b1(x, k, d, A1, B1, e1)
    A[:, :] = 0.0
    B[:, :] = 0.0
    e[:] = 0.0
    A[0:6, :] = Minv @ A1
    B[0:6, :] = Minv @ B1
    e[0:6] = Minv @ e1 + d[3:9]
    phi, theta = x[6], x[7]
    cf, sf, ct = np.cos(phi), np.sin(phi), np.cos(theta)
    tt = np.tan(theta)
    # Euler-angle kinematics J2 (dynamics.J2) acting on [p q r].
    A[6, 3], A[6, 4], A[6, 5] = 1.0, sf * tt, cf * tt
    A[7, 4], A[7, 5] = cf, -sf
    A[8, 4], A[8, 5] = sf / ct, cf / ct


@njit(cache=True)
def schedule_kernel(
    x0: Array,
    u_prev: Array,
    du_plan: Array,
    dt: float,
    d: Array,
    k: Array,
    Minv: Array,
    A1: Array,
    B1: Array,
    e1: Array,
    thrust_tau: float,
    Ad: Array,
    Bd: Array,
    Ed: Array,
) -> None:  # pragma: no cover - compiled
    n_h, nx = Ad.shape[0], Ad.shape[1]
    x = x0.copy()
    xn = np.empty(nx)
    u = u_prev.copy()
    # With nx = 10 the last state is the actual thrust T behind its first-order lag (autopilot.model.actuators):
    # T+ = T + alpha (T_cmd - T), the exact ZOH step, and the plant holds T+ over the step.
    alpha = 1.0 - np.exp(-dt / thrust_tau) if thrust_tau > 0.0 else 1.0
    for i in range(n_h):
        # A(x), B(x) with explicit loops: these 6x6 by 6x9 products are too small for BLAS calls to pay.
        _a1_b1(x, k, d, A1, B1, e1)
        for a in range(nx):
            for b in range(nx):
                Ad[i, a, b] = 0.0
            for b in range(3):
                Bd[i, a, b] = 0.0
            Ed[i, a] = 0.0
        for a in range(6):
            Ed[i, a] = d[3 + a] * dt  # the lumped disturbance b
            for c in range(6):
                m = Minv[a, c] * dt
                if m != 0.0:
                    for b in range(9):
                        Ad[i, a, b] += m * A1[c, b]
                    for b in range(3):
                        Bd[i, a, b] += m * B1[c, b]
                    Ed[i, a] += m * e1[c]
        phi, theta = x[6], x[7]
        cf, sf, ct, tt = np.cos(phi), np.sin(phi), np.cos(theta), np.tan(theta)
        # Euler-angle kinematics J2 (dynamics.J2) acting on [p q r], times dt.
        Ad[i, 6, 3], Ad[i, 6, 4], Ad[i, 6, 5] = dt, sf * tt * dt, cf * tt * dt
        Ad[i, 7, 4], Ad[i, 7, 5] = cf * dt, -sf * dt
        Ad[i, 8, 4], Ad[i, 8, 5] = sf / ct * dt, cf / ct * dt
        # Forward Euler (eqs. 17-18): Ad = I + A dt, Bd = B dt.
        for a in range(9):
            Ad[i, a, a] += 1.0
        if nx == 10:
            # The thrust column of Bd acts on T+ = (1 - alpha) T + alpha T_cmd.
            for a in range(9):
                bt = Bd[i, a, 2]
                Ad[i, a, 9] = (1.0 - alpha) * bt
                Bd[i, a, 2] = alpha * bt
            Ad[i, 9, 9] = 1.0 - alpha
            Bd[i, 9, 2] = alpha
        for b in range(3):
            u[b] += du_plan[i, b]
        for a in range(nx):
            s = 0.0
            for b in range(nx):
                s += Ad[i, a, b] * x[b]
            for b in range(3):
                s += Bd[i, a, b] * u[b]
            xn[a] = s + Ed[i, a]
        x[:] = xn


class RemusLpv:
    """The REMUS 100 quasi-LPV model for the MPC (implements ``autopilot.control.mpc.LpvModel``).

    ``thrust_lag``: predict the thrust through the vehicle file's first-order lag (a 10th state, the actual
    thrust T in N, after the 9 of the module docstring; the controller supplies it, ``THRUST_STATE``); without it
    (or with a zero time constant) the prediction has the 9 states and the thrust acts at once.
    """

    nx: int = 9
    """State dimension: 9, or 10 with the thrust lag (set per instance)."""
    nu = 3
    nd = ND
    bias_rows = BIAS_ROWS

    def __init__(self, vehicle: Vehicle, thrust_lag: bool = False) -> None:
        self.vehicle = vehicle
        tau = vehicle.limits.thrust_time_constant_s
        self.thrust_tau_s = tau if thrust_lag and tau > 0.0 else 0.0
        self.nx = 10 if self.thrust_tau_s > 0.0 else 9
        self._k = pack_params(vehicle)
        self._Minv = np.ascontiguousarray(mass_matrix_inv(vehicle), dtype=np.float64)
        self._A1 = np.zeros((6, 9))
        self._B1 = np.zeros((6, 3))
        self._e1 = np.zeros(6)

    def matrices(self, x: Array, d: Array | None = None) -> tuple[Array, Array, Array]:
        """Continuous-time A(x) (9x9), B(x) (9x3) and the affine term e(x, d) (9,), new arrays, for the
        disturbance d (ND,: current NED m/s, body-acceleration biases; None = still water, no bias)."""
        A, B, e = np.zeros((9, 9)), np.zeros((9, 3)), np.zeros(9)
        da = np.zeros(ND) if d is None else np.ascontiguousarray(d, dtype=np.float64)
        xa = np.ascontiguousarray(x[:9], dtype=np.float64)
        _continuous(xa, self._k, da, self._Minv, self._A1, self._B1, self._e1, A, B, e)
        return A, B, e

    def schedule(
        self, x0: Array, u_prev: Array, du_plan: Array, dt: float, d: Array, Ad: Array, Bd: Array, Ed: Array
    ) -> None:
        """Fill Ad (N,9,9), Bd (N,9,3), Ed (N,9) along the trajectory predicted with u_prev + cumsum(du_plan)
        under the disturbance d (ND,)."""
        schedule_kernel(
            np.ascontiguousarray(x0[: self.nx], dtype=np.float64),
            np.ascontiguousarray(u_prev, dtype=np.float64),
            np.ascontiguousarray(du_plan, dtype=np.float64),
            float(dt),
            np.ascontiguousarray(d, dtype=np.float64),
            self._k,
            self._Minv,
            self._A1,
            self._B1,
            self._e1,
            self.thrust_tau_s,
            Ad,
            Bd,
            Ed,
        )

    def schedule_kernel_args(self) -> tuple[Array, Array, Array, Array, Array, float]:
        """The model's arguments of ``schedule_kernel`` after (x0, u_prev, du_plan, dt, d): its parameters and
        work arrays, for a compiled caller (the fused tick, autopilot.control.tick)."""
        return self._k, self._Minv, self._A1, self._B1, self._e1, self.thrust_tau_s
