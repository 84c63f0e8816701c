"""The autopilot process shell: one single-threaded loop over the vehicle link and the ground-station link.

poll the vehicle link -> the sensor-step assembly -> the vehicle core -> send the REMUS_ACTUATOR; poll the GCS
link -> the ground-station protocol; housekeeping by the wall clock (HELLO until the vehicle answers, link-lost
and sensors-stale detection, rejection reports, heartbeats, telemetry), the run log, the systemd watchdog.
All control timing (EKF dt, setpoint timeout) is vehicle time (autopilot.manager.core); heartbeats are paced by
the wall clock, the 10 Hz telemetry by the wall clock or (``telemetry_clock="vehicle"``) by vehicle time.

The wire protocol is messages/README.md.
"""

from __future__ import annotations

import contextlib
import gc
import select
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from autopilot.control.base import Supervisor
from autopilot.control.factory import build_controller
from autopilot.estimation.ekf import Sensor
from autopilot.estimation.sensor_step import SensorStepAssembler
from autopilot.gcs.intake import GcsIntake
from autopilot.gcs.position import Origin
from autopilot.gcs.profiles import StreamProfile
from autopilot.gcs.protocol import GroundStation
from autopilot.gcs.status import StatusReporter
from autopilot.gcs.streams import LinkErrors
from autopilot.links.vehicle import VehicleLink
from autopilot.manager.core import StepAnswer, VehicleCore
from autopilot.manager.param_file import save_params
from autopilot.manager.params import ParamTable
from autopilot.model.state import P, R, U
from autopilot.model.vehicle import Vehicle
from autopilot.runlog import RunLogWriter
from autopilot.spin import SPIN_IDLE_S
from autopilot.watchdog import StallDetector, SystemdNotifier
from messages import mav, wire
from messages.mav import Message

ControllerHook = Callable[[Supervisor], None]
LINK_DOWN_WALL_S = 2.0
"""No sensor frame for this wall time on a link that cannot tell (UDP): the vehicle link is lost."""
HELLO_PERIOD_S = 0.2
IDLE_POLL_S = 0.002
"""Lockstep (and a link select() cannot wait on): how long a loop pass waits for the vehicle link before it looks
at the GCS link and the housekeeping again."""
REALTIME_WAIT_S = 0.01
"""Real time, both links select()able: the longest a loop pass waits for input on either link. Input on either
ends the wait at once, so the housekeeping (heartbeats, 10 Hz telemetry, the failsafe timers, all paced in tens of
ms or more) runs at least this often without ~4 empty passes a step (IDLE_POLL_S) costing CPU (issue 16)."""
PARAM_SAVE_MIN_INTERVAL_S = 1.0
"""--param-file: changed parameters are written at most this often (wall clock) and at exit, so a PARAM_SET flood
costs one fsync a second, not one per message."""
_SENSOR_TYPES = frozenset({"ATTITUDE", "REMUS_DVL", "HIL_SENSOR"})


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
    configure_controller: ControllerHook | None = None
    """Debug hook called on every controller built (at start and after a controller parameter changed): the
    fault-injection launcher of the tests (tests/support/solver_faults.py) wraps the MPC's QP solver with it."""
    log_path: Path | None = None
    """Run log CSV (RUN_LOG_COLUMNS), appended, flushed at least once per second of wall time."""
    link_warning: str | None = None
    """Sent by STATUSTEXT WARNING at start and to the first GCS heard (e.g. an unsigned link open to the network)."""
    vehicle_spin_s: float = 0.0
    """Lockstep only: busy-poll the vehicle link up to this long before sleeping (0: never; costs a core)."""
    session_id: int = 0
    """Random non-zero id of this process on the vehicle link (the `session` of REMUS_SIM_CONTROL and
    REMUS_ACTUATOR: the vehicle follows one autopilot session); 0: not given."""
    stream_profile: StreamProfile | None = None
    """Default telemetry intervals of the GCS link (gcs/profiles.py, chosen from --mavlink); None: STREAMS'."""
    origin: Origin | None = None
    """Where the NED origin is (--origin): GLOBAL_POSITION_INT and HOME_POSITION, dead reckoned; None: not sent."""
    param_file: Path | None = None
    """Parameters persisted here (--param-file), rewritten atomically after a PARAM_SET changed one (at most once
    a second, and at exit)."""


def wait_readable(fds: list[int], timeout_s: float) -> None:
    """Wait up to `timeout_s` until one of `fds` has input (an error or a signal ends the wait early)."""
    with contextlib.suppress(OSError, ValueError):  # a descriptor closed under us: the next pass reads it
        select.select(fds, [], [], timeout_s)


def controller_builder(cfg: AppConfig) -> Callable[[ParamTable], Supervisor]:
    """The controller the parameters select, passed through the config's debug hook."""

    def build(params: ParamTable) -> Supervisor:
        ctrl = build_controller(params.kind, cfg.vehicle, params.controller_overrides())
        if cfg.configure_controller is not None:
            cfg.configure_controller(ctrl)
        return ctrl

    return build


class Autopilot:
    """The process shell around the vehicle core and the ground-station protocol. `run(stop)` loops until
    `stop()` is True."""

    def __init__(self, cfg: AppConfig, gcs: mav.Connection, link: VehicleLink) -> None:
        self.cfg, self.gcs, self.link = cfg, gcs, link
        self.status = StatusReporter(gcs.send, time.monotonic)
        self.core = VehicleCore(cfg.vehicle, cfg.params, self.status, controller_builder(cfg))
        self.core.session_id = cfg.session_id
        self.status.history = self.core.count.status  # one history: the core's counters keep it
        self.station = GroundStation(
            self.core,
            gcs,
            self.status,
            (cfg.sysid, cfg.compid),
            cfg.vehicle.limits,
            self._link_errors,
            self._send_answer,
            cfg.link_warning,
            cfg.stream_profile,
            cfg.origin,
            self._params_changed if cfg.param_file is not None else None,
        )
        self._params_dirty = False
        self._params_saved_wall = -PARAM_SAVE_MIN_INTERVAL_S
        self.frames = SensorStepAssembler()
        self.intake = GcsIntake(gcs, self.on_gcs, self._vehicle_first, time.monotonic, lockstep=not cfg.realtime)
        self._sensor_wall = time.monotonic()
        self._hello_wall = 0.0
        self._hello_seq = 0
        self._heard_vehicle = False
        self._log = RunLogWriter(cfg.log_path) if cfg.log_path is not None else None
        self.stall = StallDetector()
        self._notifier = SystemdNotifier()  # no-op unless run by systemd (Type=notify, WatchdogSec=)

    def warm_up(self) -> None:
        """Compile the JIT kernels (EKF, MPC) before the links carry traffic; the state is reset afterwards."""
        ekf, ctrl = self.core.ekf, self.core.ctrl
        x = np.zeros(12)
        x[U] = 1.0
        ekf.reset(x)
        ekf.prepare_predict(np.zeros(3), 0.01)
        ekf.predict(np.zeros(3), 0.01)
        ekf.update({Sensor.GYRO: x[P : R + 1], Sensor.DEPTH: 0.0, Sensor.ATTITUDE: np.zeros(3)})
        ekf.reset()
        ctrl.reset(np.zeros(3))
        for _ in range(2):
            ctrl.step(x, np.array([1.0, 0.0, 0.0]))
        ctrl.reset(np.zeros(3))
        # Every object alive now (modules, compiled kernels, the controller) out of the cyclic collector's sight:
        # its full collections then scan only what the loop allocated since, not ~10^6 start-up objects (a
        # collection of those took 70-150 ms, ten steps, under a flood).
        gc.collect()
        gc.freeze()

    # ---------------------------------------------------------------- loop
    def run(self, stop: Callable[[], bool]) -> None:
        if self.cfg.link_warning:
            self.status.say(mav.MAV_SEVERITY_WARNING, self.cfg.link_warning)
        self._send_hello()
        self._notifier.ready()  # both links open, JIT warm: serving (waiting for the vehicle is not a hang)
        while not stop():
            fds = self._select_fds() if self.cfg.realtime else None
            if fds is not None:
                if self.intake.over_budget:  # GCS input waits for the next window: wake for the vehicle only
                    wait_readable(fds[:1], IDLE_POLL_S)
                else:  # an FTP burst is paced by loop passes (ftp_pump): it keeps the short wait while it runs
                    wait_readable(fds, IDLE_POLL_S if self.station.ftp.bursting else REALTIME_WAIT_S)
                self.serve_vehicle(0.0)
            else:
                # Busy-poll only while the vehicle is stepping (a frame within SPIN_IDLE_S): not while it is gone.
                spin = self.cfg.vehicle_spin_s if time.monotonic() - self._sensor_wall < SPIN_IDLE_S else 0.0
                self.serve_vehicle(IDLE_POLL_S, spin)
            if self.intake.serve():  # the vehicle's step first, then a bounded share of wall time for the GCS
                self.status.reject("GCS input over budget: dropped")
            self.housekeeping(time.monotonic())
            self._notifier.ping()  # rate-limited; a hung loop stops pinging and systemd restarts the service
        self._notifier.stopping()

    def _select_fds(self) -> list[int] | None:
        """The vehicle link's and the GCS link's descriptors, None unless select() can wait on both (Zenoh)."""
        fileno = getattr(self.link, "fileno", None)
        vehicle = fileno() if fileno is not None else None
        gcs = self.gcs.fileno()
        return None if vehicle is None or gcs is None else [vehicle, gcs]

    def housekeeping(self, wall: float) -> None:
        """The wall-clock duties of one loop pass at wall time `wall` (time.monotonic, s)."""
        if not self._heard_vehicle and wall - self._hello_wall >= HELLO_PERIOD_S:
            self._send_hello()
        core = self.core
        alive = self.link.peer_alive()
        lost = (alive is False and core.link_up) or (
            alive is None and core.link_up and wall - self._sensor_wall > LINK_DOWN_WALL_S
        )
        if lost and not core.fs.link:
            self._heard_vehicle = False  # say HELLO again: a restarted SITL waits for one
            core.link_lost()
        if self.cfg.realtime and core.link_up and wall - self._sensor_wall > core.params["FS_SENS_TIMEOUT"]:
            core.sensors_stale()
        self.status.report_rejections(wall, self.signing_rejections())
        if self._log is not None:
            self._log.tick()
        if self._params_dirty and wall - self._params_saved_wall >= PARAM_SAVE_MIN_INTERVAL_S:
            self._save_params(wall)
        self.station.heartbeat_due(wall)
        self.station.ftp_pump()
        if self.cfg.telemetry_clock == "wall":
            self.station.send_streams(wall)

    def signing_rejections(self) -> int:
        """GCS-link frames dropped by signing: unsigned (not allowed), wrongly signed or replayed."""
        c = self.gcs.codec
        return c.unsigned_rejected + c.bad_signatures

    def vehicle_bad_frames(self) -> int:
        """Malformed, truncated, unknown-id or badly signed frames dropped on the vehicle link (0 if unknown)."""
        codec = getattr(self.link, "codec", None)
        if not isinstance(codec, mav.Codec):
            return 0
        return codec.bad_frames + codec.bad_signatures + codec.unsigned_rejected

    def _link_errors(self) -> LinkErrors:
        return LinkErrors(self.gcs.codec.bad_frames + self.vehicle_bad_frames(), self.signing_rejections())

    def serve_vehicle(self, timeout_s: float, spin_s: float = 0.0) -> None:
        """Poll the vehicle link (waiting up to `timeout_s`) and answer what came, unless the loop was stopped
        since the last poll (real time: the frames are then stale, see on_stall)."""
        msgs = self.link.poll(timeout_s, spin_s)
        pause = self.stall.observe(time.monotonic())
        if pause is not None and self.cfg.realtime:
            self.on_stall(pause)
            return
        for m in msgs:
            self.on_vehicle(m)

    def on_stall(self, pause_s: float) -> None:
        """The loop was stopped for `pause_s` (real time; a lockstep vehicle waits for us, nothing went stale):
        the sensor frames queued meanwhile are dropped unread, and the core re-initialises from the next step."""
        self.link.poll(0.0)
        self.frames = SensorStepAssembler()
        self._sensor_wall = time.monotonic()  # the pause was ours, not the link's
        self.core.stalled(pause_s)

    def _vehicle_first(self) -> None:
        self.serve_vehicle(0.0)

    def _send_hello(self) -> None:
        self._hello_wall = time.monotonic()
        t = self.core.time_usec()
        self.link.send(
            mav.message(
                "REMUS_SIM_CONTROL",
                time_usec=t,
                step=t // wire.STEP_USEC,
                command=mav.REMUS_SIM_COMMAND_HELLO,
                seq=self._hello_seq,
                session=self.cfg.session_id,
            )
        )
        self._hello_seq += 1

    # ---------------------------------------------------------------- vehicle side
    def on_vehicle(self, m: Message) -> None:
        try:
            self._on_vehicle(m)
        except Exception as exc:  # a malformed frame must never stop the loop: count, report, drop
            self.core.count.handler_errors += 1
            self.status.reject(f"vehicle {mav.msg_type(m)} dropped: {type(exc).__name__}"[:50])

    def _on_vehicle(self, m: Message) -> None:
        kind = mav.msg_type(m)
        if kind == "REMUS_SIM_CONTROL":
            if m.command == mav.REMUS_SIM_COMMAND_HELLO_ACK:
                self._heard_vehicle = True
            elif m.command == mav.REMUS_SIM_COMMAND_RESET:
                self.core.restart("vehicle reset")
            return
        if kind not in _SENSOR_TYPES:
            return
        self._heard_vehicle = True
        invalid = self.frames.invalid
        step = self.frames.offer(m, kind)
        self.core.count.invalid_sensors += self.frames.invalid - invalid
        if step is None:
            return
        self._sensor_wall = time.monotonic()
        answer = self.core.on_sensor_step(step)
        self.link.send(answer.actuator)
        if answer.repeat:
            return
        # Everything below is off the lockstep's critical path: the vehicle is already integrating the step.
        self.core.prepare_next_step()
        if answer.fresh:
            if self._log is not None:
                self._log_row(answer)
            if self.cfg.telemetry_clock == "vehicle":
                self.station.send_streams(answer.time_usec * 1e-6)

    def _params_changed(self) -> None:
        """A PARAM_SET changed a value: written by the next housekeeping pass (PARAM_SAVE_MIN_INTERVAL_S)."""
        self._params_dirty = True

    def _save_params(self, wall: float) -> None:
        """Persist the parameter table (--param-file); a failed write is reported and retried a second later."""
        assert self.cfg.param_file is not None
        self._params_saved_wall = wall
        try:
            save_params(self.cfg.param_file, self.core.params)
        except OSError as exc:
            self.status.reject(f"param file not written: {exc.strerror or exc}"[:50])
            return
        self._params_dirty = False

    def _send_answer(self, answer: StepAnswer) -> None:
        """A step answered again outside a sensor step (arming): sent, then the next predict prepared."""
        self.link.send(answer.actuator)
        self.core.prepare_next_step()

    def _log_row(self, answer: StepAnswer) -> None:
        assert self._log is not None
        core = self.core
        t = core.tick
        vals = [f"{answer.time_usec * 1e-6:.4f}", *(f"{v:.9g}" for v in core.ekf.x), *(f"{v:.9g}" for v in core.ref)]
        vals += [*(f"{v:.9g}" for v in answer.u), str(int(answer.armed_cmd)), str(int(t.mode)), str(int(t.status))]
        vals += [str(int(t.fallback)), str(core.fs.bits), *(f"{v:.6g}" for v in core.fins.residual)]
        vals.append(f"{t.solve_us:.1f}")
        self._log.row(vals)

    # ---------------------------------------------------------------- GCS side
    def on_gcs(self, m: Message) -> None:
        self.station.on_message(m)

    def send_message(self, name: str) -> None:
        self.station.send_message(name)

    def close(self) -> None:
        """Write changed parameters, close the run log (the links belong to the caller)."""
        if self._params_dirty:
            self._save_params(time.monotonic())
        if self._log is not None:
            self._log.close()
            self._log = None
