"""`autopilot bench --peers`: the paper scenario's QPs solved by the project's backends and by the QP solvers a
user would pick instead, in one process and one run, every solution checked against the project's.

The QPs come from replaying the two windows of `autopilot bench` (autopilot.replay: "free", "constrained")
through a GI controller at each horizon; each tick's problem is kept in both forms, condensed (H, f, the rows
of eq. 32, what every peer solves) and stage-wise (Ad_i, Bd_i, x̃_k, r: what the RICCATI backend solves).
Each solver then solves the same sequence in order, warm-started from the controller's shifted plan where its
API takes a primal guess (OSQP, QPALM) or hot-started by its own workspace (the project's DAQP
backend), and only the solver's calls are timed (updating its data and solving; forming the constant
constraint matrices is set-up). Peers need the optional extra `peers`; one not installed is left out.

TinyMPC (ADMM with a cached infinite-horizon Riccati gain) is not timed: its formulation fixes one (A, B, Q,
R) for the whole horizon and precomputes the gain, the cost-to-go and the ADMM matrices for them, so it cannot
express the LPV model's stage-varying Ad_i, Bd_i (re-caching per tick would be its set-up, not its solve),
and its reference tracking acts on states, not on the Δu-augmented outputs; see docs/performance.md.
"""

from __future__ import annotations

import gc
import importlib.util
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from autopilot.control.factory import lpv_model, mpc_settings
from autopilot.control.gi import GiSolver
from autopilot.control.mpc import Backend, LpvMpc, affine_response
from autopilot.control.qp import DaqpSolver, QpResult, QpSolver, SolveStatus, cumulative_matrix
from autopilot.control.riccati import RiccatiSolver
from autopilot.model.state import TRACKED
from autopilot.replay import Window, load_scenario, replay_windows

Array = np.ndarray[Any, np.dtype[np.float64]]

PEER_HORIZONS = (10, 30, 100)
AGREE_RTOL = 1e-5
"""A solution agrees when ‖x − x_ref‖∞ ≤ AGREE_RTOL·(1 + ‖x_ref‖∞) on every problem (x_ref: GI, exact on its
active set; the interior points and first-order peers are asked for 1e-7..1e-9)."""
PEERS = ("daqp", "osqp", "proxsuite", "piqp", "quadprog", "clarabel", "qpalm")


@dataclass(frozen=True)
class Problem:
    """One tick's QP in both forms (see the module docstring)."""

    H: Array
    f: Array
    bounds: tuple[Array, Array, Array, Array]
    """lb_box, ub_box, lb_cum, ub_cum (eq. 32)."""
    warm: Array | None
    """The controller's shifted plan (stacked), None on its first tick."""
    stages: tuple[Array, Array, Array, Array]
    """Ad (N,nx,nx), Bd (N,nx,nu), x̃_k, r (N,p)."""
    active: bool
    """GI's solution has an active row."""


class _Capture:
    """A QpSolver wrapper that keeps every problem the controller solves, with its stage data."""

    def __init__(self, inner: QpSolver, mpc: LpvMpc) -> None:
        self.inner, self.mpc, self.on = inner, mpc, False
        self.problems: list[Problem] = []

    def solve(
        self, H: Array, f: Array, lb_box: Array, ub_box: Array, lb_cum: Array, ub_cum: Array, warm: Array | None
    ) -> QpResult:
        result = self.inner.solve(H, f, lb_box, ub_box, lb_cum, ub_cum, warm)
        if self.on:
            b = self.mpc._b  # the tick's stage data, as the controller scheduled it (the bench's own view)
            r_eff = np.zeros_like(b.r)  # a stage-wise solver tracks r − y_E (the disturbance's affine terms)
            affine_response(b.Ad, b.Ed, np.array(TRACKED, dtype=np.int64), b.r, r_eff)
            self.problems.append(
                Problem(
                    H.copy(),
                    f.copy(),
                    (lb_box.copy(), ub_box.copy(), lb_cum.copy(), ub_cum.copy()),
                    None if warm is None else warm.copy(),
                    (b.Ad.copy(), b.Bd.copy(), b.x_aug.copy(), r_eff),
                    result.active_constraints > 0,
                )
            )
        return result


def capture(window: Window, settings: dict[str, Any], ticks: int | None) -> tuple[list[Problem], LpvMpc]:
    """The window's problems as a GI controller with ``settings`` meets them (lead ticks untimed)."""
    data_vehicle = load_scenario().vehicle
    s = mpc_settings(data_vehicle, settings)
    mpc = LpvMpc(lpv_model(data_vehicle, s), s, TRACKED)
    holder: list[_Capture] = []

    def wrap(inner: QpSolver) -> QpSolver:
        holder.append(_Capture(inner, mpc))
        return holder[0]

    mpc.wrap_solver(wrap)
    cap = holder[0]
    n = window.ticks if ticks is None else min(ticks, window.ticks)
    states = window.model_states(mpc.nx)
    mpc.reset(window.u_prev)
    for k in range(window.lead + n):
        cap.on = k >= window.lead
        mpc.step(states[k], window.refs[k])
    return cap.problems, mpc


# ----------------------------------------------------------------------------------------------------------
# Solvers: each is a factory (nu, N, mpc) -> solve(problem) -> x or None, whose calls are what is timed.

Solve = Callable[[Problem], Array | None]


def _project(backend: Backend) -> Callable[[int, int, LpvMpc], Solve]:
    def make(nu: int, N: int, mpc: LpvMpc) -> Solve:
        if backend is Backend.RICCATI:
            Q, S, R = mpc.settings.weights()
            ric = RiccatiSolver(mpc.nx, nu, N, TRACKED, Q, S, R)

            def solve_ric(p: Problem) -> Array | None:
                r = ric.solve(*p.stages, *p.bounds, p.warm)
                return r.x if r.status is SolveStatus.OK else None

            return solve_ric
        solver: QpSolver = GiSolver(nu, N) if backend is Backend.GI else DaqpSolver(nu, N)

        def solve(p: Problem) -> Array | None:
            r = solver.solve(p.H, p.f, *p.bounds, p.warm)
            return r.x if r.status is SolveStatus.OK else None

        return solve

    return make


def _rows(nu: int, N: int) -> tuple[Array, Array]:
    """(T, [I; T]): the cumulative rows of eq. 32 and all rows stacked."""
    T = cumulative_matrix(nu, N)
    return T, np.vstack([np.eye(nu * N), T])


def _daqp(nu: int, N: int, mpc: LpvMpc) -> Solve:
    import daqp

    T, _ = _rows(nu, N)
    sense = np.zeros(2 * nu * N, dtype=np.int32)

    def solve(p: Problem) -> Array | None:
        lb, ub, lc, uc = p.bounds
        x, _, flag, _ = daqp.solve(p.H, p.f, T, np.r_[ub, uc], np.r_[lb, lc], sense)
        return np.asarray(x) if flag == 1 else None

    return solve


def _upper_csc(n: int) -> tuple[Any, np.ndarray[Any, np.dtype[np.intp]]]:
    """A dense upper-triangular CSC pattern (values 1) and the flat indices of H giving its data in order: the
    sparse peers keep their symbolic factorisation only if the pattern never changes (no dropped zeros)."""
    import scipy.sparse as sp

    P = sp.triu(np.ones((n, n)), format="csc")
    rows, cols = np.triu_indices(n)
    order = np.lexsort((rows, cols))
    return P, (rows[order] * n + cols[order]).astype(np.intp)


def _osqp(nu: int, N: int, mpc: LpvMpc) -> Solve:
    import osqp
    import scipy.sparse as sp

    n = nu * N
    _, A = _rows(nu, N)
    P, idx = _upper_csc(n)
    solver = osqp.OSQP()
    solver.setup(
        P, np.zeros(n), sp.csc_matrix(A), -np.ones(2 * n), np.ones(2 * n),
        eps_abs=1e-8, eps_rel=1e-8, max_iter=20000, polishing=False, verbose=False, warm_starting=True,
    )  # fmt: skip

    def solve(p: Problem) -> Array | None:
        lb, ub, lc, uc = p.bounds
        solver.update(Px=np.take(p.H, idx), q=p.f, l=np.r_[lb, lc], u=np.r_[ub, uc])
        if p.warm is not None:
            solver.warm_start(x=p.warm)
        res = solver.solve(raise_error=False)
        return np.asarray(res.x) if res.info.status_val == osqp.SolverStatus.OSQP_SOLVED else None

    return solve


def _proxsuite(nu: int, N: int, mpc: LpvMpc) -> Solve:
    import proxsuite

    n = nu * N
    T, _ = _rows(nu, N)
    qp = proxsuite.proxqp.dense.QP(n, 0, n, True)
    qp.settings.eps_abs = 1e-9
    qp.settings.verbose = False
    first = [True]

    def solve(p: Problem) -> Array | None:
        lb, ub, lc, uc = p.bounds
        if first[0]:
            # Its default initial guess: WARM_START_WITH_PREVIOUS_RESULT segfaults in 0.8.0 (measured here).
            qp.init(p.H, p.f, np.zeros((0, n)), np.zeros(0), T, lc, uc, lb, ub)
            first[0] = False
        else:
            qp.update(p.H, p.f, None, None, None, lc, uc, lb, ub)
        qp.solve()
        ok = qp.results.info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
        return np.array(qp.results.x) if ok else None

    return solve


def _piqp(nu: int, N: int, mpc: LpvMpc) -> Solve:
    import piqp

    T, _ = _rows(nu, N)
    Tf = np.asfortranarray(T)
    solver = piqp.DenseSolver()
    solver.settings.eps_abs = solver.settings.eps_rel = 1e-9
    first = [True]

    def solve(p: Problem) -> Array | None:
        lb, ub, lc, uc = p.bounds
        H = np.asfortranarray(p.H)
        if first[0]:
            solver.setup(H, p.f, None, None, Tf, lc, uc, lb, ub)
            first[0] = False
        else:
            solver.update(P=H, c=p.f, h_l=lc, h_u=uc, x_l=lb, x_u=ub)
        status = solver.solve()
        return np.array(solver.result.x) if status == piqp.PIQP_SOLVED else None

    return solve


def _quadprog(nu: int, N: int, mpc: LpvMpc) -> Solve:
    import quadprog

    _, A = _rows(nu, N)
    C = np.ascontiguousarray(np.hstack([A.T, -A.T]))  # Cᵀx ≥ b: [I; T] x ≥ lower, −[I; T] x ≥ −upper

    def solve(p: Problem) -> Array | None:
        lb, ub, lc, uc = p.bounds
        try:
            x = quadprog.solve_qp(p.H, -p.f, C, np.r_[lb, lc, -ub, -uc], 0)[0]
        except ValueError:
            return None
        return np.asarray(x)

    return solve


def _clarabel(nu: int, N: int, mpc: LpvMpc) -> Solve:
    import clarabel
    import scipy.sparse as sp

    _, A = _rows(nu, N)
    Ac = sp.csc_matrix(np.vstack([A, -A]))  # A x + s = b, s ≥ 0
    cones = [clarabel.NonnegativeConeT(Ac.shape[0])]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-9

    def solve(p: Problem) -> Array | None:
        lb, ub, lc, uc = p.bounds
        P = sp.csc_matrix(np.triu(p.H))
        solver = clarabel.DefaultSolver(P, p.f, Ac, np.r_[ub, uc, -lb, -lc], cones, settings)
        sol = solver.solve()
        return np.array(sol.x) if str(sol.status) == "Solved" else None

    return solve


def _qpalm(nu: int, N: int, mpc: LpvMpc) -> Solve:
    import qpalm
    import scipy.sparse as sp

    n = nu * N
    _, A = _rows(nu, N)
    settings = qpalm.Settings()
    settings.eps_abs = settings.eps_rel = 1e-9
    settings.max_iter = 20000
    settings.verbose = 0
    data = qpalm.Data(n, 2 * n)
    A_csc = sp.csc_matrix(A)
    data.A = A_csc
    Q, idx = _upper_csc(n)
    state: dict[str, Any] = {}

    def solve(p: Problem) -> Array | None:
        lb, ub, lc, uc = p.bounds
        Q.data[:] = np.take(p.H, idx)
        if "solver" not in state:
            data.Q, data.q, data.bmin, data.bmax = Q, p.f, np.r_[lb, lc], np.r_[ub, uc]
            state["solver"] = qpalm.Solver(data, settings)
        else:
            s = state["solver"]
            s.update_Q_A(Q.data, A_csc.data)
            s.update_q(p.f)
            s.update_bounds(np.r_[lb, lc], np.r_[ub, uc])
        s = state["solver"]
        if p.warm is not None:
            s.warm_start(p.warm, None)
        s.solve()
        ok = s.info.status_val == 1  # QPALM_SOLVED
        return np.array(s.solution.x) if ok else None

    return solve


_PEER_FACTORIES: dict[str, Callable[[int, int, LpvMpc], Solve]] = {
    "daqp": _daqp,
    "osqp": _osqp,
    "proxsuite": _proxsuite,
    "piqp": _piqp,
    "quadprog": _quadprog,
    "clarabel": _clarabel,
    "qpalm": _qpalm,
}
_PROJECT = (Backend.GI, Backend.RICCATI, Backend.DAQP)


def available_peers() -> list[str]:
    """The peers whose package is installed (optional extra `peers`)."""
    return [name for name in PEERS if importlib.util.find_spec(name) is not None]


def time_solver(make: Solve, problems: Sequence[Problem], reference: Sequence[Array]) -> dict[str, Any]:
    """Solve every problem in order (collector off), timing each call; agreement against ``reference``."""
    times = np.zeros(len(problems))
    agree = True
    worst = 0.0
    gc_was = gc.isenabled()
    gc.disable()
    try:
        for k, p in enumerate(problems):
            t0 = time.perf_counter_ns()
            x = make(p)
            times[k] = (time.perf_counter_ns() - t0) / 1e3
            if x is None or not np.all(np.isfinite(x)):
                agree, worst = False, math.inf
                continue
            ref = reference[k]
            err = float(np.max(np.abs(x - ref)) / (1.0 + np.max(np.abs(ref))))
            worst = max(worst, err)
            agree &= err <= AGREE_RTOL
    finally:
        if gc_was:
            gc.enable()
    active = np.array([p.active for p in problems])
    return {
        "p50_us": float(np.percentile(times, 50)),
        "p99_us": float(np.percentile(times, 99)),
        "max_us": float(np.max(times)),
        "p50_active_us": float(np.percentile(times[active], 50)) if active.any() else None,
        "p99_active_us": float(np.percentile(times[active], 99)) if active.any() else None,
        "agree": bool(agree),
        "max_rel_error": worst,
    }


def bench_peers(
    horizons: Sequence[int] = PEER_HORIZONS, ticks: int | None = None, peers: Sequence[str] | None = None
) -> list[dict[str, Any]]:
    """One row per window × horizon × solver: {"solver", "N", "p50_us", "p99_us", "max_us", "agree",
    "project", "window", "active_fraction", ...}. ``ticks``: only the first so many ticks of each window."""
    data = load_scenario()
    names = available_peers() if peers is None else list(peers)
    rows: list[dict[str, Any]] = []
    for window in replay_windows(data):
        for N in horizons:
            settings = {**data.controller.get("mpc", {}), "backend": Backend.GI, "horizon": N}
            problems, mpc = capture(window, settings, ticks)
            nu = len(mpc.settings.u_min)
            gi = GiSolver(nu, N)
            reference = [gi.solve(p.H, p.f, *p.bounds, None).x.copy() for p in problems]
            makers: list[tuple[str, bool, Callable[[int, int, LpvMpc], Solve]]] = [
                (b.value, True, _project(b)) for b in _PROJECT
            ]
            makers += [(name, False, _PEER_FACTORIES[name]) for name in names]
            for name, project, factory in makers:
                solve = factory(nu, N, mpc)
                solve(problems[0])  # compile / set up outside the timing
                stats = time_solver(solve, problems, reference)
                rows.append(
                    {
                        "solver": name,
                        "N": N,
                        **stats,
                        "project": project,
                        "window": window.name,
                        "ticks": len(problems),
                        "active_fraction": float(np.mean([p.active for p in problems])),
                    }
                )
    return rows


def format_peers(rows: Sequence[dict[str, Any]]) -> str:
    """The rows as a table per window and horizon, fastest first; * marks the project's backends."""
    lines = ["QP solve (µs, solver calls only) on the paper scenario's replayed QPs; * = project backend"]
    for w in dict.fromkeys(r["window"] for r in rows):
        for N in dict.fromkeys(r["N"] for r in rows if r["window"] == w):
            sel = sorted((r for r in rows if r["window"] == w and r["N"] == N), key=lambda r: r["p50_us"])
            lines.append(f"window {w}, N = {N}, {sel[0]['ticks']} QPs, active fraction {sel[0]['active_fraction']:.2f}")
            lines.append(f"  {'solver':<11} {'p50':>9} {'p99':>9} {'max':>9} {'p50 act':>9} {'p99 act':>9}  agree")
            for r in sel:
                act50 = "–" if r["p50_active_us"] is None else f"{r['p50_active_us']:.1f}"
                act99 = "–" if r["p99_active_us"] is None else f"{r['p99_active_us']:.1f}"
                label = ("*" if r["project"] else " ") + r["solver"]
                lines.append(
                    f"  {label:<11} {r['p50_us']:>9.1f} {r['p99_us']:>9.1f} {r['max_us']:>9.1f} {act50:>9} "
                    f"{act99:>9}  {'yes' if r['agree'] else 'NO (' + format(r['max_rel_error'], '.1e') + ')'}"
                )
    return "\n".join(lines)
