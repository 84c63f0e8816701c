"""The stage-wise Riccati interior point (autopilot.control.riccati.RiccatiSolver) against the condensed GI and
DAQP solvers on random and replayed problems, and its place in the controller (Backend.RICCATI, Backend.AUTO)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from autopilot.control.condense import condense_reference
from autopilot.control.factory import mpc_settings
from autopilot.control.gi import GiSolver
from autopilot.control.mpc import RICCATI_MIN_HORIZON, Backend, LpvMpc, resolve_backend
from autopilot.control.qp import DaqpSolver, QpResult, SolveStatus, cumulative_matrix
from autopilot.control.riccati import RiccatiSolver
from autopilot.control.riccati_recursion import factorise
from autopilot.model.lpv import RemusLpv
from autopilot.model.state import TRACKED
from autopilot.model.vehicle import load_vehicle

Array = np.ndarray[Any, np.dtype[np.float64]]


def _pd(rng: np.random.Generator, n: int, diagonal: bool) -> Array:
    if diagonal:
        return np.diag(rng.uniform(0.05, 5.0, n))
    M = rng.normal(size=(n, n))
    return M @ M.T / n + rng.uniform(0.05, 1.0) * np.eye(n)


def random_stage_problem(seed: int, nx: int, nu: int, horizon: int) -> dict[str, Any]:
    """A time-varying LTI problem of the controller's form: stable-ish Ad_i near I (some columns zero, so that
    states drop out), tracked outputs, weights, bounds around a feasible u_{k-1} (possibly on a limit) and a
    reference far enough to push many rows active."""
    rng = np.random.default_rng(seed)
    N = horizon
    Ad = np.eye(nx) + 0.1 * rng.normal(size=(N, nx, nx))
    dead = rng.random(nx) < 0.3  # states no other state reads: dropped from the recursion
    for j in np.flatnonzero(dead):
        Ad[:, :, j] = 0.0
        Ad[:, j, j] = 1.0
    Bd = 0.2 * rng.normal(size=(N, nx, nu))
    p = int(rng.integers(1, nx + 1))
    tracked = tuple(int(t) for t in rng.choice(nx, size=p, replace=False))
    diagonal = bool(rng.random() < 0.5)
    Q, S, R = _pd(rng, p, diagonal), _pd(rng, p, diagonal), _pd(rng, nu, diagonal)
    du = rng.uniform(0.05, 1.0, nu)
    lo, hi = -rng.uniform(0.0, 2.0, nu), rng.uniform(0.0, 2.0, nu)
    u_prev = rng.normal(size=nu)
    x_aug = np.r_[rng.normal(size=nx), u_prev]
    r = rng.normal(size=(N, p)) * 10.0 ** rng.uniform(-1, 1.5)
    return {
        "Ad": Ad,
        "Bd": Bd,
        "tracked": tracked,
        "weights": (Q, S, R),
        "x_aug": x_aug,
        "r": r,
        "bounds": (-np.tile(du, N), np.tile(du, N), np.tile(lo, N), np.tile(hi, N)),
    }


def solve_both(pb: dict[str, Any]) -> tuple[QpResult, QpResult, QpResult, float]:
    """(riccati, gi, daqp, c0) on the problem: stage-wise, and condensed by the plain-numpy reference."""
    Ad, Bd = pb["Ad"], pb["Bd"]
    N, nx, nu = Bd.shape
    Q, S, R = pb["weights"]
    c = condense_reference(Ad, Bd, pb["tracked"], Q, S, R, pb["x_aug"], pb["r"])
    ric = RiccatiSolver(nx, nu, N, pb["tracked"], Q, S, R).solve(Ad, Bd, pb["x_aug"], pb["r"], *pb["bounds"], None)
    gi = GiSolver(nu, N).solve(c.H, c.f, *pb["bounds"], None)
    daqp = DaqpSolver(nu, N).solve(c.H, c.f, *pb["bounds"], None)
    return ric, gi, daqp, c.c0


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), nx=st.integers(1, 6), nu=st.integers(1, 3), horizon=st.integers(1, 15))
def test_riccati_equals_gi_and_daqp_feasible_cost_is_j(seed: int, nx: int, nu: int, horizon: int) -> None:
    pb = random_stage_problem(seed, nx, nu, horizon)
    ric, gi, daqp, c0 = solve_both(pb)
    assert ric.status is SolveStatus.OK and gi.status is SolveStatus.OK and daqp.status is SolveStatus.OK
    x = ric.x
    lb_box, ub_box, lb_cum, ub_cum = pb["bounds"]
    T = cumulative_matrix(nu, horizon)
    assert np.all(x >= lb_box - 1e-9) and np.all(x <= ub_box + 1e-9)
    assert np.all(T @ x >= lb_cum - 1e-9) and np.all(T @ x <= ub_cum + 1e-9)
    # The unique optimum of a strictly convex QP: the interior point reaches it to its tolerance.
    scale = 1.0 + np.max(np.abs(gi.x))
    np.testing.assert_allclose(x, gi.x, atol=1e-6 * scale)
    np.testing.assert_allclose(x, daqp.x, atol=2e-6 * scale)
    # Its cost is J (eq. 21) with the constant term; the condensed solvers leave c0 out.
    assert ric.cost == pytest.approx(gi.cost + c0, rel=1e-7, abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    nx=st.integers(1, 6),
    nu=st.integers(1, 3),
    horizon=st.integers(1, 15),
    change=st.sampled_from([0.0, 1e-3, 0.1, 1.0]),
)
@example(seed=195, nx=4, nu=1, horizon=13, change=0.0)  # a degenerate problem the interior point stalled on
def test_a_solve_after_earlier_solves_equals_a_fresh_one(
    seed: int, nx: int, nu: int, horizon: int, change: float
) -> None:
    """The active set the solver guesses from its last solve (shifted one stage) changes the time, not the
    optimum: the next tick's problem (the reference one stage on, the model and state moved by ``change``)
    gives the same solution after the earlier solve as from a fresh solver, and the same as GI's."""
    pb = random_stage_problem(seed, nx, nu, horizon)
    rng = np.random.default_rng(seed + 1)
    Q, S, R = pb["weights"]
    nxt = dict(pb)
    nxt["r"] = np.vstack([pb["r"][1:], pb["r"][-1:]]) + change * rng.normal(size=pb["r"].shape)
    nxt["Ad"] = pb["Ad"] + 0.05 * change * rng.normal(size=pb["Ad"].shape) * (pb["Ad"] != 0.0)
    nxt["x_aug"] = pb["x_aug"] + change * rng.normal(size=pb["x_aug"].shape)
    used = RiccatiSolver(nx, nu, horizon, pb["tracked"], Q, S, R)
    used.solve(pb["Ad"], pb["Bd"], pb["x_aug"], pb["r"], *pb["bounds"], None)
    again = used.solve(nxt["Ad"], nxt["Bd"], nxt["x_aug"], nxt["r"], *nxt["bounds"], None)
    fresh, gi, _, c0 = solve_both(nxt)
    assert again.status is SolveStatus.OK and fresh.status is SolveStatus.OK and gi.status is SolveStatus.OK
    scale = 1.0 + np.max(np.abs(gi.x))
    np.testing.assert_allclose(again.x, gi.x, atol=1e-6 * scale)
    np.testing.assert_allclose(again.x, fresh.x, atol=2e-6 * scale)
    assert again.cost == pytest.approx(gi.cost + c0, rel=1e-7, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1), ns=st.integers(1, 6), nu=st.integers(1, 3), horizon=st.integers(1, 15),
    data=st.data(),
)  # fmt: skip
def test_refactorising_from_the_latest_changed_stage_equals_a_full_factorisation(
    seed: int, ns: int, nu: int, horizon: int, data: st.DataObject
) -> None:
    """The active-set method changes the penalty diagonals of a few stages between sets and refactorises from
    the latest of them (factorise's top): bit-identical to factorising every stage again."""
    rng = np.random.default_rng(seed)
    N, nk = horizon, ns + nu
    stage = np.zeros((N, nk, nk))
    stage[:, :ns, :] = 0.3 * rng.normal(size=(N, ns, nk))
    Hx = np.array([_pd(rng, nk, False) for _ in range(N)])
    R = _pd(rng, nu, False)
    Du, Dx = rng.uniform(0.0, 2.0, (N, nu)), rng.uniform(0.0, 2.0, (N, nu))
    top = data.draw(st.integers(0, N))
    bufs = [(np.zeros((N + 1, nk, nk)), np.zeros((N, nu, nu)), np.zeros((N, nu, nk))) for _ in range(2)]
    scratch = np.zeros((2, nk, nk))
    P, L, W = bufs[0]
    assert factorise(stage, ns, nu, Hx, R, Du, Dx, P, L, W, scratch[0], scratch[1], N)
    Du[: top + 1] *= rng.choice([0.0, 1.0, 1e8], size=Du[: top + 1].shape)  # stages ≤ top: D_u[i], D_x[i − 1]
    Dx[: max(top, 0)] *= rng.choice([0.0, 1.0, 1e8], size=Dx[: max(top, 0)].shape)
    assert factorise(stage, ns, nu, Hx, R, Du, Dx, P, L, W, scratch[0], scratch[1], top)
    P2, L2, W2 = bufs[1]
    assert factorise(stage, ns, nu, Hx, R, Du, Dx, P2, L2, W2, scratch[0], scratch[1], N)
    np.testing.assert_array_equal(L, L2)
    np.testing.assert_array_equal(W, W2)
    np.testing.assert_array_equal(P, P2)


def test_a_stalled_interior_point_is_rescued_by_the_condensed_problem() -> None:
    """Hypothesis found it: with the reference shifted one stage the problem is degenerate (bounds active with
    zero multipliers), the active-set method gives up and the interior point's complementarity cycles (μ 2.5e-5 ↔
    5.6e-5) until its iteration limit. The solver then solves the condensed problem with GI: the optimum, counted."""
    pb = random_stage_problem(195, 4, 1, 13)
    pb["r"] = np.vstack([pb["r"][1:], pb["r"][-1:]])
    Q, S, R = pb["weights"]
    ric = RiccatiSolver(4, 1, 13, pb["tracked"], Q, S, R)
    res = ric.solve(pb["Ad"], pb["Bd"], pb["x_aug"], pb["r"], *pb["bounds"], None)
    _, gi, _, c0 = solve_both(pb)
    assert ric.rescues == 1 and res.status is SolveStatus.OK
    np.testing.assert_allclose(res.x, gi.x, atol=1e-9)
    assert res.cost == pytest.approx(gi.cost + c0, rel=1e-9)


def test_an_active_set_solution_is_on_its_bounds_exactly() -> None:
    """A solve that ends on the active-set method (fewer factorisations than an interior point needs) puts its
    active bounds exactly on them (the interior point stops ~1e-6 inside), at GI's optimum."""
    pb = random_stage_problem(30, 3, 1, 12)
    pb["r"] = np.full_like(pb["r"], 2.0)
    lb_box, ub_box, lb_cum, ub_cum = pb["bounds"]
    Q, S, R = pb["weights"]
    res = RiccatiSolver(3, 1, 12, pb["tracked"], Q, S, R).solve(
        pb["Ad"], pb["Bd"], pb["x_aug"], pb["r"], *pb["bounds"], None
    )
    assert res.status is SolveStatus.OK and 1 < res.iterations < 6 and res.active_constraints > 2
    cum = cumulative_matrix(1, 12) @ res.x
    gap = np.min(np.abs(np.stack([res.x - lb_box, ub_box - res.x, cum - lb_cum, ub_cum - cum])), axis=0)
    near = gap < 1e-6  # at or near a bound: with the active-set method, on it to rounding
    assert near.any() and np.all(gap[near] < 1e-12)
    c = condense_reference(pb["Ad"], pb["Bd"], pb["tracked"], Q, S, R, pb["x_aug"], pb["r"])
    gi = GiSolver(1, 12).solve(c.H, c.f, *pb["bounds"], None)
    np.testing.assert_allclose(res.x, gi.x, atol=1e-9 * (1.0 + np.max(np.abs(gi.x))))


def test_missing_bounds_are_ignored() -> None:
    pb = random_stage_problem(7, 4, 2, 8)
    lb_box, ub_box, lb_cum, ub_cum = (b.copy() for b in pb["bounds"])
    lb_box[::3], ub_cum[1::2] = -np.inf, np.inf
    pb["bounds"] = (lb_box, ub_box, lb_cum, ub_cum)
    ric, gi, _, c0 = solve_both(pb)
    assert ric.status is SolveStatus.OK and gi.status is SolveStatus.OK
    np.testing.assert_allclose(ric.x, gi.x, atol=1e-6 * (1.0 + np.max(np.abs(gi.x))))
    assert ric.cost == pytest.approx(gi.cost + c0, rel=1e-7, abs=1e-9)


@pytest.mark.parametrize("bad", ["crossed", "nan"])
def test_bad_bounds_or_data_fail_cleanly(bad: str) -> None:
    pb = random_stage_problem(11, 3, 2, 5)
    Q, S, R = pb["weights"]
    lb_box, ub_box, lb_cum, ub_cum = pb["bounds"]
    x_aug = pb["x_aug"].copy()
    if bad == "crossed":
        lb_box = ub_box + 1.0
    else:
        x_aug[0] = np.nan
    res = RiccatiSolver(3, 2, 5, pb["tracked"], Q, S, R).solve(
        pb["Ad"], pb["Bd"], x_aug, pb["r"], lb_box, ub_box, lb_cum, ub_cum, None
    )
    assert res.status is not SolveStatus.OK and np.all(np.isnan(res.x))


# -- in the controller -----------------------------------------------------------------------------------------


def test_auto_picks_gi_for_short_and_riccati_for_long_horizons() -> None:
    assert resolve_backend(Backend.AUTO, RICCATI_MIN_HORIZON - 1) is Backend.GI
    assert resolve_backend(Backend.AUTO, RICCATI_MIN_HORIZON) is Backend.RICCATI
    assert resolve_backend(Backend.DAQP, 100) is Backend.DAQP
    vehicle = load_vehicle()
    short = LpvMpc(RemusLpv(vehicle), mpc_settings(vehicle, {"horizon": RICCATI_MIN_HORIZON - 1}), TRACKED)
    long = LpvMpc(RemusLpv(vehicle), mpc_settings(vehicle, {"horizon": RICCATI_MIN_HORIZON}), TRACKED)
    assert short.backend is Backend.GI and short._compiled is not None
    assert long.backend is Backend.RICCATI and long._stagewise is not None and long._compiled is None


@pytest.mark.parametrize("horizon", [10, 40])
def test_riccati_controller_replays_the_gi_controller(horizon: int) -> None:
    """Closed-loop-like replay with saturating references: the same commands, plans and costs as GI."""
    vehicle = load_vehicle().with_ballast(0.0)
    mpcs = [
        LpvMpc(RemusLpv(vehicle), mpc_settings(vehicle, {"backend": b, "horizon": horizon}), TRACKED)
        for b in (Backend.RICCATI, Backend.GI)
    ]
    rng = np.random.default_rng(horizon)
    x = np.zeros(9)
    x[0] = 1.5
    for mpc in mpcs:
        mpc.reset(np.array([0.0, 0.0, 3.9]))
    active = 0
    for k in range(40):
        ref = np.array([1.5 + 0.8 * np.sin(k / 7), 0.2 * rng.normal(), 0.3 * np.sign(np.sin(k / 11))])
        a, b = (mpc.step(x, ref, with_plan=True) for mpc in mpcs)
        assert a.plan is not None and b.plan is not None
        assert a.status is SolveStatus.OK and not a.fallback
        scale = 1.0 + float(np.max(np.abs(b.plan)))
        # An interior point stops ~1e-6 inside a bound the active set sits on (measured up to 1.01e-6).
        np.testing.assert_allclose(a.plan, b.plan, atol=3e-6 * scale)
        np.testing.assert_allclose(a.u, b.u, atol=3e-6 * scale)
        assert a.cost == pytest.approx(b.cost, rel=1e-6, abs=1e-9)
        active += b.active_constraints > 0
        for mpc in mpcs:  # the same u_{k-1} for the next tick (the two differ by rounding otherwise)
            mpc.reset(b.u)
        x = x + 0.01 * np.r_[0.0, 0.0, 0.0, 0.0, ref[1:], 0.0, 0.0, 0.0]
    assert active > 5  # the replay exercised the constraints
    assert mpcs[0].clipped == 0 and mpcs[0].failures == 0


def test_riccati_controller_falls_back_on_a_non_finite_state_and_can_be_wrapped() -> None:
    vehicle = load_vehicle()
    mpc = LpvMpc(RemusLpv(vehicle), mpc_settings(vehicle, {"backend": Backend.RICCATI, "horizon": 12}), TRACKED)
    mpc.reset(np.array([0.01, 0.0, 3.0]))
    x = np.zeros(9)
    x[0] = np.nan
    out = mpc.step(x, np.array([1.5, 0.0, 0.0]))
    assert out.fallback and out.status is not SolveStatus.OK and mpc.failures == 1
    np.testing.assert_array_equal(out.u, [0.01, 0.0, 3.0])
    seen: list[int] = []

    class Counting:
        def __init__(self, inner: Any) -> None:
            self.inner = inner

        def solve(self, *args: Any) -> QpResult:
            seen.append(1)
            result: QpResult = self.inner.solve(*args)
            return result

    mpc.wrap_solver(Counting)
    x[0] = 1.5
    out = mpc.step(x, np.array([1.5, 0.0, 0.0]))
    assert seen == [1] and out.status is SolveStatus.OK and not out.fallback


def test_wrap_stagewise_keeps_the_stage_wise_solve_and_its_faults_fall_back() -> None:
    """Fault injection on a RICCATI controller (the product's N = 50) wraps the stage-wise solver itself: the
    tick does not turn into a condensed GI solve (milliseconds at N = 50), and a FAILED solve is a fallback."""
    from tests.support.solver_faults import FailingSolver

    vehicle = load_vehicle()
    gi = LpvMpc(RemusLpv(vehicle), mpc_settings(vehicle, {"horizon": 10}), TRACKED)
    assert gi.backend is Backend.GI and not gi.wrap_stagewise(lambda inner: FailingSolver(inner, 2))
    mpc = LpvMpc(RemusLpv(vehicle), mpc_settings(vehicle, {"horizon": 30}), TRACKED)
    assert mpc.backend is Backend.RICCATI
    wrapped: list[FailingSolver] = []

    def wrap(inner: Any) -> Any:
        wrapped.append(FailingSolver(inner, 2))
        return wrapped[-1]

    assert mpc.wrap_stagewise(wrap)
    assert isinstance(wrapped[0].inner, RiccatiSolver)
    mpc.reset(np.array([0.0, 0.0, 3.0]))
    x = np.zeros(9)
    x[0] = 1.5
    outs = [mpc.step(x, np.array([1.5, 0.02, -0.02])) for _ in range(4)]
    assert [o.fallback for o in outs] == [False, True, False, True]
    assert wrapped[0].calls == 4 and wrapped[0].failed == 2 and mpc.fallbacks == 2
    assert mpc.stagewise_rescues == 0
