"""The fused LPV-MPC tick of the REMUS 100 model: prepare, schedule, condense, the compiled Goldfarb-Idnani QP
and finish in one numba call (LpvMpc's generic tick with the GI backend, the same kernels in the same order).
The controller's code over the model's kernels: control depends on the model, never the other way."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from autopilot.control.mpc import (
    F_C0,
    F_COST,
    I_ACTIVE,
    I_FLAG,
    I_SOLVED,
    TickBuffers,
    condense_kernel,
    finish_tick,
    prepare_tick,
)
from autopilot.control.qp import gi_solve
from autopilot.model.lpv import RemusLpv, schedule_kernel

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

# numba's on-disk cache of _compiled_tick keeps the kernels it was compiled with (gi_solve, condense_kernel, ...)
# and is invalidated only when this file changes: bump this after changing one of them in another file.
_KERNELS_REVISION = 2  # 2: gi_solve warm-starts from the last active set


def bind_remus_tick(model: RemusLpv, b: TickBuffers) -> Callable[[float, int, int, bool], None]:
    """tick(dt, iterations, iter_limit, finish) on the buffers b for `model` (CompiledLpvModel's contract)."""
    params: tuple[Any, ...] = model.kernel_params()
    tick: tuple[Any, ...] = (
        b.x_aug,
        b.r,
        b.Ad,
        b.Bd,
        b.plans,
        b.vec_nu,
        b.vec_m,
        b.gi_mats,
        b.gi_active,
        b.ints,
        b.floats,
    )
    return functools.partial(_compiled_tick, *params, *tick, *b.qp.weights, *b.qp.buffers)


@njit(cache=True)
def _compiled_tick(
    k: Array,
    Minv: Array,
    A1: Array,
    B1: Array,
    x_aug: Array,
    r: Array,
    Ad: Array,
    Bd: Array,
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
        schedule_kernel(x_aug[:nx], u_prev, guess, dt, k, Minv, A1, B1, Ad, Bd)
        floats[F_C0] = condense_kernel(Ad, Bd, tracked, Q_stage, Q_diag, R, x_aug, r, Gamma, H, f, y_free, Z, QG, xf)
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
