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
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import scipy.linalg
from numba import njit
from numpy.typing import NDArray

from autopilot.qp import AnalyticSolver, DaqpSolver, OsqpSolver, QpSolver, SolveStatus

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]
WeightSpec = Sequence[float] | Sequence[Sequence[float]]

# A final clip that moves the command by more than this fraction of du_max counts as a constraint violation;
# smaller moves are within the QP solver's own tolerance.
_CLIP_FRACTION = 1e-3


class LpvModel(Protocol):
    """A quasi-LPV plant x_{k+1} = Ad(ρ_k) x_k + Bd(ρ_k) u_k whose scheduling ρ comes from its own prediction."""

    @property
    def nx(self) -> int: ...

    @property
    def nu(self) -> int: ...

    def schedule(self, x0: Array, u_prev: Array, du_plan: Array, dt: float, Ad: Array, Bd: Array) -> None:
        """Fill Ad (N,nx,nx), Bd (N,nx,nu) in place with the forward-Euler discretised model (Ad = I + A dt,
        Bd = B dt, paper eq. 18) evaluated along the scheduling trajectory obtained by propagating x0 with
        inputs u_prev + cumsum(du_plan) through the model itself. Stage i uses the state predicted for k+i."""
        ...


class Backend(enum.Enum):
    """QP backend of the controller."""

    OSQP = "osqp"
    DAQP = "daqp"
    ANALYTIC = "analytic"  # unconstrained eq. 31; the applied command is then clipped to the limits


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
    backend: Backend = Backend.DAQP
    """QP backend. DAQP is the default: exact on active constraints and fast for these small dense QPs."""
    schedule_iterations: int = 1
    """Schedule/solve passes per tick; 1 = the paper (schedule from the previous plan shifted), more passes
    re-schedule along the plan just solved before accepting it."""
    deadline_us: float | None = None
    """Solve wall-time budget (µs); a slower solve is treated as an overrun and the fallback is applied."""
    osqp_eps: float = 1e-5
    """OSQP absolute and relative tolerance."""
    osqp_max_iter: int = 200
    """OSQP iteration cap (ADMM needs hundreds on heavily saturated problems; then the fallback applies)."""

    def __post_init__(self) -> None:
        if self.dt_s <= 0.0 or not math.isfinite(self.dt_s):
            raise ValueError(f"dt_s must be positive, got {self.dt_s}")
        if self.horizon < 1:
            raise ValueError(f"horizon must be at least 1, got {self.horizon}")
        if self.schedule_iterations < 1:
            raise ValueError(f"schedule_iterations must be at least 1, got {self.schedule_iterations}")
        if self.deadline_us is not None and not self.deadline_us > 0.0:
            raise ValueError(f"deadline_us must be positive or None, got {self.deadline_us}")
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
# Condensing (eqs. 27-30)


def augmented(Ad: Array, Bd: Array) -> tuple[Array, Array]:
    """Ã = [[Ad, Bd], [0, I]], B̃ = [Bd; I] of one stage (eq. 22)."""
    nx, nu = Bd.shape
    At = np.block([[Ad, Bd], [np.zeros((nu, nx)), np.eye(nu)]])
    return At, np.vstack([Bd, np.eye(nu)])


@dataclass
class Condensed:
    """The condensed problem: projected prediction Y = Φ x̃_k + Γ ΔU and the QP ½ΔUᵀHΔU + fᵀΔU + c0 = J."""

    Phi: Array
    """Φ (Np×(nx+m)): free response of the tracked outputs y_{k+1..k+N}."""
    Gamma: Array
    """Γ (Np×Nm): forced response, block lower triangular."""
    H: Array
    """H = Γᵀ Q̄ Γ + R̄ (Nm×Nm), eq. 30."""
    f: Array
    """f = Γᵀ Q̄ (Φ x̃_k − r_G) (Nm), eq. 30."""
    c0: float
    """½ (Φ x̃_k − r_G)ᵀ Q̄ (Φ x̃_k − r_G): the cost of ΔU = 0, so that J(ΔU) = ½ΔUᵀHΔU + fᵀΔU + c0."""


def condense_reference(
    Ad: Array, Bd: Array, tracked: Sequence[int], Q: Array, S: Array, R: Array, x_aug: Array, r: Array
) -> Condensed:
    """Plain-numpy condensing, literally eq. 28 (explicit Â, B̂) then eq. 30: the reference for the kernel.

    Ad (N,nx,nx), Bd (N,nx,m), x_aug = x̃_k (nx+m), r = r_{k+1..k+N} (N,p).
    """
    N, nx, nu = Bd.shape
    nt = nx + nu
    stages = [augmented(Ad[i], Bd[i]) for i in range(N)]
    A_hat = np.zeros((N, nt, nt))
    B_hat = np.zeros((N, nt, N, nu))
    product = np.eye(nt)
    for i in range(N):
        product = stages[i][0] @ product  # Ã_{k+i}…Ã_{k+1}Ã_k
        A_hat[i] = product
        for j in range(i + 1):
            block = stages[j][1]
            for l in range(j + 1, i + 1):
                block = stages[l][0] @ block  # Ã_{k+i}…Ã_{k+j+1} B̃_{k+j}
            B_hat[i, :, j, :] = block
    C_tilde = np.zeros((len(tracked), nt))
    C_tilde[np.arange(len(tracked)), list(tracked)] = 1.0
    C_bar = np.kron(np.eye(N), C_tilde).astype(np.float64)
    Phi = C_bar @ A_hat.reshape(N * nt, nt)
    Gamma = C_bar @ B_hat.reshape(N * nt, N * nu)
    Q_bar = scipy.linalg.block_diag(*([Q] * (N - 1) + [S]))
    R_bar = np.kron(np.eye(N), R)
    e_free = Phi @ x_aug - r.reshape(-1)
    return Condensed(
        Phi=Phi,
        Gamma=Gamma,
        H=Gamma.T @ Q_bar @ Gamma + R_bar,
        f=Gamma.T @ Q_bar @ e_free,
        c0=0.5 * float(e_free @ Q_bar @ e_free),
    )


# No reassociation: with it LLVM vectorises the sums with a loop peel that depends on the arrays' alignment,
# so the same inputs gave results differing in the last bit between processes (campaign executors, lockstep
# reruns). Contraction (FMA) is deterministic. No-NaN/no-inf flags stay off so bad data propagates.
@njit(cache=True, fastmath={"contract"})
def _condense_kernel(
    Ad: Array,
    Bd: Array,
    tracked: IntArray,
    Q_stage: Array,
    R: Array,
    x_aug: Array,
    r: Array,
    Phi: Array,
    Gamma: Array,
    H: Array,
    f: Array,
    Z: Array,
    QG: Array,
    e: Array,
) -> float:
    """Fill Φ, Γ, H, f in place (eqs. 27-30) and return c0; Z (2,nx,nx+Nm), QG (Np,Nm), e (N,p) are scratch.

    Forward recursion on the x-rows of the products in Â and B̂ (eq. 28), Z_i = [Ad_i…Ad_0 | G_i0 … G_ii]:
        Z_i = Ad_i Z_{i-1} + [0 | Bd_i … Bd_i],  G_ii = Bd_i,
    because Ã_{k+i}[G; I] = [Ad_i G + Bd_i; I] (eq. 22). Then Φ_i = C̃ Ã_{k+i}…Ã_k = [C Ad_i…Ad_0, C G_i0]
    and Γ_ij = C G_ij. O(N²) stage products, no matrix powers; inner loops run along contiguous rows.
    """
    N, nx, nu = Bd.shape
    p = tracked.shape[0]
    m = N * nu
    Z[0, :, :] = 0.0
    for k in range(nx):
        Z[0, k, k] = 1.0
    Gamma[:, :] = 0.0
    for i in range(N):
        Zo, Zn = Z[i % 2], Z[(i + 1) % 2]
        width = nx + i * nu  # the columns of Z_{i-1} in use
        for row in range(nx):
            Zn[row, :width] = 0.0
            for k in range(nx):
                a = Ad[i, row, k]
                if a != 0.0:  # Ad is sparse in its kinematic rows and yaw column
                    for q in range(width):
                        Zn[row, q] += a * Zo[k, q]
            for j in range(i + 1):
                for b in range(nu):
                    q = nx + j * nu + b
                    Zn[row, q] = Zn[row, q] + Bd[i, row, b] if j < i else Bd[i, row, b]
        for c in range(p):
            src, dst = Zn[tracked[c]], i * p + c
            Phi[dst, :nx] = src[:nx]
            Phi[dst, nx:] = src[nx : nx + nu]
            Gamma[dst, : (i + 1) * nu] = src[nx : nx + (i + 1) * nu]
    # Free-response error e_i = Φ_i x̃ − r_i, c0 = ½ Σ e_iᵀ Q_i e_i and QG = Q̄ Γ (Q_stage: Q, …, Q, S).
    c0 = 0.0
    for i in range(N):
        width = (i + 1) * nu  # Γ_ij = 0 for j > i
        for c in range(p):
            s = -r[i, c]
            for k in range(nx + nu):
                s += Phi[i * p + c, k] * x_aug[k]
            e[i, c] = s
        for c in range(p):
            row = i * p + c
            QG[row, :width] = 0.0
            for d in range(p):
                c0 += 0.5 * e[i, c] * Q_stage[i, c, d] * e[i, d]
                w = Q_stage[i, c, d]
                for q in range(width):
                    QG[row, q] += w * Gamma[i * p + d, q]
    # H = Γᵀ Q̄ Γ + R̄ (eq. 30) as a sum of row outer products, upper triangle first; f = (Q̄Γ)ᵀ e.
    H[:, :] = 0.0
    f[:] = 0.0
    for row in range(N * p):
        width = (row // p + 1) * nu
        for q1 in range(width):
            g = Gamma[row, q1]
            for q2 in range(q1, width):
                H[q1, q2] += g * QG[row, q2]
            f[q1] += QG[row, q1] * e[row // p, row % p]
    for q1 in range(m):
        for q2 in range(q1):
            H[q1, q2] = H[q2, q1]
    for j in range(N):
        H[j * nu : (j + 1) * nu, j * nu : (j + 1) * nu] += R
    return c0


class CondensedQp:
    """Preallocated buffers Φ, Γ, H, f of eq. 30, filled each tick by the compiled kernel (no allocation)."""

    def __init__(self, horizon: int, nx: int, nu: int, tracked: Sequence[int], Q: Array, S: Array, R: Array) -> None:
        N, p = horizon, len(tracked)
        self.Phi = np.zeros((N * p, nx + nu))
        self.Gamma = np.zeros((N * p, N * nu))
        self.H = np.zeros((N * nu, N * nu))
        self.f = np.zeros(N * nu)
        self._tracked = np.array(tracked, dtype=np.int64)
        self._Q_stage = np.array([Q] * (N - 1) + [S], dtype=np.float64)
        self._R = np.array(R, dtype=np.float64)
        self._Z = np.zeros((2, nx, nx + N * nu))
        self._QG = np.zeros((N * p, N * nu))
        self._e = np.zeros((N, p))

    def build(self, Ad: Array, Bd: Array, x_aug: Array, r: Array) -> float:
        """Fill Φ, Γ, H, f for stages Ad (N,nx,nx), Bd (N,nx,m), x̃_k and r (N,p); return c0 (see Condensed)."""
        return float(
            _condense_kernel(
                Ad,
                Bd,
                self._tracked,
                self._Q_stage,
                self._R,
                x_aug,
                r,
                self.Phi,
                self.Gamma,
                self.H,
                self.f,
                self._Z,
                self._QG,
                self._e,
            )
        )


# ----------------------------------------------------------------------------------------------------------
# Controller


@dataclass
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
    """The QP backend named by settings.backend, sized for nu inputs over the horizon."""
    N = settings.horizon
    if settings.backend is Backend.OSQP:
        return OsqpSolver(nu, N, eps_abs=settings.osqp_eps, eps_rel=settings.osqp_eps, max_iter=settings.osqp_max_iter)
    if settings.backend is Backend.DAQP:
        return DaqpSolver(nu, N)
    return AnalyticSolver(nu, N)


class LpvMpc:
    """The LPV-MPC controller: schedule → condense → solve → apply Δu_k, with a bounded fallback.

    Counters: ``fallbacks`` (ticks that did not apply a fresh solution), ``failures`` (solves that failed,
    were inaccurate or non-finite), ``overruns`` (solves beyond the deadline), ``clipped`` (ticks whose
    command the final clip moved by more than 0.1 % of du_max: a constraint violation by the solution or, with
    the ANALYTIC backend, a saturation).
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
        self._qp = CondensedQp(N, nx, nu, tracked, Q, S, R)
        self._nx, self._nu = nx, nu
        self._Ad = np.zeros((N, nx, nx))
        self._Bd = np.zeros((N, nx, nu))
        self._x_aug = np.zeros(nx + nu)  # x̃_k = [x_k; u_{k-1}] (eq. 22)
        self._x = self._x_aug[:nx]
        self._u_prev = self._x_aug[nx:]
        self._r = np.zeros((N, len(tracked)))
        self._u_min = np.array(settings.u_min)
        self._u_max = np.array(settings.u_max)
        self._du_max = np.array(settings.du_max)
        self._ub_box = np.tile(self._du_max, N)
        self._lb_box = -self._ub_box
        self._lb_cum = np.zeros(N * nu)
        self._ub_cum = np.zeros(N * nu)
        self._plan = np.zeros((N, nu))  # ΔU of the last tick
        self._shifted = np.zeros((N, nu))  # that plan one stage on: the schedule, warm start and fallback
        self._guess = np.zeros((N, nu))  # the plan the model is scheduled along
        self._guess_flat = self._guess.reshape(-1)
        self._has_plan = False
        self.fallbacks = 0
        self.failures = 0
        self.overruns = 0
        self.clipped = 0
        self.reset(np.clip(np.zeros(nu), self._u_min, self._u_max))

    @property
    def u_prev(self) -> Array:
        """u_{k-1}: the last applied command (a copy)."""
        return self._u_prev.copy()

    def reset(self, u_prev: Array) -> None:
        """Bumpless transfer: take over from the last applied command (clipped into the limits); clear the plan."""
        u = np.asarray(u_prev, dtype=np.float64)
        if u.shape != (self._nu,) or not np.all(np.isfinite(u)):
            raise ValueError(f"u_prev must be {self._nu} finite values, got {u_prev!r}")
        self._u_prev[:] = np.clip(u, self._u_min, self._u_max)
        self._plan[:] = 0.0
        self._has_plan = False

    def step(self, x: Array, ref: Array, *, with_plan: bool = False) -> MpcOutput:
        """One tick from the state x (nx,) towards ref: (p,) held over the horizon or (N, p) r_{k+1..k+N}."""
        s, qp, guess = self.settings, self._qp, self._guess
        self._x[:] = x
        self._r[:] = ref
        _prepare_tick(
            self._plan, self._shifted, guess, self._u_prev, self._u_min, self._u_max, self._lb_cum, self._ub_cum
        )
        warm = self._guess_flat if self._has_plan else None
        build_ns = solve_ns = 0
        solved = failed = False
        c0 = math.nan
        for _ in range(s.schedule_iterations):
            t0 = time.perf_counter_ns()
            self._model.schedule(self._x, self._u_prev, guess, s.dt_s, self._Ad, self._Bd)
            c0 = qp.build(self._Ad, self._Bd, self._x_aug, self._r)
            t1 = time.perf_counter_ns()
            result = self._solver.solve(qp.H, qp.f, self._lb_box, self._ub_box, self._lb_cum, self._ub_cum, warm)
            t2 = time.perf_counter_ns()
            build_ns += t1 - t0
            solve_ns += t2 - t1
            failed = result.status is not SolveStatus.OK or not _all_finite(result.x)
            if failed:
                break
            self._guess_flat[:] = result.x  # re-schedule along this plan on the next pass
            warm = self._guess_flat
            solved = True
        overrun = s.deadline_us is not None and solve_ns > 1e3 * s.deadline_us
        fallback = overrun or not solved
        self.failures += failed
        self.overruns += overrun
        if not fallback:
            self._plan[:] = guess
            self._has_plan = True
        else:
            self.fallbacks += 1
            if self._has_plan and self._admissible(self._shifted[0]):
                self._plan[:] = self._shifted  # keep following the previous plan
            else:
                self._plan[:] = 0.0  # hold the last command
                self._has_plan = False
        u, du = np.empty(self._nu), np.empty(self._nu)
        if _apply_increment(self._plan[0], self._u_prev, self._u_min, self._u_max, self._du_max, u, du):
            self.clipped += 1
        return MpcOutput(
            u=u,
            du=du,
            status=SolveStatus.FAILED if failed and result.status is SolveStatus.OK else result.status,
            fallback=fallback,
            overrun=overrun,
            iterations=result.iterations,
            cost=result.cost + c0 if solved else math.nan,
            active_constraints=result.active_constraints,
            build_us=build_ns * 1e-3,
            solve_us=solve_ns * 1e-3,
            plan=self._plan.copy() if with_plan else None,
        )

    def _admissible(self, du: Array) -> bool:
        """Δu within the limits up to the clip tolerance (the final clip removes the rest)."""
        tol = _CLIP_FRACTION * self._du_max
        u = self._u_prev + du
        return bool(
            np.all(np.abs(du) <= self._du_max + tol)
            and np.all(u >= self._u_min - tol)
            and np.all(u <= self._u_max + tol)
        )


@njit(cache=True)
def _prepare_tick(
    plan: Array,
    shifted: Array,
    guess: Array,
    u_prev: Array,
    u_min: Array,
    u_max: Array,
    lb_cum: Array,
    ub_cum: Array,
) -> None:
    """shifted = guess = the last plan one stage on (last stage Δu = 0); the cumulative bounds of eq. 32."""
    N, nu = plan.shape
    for i in range(N):
        for b in range(nu):
            v = plan[i + 1, b] if i + 1 < N else 0.0
            shifted[i, b] = v
            guess[i, b] = v
            lb_cum[i * nu + b] = u_min[b] - u_prev[b]
            ub_cum[i * nu + b] = u_max[b] - u_prev[b]


@njit(cache=True)
def _all_finite(x: Array) -> bool:
    """No NaN or ±inf in x (a sum of finite entries can only overflow beyond ~1e308, also rejected)."""
    return bool(np.isfinite(np.sum(x)))


@njit(cache=True)
def _apply_increment(
    du: Array, u_prev: Array, u_min: Array, u_max: Array, du_max: Array, u: Array, du_out: Array
) -> bool:
    """The last line of defence, eq. 24 with clips: u = clip(u_{k-1} + clip(Δu, ±Δu_max), u_min, u_max),
    du_out = u − u_{k-1}, then u_{k-1} ← u. True when a clip moved the command by more than
    _CLIP_FRACTION·Δu_max (a constraint violation by the solution)."""
    violated = False
    for b in range(u.size):
        want = u_prev[b] + du[b]
        v = min(max(u_prev[b] + min(max(du[b], -du_max[b]), du_max[b]), u_min[b]), u_max[b])
        violated |= abs(v - want) > _CLIP_FRACTION * du_max[b]
        u[b] = v
        du_out[b] = v - u_prev[b]
        u_prev[b] = v
    return violated
