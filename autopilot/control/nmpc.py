"""Nonlinear MPC peer of the LPV-MPC (issue 6): the same plant, cost, horizon and constraints, solved by IPOPT.

The REMUS 9-state dynamics are written symbolically in CasADi, term by term from :mod:`autopilot.model.dynamics`,
with the same disturbance d as the LPV model (:mod:`autopilot.model.lpv`: ocean current, lumped body-acceleration
biases; property-tested equal to ``dynamics.derivative[:9] + [b; 0]`` to 1e-10). It gets the same disturbance
information as the LPV-MPC: the estimator's current and biases, plus the same lumped-disturbance observer
(``MpcSettings.observer_tau_s``) on its own model's one-tick prediction error. The optimal
control problem is the one :class:`autopilot.control.mpc.LpvMpc` condenses, without the quasi-LPV approximation:

    min  ½ e_Nᵀ S e_N + ½ Σ_{i=1}^{N-1} e_iᵀ Q e_i + ½ Σ_{i=0}^{N-1} Δu_iᵀ R Δu_i          (paper eq. 21)
    s.t. x_{i+1} = x_i + T_s f(x_i, u_i)     (forward Euler, the LPV-MPC's model step, eq. 18)
         u_i = u_{i-1} + Δu_i,  |Δu_i| ≤ Δu_max,  u_min ≤ u_i ≤ u_max,   x_0 = x_k, u_{-1} = u_{k-1}

with e_i = r_i − [u q r](x_i), r_i the reference of stage i (held over the horizon, or the caller's preview
when ``MpcSettings.preview``, as the LPV-MPC). Multiple shooting: the decision vector is
w = [u_0, x_1, u_1, x_2, …, u_{N-1}, x_N] (inputs absolute, increments as linear constraints), warm-started from
the previous solution shifted one stage (primal and dual).

With ``MpcSettings.thrust_lag`` (and a vehicle file with a thrust time constant) it predicts the thrust lag as
the LPV-MPC does (``RemusLpv(..., thrust_lag=True)``): x_i gets a 10th state, the actual thrust T, stepped as the
actuator model steps it, T_{i+1} = T_i + α (X_prop,i − T_i) with α = 1 − exp(−T_s/τ), and the Euler step is
driven by T_{i+1} (the thrust the plant holds over the step); the controller keeps T_k from the commands it
sent (``ActuatorModel.step``), as ``MpcController`` does, and hands it to the problem with x_k.

CasADi is imported by this module only: it is the optional ``bench`` extra (``pip install .[bench]``), used to
compare against, not by the flight controller.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from autopilot.control.base import Disturbance, Mode, Status, Tick, horizon_references, solved_tick
from autopilot.control.factory import disturbance_vector
from autopilot.control.mpc import MpcSettings
from autopilot.model.actuators import ActuatorModel
from autopilot.model.dynamics import mass_matrix_inv
from autopilot.model.forces import body_forces, current_in_body, param_tuple
from autopilot.model.lpv import BIAS, BIAS_ROWS, ND
from autopilot.model.state import NX_LPV, TRACKED
from autopilot.model.vehicle import Vehicle

Array = NDArray[np.float64]

NU = 3

# IPOPT return statuses accepted as a (possibly loose) solution.
_OK = {"Solve_Succeeded"}
_INACCURATE = {"Solved_To_Acceptable_Level", "Maximum_Iterations_Exceeded", "Maximum_CpuTime_Exceeded"}


def casadi_dynamics(vehicle: Vehicle) -> ca.Function:
    """CasADi function f(x (9), U (3), d (lpv.ND)) -> dx/dt (9): ``dynamics.derivative(x, U, vehicle, d[0:3])[:9]``
    plus the biases d[3:9] on the body accelerations.

    The force terms are :func:`autopilot.model.forces.body_forces`, the plant's own source, evaluated on CasADi
    symbols; M^-1 is the same cached numeric matrix.
    """
    x = ca.SX.sym("x", NX_LPV)
    U = ca.SX.sym("U", NU)
    d = ca.SX.sym("d", ND)
    u, v, w, p, q, r, phi, theta, psi = (x[i] for i in range(9))
    cf, sf, ct, st = ca.cos(phi), ca.sin(phi), ca.cos(theta), ca.sin(theta)
    k = list(param_tuple(vehicle))
    # Relative velocity nu_r = nu - J1^T v_c (irrotational current).
    uc, vc, wc = current_in_body(cf, sf, ct, st, ca.cos(psi), ca.sin(psi), d[0], d[1], d[2])
    tau = ca.vertcat(
        *body_forces(k, (u, v, w, p, q, r), (u - uc, v - vc, w - wc), (cf, sf, ct, st), (U[0], U[1], U[2]))
    )
    nu_dot = ca.DM(np.asarray(mass_matrix_inv(vehicle))) @ tau + d[BIAS.start : BIAS.stop]
    # Euler-angle rates J2 [p q r] (Fossen eq. 2.28).
    tt = ca.tan(theta)
    eta_dot = ca.vertcat(p + sf * tt * q + cf * tt * r, cf * q - sf * r, sf / ct * q + cf / ct * r)
    return ca.Function("remus_f", [x, U, d], [ca.vertcat(nu_dot, eta_dot)], ["x", "U", "d"], ["x_dot"])


@dataclass(frozen=True, kw_only=True)
class NmpcOptions:
    """IPOPT options of the NMPC (everything else comes from MpcSettings, shared with the LPV-MPC)."""

    max_iter: int = 50
    """IPOPT iteration cap per tick; beyond it the iterate is applied if finite and flagged INACCURATE."""
    tol: float = 1e-6
    """IPOPT convergence tolerance."""
    linear_solver: str = "mumps"
    """IPOPT linear solver."""


@dataclass
class NmpcOutput:
    """One NMPC tick: ``u`` is finite, within u_min/u_max and |u − u_{k-1}| ≤ Δu_max."""

    u: Array
    status: Status
    fallback: bool
    iterations: int
    cost: float
    solve_us: float
    active_constraints: int = 0
    """Not counted: IPOPT is an interior-point method."""
    build_us: float = 0.0
    """Inside solve_us: CasADi builds and solves in one call."""


class Nmpc:
    """Nonlinear MPC (multiple shooting, IPOPT) on the same problem as :class:`autopilot.control.mpc.LpvMpc`."""

    def __init__(self, vehicle: Vehicle, settings: MpcSettings, options: NmpcOptions | None = None) -> None:
        if len(settings.u_min) != NU:
            raise ValueError(f"the REMUS NMPC has {NU} inputs, settings have {len(settings.u_min)}")
        self.settings = settings
        self.options = options if options is not None else NmpcOptions()
        self.actuators = ActuatorModel.of(vehicle)
        lag = settings.thrust_lag and self.actuators.thrust_time_constant_s > 0.0
        self.nx = NX_LPV + 1 if lag else NX_LPV
        """Prediction state: the 9 LPV states, plus the actual thrust (N) with the thrust lag (as RemusLpv)."""
        N, dt, nx = settings.horizon, settings.dt_s, self.nx
        Q, S, R = (ca.DM(M) for M in settings.weights())
        self._f = casadi_dynamics(vehicle)
        step = self.model_step = self._model_step(self.actuators.thrust_gain(dt) if lag else None)
        w = ca.SX.sym("w", N * (NU + nx))
        p = len(TRACKED)
        par = ca.SX.sym("par", nx + NU + N * p + ND)  # x_k, u_{k-1}, references r_{k+1..k+N}, disturbance
        n_ref = nx + NU + N * p
        x_k, u_prev, refs, dist = par[:nx], par[nx : nx + NU], par[nx + NU : n_ref], par[n_ref:]
        x_i, u_last = x_k, u_prev
        cost = ca.SX(0.0)
        g = []
        for i in range(N):
            base = i * (NU + nx)
            u_i, x_next = w[base : base + NU], w[base + NU : base + NU + nx]
            du = u_i - u_last
            cost += 0.5 * ca.dot(du, R @ du)
            g += [step(x_i, u_i, dist) - x_next, du]  # shooting gap (Euler), increment
            e = refs[i * p : (i + 1) * p] - ca.vertcat(*(x_next[t] for t in TRACKED))
            cost += 0.5 * ca.dot(e, (S if i == N - 1 else Q) @ e)
            x_i, u_last = x_next, u_i
        nlp: dict[str, Any] = {"x": w, "p": par, "f": cost, "g": ca.vertcat(*g)}
        opts: dict[str, Any] = {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.warm_start_init_point": "yes",
            "ipopt.max_iter": self.options.max_iter,
            "ipopt.tol": self.options.tol,
            "ipopt.linear_solver": self.options.linear_solver,
        }
        self._solver = ca.nlpsol("nmpc", "ipopt", nlp, opts)
        # Bounds: inputs absolute, states free; gaps = 0, increments within ±Δu_max.
        inf = np.full(nx, np.inf)
        self._lbw = np.tile(np.concatenate([settings.u_min, -inf]), N)
        self._ubw = np.tile(np.concatenate([settings.u_max, inf]), N)
        dmax = np.asarray(settings.du_max)
        self._lbg = np.tile(np.concatenate([np.zeros(nx), -dmax]), N)
        self._ubg = np.tile(np.concatenate([np.zeros(nx), dmax]), N)
        self._u_min, self._u_max, self._du_max = np.asarray(settings.u_min), np.asarray(settings.u_max), dmax
        self._stage = NU + nx
        self._w = np.zeros(N * self._stage)
        self._lam_w = np.zeros_like(self._w)
        self._lam_g = np.zeros(N * (nx + NU))
        self._has_plan = False
        self._u_prev = np.zeros(NU)
        self._actual = np.zeros(NU)  # the actuator model's positions under the commands sent (thrust lag)
        self._x = np.zeros(nx)
        # The LPV-MPC's lumped-disturbance observer (autopilot.control.mpc.observe_bias) on this model.
        self._bias = np.zeros(len(BIAS_ROWS))
        self._x_pred: Array | None = None
        self.failures = 0
        self.fallbacks = 0

    def _model_step(self, alpha: float | None) -> ca.Function:
        """The prediction's one step x_{i+1} = step(x_i, u_i, d): forward Euler of ``casadi_dynamics`` (eq. 18);
        with the thrust lag (``alpha``, the actuator model's thrust gain) x has the actual thrust as a 10th state,
        stepped first, and the Euler step is driven by the stepped thrust."""
        dt, nx = self.settings.dt_s, self.nx
        x, U, d = ca.SX.sym("x", nx), ca.SX.sym("U", NU), ca.SX.sym("d", ND)
        if alpha is None:
            out = x + dt * self._f(x, U, d)
        else:
            thrust = x[NX_LPV] + alpha * (U[2] - x[NX_LPV])
            x9 = x[:NX_LPV]
            out = ca.vertcat(x9 + dt * self._f(x9, ca.vertcat(U[0], U[1], thrust), d), thrust)
        return ca.Function("remus_step", [x, U, d], [out], ["x", "U", "d"], ["x_next"])

    @property
    def bias(self) -> Array:
        """The observer's bias estimate (6,) (a copy)."""
        return self._bias.copy()

    @property
    def actual_thrust_n(self) -> float:
        """The thrust the actuator model reaches under the commands sent so far (N): the next tick's x_k[9]."""
        return float(self._actual[2])

    def reset(self, u_prev: Array) -> None:
        """Bumpless transfer from the last applied command (clipped into the limits); drop the warm start."""
        u = np.asarray(u_prev, dtype=np.float64)
        if u.shape != (NU,) or not np.all(np.isfinite(u)):
            raise ValueError(f"u_prev must be {NU} finite values, got {u_prev!r}")
        self._u_prev = np.clip(u, self._u_min, self._u_max)
        self._actual = self._u_prev.copy()  # a hand-over starts from a settled thrust (as MpcController)
        self._has_plan = False
        self._bias[:] = 0.0
        self._x_pred = None

    def _initial_guess(self, x: Array) -> None:
        """Cold start: hold the last command and the current state over the horizon; zero multipliers."""
        stages = self._w.reshape(-1, self._stage)
        stages[:, :NU] = self._u_prev
        stages[:, NU:] = x
        self._lam_w[:] = 0.0
        self._lam_g[:] = 0.0

    def _shift(self) -> None:
        """Warm start: the last solution (primal and dual) one stage on, the last stage repeated."""
        for arr, width in ((self._w, self._stage), (self._lam_w, self._stage), (self._lam_g, self._stage)):
            stages = arr.reshape(-1, width)
            stages[:-1] = stages[1:].copy()

    def step(self, x: Array, ref: Array, disturbance: Array | None = None) -> NmpcOutput:
        """One tick from the state x (≥ 9 entries) towards ref: (3,) [u m/s, q rad/s, r rad/s] held over the
        horizon or (N, 3) r_{k+1..k+N}; ``disturbance``: d (lpv.ND,) as for the LPV-MPC (None = zeros), the
        observer's biases added. With the thrust lag the 10th prediction state is the actual thrust the
        controller keeps (``actual_thrust_n``)."""
        xm = self._x
        xm[:NX_LPV] = x[:NX_LPV]
        if self.nx > NX_LPV:
            xm[NX_LPV] = self._actual[2]
        d = np.zeros(ND) if disturbance is None else np.array(disturbance, dtype=np.float64)
        tau = self.settings.observer_tau_s
        if tau is not None:
            if self._x_pred is not None:
                resid = (xm - self._x_pred)[list(BIAS_ROWS)] / self.settings.dt_s
                if np.all(np.isfinite(resid)):
                    self._bias += self.settings.dt_s / tau * resid
            d[BIAS] += self._bias
        if self._has_plan:
            self._shift()
        else:
            self._initial_guess(xm)
        refs = np.broadcast_to(np.asarray(ref, dtype=np.float64), (self.settings.horizon, len(TRACKED)))
        par = np.concatenate([xm, self._u_prev, refs.reshape(-1), d])
        t0 = time.perf_counter_ns()
        sol = self._solver(
            x0=self._w,
            p=par,
            lbx=self._lbw,
            ubx=self._ubw,
            lbg=self._lbg,
            ubg=self._ubg,
            lam_x0=self._lam_w,
            lam_g0=self._lam_g,
        )
        solve_us = (time.perf_counter_ns() - t0) * 1e-3
        stats = self._solver.stats()
        w_opt = np.asarray(sol["x"]).reshape(-1)
        finite = bool(np.all(np.isfinite(w_opt)))
        rs = str(stats.get("return_status", ""))
        status = Status.OK if rs in _OK else Status.INACCURATE if rs in _INACCURATE else Status.FAILED
        if not finite:
            status = Status.FAILED
        fallback = status is Status.FAILED
        if fallback:
            self.failures += 1
            self.fallbacks += 1
            want = self._u_prev.copy()  # hold the last command
            self._has_plan = False
            cost = math.nan
        else:
            self._w[:] = w_opt
            self._lam_w[:] = np.asarray(sol["lam_x"]).reshape(-1)
            self._lam_g[:] = np.asarray(sol["lam_g"]).reshape(-1)
            self._has_plan = True
            want = w_opt[:NU]
            cost = float(sol["f"])
        # The last line of defence, as LpvMpc's: rate limit, then absolute limits.
        u = np.clip(np.clip(want, self._u_prev - self._du_max, self._u_prev + self._du_max), self._u_min, self._u_max)
        self._u_prev = u.copy()
        if tau is not None:
            self._x_pred = np.asarray(self.model_step(xm, u, d)).reshape(-1)
        self._actual = self.actuators.step(self._actual, u, self.settings.dt_s)
        return NmpcOutput(
            u=u,
            status=status,
            fallback=fallback,
            iterations=int(stats.get("iter_count", 0)),
            cost=cost,
            solve_us=solve_us,
        )


class NmpcController:
    """Nmpc behind the Controller interface (mode NMPC)."""

    mode = Mode.NMPC

    def __init__(self, nmpc: Nmpc) -> None:
        self.nmpc = nmpc
        self._refs = np.zeros((nmpc.settings.horizon, len(TRACKED)))

    def reset(self, u_prev: Array) -> None:
        self.nmpc.reset(u_prev)

    def step(self, x: Array, ref: Array, disturbance: Disturbance | None = None, preview: Array | None = None) -> Tick:
        refs = horizon_references(ref, preview if self.nmpc.settings.preview else None, self._refs)
        out = self.nmpc.step(x, refs, disturbance_vector(disturbance, np.zeros(ND)))
        return solved_tick(out, Mode.NMPC, out.status)
