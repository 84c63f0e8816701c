"""The Riccati recursion's stage kernels of autopilot.control.riccati: which states the problem sees, the
factorisation of one Newton (or penalised) step's LQ problem, its solution by two vector passes, the exact
gradient, and the interior point's step recovery. Split from riccati.py (issue 13: no file over 600 lines), which
keeps the solver, the active-set method and the interior point built on these.

numba caches a kernel by its own file: riccati.py's kernels compile these in, so a change here must bump
riccati.py's ``_RECURSION_REVISION`` (or their cached machine code keeps the old version).

Stage variables: Δu_i (i = 0..N−1) and the kept components of x̃_i (i = 1..N); x̃_0 is fixed. The kept x̃ is
[s; u]: ns states, then the nu components of u_{k-1} + Σ Δu. Row i of x-indexed stage arrays (gradients, Hx)
belongs to x̃_{i+1}.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


@njit(cache=True)
def kept_states(Ad: Array, Bd: Array, tracked: IntArray, keep: IntArray) -> int:
    """Fill keep[:n] with the x̃ components the cost or the constraints depend on (tracked states, the inputs'
    memory u, and every state some kept state's dynamics reads at some stage); return n. Ordered: states
    first, then the nu input components (always kept, they carry the absolute-limit rows)."""
    N, nx, nu = Bd.shape
    need = np.zeros(nx, dtype=np.bool_)
    for t in tracked:
        need[t] = True
    changed = True
    while changed:
        changed = False
        for a in range(nx):
            if not need[a]:
                continue
            for b in range(nx):
                if need[b] or a == b:
                    continue
                for i in range(N):
                    if Ad[i, a, b] != 0.0:
                        need[b] = True
                        changed = True
                        break
    n = 0
    for a in range(nx):
        if need[a]:
            keep[n] = a
            n += 1
    for b in range(nu):
        keep[n] = nx + b
        n += 1
    return n


@njit(cache=True)
def factorise(
    stage: Array, ns: int, nu: int, Hx: Array, R: Array, Du: Array, Dx: Array, P: Array, L: Array, W: Array,
    PM: Array, G: Array, top: int,
) -> bool:  # fmt: skip
    """Riccati factorisation of the Newton LQ problem, stage Hessians Hx_i + diag(D_x) (on x̃_{i+1}'s u part)
    and R + diag(D_u). With Ã = [[A, B], [0, I]] and B̃ = [B; I] (eq. 22) B̃ is Ã's u columns, so one product
    G = Ãᵀ P_{i+1} Ã gives all three blocks: P_N = H_N and for i = N−1..0
        Re = R̃_i + G_uu = L_i L_iᵀ,   W_i = L_i⁻¹ G_u·,   P_i = H_i + G − W_iᵀ W_i.
    False if some Re is not positive definite (or not finite). PM, G (nk, nk) are scratch.

    Only the recursion's steps i = top..0 are run (top ≥ N: all, P_N included): the recursion runs backwards,
    so P_i, L_i, W_i for i > top depend only on stages above top. Valid, and then bit-identical to a full
    factorisation, when the last call completed (returned True) on the same stage, Hx and R, and since then
    only D_u[i] for i ≤ top and D_x[i − 1] for 1 ≤ i ≤ top (x̃_i's diagonal enters P_i) changed."""
    N = stage.shape[0]
    nk = ns + nu
    if top >= N:
        for a in range(nk):
            for b in range(nk):
                P[N, a, b] = Hx[N - 1, a, b]
        for c in range(nu):
            P[N, ns + c, ns + c] += Dx[N - 1, c]
        top = N - 1
    for i in range(top, -1, -1):
        M, Pn = stage[i], P[i + 1]
        # PM = P Ã: the state columns P_·s A, the u columns P_·s B + P_·u.
        for a in range(nk):
            for b in range(nk):
                PM[a, b] = Pn[a, b] if b >= ns else 0.0
            for k in range(ns):
                pak = Pn[a, k]
                if pak == 0.0:
                    continue
                for b in range(nk):
                    PM[a, b] += pak * M[k, b]
        # G = Ãᵀ PM (upper triangle): state rows Aᵀ PM_s·, u rows Bᵀ PM_s· + PM_u·.
        for a in range(nk):
            for b in range(a, nk):
                G[a, b] = PM[a, b] if a >= ns else 0.0
            for k in range(ns):
                mka = M[k, a]
                if mka == 0.0:
                    continue
                for b in range(a, nk):
                    G[a, b] += mka * PM[k, b]
        for a in range(nk):
            for b in range(a):
                G[a, b] = G[b, a]
        Li, Wi = L[i], W[i]
        for j in range(nu):  # Cholesky of Re = R + D_u + G_uu
            s = R[j, j] + Du[i, j] + G[ns + j, ns + j]
            for k in range(j):
                s -= Li[j, k] * Li[j, k]
            if not s > 0.0:
                return False
            Li[j, j] = math.sqrt(s)
            for a in range(j + 1, nu):
                t = R[a, j] + G[ns + a, ns + j]
                for k in range(j):
                    t -= Li[a, k] * Li[j, k]
                Li[a, j] = t / Li[j, j]
                Li[j, a] = 0.0
        for c in range(nu):  # W = L⁻¹ G_u·
            for b in range(nk):
                s = G[ns + c, b]
                for k in range(c):
                    s -= Li[c, k] * Wi[k, b]
                Wi[c, b] = s / Li[c, c]
        if i == 0:
            break
        Pi = P[i]
        for a in range(nk):
            for b in range(a, nk):
                s = Hx[i - 1, a, b] + G[a, b]
                for c in range(nu):
                    s -= Wi[c, a] * Wi[c, b]
                Pi[a, b] = s
                Pi[b, a] = s
        for c in range(nu):
            Pi[ns + c, ns + c] += Dx[i - 1, c]
    return True


@njit(cache=True)
def solve_lq(
    stage: Array, ns: int, nu: int, P: Array, L: Array, W: Array, gx: Array, gu: Array, w: Array, dx: Array,
    du: Array, pv: Array,
) -> None:  # fmt: skip
    """The Newton step of the factorised LQ problem: minimise Σ ½ΔᵀHΔ + gᵀΔ over Δx̃_{i+1} = Ã Δx̃_i + B̃ Δu_i
    with Δx̃_0 = 0 (the iterates satisfy the dynamics, so the step does too). pv (2, nk) is scratch."""
    N = stage.shape[0]
    nk = ns + nu
    p, t = pv[0], pv[1]
    p[:nk] = gx[N - 1, :nk]  # p_N
    for i in range(N - 1, -1, -1):
        M = stage[i]
        # t = Ãᵀ p: state rows Aᵀ p_s, u rows Bᵀ p_s + p_u (= B̃ᵀ p).
        for a in range(nk):
            s = p[a] if a >= ns else 0.0
            for k in range(ns):
                s += M[k, a] * p[k]
            t[a] = s
        wi = w[i]
        for c in range(nu):
            s = gu[i, c] + t[ns + c]
            for k in range(c):
                s -= L[i, c, k] * wi[k]
            wi[c] = s / L[i, c, c]
        if i == 0:
            break
        for a in range(nk):
            s = gx[i - 1, a] + t[a]
            for c in range(nu):
                s -= W[i, c, a] * wi[c]
            p[a] = s
    dx[0, :nk] = 0.0
    for i in range(N):
        M, ui = stage[i], du[i]
        for c in range(nu - 1, -1, -1):  # Δu_i = −L⁻ᵀ (W Δx̃_i + w)
            s = w[i, c]
            for b in range(nk):
                s += W[i, c, b] * dx[i, b]
            for k in range(c + 1, nu):
                s += L[i, k, c] * ui[k]
            ui[c] = -s / L[i, c, c]
        propagate(M, ns, nu, dx[i], ui, dx[i + 1])


@njit(cache=True)
def propagate(M: Array, ns: int, nu: int, x: Array, u: Array, out: Array) -> None:
    """out = Ã x + B̃ u on the kept components: s⁺ = A s + B (u_prev + Δu), u⁺ = u_prev + Δu."""
    for c in range(nu):
        out[ns + c] = x[ns + c] + u[c]
    for a in range(ns):
        s = 0.0
        for b in range(ns):
            s += M[a, b] * x[b]
        for c in range(nu):
            s += M[a, ns + c] * out[ns + c]
        out[a] = s


@njit(cache=True)
def gather(x: Array, u: Array, ns: int, nu: int, z: Array) -> None:
    """z = the bounded values in the four groups: Δu (twice) and the u part of x̃_{i+1} (twice)."""
    N = u.shape[0]
    m = N * nu
    for i in range(N):
        for c in range(nu):
            q = i * nu + c
            z[q] = z[m + q] = u[i, c]
            z[2 * m + q] = z[3 * m + q] = x[i + 1, ns + c]


@njit(cache=True)
def newton_gradient(
    Hx: Array, qx: Array, R: Array, x: Array, u: Array, ipm: Array, nk: int, nu: int, gx: Array, gu: Array,
    Du: Array, Dx: Array, with_bounds: bool,
) -> None:  # fmt: skip
    """Gradient of the Newton LQ problem: the cost gradient plus, per bound z·side ≥ bound·side with slack s,
    multiplier λ and complementarity target r_c, the eliminated slack and multiplier terms
    −side λ + side (λ r_p − r_c)/s (r_p = side (z − bound) − s), and the barrier diagonals λ/s (unless not
    with_bounds: the unconstrained problem)."""
    N = u.shape[0]
    m = N * nu
    ns = nk - nu
    for i in range(N):
        for a in range(nk):
            s = qx[i, a]
            for b in range(nk):
                s += Hx[i, a, b] * x[i + 1, b]
            gx[i, a] = s
        for c in range(nu):
            s = 0.0
            for d in range(nu):
                s += R[c, d] * u[i, d]
            gu[i, c] = s
            Du[i, c] = 0.0
            Dx[i, c] = 0.0
    if not with_bounds:
        return
    sl, lam, rc, bound, z = ipm[0], ipm[1], ipm[6], ipm[7], ipm[8]
    for j in range(4 * m):
        if not math.isfinite(bound[j]):
            continue
        side = 1.0 if (j // m) % 2 == 0 else -1.0
        rp = side * (z[j] - bound[j]) - sl[j]
        term = side * (lam[j] * rp - rc[j]) / sl[j] - side * lam[j]
        d = lam[j] / sl[j]
        q = j % m
        i, c = q // nu, q % nu
        if j < 2 * m:
            gu[i, c] += term
            Du[i, c] += d
        else:
            gx[i, ns + c] += term
            Dx[i, c] += d


@njit(cache=True)
def recover(ipm: Array, m4: int, nu: int, dx: Array, du: Array, ns: int, ds_row: int) -> float:
    """Δs, Δλ of the step (Δx̃, Δu) into ipm rows ds_row, ds_row + 1; return the largest step ≤ 1 keeping s, λ
    non-negative. Missing bounds (infinite) keep Δs = Δλ = 0."""
    dz = ipm[9]
    gather(dx, du, ns, nu, dz)
    sl, lam, rc, bound, z = ipm[0], ipm[1], ipm[6], ipm[7], ipm[8]
    ds_out, dl_out = ipm[ds_row], ipm[ds_row + 1]
    m = m4 // 4
    alpha = 1.0
    for j in range(m4):
        if not math.isfinite(bound[j]):
            ds_out[j] = dl_out[j] = 0.0
            continue
        side = 1.0 if (j // m) % 2 == 0 else -1.0
        ds = side * dz[j] + side * (z[j] - bound[j]) - sl[j]
        dl = (rc[j] - lam[j] * ds) / sl[j]
        ds_out[j], dl_out[j] = ds, dl
        if ds < 0.0 and -sl[j] / ds < alpha:
            alpha = -sl[j] / ds
        if dl < 0.0 and -lam[j] / dl < alpha:
            alpha = -lam[j] / dl
    return alpha
