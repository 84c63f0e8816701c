"""The vehicle core: from one completed sensor step to one actuator command, and the vehicle's state around it
(arming, modes, references from live and timed setpoints, failsafes, parameters). No sockets, no clocks: vehicle
time comes in with each step; announcements go to a Reporter; the actuator frame is returned, never sent.

Per sensor step (the lockstep trigger): EKF predict with the command last applied and update from the frames of
that step, then one controller tick when armed (disarmed: neutral fins, zero thrust), answered by one
REMUS_ACTUATOR carrying the same time_usec. A repeated time is answered again with the same frame, never stepped
again. Failsafes, each announced and cleared (announced) when the cause goes away:

- setpoint loss: no valid setpoint for FS_SP_TIMEOUT s of vehicle time while armed -> hold the speed reference,
  pitch- and yaw-rate references zero; the next valid setpoint clears it;
- sensors stale (reported by the shell, which owns the wall clock): the next command is neutral until sensors
  return;
- estimator unhealthy -> neutral fins, zero thrust, EKF re-initialised from the next ATTITUDE (and DVL);
- vehicle link lost (reported by the shell).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autopilot.control.base import Disturbance, Mode, Supervisor, Tick
from autopilot.estimation.ekf import Estimator
from autopilot.estimation.fins import FIN_MIN_SPEED_M_S, FinMonitor
from autopilot.estimation.sensor_step import EstimateOutcome, EstimatorFrontEnd, SensorStep
from autopilot.manager.guard import guard_command
from autopilot.manager.params import CONTROLLER_PARAMS, ParamTable
from autopilot.manager.setpoints import (
    DEFAULT_SPEED_M_S,
    TimedSchedule,
    TimedSetpoint,
    rates_in_envelope,
    speed_in_envelope,
    timed_rejection,
)
from autopilot.manager.status import Counters, Failsafes, Reporter
from autopilot.model.actuators import trim_thrust_n
from autopilot.model.state import U
from autopilot.model.vehicle import Vehicle
from messages import mav, wire
from messages.mav import Message

Array = NDArray[np.float64]
ControllerBuilder = Callable[[ParamTable], Supervisor]
"""Builds the controller the parameters select (the shell's: it may wrap the QP solver, e.g. fault injection)."""

MODE_MANUAL = 19  # ArduSub custom-mode numbers (MAVProxy decodes MAV_TYPE_SUBMARINE with the ArduSub table)
MODE_GUIDED = 4
MODES = {MODE_MANUAL: "MANUAL", MODE_GUIDED: "GUIDED"}
_ENGAGED = (Mode.LPV_MPC, Mode.PID)


@dataclass(frozen=True)
class StepAnswer:
    """The answer to one sensor step: the REMUS_ACTUATOR to send (and what it carries)."""

    time_usec: int
    armed: bool
    """The arming state it was answered in (a change answers the same time again)."""
    actuator: Message
    u: Array
    """The command sent [stern_rad, rudder_rad, thrust_n] (neutral when not armed)."""
    armed_cmd: bool
    """A controller produced it (REMUS_ACTUATOR.armed)."""
    fresh: bool
    """A new vehicle time (not a repeat): what the run log and vehicle-clock telemetry count."""
    repeat: bool = False
    """The earlier answer to the same time, sent again unchanged (nothing was stepped)."""


@dataclass(frozen=True)
class ArmOutcome:
    result: int
    """MAV_RESULT_*."""
    answer: StepAnswer | None = None
    """The step in hand answered again with the new arming state (send it: a vehicle holding moves on)."""


class VehicleCore:
    """The vehicle manager around one controller and one estimator (see the module docstring)."""

    def __init__(self, vehicle: Vehicle, params: ParamTable, report: Reporter, build: ControllerBuilder) -> None:
        self.vehicle, self.params, self.report, self._build = vehicle, params, report, build
        self.estimator = EstimatorFrontEnd(vehicle)
        self.ctrl: Supervisor = build(params)
        self.armed = False
        self.mode = MODE_MANUAL
        self.ref = np.array([DEFAULT_SPEED_M_S, 0.0, 0.0])
        """References [u m/s, q rad/s, r rad/s] the controller tracks."""
        self.u_last = np.zeros(3)
        self.tick: Tick = Tick(u=np.zeros(3), mode=Mode.NONE)
        self.fs = Failsafes()
        self.count = Counters()
        self.fins = FinMonitor()
        self.timed = TimedSchedule()
        self.owner: tuple[int, int] | None = None
        """The GCS (sysid, compid) that armed the vehicle: the only one whose control messages count until disarm."""
        self.link_up = False
        self.t_vehicle_usec: int | None = None
        self.last_setpoint_s = 0.0
        """Vehicle time (s) the last setpoint took effect: the setpoint timeout runs from there."""
        self._last: StepAnswer | None = None
        self._step_usec = wire.STEP_USEC
        """Vehicle time between the last two sensor steps (µs): the dt the next predict is prepared for."""

    @property
    def ekf(self) -> Estimator:
        return self.estimator.ekf

    def vehicle_time_s(self) -> float:
        return 0.0 if self.t_vehicle_usec is None else self.t_vehicle_usec * 1e-6

    def time_usec(self) -> int:
        """Vehicle time as the exact integer received (µs), 0 before the first sensor step."""
        return self.t_vehicle_usec or 0

    # ---------------------------------------------------------------- the step
    def on_sensor_step(self, step: SensorStep) -> StepAnswer:
        """Answer one sensor step (a fresh time is estimated and stepped; a repeated one answered again)."""
        if not self.link_up:
            self.link_up = True
            self.fs.link = False
            self.report.say(mav.MAV_SEVERITY_INFO, "vehicle link up")
        if self.fs.sensors:
            self.fs.sensors = False
            self.report.say(mav.MAV_SEVERITY_NOTICE, "failsafe cleared: sensors back")
        t_usec, last = step.time_usec, self._last
        if last is not None and t_usec == last.time_usec:
            self.count.duplicates += 1
            if last.armed == self.armed:
                return StepAnswer(t_usec, last.armed, last.actuator, last.u, last.armed_cmd, False, repeat=True)
            # Armed or disarmed since: answer again (a disarmed answer stepped no controller, so none steps twice).
        elif last is not None and t_usec < last.time_usec:
            self.restart("vehicle time went back")
        return self._answer(step, t_usec)

    def _answer(self, step: SensorStep | None, t_usec: int) -> StepAnswer:
        prev = self.t_vehicle_usec
        fresh = prev is None or t_usec > prev
        if fresh and step is not None:
            if prev is not None and t_usec - prev > wire.STEP_USEC:
                self.count.gaps += 1
            if prev is not None and t_usec > prev:
                self._step_usec = t_usec - prev
            self._estimate(step, prev)
            self.t_vehicle_usec = t_usec
            self._apply_timed(t_usec)
            self._check_setpoint_timeout(t_usec * 1e-6)
        u, armed_cmd = np.zeros(3), False
        # A repeated time steps the controller only if the earlier answer did not (it was disarmed).
        first_armed_answer = fresh or (self._last is not None and not self._last.armed)
        if self.armed and first_armed_answer and not (self.fs.estimator or self.fs.sensors):
            ref = self.ref.copy()
            if self.fs.setpoint:
                ref[1:] = 0.0
            ekf = self.ekf
            tick = self.ctrl.step(ekf.x, ref, Disturbance(ekf.current_ned, ekf.bias))  # offset-free MPC
            self.tick = tick
            if tick.fallback:
                self.count.fallbacks += 1
            u, armed_cmd = np.asarray(tick.u, dtype=float), True
        else:
            self.tick = Tick(u=np.zeros(3), mode=Mode.NONE)
        if not armed_cmd and self.armed:
            self.ctrl.reset(np.zeros(3))
        u = self.guard(u)
        self.u_last = u
        act = mav.message(
            "REMUS_ACTUATOR",
            time_usec=t_usec,
            step=wire.step_of(t_usec),
            stern_rad=float(u[0]),
            rudder_rad=float(u[1]),
            thrust_n=float(u[2]),
            armed=int(armed_cmd),
        )
        answer = StepAnswer(t_usec, self.armed, act, u, armed_cmd, fresh)
        self._last = answer
        self.count.steps += 1
        return answer

    def prepare_next_step(self) -> None:
        """Off the critical path, once the answer is sent: prepare the EKF predict of the next step, assuming it
        comes one step period (the last one) later with the command just sent."""
        if self.t_vehicle_usec is not None:
            self.estimator.predict_ahead(self.u_last, self._step_usec * 1e-6)

    def guard(self, u: Array) -> Array:
        """The output guard (guard_command), counted and announced when it changed anything."""
        safe, changed = guard_command(u, self.vehicle.limits)
        if changed:
            self.count.actuator_guard += 1
            self.report.reject("actuator command guarded")
        return safe

    def _estimate(self, step: SensorStep, prev: int | None) -> None:
        out: EstimateOutcome = self.estimator.estimate(step, prev, self.u_last)
        res = out.residual
        if res is not None:
            active = self.armed and self.tick.mode in _ENGAGED and res.speed_m_s >= FIN_MIN_SPEED_M_S
            fault = self.fins.observe(res.q_rad_s, res.r_rad_s, res.dt_s, active)
            if fault is not None:
                self.report.say(mav.MAV_SEVERITY_CRITICAL, fault)
        if out.failure is not None:
            if not self.fs.estimator:
                self.fs.estimator = True
                self.report.say(mav.MAV_SEVERITY_CRITICAL, f"failsafe: estimator unhealthy: {out.failure}"[:50])
        elif out.updated and self.fs.estimator:
            self.fs.estimator = False
            self.ctrl.reset(self.u_last)
            self.report.say(mav.MAV_SEVERITY_NOTICE, "failsafe cleared: estimator healthy")

    def _check_setpoint_timeout(self, t_s: float) -> None:
        if self.armed and not self.fs.setpoint and t_s - self.last_setpoint_s > self.params["FS_SP_TIMEOUT"]:
            self.fs.setpoint = True
            self.report.say(mav.MAV_SEVERITY_CRITICAL, "failsafe: setpoint timeout")

    # ---------------------------------------------------------------- the vehicle link
    def restart(self, why: str) -> None:
        """The vehicle restarted (its clock went back, or it said so): start again from its next step."""
        self.count.restarts += 1
        self._last = None
        self.t_vehicle_usec = None
        self.estimator.needs_init = True
        self.u_last = np.zeros(3)
        self.ctrl.reset(self.u_last)
        self._cancel_timed("vehicle clock restarted")
        self.timed.restart()
        self.report.say(mav.MAV_SEVERITY_WARNING, f"peer restart: {why}")

    def link_lost(self) -> None:
        """The shell saw the vehicle link go (peer token gone, or no sensor frame for a while)."""
        if not self.fs.link:
            self.fs.link = True
            self.link_up = False
            self.report.say(mav.MAV_SEVERITY_CRITICAL, "vehicle link lost")

    def sensors_stale(self) -> None:
        """The shell saw no sensor frame for FS_SENS_TIMEOUT s of wall time (real time only)."""
        if not self.fs.sensors:
            self.fs.sensors = True
            self.report.say(mav.MAV_SEVERITY_CRITICAL, "failsafe: sensors stale")

    # ---------------------------------------------------------------- arming, modes, references
    def arm(self, arm: bool, force: bool, by: tuple[int, int]) -> ArmOutcome:
        """Arm (by the GCS `by`, which then owns the vehicle) or disarm; refused unless forced while the vehicle
        link or the estimate is not ready."""
        if arm == self.armed:
            self._take_ownership(by)
            return ArmOutcome(mav.MAV_RESULT_ACCEPTED)
        if arm and not force and (not self.link_up or self.estimator.needs_init or self.fs.estimator):
            self.report.say(mav.MAV_SEVERITY_WARNING, "arming refused: vehicle link or EKF not ready")
            return ArmOutcome(mav.MAV_RESULT_TEMPORARILY_REJECTED)
        self.armed = arm
        if arm:  # the command in force: what was sent, at least the trim thrust of the estimated speed (as in-process)
            u_est = float(self.ekf.x[U])
            trim = trim_thrust_n(self.vehicle, u_est) if math.isfinite(u_est) else 0.0
            self.ctrl.reset(np.array([*self.u_last[:2], max(float(self.u_last[2]), trim)]))
            self.last_setpoint_s = self.vehicle_time_s()
            self.report.say(mav.MAV_SEVERITY_INFO, "armed")
            self.report.say(mav.MAV_SEVERITY_INFO, f"controller {self.params.kind.value} engaged")
        else:
            self.fs.setpoint = False
            self._cancel_timed("disarmed")
            self.report.say(mav.MAV_SEVERITY_INFO, "disarmed")
        # Answer the step in hand again with the new arming state: a vehicle holding for arming moves on now.
        last, answer = self._last, None
        if last is not None and self.t_vehicle_usec is not None:
            answer = self._answer(None, last.time_usec)
        self._take_ownership(by)
        return ArmOutcome(mav.MAV_RESULT_ACCEPTED, answer)

    def _take_ownership(self, by: tuple[int, int]) -> None:
        """An accepted arm command: its sender owns the vehicle while armed; others' timed setpoints go."""
        self.owner = by if self.armed else None
        if self.owner is not None and self.timed.keep_from(self.owner):
            self.report.say(mav.MAV_SEVERITY_NOTICE, "timed setpoints of other GCSs dropped at arming")

    def set_mode(self, mode: int) -> bool:
        """Switch to custom mode `mode` (MODES); False if unknown."""
        if mode not in MODES:
            return False
        if self.mode != mode:
            self.mode = mode
            self.report.say(mav.MAV_SEVERITY_INFO, f"mode {MODES[mode]}")
        return True

    def change_speed(self, speed_m_s: float) -> bool:
        """DO_CHANGE_SPEED: -1 no change, -2 the default, else a speed inside the envelope; False if refused."""
        if speed_m_s == -1.0:
            return True
        if not (speed_m_s == -2.0 or speed_in_envelope(speed_m_s)):
            self.count.rejected_commands += 1
            return False
        self._cancel_timed("live speed setpoint")
        self.ref[0] = DEFAULT_SPEED_M_S if speed_m_s == -2.0 else speed_m_s
        return True

    def live_rates(self, q_rad_s: float, r_rad_s: float) -> bool:
        """A live pitch- and yaw-rate setpoint (finite); False (counted, announced) outside the envelope."""
        if not rates_in_envelope(q_rad_s, r_rad_s):
            self.reject_setpoint("setpoint rejected: rate out of envelope")
            return False
        self._cancel_timed("live setpoint")
        self.ref[1], self.ref[2] = q_rad_s, r_rad_s
        self._setpoint_received(self.vehicle_time_s())
        return True

    def reject_setpoint(self, text: str) -> None:
        self.count.rejected_setpoints += 1
        self.report.reject(text)

    def timed_setpoint(self, sp: TimedSetpoint) -> None:
        """Hold a timed setpoint until the vehicle clock reaches its time (TimedSchedule); one whose time has come
        takes effect at once (counted late while armed)."""
        why = timed_rejection(sp, self.t_vehicle_usec)
        if why is None and self.timed.full_for(sp):
            why = "schedule full"
        if why is not None:
            self.reject_setpoint(f"timed setpoint rejected: {why}")
            return
        if self.timed.stale(sp.time_usec):
            return  # a duplicate (or reordered frame) of one already in effect or superseded: harmless
        now = self.t_vehicle_usec
        if now is not None and sp.time_usec <= now:  # due already: in force from now on
            if self.armed:  # (before arming, the profile's first setpoint is due at the vehicle's t = 0)
                self.count.late_setpoints += 1
                self.report.reject("timed setpoint arrived late")
            self.timed.mark_applied(sp.time_usec)
            self.ref[:] = (sp.u_m_s, sp.q_rad_s, sp.r_rad_s)
            self._setpoint_received(now * 1e-6)
            return
        self.timed.hold(sp)

    def _apply_timed(self, t_usec: int) -> None:
        for sp in self.timed.due(t_usec):
            self.ref[:] = (sp.u_m_s, sp.q_rad_s, sp.r_rad_s)
            self._setpoint_received(sp.time_usec * 1e-6)

    def _setpoint_received(self, t_s: float) -> None:
        """A setpoint took effect at vehicle time t_s: the setpoint timeout restarts from there."""
        self.last_setpoint_s = t_s
        if self.fs.setpoint:
            self.fs.setpoint = False
            self.report.say(mav.MAV_SEVERITY_NOTICE, "failsafe cleared: setpoint received")

    def _cancel_timed(self, why: str) -> None:
        if self.timed.clear():
            self.report.say(mav.MAV_SEVERITY_NOTICE, f"timed setpoints cancelled: {why}")

    # ---------------------------------------------------------------- parameters
    def set_param(self, name: str, value: float) -> None:
        """Set one parameter (raises ParamError, naming why, if refused); a controller parameter that changed
        rebuilds the controller, resumed bumplessly from the command last applied."""
        old_kind = self.params.kind
        changed = self.params[name] != self.params.set(name, value)
        if changed and name in CONTROLLER_PARAMS:
            self.ctrl = self._build(self.params)
            self.ctrl.reset(self.u_last)
            if self.params.kind != old_kind:
                self.report.say(mav.MAV_SEVERITY_INFO, f"controller {self.params.kind.value} engaged")
