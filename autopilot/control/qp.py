"""Quadratic-programme backends for the condensed LPV-MPC problem (paper eqs. 30-32).

Every backend solves the same dense, strictly convex QP in the stacked input increments ΔU (Nm,):

    minimise   ½ ΔUᵀ H ΔU + fᵀ ΔU
    subject to lb_box ≤ ΔU ≤ ub_box          (|Δu_{k+i}| ≤ Δu_max)
               lb_cum ≤ T ΔU ≤ ub_cum         (u_min ≤ u_{k-1} + Σ_{j≤i} Δu_{k+j} ≤ u_max)

with the constant block lower-triangular summation matrix T = tril(1_N) ⊗ I_m. Backends keep their own
preallocated workspaces; H, f and the bounds are read, never modified. This module holds the interface and the
library backends (OSQP, DAQP, the analytic optimum); the compiled Goldfarb-Idnani solver is autopilot.control.gi
and the stage-wise Riccati solver autopilot.control.riccati.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numba import njit
from numpy.typing import NDArray
from scipy.linalg.lapack import dposv

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

# A row counts as active when its constraint value lies within this distance of a bound (or beyond it).
_ACTIVE_TOL = 1e-6


class SolveStatus(enum.Enum):
    """Outcome of one QP solve, as far as the controller cares."""

    OK = "ok"
    INACCURATE = "inaccurate"
    FAILED = "failed"


@dataclass(slots=True)
class QpResult:
    """One QP solution.

    ``x`` may be the solver's own array, valid until its next solve (copy it to keep it); ``cost`` is ½ xᵀHx + fᵀx,
    the QP objective without the constant term; ``active_constraints`` counts the rows at a bound (GI: its final
    active set; DAQP: nonzero multipliers; the others: rows within 1e-6 of a bound or beyond).
    """

    x: Array
    status: SolveStatus
    iterations: int
    cost: float
    active_constraints: int


class QpSolver(Protocol):
    """A QP backend. ``warm`` is a primal guess (e.g. the previous plan shifted by one stage) or None."""

    def solve(
        self, H: Array, f: Array, lb_box: Array, ub_box: Array, lb_cum: Array, ub_cum: Array, warm: Array | None
    ) -> QpResult: ...


def cumulative_matrix(nu: int, horizon: int) -> Array:
    """T = tril(1_N) ⊗ I_m, so that (T ΔU)_i = Σ_{j≤i} Δu_{k+j} (the absolute-limit rows of eq. 32)."""
    return np.kron(np.tril(np.ones((horizon, horizon))), np.eye(nu)).astype(np.float64)


def stack_rows(lo: Array, hi: Array, lb_box: Array, ub_box: Array, lb_cum: Array, ub_cum: Array) -> None:
    """Fill lo, hi (2n,) with the bounds of the rows [I; T] ΔU in that order, for solvers that take one row
    matrix: the simple bounds first, then the cumulative sums."""
    n = lb_box.size
    lo[:n], lo[n:] = lb_box, lb_cum
    hi[:n], hi[n:] = ub_box, ub_cum


@njit(cache=True)
def count_active(x: Array, nu: int, lb_box: Array, ub_box: Array, lb_cum: Array, ub_cum: Array) -> int:
    """Number of box and cumulative rows of eq. 32 within _ACTIVE_TOL of a bound, or violated (nu inputs)."""
    active = 0
    for b in range(nu):
        cum = 0.0
        for q in range(b, x.size, nu):
            cum += x[q]  # (T x)_q
            active += (x[q] <= lb_box[q] + _ACTIVE_TOL) or (x[q] >= ub_box[q] - _ACTIVE_TOL)
            active += (cum <= lb_cum[q] + _ACTIVE_TOL) or (cum >= ub_cum[q] - _ACTIVE_TOL)
    return active


class OsqpSolver:
    """OSQP 1.x with A = [I; T] and a dense upper-triangular P whose sparsity never changes.

    Set up once; each solve only pushes the new P values (upper triangle of H, CSC order), q and the bounds,
    and warm-starts from the caller's guess. ADMM is slow on heavily saturated problems (hundreds of iterations
    with 20 of 40 rows active); max_iter bounds that and the controller then falls back.
    """

    def __init__(
        self,
        nu: int,
        horizon: int,
        *,
        eps_abs: float = 1e-5,
        eps_rel: float = 1e-5,
        max_iter: int = 200,
        check_termination: int = 5,
    ) -> None:
        import osqp  # the peer backends load only when chosen: osqp and scipy.sparse cost the process ~25 MB
        import scipy.sparse as sp

        n = nu * horizon
        self._nu = nu
        self._status = {
            osqp.SolverStatus.OSQP_SOLVED: SolveStatus.OK,
            osqp.SolverStatus.OSQP_SOLVED_INACCURATE: SolveStatus.INACCURATE,
        }
        P = sp.triu(np.ones((n, n)), format="csc")
        # Flat row-major indices of H that produce P's data array in CSC (column-major, upper) order.
        rows, cols = np.triu_indices(n)
        order = np.lexsort((rows, cols))
        self._P_idx = (rows[order] * n + cols[order]).astype(np.intp)
        self._Px = np.zeros(self._P_idx.size)
        self._l = np.zeros(2 * n)
        self._u = np.zeros(2 * n)
        self._solver = osqp.OSQP()
        self._solver.setup(
            P,
            np.zeros(n),
            sp.csc_matrix(np.vstack([np.eye(n), cumulative_matrix(nu, horizon)])),
            -np.ones(2 * n),
            np.ones(2 * n),
            eps_abs=eps_abs,
            eps_rel=eps_rel,
            max_iter=max_iter,
            check_termination=check_termination,
            polishing=False,
            verbose=False,
            warm_starting=True,
        )

    def solve(
        self, H: Array, f: Array, lb_box: Array, ub_box: Array, lb_cum: Array, ub_cum: Array, warm: Array | None
    ) -> QpResult:
        np.take(H, self._P_idx, out=self._Px)
        stack_rows(self._l, self._u, lb_box, ub_box, lb_cum, ub_cum)
        self._solver.update(Px=self._Px, q=f, l=self._l, u=self._u)
        if warm is not None:
            # Primal only: the duals kept from the last solve warm-start better than shifted ones (measured).
            self._solver.warm_start(x=warm)
        res = self._solver.solve(raise_error=False)
        status = self._status.get(res.info.status_val, SolveStatus.FAILED)
        x = res.x
        active = count_active(x, self._nu, lb_box, ub_box, lb_cum, ub_cum)
        return QpResult(x, status, int(res.info.iter), float(res.info.obj_val), active)


class DaqpSolver:
    """DAQP (dense dual active-set): simple bounds on ΔU plus the rows T ΔU, one ``daqp.solve`` call per solve,
    hot-started from the previous solve's multipliers (``dual_start``: DAQP's initial active set is the rows
    with nonzero λ), so ``warm`` is not used. After a failure the next solve starts cold.

    Not a persistent ``daqp.Model`` refreshed with ``update(H=…)``: measured side by side on the bench's
    replayed QPs (scripts/daqp_calls.py), the update re-derives the problem at a cost of ~300 µs at N = 30
    whatever the active set, against ~90 µs for a whole cold solve of an unconstrained tick, while the
    multipliers hot-start the constrained ticks as well as the persistent model did.
    """

    def __init__(self, nu: int, horizon: int, *, primal_tol: float = 1e-6, iter_limit: int = 1000) -> None:
        import daqp  # loaded only when this backend is chosen

        self._solve = daqp.solve
        n = nu * horizon
        self._T = cumulative_matrix(nu, horizon)
        self._bu = np.zeros(2 * n)  # DAQP convention: the first n entries are simple bounds on x
        self._bl = np.zeros(2 * n)
        self._sense = np.zeros(2 * n, dtype=np.int32)
        self._primal_tol, self._iter_limit = primal_tol, iter_limit
        self._lam: Array | None = None

    def solve(
        self, H: Array, f: Array, lb_box: Array, ub_box: Array, lb_cum: Array, ub_cum: Array, warm: Array | None
    ) -> QpResult:
        n = f.size
        stack_rows(self._bl, self._bu, lb_box, ub_box, lb_cum, ub_cum)
        self._sense[:] = 0
        x, fval, exitflag, info = self._solve(
            H, f, self._T, self._bu, self._bl, self._sense,
            primal_tol=self._primal_tol, iter_limit=self._iter_limit, dual_start=self._lam,
        )  # fmt: skip
        # exitflag 1: optimal; 2: optimal with soft constraints relaxed (none are soft here); < 0: failure.
        status = SolveStatus.OK if exitflag == 1 else SolveStatus.INACCURATE if exitflag == 2 else SolveStatus.FAILED
        if status is not SolveStatus.OK:
            self._lam = None
            return QpResult(np.full(n, np.nan), status, int(info["iterations"]), math.nan, 0)
        lam = np.array(info["lam"], dtype=np.float64)
        active = int(np.count_nonzero(lam))
        self._lam = lam if active else None  # an all-zero dual_start costs ~5 µs at N = 10 and starts nothing
        return QpResult(np.asarray(x, dtype=np.float64), status, int(info["iterations"]), float(fval), active)


class AnalyticSolver:
    """The unconstrained optimum ΔU = −H⁻¹ f (paper eq. 31) by Cholesky (LAPACK dposv); bounds ignored here.

    ``active_constraints`` counts the rows the unconstrained optimum reaches or violates, i.e. the ones the
    controller's final clip will enforce.
    """

    def __init__(self, nu: int, horizon: int) -> None:
        self._nu = nu

    def solve(
        self, H: Array, f: Array, lb_box: Array, ub_box: Array, lb_cum: Array, ub_cum: Array, warm: Array | None
    ) -> QpResult:
        _, x, info = dposv(H, f)
        if info != 0:  # H not positive definite (or not finite)
            return QpResult(np.full(f.size, np.nan), SolveStatus.FAILED, 0, math.nan, 0)
        x = -x
        cost = 0.5 * float(f @ x)  # at the optimum ½xᵀHx = −½fᵀx
        active = count_active(x, self._nu, lb_box, ub_box, lb_cum, ub_cum)
        return QpResult(x, SolveStatus.OK, 1, cost, active)
