"""Building the product's controllers from settings: LPV-MPC or PID, each behind the start-up Supervisor."""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import Any

from autopilot.control.base import Array, Controller, Limits, Mode, Status, Supervisor, Tick
from autopilot.control.mpc import Backend, LpvMpc, MpcSettings
from autopilot.control.pid import Pid, PidGains, PidSettings
from autopilot.control.qp import SolveStatus
from autopilot.model.lpv import RemusLpv
from autopilot.model.state import TRACKED
from autopilot.model.vehicle import Vehicle


class Kind(enum.StrEnum):
    LPV_MPC = "lpv-mpc"
    PID = "pid"
    NMPC = "nmpc"  # nonlinear MPC peer (CasADi/IPOPT, optional extra `bench`)


ENGAGE_SPEED_M_S = 0.5
"""default speed above which the main controller takes over from the start-up speed loop"""

_STATUS = {SolveStatus.OK: Status.OK, SolveStatus.INACCURATE: Status.INACCURATE, SolveStatus.FAILED: Status.FAILED}


def limits_of(vehicle: Vehicle, du_max: tuple[float, float, float] | None = None) -> Limits:
    """Actuator limits from the vehicle file; per-tick increments default to the paper's (1.6 deg, 1.6 deg, 0.48 N)."""
    f = vehicle.limits.fin_max_rad
    d = du_max if du_max is not None else (math.radians(1.6), math.radians(1.6), 0.48)
    return Limits(u_min=(-f, -f, vehicle.limits.thrust_min_n), u_max=(f, f, vehicle.limits.thrust_max_n), du_max=d)


class MpcController:
    """LpvMpc behind the Controller interface."""

    mode = Mode.LPV_MPC

    def __init__(self, mpc: LpvMpc) -> None:
        self.mpc = mpc

    def reset(self, u_prev: Array) -> None:
        self.mpc.reset(u_prev)

    def step(self, x: Array, ref: Array) -> Tick:
        out = self.mpc.step(x[:9], ref)
        status = Status.DEADLINE_OVERRUN if out.overrun else _STATUS[out.status]
        return Tick(
            u=out.u,
            mode=Mode.LPV_MPC,
            status=status,
            fallback=out.fallback,
            iterations=out.iterations,
            cost=out.cost,
            active_constraints=out.active_constraints,
            build_us=out.build_us,
            solve_us=out.solve_us,
        )


TUNED_MPC: dict[str, tuple[float, float, float]] = {
    "Q": (0.1599, 2.0, 0.2621),
    "S": (8.088, 7.393, 0.9987),
    "R": (0.1583, 0.08313, 0.0344),
}
"""The product's LPV-MPC weights (diagonals), chosen by scripts/tune.py on the tuning scenarios with the same
budget as the PID's gains (docs/evaluation.md); the paper's Table 1 values are MpcSettings' own defaults and the
scenario paper_table1."""


def mpc_settings(vehicle: Vehicle, overrides: dict[str, Any] | None = None) -> MpcSettings:
    """MpcSettings with the vehicle's limits and the tuned weights TUNED_MPC, then ``overrides`` (field: value).

    ``backend`` may be given as a string ("auto", "gi", "riccati", "daqp", "osqp", "analytic"). Unknown keys
    raise ValueError.
    """
    lim = limits_of(vehicle)
    kw: dict[str, Any] = {"u_min": lim.u_min, "u_max": lim.u_max, **TUNED_MPC}
    names = {f.name for f in dataclasses.fields(MpcSettings)}
    for key, value in (overrides or {}).items():
        if key not in names:
            raise ValueError(f"unknown MPC setting {key!r} (known: {', '.join(sorted(names))})")
        if key == "backend" and isinstance(value, str):
            try:
                value = Backend[value.upper()]
            except KeyError as exc:
                raise ValueError(f"backend: unknown QP backend {value!r}") from exc
        kw[key] = tuple(value) if isinstance(value, list) else value
    return MpcSettings(**kw)


def pid_settings(overrides: dict[str, Any] | None = None) -> PidSettings:
    """PidSettings with overrides: ``{"q": {"kp": 2.0}, "dt_s": 0.01}``."""
    base = PidSettings()
    kw: dict[str, Any] = {}
    for key, value in (overrides or {}).items():
        if key in ("u", "q", "r") and isinstance(value, dict):
            kw[key] = dataclasses.replace(getattr(base, key), **value)
        elif key in {f.name for f in dataclasses.fields(PidSettings)}:
            kw[key] = value
        else:
            raise ValueError(f"unknown PID setting {key!r}")
    return dataclasses.replace(base, **kw)


def _nmpc_controller(vehicle: Vehicle, settings: MpcSettings) -> Controller:
    """The NMPC peer; CasADi is an optional extra, imported only here."""
    try:
        from autopilot.control.nmpc import Nmpc, NmpcController
    except ModuleNotFoundError as exc:
        if exc.name != "casadi":
            raise
        raise RuntimeError("the NMPC controller needs CasADi: pip install '.[bench]'") from exc
    return NmpcController(Nmpc(vehicle, settings))


def build_controller(
    kind: Kind,
    vehicle: Vehicle,
    overrides: dict[str, Any] | None = None,
    engage_speed: float = ENGAGE_SPEED_M_S,
) -> Supervisor:
    """The closed-loop controller of the product: ``kind`` above the engage speed, a speed loop below it.

    ``overrides``: {"mpc": {...MpcSettings fields}, "pid": {...}, "engage_speed_m_s": float}.
    """
    ov = dict(overrides or {})
    unknown = set(ov) - {"mpc", "pid", "engage_speed_m_s"}
    if unknown:
        raise ValueError(f"unknown controller override(s) {sorted(unknown)}; use [controller.mpc] / [controller.pid]")
    engage = float(ov.get("engage_speed_m_s", engage_speed))
    mpc_s = mpc_settings(vehicle, ov.get("mpc"))
    lim = limits_of(vehicle, (mpc_s.du_max[0], mpc_s.du_max[1], mpc_s.du_max[2]))
    pid_s = pid_settings(ov.get("pid"))
    main: Controller
    if kind is Kind.LPV_MPC:
        main = MpcController(LpvMpc(RemusLpv(vehicle), mpc_s, TRACKED))
    elif kind is Kind.NMPC:
        main = _nmpc_controller(vehicle, mpc_s)
    else:
        main = Pid(pid_s, lim, Mode.PID)
    startup = Pid(
        dataclasses.replace(pid_s, fins_enabled=False, u=PidGains(kp=pid_s.u.kp, ki=pid_s.u.ki)), lim, Mode.STARTUP
    )
    return Supervisor(main, startup, engage_speed=engage, disengage_speed=0.8 * engage)
