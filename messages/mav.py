"""The one module the rest of the code imports for MAVLink: message construction, the dialect's constants, a
MAVLink 2 codec and a connection.

Everything uses the generated REMUS dialect (messages/generated/remus.py: common.xml plus the REMUS_* messages)
and its `MAVLink` class directly, so no `MAVLINK20`/`MAVLINK_DIALECT` environment variable and no
`mavutil.set_dialect` global is involved. The pymavlink boundary is the `messages` package, split by concern:
`dialect` (the message type and construction), `packed` (messages packed once, for the per-step frames),
`codec` (framing, signing, counters), `connection` (pymavlink's transports; `pymavlink.mavutil` is imported
lazily, there only). This module re-exports them with the constants, the parameter encoding and introspection.
The wire protocol is specified in messages/README.md.
"""

from __future__ import annotations

import struct
from typing import Any, Final

from messages.codec import Codec
from messages.connection import Connection
from messages.dialect import DIALECT, MIN_FRAME_LEN, SIGNATURE_LEN, FieldValue, Message, message, message_class
from messages.packed import PackedMessage, packed_message

_r: Any = DIALECT  # short name for the constant table below

__all__ = [
    "Codec",
    "Connection",
    "FieldValue",
    "Message",
    "PackedMessage",
    "message",
    "packed_message",
]

# --- constants: re-exported from the generated dialect (values never duplicated by hand) -------------------
MAV_TYPE_SUBMARINE: Final[int] = _r.MAV_TYPE_SUBMARINE
MAV_TYPE_GCS: Final[int] = _r.MAV_TYPE_GCS
MAV_AUTOPILOT_GENERIC: Final[int] = _r.MAV_AUTOPILOT_GENERIC
MAV_AUTOPILOT_INVALID: Final[int] = _r.MAV_AUTOPILOT_INVALID
MAV_COMP_ID_AUTOPILOT1: Final[int] = _r.MAV_COMP_ID_AUTOPILOT1
MAV_FRAME_LOCAL_NED: Final[int] = _r.MAV_FRAME_LOCAL_NED
MAV_FRAME_BODY_FRD: Final[int] = _r.MAV_FRAME_BODY_FRD

MAV_MODE_FLAG_SAFETY_ARMED: Final[int] = _r.MAV_MODE_FLAG_SAFETY_ARMED
MAV_MODE_FLAG_MANUAL_INPUT_ENABLED: Final[int] = _r.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
MAV_MODE_FLAG_HIL_ENABLED: Final[int] = _r.MAV_MODE_FLAG_HIL_ENABLED
MAV_MODE_FLAG_STABILIZE_ENABLED: Final[int] = _r.MAV_MODE_FLAG_STABILIZE_ENABLED
MAV_MODE_FLAG_GUIDED_ENABLED: Final[int] = _r.MAV_MODE_FLAG_GUIDED_ENABLED
MAV_MODE_FLAG_AUTO_ENABLED: Final[int] = _r.MAV_MODE_FLAG_AUTO_ENABLED
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: Final[int] = _r.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED

MAV_STATE_UNINIT: Final[int] = _r.MAV_STATE_UNINIT
MAV_STATE_BOOT: Final[int] = _r.MAV_STATE_BOOT
MAV_STATE_CALIBRATING: Final[int] = _r.MAV_STATE_CALIBRATING
MAV_STATE_STANDBY: Final[int] = _r.MAV_STATE_STANDBY
MAV_STATE_ACTIVE: Final[int] = _r.MAV_STATE_ACTIVE
MAV_STATE_CRITICAL: Final[int] = _r.MAV_STATE_CRITICAL
MAV_STATE_EMERGENCY: Final[int] = _r.MAV_STATE_EMERGENCY
MAV_STATE_POWEROFF: Final[int] = _r.MAV_STATE_POWEROFF
MAV_STATE_FLIGHT_TERMINATION: Final[int] = _r.MAV_STATE_FLIGHT_TERMINATION

MAV_RESULT_ACCEPTED: Final[int] = _r.MAV_RESULT_ACCEPTED
MAV_RESULT_TEMPORARILY_REJECTED: Final[int] = _r.MAV_RESULT_TEMPORARILY_REJECTED
MAV_RESULT_DENIED: Final[int] = _r.MAV_RESULT_DENIED
MAV_RESULT_UNSUPPORTED: Final[int] = _r.MAV_RESULT_UNSUPPORTED
MAV_RESULT_FAILED: Final[int] = _r.MAV_RESULT_FAILED
MAV_RESULT_IN_PROGRESS: Final[int] = _r.MAV_RESULT_IN_PROGRESS

MAV_CMD_COMPONENT_ARM_DISARM: Final[int] = _r.MAV_CMD_COMPONENT_ARM_DISARM
MAV_CMD_DO_SET_MODE: Final[int] = _r.MAV_CMD_DO_SET_MODE
MAV_CMD_DO_CHANGE_SPEED: Final[int] = _r.MAV_CMD_DO_CHANGE_SPEED
MAV_CMD_SET_MESSAGE_INTERVAL: Final[int] = _r.MAV_CMD_SET_MESSAGE_INTERVAL
MAV_CMD_REQUEST_MESSAGE: Final[int] = _r.MAV_CMD_REQUEST_MESSAGE
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: Final[int] = _r.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT: Final[int] = _r.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET: Final[int] = _r.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
MAV_PROTOCOL_CAPABILITY_MAVLINK2: Final[int] = _r.MAV_PROTOCOL_CAPABILITY_MAVLINK2

MAV_PARAM_TYPE_REAL32: Final[int] = _r.MAV_PARAM_TYPE_REAL32
MAV_PARAM_TYPE_INT32: Final[int] = _r.MAV_PARAM_TYPE_INT32
MAV_PARAM_ERROR_DOES_NOT_EXIST: Final[int] = _r.MAV_PARAM_ERROR_DOES_NOT_EXIST
MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE: Final[int] = _r.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
MAV_PARAM_ERROR_READ_ONLY: Final[int] = _r.MAV_PARAM_ERROR_READ_ONLY
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE: Final[int] = _r.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
MAV_PROTOCOL_CAPABILITY_COMMAND_INT: Final[int] = _r.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
MAV_STANDARD_MODE_NON_STANDARD: Final[int] = _r.MAV_STANDARD_MODE_NON_STANDARD
MAV_STANDARD_MODE_ALTITUDE_HOLD: Final[int] = _r.MAV_STANDARD_MODE_ALTITUDE_HOLD
MAV_MODE_PROPERTY_ADVANCED: Final[int] = _r.MAV_MODE_PROPERTY_ADVANCED
MAV_MISSION_TYPE_MISSION: Final[int] = _r.MAV_MISSION_TYPE_MISSION
MAV_MISSION_ACCEPTED: Final[int] = _r.MAV_MISSION_ACCEPTED
MAV_MISSION_UNSUPPORTED: Final[int] = _r.MAV_MISSION_UNSUPPORTED
MAV_CMD_DO_SET_STANDARD_MODE: Final[int] = _r.MAV_CMD_DO_SET_STANDARD_MODE
MAV_PARAM_EXT_TYPE_REAL32: Final[int] = _r.MAV_PARAM_EXT_TYPE_REAL32
PARAM_ACK_FAILED: Final[int] = _r.PARAM_ACK_FAILED

MAV_SEVERITY_EMERGENCY: Final[int] = _r.MAV_SEVERITY_EMERGENCY
MAV_SEVERITY_ALERT: Final[int] = _r.MAV_SEVERITY_ALERT
MAV_SEVERITY_CRITICAL: Final[int] = _r.MAV_SEVERITY_CRITICAL
MAV_SEVERITY_ERROR: Final[int] = _r.MAV_SEVERITY_ERROR
MAV_SEVERITY_WARNING: Final[int] = _r.MAV_SEVERITY_WARNING
MAV_SEVERITY_NOTICE: Final[int] = _r.MAV_SEVERITY_NOTICE
MAV_SEVERITY_INFO: Final[int] = _r.MAV_SEVERITY_INFO
MAV_SEVERITY_DEBUG: Final[int] = _r.MAV_SEVERITY_DEBUG

MAV_FTP_OPCODE_TERMINATESESSION: Final[int] = _r.MAV_FTP_OPCODE_TERMINATESESSION
MAV_FTP_OPCODE_RESETSESSION: Final[int] = _r.MAV_FTP_OPCODE_RESETSESSION
MAV_FTP_OPCODE_LISTDIRECTORY: Final[int] = _r.MAV_FTP_OPCODE_LISTDIRECTORY
MAV_FTP_OPCODE_OPENFILERO: Final[int] = _r.MAV_FTP_OPCODE_OPENFILERO
MAV_FTP_OPCODE_READFILE: Final[int] = _r.MAV_FTP_OPCODE_READFILE
MAV_FTP_OPCODE_CREATEFILE: Final[int] = _r.MAV_FTP_OPCODE_CREATEFILE
MAV_FTP_OPCODE_OPENFILEWO: Final[int] = _r.MAV_FTP_OPCODE_OPENFILEWO
MAV_FTP_OPCODE_CALCFILECRC: Final[int] = _r.MAV_FTP_OPCODE_CALCFILECRC
MAV_FTP_OPCODE_BURSTREADFILE: Final[int] = _r.MAV_FTP_OPCODE_BURSTREADFILE
MAV_FTP_OPCODE_ACK: Final[int] = _r.MAV_FTP_OPCODE_ACK
MAV_FTP_OPCODE_NAK: Final[int] = _r.MAV_FTP_OPCODE_NAK
MAV_FTP_ERR_INVALIDSESSION: Final[int] = _r.MAV_FTP_ERR_INVALIDSESSION
MAV_FTP_ERR_NOSESSIONSAVAILABLE: Final[int] = _r.MAV_FTP_ERR_NOSESSIONSAVAILABLE
MAV_FTP_ERR_EOF: Final[int] = _r.MAV_FTP_ERR_EOF
MAV_FTP_ERR_UNKNOWNCOMMAND: Final[int] = _r.MAV_FTP_ERR_UNKNOWNCOMMAND
MAV_FTP_ERR_FILENOTFOUND: Final[int] = _r.MAV_FTP_ERR_FILENOTFOUND

ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE: Final[int] = _r.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE: Final[int] = _r.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE: Final[int] = _r.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE: Final[int] = _r.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE: Final[int] = _r.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE

REMUS_SOLVER_STATUS_OK: Final[int] = _r.REMUS_SOLVER_STATUS_OK
REMUS_SOLVER_STATUS_INACCURATE: Final[int] = _r.REMUS_SOLVER_STATUS_INACCURATE
REMUS_SOLVER_STATUS_FAILED: Final[int] = _r.REMUS_SOLVER_STATUS_FAILED
REMUS_SOLVER_STATUS_DEADLINE_OVERRUN: Final[int] = _r.REMUS_SOLVER_STATUS_DEADLINE_OVERRUN
REMUS_SOLVER_STATUS_NOT_RUN: Final[int] = _r.REMUS_SOLVER_STATUS_NOT_RUN
REMUS_CONTROLLER_NONE: Final[int] = _r.REMUS_CONTROLLER_NONE
REMUS_CONTROLLER_LPV_MPC: Final[int] = _r.REMUS_CONTROLLER_LPV_MPC
REMUS_CONTROLLER_PID: Final[int] = _r.REMUS_CONTROLLER_PID
REMUS_CONTROLLER_STARTUP: Final[int] = _r.REMUS_CONTROLLER_STARTUP
REMUS_SIM_COMMAND_HELLO: Final[int] = _r.REMUS_SIM_COMMAND_HELLO
REMUS_SIM_COMMAND_HELLO_ACK: Final[int] = _r.REMUS_SIM_COMMAND_HELLO_ACK
REMUS_SIM_COMMAND_RESET: Final[int] = _r.REMUS_SIM_COMMAND_RESET
REMUS_SIM_COMMAND_STOP: Final[int] = _r.REMUS_SIM_COMMAND_STOP


# --- parameters on the wire --------------------------------------------------------------------------------
_PARAM_INT_FORMATS: Final = {1: "<Bxxx", 2: "<bxxx", 3: "<Hxx", 4: "<hxx", 5: "<I", 6: "<i"}
"""MAV_PARAM_TYPE_UINT8..INT32 -> how the integer sits in param_value's four bytes (little-endian, as sent)."""


def param_to_wire(value: float, param_type: int) -> float:
    """The float to put in PARAM_VALUE / PARAM_SET.param_value for `value` of MAV_PARAM_TYPE `param_type`:
    the value itself for REAL32, the integer's bytes reinterpreted as a float for the integer types (the
    MAVLink "bytewise" encoding, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, as MAVSDK and QGC read it)."""
    fmt = _PARAM_INT_FORMATS.get(param_type)
    if fmt is None:
        return float(value)
    as_float: float = struct.unpack("<f", struct.pack(fmt, int(value)))[0]
    return as_float


def param_from_wire(wire_value: float, param_type: int) -> float:
    """The inverse of `param_to_wire`: the value a PARAM_VALUE / PARAM_SET of `param_type` carries."""
    fmt = _PARAM_INT_FORMATS.get(param_type)
    if fmt is None:
        return float(wire_value)
    as_int: int = struct.unpack(fmt, struct.pack("<f", wire_value))[0]
    return float(as_int)


# --- introspection -----------------------------------------------------------------------------------------
def msg_type(m: Message) -> str:
    """Message name, e.g. "HEARTBEAT"."""
    return m.get_type()


def msg_id(name: str) -> int:
    """Numeric id of message `name` (e.g. for MAV_CMD_SET_MESSAGE_INTERVAL); ValueError if unknown."""
    return int(message_class(name).id)


def frame_max_len(name: str, *, signed: bool = False) -> int:
    """Bytes of the longest MAVLink 2 frame of message `name` (header, the whole payload with its extensions,
    CRC, and the signature if `signed`): what a link budget must allow for (trailing zeros are truncated on the
    wire, so real frames are often shorter)."""
    n: int = MIN_FRAME_LEN + int(message_class(name).unpacker.size)
    return n + SIGNATURE_LEN if signed else n


def msg_name(message_id: int) -> str | None:
    """Name of the message with this id in the remus dialect, None if the dialect has no such message."""
    cls = _r.mavlink_map.get(message_id)
    return None if cls is None else str(cls.msgname)


def message_names() -> list[str]:
    """Every message name of the remus dialect (for fuzzing and tools)."""
    return sorted(str(cls.msgname) for cls in _r.mavlink_map.values())


def message_fields(name: str) -> list[tuple[str, str, int]]:
    """(field, C type, array length or 0) of message `name`, in constructor order (extensions included)."""
    cls = message_class(name)
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))  # wire order
    return [(f, t, int(lengths[f])) for f, t in zip(cls.fieldnames, cls.fieldtypes, strict=True)]


def source(m: Message) -> tuple[int, int]:
    """(system id, component id) of the sender."""
    return m.get_srcSystem(), m.get_srcComponent()


def to_dict(m: Message) -> dict[str, Any]:
    """Field name -> value (no 'mavpackettype' key); arrays are lists, char[] are str."""
    return {name: getattr(m, name) for name in m.get_fieldnames()}
