"""The ground-station protocol over the vehicle core: routing by target and owner, COMMAND_LONG, setpoints, the
parameter protocol, telemetry streams and the FTP NAK. It sends on the GCS connection it is given and owns no
clock but the wall time the shell passes in."""

from __future__ import annotations

from collections.abc import Callable

from autopilot.gcs.ftp import ftp_nak
from autopilot.gcs.status import StatusReporter
from autopilot.gcs.streams import STREAMS, LinkErrors, StreamContext, StreamSchedule
from autopilot.manager.core import StepAnswer, VehicleCore
from autopilot.manager.params import ParamError
from autopilot.manager.setpoints import TimedSetpoint, finite
from autopilot.model.vehicle import Limits
from messages import mav
from messages.mav import Message

FORCE_MAGIC = 21196
"""MAV_CMD_COMPONENT_ARM_DISARM param2 that forces arming."""
ACCEPTED_MASKS = (0x80, 0x81, 0xC0, 0xC1)
"""SET_ATTITUDE_TARGET type_masks taken (attitude ignored; roll rate and thrust may be ignored)."""
CONTROL_MESSAGES = frozenset({"COMMAND_LONG", "SET_ATTITUDE_TARGET", "REMUS_TIMED_SETPOINT", "PARAM_SET"})
TELEMETRY_COMMANDS = frozenset(
    {mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES}
)
"""Commands any GCS may send while another one owns the vehicle (they change no motion)."""


class GroundStation:
    """Answers one GCS link for the core. `send_answer` sends a step answer the core gave outside a sensor step
    (arming re-answers the step in hand) to the vehicle."""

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
    ) -> None:
        self.core, self.conn, self.status = core, conn, status
        self.sysid, self.compid = ids
        self.schedule = StreamSchedule()
        self._ctx = StreamContext(core, limits, self.sysid, link_errors)
        self._send_answer = send_answer
        self._link_warning = link_warning
        self._heard = False
        self._handlers: dict[str, Callable[[Message], None]] = {
            "COMMAND_LONG": self._on_command,
            "SET_ATTITUDE_TARGET": self._on_setpoint,
            "REMUS_TIMED_SETPOINT": self._on_timed_setpoint,
            "PARAM_REQUEST_LIST": self._on_param_list,
            "PARAM_REQUEST_READ": self._on_param_read,
            "PARAM_SET": self._on_param_set,
            "FILE_TRANSFER_PROTOCOL": self._on_ftp,
        }

    # ---------------------------------------------------------------- routing
    def on_message(self, m: Message) -> None:
        kind = mav.msg_type(m)
        if not self._heard:
            self._heard = True
            if self._link_warning:
                self.status.say(mav.MAV_SEVERITY_WARNING, self._link_warning)
        handler = self._handlers.get(kind)
        if handler is None:
            return
        if int(getattr(m, "target_system", 0)) not in (0, self.sysid):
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

    def _from_owner(self, m: Message, kind: str) -> bool:
        """While armed only the GCS that armed may command, send setpoints or write parameters; any GCS may ask
        for telemetry. A foreign command gets COMMAND_ACK DENIED, a foreign PARAM_SET the unchanged value."""
        src, owner = mav.source(m), self.core.owner
        if owner is None or src == owner:
            return True
        if kind == "COMMAND_LONG" and int(m.command) in TELEMETRY_COMMANDS:
            return True
        self.core.count.foreign += 1
        self.status.reject(f"ignored GCS {src[0]}/{src[1]}: owner {owner[0]}/{owner[1]}")
        if kind == "COMMAND_LONG":
            self._ack(m, mav.MAV_RESULT_DENIED)
        elif kind == "PARAM_SET":
            name = str(m.param_id).rstrip("\x00")
            if name in self.core.params.names:
                self.conn.send(self._param_value(name))
        return False

    # ---------------------------------------------------------------- setpoints
    def _on_setpoint(self, m: Message) -> None:
        q, r = float(m.body_pitch_rate), float(m.body_yaw_rate)
        if int(m.type_mask) not in ACCEPTED_MASKS:
            self.core.reject_setpoint(f"setpoint ignored: type_mask {int(m.type_mask):#x}")
        elif not finite(*m.q, m.body_roll_rate, q, r, m.thrust):
            self.core.reject_setpoint("setpoint rejected: non-finite field")
        else:
            self.core.live_rates(q, r)

    def _on_timed_setpoint(self, m: Message) -> None:
        sp = TimedSetpoint(
            int(m.time_usec), float(m.speed_m_s), float(m.pitch_rate_rad_s), float(m.yaw_rate_rad_s), mav.source(m)
        )
        self.core.timed_setpoint(sp)

    # ---------------------------------------------------------------- commands
    def _ack(self, m: Message, result: int) -> None:
        src_sys, src_comp = mav.source(m)
        self.conn.send(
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
        params = [float(getattr(m, f"param{i}")) for i in range(1, 8)]
        if not finite(*params):
            self.core.count.rejected_commands += 1
            self.status.reject(f"command {cmd} denied: non-finite param")
            self._ack(m, mav.MAV_RESULT_DENIED)
            return
        core = self.core
        if cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            outcome = core.arm(params[0] >= 0.5, params[1] == FORCE_MAGIC, mav.source(m))
            if outcome.answer is not None:
                self._send_answer(outcome.answer)
            self._ack(m, outcome.result)
        elif cmd == mav.MAV_CMD_DO_SET_MODE:
            ok = bool(int(m.param1) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) and core.set_mode(int(m.param2))
            self._ack(m, mav.MAV_RESULT_ACCEPTED if ok else mav.MAV_RESULT_DENIED)
        elif cmd == mav.MAV_CMD_DO_CHANGE_SPEED:
            self._ack(m, mav.MAV_RESULT_ACCEPTED if core.change_speed(float(m.param2)) else mav.MAV_RESULT_DENIED)
        elif cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._ack(m, self.schedule.set_interval(mav.msg_name(int(m.param1)) or "", float(m.param2)))
        elif cmd == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(m, mav.MAV_RESULT_ACCEPTED)
            self.send_message("AUTOPILOT_VERSION")
        elif cmd == mav.MAV_CMD_REQUEST_MESSAGE:
            name = mav.msg_name(int(m.param1)) or ""
            if name in STREAMS:
                self._ack(m, mav.MAV_RESULT_ACCEPTED)
                self.send_message(name)
            else:
                self._ack(m, mav.MAV_RESULT_UNSUPPORTED)
        else:
            self._ack(m, mav.MAV_RESULT_UNSUPPORTED)

    # ---------------------------------------------------------------- parameters
    def _param_value(self, name: str) -> Message:
        params = self.core.params
        return mav.message(
            "PARAM_VALUE",
            param_id=name,
            param_value=params[name],
            param_type=mav.MAV_PARAM_TYPE_REAL32,
            param_count=len(params),
            param_index=params.index(name),
        )

    def _on_param_list(self, _m: Message) -> None:
        for name in self.core.params.names:
            self.conn.send(self._param_value(name))

    def _on_param_read(self, m: Message) -> None:
        idx = int(m.param_index)
        names = self.core.params.names
        if idx >= 0:
            if idx < len(names):
                self.conn.send(self._param_value(names[idx]))
            return
        name = str(m.param_id).rstrip("\x00")
        if name in names:
            self.conn.send(self._param_value(name))

    def _on_param_set(self, m: Message) -> None:
        name = str(m.param_id).rstrip("\x00")
        core = self.core
        if name not in core.params.names:
            core.count.rejected_params += 1
            self.status.reject(f"unknown parameter {name!r}"[:50])
            return
        if int(m.param_type) != mav.MAV_PARAM_TYPE_REAL32:
            core.count.rejected_params += 1
            self.status.reject(f"{name}: param_type {int(m.param_type)} is not REAL32"[:50])
            self.conn.send(self._param_value(name))
            return
        try:
            core.set_param(name, float(m.param_value))
        except ParamError as exc:
            core.count.rejected_params += 1
            self.status.reject(str(exc)[:50])
        self.conn.send(self._param_value(name))

    def _on_ftp(self, m: Message) -> None:
        nak = ftp_nak(m)
        if nak is not None:
            self.conn.send(nak)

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
