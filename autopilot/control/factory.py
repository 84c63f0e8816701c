"""Building the product's controllers from settings: LPV-MPC or PID, each behind the start-up Supervisor."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from autopilot.control.base import (
    ENGAGE_SPEED_M_S,
    Array,
    Controller,
    Disturbance,
    Limits,
    Mode,
    Status,
    Supervisor,
    Tick,
    horizon_references,
    solved_tick,
)
from autopilot.control.base import Kind as Kind  # re-exported: callers name the kind they build
from autopilot.control.mpc import PRODUCT_MPC, Backend, LpvMpc, MpcSettings
from autopilot.control.mpc import TUNED_MPC as TUNED_MPC  # re-exported: scripts/tune.py starts from it
from autopilot.control.pid import Pid, PidGains, PidSettings
from autopilot.control.qp import SolveStatus
from autopilot.model.actuators import ActuatorModel
from autopilot.model.lpv import BIAS, CURRENT, ND, THRUST_STATE, RemusLpv
from autopilot.model.state import TRACKED
from autopilot.model.vehicle import Vehicle

_STATUS = {SolveStatus.OK: Status.OK, SolveStatus.INACCURATE: Status.INACCURATE, SolveStatus.FAILED: Status.FAILED}


DU_MAX_TABLE_1 = (math.radians(1.6), math.radians(1.6), 0.48)
"""the paper's per-tick increment limits (rad, rad, N)"""


def actuator_du_max(vehicle: Vehicle, du_max: tuple[float, ...], dt_s: float) -> tuple[float, float, float]:
    """Per-tick increment limits the actuators can follow: for each fin the tighter of the configured limit and
    the slew rate times the sample time (a larger command increment would only be slewed by the servo, so the
    prediction would not be what happens); thrust keeps the configured limit (its lag is not a rate limit)."""
    fin_step = ActuatorModel.of(vehicle).fin_step_rad(dt_s)
    return (min(du_max[0], fin_step), min(du_max[1], fin_step), du_max[2])


def limits_of(vehicle: Vehicle, du_max: tuple[float, float, float] | None = None) -> Limits:
    """Actuator limits from the vehicle file; per-tick increments default to the paper's (1.6 deg, 1.6 deg, 0.48 N)."""
    f = vehicle.limits.fin_max_rad
    d = du_max if du_max is not None else DU_MAX_TABLE_1
    return Limits(u_min=(-f, -f, vehicle.limits.thrust_min_n), u_max=(f, f, vehicle.limits.thrust_max_n), du_max=d)


def disturbance_vector(disturbance: Disturbance | None, out: Array) -> Array | None:
    """The REMUS LPV model's d (lpv.ND,): current, then biases (zeros when not given); None without one."""
    if disturbance is None:
        return None
    out[CURRENT] = disturbance.current_ned_m_s
    out[BIAS] = 0.0 if disturbance.bias is None else disturbance.bias
    return out


class MpcController:
    """LpvMpc behind the Controller interface.

    With a model that predicts the thrust lag (``RemusLpv(..., thrust_lag=True)``, nx = 10) the controller keeps
    the actual thrust as the actuator model (``autopilot.model.actuators``) takes it from the commands it sent,
    and hands it to the prediction as the 10th state. With ``MpcSettings.preview`` the horizon's references are
    the caller's preview (``horizon_references``), else the reference in force held.
    """

    mode = Mode.LPV_MPC

    def __init__(self, mpc: LpvMpc, actuators: ActuatorModel | None = None) -> None:
        self.mpc = mpc
        self._d = np.zeros(ND)
        self._actuators = actuators
        self._x = np.zeros(mpc.nx)
        self._actual = np.zeros(3)
        self._refs = np.zeros((mpc.settings.horizon, 3))

    def reset(self, u_prev: Array) -> None:
        self.mpc.reset(u_prev)
        self._actual = np.array(u_prev, dtype=np.float64)  # a hand-over starts from a settled thrust

    def step(self, x: Array, ref: Array, disturbance: Disturbance | None = None, preview: Array | None = None) -> Tick:
        xm = self._x
        xm[:9] = x[:9]
        if xm.size > 9:
            xm[THRUST_STATE] = self._actual[2]
        refs = horizon_references(ref, preview if self.mpc.settings.preview else None, self._refs)
        out = self.mpc.step(xm, refs, disturbance=disturbance_vector(disturbance, self._d))
        if self._actuators is not None:
            self._actual = self._actuators.step(self._actual, out.u, self.mpc.settings.dt_s)
        return solved_tick(out, Mode.LPV_MPC, Status.DEADLINE_OVERRUN if out.overrun else _STATUS[out.status])


def mpc_settings(
    vehicle: Vehicle, overrides: dict[str, Any] | None = None, actuator_increments: bool = True
) -> MpcSettings:
    """MpcSettings with the vehicle's limits and the product's PRODUCT_MPC (the tuned weights, horizon, preview),
    then ``overrides`` (field: value);
    with ``actuator_increments`` the fin increments are then tightened to what the fins can slew in one sample
    (actuator_du_max), so that the MPC never plans a move the servo cannot make.

    ``backend`` may be given as a string ("auto", "gi", "riccati", "daqp", "osqp", "analytic"). Unknown keys
    raise ValueError.
    """
    lim = limits_of(vehicle)
    kw: dict[str, Any] = {"u_min": lim.u_min, "u_max": lim.u_max, **PRODUCT_MPC}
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
    s = MpcSettings(**kw)
    if not actuator_increments:
        return s
    return dataclasses.replace(s, du_max=actuator_du_max(vehicle, s.du_max, s.dt_s))


def lpv_model(vehicle: Vehicle, settings: MpcSettings) -> RemusLpv:
    """The LPV-MPC's prediction model for these settings: the thrust lag in it when ``settings.thrust_lag``
    (every builder of an LpvMpc goes through here, so the bench replays the model the product flies)."""
    return RemusLpv(vehicle, thrust_lag=settings.thrust_lag)


def params_check(vehicle: Vehicle) -> Callable[[dict[str, Any]], None]:
    """The parameter table's check (autopilot.manager.params.ParamTable): ValueError if the controller overrides
    of a candidate table (ParamTable.controller_overrides) make invalid MPC settings for this vehicle."""

    def check(overrides: dict[str, Any]) -> None:
        mpc_settings(vehicle, overrides.get("mpc"))

    return check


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
    # The PID keeps the configured per-tick limits (its tuning is the plant side's); the tightening to the fin
    # slew is the MPC's, so that its prediction is what the fins do.
    configured = mpc_settings(vehicle, ov.get("mpc"), actuator_increments=False).du_max
    lim = limits_of(vehicle, (configured[0], configured[1], configured[2]))
    pid_s = pid_settings(ov.get("pid"))
    main: Controller
    if kind is Kind.LPV_MPC:
        main = MpcController(LpvMpc(lpv_model(vehicle, mpc_s), mpc_s, TRACKED), ActuatorModel.of(vehicle))
    elif kind is Kind.NMPC:
        main = _nmpc_controller(vehicle, mpc_s)
    else:
        main = Pid(pid_s, lim, Mode.PID)
    startup = Pid(
        dataclasses.replace(pid_s, fins_enabled=False, u=PidGains(kp=pid_s.u.kp, ki=pid_s.u.ki)), lim, Mode.STARTUP
    )
    return Supervisor(main, startup, engage_speed=engage, disengage_speed=0.8 * engage)
