"""How the active-set method of autopilot.control.riccati changes its set between two factorisations: the last
solve's set shifted one stage, the violated bounds that join, the wrongly signed that leave (doubling blocks
along an arc), and the recursion step each change reaches (factorise's top). Split from riccati.py (no product
file over 600 lines); its kernels compile these in, so a change here must bump riccati.py's
``_RECURSION_REVISION``.

Bounded variables v: Δu stacked (v < m = N·nu, box bounds), then the u part of x̃_1..x̃_N (absolute bounds); a
chain is one input's variables of one group over the stages (index g·nu + c). act[v]: −1 free, 0 on its lower
bound, 1 on its upper one; mult[v] its multiplier (the gradient's term). Bounds flat in four groups of m (box
lower, box upper, absolute lower, absolute upper).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

NO_GALLOP = -1000  # a chain's streak once a bound of it joined again after a drop
NO_DROP = -2  # a chain's last drop stage before its first drop
PRIMAL_RTOL = 1e-10  # an inactive bound counts as violated beyond this times (1 + |bound|)


@njit(cache=True)
def shift_stages(act: IntArray, mult: Array, N: int, nu: int) -> None:
    """The last solve's active set and multipliers one stage on (a receding horizon): stage i takes stage i + 1's,
    the last stage keeps its own."""
    m = N * nu
    for g in range(2):
        for q in range(m - nu):
            act[g * m + q] = act[g * m + q + nu]
            mult[g * m + q] = mult[g * m + q + nu]


@njit(cache=True)
def violation(z: Array, bound: Array, j: int, side: int) -> float:
    """How far z[j] is beyond bound j (side 0: a lower bound, 1: an upper one), relative to 1 + |bound|; ≤ 0
    when it holds (or the bound is missing)."""
    if not math.isfinite(bound[j]):
        return 0.0
    sign = 1.0 if side == 0 else -1.0
    excess: float = -sign * (z[j] - bound[j]) / (1.0 + abs(bound[j]))
    return excess


@njit(cache=True)
def join_violated(act: IntArray, mult: Array, z: Array, bound: Array, m: int, nu: int, gallop: IntArray) -> int:
    """The violated bounds of the free variables join the active set; return the highest _changed_stage of
    those (−1: none). Per chain, a run of consecutive stages violating one side that continues an arc already
    active on that side (the arc was guessed short) joins by its half next to the arc (whole if it fills a gap
    between two arcs); a run on its own joins by its most violated stage. The optimum's arc is often much
    shorter than the run the less constrained plan violates (measured on the N = 100 replay: a thrust arc at
    the horizon's end violated on 15 stages, active on 4; an arc guessed 7 stages short whose next 11 stages
    are violated), and an arc that grows too little grows again on the next set, while one that grew too much
    shrinks by one stage (or a doubling block) per set. Only the time depends on this: the KKT test decides."""
    N = m // nu
    top = -1
    for g in range(2):  # Δu (box bounds), then the u part of x̃ (absolute bounds)
        for c in range(nu):
            for side in range(2):
                i = 0
                while i < N:
                    start, worst, most = i, -1, PRIMAL_RTOL
                    while i < N and act[g * m + i * nu + c] < 0:
                        e = violation(z, bound, (2 * g + side) * m + i * nu + c, side)
                        if e <= PRIMAL_RTOL:
                            break
                        if e > most:
                            worst, most = i, e
                        i += 1
                    if worst < 0:
                        i += 1
                        continue
                    end = i - 1
                    before = start > 0 and act[g * m + (start - 1) * nu + c] == side
                    after = end < N - 1 and act[g * m + (end + 1) * nu + c] == side
                    half = (end - start + 2) // 2
                    if before and after:  # a gap between two arcs
                        first, last = start, end
                    elif before:
                        first, last = start, start + half - 1
                    elif after:
                        first, last = end - half + 1, end
                    else:
                        first, last = worst, worst
                    for k in range(first, last + 1):
                        v = g * m + k * nu + c
                        act[v], mult[v] = side, 0.0
                        top = max(top, changed_stage(v, m, nu))
                    overshoot(gallop, g * nu + c)
    return top


@njit(cache=True)
def changed_stage(v: int, m: int, nu: int) -> int:
    """The recursion step a change of bounded variable v's active bound reaches first (factorise's top): a box
    bound on Δu_i changes D_u[i] (step i), an absolute one on x̃_{i+1} changes D_x[i] (step i + 1)."""
    i = (v % m) // nu
    return i if v < m else i + 1


@njit(cache=True)
def drop_galloping(act: IntArray, mult: Array, drop: NDArray[np.bool_], m: int, nu: int, gallop: IntArray) -> int:
    """Take the bounds marked in drop out of the active set; return the highest _changed_stage of those taken
    (−1: none). An arc of active bounds (one variable's bounds on consecutive stages) that was guessed too long
    loses one stage per set, each time at the end where the multiplier turned negative: a drop where the last
    one on the same chain ended, in the same direction, doubles the block dropped (1, 2, 4, ... stages), so an
    arc shrinks to its length in O(log L) sets; a block that overshoots has its violated bounds join again on
    the next set."""
    top = -1
    for v in range(2 * m):
        if not drop[v] or act[v] < 0:
            continue
        base, q = (0 if v < m else m), v % m
        i, c = q // nu, q % nu
        chain = (0 if v < m else nu) + c
        side = act[v]
        N = m // nu
        step = 0
        for d in (1, -1):
            k = i + d
            if 0 <= k < N and act[base + k * nu + c] == side and not drop[base + k * nu + c]:
                step = d
                break
        if gallop[2, chain] == NO_GALLOP:
            streak, block = NO_GALLOP, 1
        else:
            streak = gallop[2, chain] + 1 if step != 0 and gallop[0, chain] == i and gallop[1, chain] == step else 0
            block = 1 << min(streak, 20)
        k, count = i, 0
        while 0 <= k < N and count < block and act[base + k * nu + c] == side:
            act[base + k * nu + c] = -1
            mult[base + k * nu + c] = 0.0
            top = max(top, changed_stage(base + k * nu + c, m, nu))
            k += step if step != 0 else N
            count += 1
        gallop[0, chain], gallop[1, chain], gallop[2, chain] = k, step, streak
    return top


@njit(cache=True)
def overshoot(gallop: IntArray, chain: int) -> None:
    """A bound of the chain joins again after a drop: a doubled block may have gone too far, and doubling again
    can cycle (measured), so the chain drops one stage per set from now on. A join before any drop (the first
    sets) leaves the chain free to gallop."""
    if gallop[0, chain] != NO_DROP:
        gallop[2, chain] = NO_GALLOP


@njit(cache=True)
def single_arc(act: IntArray, m: int, nu: int, chain: int) -> tuple[int, int, int]:
    """(start, end, side) of the chain's one arc of active bounds, (−1, −1, −1) if it has none or several."""
    N = m // nu
    g, c = chain // nu, chain % nu
    start, end, side = -1, -1, -1
    for i in range(N):
        a = act[g * m + i * nu + c]
        if a < 0:
            continue
        if start < 0:
            start, end, side = i, i, a
        elif end == i - 1 and a == side:
            end = i
        else:
            return -1, -1, -1
    return start, end, side


@njit(cache=True)
def track_arcs(act: IntArray, m: int, nu: int, arcs: IntArray) -> None:
    """After a solve: each chain's single arc (rows 0, 1) and how far its ends moved beyond the one-stage shift
    of the last solve's (rows 2, 3; 0 when either has no single arc)."""
    N = m // nu
    for chain in range(2 * nu):
        s, e, _ = single_arc(act, m, nu, chain)
        ps, pe = arcs[0, chain], arcs[1, chain]
        if s >= 0 and ps >= 0:
            arcs[2, chain] = s - max(ps - 1, 0)
            arcs[3, chain] = e - (pe - 1 if pe < N - 1 else N - 1)
        else:
            arcs[2, chain] = arcs[3, chain] = 0
        arcs[0, chain], arcs[1, chain] = s, e


@njit(cache=True)
def apply_drift(act: IntArray, mult: Array, m: int, nu: int, arcs: IntArray) -> None:
    """Move each chain's shifted single arc by its ends' last motion (track_arcs)."""
    N = m // nu
    for chain in range(2 * nu):
        ds, de = arcs[2, chain], arcs[3, chain]
        if ds == 0 and de == 0:
            continue
        s, e, side = single_arc(act, m, nu, chain)
        if s < 0:
            continue
        ns_ = min(max(s + ds, 0), N - 1)
        ne = min(max(e + de, ns_), N - 1)
        g, c = chain // nu, chain % nu
        for i in range(N):
            v = g * m + i * nu + c
            inside = ns_ <= i <= ne
            if inside and act[v] < 0:
                act[v], mult[v] = side, 0.0
            elif not inside and act[v] >= 0:
                act[v], mult[v] = -1, 0.0
