"""The autopilot process core: one single-threaded loop over the vehicle link and the ground-station link.

Per HIL_SENSOR (the lockstep trigger, vehicle time): EKF predict with the command last applied, updates from the
frames of that step (gyro and depth from HIL_SENSOR, ATTITUDE, REMUS_DVL), then one controller tick when armed
(disarmed: neutral fins, zero thrust), answered by one REMUS_ACTUATOR carrying the same time_usec. All control
timing (EKF dt, setpoint timeout) is vehicle time; heartbeats are paced by the wall clock, the 10 Hz telemetry by
the wall clock or (``telemetry_clock="vehicle"``) by vehicle time.

Failsafes, each announced by STATUSTEXT and cleared (announced) when the cause goes away:

- setpoint loss: no valid SET_ATTITUDE_TARGET for FS_SP_TIMEOUT s of vehicle time while armed -> hold the speed
  reference, pitch- and yaw-rate references zero; the next valid setpoint clears it;
- sensors stale (real-time mode only; in lockstep the vehicle waits for us): no HIL_SENSOR for FS_SENS_TIMEOUT s of
  wall time -> reported; the next command is neutral until sensors return;
- estimator unhealthy -> neutral fins, zero thrust, EKF re-initialised from the next ATTITUDE (and DVL);
- vehicle link lost (Zenoh liveliness token gone, or no sensor frame for 2 s of wall time).

The wire protocol is messages/README.md.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np

from autopilot.control import Array, Mode, Status, Supervisor, Tick
from autopilot.controllers import build_controller
from autopilot.estimator import EkfSettings, Estimator
from autopilot.params import CONTROLLER_PARAMS, ParamError, ParamTable
from autopilot.state import PHI, PSI, THETA, P, R, U, W, Z
from autopilot.transport import Channel, Role, ZenohTransport
from autopilot.vehicle import Vehicle
from autopilot.watchdog import SystemdNotifier
from messages import mav
from messages.mav import Message

DEFAULT_SPEED_M_S = 1.0
"""Speed reference at boot and for DO_CHANGE_SPEED param2 = -2 (m/s)."""
MAX_SPEED_M_S = 2.5
MAX_RATE_RAD_S = 0.35
"""Setpoint envelope: |q|, |r| above this are rejected."""
FORCE_MAGIC = 21196
LINK_DOWN_WALL_S = 2.0
HELLO_PERIOD_S = 0.2
MODE_MANUAL = 19  # ArduSub custom-mode numbers (MAVProxy decodes MAV_TYPE_SUBMARINE with the ArduSub table)
MODE_GUIDED = 4
MODES = {MODE_MANUAL: "MANUAL", MODE_GUIDED: "GUIDED"}
ACCEPTED_MASKS = (0x80, 0x81, 0xC0, 0xC1)
GYRO_ABS_PRESSURE_BITS = 0x238
_SENSORS = 1 | 8 | 2097152 | 32768  # MAV_SYS_STATUS 3D_GYRO | ABSOLUTE_PRESSURE | AHRS | MOTOR_OUTPUTS

_SENSOR_TYPES = {"ATTITUDE": "sensor", "REMUS_DVL": "sensor", "HIL_SENSOR": "sensor"}
_CHANNEL_OF: dict[str, Channel] = {
    "ATTITUDE": "sensor",
    "REMUS_DVL": "sensor",
    "HIL_SENSOR": "sensor",
    "HIL_STATE_QUATERNION": "truth",
    "REMUS_ACTUATOR": "actuator",
    "REMUS_SIM_CONTROL": "control",
}


# ------------------------------------------------------------------------------------------------ vehicle links
class VehicleLink(Protocol):
    """Messages to and from the vehicle (or the autopilot, seen from the SITL)."""

    def send(self, msg: Message) -> None: ...
    def poll(self, timeout_s: float) -> list[Message]: ...
    def peer_alive(self) -> bool | None:
        """True/False where the transport knows (Zenoh liveliness), None where it cannot tell (UDP)."""

    def close(self) -> None: ...


class MavlinkVehicleLink:
    """The vehicle link over a pymavlink connection string."""

    def __init__(self, conn_str: str, source_system: int, source_component: int) -> None:
        self._conn = mav.Connection(conn_str, source_system, source_component)

    def send(self, msg: Message) -> None:
        self._conn.send(msg)

    def poll(self, timeout_s: float) -> list[Message]:
        return self._conn.poll(timeout_s)

    def peer_alive(self) -> bool | None:
        return None

    def close(self) -> None:
        self._conn.close()


class ZenohVehicleLink:
    """The vehicle link over Zenoh: one MAVLink 2 frame per sample, channel chosen by message type."""

    def __init__(
        self, vehicle_id: str, role: Role, listen: list[str], connect: list[str], source: tuple[int, int]
    ) -> None:
        self.transport = ZenohTransport(vehicle_id, role, listen, connect)
        self._codec = mav.Codec(*source)

    def send(self, msg: Message) -> None:
        self.transport.send(_CHANNEL_OF[mav.msg_type(msg)], self._codec.encode(msg))

    def poll(self, timeout_s: float) -> list[Message]:
        out: list[Message] = []
        for _channel, frame in self.transport.recv(timeout_s):
            out.extend(self._codec.decode(frame))
        return out

    def peer_alive(self) -> bool | None:
        return self.transport.peer_alive()

    def close(self) -> None:
        self.transport.close()


def open_vehicle_link(spec: str, role: Role, vehicle_id: str, source: tuple[int, int]) -> VehicleLink:
    """`zenoh:ENDPOINT` (the autopilot connects to it, the SITL listens on it) or a pymavlink connection string."""
    if spec.startswith("zenoh:"):
        endpoint = spec.removeprefix("zenoh:")
        listen, connect = ([endpoint], []) if role == "sitl" else ([], [endpoint])
        return ZenohVehicleLink(vehicle_id, role, listen, connect, source)
    return MavlinkVehicleLink(spec, *source)


def gcs_connection_string(spec: str) -> str:
    """`udp:PORT` or `udp:HOST:PORT` -> `udpout:HOST:PORT` (HOST 127.0.0.1 by default): send to where ground
    stations listen, as ArduPilot SITL does. Anything else (udpin:, udpout:, tcp:, tcpin:, a serial path) as is."""
    if spec.startswith("udp:"):
        rest = spec.removeprefix("udp:")
        host, _, port = rest.rpartition(":")
        return f"udpout:{host or '127.0.0.1'}:{port}"
    return spec


# ------------------------------------------------------------------------------------------------ the core
@dataclass
class AppConfig:
    """How the autopilot runs (from argv)."""

    vehicle: Vehicle
    """The controller's and the EKF's model of the vehicle."""
    params: ParamTable
    """Initial parameters (CTRL_KIND selects the controller)."""
    sysid: int = 1
    compid: int = mav.MAV_COMP_ID_AUTOPILOT1
    realtime: bool = False
    """Real-time vehicle link (enables the wall-clock sensor-stale failsafe)."""
    telemetry_clock: Literal["wall", "vehicle"] = "wall"
    """Clock pacing the 10 Hz streams: wall (a GCS at human speed) or vehicle time (lockstep scripts)."""


@dataclass
class _Stream:
    interval_s: float
    default_s: float
    due: float = 0.0


@dataclass
class _Step:
    """The answer already given for one HIL_SENSOR time (duplicates are re-answered, never re-stepped)."""

    time_usec: int
    armed: bool
    actuator: Message


@dataclass
class _Frames:
    attitude: Message | None = None
    dvl: Message | None = None


@dataclass
class Failsafes:
    setpoint: bool = False
    sensors: bool = False
    estimator: bool = False
    link: bool = False

    @property
    def any(self) -> bool:
        return self.setpoint or self.sensors or self.estimator or self.link


@dataclass
class Counters:
    steps: int = 0
    duplicates: int = 0
    gaps: int = 0
    restarts: int = 0
    fallbacks: int = 0
    rejected_setpoints: int = 0
    invalid_frames: int = 0
    status: list[str] = field(default_factory=list)


class Autopilot:
    """The control core plus the GCS protocol. `run(stop)` loops until `stop()` is True."""

    def __init__(self, cfg: AppConfig, gcs: mav.Connection, link: VehicleLink) -> None:
        self.cfg, self.gcs, self.link = cfg, gcs, link
        self.params = cfg.params
        self.ekf = Estimator(cfg.vehicle, EkfSettings())
        self.ctrl: Supervisor = self._build()
        self.armed = False
        self.mode = MODE_MANUAL
        self.ref = np.array([DEFAULT_SPEED_M_S, 0.0, 0.0])
        self.u_last = np.zeros(3)
        self._thrust_applied = 0.0
        self.tick: Tick = Tick(u=np.zeros(3), mode=Mode.NONE)
        self.fs = Failsafes()
        self.count = Counters()
        self._frames = _Frames()
        self._last_step: _Step | None = None
        self._t_vehicle_usec: int | None = None
        self._last_setpoint_s = 0.0
        self._ekf_needs_init = True
        self._link_up = False
        self._sensor_wall = time.monotonic()
        self._hello_wall = 0.0
        self._hello_seq = 0
        self._heard_vehicle = False
        self._notifier = SystemdNotifier()  # no-op unless run by systemd (Type=notify, WatchdogSec=)
        self._streams = {
            "HEARTBEAT": _Stream(1.0, 1.0),
            "SYS_STATUS": _Stream(1.0, 1.0),
            "ATTITUDE": _Stream(0.1, 0.1),
            "LOCAL_POSITION_NED": _Stream(0.1, 0.1),
            "SERVO_OUTPUT_RAW": _Stream(0.1, 0.1),
            "ACTUATOR_OUTPUT_STATUS": _Stream(0.1, 0.1),
            "REMUS_MPC_STATUS": _Stream(0.1, 0.1),
        }

    def warm_up(self) -> None:
        """Compile the JIT kernels (EKF, MPC) before the links carry traffic; the state is reset afterwards."""
        x = np.zeros(12)
        x[U] = 1.0
        self.ekf.reset(x)
        self.ekf.predict(np.zeros(3), 0.01)
        self.ekf.update_gyro(np.zeros(3))
        self.ekf.reset()
        self.ctrl.reset(np.zeros(3))
        for _ in range(2):
            self.ctrl.step(x, np.array([1.0, 0.0, 0.0]))
        self.ctrl.reset(np.zeros(3))

    # ---------------------------------------------------------------- loop
    def run(self, stop: Callable[[], bool]) -> None:
        self._send_hello()
        self._notifier.ready()  # both links open, JIT warm: serving (waiting for the vehicle is not a hang)
        while not stop():
            for m in self.link.poll(0.002):
                self.on_vehicle(m)
            for m in self.gcs.poll(0.0):
                self.on_gcs(m)
            self._housekeeping(time.monotonic())
            self._notifier.ping()  # rate-limited; a hung loop stops pinging and systemd restarts the service
        self._notifier.stopping()

    def _housekeeping(self, wall: float) -> None:
        if not self._heard_vehicle and wall - self._hello_wall >= HELLO_PERIOD_S:
            self._send_hello()
        alive = self.link.peer_alive()
        lost = (alive is False and self._link_up) or (
            alive is None and self._link_up and wall - self._sensor_wall > LINK_DOWN_WALL_S
        )
        if lost and not self.fs.link:
            self.fs.link = True
            self._link_up = False
            self._heard_vehicle = False  # say HELLO again: a restarted SITL waits for one
            self.statustext(mav.MAV_SEVERITY_CRITICAL, "vehicle link lost")
        stale = self.cfg.realtime and self._link_up and wall - self._sensor_wall > self.params["FS_SENS_TIMEOUT"]
        if stale and not self.fs.sensors:
            self.fs.sensors = True
            self.statustext(mav.MAV_SEVERITY_CRITICAL, "failsafe: sensors stale")
        self._stream_due("HEARTBEAT", wall)
        if self.cfg.telemetry_clock == "wall":
            for name in self._streams:
                if name != "HEARTBEAT":
                    self._stream_due(name, wall)

    def _stream_due(self, name: str, now: float) -> None:
        s = self._streams[name]
        if now < s.due - 2 * s.interval_s:
            s.due = now  # the clock went back (vehicle restart)
        if s.interval_s <= 0 or now < s.due:
            return
        s.due = max(s.due + s.interval_s, now) if s.due > 0 else now + s.interval_s
        self.send_message(name)

    def _send_hello(self) -> None:
        self._hello_wall = time.monotonic()
        t = self._t_vehicle_usec or 0
        self.link.send(
            mav.message(
                "REMUS_SIM_CONTROL",
                time_usec=t,
                step=t // 10_000,
                command=mav.REMUS_SIM_COMMAND_HELLO,
                seq=self._hello_seq,
            )
        )
        self._hello_seq += 1

    # ---------------------------------------------------------------- vehicle side
    def on_vehicle(self, m: Message) -> None:
        kind = mav.msg_type(m)
        if kind == "REMUS_SIM_CONTROL":
            if m.command == mav.REMUS_SIM_COMMAND_HELLO_ACK:
                self._heard_vehicle = True
            elif m.command == mav.REMUS_SIM_COMMAND_RESET:
                self._restart("vehicle reset")
            return
        if kind not in _SENSOR_TYPES:
            return
        self._heard_vehicle = True
        if kind == "ATTITUDE":
            self._frames.attitude = m
        elif kind == "REMUS_DVL":
            self._frames.dvl = m
        else:
            self.on_hil_sensor(m)

    def on_hil_sensor(self, m: Message) -> None:
        self._sensor_wall = time.monotonic()
        if not self._link_up:
            self._link_up = True
            self.fs.link = False
            self.statustext(mav.MAV_SEVERITY_INFO, "vehicle link up")
        if self.fs.sensors:
            self.fs.sensors = False
            self.statustext(mav.MAV_SEVERITY_NOTICE, "failsafe cleared: sensors back")
        t_usec = int(m.time_usec)
        last = self._last_step
        if last is not None and t_usec == last.time_usec:
            self.count.duplicates += 1
            if last.armed == self.armed:
                self.link.send(last.actuator)
                return
            # Armed or disarmed since: answer again (a disarmed answer stepped no controller, so none steps twice).
        elif last is not None and t_usec < last.time_usec:
            self._restart("vehicle time went back")
        self._step(m, t_usec)

    def _restart(self, why: str) -> None:
        self.count.restarts += 1
        self._last_step = None
        self._t_vehicle_usec = None
        self._ekf_needs_init = True
        self.u_last = np.zeros(3)
        self.ctrl.reset(self.u_last)
        self.statustext(mav.MAV_SEVERITY_WARNING, f"peer restart: {why}")

    def _step(self, m: Message | None, t_usec: int) -> None:
        t_s = t_usec * 1e-6
        prev = self._t_vehicle_usec
        fresh = prev is None or t_usec > prev
        if fresh and m is not None:
            if prev is not None and t_usec - prev > 10_000:
                self.count.gaps += 1
            self._estimate(m, t_usec, prev)
            self._t_vehicle_usec = t_usec
            self._check_setpoint_timeout(t_s)
        u, armed_cmd = np.zeros(3), False
        # A repeated time steps the controller only if the earlier answer did not (it was disarmed).
        first_armed_answer = fresh or (self._last_step is not None and not self._last_step.armed)
        if self.armed and first_armed_answer and not (self.fs.estimator or self.fs.sensors):
            ref = self.ref.copy()
            if self.fs.setpoint:
                ref[1:] = 0.0
            tick = self.ctrl.step(self.ekf.x, ref)
            self.tick = tick
            if tick.fallback:
                self.count.fallbacks += 1
            u, armed_cmd = np.asarray(tick.u, dtype=float), True
        else:
            self.tick = Tick(u=np.zeros(3), mode=Mode.NONE)
        if not armed_cmd and self.armed:
            self.ctrl.reset(np.zeros(3))
        self.u_last = u
        act = mav.message(
            "REMUS_ACTUATOR",
            time_usec=t_usec,
            step=t_usec // 10_000,
            stern_rad=float(u[0]),
            rudder_rad=float(u[1]),
            thrust_n=float(u[2]),
            armed=int(armed_cmd),
        )
        self.link.send(act)
        self._last_step = _Step(t_usec, self.armed, act)
        self.count.steps += 1
        if self.cfg.telemetry_clock == "vehicle" and fresh:
            for name in self._streams:
                if name != "HEARTBEAT":
                    self._stream_due(name, t_s)

    def _estimate(self, m: Message, t_usec: int, prev: int | None) -> None:
        att, dvl = self._frames.attitude, self._frames.dvl
        att_ok = att is not None and int(att.time_boot_ms) == t_usec // 1000
        dvl_ok = dvl is not None and int(dvl.time_usec) == t_usec and int(dvl.valid) == 1
        gyro = np.array([m.xgyro, m.ygyro, m.zgyro], dtype=float)
        depth = (float(m.abs_pressure) - 1013.25) * 100.0 / (1025.0 * 9.81)
        if self._ekf_needs_init:
            if not att_ok or att is None:
                return
            x0 = np.zeros(12)
            x0[PHI : PSI + 1] = [att.roll, att.pitch, att.yaw]
            if np.all(np.isfinite(gyro)):
                x0[P : R + 1] = gyro
            if math.isfinite(depth):
                x0[Z] = depth
            if dvl_ok and dvl is not None:
                x0[U : W + 1] = [dvl.vx, dvl.vy, dvl.vz]
            self.ekf.reset(x0)
            self._ekf_needs_init = False
        elif prev is not None:
            dt = (t_usec - prev) * 1e-6
            # The thruster does not follow its command at once: predict with the first-order lag of the
            # vehicle file (the fins' rate limit is the controllers' own per-tick limit, so they need none).
            tau = self.cfg.vehicle.limits.thrust_time_constant_s
            self._thrust_applied += (self.u_last[2] - self._thrust_applied) * min(1.0, max(dt, 0.0) / tau)
            u_applied = np.array([self.u_last[0], self.u_last[1], self._thrust_applied])
            with contextlib.suppress(ValueError):
                self.ekf.predict(u_applied, dt)
        self.ekf.update_gyro(gyro)
        self.ekf.update_depth(depth)
        if att_ok and att is not None:
            self.ekf.update_attitude(np.array([att.roll, att.pitch, att.yaw], dtype=float))
        if dvl_ok and dvl is not None:
            self.ekf.update_dvl(np.array([dvl.vx, dvl.vy, dvl.vz], dtype=float))
        healthy = self.ekf.healthy
        if not healthy and not self.fs.estimator:
            self.fs.estimator = True
            self._ekf_needs_init = True
            self.statustext(mav.MAV_SEVERITY_CRITICAL, f"failsafe: estimator unhealthy: {self.ekf.reason}"[:50])
        elif healthy and self.fs.estimator and not self._ekf_needs_init:
            self.fs.estimator = False
            self.ctrl.reset(self.u_last)
            self.statustext(mav.MAV_SEVERITY_NOTICE, "failsafe cleared: estimator healthy")

    def _check_setpoint_timeout(self, t_s: float) -> None:
        if self.armed and not self.fs.setpoint and t_s - self._last_setpoint_s > self.params["FS_SP_TIMEOUT"]:
            self.fs.setpoint = True
            self.statustext(mav.MAV_SEVERITY_CRITICAL, "failsafe: setpoint timeout")

    # ---------------------------------------------------------------- GCS side
    def on_gcs(self, m: Message) -> None:
        kind = mav.msg_type(m)
        handler = {
            "COMMAND_LONG": self._on_command,
            "SET_ATTITUDE_TARGET": self._on_setpoint,
            "PARAM_REQUEST_LIST": self._on_param_list,
            "PARAM_REQUEST_READ": self._on_param_read,
            "PARAM_SET": self._on_param_set,
        }.get(kind)
        if handler is None:
            return
        if int(getattr(m, "target_system", 0)) not in (0, self.cfg.sysid):
            return
        if int(getattr(m, "target_component", 0)) not in (0, self.cfg.compid):
            return
        handler(m)

    def vehicle_time_s(self) -> float:
        return 0.0 if self._t_vehicle_usec is None else self._t_vehicle_usec * 1e-6

    def _on_setpoint(self, m: Message) -> None:
        q, r = float(m.body_pitch_rate), float(m.body_yaw_rate)
        if int(m.type_mask) not in ACCEPTED_MASKS:
            self.count.rejected_setpoints += 1
            self.statustext(mav.MAV_SEVERITY_WARNING, f"setpoint ignored: type_mask {int(m.type_mask):#x}")
            return
        if not (math.isfinite(q) and math.isfinite(r)) or max(abs(q), abs(r)) > MAX_RATE_RAD_S:
            self.count.rejected_setpoints += 1
            self.statustext(mav.MAV_SEVERITY_WARNING, "setpoint rejected: rate out of envelope")
            return
        self.ref[1], self.ref[2] = q, r
        self._last_setpoint_s = self.vehicle_time_s()
        if self.fs.setpoint:
            self.fs.setpoint = False
            self.statustext(mav.MAV_SEVERITY_NOTICE, "failsafe cleared: setpoint received")

    def _ack(self, m: Message, result: int) -> None:
        src_sys, src_comp = mav.source(m)
        self.gcs.send(
            mav.message(
                "COMMAND_ACK",
                command=int(m.command),
                result=result,
                progress=0,
                result_param2=0,
                target_system=src_sys,
                target_component=src_comp,
            )
        )

    def _on_command(self, m: Message) -> None:
        cmd = int(m.command)
        if cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            self._ack(m, self._arm(float(m.param1) >= 0.5, int(m.param2) == FORCE_MAGIC))
        elif cmd == mav.MAV_CMD_DO_SET_MODE:
            ok = int(m.param1) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and int(m.param2) in MODES
            if ok and self.mode != int(m.param2):
                self.mode = int(m.param2)
                self.statustext(mav.MAV_SEVERITY_INFO, f"mode {MODES[self.mode]}")
            self._ack(m, mav.MAV_RESULT_ACCEPTED if ok else mav.MAV_RESULT_DENIED)
        elif cmd == mav.MAV_CMD_DO_CHANGE_SPEED:
            speed = float(m.param2)
            if speed == -1.0:
                self._ack(m, mav.MAV_RESULT_ACCEPTED)
            elif speed == -2.0 or (math.isfinite(speed) and 0.0 <= speed <= MAX_SPEED_M_S):
                self.ref[0] = DEFAULT_SPEED_M_S if speed == -2.0 else speed
                self._ack(m, mav.MAV_RESULT_ACCEPTED)
            else:
                self._ack(m, mav.MAV_RESULT_DENIED)
        elif cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = mav.msg_name(int(m.param1))
            stream = self._streams.get(name or "")
            if stream is None:
                self._ack(m, mav.MAV_RESULT_UNSUPPORTED)
                return
            us = float(m.param2)
            stream.interval_s = stream.default_s if us == 0 else (-1.0 if us < 0 else us * 1e-6)
            stream.due = 0.0
            self._ack(m, mav.MAV_RESULT_ACCEPTED)
        elif cmd == mav.MAV_CMD_REQUEST_MESSAGE:
            name = mav.msg_name(int(m.param1))
            if name in self._streams:
                self._ack(m, mav.MAV_RESULT_ACCEPTED)
                self.send_message(name or "")
            else:
                self._ack(m, mav.MAV_RESULT_UNSUPPORTED)
        else:
            self._ack(m, mav.MAV_RESULT_UNSUPPORTED)

    def _arm(self, arm: bool, force: bool) -> int:
        if arm == self.armed:
            return mav.MAV_RESULT_ACCEPTED
        if arm and not force and (not self._link_up or self._ekf_needs_init or self.fs.estimator):
            self.statustext(mav.MAV_SEVERITY_WARNING, "arming refused: vehicle link or EKF not ready")
            return mav.MAV_RESULT_TEMPORARILY_REJECTED
        self.armed = arm
        if arm:
            self.ctrl.reset(self.u_last)
            self._last_setpoint_s = self.vehicle_time_s()
            self.statustext(mav.MAV_SEVERITY_INFO, "armed")
            self.statustext(mav.MAV_SEVERITY_INFO, f"controller {self.params.kind.value} engaged")
        else:
            self.fs.setpoint = False
            self.statustext(mav.MAV_SEVERITY_INFO, "disarmed")
        # Answer the step in hand again with the new arming state: a vehicle holding for arming moves on now.
        last = self._last_step
        if last is not None and self._t_vehicle_usec is not None:
            self._step(None, last.time_usec)
        return mav.MAV_RESULT_ACCEPTED

    # ---------------------------------------------------------------- parameters
    def _param_value(self, name: str) -> Message:
        return mav.message(
            "PARAM_VALUE",
            param_id=name,
            param_value=self.params[name],
            param_type=mav.MAV_PARAM_TYPE_REAL32,
            param_count=len(self.params),
            param_index=self.params.index(name),
        )

    def _on_param_list(self, _m: Message) -> None:
        for name in self.params.names:
            self.gcs.send(self._param_value(name))

    def _on_param_read(self, m: Message) -> None:
        idx = int(m.param_index)
        names = self.params.names
        if idx >= 0:
            if idx < len(names):
                self.gcs.send(self._param_value(names[idx]))
            return
        name = str(m.param_id).rstrip("\x00")
        if name in names:
            self.gcs.send(self._param_value(name))

    def _on_param_set(self, m: Message) -> None:
        name = str(m.param_id).rstrip("\x00")
        if name not in self.params.names:
            self.statustext(mav.MAV_SEVERITY_WARNING, f"unknown parameter {name}"[:50])
            return
        try:
            old_kind = self.params.kind
            changed = self.params[name] != self.params.set(name, float(m.param_value))
        except ParamError as exc:
            self.statustext(mav.MAV_SEVERITY_WARNING, str(exc)[:50])
        else:
            if changed and name in CONTROLLER_PARAMS:
                self.ctrl = self._build()
                self.ctrl.reset(self.u_last)
                if self.params.kind != old_kind:
                    self.statustext(mav.MAV_SEVERITY_INFO, f"controller {self.params.kind.value} engaged")
        self.gcs.send(self._param_value(name))

    def _build(self) -> Supervisor:
        ov = self.params.controller_overrides()
        return build_controller(self.params.kind, self.cfg.vehicle, ov)

    # ---------------------------------------------------------------- telemetry
    def statustext(self, severity: int, text: str) -> None:
        self.count.status.append(text)
        self.gcs.send(mav.message("STATUSTEXT", severity=severity, text=text[:50], id=0, chunk_seq=0))

    def send_message(self, name: str) -> None:
        build = getattr(self, f"_msg_{name.lower()}")
        self.gcs.send(build())

    def _msg_heartbeat(self) -> Message:
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        status = (
            mav.MAV_STATE_CRITICAL if self.fs.any else (mav.MAV_STATE_ACTIVE if self.armed else mav.MAV_STATE_STANDBY)
        )
        return mav.message(
            "HEARTBEAT",
            type=mav.MAV_TYPE_SUBMARINE,
            autopilot=mav.MAV_AUTOPILOT_GENERIC,
            base_mode=base,
            custom_mode=self.mode,
            system_status=status,
            mavlink_version=3,
        )

    def _msg_sys_status(self) -> Message:
        healthy = _SENSORS if not (self.fs.sensors or self.fs.link) else 0
        if self.fs.estimator:
            healthy &= ~2097152
        return mav.message(
            "SYS_STATUS",
            onboard_control_sensors_present=_SENSORS,
            onboard_control_sensors_enabled=_SENSORS,
            onboard_control_sensors_health=healthy,
            load=min(1000, int(self.tick.solve_us + self.tick.build_us) // 10),  # per mille of a 10 ms step
            voltage_battery=65535,
            current_battery=-1,
            battery_remaining=-1,
            drop_rate_comm=0,
            errors_comm=0,
            errors_count1=0,
            errors_count2=0,
            errors_count3=0,
            errors_count4=0,
        )

    def _msg_attitude(self) -> Message:
        x = self.ekf.x
        return mav.message(
            "ATTITUDE",
            time_boot_ms=int(self.vehicle_time_s() * 1000) & 0xFFFFFFFF,
            roll=float(x[PHI]),
            pitch=float(x[THETA]),
            yaw=float(x[PSI]),
            rollspeed=float(x[P]),
            pitchspeed=float(x[4]),
            yawspeed=float(x[R]),
        )

    def _msg_local_position_ned(self) -> Message:
        x = self.ekf.x
        v_ned = body_to_ned(x[PHI : PSI + 1]) @ x[U : W + 1]
        return mav.message(
            "LOCAL_POSITION_NED",
            time_boot_ms=int(self.vehicle_time_s() * 1000) & 0xFFFFFFFF,
            x=float(x[9]),
            y=float(x[10]),
            z=float(x[Z]),
            vx=float(v_ned[0]),
            vy=float(v_ned[1]),
            vz=float(v_ned[2]),
        )

    def _msg_servo_output_raw(self) -> Message:
        lim = self.cfg.vehicle.limits
        fin = lim.fin_max_rad
        u = self.u_last
        thrust = 1000 + 1000 * (u[2] - lim.thrust_min_n) / (lim.thrust_max_n - lim.thrust_min_n)
        servos = [1500 + 500 * u[0] / fin, 1500 + 500 * u[1] / fin, thrust] + [0.0] * 13
        fields = {f"servo{i + 1}_raw": int(min(max(round(v), 0), 65535)) for i, v in enumerate(servos)}
        return mav.message(
            "SERVO_OUTPUT_RAW", time_usec=int(self.vehicle_time_s() * 1e6) & 0xFFFFFFFF, port=0, **fields
        )

    def _msg_actuator_output_status(self) -> Message:
        act = [float(v) for v in self.u_last] + [0.0] * 29
        return mav.message(
            "ACTUATOR_OUTPUT_STATUS", time_usec=int(self.vehicle_time_s() * 1e6), active=0b111, actuator=act
        )

    def _msg_remus_mpc_status(self) -> Message:
        t = self.tick
        return mav.message(
            "REMUS_MPC_STATUS",
            time_usec=int(self.vehicle_time_s() * 1e6),
            solve_time_us=int(min(t.solve_us, 2**32 - 1)),
            qp_iterations=int(min(t.iterations, 65535)),
            solver_status=int(t.status if t.mode != Mode.NONE else Status.NOT_RUN),
            cost=float(t.cost),
            active_constraints=int(min(t.active_constraints, 65535)),
            fallback_count=self.count.fallbacks,
            controller=int(t.mode),
        )


def body_to_ned(euler_rad: Array) -> Array:
    """Rotation J1(eta2) body FRD -> NED for ZYX Euler angles (Fossen eq. 2.18)."""
    phi, theta, psi = (float(a) for a in euler_rad)
    cf, sf, ct, st, cp, sp = (
        math.cos(phi),
        math.sin(phi),
        math.cos(theta),
        math.sin(theta),
        math.cos(psi),
        math.sin(psi),
    )
    return np.array(
        [
            [cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st],
            [sp * ct, cp * cf + sf * st * sp, -cp * sf + st * sp * cf],
            [-st, ct * sf, ct * cf],
        ]
    )
