"""Probe (issue 6 §3): does a sparse, non-condensed formulation win at long horizons?

The same LPV-MPC problem per tick (the schedule Ad_i, Bd_i the condensed controller used, its x, u_{k-1} and
reference) is posed stage-wise for OSQP: variables (Δu_i, u_i, x_{i+1}) per stage, the dynamics and
u_i = u_{i-1} + Δu_i as equality rows, the box limits as rows, the sparsity fixed so each tick only pushes the
new Ad/Bd values. Prints OSQP's time per tick (update + solve, excluding the schedule) and the largest
difference of the first increment from the condensed GI solution. Measured 2026-12-13 on 2 cores:
N = 10/50/100: 288 / 2514 / 14483 µs (25 / 75 / 275 ADMM iterations) against the whole condensed GI tick
(schedule included) 20 / 543 / 4082 µs, so the sparse formulation was not added.

    .venv/bin/python scripts/sparse_probe.py
"""

import argparse
import time

import numpy as np
import osqp
import scipy.sparse as sp

from autopilot.control.factory import Kind, mpc_settings
from autopilot.control.mpc import Backend, LpvMpc
from autopilot.model.lpv import RemusLpv
from autopilot.model.state import TRACKED
from autopilot.replay import closed_loop, load_scenario, scenario_controller

argparse.ArgumentParser(description=__doc__).parse_args()  # --help only: no options

_data = load_scenario()  # the paper scenario's closed loop (autopilot bench's), 400 ticks from 10 s on
_run = closed_loop(_data, scenario_controller(_data, Kind.LPV_MPC), ticks=1400)
veh, S, Rf = _data.vehicle, _run.states[1000:], _run.refs[1000:]
for N in (10, 50, 100):
    s = mpc_settings(veh, {"horizon": N, "backend": Backend.GI})
    mpc = LpvMpc(RemusLpv(veh), s, TRACKED)
    mpc.reset(np.array([0, 0, 3.0]))
    nx, nu, p = 9, 3, 3
    Q, Sw, R = s.weights()
    # variables per stage i: du_i (3), u_i (3), x_{i+1} (9)  -> 15 per stage
    nz = N * 15

    def idx_du(i):
        return i * 15

    def idx_u(i):
        return i * 15 + 3

    def idx_x(i):
        return i * 15 + 6

    P = sp.lil_matrix((nz, nz))
    for i in range(N):
        W = Sw if i == N - 1 else Q
        for a in range(3):
            P[idx_du(i) + a, idx_du(i) + a] = R[a, a]
        for c, t in enumerate(TRACKED):
            P[idx_x(i) + t, idx_x(i) + t] = W[c, c]
    P = sp.triu(P.tocsc(), format="csc")
    # equality rows: u_i - u_{i-1} - du_i = 0 (u_{-1} given), x_{i+1} - Ad_i x_i - Bd_i u_i = 0
    rows, cols, vals = [], [], []
    r0 = 0
    Ad = np.zeros((N, nx, nx))
    Bd = np.zeros((N, nx, nu))
    Ed = np.zeros((N, 9))
    mpc._model.schedule(
        np.r_[1.5, np.zeros(8)], np.array([0, 0, 3.0]), np.zeros((N, nu)), 0.01, np.zeros(9), Ad, Bd, Ed
    )
    # pattern with all Ad/Bd entries (dense blocks) so the sparsity never changes
    ad_pos = []  # (data index) filled later
    for i in range(N):
        for a in range(3):
            rows += [r0 + a, r0 + a]
            cols += [idx_u(i) + a, idx_du(i) + a]
            vals += [1.0, -1.0]
            if i > 0:
                rows.append(r0 + a)
                cols.append(idx_u(i - 1) + a)
                vals.append(-1.0)
        r0 += 3
        for a in range(nx):
            rows.append(r0 + a)
            cols.append(idx_x(i) + a)
            vals.append(1.0)
            for b in range(nx):
                if i > 0:
                    rows.append(r0 + a)
                    cols.append(idx_x(i - 1) + b)
                    vals.append(-1.0)  # placeholder
            for b in range(nu):
                rows.append(r0 + a)
                cols.append(idx_u(i) + b)
                vals.append(-1.0)
        r0 += nx
    neq = r0
    # bounds rows: identity on du and u
    for i in range(N):
        for a in range(3):
            rows.append(r0)
            cols.append(idx_du(i) + a)
            vals.append(1.0)
            r0 += 1
            rows.append(r0)
            cols.append(idx_u(i) + a)
            vals.append(1.0)
            r0 += 1
    m = r0
    A = sp.csc_matrix((vals, (rows, cols)), shape=(m, nz))
    A.sort_indices()
    Acoo = A.tocoo()
    # map (row, col) -> data index in CSC
    pos = {}
    for k in range(A.shape[1]):
        for j in range(A.indptr[k], A.indptr[k + 1]):
            pos[(A.indices[j], k)] = j
    solver = osqp.OSQP()
    l = np.zeros(m)
    u = np.zeros(m)
    solver.setup(
        P,
        np.zeros(nz),
        A,
        l,
        u,
        eps_abs=1e-5,
        eps_rel=1e-5,
        max_iter=4000,
        polishing=False,
        verbose=False,
        warm_starting=True,
    )
    Ax = A.data.copy()
    # index arrays for Ad, Bd entries
    ad_idx = np.full((N, nx, nx), -1)
    bd_idx = np.zeros((N, nx, nu), dtype=int)
    r0 = 0
    for i in range(N):
        r0 += 3
        for a in range(nx):
            for b in range(nx):
                if i > 0:
                    ad_idx[i, a, b] = pos[(r0 + a, idx_x(i - 1) + b)]
            for b in range(nu):
                bd_idx[i, a, b] = pos[(r0 + a, idx_u(i) + b)]
        r0 += nx
    times = []
    diffs = []
    mpc2 = LpvMpc(RemusLpv(veh), s, TRACKED)
    mpc2.reset(np.array([0, 0, 3.0]))
    for k in range(60 if N >= 50 else 300):
        x = S[k, :9]
        ref = Rf[k]
        out = mpc2.step(x, ref, with_plan=True)  # condensed GI, also gives the schedule (Ad, Bd) used
        Ad, Bd = mpc2._b.Ad, mpc2._b.Bd
        u_prev = mpc2._u_prev - out.du  # u_{k-1} before this tick
        t0 = time.perf_counter_ns()
        for i in range(N):
            if i > 0:
                Ax[ad_idx[i].ravel()] = -Ad[i].ravel()
            Ax[bd_idx[i].ravel()] = -Bd[i].ravel()
        q = np.zeros(nz)
        l[:] = 0
        u[:] = 0
        for a in range(3):
            l[a] = u[a] = u_prev[a]  # u_0 - du_0 = u_prev
        l[3 : 3 + nx] = u[3 : 3 + nx] = Ad[0] @ x  # x_1 - Bd_0 u_0 = Ad_0 x_0
        for i in range(N):
            W = Sw if i == N - 1 else Q
            for c, t in enumerate(TRACKED):
                q[idx_x(i) + t] = -W[c, c] * ref[c]
        bo = neq
        for _ in range(N):
            for a in range(3):
                l[bo] = -s.du_max[a]
                u[bo] = s.du_max[a]
                bo += 1
                l[bo] = s.u_min[a]
                u[bo] = s.u_max[a]
                bo += 1
        solver.update(Ax=Ax, q=q, l=l, u=u)
        res = solver.solve(raise_error=False)
        times.append((time.perf_counter_ns() - t0) / 1e3)
        du_sparse = res.x[[idx_du(0) + a for a in range(3)]]
        diffs.append(np.abs(du_sparse - out.plan[0]).max())
        iters = res.info.iter
    print(
        f"N={N}: sparse OSQP p50 {np.percentile(times, 50):.0f} us (iter {iters}), "
        f"max |du diff| vs condensed GI {max(diffs):.2e}"
    )
