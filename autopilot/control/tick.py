"""One LPV-MPC tick: the buffers it works on, the steps both paths share, and the REMUS tick fused into one
compiled call.

``TickBuffers`` holds every array a tick reads or writes; ``prepare_tick`` (shift the last plan, the cumulative
bounds of eq. 32) and ``finish_tick`` (accept or fall back, apply the increment with clips, eq. 24) are the
steps that ``LpvMpc``'s generic path runs from Python around its schedule, condense and solve. With the GI
backend and the REMUS model, ``bind_compiled_tick`` binds ``compiled_tick``: the same kernels in the same order
(prepare, ``model.lpv.schedule_kernel``, ``condense_kernel``, ``gi.gi_solve``, finish) in one call, so the
results are the generic path's to the last bit (tests/test_qp.py). The model knows nothing of this: model/
imports nothing from control/.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from autopilot.control.condense import CondensedQp, condense_kernel
from autopilot.control.gi import gi_solve
from autopilot.model.lpv import RemusLpv, schedule_kernel

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

# numba's on-disk cache of compiled_tick keeps the kernels it was compiled with (schedule_kernel, gi_solve,
# condense_kernel, ...) and is invalidated only when this file changes: bump this after changing one of them in
# another file.
_KERNELS_REVISION = 7  # 2: gi_solve warm-starts; 3: condense_kernel in control/condense.py; 4: gi_solve in
# control/gi.py; 5: this tick moved here from model/lpv.py; 6: lpv's force terms from model/forces.py;
# 7: forces.hydro_coefficients; 8: gi's four bound vectors as one tuple
_KERNELS_SOURCES = "04ccdef7b2c85f24"  # the callee files' hash at the last bump (tests/test_numba_cache.py)

# A final clip that moves the command by more than this fraction of du_max counts as a constraint violation;
# smaller moves are within the QP solver's own tolerance.
CLIP_FRACTION = 1e-3


class TickBuffers:
    """Every array one LPV-MPC tick reads or writes, preallocated and grouped by shape so that the compiled tick
    (``bind_compiled_tick``) takes few arguments: a compiled call costs ~60 ns per array argument.
    The named attributes are views into the groups."""

    def __init__(self, horizon: int, nx: int, nu: int, qp: CondensedQp, nd: int = 0) -> None:
        N, m = horizon, horizon * nu
        self.qp = qp
        self.x_aug = np.zeros(nx + nu)  # x̃_k = [x_k; u_{k-1}] (eq. 22)
        self.r = np.zeros((N, qp.y_free.size // N))
        self.dist = np.zeros(nd)  # the disturbance d the model predicts with (given + observed bias)
        self.Ad = np.zeros((N, nx, nx))
        self.Bd = np.zeros((N, nx, nu))
        self.Ed = np.zeros((N, nx))
        self.plans = np.zeros((3, N, nu))
        self.plan, self.shifted, self.guess = self.plans  # ΔU held; the last one shifted (schedule, warm start,
        # fallback); the plan the model is scheduled along
        self.vec_nu = np.zeros((5, nu))
        self.u_min, self.u_max, self.du_max, self.u_out, self.du_out = self.vec_nu
        self.vec_m = np.zeros((9, m))
        self.lb_box, self.ub_box, self.lb_cum, self.ub_cum, self.x_qp = self.vec_m[:5]
        # vec_m rows 5..8: d, z, r, λ of the compiled QP (gi_solve's work)
        self.gi_mats = np.zeros((3, m, m))  # L, J, R of the compiled QP
        self.gi_active = np.zeros((2, m), dtype=np.int64)
        self.ints = np.zeros(6, dtype=np.int64)  # QP flag, iterations, active rows, solved, has_plan, clipped
        self.floats = np.zeros(2)  # c0, QP cost


# TickBuffers.ints / .floats fields
I_FLAG, I_ITERATIONS, I_ACTIVE, I_SOLVED, I_HAS_PLAN, I_CLIPPED = range(6)
F_C0, F_COST = range(2)


@njit(cache=True)
def prepare_tick(plans: Array, u_prev: Array, vec_nu: Array, lb_cum: Array, ub_cum: Array) -> None:
    """shifted = guess = the last plan one stage on (last stage Δu = 0); the cumulative bounds of eq. 32.
    plans = (plan, shifted, guess), vec_nu = (u_min, u_max, ...) (TickBuffers)."""
    plan, shifted, guess = plans[0], plans[1], plans[2]
    u_min, u_max = vec_nu[0], vec_nu[1]
    N, nu = plan.shape
    for i in range(N):
        for b in range(nu):
            v = plan[i + 1, b] if i + 1 < N else 0.0
            shifted[i, b] = v
            guess[i, b] = v
            lb_cum[i * nu + b] = u_min[b] - u_prev[b]
            ub_cum[i * nu + b] = u_max[b] - u_prev[b]


@njit(cache=True)
def finish_tick(fallback: bool, plans: Array, u_prev: Array, vec_nu: Array, ints: IntArray) -> None:
    """Accept the solved plan (guess) or fall back, then apply its first increment (eq. 24 with clips).

    Fallback: keep following the previous plan shifted if its next increment is admissible, else hold the
    last command (plan cleared). Writes u_out, du_out (vec_nu rows 3, 4), ints[I_HAS_PLAN], ints[I_CLIPPED].
    """
    plan, shifted, guess = plans[0], plans[1], plans[2]
    u_min, u_max, du_max, u, du = vec_nu[0], vec_nu[1], vec_nu[2], vec_nu[3], vec_nu[4]
    if not fallback:
        plan[:, :] = guess
        ints[I_HAS_PLAN] = 1
    elif ints[I_HAS_PLAN] and _admissible(shifted[0], u_prev, u_min, u_max, du_max):
        plan[:, :] = shifted
    else:
        plan[:, :] = 0.0
        ints[I_HAS_PLAN] = 0
    ints[I_CLIPPED] = _apply_increment(plan[0], u_prev, u_min, u_max, du_max, u, du)


@njit(cache=True)
def _admissible(du: Array, u_prev: Array, u_min: Array, u_max: Array, du_max: Array) -> bool:
    """Δu within the limits up to the clip tolerance (the final clip removes the rest)."""
    for b in range(du.size):
        tol = CLIP_FRACTION * du_max[b]
        u = u_prev[b] + du[b]
        if not (abs(du[b]) <= du_max[b] + tol and u_min[b] - tol <= u <= u_max[b] + tol):
            return False
    return True


@njit(cache=True)
def _apply_increment(
    du: Array, u_prev: Array, u_min: Array, u_max: Array, du_max: Array, u: Array, du_out: Array
) -> bool:
    """The last line of defence, eq. 24 with clips: u = clip(u_{k-1} + clip(Δu, ±Δu_max), u_min, u_max),
    du_out = u − u_{k-1}, then u_{k-1} ← u. True when a clip moved the command by more than
    CLIP_FRACTION·Δu_max (a constraint violation by the solution)."""
    violated = False
    for b in range(u.size):
        want = u_prev[b] + du[b]
        v = min(max(u_prev[b] + min(max(du[b], -du_max[b]), du_max[b]), u_min[b]), u_max[b])
        violated |= abs(v - want) > CLIP_FRACTION * du_max[b]
        u[b] = v
        du_out[b] = v - u_prev[b]
        u_prev[b] = v
    return violated


def bind_compiled_tick(model: object, b: TickBuffers) -> Callable[[float, int, int, bool], None] | None:
    """tick(dt, iterations, iter_limit, finish) on the buffers b for a REMUS model (None for any other model:
    its tick runs the generic path): prepare, schedule + condense + solve (``iterations`` passes) and, if
    ``finish``, accept the plan or fall back and apply the increment (finish_tick). The same arithmetic as
    LpvMpc's generic path with the GI backend; results in b.ints, b.floats, b.u_out, b.du_out. Bound once, so
    that a tick does not look up its ~30 arrays again."""
    if not isinstance(model, RemusLpv):
        return None
    tick: tuple[Any, ...] = (
        b.x_aug,
        b.r,
        b.dist,
        b.Ad,
        b.Bd,
        b.Ed,
        b.plans,
        b.vec_nu,
        b.vec_m,
        b.gi_mats,
        b.gi_active,
        b.ints,
        b.floats,
    )
    return functools.partial(compiled_tick, *model.schedule_kernel_args(), *tick, *b.qp.weights, *b.qp.buffers)


@njit(cache=True)
def compiled_tick(
    k: Array,
    Minv: Array,
    A1: Array,
    B1: Array,
    e1: Array,
    thrust_tau: float,
    x_aug: Array,
    r: Array,
    dist: Array,
    Ad: Array,
    Bd: Array,
    Ed: Array,
    plans: Array,
    vec_nu: Array,
    vec_m: Array,
    gi_mats: Array,
    gi_active: IntArray,
    ints: IntArray,
    floats: Array,
    tracked: IntArray,
    Q_stage: Array,
    Q_diag: bool,
    R: Array,
    Gamma: Array,
    H: Array,
    f: Array,
    y_free: Array,
    Z: Array,
    QG: Array,
    xf: Array,
    dt: float,
    iterations: int,
    iter_limit: int,
    finish: bool,
) -> None:  # pragma: no cover - compiled
    """LpvMpc's generic tick with the GI backend (prepare, schedule, condense, solve, finish), compiled as one
    function: the same kernels in the same order, so the results are the generic path's to the last bit."""
    nx, nu = Bd.shape[1], Bd.shape[2]
    u_prev = x_aug[nx:]
    lb_box, ub_box, lb_cum, ub_cum, x_qp = vec_m[0], vec_m[1], vec_m[2], vec_m[3], vec_m[4]
    guess = plans[2]
    prepare_tick(plans, u_prev, vec_nu, lb_cum, ub_cum)
    solved = False
    for _ in range(iterations):
        schedule_kernel(x_aug[:nx], u_prev, guess, dt, dist, k, Minv, A1, B1, e1, thrust_tau, Ad, Bd, Ed)
        floats[F_C0] = condense_kernel(
            Ad, Bd, Ed, tracked, Q_stage, Q_diag, R, x_aug, r, Gamma, H, f, y_free, Z, QG, xf
        )  # fmt: skip
        flag = gi_solve(
            H, f, lb_box, ub_box, lb_cum, ub_cum, nu, iter_limit, gi_mats[0], gi_mats[1], gi_mats[2], x_qp,
            vec_m[5:], gi_active, ints[I_FLAG + 1 : I_ACTIVE + 1], floats[F_COST : F_COST + 1],
        )  # fmt: skip
        ints[I_FLAG] = flag
        solved = flag == 0 and np.isfinite(np.sum(x_qp))
        if not solved:
            break
        for i in range(guess.shape[0]):
            for j in range(nu):
                guess[i, j] = x_qp[i * nu + j]
    ints[I_SOLVED] = solved
    if finish:
        finish_tick(not solved, plans, u_prev, vec_nu, ints)
