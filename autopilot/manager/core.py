"""The vehicle core: from one completed sensor step to one actuator command, and the vehicle's state around it
(arming, modes, references from live and timed setpoints, failsafes, parameters). No sockets, no clocks: vehicle
time comes in with each step; announcements go to a Reporter; the actuator frame is returned, never sent.

Per sensor step (the lockstep trigger): EKF predict with the command last applied and update from the frames of
that step, then one controller tick when armed (disarmed: neutral fins, zero thrust), answered by one
REMUS_ACTUATOR carrying the same time_usec. A repeated time is answered again with the same frame, never stepped
again. Failsafes, each announced and cleared (announced) when the cause goes away:

- setpoint loss: no valid setpoint (GUIDED) or stick input (MANUAL, STABILIZE, DEPTH_HOLD) for FS_SP_TIMEOUT s of
  vehicle time while armed -> the FS_ACTION failsafe action (autopilot/manager/pilot.py): hold depth and heading at
  FS_SPEED, or surface; the next valid setpoint or stick input clears it and returns to the intended mode;
- sensors stale (reported by the shell, which owns the wall clock): the next command is neutral until sensors
  return;
- estimator unhealthy -> neutral fins, zero thrust (buoyancy lifts the vehicle), EKF re-initialised from the next
  ATTITUDE (and DVL); with FS_EST_ACTION 1 also SURFACE, latched: once the estimate is back the vehicle climbs to
  the surface (0, the default: the intended mode resumes);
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
from autopilot.estimation.readiness import Convergence, SensorAges, prearm_failure
from autopilot.estimation.sensor_step import EstimateOutcome, EstimatorFrontEnd, SensorStep
from autopilot.manager.guard import guard_command
from autopilot.manager.modes import MODE_NAMES, PILOT_MODES, FlightMode, Sticks, capture
from autopilot.manager.params import CONTROLLER_PARAMS, ParamError, ParamTable
from autopilot.manager.pilot import FailsafeAction, Pilot
from autopilot.manager.setpoints import (
    DEFAULT_SPEED_M_S,
    TimedSchedule,
    TimedSetpoint,
    preview_references,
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

_ENGAGED = (Mode.LPV_MPC, Mode.PID)

STRUCTURAL_PARAMS = frozenset({"MPC_N", "CTRL_KIND"})
"""Parameters that change the controller's structure (horizon, kind): refused while armed."""
REBUILD_MIN_INTERVAL_S = 0.5
"""Armed, controller parameters changed: the rebuild waits at least this long (vehicle time) after the last one,
and all the changes meanwhile go into one rebuild (a PARAM_SET flood cannot starve the loop)."""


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
        self.pilot = Pilot()
        """The flight mode in force and what it holds (GUIDED at boot: the ground station's setpoints)."""
        self.ref = np.array([DEFAULT_SPEED_M_S, 0.0, 0.0])
        """The ground station's setpoints [u m/s, q rad/s, r rad/s]: the references in GUIDED."""
        self.ref_source: tuple[int, int] | None = None
        """The GCS the live setpoints or sticks in force came from (dropped at arming if another one arms)."""
        self.u_last = np.zeros(3)
        self.tick: Tick = Tick(u=np.zeros(3), mode=Mode.NONE)
        self.fs = Failsafes()
        self.count = Counters()
        self.fins = FinMonitor()
        self.convergence = Convergence()
        self.sensor_ages = SensorAges()
        self.timed = TimedSchedule()
        self.owner: tuple[int, int] | None = None
        """The GCS (sysid, compid) that armed the vehicle: the only one whose control messages count until disarm."""
        self.link_up = False
        self.t_vehicle_usec: int | None = None
        self.last_setpoint_s = 0.0
        """Vehicle time (s) the last setpoint took effect: the setpoint timeout runs from there."""
        self.session_id = 0
        """This process's session on the vehicle link (REMUS_ACTUATOR `session`; 0: not given)."""
        self._rebuild_pending = False
        self._rebuilt_s = -math.inf
        self._built_kind = params.kind
        self._last: StepAnswer | None = None
        self._step_usec = wire.STEP_USEC
        """Vehicle time between the last two sensor steps (µs): the dt the next predict is prepared for."""
        self._preview_buf = np.empty((0, 3))
        """The horizon's previewed references (MPC_N, 3), filled in place each tick (_preview)."""

    @property
    def ekf(self) -> Estimator:
        return self.estimator.ekf

    @property
    def mode(self) -> int:
        """The custom mode in force (HEARTBEAT.custom_mode, ArduSub numbering)."""
        return int(self.pilot.mode)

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
            ref = self.pilot.references(self.ekf.x, self.ref, self._step_usec * 1e-6)
            ekf = self.ekf
            preview = self._preview(ref, t_usec)
            tick = self.ctrl.step(ekf.x, ref, Disturbance(ekf.current_ned, ekf.bias), preview)  # offset-free MPC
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
        # Packed at once (one struct.pack, no pymavlink object): framed byte-identically to mav.message's.
        act = mav.packed_message(
            "REMUS_ACTUATOR",
            time_usec=t_usec,
            step=wire.step_of(t_usec),
            stern_rad=float(u[0]),
            rudder_rad=float(u[1]),
            thrust_n=float(u[2]),
            armed=int(armed_cmd),
            session=self.session_id,
        )
        answer = StepAnswer(t_usec, self.armed, act, u, armed_cmd, fresh)
        self._last = answer
        self.count.steps += 1
        return answer

    def _preview(self, ref: Array, t_usec: int) -> Array | None:
        """The references of the controller's horizon (MPC_N ticks) from the timed setpoints held, in GUIDED only:
        a live setpoint cancels the schedule, and the other modes' references come from outer loops on the
        state, not known ahead (None: the reference in force held)."""
        if not (self.params["MPC_PREVIEW"] and self.pilot.takes_setpoints and self.timed):
            return None  # (MPC_PREVIEW 0: the controller would hold the reference anyway)
        steps = int(self.params["MPC_N"])
        if self._preview_buf.shape[0] != steps:  # MPC_N changed: the buffer follows
            self._preview_buf = np.empty((steps, 3))
        return preview_references(
            ref,
            self.timed,
            t_usec,
            self._step_usec,
            steps,
            round(self.last_setpoint_s * 1e6),
            round(self.params["FS_SP_TIMEOUT"] * 1e6),
            self._preview_buf,
        )

    def prepare_next_step(self) -> None:
        """Off the critical path, once the answer is sent: prepare the EKF predict of the next step, assuming it
        comes one step period (the last one) later with the command just sent."""
        if self.t_vehicle_usec is not None:
            self.estimator.predict_ahead(self.u_last, self._step_usec * 1e-6)
        if self._rebuild_pending and self.vehicle_time_s() - self._rebuilt_s >= REBUILD_MIN_INTERVAL_S:
            self._rebuild()

    def guard(self, u: Array) -> Array:
        """The output guard (guard_command), counted and announced when it changed anything."""
        safe, changed = guard_command(u, self.vehicle.limits)
        if changed:
            self.count.actuator_guard += 1
            self.report.reject("actuator command guarded")
        return safe

    def _estimate(self, step: SensorStep, prev: int | None) -> None:
        was_init = not self.estimator.needs_init
        out: EstimateOutcome = self.estimator.estimate(step, prev, self.u_last)
        t_s = step.time_usec * 1e-6
        self.sensor_ages.observe(
            t_s,
            {
                "gyro": all(math.isfinite(v) for v in step.gyro_rad_s.tolist()),
                "depth": math.isfinite(step.depth_m),
                "attitude": step.attitude_rad is not None,
                "dvl": step.dvl_m_s is not None,
            },
        )
        if not was_init and not self.estimator.needs_init:
            self.convergence.reset(t_s)  # (re)initialised at this step: the window starts again
        if out.updated:
            self.convergence.observe(t_s, self.ekf.std(), healthy=True)
        elif out.failure is not None:
            self.convergence.reset(None)
        res = out.residual
        if res is not None:
            active = self.armed and self.tick.mode in _ENGAGED and res.speed_m_s >= FIN_MIN_SPEED_M_S
            fault = self.fins.observe(res.q_rad_s, res.r_rad_s, res.dt_s, active)
            if fault is not None:
                self.report.say(mav.MAV_SEVERITY_CRITICAL, fault)
        if out.failure is not None:
            if not self.fs.estimator:
                self._estimator_failsafe(f"failsafe: estimator unhealthy: {out.failure}")
        elif out.updated and self.fs.estimator and self.convergence.settled:  # re-initialised AND converged
            self.fs.estimator = False
            self.ctrl.reset(self.u_last)
            if self.pilot.mode is FlightMode.SURFACE:
                self.pilot.hold = capture(self.ekf.x)  # the heading to climb on, from the estimate that is back
            self.report.say(mav.MAV_SEVERITY_NOTICE, "failsafe cleared: estimator healthy")

    def _check_setpoint_timeout(self, t_s: float) -> None:
        needs_input = self.pilot.intended is FlightMode.GUIDED or self.pilot.intended in PILOT_MODES
        if not (self.armed and needs_input and not self.fs.setpoint):
            return
        if t_s - self.last_setpoint_s > self.params["FS_SP_TIMEOUT"]:
            self.fs.setpoint = True
            action = FailsafeAction(int(self.params["FS_ACTION"]))
            self.pilot.failsafe(action, self.params["FS_SPEED"], self.ekf.x)
            what = "surfacing" if action is FailsafeAction.SURFACE else "holding depth"
            self.report.say(mav.MAV_SEVERITY_CRITICAL, f"failsafe: setpoint timeout: {what}")

    # ---------------------------------------------------------------- the vehicle link
    def restart(self, why: str) -> None:
        """The vehicle restarted (its clock went back, or it said so): start again from its next step."""
        self.count.restarts += 1
        self._last = None
        self.t_vehicle_usec = None
        self.estimator.needs_init = True
        self.estimator.forget_actuators()
        self.u_last = np.zeros(3)
        self.ctrl.reset(self.u_last)
        self._cancel_timed("vehicle clock restarted")
        self.timed.restart()
        self.report.say(mav.MAV_SEVERITY_WARNING, f"peer restart: {why}")

    def stalled(self, pause_s: float) -> None:
        """The shell's loop was stopped for `pause_s` of wall time in real time (autopilot.watchdog): the vehicle
        moved on without us (its actuators went neutral at their timeout), so the estimate is dropped and made
        again from the next sensor step, and the estimator failsafe (neutral commands) holds until the filter has
        converged again; the controller then resumes from neutral within its per-tick increments."""
        self.count.stalls += 1
        self.estimator.needs_init = True
        self.convergence.reset(None)
        self.u_last = np.zeros(3)
        self.ctrl.reset(self.u_last)
        self._last = None  # the next step is answered afresh, never as a repeat of one before the pause
        if self.fs.estimator:
            self.report.say(mav.MAV_SEVERITY_CRITICAL, f"failsafe: loop stalled {pause_s:.1f} s"[:50])
        else:
            self._estimator_failsafe(f"failsafe: loop stalled {pause_s:.1f} s")

    def _estimator_failsafe(self, why: str) -> None:
        """Enter the estimator failsafe (neutral commands until the filter has converged again), saying why, and
        surface if FS_EST_ACTION says so: one entry for an unhealthy filter and a stalled loop alike."""
        self.fs.estimator = True
        self.report.say(mav.MAV_SEVERITY_CRITICAL, why[:50])
        latch = int(self.params["FS_EST_ACTION"]) == 1
        if latch and self.armed and self.pilot.mode is not FlightMode.SURFACE:
            self.pilot.surface_latched(self.ekf.x)
            self.report.say(mav.MAV_SEVERITY_CRITICAL, "failsafe: surfacing (mode SURFACE)")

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
        failed = self.prearm_failure() if arm and not force else None
        if failed is not None:
            self.report.say(mav.MAV_SEVERITY_WARNING, failed)
            return ArmOutcome(mav.MAV_RESULT_TEMPORARILY_REJECTED)
        self.armed = arm
        if arm:  # the command in force: what was sent, at least the trim thrust of the estimated speed (as in-process)
            if self.ref_source not in (None, by):
                self._drop_inputs_of_others()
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

    def prearm_failure(self) -> str | None:
        """The first failed pre-arm check ("PreArm: ..."), or None: vehicle link up, every sensor fresh (vehicle
        time), the estimator initialised, converged (estimation/readiness.py) and not in failsafe."""
        stale = self.sensor_ages.stale(self.vehicle_time_s()) if self.link_up else None
        converged = self.convergence.converged and not self.fs.estimator
        return prearm_failure(self.link_up and not self.fs.link, stale, not self.estimator.needs_init, converged)

    def _take_ownership(self, by: tuple[int, int]) -> None:
        """An accepted arm command: its sender owns the vehicle while armed; others' timed setpoints go."""
        self.owner = by if self.armed else None
        if self.owner is not None and self.timed.keep_from(self.owner):
            self.report.say(mav.MAV_SEVERITY_NOTICE, "timed setpoints of other GCSs dropped at arming")

    def _drop_inputs_of_others(self) -> None:
        """Arming by another GCS than the one whose setpoints or sticks are in force: those are dropped."""
        self.ref = np.array([DEFAULT_SPEED_M_S, 0.0, 0.0])
        self.pilot.on_sticks(Sticks())
        self.ref_source = None
        self.report.say(mav.MAV_SEVERITY_NOTICE, "setpoints of another GCS dropped at arming")

    def set_mode(self, mode: FlightMode) -> None:
        """The operator's mode (the hold modes capture the estimated state now); ends a failsafe action, and the
        setpoint timeout starts afresh for the new mode's input."""
        changed = mode is not self.pilot.mode or self.pilot.in_failsafe
        self.pilot.set_mode(mode, self.ekf.x)
        self.last_setpoint_s = self.vehicle_time_s()
        self.fs.setpoint = False
        if changed:
            self.report.say(mav.MAV_SEVERITY_INFO, f"mode {MODE_NAMES[mode]}")

    def _setpoints_refused(self) -> str | None:
        """Why a ground-station setpoint is not taken now (None: it is): only GUIDED follows setpoints."""
        if self.pilot.intended is FlightMode.GUIDED:
            return None
        return f"setpoint ignored: mode {MODE_NAMES[self.pilot.intended]}"

    def change_speed(self, speed_m_s: float, by: tuple[int, int] | None = None) -> str | None:
        """DO_CHANGE_SPEED: -1 no change, -2 the default, else a speed inside the envelope. None if taken, else
        why not (counted)."""
        if speed_m_s == -1.0:
            return None
        why = self._setpoints_refused()
        if why is None and not (speed_m_s == -2.0 or speed_in_envelope(speed_m_s)):
            why = f"speed {speed_m_s:g} m/s out of envelope"
        if why is not None:
            self.count.rejected_commands += 1
            return why
        self._cancel_timed("live speed setpoint")
        self.ref[0] = DEFAULT_SPEED_M_S if speed_m_s == -2.0 else speed_m_s
        self.ref_source = by
        return None

    def live_rates(self, q_rad_s: float, r_rad_s: float, by: tuple[int, int] | None = None) -> bool:
        """A live pitch- and yaw-rate setpoint (finite); False (counted, announced) outside the envelope or in a
        mode that does not follow setpoints."""
        why = self._setpoints_refused()
        if why is None and not rates_in_envelope(q_rad_s, r_rad_s):
            why = "setpoint rejected: rate out of envelope"
        if why is not None:
            self.reject_setpoint(why)
            return False
        self._cancel_timed("live setpoint")
        self.ref[1], self.ref[2] = q_rad_s, r_rad_s
        self.ref_source = by
        self._setpoint_received(self.vehicle_time_s())
        return True

    def sticks(self, sticks: Sticks, by: tuple[int, int] | None = None) -> bool:
        """Pilot input (MANUAL_CONTROL, RC_CHANNELS_OVERRIDE): taken in MANUAL, STABILIZE and DEPTH_HOLD, where it
        also keeps the setpoint timeout from firing; False (counted, announced) in the other modes."""
        if self.pilot.intended not in PILOT_MODES:
            self.reject_setpoint(f"sticks ignored: mode {MODE_NAMES[self.pilot.intended]}")
            return False
        self._setpoint_received(self.vehicle_time_s())  # first: a failsafe ends before the sticks take effect
        self.pilot.on_sticks(sticks)
        self.ref_source = by
        return True

    def reject_setpoint(self, text: str) -> None:
        self.count.rejected_setpoints += 1
        self.report.reject(text)

    def timed_setpoint(self, sp: TimedSetpoint) -> None:
        """Hold a timed setpoint until the vehicle clock reaches its time (TimedSchedule); one whose time has come
        takes effect at once (counted late while armed)."""
        why = timed_rejection(sp, self.t_vehicle_usec)
        if why is None and self.pilot.intended is not FlightMode.GUIDED:
            why = f"mode {MODE_NAMES[self.pilot.intended]}"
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
            self.pilot.clear_failsafe(self.ekf.x)
            self.report.say(mav.MAV_SEVERITY_NOTICE, f"failsafe cleared: mode {MODE_NAMES[self.pilot.mode]}")

    def _cancel_timed(self, why: str) -> None:
        if self.timed.clear():
            self.report.say(mav.MAV_SEVERITY_NOTICE, f"timed setpoints cancelled: {why}")

    # ---------------------------------------------------------------- parameters
    def set_param(self, name: str, value: float) -> None:
        """Set one parameter (raises ParamError, naming why, if refused); a controller parameter that changed
        rebuilds the controller, resumed bumplessly from the command last applied."""
        if name in STRUCTURAL_PARAMS and self.armed and value != self.params[name]:
            raise ParamError(f"{name} only while disarmed")
        changed = self.params[name] != self.params.set(name, value)
        if changed and name in CONTROLLER_PARAMS:
            self._rebuild_pending = True
            if not self.armed:
                self._rebuild()  # nothing is flying: at once

    def _rebuild(self) -> None:
        """Build the controller the parameters now select and swap it in (at a tick boundary: called between
        steps, after the answer is sent), resumed bumplessly from the command last applied."""
        old_kind, self._built_kind = self._built_kind, self.params.kind
        self.ctrl = self._build(self.params)
        self.ctrl.reset(self.u_last)
        self._rebuild_pending = False
        self._rebuilt_s = self.vehicle_time_s()
        self.count.rebuilds += 1
        if self._built_kind != old_kind:
            self.report.say(mav.MAV_SEVERITY_INFO, f"controller {self.params.kind.value} engaged")
