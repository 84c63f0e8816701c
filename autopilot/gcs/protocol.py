"""The ground-station protocol over the vehicle core: routing by target and owner, COMMAND_LONG, setpoints, the
parameter protocol, telemetry streams, component metadata and its read-only FTP server. It sends on the GCS
connection it is given and owns no clock but the wall time the shell passes in."""

from __future__ import annotations

from collections.abc import Callable

from autopilot.gcs.commands import CommandParamError, command_params, params_of_command_int
from autopilot.gcs.component_metadata import ComponentMetadata
from autopilot.gcs.ftp import FtpServer
from autopilot.gcs.mode_messages import available_modes
from autopilot.gcs.position import Origin
from autopilot.gcs.profiles import StreamProfile
from autopilot.gcs.status import StatusReporter
from autopilot.gcs.streams import NEEDS_ORIGIN, STREAMS, VERSION, LinkErrors, StreamContext, StreamSchedule
from autopilot.manager.core import StepAnswer, VehicleCore
from autopilot.manager.modes import ModeRequestError, requested_mode, sticks_from_manual_control, sticks_from_rc
from autopilot.manager.params import ParamError
from autopilot.manager.setpoints import TimedSetpoint, finite
from autopilot.model.vehicle import Limits
from messages import mav, wire
from messages.mav import Message

FORCE_MAGIC = 21196
"""MAV_CMD_COMPONENT_ARM_DISARM param2 that forces arming."""
CONTROL_MESSAGES = frozenset(
    {
        "COMMAND_LONG",
        "COMMAND_INT",
        "SET_ATTITUDE_TARGET",
        "REMUS_TIMED_SETPOINT",
        "PARAM_SET",
        "MANUAL_CONTROL",
        "RC_CHANNELS_OVERRIDE",
    }
)
TELEMETRY_COMMANDS = frozenset(
    {mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES}
)
"""Commands any GCS may send while another one owns the vehicle (they change no motion)."""


class GroundStation:
    """Answers one GCS link for the core. `send_answer` sends a step answer the core gave outside a sensor step
    (arming re-answers the step in hand) to the vehicle. `profile`: the link's stream profile; `origin`: where
    the NED origin is (None: no GLOBAL_POSITION_INT or HOME_POSITION); `params_changed`: called after a PARAM_SET
    changed a value (the shell persists the table)."""

    def __init__(
        self,
        core: VehicleCore,
        conn: mav.Connection,
        status: StatusReporter,
        ids: tuple[int, int],
        limits: Limits,
        link_errors: Callable[[], LinkErrors],
        send_answer: Callable[[StepAnswer], None],
        link_warning: str | None = None,
        profile: StreamProfile | None = None,
        origin: Origin | None = None,
        params_changed: Callable[[], None] | None = None,
    ) -> None:
        self.core, self.conn, self.status = core, conn, status
        self.sysid, self.compid = ids
        self._unavailable = NEEDS_ORIGIN if origin is None else frozenset()
        self.schedule = StreamSchedule(profile, self._unavailable)
        self._ctx = StreamContext(core, limits, self.sysid, link_errors, origin)
        self._params_changed = params_changed
        self._send_answer = send_answer
        self._link_warning = link_warning
        self._heard = False
        self._twin_warned = False
        self.metadata = ComponentMetadata.build(".".join(map(str, VERSION)))
        self.ftp = FtpServer(self.metadata.files)
        self._handlers: dict[str, Callable[[Message], None]] = {
            "COMMAND_LONG": self._on_command,
            "COMMAND_INT": self._on_command_int,
            "SET_ATTITUDE_TARGET": self._on_setpoint,
            "REMUS_TIMED_SETPOINT": self._on_timed_setpoint,
            "MANUAL_CONTROL": self._on_manual_control,
            "RC_CHANNELS_OVERRIDE": self._on_rc_override,
            "PARAM_REQUEST_LIST": self._on_param_list,
            "PARAM_REQUEST_READ": self._on_param_read,
            "PARAM_SET": self._on_param_set,
            "PARAM_EXT_REQUEST_LIST": self._on_param_ext,
            "PARAM_EXT_REQUEST_READ": self._on_param_ext,
            "PARAM_EXT_SET": self._on_param_ext,
            "MISSION_REQUEST_LIST": self._on_mission_request_list,
            "MISSION_COUNT": self._on_mission_count,
            "MISSION_CLEAR_ALL": self._on_mission_clear_all,
            "LOG_REQUEST_LIST": self._on_log_request_list,
            "FILE_TRANSFER_PROTOCOL": self._on_ftp,
        }

    # ---------------------------------------------------------------- routing
    def on_message(self, m: Message) -> None:
        kind = mav.msg_type(m)
        if not self._heard:
            self._heard = True
            if self._link_warning:
                self.status.say(mav.MAV_SEVERITY_WARNING, self._link_warning)
        if kind == "HEARTBEAT" and mav.source(m)[0] == self.sysid and int(m.type) != mav.MAV_TYPE_GCS:
            self._another_vehicle_with_our_id(m)
        handler = self._handlers.get(kind)
        if handler is None:
            return
        if int(getattr(m, "target_system", getattr(m, "target", 0))) not in (0, self.sysid):
            return
        if int(getattr(m, "target_component", 0)) not in (0, self.compid):
            return
        if kind in CONTROL_MESSAGES and not self._from_owner(m, kind):
            return
        try:
            handler(m)
        except Exception as exc:  # a malformed message must never stop the loop: count, report, drop
            self.core.count.handler_errors += 1
            self.status.reject(f"{kind} dropped: {type(exc).__name__}"[:50])

    def _another_vehicle_with_our_id(self, m: Message) -> None:
        """A vehicle's HEARTBEAT with our system id on the GCS link: two autopilots answer as one; counted, and
        warned about once (CRITICAL: a ground station cannot tell whose telemetry and ACKs it gets)."""
        self.core.count.twin_heartbeats += 1
        if not self._twin_warned:
            self._twin_warned = True
            sysid, compid = mav.source(m)
            self.status.say(mav.MAV_SEVERITY_CRITICAL, f"another vehicle uses sysid {sysid} (comp {compid})"[:50])

    def _from_owner(self, m: Message, kind: str) -> bool:
        """While armed only the GCS that armed may command, send setpoints or write parameters; any GCS may ask
        for telemetry. A foreign command gets COMMAND_ACK DENIED, a foreign PARAM_SET the unchanged value."""
        src, owner = mav.source(m), self.core.owner
        if owner is None or src == owner:
            return True
        if kind in ("COMMAND_LONG", "COMMAND_INT") and int(m.command) in TELEMETRY_COMMANDS:
            return True
        self.core.count.foreign += 1
        self.status.reject(f"ignored GCS {src[0]}/{src[1]}: owner {owner[0]}/{owner[1]}")
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._ack(m, mav.MAV_RESULT_DENIED)
        elif kind == "PARAM_SET":
            name = str(m.param_id).rstrip("\x00")
            if name in self.core.params.names:
                self.conn.send(self._param_value(name))
        return False

    # ---------------------------------------------------------------- setpoints
    def _on_setpoint(self, m: Message) -> None:
        q, r = float(m.body_pitch_rate), float(m.body_yaw_rate)
        if int(m.type_mask) not in wire.SETPOINT_TYPE_MASKS:
            self.core.reject_setpoint(f"setpoint ignored: type_mask {int(m.type_mask):#x}")
        elif not finite(q, r) or (not int(m.type_mask) & 0x40 and not finite(m.thrust)):  # ignored fields: anything
            self.core.reject_setpoint("setpoint rejected: non-finite field")
        else:
            self.core.live_rates(q, r, mav.source(m))

    def _on_manual_control(self, m: Message) -> None:
        self.core.sticks(sticks_from_manual_control(int(m.x), int(m.z), int(m.r)), mav.source(m))

    def _on_rc_override(self, m: Message) -> None:
        channels = [int(getattr(m, f"chan{i}_raw")) for i in range(1, 9)]
        self.core.sticks(sticks_from_rc(channels, self.core.pilot.sticks), mav.source(m))

    def _on_timed_setpoint(self, m: Message) -> None:
        sp = TimedSetpoint(
            int(m.time_usec), float(m.speed_m_s), float(m.pitch_rate_rad_s), float(m.yaw_rate_rad_s), mav.source(m)
        )
        self.core.timed_setpoint(sp)

    # ---------------------------------------------------------------- commands
    def _reply(self, m: Message, kind: str, **fields: mav.FieldValue) -> None:
        """Send message `kind` with `fields`, addressed to the sender of `m`."""
        src_sys, src_comp = mav.source(m)
        self.conn.send(mav.message(kind, target_system=src_sys, target_component=src_comp, **fields))

    def _ack(self, m: Message, result: int) -> None:
        self._reply(m, "COMMAND_ACK", command=int(m.command), result=result, progress=0, result_param2=0)

    def _on_command(self, m: Message) -> None:
        self._command(m, [float(getattr(m, f"param{i}")) for i in range(1, 8)])

    def _on_command_int(self, m: Message) -> None:
        """COMMAND_INT: the same commands as COMMAND_LONG (params 5 and 6 are integers x, y)."""
        p1, p2, p3, p4 = (float(getattr(m, f"param{i}")) for i in range(1, 5))
        self._command(m, params_of_command_int(p1, p2, p3, p4, int(m.x), int(m.y), float(m.z)))

    def _refuse(self, m: Message, result: int, why: str) -> None:
        """A command refused: the reason by STATUSTEXT (rate-limited per reason), then the ACK."""
        self.core.count.rejected_commands += 1
        self.status.reject(why[:50])
        self._ack(m, result)

    def _command(self, m: Message, raw: list[float]) -> None:
        cmd = int(m.command)
        try:
            params = command_params(cmd, raw)
        except CommandParamError as exc:
            self._refuse(m, mav.MAV_RESULT_DENIED, str(exc))
            return
        core = self.core
        if cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            outcome = core.arm(params[0] >= 0.5, params[1] == FORCE_MAGIC, mav.source(m))
            if outcome.answer is not None:
                self._send_answer(outcome.answer)
            self._ack(m, outcome.result)
        elif cmd == mav.MAV_CMD_DO_SET_MODE:
            try:
                mode = requested_mode(int(params[0]), int(params[1]), int(params[2]))
            except ModeRequestError as exc:
                self._refuse(m, mav.MAV_RESULT_DENIED, str(exc))
                return
            core.set_mode(mode)
            self._ack(m, mav.MAV_RESULT_ACCEPTED)
            self.send_message("CURRENT_MODE")
        elif cmd == mav.MAV_CMD_DO_CHANGE_SPEED:
            why = core.change_speed(params[1], mav.source(m))
            if why is None:
                self._ack(m, mav.MAV_RESULT_ACCEPTED)
            else:
                self.status.reject(why[:50])
                self._ack(m, mav.MAV_RESULT_DENIED)
        elif cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._ack(m, self.schedule.set_interval(mav.msg_name(int(params[0])) or "", params[1]))
        elif cmd == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(m, mav.MAV_RESULT_ACCEPTED)
            self.send_message("AUTOPILOT_VERSION")
        elif cmd == mav.MAV_CMD_REQUEST_MESSAGE:
            self._request_message(m, int(params[0]), int(params[1]))
        else:
            self._refuse(m, mav.MAV_RESULT_UNSUPPORTED, f"command {cmd} not supported")

    def _request_message(self, m: Message, message_id: int, param2: int) -> None:
        name = mav.msg_name(message_id) or ""
        if name == "AVAILABLE_MODES":
            try:
                msgs = available_modes(param2)
            except ValueError as exc:
                self._refuse(m, mav.MAV_RESULT_DENIED, str(exc))
                return
            self._ack(m, mav.MAV_RESULT_ACCEPTED)
            for msg in msgs:
                self.conn.send(msg)
        elif name == "COMPONENT_METADATA":
            self._ack(m, mav.MAV_RESULT_ACCEPTED)
            self.conn.send(self.metadata.message(wire.boot_ms(self.core.time_usec())))
        elif name in STREAMS and name not in self._unavailable:
            self._ack(m, mav.MAV_RESULT_ACCEPTED)
            self.send_message(name)
        else:
            self._refuse(m, mav.MAV_RESULT_UNSUPPORTED, f"message {message_id} not available")

    # ---------------------------------------------------------------- parameters
    def _param_type(self, name: str) -> int:
        return mav.MAV_PARAM_TYPE_INT32 if self.core.params.spec(name).integer else mav.MAV_PARAM_TYPE_REAL32

    def _param_value(self, name: str) -> Message:
        """PARAM_VALUE of `name`: integer parameters as INT32 in the bytewise encoding (AUTOPILOT_VERSION says
        MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), the others as REAL32."""
        params = self.core.params
        ptype = self._param_type(name)
        return mav.message(
            "PARAM_VALUE",
            param_id=name,
            param_value=mav.param_to_wire(params[name], ptype),
            param_type=ptype,
            param_count=len(params),
            param_index=params.index(name),
        )

    def _param_error(self, m: Message, name: str, index: int, error: int) -> None:
        """PARAM_ERROR: the parameter protocol's answer to a request it cannot serve (never silence)."""
        self._reply(m, "PARAM_ERROR", param_id=name, param_index=index, error=error)

    def _on_param_list(self, _m: Message) -> None:
        for name in self.core.params.names:
            self.conn.send(self._param_value(name))

    def _on_param_read(self, m: Message) -> None:
        idx = int(m.param_index)
        names = self.core.params.names
        name = str(m.param_id).rstrip("\x00")
        if idx >= 0:
            if idx < len(names):
                self.conn.send(self._param_value(names[idx]))
                return
        elif name in names:
            self.conn.send(self._param_value(name))
            return
        self.status.reject(f"unknown parameter {name!r}" if idx < 0 else f"no parameter index {idx}")
        self._param_error(m, name, idx, mav.MAV_PARAM_ERROR_DOES_NOT_EXIST)

    def _on_param_set(self, m: Message) -> None:
        name = str(m.param_id).rstrip("\x00")
        core = self.core
        if name not in core.params.names:
            core.count.rejected_params += 1
            self.status.reject(f"unknown parameter {name!r}"[:50])
            self._param_error(m, name, -1, mav.MAV_PARAM_ERROR_DOES_NOT_EXIST)
            return
        ptype, integer = int(m.param_type), core.params.spec(name).integer
        if ptype != mav.MAV_PARAM_TYPE_REAL32 and not (integer and ptype == mav.MAV_PARAM_TYPE_INT32):
            core.count.rejected_params += 1
            want = "INT32 or REAL32" if integer else "REAL32"
            self.status.reject(f"{name}: param_type {ptype}, want {want}"[:50])
            self.conn.send(self._param_value(name))
            return
        before = core.params[name]
        try:
            core.set_param(name, mav.param_from_wire(float(m.param_value), ptype))
        except ParamError as exc:
            core.count.rejected_params += 1
            self.status.reject(str(exc)[:50])
        self.conn.send(self._param_value(name))
        if core.params[name] != before and self._params_changed is not None:
            self._params_changed()

    def _on_param_ext(self, m: Message) -> None:
        """The extended parameter protocol (cameras) is not offered: PARAM_EXT_ACK PARAM_ACK_FAILED at once, so a
        ground station falls back to the PARAM_* protocol instead of waiting."""
        self.conn.send(
            mav.message(
                "PARAM_EXT_ACK",
                param_id=str(getattr(m, "param_id", "")).rstrip("\x00"),
                param_value="",
                param_type=int(getattr(m, "param_type", mav.MAV_PARAM_EXT_TYPE_REAL32)),
                param_result=mav.PARAM_ACK_FAILED,
            )
        )
        self.status.reject("PARAM_EXT not supported: use PARAM_*")

    # ---------------------------------------------------------------- missions and logs: none, said at once
    def _mission_ack(self, m: Message, result: int) -> None:
        self._reply(m, "MISSION_ACK", type=result, mission_type=int(m.mission_type))

    def _on_mission_request_list(self, m: Message) -> None:
        """No mission on board: MISSION_COUNT 0 (the download ends there)."""
        self._reply(m, "MISSION_COUNT", count=0, mission_type=int(m.mission_type))

    def _on_mission_count(self, m: Message) -> None:
        """Mission upload: not supported (MISSION_ACK UNSUPPORTED); an empty upload is accepted."""
        self._mission_ack(m, mav.MAV_MISSION_ACCEPTED if int(m.count) == 0 else mav.MAV_MISSION_UNSUPPORTED)
        if int(m.count):
            self.status.reject("missions not supported")

    def _on_mission_clear_all(self, m: Message) -> None:
        self._mission_ack(m, mav.MAV_MISSION_ACCEPTED)

    def _on_log_request_list(self, m: Message) -> None:
        """No onboard logs (the run log is a file on the vehicle computer): one LOG_ENTRY with id 0 and
        num_logs 0, as the log protocol says for an empty list."""
        self.conn.send(mav.message("LOG_ENTRY", id=0, num_logs=0, last_log_num=0, time_utc=0, size=0))

    def _on_ftp(self, m: Message) -> None:
        source = mav.source(m)
        reply = self.ftp.handle(bytes(m.payload), source)
        if reply is not None:
            self._send_ftp(reply, source)  # a burst it started is sent by ftp_pump, once per loop pass

    def _send_ftp(self, payload: bytes, to: tuple[int, int]) -> None:
        self.conn.send(
            mav.message(
                "FILE_TRANSFER_PROTOCOL", target_network=0, target_system=to[0], target_component=to[1],
                payload=list(payload),
            )
        )  # fmt: skip

    def ftp_pump(self) -> None:
        """The next few packets of a running FTP burst (bounded: called once per loop pass)."""
        for payload, to in self.ftp.pump():
            self._send_ftp(payload, to)

    # ---------------------------------------------------------------- telemetry
    def send_message(self, name: str) -> None:
        """Build and send message `name` (STREAMS) now."""
        try:
            self.conn.send(STREAMS[name].build(self._ctx))
        except ValueError as exc:  # a field out of its wire range (a bug): never let telemetry stop the loop
            self.core.count.handler_errors += 1
            self.status.reject(f"{name} not sent: {exc}"[:50])

    def heartbeat_due(self, wall: float) -> None:
        if self.schedule.take_due("HEARTBEAT", wall):
            self.send_message("HEARTBEAT")

    def send_streams(self, now: float) -> None:
        """The telemetry streams (all but HEARTBEAT) due at `now`, in one datagram: one write, so one wake-up of
        the ground station instead of one per message (a GCS parses every frame of a datagram)."""
        due = self.schedule.telemetry_due(now)
        if len(due) == 1:
            self.send_message(due[0])
        elif due:
            try:
                self.conn.send_many([STREAMS[name].build(self._ctx) for name in due])
            except ValueError:  # a field out of its wire range (a bug): one by one, so only that one is lost
                for name in due:
                    self.send_message(name)
