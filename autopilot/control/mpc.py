"""LPV-MPC on input increments (paper sections 3.2-4), generic over a quasi-LPV plant.

Augmented state x̃ = [x; u_{k-1}] (eq. 22) with Ã_i = [[Ad_i, Bd_i], [0, I]], B̃_i = [Bd_i; I], C̃ = [C 0];
C selects the tracked states. The cost (eq. 21) over the predicted states x̃_{k+1..k+N} is

    J = ½ e_{k+N}ᵀ S e_{k+N} + ½ Σ_{i=1}^{N-1} e_{k+i}ᵀ Q e_{k+i} + ½ Σ_{i=0}^{N-1} Δu_{k+i}ᵀ R Δu_{k+i},

e = r − C̃ x̃. Condensing (eqs. 27-28) gives the projected prediction Y = C̄ X_G = Φ x̃_k + Γ ΔU with
Γ_ij = C̃ Ã_{k+i}…Ã_{k+j+1} B̃_{k+j}, and the QP (eq. 30) H = Γᵀ Q̄ Γ + R̄, f = Γᵀ Q̄ (Φ x̃_k − r_G),
Q̄ = blockdiag(Q, …, Q, S), R̄ = blockdiag(R, …, R). Two corrections to the paper: R̄ is blockdiag(R) (the paper
prints QC̃ blocks), and the products in Â run Ã_{k+i}…Ã_{k+1}Ã_k (the paper prints the reverse order).

Units are the plant's; the controller adds none. It holds explicit state (u_{k-1}, the last plan, counters)
and reads no clock except time.perf_counter_ns for the build/solve instrumentation and the overrun deadline.
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numba import njit

from autopilot.control.condense import CondensedQp
from autopilot.control.gi import GI_INACCURATE, GiSolver, gi_iter_limit
from autopilot.control.qp import (
    AnalyticSolver,
    Array,
    DaqpSolver,
    IntArray,
    OsqpSolver,
    QpResult,
    QpSolver,
    SolveStatus,
)
from autopilot.control.riccati import RiccatiSolver
from autopilot.control.tick import (
    F_C0,
    F_COST,
    I_ACTIVE,
    I_CLIPPED,
    I_FLAG,
    I_HAS_PLAN,
    I_ITERATIONS,
    I_SOLVED,
    TickBuffers,
    bind_compiled_tick,
    finish_tick,
    prepare_tick,
)
from autopilot.model.finite import all_finite

WeightSpec = Sequence[float] | Sequence[Sequence[float]]


class LpvModel(Protocol):
    """A quasi-LPV plant x_{k+1} = Ad(ρ_k) x_k + Bd(ρ_k) u_k + Ed(ρ_k, d) whose scheduling ρ comes from its own
    prediction; d (nd,) is a measured or estimated disturbance (for REMUS: the ocean current and lumped
    body-acceleration biases) that enters through the affine term Ed."""

    @property
    def nx(self) -> int: ...

    @property
    def nu(self) -> int: ...

    @property
    def nd(self) -> int:
        """Length of the disturbance vector d."""
        ...

    @property
    def bias_rows(self) -> tuple[int, ...]:
        """State rows whose derivative carries an additive bias, which are the last len(bias_rows) entries of d
        (Ed's rows there include bias dt): what the controller's disturbance observer estimates."""
        ...

    def schedule(
        self, x0: Array, u_prev: Array, du_plan: Array, dt: float, d: Array, Ad: Array, Bd: Array, Ed: Array
    ) -> None:
        """Fill Ad (N,nx,nx), Bd (N,nx,nu), Ed (N,nx) in place with the forward-Euler discretised model (Ad = I
        + A dt, Bd = B dt, Ed = e dt, paper eq. 18 plus the affine term) evaluated along the scheduling
        trajectory obtained by propagating x0 with inputs u_prev + cumsum(du_plan) through the model itself.
        Stage i uses the state predicted for k+i; stage 0 depends on x0 and d only."""
        ...


class Backend(enum.Enum):
    """QP backend of the controller."""

    OSQP = "osqp"
    DAQP = "daqp"
    ANALYTIC = "analytic"  # unconstrained eq. 31; the applied command is then clipped to the limits
    GI = "gi"  # Goldfarb-Idnani dual active set, compiled for eq. 32's rows (autopilot.control.gi.GiSolver)
    RICCATI = "riccati"  # stage-wise active set + interior point, O(N) (autopilot.control.riccati.RiccatiSolver)
    AUTO = "auto"  # GI below RICCATI_MIN_HORIZON, RICCATI from there on: the faster of the two (measured)


RICCATI_MIN_HORIZON = 20
"""Backend.AUTO picks RICCATI from this horizon on (docs/benchmarks.md: GI's condensed tick grows like N², and
with its warm-started active set RICCATI was faster from N = 20 on in both bench windows; 50 before it)."""


class StagewiseSolver(Protocol):
    """The stage-wise QP backend (RiccatiSolver): the problem as the schedule leaves it, no condensing."""

    rescues: int

    def solve(
        self, Ad: Array, Bd: Array, x_aug: Array, r: Array, lb_box: Array, ub_box: Array, lb_cum: Array,
        ub_cum: Array, warm: Array | None,
    ) -> QpResult: ...  # fmt: skip


def resolve_backend(backend: Backend, horizon: int) -> Backend:
    """The backend a controller of this horizon runs: AUTO resolved, the others as given."""
    if backend is not Backend.AUTO:
        return backend
    return Backend.RICCATI if horizon >= RICCATI_MIN_HORIZON else Backend.GI


def weight_matrix(name: str, spec: WeightSpec) -> Array:
    """A weight given as a diagonal (length-n sequence) or a full n×n nested sequence, checked symmetric PD."""
    W = np.array(spec, dtype=np.float64)
    if W.ndim == 1:
        W = np.diag(W)
    if W.ndim != 2 or W.shape[0] != W.shape[1] or W.size == 0 or not np.all(np.isfinite(W)):
        raise ValueError(f"{name} must be a non-empty finite diagonal sequence or square matrix, got {spec!r}")
    if not np.array_equal(W, W.T):
        raise ValueError(f"{name} must be symmetric, got {spec!r}")
    if np.linalg.eigvalsh(W)[0] <= 0.0:
        raise ValueError(f"{name} must be positive definite, got {spec!r}")
    return W


def _freeze(spec: WeightSpec) -> tuple[float, ...] | tuple[tuple[float, ...], ...]:
    W = np.array(spec, dtype=np.float64)
    return tuple(float(v) for v in W) if W.ndim == 1 else tuple(tuple(float(v) for v in row) for row in W)


@dataclass(frozen=True, kw_only=True)
class MpcSettings:
    """LPV-MPC tuning; the defaults are the paper's Table 1 (REMUS: outputs u, q, r; inputs δs, δr, X_prop)."""

    u_min: tuple[float, ...]
    """Lower absolute input limits u_min, one per input (plant units: rad, rad, N for REMUS)."""
    u_max: tuple[float, ...]
    """Upper absolute input limits u_max, one per input; each strictly above u_min."""
    dt_s: float = 0.01
    """Controller sample time T_s (s), also the forward-Euler step of the model (eq. 18)."""
    horizon: int = 10
    """Prediction and control horizon N (steps)."""
    Q: WeightSpec = (0.1, 2.0, 0.2)
    """Running output-error weight (p×p, or its diagonal): 1/(m/s)², 1/(rad/s)², 1/(rad/s)² for REMUS."""
    S: WeightSpec = (5.0, 10.0, 1.0)
    """Terminal output-error weight on e_{k+N} (p×p, or its diagonal)."""
    R: WeightSpec = (0.1, 0.1, 0.1)
    """Input-increment weight on Δu (m×m, or its diagonal; m = number of inputs)."""
    du_max: tuple[float, ...] = (math.radians(1.6), math.radians(1.6), 0.48)
    """Largest |Δu| per step, one per input (rad, rad, N for REMUS)."""
    backend: Backend = Backend.AUTO
    """QP backend. AUTO (the default) runs GI (compiled Goldfarb-Idnani: exact on the active set, and with a
    the REMUS model the whole tick is one compiled call, autopilot.control.tick) below
    RICCATI_MIN_HORIZON and the stage-wise RICCATI solver (active set, then interior point) from there on.
    DAQP gives the same solutions."""
    schedule_iterations: int = 1
    """Schedule/solve passes per tick; 1 = the paper (schedule from the previous plan shifted), more passes
    re-schedule along the plan just solved before accepting it."""
    deadline_us: float | None = None
    """Wall-time budget (µs) of schedule + condense + solve; a slower tick is an overrun and the fallback is
    applied."""
    osqp_eps: float = 1e-5
    """OSQP absolute and relative tolerance."""
    osqp_max_iter: int = 200
    """OSQP iteration cap (ADMM needs hundreds on heavily saturated problems; then the fallback applies)."""
    thrust_lag: bool = False
    """Predict the thrust through the vehicle's first-order lag (a model with the actual thrust as an extra state;
    REMUS: ``RemusLpv(..., thrust_lag=True)``, built so by ``autopilot.control.factory``). Off by default: with
    N = 10 at 10 ms the horizon equals the REMUS lag (0.1 s), and the lag-aware prediction sees half the thrust
    effect over it, so with the same weights the speed loop is softer (docs/control.md)."""
    preview: bool = False
    """Track the reference trajectory the caller previews (``Controller.step``'s ``preview``: the references known
    to take effect at the next ticks, e.g. timed setpoints) instead of holding the reference in force over the
    horizon. Off here (the paper holds it); the product turns it on (PRODUCT_MPC)."""
    observer_tau_s: float | None = 0.5
    """Time constant (s) of the lumped-disturbance observer: it estimates the biases on the model's bias_rows
    from what the model failed to predict one tick ago, and adds them to the disturbance the caller gives, so
    that a model error leaves no steady tracking error (offset-free MPC). None switches it off."""

    def __post_init__(self) -> None:
        if self.dt_s <= 0.0 or not math.isfinite(self.dt_s):
            raise ValueError(f"dt_s must be positive, got {self.dt_s}")
        if self.horizon < 1:
            raise ValueError(f"horizon must be at least 1, got {self.horizon}")
        if self.schedule_iterations < 1:
            raise ValueError(f"schedule_iterations must be at least 1, got {self.schedule_iterations}")
        if self.deadline_us is not None and not self.deadline_us > 0.0:
            raise ValueError(f"deadline_us must be positive or None, got {self.deadline_us}")
        if self.observer_tau_s is not None and not (math.isfinite(self.observer_tau_s) and self.observer_tau_s > 0):
            raise ValueError(f"observer_tau_s must be positive or None, got {self.observer_tau_s}")
        if not self.osqp_eps > 0.0 or self.osqp_max_iter < 1:
            raise ValueError(f"osqp_eps and osqp_max_iter must be positive, got {self.osqp_eps}, {self.osqp_max_iter}")
        nu = len(self.u_min)
        for name in ("u_min", "u_max", "du_max"):
            values = tuple(float(v) for v in getattr(self, name))
            if len(values) != nu or nu == 0 or not all(math.isfinite(v) for v in values):
                raise ValueError(f"{name} must hold {nu} finite values (one per input), got {values}")
            object.__setattr__(self, name, values)
        if any(d <= 0.0 for d in self.du_max):
            raise ValueError(f"du_max must be positive, got {self.du_max}")
        if any(lo >= hi for lo, hi in zip(self.u_min, self.u_max, strict=True)):
            raise ValueError(f"u_min must lie below u_max, got {self.u_min} and {self.u_max}")
        Q, S, R = (weight_matrix(name, getattr(self, name)) for name in ("Q", "S", "R"))
        if S.shape != Q.shape:
            raise ValueError(f"S must have the shape of Q {Q.shape}, got {S.shape}")
        if R.shape != (nu, nu):
            raise ValueError(f"R must be {nu}×{nu} (one per input), got {R.shape}")
        for name in ("Q", "S", "R"):
            object.__setattr__(self, name, _freeze(getattr(self, name)))

    def weights(self) -> tuple[Array, Array, Array]:
        """(Q, S, R) as full matrices."""
        return weight_matrix("Q", self.Q), weight_matrix("S", self.S), weight_matrix("R", self.R)


# ----------------------------------------------------------------------------------------------------------
# Controller


TUNED_MPC: dict[str, tuple[float, float, float]] = {
    "Q": (0.1599, 2.0, 0.2621),
    "S": (8.088, 7.393, 0.9987),
    "R": (0.1583, 0.08313, 0.0344),
}
"""The product's LPV-MPC weights (diagonals), chosen by scripts/tune.py on the tuning scenarios with the same
budget as the PID's gains (docs/evaluation.md); the paper's Table 1 values are MpcSettings' own defaults and the
scenario paper_table1."""

PRODUCT_MPC: dict[str, Any] = {**TUNED_MPC, "horizon": 10, "preview": True}
"""What the product flies besides the vehicle's limits (autopilot.control.factory.mpc_settings, the parameter
table's defaults): the tuned weights, the horizon and reference preview (docs/evaluation.md, the measurements
they were chosen by)."""


@dataclass(slots=True)
class MpcOutput:
    """One controller tick. ``u``/``du`` are what to apply: finite, within u_min/u_max and |Δu| ≤ Δu_max."""

    u: Array
    """Command u_k = u_{k-1} + Δu_k (eq. 24), plant units."""
    du: Array
    """Applied increment Δu_k."""
    status: SolveStatus
    """QP status (FAILED also for a non-finite solution)."""
    fallback: bool
    """True when the fresh solution was not applied (failure or overrun)."""
    overrun: bool
    """True when the solve took longer than MpcSettings.deadline_us."""
    iterations: int
    """QP iterations of the last solve."""
    cost: float
    """J of eq. 21 at the solved plan (NaN if the solver gave none)."""
    active_constraints: int
    """Box and cumulative rows of eq. 32 at a bound in the solved plan."""
    build_us: float
    """Wall time of scheduling and condensing (µs)."""
    solve_us: float
    """Wall time of the QP solve(s) (µs)."""
    plan: Array | None = field(default=None)
    """Copy of the plan Δu_{k..k+N-1} (N,m) now held, when step(..., with_plan=True)."""


def make_solver(settings: MpcSettings, nu: int) -> QpSolver:
    """The condensed QP backend named by settings.backend, sized for nu inputs over the horizon (RICCATI, which
    solves the stage-wise problem instead: GI, the condensed solver a wrapped RICCATI controller runs)."""
    N = settings.horizon
    backend = resolve_backend(settings.backend, N)
    if backend is Backend.OSQP:
        return OsqpSolver(nu, N, eps_abs=settings.osqp_eps, eps_rel=settings.osqp_eps, max_iter=settings.osqp_max_iter)
    if backend is Backend.DAQP:
        return DaqpSolver(nu, N)
    if backend in (Backend.GI, Backend.RICCATI):
        return GiSolver(nu, N)
    return AnalyticSolver(nu, N)


class LpvMpc:
    """The LPV-MPC controller: schedule → condense → solve → apply Δu_k, with a bounded fallback.

    Counters: ``fallbacks`` (ticks that did not apply a fresh solution), ``failures`` (solves that failed,
    were inaccurate or non-finite), ``overruns`` (schedule + condense + solve beyond the deadline), ``clipped``
    (ticks whose command the final clip moved by more than 0.1 % of du_max: a constraint violation by the
    solution or, with the ANALYTIC backend, a saturation).

    With the GI backend and the REMUS model, a tick is one compiled call (control.tick; two with
    a deadline); its time is reported as ``solve_us`` (``build_us`` = 0). With RICCATI nothing is condensed:
    ``build_us`` is the schedule, ``solve_us`` the stage-wise solve.
    """

    def __init__(
        self,
        model: LpvModel,
        settings: MpcSettings,
        tracked: tuple[int, ...],
        solver: QpSolver | None = None,
    ) -> None:
        nx, nu, N = model.nx, model.nu, settings.horizon
        Q, S, R = settings.weights()
        if not tracked or len(set(tracked)) != len(tracked) or not all(0 <= t < nx for t in tracked):
            raise ValueError(f"tracked must be distinct state indices in [0, {nx}), got {tracked}")
        if Q.shape[0] != len(tracked):
            raise ValueError(f"Q and S must be {len(tracked)}×{len(tracked)} (one per tracked output)")
        if len(settings.u_min) != nu:
            raise ValueError(f"u_min, u_max, du_max and R must have {nu} entries (model inputs)")
        self.settings = settings
        self.tracked = tracked
        self._model = model
        self._solver = solver if solver is not None else make_solver(settings, nu)
        self.backend = backend = resolve_backend(settings.backend, N)
        """The backend this controller runs (settings.backend with AUTO resolved by the horizon)."""
        stagewise = solver is None and backend is Backend.RICCATI
        self._stagewise: StagewiseSolver | None = RiccatiSolver(nx, nu, N, tracked, Q, S, R) if stagewise else None
        self._gi_iter_limit = gi_iter_limit(N * nu)
        self._qp = CondensedQp(N, nx, nu, tracked, Q, S, R)
        nd, bias_rows = model.nd, tuple(model.bias_rows)
        if len(bias_rows) > nd or not all(0 <= i < nx for i in bias_rows):
            raise ValueError(f"bias_rows must be at most nd = {nd} state indices, got {bias_rows}")
        self._b = b = TickBuffers(N, nx, nu, self._qp, nd)
        compiled = solver is None and backend is Backend.GI
        self._compiled = bind_compiled_tick(model, b) if compiled else None
        self._nx, self._nu, self._nd = nx, nu, nd
        # Lumped-disturbance observer: the biases on bias_rows (the last entries of d), the one-tick-ahead
        # prediction of the state it compares with, and whether that prediction is valid.
        self._bias_rows = np.array(bias_rows, dtype=np.int64)
        self._bias = np.zeros(len(bias_rows))
        self._x_pred = np.zeros(nx)
        self._has_pred = False
        self._tracked = np.array(tracked, dtype=np.int64)
        self._r_eff = np.zeros_like(b.r)  # the stage-wise backend's reference, r − y_E
        self._x = b.x_aug[:nx]
        self._u_prev = b.x_aug[nx:]
        self._guess_flat = b.guess.reshape(-1)
        b.u_min[:], b.u_max[:], b.du_max[:] = settings.u_min, settings.u_max, settings.du_max
        b.ub_box[:] = np.tile(b.du_max, N)
        b.lb_box[:] = -b.ub_box
        self.fallbacks = 0
        self.failures = 0
        self.overruns = 0
        self.clipped = 0
        self.reset(np.clip(np.zeros(nu), b.u_min, b.u_max))

    def wrap_solver(self, wrap: Callable[[QpSolver], QpSolver]) -> None:
        """Replace the QP backend by ``wrap(backend)`` (fault injection, instrumentation). The tick then runs
        the generic path, so that every solve goes through the wrapper (a RICCATI controller then condenses
        and solves with the wrapped GI)."""
        self._solver = wrap(self._solver)
        self._compiled = None
        self._stagewise = None

    def wrap_stagewise(self, wrap: Callable[[StagewiseSolver], StagewiseSolver]) -> bool:
        """Replace a RICCATI controller's stage-wise solver by ``wrap(solver)`` (fault injection): unlike
        wrap_solver the tick keeps solving the stage-wise problem, at its own cost. False (nothing wrapped) for
        the other backends."""
        if self._stagewise is None:
            return False
        self._stagewise = wrap(self._stagewise)
        return True

    @property
    def nx(self) -> int:
        """The model's state dimension (what step takes)."""
        return self._nx

    @property
    def stagewise_rescues(self) -> int:
        """The RICCATI solver's rescued solves so far (RiccatiSolver.rescues; 0 for the other backends)."""
        return 0 if self._stagewise is None else self._stagewise.rescues

    @property
    def u_prev(self) -> Array:
        """u_{k-1}: the last applied command (a copy)."""
        return self._u_prev.copy()

    @property
    def bias(self) -> Array:
        """The observer's estimate of the biases on the model's bias_rows (a copy; zeros when it is off)."""
        return self._bias.copy()

    def reset(self, u_prev: Array) -> None:
        """Bumpless transfer: take over from the last applied command (clipped into the limits); clear the plan."""
        u = np.asarray(u_prev, dtype=np.float64)
        if u.shape != (self._nu,) or not np.all(np.isfinite(u)):
            raise ValueError(f"u_prev must be {self._nu} finite values, got {u_prev!r}")
        self._u_prev[:] = np.clip(u, self._b.u_min, self._b.u_max)
        self._b.plan[:] = 0.0
        self._b.ints[I_HAS_PLAN] = 0
        self._bias[:] = 0.0
        self._has_pred = False

    def step(self, x: Array, ref: Array, *, disturbance: Array | None = None, with_plan: bool = False) -> MpcOutput:
        """One tick from the state x (nx,) towards ref: (p,) held over the horizon or (N, p) r_{k+1..k+N}.

        ``disturbance``: d (nd,) for the model (for REMUS: the estimated ocean current and any biases the
        estimator knows), None = zeros; the observer's biases are added to its last entries."""
        b, s = self._b, self.settings
        self._x[:] = x
        b.r[:] = ref
        if disturbance is None:
            b.dist[:] = 0.0
        else:
            b.dist[:] = disturbance
        if s.observer_tau_s is not None:
            if self._has_pred:
                observe_bias(self._x, self._x_pred, self._bias, self._bias_rows, s.dt_s / s.observer_tau_s, s.dt_s)
            b.dist[self._nd - self._bias.size :] += self._bias
        tick, deadline = self._compiled, s.deadline_us
        build_ns = 0
        if tick is not None:
            # The whole tick in one compiled call, finish included unless a deadline must be checked first.
            t0 = time.perf_counter_ns()
            tick(s.dt_s, s.schedule_iterations, self._gi_iter_limit, deadline is None)
            solve_ns = time.perf_counter_ns() - t0
            solved = b.ints[I_SOLVED] != 0
            inaccurate = b.ints[I_FLAG] == GI_INACCURATE
            status = SolveStatus.OK if solved else SolveStatus.INACCURATE if inaccurate else SolveStatus.FAILED
        else:
            status, solved, build_ns, solve_ns = self._solve_generic()
        overrun = deadline is not None and build_ns + solve_ns > 1e3 * deadline
        fallback = overrun or not solved
        if tick is None or deadline is not None:
            finish_tick(fallback, b.plans, self._u_prev, b.vec_nu, b.ints)
        self.failures += status is not SolveStatus.OK
        self.overruns += overrun
        self.fallbacks += fallback
        if s.observer_tau_s is not None:
            predict_next(b.Ad[0], b.Bd[0], b.Ed[0], self._x, b.u_out, self._x_pred)
            self._has_pred = True
        ints = b.ints.tolist()
        self.clipped += ints[I_CLIPPED]
        return MpcOutput(
            u=b.u_out.copy(),
            du=b.du_out.copy(),
            status=status,
            fallback=fallback,
            overrun=overrun,
            iterations=ints[I_ITERATIONS],
            cost=sum(b.floats.tolist()) if solved else math.nan,  # QP cost + c0
            active_constraints=ints[I_ACTIVE],
            build_us=build_ns * 1e-3,
            solve_us=solve_ns * 1e-3,
            plan=b.plan.copy() if with_plan else None,
        )

    def _solve_generic(self) -> tuple[SolveStatus, bool, int, int]:
        """Schedule, condense and solve with the settings' QP backend (a Python call per stage)."""
        s, qp, b, stagewise = self.settings, self._qp, self._b, self._stagewise
        prepare_tick(b.plans, self._u_prev, b.vec_nu, b.lb_cum, b.ub_cum)
        warm = self._guess_flat if b.ints[I_HAS_PLAN] else None
        build_ns = solve_ns = 0
        solved = False
        status = SolveStatus.FAILED
        for _ in range(s.schedule_iterations):
            t0 = time.perf_counter_ns()
            self._model.schedule(self._x, self._u_prev, b.guess, s.dt_s, b.dist, b.Ad, b.Bd, b.Ed)
            if stagewise is not None:  # its cost is J itself: no constant term
                b.floats[F_C0] = 0.0
                # The affine terms move the outputs by y_E whatever ΔU is (linear prediction): the stage-wise
                # problem without them, tracking r − y_E, is the same problem.
                affine_response(b.Ad, b.Ed, self._tracked, b.r, self._r_eff)
                t1 = time.perf_counter_ns()
                result = stagewise.solve(b.Ad, b.Bd, b.x_aug, self._r_eff, b.lb_box, b.ub_box, b.lb_cum, b.ub_cum, warm)
            else:
                b.floats[F_C0] = qp.build(b.Ad, b.Bd, b.Ed, b.x_aug, b.r)
                t1 = time.perf_counter_ns()
                result = self._solver.solve(qp.H, qp.f, b.lb_box, b.ub_box, b.lb_cum, b.ub_cum, warm)
            t2 = time.perf_counter_ns()
            build_ns += t1 - t0
            solve_ns += t2 - t1
            status = result.status
            if status is SolveStatus.OK and not all_finite(result.x):
                status = SolveStatus.FAILED
            b.ints[I_ITERATIONS], b.ints[I_ACTIVE] = result.iterations, result.active_constraints
            b.floats[F_COST] = result.cost
            solved = status is SolveStatus.OK
            if not solved:
                break
            self._guess_flat[:] = result.x  # re-schedule along this plan on the next pass
            warm = self._guess_flat
        return status, solved, build_ns, solve_ns


@njit(cache=True)
def affine_response(Ad: Array, Ed: Array, tracked: IntArray, r: Array, r_eff: Array) -> None:
    """r_eff = r − y_E, y_E the tracked outputs of x_{i+1} = Ad_i x_i + Ed_i from x_0 = 0: the part of the
    prediction that the affine terms add, which does not depend on the plan."""
    N, nx = Ed.shape
    xo, xn = np.zeros(nx), np.zeros(nx)
    for i in range(N):
        for a in range(nx):
            acc = Ed[i, a]
            for k in range(nx):
                acc += Ad[i, a, k] * xo[k]
            xn[a] = acc
        xo[:] = xn
        for c in range(tracked.size):
            r_eff[i, c] = r[i, c] - xo[tracked[c]]


@njit(cache=True)
def observe_bias(x: Array, x_pred: Array, bias: Array, rows: IntArray, alpha: float, dt: float) -> None:
    """One step of the lumped-disturbance observer: bias += alpha (x − x_pred)[rows] / dt, the part of the
    state's derivative that the model (with the bias it used) did not predict, filtered with gain alpha = dt/τ:
    a constant model error is matched exactly in steady state. Skipped when the residual is not finite."""
    for j in range(rows.size):
        if not math.isfinite(x[rows[j]] - x_pred[rows[j]]):
            return
    for j in range(rows.size):
        bias[j] += alpha * (x[rows[j]] - x_pred[rows[j]]) / dt


@njit(cache=True)
def predict_next(Ad0: Array, Bd0: Array, Ed0: Array, x: Array, u: Array, x_pred: Array) -> None:
    """x_pred = Ad_0 x + Bd_0 u + Ed_0: the model's next state under the command just applied (stage 0 of the
    schedule depends on x and the disturbance only, not on the plan)."""
    for a in range(x.size):
        acc = Ed0[a]
        for k in range(x.size):
            acc += Ad0[a, k] * x[k]
        for k in range(u.size):
            acc += Bd0[a, k] * u[k]
        x_pred[a] = acc
