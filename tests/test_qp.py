"""The compiled Goldfarb-Idnani QP (autopilot.control.gi.GiSolver) against DAQP, and the compiled LPV-MPC tick against
the generic path it replaces."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.bench import bench_settings
from autopilot.control.factory import mpc_settings
from autopilot.control.gi import GiSolver, _shift_active_set
from autopilot.control.mpc import Backend, LpvMpc
from autopilot.control.qp import DaqpSolver, SolveStatus, cumulative_matrix
from autopilot.model.lpv import RemusLpv
from autopilot.model.state import TRACKED
from autopilot.model.vehicle import load_vehicle
from autopilot.replay import load_scenario, replay_windows

Array = np.ndarray[Any, np.dtype[np.float64]]


def random_problem(seed: int, nu: int, horizon: int) -> tuple[Array, ...]:
    """A strictly convex QP with the rows of eq. 32 around a feasible origin: |ΔU| ≤ Δu_max, cumulative sums
    within [u_min − u_prev, u_max − u_prev], and a linear term large enough to push many rows active."""
    rng = np.random.default_rng(seed)
    n = nu * horizon
    M = rng.normal(size=(n, n))
    H = M @ M.T / n + rng.uniform(0.01, 1.0) * np.eye(n)
    f = rng.normal(size=n) * 10.0 ** rng.uniform(-2, 1.5)
    du = rng.uniform(0.05, 1.0, nu)
    lo, hi = -rng.uniform(0.0, 2.0, nu), rng.uniform(0.0, 2.0, nu)  # u_prev may sit on a limit
    return H, f, -np.tile(du, horizon), np.tile(du, horizon), np.tile(lo, horizon), np.tile(hi, horizon)


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), nu=st.integers(1, 4), horizon=st.integers(1, 12))
def test_gi_equals_daqp_feasible_and_cost_exact(seed: int, nu: int, horizon: int) -> None:
    H, f, lb_box, ub_box, lb_cum, ub_cum = problem = random_problem(seed, nu, horizon)
    gi = GiSolver(nu, horizon).solve(*problem, None)
    ref = DaqpSolver(nu, horizon).solve(*problem, None)
    assert gi.status is SolveStatus.OK and ref.status is SolveStatus.OK
    x = gi.x
    T = cumulative_matrix(nu, horizon)
    assert np.all(x >= lb_box - 1e-9) and np.all(x <= ub_box + 1e-9)
    assert np.all(T @ x >= lb_cum - 1e-9) and np.all(T @ x <= ub_cum + 1e-9)
    # Unique optimum of a strictly convex QP: both methods find it (DAQP to its 1e-6 primal tolerance).
    np.testing.assert_allclose(x, ref.x, atol=1e-6 * (1.0 + np.max(np.abs(ref.x))))
    assert gi.cost == pytest.approx(0.5 * x @ H @ x + f @ x, rel=1e-9, abs=1e-12)
    assert gi.cost <= ref.cost + 1e-9 * (1.0 + abs(ref.cost))


def test_gi_unconstrained_is_the_analytic_optimum_with_no_iteration() -> None:
    H, f, lb_box, ub_box, lb_cum, ub_cum = random_problem(3, 3, 10)
    f *= 1e-6  # optimum deep inside the bounds
    res = GiSolver(3, 10).solve(H, f, lb_box, ub_box, lb_cum, ub_cum, None)
    np.testing.assert_allclose(res.x, -np.linalg.solve(H, f), rtol=1e-12, atol=1e-18)
    assert (res.iterations, res.active_constraints) == (0, 0)


@pytest.mark.parametrize("bad", ["indefinite", "nan"])
def test_gi_fails_cleanly_on_a_bad_hessian(bad: str) -> None:
    H, f, *bounds = random_problem(5, 2, 4)
    H = H - 10.0 * np.eye(8) if bad == "indefinite" else np.where(np.eye(8) > 0, np.nan, H)
    res = GiSolver(2, 4).solve(H, f, *bounds, None)
    assert res.status is SolveStatus.FAILED and np.all(np.isnan(res.x))


# -- the compiled tick ----------------------------------------------------------------------------------------


def remus_pair(**overrides: Any) -> tuple[LpvMpc, LpvMpc]:
    """The same GI controller twice: compiled tick, and the generic Python path (an explicit solver object
    disables the compiled tick)."""
    vehicle = load_vehicle().with_ballast(0.0)
    s = mpc_settings(vehicle, {"backend": Backend.GI, **overrides})
    compiled = LpvMpc(RemusLpv(vehicle), s, TRACKED)
    generic = LpvMpc(RemusLpv(vehicle), s, TRACKED, solver=GiSolver(3, s.horizon))
    assert compiled._compiled is not None and generic._compiled is None
    return compiled, generic


@pytest.mark.parametrize("iterations", [1, 2])
def test_compiled_tick_equals_generic_path_bit_for_bit(iterations: int) -> None:
    compiled, generic = remus_pair(schedule_iterations=iterations)
    rng = np.random.default_rng(iterations)
    x = np.zeros(9)
    x[0] = 1.5
    for mpc in (compiled, generic):
        mpc.reset(np.array([0.0, 0.0, 3.9]))
    for k in range(60):
        # References that saturate now and then (turns beyond the fins' authority, speed steps).
        ref = np.array([1.5 + 0.5 * np.sin(k / 7), 0.2 * rng.normal(), 0.3 * np.sign(np.sin(k / 11))])
        a, b = compiled.step(x, ref, with_plan=True), generic.step(x, ref, with_plan=True)
        assert a.plan is not None and b.plan is not None
        np.testing.assert_array_equal(a.u, b.u)
        np.testing.assert_array_equal(a.plan, b.plan)
        assert (a.status, a.fallback, a.iterations, a.active_constraints) == (
            b.status,
            b.fallback,
            b.iterations,
            b.active_constraints,
        )
        assert a.cost == b.cost
        x = x + 0.01 * np.r_[0.0, 0.0, 0.0, 0.0, ref[1:], 0.0, 0.0, 0.0]  # move the schedule a little
    assert compiled.clipped == generic.clipped == 0


def test_compiled_tick_falls_back_on_non_finite_state_and_overrun() -> None:
    compiled, _ = remus_pair()
    compiled.reset(np.array([0.01, 0.0, 3.0]))
    x = np.zeros(9)
    x[0] = np.nan
    out = compiled.step(x, np.array([1.5, 0.0, 0.0]))
    assert out.fallback and out.status is SolveStatus.FAILED and compiled.failures == 1
    np.testing.assert_array_equal(out.u, [0.01, 0.0, 3.0])  # no plan yet: the last command is held

    late, _ = remus_pair(deadline_us=1e-3)  # every tick overruns: the plan is computed but not applied
    late.reset(np.array([0.01, 0.0, 3.0]))
    x[0] = 1.5
    for _ in range(3):
        out = late.step(x, np.array([1.5, 0.01, 0.02]))
        assert out.overrun and out.fallback and out.status is SolveStatus.OK
        np.testing.assert_array_equal(out.du, 0.0)
    assert (late.fallbacks, late.overruns, late.failures) == (3, 3, 0)


@pytest.mark.parametrize("bad", ["nan box", "nan cumulative", "box crossed", "first row crossed"])
def test_gi_refuses_inconsistent_or_nan_bounds(bad: str) -> None:
    H, f, lb_box, ub_box, lb_cum, ub_cum = random_problem(7, 2, 3)
    if bad == "nan box":
        ub_box[0] = np.nan
    elif bad == "nan cumulative":
        ub_cum[4] = np.nan
    elif bad == "box crossed":
        lb_box[3], ub_box[3] = 0.5, 0.2
    else:  # the first stage's cumulative row is merged with its box: their intersection is empty
        lb_cum[0], ub_box[0] = 1.5, 1.0
    res = GiSolver(2, 3).solve(H, f, lb_box, ub_box, lb_cum, ub_cum, None)
    assert res.status is SolveStatus.FAILED and np.all(np.isnan(res.x))


@pytest.mark.parametrize("scale", [1e-8, 1e4, 1e12])
def test_gi_is_scale_invariant(scale: float) -> None:
    """H, f → s·H, s·f has the same minimiser (the dependence test is relative to the problem's scale)."""
    for seed in range(50):
        problem = random_problem(seed, 3, 6)
        ref = GiSolver(3, 6).solve(*problem, None)
        scaled = GiSolver(3, 6).solve(problem[0] * scale, problem[1] * scale, *problem[2:], None)
        assert scaled.status is SolveStatus.OK
        np.testing.assert_allclose(scaled.x, ref.x, atol=1e-9)


@pytest.mark.parametrize("f_scale", [1e10, 1e300])
def test_gi_never_reports_a_badly_scaled_answer_as_optimal(f_scale: float) -> None:
    """An unconstrained optimum ~1e10 times the bounds: the active set would be found by cancellation, so the
    solve reports INACCURATE (the controller then falls back) instead of a wrong OK."""
    H, f, *bounds = random_problem(11, 3, 10)
    res = GiSolver(3, 10).solve(H, f / np.max(np.abs(f)) * f_scale, *bounds, None)
    assert res.status is SolveStatus.INACCURATE and np.all(np.isnan(res.x))


# -- the warm start from the last active set ------------------------------------------------------------------


def test_shift_active_set_moves_rows_one_stage_and_holds_the_last() -> None:
    nu, n = 2, 6  # three stages: simple bounds 0..5, cumulative rows 6..11 (6, 7 merged into 0, 1)
    active = np.zeros((2, n), dtype=np.int64)
    rows = [(3, 1), (9, 1), (10, -1), (4, 1), (0, -1)]
    for j, (r, side) in enumerate(rows):
        active[:, j] = r, side
    q = _shift_active_set(active, len(rows), n, nu)
    # 3 → 1; cumulative 9 (stage 1) → merged first-stage row 1, already there; 10 → 8; 4 → 2; 0 leaves;
    # the last stage's 10 and 4 are also held where they were.
    assert [tuple(active[:, j]) for j in range(q)] == [(1, 1), (8, -1), (2, 1), (10, -1), (4, 1)]
    one = np.array([[1, 0], [1, -1]], dtype=np.int64)
    assert _shift_active_set(one, 1, 2, 2) == 1 and one[0, 0] == 1  # one stage: nothing moves


def _pinned_problem(seed: int, nu: int, horizon: int) -> tuple[Array, ...]:
    """random_problem with input 0 at its lower absolute limit and pushed against it at every stage (the thrust
    at 0 N in the bench's constrained window), the other inputs free: the active set repeats, shifted, from
    one tick to the next."""
    H, f, lb_box, ub_box, lb_cum, ub_cum = random_problem(seed, nu, horizon)
    H = np.diag(np.diag(H)) + 0.01 * H  # weakly coupled stages, as the MPC's increments are
    f *= 1e-3 / np.max(np.abs(f))
    f[0::nu] = 0.1 * (horizon - np.arange(horizon))  # decreasing: every stage's row carries a multiplier
    lb_cum[0::nu] = 0.0
    return H, f, lb_box, ub_box, lb_cum, ub_cum


def test_gi_warm_start_takes_the_shifted_active_set_and_finds_the_same_optimum() -> None:
    warm_hits = 0
    for seed in range(30):
        nu, horizon = 3, 8
        solver = GiSolver(nu, horizon)
        first = solver.solve(*_pinned_problem(seed, nu, horizon), None)
        assert first.status is SolveStatus.OK and first.iterations > 0
        problem = _pinned_problem(seed, nu, horizon)
        again = solver.solve(*problem, None)
        cold = GiSolver(nu, horizon).solve(*problem, None)
        ref = DaqpSolver(nu, horizon).solve(*problem, None)
        assert again.status is SolveStatus.OK and again.active_constraints > 0
        np.testing.assert_allclose(again.x, cold.x, rtol=1e-9, atol=1e-9 * (1.0 + np.max(np.abs(cold.x))))
        np.testing.assert_allclose(again.x, ref.x, atol=1e-6 * (1.0 + np.max(np.abs(ref.x))))
        H, f = problem[0], problem[1]
        assert again.cost == pytest.approx(0.5 * again.x @ H @ again.x + f @ again.x, rel=1e-9, abs=1e-12)
        warm_hits += again.iterations == 0
    assert warm_hits >= 20  # a verified guess: no add/drop step at all


@settings(max_examples=100, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    nu=st.integers(1, 4),
    horizon=st.integers(1, 12),
    pinned=st.lists(st.booleans(), min_size=2, max_size=6),
)
def test_gi_after_any_previous_solve_equals_a_fresh_solve(seed: int, nu: int, horizon: int, pinned: list[bool]) -> None:
    """Whatever the last solve left as the guess, the answer is the cold method's (the guess is verified)."""
    solver = GiSolver(nu, horizon)
    for k, pin in enumerate(pinned):
        problem = (_pinned_problem if pin else random_problem)(seed + k // 2, nu, horizon)
        res = solver.solve(*problem, None)
        cold = GiSolver(nu, horizon).solve(*problem, None)
        assert res.status is cold.status is SolveStatus.OK
        np.testing.assert_allclose(res.x, cold.x, rtol=1e-8, atol=1e-8 * (1.0 + np.max(np.abs(cold.x))))
        T = cumulative_matrix(nu, horizon)
        lb_box, ub_box, lb_cum, ub_cum = problem[2:]
        assert np.all(res.x >= lb_box - 1e-9) and np.all(res.x <= ub_box + 1e-9)
        assert np.all(T @ res.x >= lb_cum - 1e-9) and np.all(T @ res.x <= ub_cum + 1e-9)


def test_compiled_tick_on_the_constrained_window_warm_starts_and_matches_cold_solves() -> None:
    """The bench's constrained window: GI's warm start is taken on (nearly) every tick and changes the plan
    only by rounding against a GI that solves every tick from scratch."""

    class Cold:
        def __init__(self, nu: int, horizon: int) -> None:
            self.nu, self.horizon = nu, horizon

        def solve(self, *args: Any) -> Any:
            return GiSolver(self.nu, self.horizon).solve(*args)

    data = load_scenario()
    window = next(w for w in replay_windows(data) if w.name == "constrained")
    s = mpc_settings(data.vehicle, bench_settings(data, Backend.GI, 10))
    compiled = LpvMpc(RemusLpv(data.vehicle), s, TRACKED)
    cold = LpvMpc(RemusLpv(data.vehicle), s, TRACKED, solver=Cold(3, 10))  # type: ignore[arg-type]
    assert compiled._compiled is not None
    hits = 0
    for mpc in (compiled, cold):
        mpc.reset(window.u_prev)
    for k in range(window.states.shape[0]):
        a = compiled.step(window.states[k], window.refs[k], with_plan=True)
        b = cold.step(window.states[k], window.refs[k], with_plan=True)
        assert a.plan is not None and b.plan is not None and not a.fallback and not b.fallback
        np.testing.assert_allclose(a.plan, b.plan, rtol=0.0, atol=1e-9)
        hits += a.active_constraints > 0 and a.iterations == 0
    assert hits >= 0.9 * window.ticks
