"""LPV-MPC core: settings, condensing (kernel == eq. 28 reference == rollout), QP backends, fallback, tracking."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.control.condense import CondensedQp, augmented, condense_reference
from autopilot.control.mpc import Backend, LpvMpc, MpcSettings
from autopilot.control.qp import QpResult, SolveStatus, count_active, cumulative_matrix

Array = np.ndarray[Any, np.dtype[np.float64]]

TOY_TRACKED = (0, 2)
B_TOY = np.array([[1.0, 0.0], [0.0, 0.5], [0.0, 1.0]])


def toy_A(x: Array) -> Array:
    """A(x) of the toy ẋ = A(x) x + B u: speed-dependent drag on x0, x0 couples x1 and x2 (quasi-LPV)."""
    return np.array(
        [
            [-0.5 - 0.3 * abs(x[0]), 0.0, 0.0],
            [0.2, -1.0, 0.4 * x[0]],
            [0.0, -0.4 * x[0], -0.8],
        ]
    )


class ToyModel:
    """Three states, two inputs; the schedule propagates its own forward-Euler prediction (LpvModel)."""

    nx = 3
    nu = 2
    nd = 0
    bias_rows = ()

    def schedule(
        self, x0: Array, u_prev: Array, du_plan: Array, dt: float, d: Array, Ad: Array, Bd: Array, Ed: Array
    ) -> None:
        x, u = x0.copy(), u_prev.copy()
        Ed[:] = 0.0
        for i in range(Ad.shape[0]):
            Ad[i] = np.eye(3) + toy_A(x) * dt  # eq. 18 at the state predicted for k+i
            Bd[i] = B_TOY * dt
            u += du_plan[i]
            x = Ad[i] @ x + Bd[i] @ u


def toy_plant_step(x: Array, u: Array, dt: float, substeps: int = 10) -> Array:
    """The 'true' toy plant: finer Euler steps than the controller's model."""
    h = dt / substeps
    for _ in range(substeps):
        x = x + h * (toy_A(x) @ x + B_TOY @ u)
    return x


class LtiModel:
    """A random stable LTI plant that ignores the schedule (for timing and backend comparison)."""

    def __init__(self, nx: int, nu: int, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        self.nx, self.nu = nx, nu
        M = rng.normal(size=(nx, nx))
        self.Ad = 0.97 * M / max(abs(np.linalg.eigvals(M)))
        self.Bd = 0.1 * rng.normal(size=(nx, nu))

    nd = 0
    bias_rows = ()

    def schedule(
        self, x0: Array, u_prev: Array, du_plan: Array, dt: float, d: Array, Ad: Array, Bd: Array, Ed: Array
    ) -> None:
        Ad[:] = self.Ad
        Bd[:] = self.Bd
        Ed[:] = 0.0


def toy_settings(**overrides: Any) -> MpcSettings:
    base: dict[str, Any] = dict(
        u_min=(-1.0, -1.0),
        u_max=(1.0, 1.0),
        du_max=(0.05, 0.05),
        dt_s=0.05,
        horizon=10,
        Q=(1.0, 1.0),
        S=(2.0, 2.0),
        R=(0.1, 0.1),
    )
    base.update(overrides)
    return MpcSettings(**base)


# -- settings ------------------------------------------------------------------------------------------------


def test_defaults_are_table_1() -> None:
    s = MpcSettings(u_min=(-0.24, -0.24, 0.0), u_max=(0.24, 0.24, 50.0))
    Q, S, R = s.weights()
    assert (s.dt_s, s.horizon) == (0.01, 10)
    np.testing.assert_array_equal(np.diag(Q), [0.1, 2.0, 0.2])
    np.testing.assert_array_equal(S, np.diag([5.0, 10.0, 1.0]))
    np.testing.assert_array_equal(R, 0.1 * np.eye(3))
    assert s.du_max == pytest.approx((math.radians(1.6), math.radians(1.6), 0.48))


def test_full_weight_matrix_accepted() -> None:
    s = toy_settings(Q=[[1.0, 0.2], [0.2, 1.0]])
    assert s.weights()[0][0, 1] == 0.2


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("Q", [[1.0, 0.5], [0.0, 1.0]]),  # not symmetric
        ("Q", (1.0, -1.0)),  # not positive definite
        ("S", (1.0, 0.0)),
        ("R", [[1.0, 2.0], [2.0, 1.0]]),
        ("S", (1.0, 1.0, 1.0)),  # not the size of Q
        ("R", (1.0,)),  # not one per input
        ("horizon", 0),
        ("dt_s", 0.0),
        ("dt_s", -0.01),
        ("du_max", (0.05, 0.0)),
        ("du_max", (0.05,)),
        ("u_min", (1.0, -1.0)),  # u_min ≥ u_max
        ("u_max", (1.0, 1.0, 1.0)),
        ("schedule_iterations", 0),
        ("deadline_us", 0.0),
    ],
)
def test_bad_setting_named(name: str, value: object) -> None:
    with pytest.raises(ValueError, match=name):
        toy_settings(**{name: value})


def test_controller_checks_model_sizes() -> None:
    with pytest.raises(ValueError, match="tracked"):
        LpvMpc(ToyModel(), toy_settings(), (0, 3))
    with pytest.raises(ValueError, match="Q"):
        LpvMpc(ToyModel(), toy_settings(), (0,))
    with pytest.raises(ValueError, match="u_min"):
        LpvMpc(LtiModel(3, 3), toy_settings(), TOY_TRACKED)


# -- condensing ----------------------------------------------------------------------------------------------


def random_stages(N: int, nx: int, nu: int, seed: int) -> tuple[Array, Array]:
    rng = np.random.default_rng(seed)
    return np.eye(nx) + 0.1 * rng.normal(size=(N, nx, nx)), 0.1 * rng.normal(size=(N, nx, nu))


def rollout(Ad: Array, Bd: Array, tracked: tuple[int, ...], x_aug: Array, dU: Array, Ed: Array | None = None) -> Array:
    """Y = [C̃ x̃_{k+1}; …; C̃ x̃_{k+N}] by stepping the augmented model (eq. 22, plus the affine Ed) forward."""
    N, _, nu = Bd.shape
    x, ys = x_aug, []
    for i in range(N):
        At, Bt = augmented(Ad[i], Bd[i])
        x = At @ x + Bt @ dU[i * nu : (i + 1) * nu]
        if Ed is not None:
            x = x + np.concatenate([Ed[i], np.zeros(nu)])
        ys.append(x[list(tracked)])
    return np.concatenate(ys)


@pytest.mark.parametrize("diagonal_q", [False, True])
@pytest.mark.parametrize(("N", "nx", "nu", "tracked"), [(1, 3, 2, (0, 2)), (7, 4, 2, (3, 1, 0)), (12, 9, 3, (0, 4, 5))])
def test_kernel_equals_reference_equals_rollout(
    N: int, nx: int, nu: int, tracked: tuple[int, ...], diagonal_q: bool
) -> None:
    rng = np.random.default_rng(N)
    Ad, Bd = random_stages(N, nx, nu, seed=N)
    p = len(tracked)
    L = rng.normal(size=(p, p))
    Q, S, R = L @ L.T + np.eye(p), np.diag(rng.uniform(1, 5, p)), np.diag(rng.uniform(0.1, 1, nu))
    if diagonal_q:
        Q = np.diag(np.diag(Q))
    x_aug, r = rng.normal(size=nx + nu), rng.normal(size=(N, p))
    Ed = 0.1 * rng.normal(size=(N, nx))

    ref = condense_reference(Ad, Bd, tracked, Q, S, R, x_aug, r, Ed)
    qp = CondensedQp(N, nx, nu, tracked, Q, S, R)
    c0 = qp.build(Ad, Bd, Ed, x_aug, r)
    for name in ("Gamma", "H", "f"):
        np.testing.assert_allclose(getattr(qp, name), getattr(ref, name), rtol=0, atol=1e-10, err_msg=name)
    y_E = rollout(Ad, Bd, tracked, np.zeros(nx + nu), np.zeros(N * nu), Ed)
    np.testing.assert_allclose(qp.y_free, ref.Phi @ x_aug + y_E, rtol=0, atol=1e-10)
    assert c0 == pytest.approx(ref.c0, rel=1e-12)

    zero = np.zeros(N * nu)
    Phi = np.column_stack([rollout(Ad, Bd, tracked, e, zero) for e in np.eye(nx + nu)])
    Gamma = np.column_stack([rollout(Ad, Bd, tracked, np.zeros(nx + nu), e) for e in np.eye(N * nu)])
    np.testing.assert_allclose(ref.Phi, Phi, atol=1e-10)
    np.testing.assert_allclose(qp.Gamma, Gamma, atol=1e-10)

    # J of eq. 21 from the rollout equals the condensed quadratic ½ΔUᵀHΔU + fᵀΔU + c0.
    dU = rng.normal(size=N * nu)
    e = (r.reshape(-1) - rollout(Ad, Bd, tracked, x_aug, dU, Ed)).reshape(N, p)
    J = 0.5 * e[-1] @ S @ e[-1] + 0.5 * sum(ei @ Q @ ei for ei in e[:-1])
    J += 0.5 * sum(d @ R @ d for d in dU.reshape(N, nu))
    assert 0.5 * dU @ qp.H @ dU + qp.f @ dU + c0 == pytest.approx(J, rel=1e-10)


def test_cumulative_matrix_sums_increments() -> None:
    dU = np.arange(6.0)
    np.testing.assert_array_equal(cumulative_matrix(2, 3) @ dU, [0.0, 1.0, 2.0, 4.0, 6.0, 9.0])


@given(st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6))
def test_count_active_matches_dense_rows(x: list[float]) -> None:
    dU, T = np.array(x), cumulative_matrix(2, 3)
    lb_box, ub_box, lb_cum, ub_cum = -0.5 * np.ones(6), 0.5 * np.ones(6), -np.ones(6), np.full(6, 0.8)
    rows, lo, hi = np.concatenate([dU, T @ dU]), np.r_[lb_box, lb_cum], np.r_[ub_box, ub_cum]
    expected = np.count_nonzero((rows <= lo + 1e-6) | (rows >= hi - 1e-6))
    assert count_active(dU, 2, lb_box, ub_box, lb_cum, ub_cum) == expected


# -- backends ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("backend", [Backend.OSQP, Backend.DAQP, Backend.GI])
def test_qp_backends_match_analytic_when_unconstrained(backend: Backend) -> None:
    x0 = np.array([0.3, 0.1, 0.0])
    ref = np.array([0.32, 0.01])  # a small step: no limit is reached
    plans = {}
    for b in (backend, Backend.ANALYTIC):
        # OSQP's default 1e-5 tolerance leaves ~1e-5 differences; tighten it to compare the formulations.
        mpc = LpvMpc(ToyModel(), toy_settings(backend=b, osqp_eps=1e-8, osqp_max_iter=4000), TOY_TRACKED)
        mpc.reset(np.array([0.2, 0.0]))
        for _ in range(3):
            out = mpc.step(x0, ref, with_plan=True)
            assert out.status is SolveStatus.OK and out.active_constraints == 0 and not out.fallback
        plans[b] = out.plan
    np.testing.assert_allclose(plans[backend], plans[Backend.ANALYTIC], atol=1e-6)


def assert_plan_feasible(plan: Array, u_prev: Array, s: MpcSettings, tol: float) -> None:
    du_max, u = np.array(s.du_max), u_prev + np.cumsum(plan, axis=0)
    assert np.all(np.abs(plan) <= du_max + tol)
    assert np.all(u >= np.array(s.u_min) - tol) and np.all(u <= np.array(s.u_max) + tol)


@settings(max_examples=12, deadline=None)
@given(
    backend=st.sampled_from(list(Backend)),
    u0=st.tuples(*[st.floats(-1.0, 1.0)] * 2),
    refs=st.lists(st.tuples(*[st.floats(-4.0, 4.0)] * 2), min_size=1, max_size=3),
)
def test_limits_never_violated(backend: Backend, u0: tuple[float, float], refs: list[tuple[float, float]]) -> None:
    s = toy_settings(backend=backend)
    mpc = LpvMpc(ToyModel(), s, TOY_TRACKED)
    mpc.reset(np.array(u0))
    x = np.array([0.2, 0.0, -0.1])
    du_max, u_min, u_max = np.array(s.du_max), np.array(s.u_min), np.array(s.u_max)
    for k in range(30):
        u_prev = mpc.u_prev
        out = mpc.step(x, np.array(refs[k * len(refs) // 30]), with_plan=True)
        assert out.plan is not None
        assert np.all(np.isfinite(out.u)) and np.all(np.abs(out.du) <= du_max + 1e-12)
        assert np.all(out.u >= u_min) and np.all(out.u <= u_max)
        np.testing.assert_allclose(out.u - u_prev, out.du, atol=1e-15)
        if backend in (Backend.DAQP, Backend.GI):  # active set: feasible to its tolerance, never falls back
            assert out.status is SolveStatus.OK and not out.fallback
            assert_plan_feasible(out.plan, u_prev, s, tol=1e-6)
        elif backend is Backend.OSQP and not out.fallback:  # ADMM: feasible to eps_abs + eps_rel·‖z‖∞
            assert_plan_feasible(out.plan, u_prev, s, tol=s.osqp_eps * (1.0 + 2.0))
        x = toy_plant_step(x, out.u, s.dt_s)
    if backend is not Backend.ANALYTIC:
        assert mpc.clipped == 0


# -- fallback ------------------------------------------------------------------------------------------------


class ScriptedSolver:
    """Wraps a real backend; from tick ``fail_from`` on returns FAILED or a NaN 'solution' marked OK."""

    def __init__(self, inner: Any, fail_from: int, mode: str) -> None:
        self.inner, self.fail_from, self.mode, self.calls = inner, fail_from, mode, 0

    def solve(self, H: Array, f: Array, *bounds_and_warm: Any) -> QpResult:
        self.calls += 1
        if self.calls <= self.fail_from:
            result: QpResult = self.inner.solve(H, f, *bounds_and_warm)
            return result
        if self.mode == "nan":
            return QpResult(np.full(f.size, np.nan), SolveStatus.OK, 3, 0.0, 0)
        if self.mode == "huge":
            return QpResult(np.full(f.size, 1e3), SolveStatus.OK, 3, 0.0, 0)
        return QpResult(np.zeros(f.size), SolveStatus.FAILED, 200, math.nan, 0)


def make_scripted(fail_from: int, mode: str) -> tuple[LpvMpc, ScriptedSolver]:
    s = toy_settings(backend=Backend.DAQP)
    inner = LpvMpc(ToyModel(), s, TOY_TRACKED)._solver
    solver = ScriptedSolver(inner, fail_from, mode)
    return LpvMpc(ToyModel(), s, TOY_TRACKED, solver=solver), solver


@pytest.mark.parametrize("mode", ["failed", "nan"])
def test_failure_without_plan_holds_command(mode: str) -> None:
    mpc, _ = make_scripted(fail_from=0, mode=mode)
    mpc.reset(np.array([0.4, -0.2]))
    for _ in range(3):
        out = mpc.step(np.zeros(3), np.array([2.0, 2.0]))
        assert out.fallback and out.status is SolveStatus.FAILED
        np.testing.assert_array_equal(out.u, [0.4, -0.2])
        np.testing.assert_array_equal(out.du, 0.0)
    assert (mpc.fallbacks, mpc.failures, mpc.clipped) == (3, 3, 0)


def test_failure_follows_previous_plan_shifted() -> None:
    mpc, _ = make_scripted(fail_from=1, mode="failed")
    first = mpc.step(np.zeros(3), np.array([2.0, 2.0]), with_plan=True)
    assert first.plan is not None and not first.fallback
    second = mpc.step(np.zeros(3), np.array([2.0, 2.0]), with_plan=True)
    assert second.fallback and mpc.fallbacks == 1 and mpc.failures == 1
    np.testing.assert_allclose(second.du, first.plan[1], atol=1e-12)  # up to the final clip of 1e-14
    np.testing.assert_allclose(second.u, first.u + first.plan[1], atol=1e-12)
    assert second.plan is not None
    np.testing.assert_array_equal(second.plan[:-1], first.plan[1:])


def test_non_finite_state_falls_back_finite() -> None:
    mpc = LpvMpc(ToyModel(), toy_settings(backend=Backend.OSQP), TOY_TRACKED)
    out = mpc.step(np.array([np.nan, 0.0, 0.0]), np.array([1.0, 0.0]))
    assert out.fallback and np.all(np.isfinite(out.u)) and mpc.failures == 1


def test_out_of_limit_solution_is_clipped_and_counted() -> None:
    mpc, _ = make_scripted(fail_from=0, mode="huge")
    out = mpc.step(np.zeros(3), np.array([1.0, 1.0]))
    np.testing.assert_allclose(out.du, [0.05, 0.05])
    assert mpc.clipped == 1 and not out.fallback


def test_deadline_overrun_falls_back() -> None:
    mpc = LpvMpc(ToyModel(), toy_settings(backend=Backend.DAQP, deadline_us=1e-3), TOY_TRACKED)
    for _ in range(3):
        out = mpc.step(np.zeros(3), np.array([1.0, 1.0]))
        assert out.overrun and out.fallback and out.status is SolveStatus.OK
        np.testing.assert_array_equal(out.du, 0.0)
    assert (mpc.fallbacks, mpc.overruns, mpc.failures) == (3, 3, 0)


def test_reset_clips_into_limits_and_clears_plan() -> None:
    mpc = LpvMpc(ToyModel(), toy_settings(), TOY_TRACKED)
    mpc.step(np.zeros(3), np.array([1.0, 1.0]))
    mpc.reset(np.array([5.0, -0.5]))
    np.testing.assert_array_equal(mpc.u_prev, [1.0, -0.5])
    with pytest.raises(ValueError, match="u_prev"):
        mpc.reset(np.array([np.inf, 0.0]))


# -- closed loop ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("backend", list(Backend))
@pytest.mark.parametrize("iterations", [1, 2])
def test_toy_closed_loop_tracks_constant_reference(backend: Backend, iterations: int) -> None:
    s = toy_settings(backend=backend, schedule_iterations=iterations)
    mpc = LpvMpc(ToyModel(), s, TOY_TRACKED)
    ref = np.array([0.5, 0.3])
    x = np.zeros(3)
    for _ in range(400):
        out = mpc.step(x, ref)
        x = toy_plant_step(x, out.u, s.dt_s)
    np.testing.assert_allclose(x[list(TOY_TRACKED)], ref, atol=1e-3)
    assert mpc.fallbacks == 0


def test_reference_preview_and_shape_check() -> None:
    s = toy_settings(backend=Backend.DAQP)
    preview = np.zeros((s.horizon, 2))
    preview[5:] = [0.5, 0.0]  # a step half-way through the horizon
    out = LpvMpc(ToyModel(), s, TOY_TRACKED).step(np.zeros(3), preview, with_plan=True)
    assert out.plan is not None and np.any(out.plan != 0.0)
    with pytest.raises(ValueError):
        LpvMpc(ToyModel(), s, TOY_TRACKED).step(np.zeros(3), np.zeros(3))


def test_settings_are_frozen_and_normalised() -> None:
    s = toy_settings(Q=[1.0, 2.0], u_min=[-1, -1])
    assert s.Q == (1.0, 2.0) and s.u_min == (-1.0, -1.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.horizon = 3  # type: ignore[misc]
