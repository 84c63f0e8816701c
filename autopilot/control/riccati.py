"""The LPV-MPC problem in its sparse stage-wise form, solved in O(N) per factorisation on the Riccati recursion:
a warm-started active-set method, and an interior point where that does not settle.

The condensed QP of autopilot.control.qp (eq. 30) costs O(N²) to form and O((Nm)³) to factorise; at N = 100
that is milliseconds. The same problem, kept stage-wise over the augmented state x̃ = [x; u_{k-1}] (eq. 22), is

    minimise   Σ_{i=1}^{N} ½ (C̃x̃_i − r_i)ᵀ Q_i (C̃x̃_i − r_i) + Σ_{i=0}^{N-1} ½ Δu_iᵀ R Δu_i     (eq. 21, Q_N = S)
    subject to x̃_{i+1} = Ã_i x̃_i + B̃_i Δu_i,   x̃_0 = [x_k; u_{k-1}]
               −Δu_max ≤ Δu_i ≤ Δu_max                        (simple bounds on the input)
               u_min ≤ (x̃_{i+1})_u ≤ u_max                    (the cumulative rows of eq. 32 are state bounds)

so every constraint is a simple bound on one stage variable. A primal-dual interior point (Mehrotra predictor-
corrector, as in HPIPM's ocp_qp IPM) turns each Newton step into an unconstrained LQ problem with the barrier
terms on the diagonal of the stage Hessians, solved by the Riccati recursion: one factorisation per iteration
(O(N (nx+m)³)), two vector passes (O(N (nx+m)²)). Written for this project from the textbook algorithm
(Rao, Wright & Rawlings 1998; Frison's HPIPM): no code is taken from either.

The state ψ (or any state that neither the cost nor the constraints see, directly or through the dynamics of
the states they do see) does not change the optimum; it is dropped from the recursion on every solve (the
test is on the stage matrices' zeros, so it is exact for any model).

Before the interior point, a primal-dual active-set method works on the same recursion, warm-started from the last
solve's active set shifted one stage (a receding horizon's constraints move one stage per tick): the bounds of
the guessed set are held by an augmented Lagrangian (a large diagonal penalty in the factorisation, multipliers
refined by a few cheap back-substitutions with exact gradients, so the result is exact on the active set), and
the result is kept only if the KKT conditions hold: every other bound satisfied, every active multiplier of the
right sign. Otherwise the violated bounds join and the wrongly signed leave (at most _AS_SETS sets), and then the
interior point solves from scratch. A KKT point of a strictly convex QP is its unique optimum, so the guess
changes the time, never the answer. With an empty guess the first set is the unconstrained optimum.

On a degenerate problem the interior point can stall (its complementarity cycling, seen on one problem the
property tests found); when it runs out of iterations the condensed problem is solved by GI's exact active set
instead (O(N²) to condense, rare, counted in ``RiccatiSolver.rescues``), so a solve is INACCURATE only if that fails.

Same optimum as GiSolver/DaqpSolver on the condensed problem to the interior point's tolerance (property-
tested); an active-set solution sits on its bounds, an interior-point one strictly inside by about that
tolerance.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit
from numpy.typing import NDArray

from autopilot.control.condense import CondensedQp
from autopilot.control.gi import GiSolver
from autopilot.control.qp import Array, IntArray, QpResult, SolveStatus, count_active
from autopilot.control.riccati_recursion import (
    factorise,
    gather,
    kept_states,
    newton_gradient,
    propagate,
    recover,
    solve_lq,
)
from autopilot.control.riccati_sets import (
    NO_DROP,
    apply_drift,
    drop_galloping,
    join_violated,
    shift_stages,
    track_arcs,
)

_OK, _ITER_LIMIT, _NOT_PD, _BAD = 0, 1, 2, 3
_RECURSION_REVISION = 3  # bump on any change to riccati_recursion.py or riccati_sets.py: numba caches riccati.py's
# kernels with theirs compiled in
_RECURSION_SOURCES = "f620a5be87e8c41c"  # those files' hash when the revision was bumped (test_numba_cache)
_TAU = 0.995  # fraction to the boundary
_BREAKDOWN_MU = 100.0  # a failed factorisation within this times tol_mu of the end (λ/s ~ 1e17) ends the solve
_INIT_FRACTION = 1e-3  # initial slack at least this fraction of the bound's width (fewest iterations, measured)
_AS_SETS = 16  # active sets the warm-started active-set method tries (one factorisation each) before the IPM
_AS_PASSES = 12  # augmented-Lagrangian passes on one factorisation before the active set is given up
_AS_KAPPA = 1e8  # penalty on an active bound: this times the input's weight R_cc
_AS_DUAL_RTOL = 1e-10  # an active bound's multiplier counts as negative below −this times the gradient's scale
_AS_STEP_RTOL = 1e-13  # a pass converged: step and active-bound residual below this times (1 + the plan's size)


class RiccatiSolver:
    """The active-set method and interior point on the stage-wise problem (module docstring) for nx states, nu
    inputs, horizon N. It keeps the last solve's active set as the next solve's guess.

    ``solve`` takes the stage matrices Ad (N,nx,nx), Bd (N,nx,nu), x̃_k, the reference r (N,p) and the bounds of
    eq. 32 as stacked (N·nu,) arrays (the condensed backends' convention; ±inf is a missing bound), and returns
    the stacked ΔU with ``cost`` = J of eq. 21 including the constant term (the condensed backends leave c0
    out). ``warm`` (a primal guess, e.g. the last plan shifted) sets the interior point's starting inputs.
    ``iterations`` counts Riccati factorisations: 1 when the guessed active set (or, with none, the
    unconstrained optimum) is the optimum's.
    """

    def __init__(
        self,
        nx: int,
        nu: int,
        horizon: int,
        tracked: Sequence[int],
        Q: Array,
        S: Array,
        R: Array,
        *,
        tol: float = 1e-9,
        tol_mu: float = 1e-14,
        iter_limit: int = 50,
    ) -> None:
        N, nt, p = horizon, nx + nu, len(tracked)
        self._nx, self._nu, self._N = nx, nu, N
        self._tol, self._tol_mu, self._iter_limit = tol, tol_mu, iter_limit
        self._tracked = np.array(tracked, dtype=np.int64)
        self._Qs = np.array([Q] * (N - 1) + [S], dtype=np.float64).reshape(N, p, p)
        self._R = np.ascontiguousarray(R, dtype=np.float64)
        self._stage = np.zeros((N, nt, nt))  # the kept rows and columns of [Ad Bd] (Ã = [[A, B], [0, I]])
        self._Hx = np.zeros((N, nt, nt))  # C̃ᵀQ_iC̃ on the kept x̃
        self._P = np.zeros((N + 1, nt, nt))
        self._L = np.zeros((N, nu, nu))
        self._W = np.zeros((N, nu, nt))
        self._x = np.zeros((2, N + 1, nt))  # x̃, Δx̃
        self._u = np.zeros((2, N, nu))  # Δu, its Newton step
        self._vec = np.zeros((2, N, nt))  # gradient g_x, linear cost q_x
        self._work = np.zeros((3, nt, nt))  # P Ã, Ãᵀ P Ã, vectors of the LQ solve
        self._vu = np.zeros((4, N, nu))  # gradient g_u, w, barrier diagonals D_u, D_x
        # Bounds flat, in four groups of N·nu (box lower, box upper, cumulative lower, cumulative upper).
        self._ipm = np.zeros((10, 4 * N * nu))  # s, λ, Δs, Δλ, Δs_aff, Δλ_aff, r_c, bound, z, Δz
        self._keep = np.zeros(nt, dtype=np.int64)
        self._out = np.zeros(N * nu)
        # flag, iterations, kept x̃ components, active sets, their passes, recursion steps factorised (stages)
        self._info = np.zeros(6, dtype=np.int64)
        self._cost = np.zeros(1)
        # The last solve's active set, per bounded variable (Δu stacked, then the u part of x̃_1..x̃_N): −1 free,
        # 0 on its lower bound, 1 on its upper bound; and the multipliers (ν, the gradient's term) of those bounds.
        self._act = np.full(2 * N * nu, -1, dtype=np.int64)
        self._mult = np.zeros(2 * N * nu)
        # The active-set method's workspace: the penalty per input (a constant), bounds to drop, chains' gallops.
        self._rho = _AS_KAPPA * np.diag(self._R).copy()
        self._drop = np.zeros(2 * N * nu, dtype=np.bool_)
        self._gallop = np.zeros((3, 2 * nu), dtype=np.int64)
        self._arcs = np.full((4, 2 * nu), -1, dtype=np.int64)
        self._arcs[2:] = 0
        self._Q, self._S = np.asarray(Q, dtype=np.float64), np.asarray(S, dtype=np.float64)  # for the rescue
        self._rescue: tuple[CondensedQp, GiSolver, Array] | None = None  # built on the first rescue
        self.rescues = 0
        """Solves the interior point did not finish and the condensed problem solved instead (see ``solve``)."""

    def solve(
        self,
        Ad: Array,
        Bd: Array,
        x_aug: Array,
        r: Array,
        lb_box: Array,
        ub_box: Array,
        lb_cum: Array,
        ub_cum: Array,
        warm: Array | None,
    ) -> QpResult:
        N, nu = self._N, self._nu
        has_warm = warm is not None
        riccati_ipm(
            Ad, Bd, x_aug, r, self._tracked, self._Qs, self._R, lb_box, ub_box, lb_cum, ub_cum,
            warm if warm is not None else self._out, has_warm, self._tol, self._tol_mu, self._iter_limit,
            self._stage, self._Hx, self._P, self._L, self._W, self._x, self._u, self._vec, self._work, self._vu,
            self._ipm, self._keep, self._out, self._info, self._cost, self._act, self._mult, self._rho,
            self._drop, self._gallop, self._arcs,
        )  # fmt: skip
        flag, iterations = int(self._info[0]), int(self._info[1])
        if flag == _ITER_LIMIT:
            return self._rescued(Ad, Bd, x_aug, r, lb_box, ub_box, lb_cum, ub_cum, warm, iterations)
        if flag != _OK:
            self._act[:] = -1  # the next solve starts from no guess
            return QpResult(np.full(N * nu, np.nan), SolveStatus.FAILED, iterations, math.nan, 0)
        active = count_active(self._out, nu, lb_box, ub_box, lb_cum, ub_cum)
        return QpResult(self._out, SolveStatus.OK, iterations, float(self._cost[0]), active)

    def _rescued(
        self, Ad: Array, Bd: Array, x_aug: Array, r: Array, lb_box: Array, ub_box: Array, lb_cum: Array,
        ub_cum: Array, warm: Array | None, iterations: int,
    ) -> QpResult:  # fmt: skip
        """The interior point ran out of iterations: on degenerate problems (bounds active with zero multipliers,
        found by the property tests) its complementarity can stall far from the optimum. The same problem,
        condensed (O(N²), milliseconds at N = 100) and solved by GI's exact active set, gives the optimum
        instead; rare, and counted in ``rescues``. INACCURATE only if that fails too."""
        N, nu = self._N, self._nu
        self._act[:] = -1  # the next solve starts from no guess
        if self._rescue is None:
            qp = CondensedQp(N, self._nx, nu, list(self._tracked), self._Q, self._S, self._R)
            self._rescue = (qp, GiSolver(nu, N), np.zeros((N, self._nx)))
        qp, gi, Ed = self._rescue
        c0 = qp.build(Ad, Bd, Ed, x_aug, r)
        res = gi.solve(qp.H, qp.f, lb_box, ub_box, lb_cum, ub_cum, warm)
        if res.status is not SolveStatus.OK or not np.all(np.isfinite(res.x)):
            return QpResult(np.full(N * nu, np.nan), SolveStatus.INACCURATE, iterations, math.nan, 0)
        self.rescues += 1
        self._out[:] = res.x
        return QpResult(self._out, SolveStatus.OK, iterations + res.iterations, res.cost + c0, res.active_constraints)


# ----------------------------------------------------------------------------------------------------------
# Kernels: the active-set method and the interior point, on the recursion of autopilot.control.riccati_recursion
# (its header says how the stage variables are laid out).


@njit(cache=True)
def _penalised_gradient(
    Hx: Array, qx: Array, R: Array, x: Array, u: Array, ipm: Array, nk: int, nu: int, gx: Array, gu: Array,
    Du: Array, Dx: Array, act: IntArray, mult: Array, rho: Array,
) -> None:  # fmt: skip
    """The augmented Lagrangian's gradient at (x̃, Δu) (the cost's, exact, plus ν + ρ (z − bound) on each active
    bound) and its penalty diagonals ρ."""
    newton_gradient(Hx, qx, R, x, u, ipm, nk, nu, gx, gu, Du, Dx, False)
    bound, z = ipm[7], ipm[8]
    m = u.shape[0] * nu
    ns = nk - nu
    for v in range(2 * m):
        if act[v] < 0:
            continue
        q = v % m
        j = (0 if v < m else 2 * m) + act[v] * m + q
        i, c = q // nu, q % nu
        term = mult[v] + rho[c] * (z[j] - bound[j])
        if v < m:
            gu[i, c] += term
            Du[i, c] += rho[c]
        else:
            gx[i, ns + c] += term
            Dx[i, c] += rho[c]


@njit(cache=True)
def _active_set(
    stage: Array, ns: int, nu: int, Hx: Array, qx: Array, R: Array, x: Array, u: Array, dx: Array, du: Array,
    gx: Array, gu: Array, w: Array, Du: Array, Dx: Array, P: Array, L: Array, W: Array, PM: Array, G: Array,
    pv: Array, ipm: Array, act: IntArray, mult: Array, info: IntArray, rho: Array, drop: NDArray[np.bool_],
    gallop: IntArray,
) -> int:  # fmt: skip
    """The primal-dual active-set method from the guess act (module docstring). Returns the number of sets tried
    when it ended on a KKT point (x̃, Δu in x, u, on their active bounds exactly; act, mult its active set and
    multipliers), 0 when the unconstrained problem's factorisation failed (not positive definite), minus the
    number of sets tried when it gave up."""
    N = u.shape[0]
    m = N * nu
    nk = ns + nu
    bound, z = ipm[7], ipm[8]
    for v in range(2 * m):  # a guess on a missing bound (or a bound the problem no longer has) is dropped
        if act[v] >= 0 and not math.isfinite(bound[(0 if v < m else 2 * m) + act[v] * m + v % m]):
            act[v] = -1
    u[:, :] = 0.0
    for i in range(N):
        propagate(stage[i], ns, nu, x[i], u[i], x[i + 1])
    gather(x, u, ns, nu, z)
    newton_gradient(Hx, qx, R, x, u, ipm, nk, nu, gx, gu, Du, Dx, False)
    dual_scale = max(1.0, np.max(np.abs(gx[:, :nk])), np.max(np.abs(gu)))
    drop[:] = False
    # Per chain (a variable's bounds over the stages): the stage the last drop ended at, its direction, its streak.
    gallop[:, :] = 0
    gallop[0, :] = NO_DROP
    top = N  # the stages to refactorise from (factorise): all on the first set, then the latest changed one's
    for sets in range(1, _AS_SETS + 1):
        n_act = 0
        for v in range(2 * m):
            n_act += act[v] >= 0
        _penalised_gradient(Hx, qx, R, x, u, ipm, nk, nu, gx, gu, Du, Dx, act, mult, rho)
        info[5] += min(top, N - 1) + 1
        if not factorise(stage, ns, nu, Hx, R, Du, Dx, P, L, W, PM, G, top):
            return 0 if n_act == 0 else -sets
        converged = False
        for _ in range(_AS_PASSES):
            info[4] += 1
            solve_lq(stage, ns, nu, P, L, W, gx, gu, w, dx, du, pv)
            size, step = 1.0, 0.0
            for i in range(N):
                for c in range(nu):
                    u[i, c] += du[i, c]
                    size = max(size, abs(u[i, c]))
                    step = max(step, abs(du[i, c]))
                propagate(stage[i], ns, nu, x[i], u[i], x[i + 1])
            gather(x, u, ns, nu, z)
            if n_act == 0:  # no penalty: one Newton step is exact on the quadratic
                converged = True
                break
            resid = 0.0
            for v in range(2 * m):
                if act[v] >= 0:
                    j = (0 if v < m else 2 * m) + act[v] * m + v % m
                    r = z[j] - bound[j]
                    mult[v] += rho[(v % m) % nu] * r
                    resid = max(resid, abs(r) / (1.0 + abs(bound[j])))
            if step <= _AS_STEP_RTOL * size and resid <= _AS_STEP_RTOL:
                converged = True
                break
            _penalised_gradient(Hx, qx, R, x, u, ipm, nk, nu, gx, gu, Du, Dx, act, mult, rho)
        if not converged:  # e.g. a box and an absolute bound of one input on one stage that no Δu meets together
            return -sets
        # KKT: the other bounds satisfied, the active multipliers of the right sign (μ = −ν on a lower bound,
        # ν on an upper one). Else the violated bounds join and the wrongly signed leave, all at once.
        changed = False
        for v in range(2 * m):
            drop[v] = act[v] >= 0 and (-mult[v] if act[v] == 0 else mult[v]) < -_AS_DUAL_RTOL * dual_scale
            changed |= drop[v]
        top = join_violated(act, mult, z, bound, m, nu, gallop)
        changed |= top >= 0
        if changed:
            top = max(top, drop_galloping(act, mult, drop, m, nu, gallop))
        if not changed:
            _snap(stage, ns, nu, x, u, ipm, act)
            return sets
    return -_AS_SETS


@njit(cache=True)
def _snap(stage: Array, ns: int, nu: int, x: Array, u: Array, ipm: Array, act: IntArray) -> None:
    """Put the active bounds' variables exactly on their bounds (they are within _AS_STEP_RTOL): a box bound
    sets Δu_i, an absolute one the Δu_i that brings u_{i+1} onto it."""
    N = u.shape[0]
    m = N * nu
    bound = ipm[7]
    for i in range(N):
        for c in range(nu):
            q = i * nu + c
            if act[q] >= 0:
                u[i, c] = bound[act[q] * m + q]
            if act[m + q] >= 0:
                u[i, c] = bound[(2 + act[m + q]) * m + q] - x[i, ns + c]
        propagate(stage[i], ns, nu, x[i], u[i], x[i + 1])


@njit(cache=True)
def riccati_ipm(
    Ad: Array, Bd: Array, x_aug: Array, r: Array, tracked: IntArray, Qs: Array, R: Array, lb_box: Array,
    ub_box: Array, lb_cum: Array, ub_cum: Array, warm: Array, has_warm: bool, tol: float, tol_mu: float,
    iter_limit: int, stage: Array, Hx: Array, P: Array, L: Array, W: Array, xs: Array, us: Array, vec: Array,
    work: Array, vu: Array, ipm: Array, keep: IntArray, out: Array, info: IntArray, cost: Array, act: IntArray,
    mult: Array, rho: Array, drop: NDArray[np.bool_], gallop: IntArray, arcs: IntArray,
) -> None:  # fmt: skip
    """RiccatiSolver's solve: the warm-started active set, then if needed the interior point; out = stacked ΔU,
    info = (flag, factorisations, kept x̃ components, active sets tried, their passes, recursion steps run by
    the factorisations: N each, fewer when the active set refactorises from its latest changed stage), cost[0]
    = J (eq. 21). act, mult: the last solve's active set and multipliers in, this one's out."""
    N, nx, nu = Bd.shape
    p = tracked.shape[0]
    m = N * nu
    info[0], info[1], info[3], info[4], info[5] = _BAD, 0, 0, 0, 0
    nk = kept_states(Ad, Bd, tracked, keep)
    info[2] = nk
    ns = nk - nu
    x, dx, u, du = xs[0], xs[1], us[0], us[1]
    gx, qx = vec[0], vec[1]
    PM, G, pv = work[0], work[1], work[2, :2]
    gu, w, Du, Dx = vu[0], vu[1], vu[2], vu[3]
    for i in range(N):  # the kept rows and columns of [Ad Bd]
        for a in range(ns):
            for b in range(ns):
                stage[i, a, b] = Ad[i, keep[a], keep[b]]
            for c in range(nu):
                stage[i, a, ns + c] = Bd[i, keep[a], c]
    # Stage cost on the kept x̃: Hx = C̃ᵀQ_iC̃, qx = −C̃ᵀQ_i r_i, and the constant ½ Σ r_iᵀ Q_i r_i.
    pos = np.empty(p, dtype=np.int64)
    for a in range(p):
        for j in range(ns):
            if keep[j] == tracked[a]:
                pos[a] = j
    Hx[:, :nk, :nk] = 0.0
    qx[:, :nk] = 0.0
    c_ref = 0.0
    for i in range(N):
        for a in range(p):
            for b in range(p):
                Hx[i, pos[a], pos[b]] = Qs[i, a, b]
                qx[i, pos[a]] -= Qs[i, a, b] * r[i, b]
                c_ref += 0.5 * r[i, a] * Qs[i, a, b] * r[i, b]
    # Bounds: eq. 32's cumulative rows bound Σ Δu, the state holds u_{k-1} + Σ Δu.
    sl, lam, bound, z = ipm[0], ipm[1], ipm[7], ipm[8]
    for q in range(m):
        c = q % nu
        bound[q], bound[m + q] = lb_box[q], ub_box[q]
        bound[2 * m + q], bound[3 * m + q] = lb_cum[q] + x_aug[nx + c], ub_cum[q] + x_aug[nx + c]
        for g in (0, 2):
            lo, hi = bound[g * m + q], bound[(g + 1) * m + q]
            if math.isnan(lo) or math.isnan(hi) or lo > hi:
                return
    for j in range(nk):
        x[0, j] = x_aug[keep[j]]
    # First the active-set method from the last active set shifted one stage (with no guess: the unconstrained
    # optimum, and a tick with no active constraint costs one recursion).
    shift_stages(act, mult, N, nu)
    apply_drift(act, mult, m, nu, arcs)
    sets = _active_set(
        stage, ns, nu, Hx, qx, R, x, u, dx, du, gx, gu, w, Du, Dx, P, L, W, PM, G, pv, ipm, act, mult, info, rho,
        drop, gallop,
    )  # fmt: skip
    info[3] = abs(sets)
    if sets > 0:
        _finish(stage, ns, nu, Hx, qx, R, c_ref, x, u, out, cost)
        if not np.isfinite(cost[0]):
            info[0] = _NOT_PD
            return
        info[0], info[1] = _OK, sets
        track_arcs(act, m, nu, arcs)
        return
    if sets == 0:  # a factorisation failed: not positive definite
        info[0] = _NOT_PD
        return
    # Else the interior point from the warm inputs (or zero) and the states they give; slacks at least a
    # fraction of each bound's width, multipliers 1/width.
    for i in range(N):
        for c in range(nu):
            u[i, c] = warm[i * nu + c] if has_warm else 0.0
        propagate(stage[i], ns, nu, x[i], u[i], x[i + 1])
    gather(x, u, ns, nu, z)
    n_bounds = 0
    for j in range(4 * m):
        if not math.isfinite(bound[j]):
            sl[j], lam[j] = 1.0, 0.0
            continue
        n_bounds += 1
        side = 1.0 if (j // m) % 2 == 0 else -1.0
        other = bound[j + m] if (j // m) % 2 == 0 else bound[j - m]
        width = max(abs(other - bound[j]), 1e-8) if math.isfinite(other) else 1.0
        sl[j] = max(side * (z[j] - bound[j]), _INIT_FRACTION * width)
        lam[j] = 1.0 / width
    rc = ipm[6]
    rc[:] = 0.0
    newton_gradient(Hx, qx, R, x, u, ipm, nk, nu, gx, gu, Du, Dx, True)
    dual_scale = max(np.max(np.abs(gx[:, :nk])), np.max(np.abs(gu)))
    dual = 1.0  # the stationarity residual shrinks by (1 − α) per step (it is linear in the iterates)
    it = 0
    while True:
        mu = 0.0
        primal = 0.0
        for j in range(4 * m):
            if math.isfinite(bound[j]):
                side = 1.0 if (j // m) % 2 == 0 else -1.0
                mu += sl[j] * lam[j]
                primal = max(primal, abs(side * (z[j] - bound[j]) - sl[j]))
        mu = mu / n_bounds if n_bounds > 0 else 0.0
        if mu <= tol_mu and primal <= tol and dual * dual_scale <= tol:
            break
        if it >= iter_limit:
            info[0], info[1] = _ITER_LIMIT, it
            return
        it += 1
        # Predictor (affine scaling): complementarity target 0.
        for j in range(4 * m):
            rc[j] = -sl[j] * lam[j]
        newton_gradient(Hx, qx, R, x, u, ipm, nk, nu, gx, gu, Du, Dx, True)
        info[5] += N
        if not factorise(stage, ns, nu, Hx, R, Du, Dx, P, L, W, PM, G, N):
            # Next to the end the barrier diagonals of the active bounds reach ~1e17 and P's cancellation
            # breaks Cholesky: the iterate is then as good as converged.
            if primal <= tol and mu <= _BREAKDOWN_MU * tol_mu and dual * dual_scale <= tol:
                break
            info[0], info[1] = _NOT_PD, it
            return
        solve_lq(stage, ns, nu, P, L, W, gx, gu, w, dx, du, pv)
        alpha = recover(ipm, 4 * m, nu, dx, du, ns, 4)
        mu_aff = 0.0
        for j in range(4 * m):
            if math.isfinite(bound[j]):
                mu_aff += (sl[j] + alpha * ipm[4, j]) * (lam[j] + alpha * ipm[5, j])
        mu_aff = mu_aff / n_bounds if n_bounds > 0 else 0.0
        sigma = min(1.0, (mu_aff / mu) ** 3) if mu > 0.0 else 0.0
        # Corrector: centring σμ and the second-order term of the predictor.
        for j in range(4 * m):
            rc[j] = sigma * mu - sl[j] * lam[j] - ipm[4, j] * ipm[5, j] if math.isfinite(bound[j]) else 0.0
        newton_gradient(Hx, qx, R, x, u, ipm, nk, nu, gx, gu, Du, Dx, True)
        solve_lq(stage, ns, nu, P, L, W, gx, gu, w, dx, du, pv)
        alpha = min(1.0, _TAU * recover(ipm, 4 * m, nu, dx, du, ns, 2))
        for i in range(N):
            for c in range(nu):
                u[i, c] += alpha * du[i, c]
            for a in range(nk):
                x[i + 1, a] += alpha * dx[i + 1, a]
        for j in range(4 * m):
            sl[j] += alpha * ipm[2, j]
            lam[j] += alpha * ipm[3, j]
            z[j] += alpha * ipm[9, j]
        dual *= 1.0 - alpha
    _finish(stage, ns, nu, Hx, qx, R, c_ref, x, u, out, cost)
    info[0], info[1] = _OK, it + info[3]
    _guess_from_ipm(ipm, m, act, mult)  # the next solve's guess
    track_arcs(act, m, nu, arcs)


@njit(cache=True)
def _guess_from_ipm(ipm: Array, m: int, act: IntArray, mult: Array) -> None:
    """An active set from the interior point's iterate: a bound is active where its multiplier exceeds its
    slack."""
    sl, lam, bound = ipm[0], ipm[1], ipm[7]
    for v in range(2 * m):
        g = 0 if v < m else 2
        q = v % m
        act[v] = -1
        mult[v] = 0.0
        for side in range(2):
            j = (g + side) * m + q
            if math.isfinite(bound[j]) and lam[j] > sl[j]:
                act[v] = side
                mult[v] = lam[j] if side == 1 else -lam[j]


@njit(cache=True)
def _finish(
    stage: Array, ns: int, nu: int, Hx: Array, qx: Array, R: Array, c_ref: float, x: Array, u: Array,
    out: Array, cost: Array,
) -> None:  # fmt: skip
    """out = the plan u stacked, x̃ = the states it gives (exactly), cost[0] = J (eq. 21) of the plan."""
    N = u.shape[0]
    nk = ns + nu
    J = c_ref
    for i in range(N):
        propagate(stage[i], ns, nu, x[i], u[i], x[i + 1])
        for a in range(nk):
            t = qx[i, a]
            for b in range(nk):
                t += 0.5 * Hx[i, a, b] * x[i + 1, b]
            J += t * x[i + 1, a]
        for c in range(nu):
            for d in range(nu):
                J += 0.5 * u[i, c] * R[c, d] * u[i, d]
            out[i * nu + c] = u[i, c]
    cost[0] = J
