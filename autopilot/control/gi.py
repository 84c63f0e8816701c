"""The Goldfarb-Idnani dual active-set QP (Math. Programming 27, 1983), compiled with numba for the condensed
LPV-MPC problem of autopilot.control.qp (eqs. 30-32): the rows are the 2·Nm simple bounds and cumulative sums,
never formed as a matrix. ``gi_solve`` is also called by the fused compiled tick (autopilot.model.lpv).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from autopilot.control.qp import QpResult, SolveStatus

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]
Bounds = tuple[Array, Array, Array, Array]
"""(lb_box, ub_box, lb_cum, ub_cum): the simple bounds and the cumulative rows' bounds, each (n,), travelling
together through the kernels below."""

_GI_OK, _GI_NOT_PD, _GI_INFEASIBLE, _GI_ITER_LIMIT, _GI_BAD_BOUNDS = 0, 1, 2, 3, 4
GI_INACCURATE = 5
"""gi_solve flag: it ended, but a row is off its bounds by more than _GI_FINAL_RTOL (cancellation on a badly
scaled problem): the caller must not use the solution as optimal."""
_GI_VIOLATION_TOL = 1e-9  # a row counts as violated beyond this distance from its bound (per unit ‖a‖)
_GI_DEPENDENT_RTOL = 1e-11  # zᵀn below this times ‖Jᵀn‖²: the row lies in the span of the active ones
_GI_FINAL_RTOL = 1e-8  # the final check: every row within this times (1 + |bound|) per unit ‖a‖
_GI_MAX_RANGE = 1e8
"""An unconstrained optimum beyond this times (1 + the largest finite bound) is reported GI_INACCURATE: the active
set is then found by cancelling huge numbers (measured: wrong answers from |f| ~ 1e10 with bounds ~ 0.03)."""


def gi_iter_limit(n: int) -> int:
    """Add/drop steps allowed to gi_solve for n variables (saturated problems measured up to ~half of it)."""
    return 8 * n


class GiSolver:
    """The Goldfarb-Idnani dual active-set method (Math. Programming 27, 1983), compiled for the structure of
    eq. 32: the rows are the 2·Nm simple bounds and cumulative sums, never formed as a matrix.

    It starts from the unconstrained optimum −H⁻¹f (Cholesky) and adds the most violated row until none is
    violated, so a tick with no active constraint costs one factorisation and two triangular solves, and the
    result is exact on the active set (a KKT point to rounding). The cumulative row of the first stage equals
    the simple bound of that stage; the two are merged (intersection of bounds). ``warm`` is not used: the
    method needs no starting point and every tick's problem is solved from scratch.
    """

    def __init__(self, nu: int, horizon: int, *, iter_limit: int = 0) -> None:
        n = nu * horizon
        self._nu = nu
        self._iter_limit = iter_limit if iter_limit > 0 else gi_iter_limit(n)
        self._L = np.zeros((n, n))
        self._J = np.zeros((n, n))
        self._R = np.zeros((n, n))
        self._x = np.zeros(n)
        self._work = np.zeros((4, n))  # d, z, r (dual direction), λ of the active rows
        self._active = np.zeros((2, n), dtype=np.int64)  # row index, side (+1 lower bound, −1 upper bound)
        self._counts = np.zeros(2, dtype=np.int64)  # iterations, active rows
        self._cost = np.zeros(1)

    def solve(
        self, H: Array, f: Array, lb_box: Array, ub_box: Array, lb_cum: Array, ub_cum: Array, warm: Array | None
    ) -> QpResult:
        flag = gi_solve(
            H, f, lb_box, ub_box, lb_cum, ub_cum, self._nu, self._iter_limit,
            self._L, self._J, self._R, self._x, self._work, self._active, self._counts, self._cost,
        )  # fmt: skip
        if flag != _GI_OK:
            status = SolveStatus.INACCURATE if flag == GI_INACCURATE else SolveStatus.FAILED
            return QpResult(np.full(f.size, np.nan), status, int(self._counts[0]), math.nan, 0)
        return QpResult(self._x, SolveStatus.OK, int(self._counts[0]), float(self._cost[0]), int(self._counts[1]))


@njit(cache=True)
def _row_bounds(r: int, n: int, nu: int, bounds: Bounds) -> tuple[float, float]:
    """(lower, upper) of row r: a simple bound (r < n; merged with the identical first-stage cumulative row)
    or the cumulative row r − n."""
    lb_box, ub_box, lb_cum, ub_cum = bounds
    if r < n:
        if r < nu:
            return max(lb_box[r], lb_cum[r]), min(ub_box[r], ub_cum[r])
        return lb_box[r], ub_box[r]
    return lb_cum[r - n], ub_cum[r - n]


@njit(cache=True)
def _row_dot_J(r: int, n: int, nu: int, J: Array, d: Array, sign: float) -> None:
    """d = Jᵀ n_r with n_r = sign·a_r: a_r = e_r (simple bound) or Σ_{j ≤ c, j ≡ c mod nu} e_j (cumulative c)."""
    d[:] = 0.0
    if r < n:
        for k in range(n):
            d[k] = sign * J[r, k]
        return
    c = r - n
    for i in range(c % nu, c + 1, nu):
        for k in range(n):
            d[k] += J[i, k]
    for k in range(n):
        d[k] *= sign


@njit(cache=True)
def _row_value(r: int, n: int, nu: int, x: Array) -> float:
    """a_rᵀ x."""
    if r < n:
        return float(x[r])
    c = r - n
    s = 0.0
    for i in range(c % nu, c + 1, nu):
        s += x[i]
    return s


@njit(cache=True)
def _most_violated(x: Array, nu: int, bounds: Bounds, active: IntArray, q: int) -> tuple[int, int]:
    """(row, side) of the row most violated per unit ‖a_r‖, side +1 for its lower bound; (−1, 0) if none is
    violated by more than _GI_VIOLATION_TOL. Rows in the active set are skipped."""
    n = x.size
    best, row, side = -_GI_VIOLATION_TOL, -1, 0
    for r in range(2 * n):
        if n <= r < n + nu:
            continue  # merged into the simple bound r − n
        skip = False
        for j in range(q):
            if active[0, j] == r:
                skip = True
                break
        if skip:
            continue
        lo, hi = _row_bounds(r, n, nu, bounds)
        v = _row_value(r, n, nu, x)
        scale = 1.0 if r < n else 1.0 / math.sqrt((r - n) // nu + 1.0)
        if (v - lo) * scale < best:
            best, row, side = (v - lo) * scale, r, 1
        if (hi - v) * scale < best:
            best, row, side = (hi - v) * scale, r, -1
    return row, side


@njit(cache=True)
def _bounds_ok(n: int, nu: int, bounds: Bounds) -> bool:
    """Every row has lower <= upper and no NaN (±inf allowed: a missing bound)."""
    for r in range(2 * n):
        if n <= r < n + nu:
            continue  # merged into the simple bound r − n
        lo, hi = _row_bounds(r, n, nu, bounds)
        if not lo <= hi:
            return False
    return True


@njit(cache=True)
def _within_bounds(x: Array, nu: int, bounds: Bounds) -> bool:
    """Every row, active ones included, within _GI_FINAL_RTOL·(1 + |bound|) per unit ‖a‖ of its bounds."""
    n = x.size
    for r in range(2 * n):
        if n <= r < n + nu:
            continue
        lo, hi = _row_bounds(r, n, nu, bounds)
        v = _row_value(r, n, nu, x)
        norm = 1.0 if r < n else math.sqrt((r - n) // nu + 1.0)
        if v < lo - _GI_FINAL_RTOL * (1.0 + abs(lo)) * norm or v > hi + _GI_FINAL_RTOL * (1.0 + abs(hi)) * norm:
            return False
    return True


@njit(cache=True)
def _givens(a: float, b: float) -> tuple[float, float, float]:
    """(c, s, h) with [c s; −s c] [a; b] = [h; 0]."""
    h = math.hypot(a, b)
    if h == 0.0:
        return 1.0, 0.0, 0.0
    return a / h, b / h, h


@njit(cache=True)
def _rotate_columns(J: Array, k: int, c: float, s: float) -> None:
    """Columns k, k+1 of J ← (c J_k + s J_{k+1}, −s J_k + c J_{k+1})."""
    for i in range(J.shape[0]):
        a, b = J[i, k], J[i, k + 1]
        J[i, k] = c * a + s * b
        J[i, k + 1] = -s * a + c * b


@njit(cache=True)
def _drop(l: int, q: int, J: Array, R: Array, lam: Array, active: IntArray) -> None:
    """Remove active row l of q: delete column l of R, restore its triangle by Givens rotations (applied to J's
    columns too, keeping Jᵀ N = [R; 0] for the active normals N)."""
    for j in range(l, q - 1):
        for i in range(j + 2):
            R[i, j] = R[i, j + 1]
        lam[j] = lam[j + 1]
        active[0, j], active[1, j] = active[0, j + 1], active[1, j + 1]
    for k in range(l, q - 1):
        c, s, h = _givens(R[k, k], R[k + 1, k])
        R[k, k], R[k + 1, k] = h, 0.0
        for j in range(k + 1, q - 1):
            a, b = R[k, j], R[k + 1, j]
            R[k, j] = c * a + s * b
            R[k + 1, j] = -s * a + c * b
        _rotate_columns(J, k, c, s)
    for i in range(q):
        R[i, q - 1] = 0.0


@njit(cache=True)
def _shift_active_set(active: IntArray, q: int, n: int, nu: int) -> int:
    """Rewrite active[:, :q], the last solve's active rows, in place into a guess for the next tick's: every
    row one stage earlier (the first stage's rows leave; a cumulative row reaching the first stage becomes its
    merged simple bound), and the last stage's rows also kept where they are (the shifted plan holds its last
    stage too); duplicates dropped. Returns the guess's size (≤ n)."""
    if n == nu:  # one stage: it is also the last, nothing moves
        return q
    w = 0
    for j in range(q):
        r, side = active[0, j], active[1, j]
        if r < nu:
            continue  # the first stage's simple bound (merged with its cumulative row) leaves
        new = r - nu if r < n or r - n - nu >= nu else r - n - nu
        if not _in_set(active, w, new):
            active[0, w], active[1, w] = new, side
            w += 1
    shifted = w
    for j in range(shifted):  # the rows now on the next-to-last stage came from the last one: hold them too
        r = active[0, j]
        if (r if r < n else r - n) // nu != n // nu - 2:
            continue
        # A merged first-stage row (two stages) came from a simple bound or a cumulative row: take the latter.
        held = r + nu if r >= nu else n + r + nu
        if w < n and not _in_set(active, w, held):
            active[0, w], active[1, w] = held, active[1, j]
            w += 1
    return w


@njit(cache=True)
def _kkt_cost(f: Array, x: Array, lam: Array, active: IntArray, q: int, nu: int, bounds: Bounds) -> float:
    """½xᵀHx + fᵀx at a KKT point: Hx + f = Nλ and N_jᵀx = b_j on the active rows give ½(fᵀx + Σ λ_j b_j)."""
    n = f.size
    c = 0.0
    for i in range(n):
        c += f[i] * x[i]
    for j in range(q):
        lo, hi = _row_bounds(active[0, j], n, nu, bounds)
        c += lam[j] * (lo if active[1, j] > 0 else -hi)
    return 0.5 * c


@njit(cache=True)
def _in_set(active: IntArray, q: int, r: int) -> bool:
    """Row r among active[0, :q]."""
    for j in range(q):  # noqa: SIM110 - a plain loop compiles; any(generator) does not
        if active[0, j] == r:
            return True
    return False


@njit(cache=True)
def _solve_on_active_set(
    f: Array,
    bounds: Bounds,
    nu: int,
    L: Array,
    W: Array,
    S: Array,
    x0: Array,
    xw: Array,
    v: Array,
    lam: Array,
    active: IntArray,
    q: int,
) -> bool:
    """Try active[:, :q] as the optimal active set: the equality-constrained optimum on those rows,
    xw = x0 + H⁻¹Nλ with (NᵀH⁻¹N) λ = b − Nᵀx0 (x0 = −H⁻¹f, H = LLᵀ), accepted only if it is the QP's optimum:
    λ ≥ 0 and every row within its bounds (the KKT conditions of the strictly convex QP), and the rows
    independent. W (q rows of L⁻¹n_j), S (q×q) and v are scratch; lam[:q] holds λ on success."""
    n = f.size
    if q > n:
        return False
    for j in range(q):  # W_j = L⁻¹ n_j by forward substitution from n_j's first nonzero
        r, sign = active[0, j], float(active[1, j])
        w = W[j]
        w[:] = 0.0
        start = r if r < n else (r - n) % nu
        if r < n:
            w[r] = sign
        else:
            for i in range(start, r - n + 1, nu):
                w[i] = sign
        for i in range(start, n):
            t = w[i]
            for k in range(start, i):
                t -= L[i, k] * w[k]
            w[i] = t / L[i, i]
    for j in range(q):  # S = WWᵀ = NᵀH⁻¹N, Cholesky in place (lower), with GI's dependence test
        for k in range(j + 1):
            t = 0.0
            for i in range(n):
                t += W[j, i] * W[k, i]
            S[j, k] = t
        diag = S[j, j]
        for k in range(j):
            t = S[j, k]
            for i in range(k):
                t -= S[j, i] * S[k, i]
            S[j, k] = t / S[k, k]
        for k in range(j):
            diag -= S[j, k] * S[j, k]
        if not diag > _GI_DEPENDENT_RTOL * S[j, j] or not S[j, j] > 0.0:
            return False
        S[j, j] = math.sqrt(diag)
    for j in range(q):  # λ = S⁻¹ (b − Nᵀx0)
        lo, hi = _row_bounds(active[0, j], n, nu, bounds)
        sign = float(active[1, j])
        t = (lo if sign > 0 else -hi) - sign * _row_value(active[0, j], n, nu, x0)
        for k in range(j):
            t -= S[j, k] * lam[k]
        lam[j] = t / S[j, j]
    for j in range(q - 1, -1, -1):
        t = lam[j]
        for k in range(j + 1, q):
            t -= S[k, j] * lam[k]
        lam[j] = t / S[j, j]
        if not lam[j] >= 0.0:  # also NaN
            return False
    v[:] = 0.0  # xw = x0 + L⁻ᵀ (Wᵀλ)
    for j in range(q):
        for i in range(n):
            v[i] += W[j, i] * lam[j]
    for i in range(n - 1, -1, -1):
        v[i] /= L[i, i]
        vi = v[i]
        for k in range(i):
            v[k] -= L[i, k] * vi
    for i in range(n):
        xw[i] = x0[i] + v[i]
    p, _ = _most_violated(xw, nu, bounds, active, q)
    return p < 0 and _within_bounds(xw, nu, bounds)


@njit(cache=True)
def gi_solve(
    H: Array,
    f: Array,
    lb_box: Array,
    ub_box: Array,
    lb_cum: Array,
    ub_cum: Array,
    nu: int,
    iter_limit: int,
    L: Array,
    J: Array,
    R: Array,
    x: Array,
    work: Array,
    active: IntArray,
    counts: IntArray,
    cost: Array,
) -> int:
    """Solve the QP of this module into x; counts = (add/drop steps, active rows), cost[0] = ½xᵀHx + fᵀx.
    Returns a _GI_* flag (GI_INACCURATE: ended off its bounds; _GI_BAD_BOUNDS: a NaN or lower > upper).

    Invariants (Goldfarb-Idnani): J Jᵀ = H⁻¹ and Jᵀ N = [R; 0] for the q active normals N (columns n_r =
    side·a_r), the active rows hold with equality, their multipliers λ ≥ 0.
    """
    n = f.size
    bounds = (lb_box, ub_box, lb_cum, ub_cum)
    d, z, rv, lam = work[0], work[1], work[2], work[3]
    guess = _shift_active_set(active, counts[1], n, nu)  # the last solve's active set, one stage on
    counts[0] = counts[1] = 0
    if not _bounds_ok(n, nu, bounds):
        return _GI_BAD_BOUNDS
    # H = L Lᵀ (the dot products run along contiguous rows of L); a non-positive (or NaN) pivot means H is
    # not positive definite.
    for j in range(n):
        s = H[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return _GI_NOT_PD
        L[j, j] = math.sqrt(s)
        inv = 1.0 / L[j, j]
        for i in range(j + 1, n):
            t = H[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t * inv
    # x = −H⁻¹ f: L y = −f by rows, then Lᵀ x = y by columns of Lᵀ (rows of L) so both run contiguously.
    for i in range(n):
        t = -f[i]
        for k in range(i):
            t -= L[i, k] * x[k]
        x[i] = t / L[i, i]
    for i in range(n - 1, -1, -1):
        x[i] /= L[i, i]
        xi = x[i]
        for k in range(i):
            x[k] -= L[i, k] * xi
    if not np.isfinite(np.sum(x)):
        return _GI_NOT_PD
    scale = 0.0  # the largest finite bound
    for i in range(n):
        for v in (lb_box[i], ub_box[i], lb_cum[i], ub_cum[i]):
            if abs(v) > scale and abs(v) < math.inf:
                scale = abs(v)
    limit = _GI_MAX_RANGE * (1.0 + scale)
    for i in range(n):
        if abs(x[i]) > limit:
            return GI_INACCURATE
    # Warm start: the last tick's active set shifted often is this tick's (a limit held over the horizon);
    # verified by the KKT conditions, else the method starts from the unconstrained optimum as always.
    if guess > 0 and _solve_on_active_set(f, bounds, nu, L, J, R, x, z, d, lam, active, guess):
        x[:] = z
        counts[1] = guess
        cost[0] = _kkt_cost(f, x, lam, active, guess, nu, bounds)
        return _GI_OK
    q = 0
    have_J = False
    while True:
        p, side = _most_violated(x, nu, bounds, active, q)
        if p < 0:
            counts[1] = q
            if not _within_bounds(x, nu, bounds):
                return GI_INACCURATE
            cost[0] = _kkt_cost(f, x, lam, active, q, nu, bounds)
            return _GI_OK
        if not have_J:  # J = L⁻ᵀ, only once some row is violated
            J[:, :] = 0.0
            for col in range(n):  # row col of L⁻ᵀ = column col of L⁻¹: L w = e_col by forward substitution
                J[col, col] = 1.0 / L[col, col]
                for i in range(col + 1, n):
                    t = 0.0
                    for k in range(col, i):
                        t -= L[i, k] * J[col, k]
                    J[col, i] = t / L[i, i]
            have_J = True
        lo, hi = _row_bounds(p, n, nu, bounds)
        sign = float(side)
        b_p = lo if side > 0 else -hi  # the row as n_pᵀ x ≥ b_p
        lam_p = 0.0
        while True:
            counts[0] += 1
            if counts[0] > iter_limit:
                return _GI_ITER_LIMIT
            _row_dot_J(p, n, nu, J, d, sign)
            z[:] = 0.0
            for k in range(q, n):
                dk = d[k]
                for i in range(n):
                    z[i] += J[i, k] * dk
            for i in range(q - 1, -1, -1):  # r = R⁻¹ d[:q]
                t = d[i]
                for k in range(i + 1, q):
                    t -= R[i, k] * rv[k]
                rv[i] = t / R[i, i]
            t1, l = math.inf, -1  # partial step: the first multiplier to reach zero
            for j in range(q):
                if rv[j] > 0.0 and lam[j] / rv[j] < t1:
                    t1, l = lam[j] / rv[j], j
            zn = sign * _row_value(p, n, nu, z)
            dd = 0.0  # ‖Jᵀn‖² = nᵀH⁻¹n ≥ zᵀn: the scale for the dependence test
            for k in range(n):
                dd += d[k] * d[k]
            t2 = (b_p - sign * _row_value(p, n, nu, x)) / zn if zn > _GI_DEPENDENT_RTOL * dd else math.inf
            if t2 == math.inf and t1 == math.inf:
                return _GI_INFEASIBLE
            t = min(t1, t2)
            for j in range(q):
                lam[j] -= t * rv[j]
            lam_p += t
            if t2 < math.inf:
                for i in range(n):
                    x[i] += t * z[i]
            if t == t2:  # full step: p joins the active set
                for k in range(n - 1, q, -1):
                    c, s, h = _givens(d[k - 1], d[k])
                    d[k - 1], d[k] = h, 0.0
                    _rotate_columns(J, k - 1, c, s)
                for i in range(q + 1):
                    R[i, q] = d[i]
                lam[q] = lam_p
                active[0, q], active[1, q] = p, side
                q += 1
                break
            _drop(l, q, J, R, lam, active)  # partial step: row l leaves, then retry p
            q -= 1
