"""The controller interface shared by LPV-MPC and PID, and the start-from-rest supervisor.

A controller takes the estimated 12-state x, the reference r = [u m/s, q rad/s, r rad/s] in force now, the
references known to take effect at the next ticks (the preview, r_{k+1..k+M}, or None: r held) and what the
estimator knows about the disturbances (:class:`Disturbance`: the ocean current, optionally lumped biases) once
per tick and returns a :class:`Tick`: the command to apply, always finite, within the actuator limits and within the
per-tick rate limits, plus what the tick did (for telemetry and logs). ``reset(u_prev)`` makes the next tick
start from the command last applied to the vehicle (bumpless transfer).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from autopilot.model.state import U

Array = NDArray[np.float64]


class Kind(enum.StrEnum):
    """The controller kinds (autopilot.control.factory.build_controller)."""

    LPV_MPC = "lpv-mpc"
    PID = "pid"
    NMPC = "nmpc"  # nonlinear MPC peer (CasADi/IPOPT, optional extra `bench`)


ENGAGE_SPEED_M_S = 0.5
"""default speed above which the main controller takes over from the start-up speed loop"""


class Mode(enum.IntEnum):
    """Which law produced a command (values match the dialect's REMUS_CONTROLLER enum)."""

    NONE = 0
    LPV_MPC = 1
    PID = 2
    STARTUP = 3
    NMPC = 4  # the CasADi/IPOPT comparison peer (autopilot.control.nmpc); needs REMUS_CONTROLLER_NMPC = 4


class Status(enum.IntEnum):
    """Solver outcome of a tick (values match REMUS_SOLVER_STATUS)."""

    OK = 0
    INACCURATE = 1
    FAILED = 2
    DEADLINE_OVERRUN = 3
    NOT_RUN = 4


@dataclass(slots=True)
class Disturbance:
    """What the estimator knows beyond the state, for a model-based controller to predict with.

    The lumped biases are what the model gets wrong (coefficient errors, a ballast error, a current the
    estimator has not separated out), as accelerations of the body velocities; a controller that is not given
    them estimates its own (LPV-MPC's observer) or has integral action (PID).
    """

    current_ned_m_s: Array
    """Ocean current (3,) in NED (m/s), constant in space."""
    bias: Array | None = None
    """Lumped body-acceleration biases (6,) on [du/dt dv/dt dw/dt dp/dt dq/dt dr/dt] (m/s², rad/s²), or None."""


@dataclass(slots=True)  # not frozen: a frozen dataclass's __init__ costs ~1 µs more, per tick
class Tick:
    u: Array  # applied command [stern rad, rudder rad, thrust N]
    mode: Mode
    status: Status = Status.NOT_RUN
    fallback: bool = False
    iterations: int = 0
    cost: float = 0.0
    active_constraints: int = 0
    build_us: float = 0.0
    solve_us: float = 0.0


class Solved(Protocol):
    """What a solver-backed controller's step reports (LpvMpc's MpcOutput, Nmpc's NmpcOutput)."""

    u: Array
    fallback: bool
    iterations: int
    cost: float
    active_constraints: int
    build_us: float
    solve_us: float


def solved_tick(out: Solved, mode: Mode, status: Status) -> Tick:
    """The Tick of a solver-backed controller's step: its output's command and figures under ``mode``/``status``."""
    return Tick(
        u=out.u,
        mode=mode,
        status=status,
        fallback=out.fallback,
        iterations=out.iterations,
        cost=out.cost,
        active_constraints=out.active_constraints,
        build_us=out.build_us,
        solve_us=out.solve_us,
    )


class Controller(Protocol):
    mode: Mode

    def reset(self, u_prev: Array) -> None: ...

    def step(
        self, x: Array, ref: Array, disturbance: Disturbance | None = None, preview: Array | None = None
    ) -> Tick: ...


def horizon_references(ref: Array, preview: Array | None, out: Array) -> Array:
    """Fill ``out`` (N, p) with r_{k+1..k+N} for a controller of horizon N: the preview's first N rows (M, p),
    its last row held beyond M; ``ref`` (p,) held over the whole horizon without a preview (or an empty one).
    Returns ``out``."""
    if preview is None or preview.shape[0] == 0:
        out[:] = ref
        return out
    m = min(out.shape[0], preview.shape[0])
    out[:m] = preview[:m]
    out[m:] = preview[m - 1]
    return out


@dataclass(frozen=True)
class Limits:
    """Actuator limits the controllers respect (same for MPC and PID)."""

    u_min: tuple[float, float, float]
    u_max: tuple[float, float, float]
    du_max: tuple[float, float, float]  # per tick

    def clip(self, u: Array, u_prev: Array) -> Array:
        """Rate-limit against u_prev, then clip to the absolute limits; non-finite entries hold u_prev."""
        lo, hi, d = np.asarray(self.u_min), np.asarray(self.u_max), np.asarray(self.du_max)
        safe = np.where(np.isfinite(u), u, u_prev)
        out: Array = np.clip(np.clip(safe, u_prev - d, u_prev + d), lo, hi)
        return out


class Supervisor:
    """Runs ``startup`` below the engage speed, ``main`` above it, with bumpless transfer both ways.

    The quasi-LPV model is singular at u = 0 and the fins have no authority at low speed, so the vehicle is
    brought up to speed by a speed loop with neutral fins; once u >= engage_speed the main controller is
    reset with the last applied command (u_{k-1}) and takes over. It hands back below disengage_speed.
    """

    def __init__(self, main: Controller, startup: Controller, engage_speed: float, disengage_speed: float) -> None:
        if not 0.0 < disengage_speed < engage_speed:
            raise ValueError("engage_speed: need 0 < disengage_speed < engage_speed")
        self.main, self.startup = main, startup
        self.engage_speed, self.disengage_speed = engage_speed, disengage_speed
        self._active: Controller = startup
        self._u_last = np.zeros(3)
        self.switches = 0

    @property
    def mode(self) -> Mode:
        return self._active.mode

    def reset(self, u_prev: Array) -> None:
        self._u_last = np.array(u_prev, dtype=float)
        self._active = self.startup
        self.startup.reset(self._u_last)

    def step(self, x: Array, ref: Array, disturbance: Disturbance | None = None, preview: Array | None = None) -> Tick:
        speed = float(x[U])
        want = self._active
        if self._active is self.startup and speed >= self.engage_speed:
            want = self.main
        elif self._active is self.main and speed < self.disengage_speed:
            want = self.startup
        if want is not self._active:
            want.reset(self._u_last)
            self._active = want
            self.switches += 1
        tick = self._active.step(x, ref, disturbance, preview)
        self._u_last = tick.u
        return tick
