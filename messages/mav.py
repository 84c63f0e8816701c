"""The one module that touches pymavlink: message construction, a MAVLink 2 codec and a connection.

Everything uses the generated REMUS dialect (messages/generated/remus.py: common.xml plus the REMUS_* messages)
and its `MAVLink` class directly, so no `MAVLINK20`/`MAVLINK_DIALECT` environment variable and no
`mavutil.set_dialect` global is involved. `pymavlink.mavutil` is imported lazily, only by `Connection`, and only
for its transports (connection strings, sockets, serial, tcp reconnect); framing, signing and counters are always
this module's `Codec`. The wire protocol is specified in messages/README.md.
"""

from __future__ import annotations

import functools
import inspect
import operator
import os
import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Final, Literal, Protocol

from messages.generated import remus as _remus

# Type alias of the generated module: pymavlink is untyped, so keep the Any in one place.
_r: Any = _remus


class Message(Protocol):
    """A MAVLink message (a pymavlink `MAVLink_message`): fields are attributes in the units of the XML;
    char[] fields read back as `str`."""

    def get_type(self) -> str: ...
    def get_msgId(self) -> int: ...
    def get_srcSystem(self) -> int: ...
    def get_srcComponent(self) -> int: ...
    def get_fieldnames(self) -> list[str]: ...
    def get_msgbuf(self) -> bytearray: ...
    def __getattr__(self, name: str) -> Any: ...


FieldValue = int | float | str | bytes | Sequence[float]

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

_SIGNING_EPOCH_S: Final = 1420070400  # MAVLink 2 signing timestamps count 10 us units since 2015-01-01 UTC
_MAX_READ: Final = 65535
_MIN_FRAME: Final = _r.HEADER_LEN_V2 + 2  # MAVLink 2 header + CRC: a frame is this plus payload (plus signature)
_SIGNATURE_LEN: Final = _r.MAVLINK_SIGNATURE_BLOCK_LEN


# --- messages ----------------------------------------------------------------------------------------------
@functools.cache
def _message_class(name: str) -> Any:
    cls = getattr(_r, f"MAVLink_{name.lower()}_message", None)
    if cls is None or getattr(cls, "msgname", None) != name:
        raise ValueError(f"unknown MAVLink message {name!r} (not in the remus dialect)")
    return cls


@functools.cache
def _char_fields(name: str) -> frozenset[str]:
    cls = _message_class(name)
    return frozenset(n for n, t in zip(cls.fieldnames, cls.fieldtypes, strict=True) if t == "char")


def message(name: str, /, **fields: FieldValue) -> Message:
    """Build message `name` (e.g. "HEARTBEAT", "REMUS_ACTUATOR") from its fields by keyword.

    All non-extension fields are required; char[] fields take `str` (encoded as ASCII, '?' for anything else).
    Raises ValueError for an unknown message name, TypeError for unknown or missing fields.
    """
    cls = _message_class(name)
    char_fields = _char_fields(name)
    if char_fields:
        fields = {
            k: v.encode("ascii", errors="replace") if k in char_fields and isinstance(v, str) else v
            for k, v in fields.items()
        }
    msg: Message = cls(**fields)
    return msg


@dataclass(frozen=True)
class _Layout:
    """What framing a message needs without pymavlink objects (from the generated class)."""

    name: str
    msg_id: int
    crc_extra: bytes
    packer: Callable[..., bytes]
    values: Callable[[dict[str, Any]], tuple[Any, ...]]
    """The field values in wire order (arrays still whole)."""
    fields: frozenset[str]
    arrays: tuple[tuple[int, int], ...]
    """(index in wire order, length) of the numeric array fields, flattened into the payload."""
    defaults: dict[str, Any]
    """Extension fields and their defaults (the only fields that may be left out)."""
    fieldnames: tuple[str, ...]


@functools.cache
def _layout(name: str) -> _Layout:
    cls = _message_class(name)
    types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    order = tuple(cls.ordered_fieldnames)
    arrays = tuple(
        (i, int(n)) for i, (f, n) in enumerate(zip(order, cls.array_lengths, strict=True)) if n and types[f] != "char"
    )
    getter = operator.itemgetter(*order)
    values = getter if len(order) > 1 else lambda d: (getter(d),)
    params = inspect.signature(cls.__init__).parameters.values()
    defaults = {p.name: p.default for p in params if p.name != "self" and p.default is not p.empty}
    return _Layout(
        name, int(cls.id), bytes((cls.crc_extra,)), cls.unpacker.pack, values, frozenset(order), arrays, defaults,
        tuple(cls.fieldnames),
    )  # fmt: skip


def _crc(data: bytes, extra: bytes) -> int:
    """MAVLink's CRC-16/MCRF4XX over `data` then the CRC_EXTRA byte (pymavlink's x25crc, fastcrc if present)."""
    if _r.mcrf4xx is not None:
        return int(_r.mcrf4xx(extra, _r.mcrf4xx(data, 0xFFFF)))
    crc = _r.x25crc(data)
    crc.accumulate(extra)
    return int(crc.crc)


_HEADER_V2: Final = struct.Struct("<BBBBBBBHB")
_CRC: Final = struct.Struct("<H")


class PackedMessage:
    """A message whose payload is packed once, at construction, without a pymavlink message object.

    For the few messages sent every lockstep step (the SITL's sensor frames): `Codec.encode` frames it
    byte-identically to the pymavlink message built from the same fields (same header, sequence number,
    MAVLink 2 trailing-zero truncation and CRC; with signing on it packs that pymavlink message instead).
    Fields read back as attributes, as given. Build with `packed_message`.
    """

    __slots__ = ("_fields", "_layout", "_payload")

    def __init__(self, layout: _Layout, fields: dict[str, Any], payload: bytes) -> None:
        self._layout, self._fields, self._payload = layout, fields, payload

    def get_type(self) -> str:
        return self._layout.name

    def get_msgId(self) -> int:
        return self._layout.msg_id

    def get_srcSystem(self) -> int:
        return 0  # as a pymavlink message not yet packed

    def get_srcComponent(self) -> int:
        return 0

    def get_fieldnames(self) -> list[str]:
        return list(self._layout.fieldnames)

    def get_msgbuf(self) -> bytearray:
        return bytearray()  # not framed yet (frames come from Codec.encode)

    def __getattr__(self, name: str) -> Any:
        try:
            return self._fields[name]
        except KeyError:
            raise AttributeError(name) from None

    def to_message(self) -> Message:
        """The equivalent pymavlink message."""
        return message(self._layout.name, **self._fields)

    def frame(self, seq: int, source_system: int, source_component: int) -> bytes:
        """The unsigned MAVLink 2 frame, exactly as pymavlink's `pack` builds it."""
        lay, payload = self._layout, self._payload
        header = _HEADER_V2.pack(
            _r.PROTOCOL_MARKER_V2, len(payload), 0, 0, seq, source_system, source_component,
            lay.msg_id & 0xFFFF, lay.msg_id >> 16,
        )  # fmt: skip
        frame = header + payload
        return frame + _CRC.pack(_crc(frame[1:], lay.crc_extra))


def packed_message(name: str, /, **fields: FieldValue) -> PackedMessage:
    """`message(name, **fields)` packed at once (see PackedMessage); the same fields are required.

    Raises ValueError for an unknown name or a value that does not fit its field, TypeError for unknown or
    missing fields."""
    lay = _layout(name)
    if fields.keys() != lay.fields:
        unknown = fields.keys() - lay.fields
        missing = sorted(lay.fields - fields.keys() - lay.defaults.keys())
        if unknown or missing:
            raise TypeError(f"{name}: unknown fields {sorted(unknown)}, missing fields {missing}")
        fields = {**lay.defaults, **fields}
    values: Sequence[Any] = lay.values(fields)
    if lay.arrays:
        flat = list(values)
        for i, n in reversed(lay.arrays):
            flat[i : i + 1] = [flat[i][j] for j in range(n)]
        values = flat
    if _char_fields(name):
        values = [v.encode("ascii", errors="replace") if isinstance(v, str) else v for v in values]
    try:
        payload = lay.packer(*values)
    except (struct.error, IndexError, TypeError) as exc:
        raise ValueError(f"cannot encode {name}: {exc}") from exc
    return PackedMessage(lay, fields, payload.rstrip(b"\0") or payload[:1])  # MAVLink 2 truncation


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


def msg_type(m: Message) -> str:
    """Message name, e.g. "HEARTBEAT"."""
    return m.get_type()


def msg_id(name: str) -> int:
    """Numeric id of message `name` (e.g. for MAV_CMD_SET_MESSAGE_INTERVAL); ValueError if unknown."""
    return int(_message_class(name).id)


def frame_max_len(name: str, *, signed: bool = False) -> int:
    """Bytes of the longest MAVLink 2 frame of message `name` (header, the whole payload with its extensions,
    CRC, and the signature if `signed`): what a link budget must allow for (trailing zeros are truncated on the
    wire, so real frames are often shorter)."""
    n: int = _MIN_FRAME + int(_message_class(name).unpacker.size)
    return n + _SIGNATURE_LEN if signed else n


def msg_name(message_id: int) -> str | None:
    """Name of the message with this id in the remus dialect, None if the dialect has no such message."""
    cls = _r.mavlink_map.get(message_id)
    return None if cls is None else str(cls.msgname)


def message_names() -> list[str]:
    """Every message name of the remus dialect (for fuzzing and tools)."""
    return sorted(str(cls.msgname) for cls in _r.mavlink_map.values())


def message_fields(name: str) -> list[tuple[str, str, int]]:
    """(field, C type, array length or 0) of message `name`, in constructor order (extensions included)."""
    cls = _message_class(name)
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))  # wire order
    return [(f, t, int(lengths[f])) for f, t in zip(cls.fieldnames, cls.fieldtypes, strict=True)]


def source(m: Message) -> tuple[int, int]:
    """(system id, component id) of the sender."""
    return m.get_srcSystem(), m.get_srcComponent()


def to_dict(m: Message) -> dict[str, Any]:
    """Field name -> value (no 'mavpackettype' key); arrays are lists, char[] are str."""
    return {name: getattr(m, name) for name in m.get_fieldnames()}


# --- codec -------------------------------------------------------------------------------------------------
class Codec:
    """MAVLink 2 encoder/decoder for one (source_system, source_component), with optional signing.

    `decode` never raises. Datagram mode (default) treats each `decode` call as whole frames, as on UDP and
    Zenoh, where one payload is one or more complete frames: a trailing partial frame is counted bad and
    dropped. Stream mode (TCP, serial) keeps a partial frame for the next call.
    Counters: `good_frames` delivered; `bad_frames` rejected chunks (garbage, bad CRC or length, truncated,
    unknown message id: unknown ids cannot be CRC- or signature-checked); with signing on also
    `good_signatures`, `bad_signatures` (signed, wrong key or replayed timestamp, rejected),
    `unsigned_rejected`, `unsigned_accepted` (let through by `allow_unsigned`, including badly signed frames
    of an allowed id: pymavlink's rule), `old_streams_rejected` (a stream this codec has not seen yet whose
    first timestamp is older than signing's start: a frame captured before a restart, replayed; also counted
    in `bad_signatures`).
    """

    def __init__(self, source_system: int, source_component: int, *, stream: bool = False) -> None:
        self._mav: Any = _r.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self._mav.robust_parsing = True  # bad data comes back as BAD_DATA instead of MAVError
        self._stream = stream
        self._allow_unsigned: Callable[[int], bool] | None = None
        self._ignored: frozenset[int] = frozenset()
        self.ignored_frames = 0
        self.good_frames = 0
        self.bad_frames = 0
        self.good_signatures = 0
        self.bad_signatures = 0
        self.unsigned_accepted = 0
        self.unsigned_rejected = 0
        self.old_streams_rejected = 0
        self._not_before = 0

    def ignore(self, message_ids: frozenset[int]) -> None:
        """Datagram mode: skip whole frames of these ids without decoding them (no CRC, signature or unpack work;
        counted in `ignored_frames`, neither good nor bad), for a receiver that has no use for them (the
        autopilot and the SITL's ground truth). Frames reached by the byte-wise fallback are decoded as usual."""
        self._ignored = frozenset(message_ids)

    @property
    def stream(self) -> bool:
        """True in stream mode (TCP, serial), False in datagram mode (UDP, Zenoh)."""
        return self._stream

    @property
    def signing(self) -> bool:
        """True when signing is enabled (outgoing frames signed, incoming frames checked)."""
        return self._mav.signing.secret_key is not None

    def encode(self, msg: Message) -> bytes:
        """One MAVLink 2 frame (signed if signing is enabled). ValueError if a field is out of range."""
        signing = self._mav.signing
        if signing.sign_outgoing:
            # Follow the wall clock (pymavlink only adds 1 per frame): a peer that restarts sees a fresh stream
            # within its 60 s acceptance window however long this side has run.
            signing.timestamp = max(signing.timestamp, _signing_now())
        if type(msg) is PackedMessage:
            if not signing.sign_outgoing:
                packed = msg.frame(self._mav.seq, self._mav.srcSystem, self._mav.srcComponent)
                self._mav.seq = (self._mav.seq + 1) % 256
                return packed
            msg = msg.to_message()
        try:
            frame: bytes = msg.pack(self._mav)
        except struct.error as exc:
            raise ValueError(f"cannot encode {msg.get_type()}: {exc}") from exc
        self._mav.seq = (self._mav.seq + 1) % 256
        return frame

    def decode(self, data: bytes) -> list[Message]:
        """Every valid message in `data`, in order; invalid frames are skipped and counted, never raised."""
        out: list[Message] = []
        chunk = data if self._stream else self._decode_whole_frames(data, out)
        while chunk or self._mav.buf_len() or self._stream:
            try:
                m = self._mav.parse_char(chunk)
            except Exception:  # robust parsing should make this unreachable; a bad frame must never escape
                self.bad_frames += 1
                self._reset()
                break
            chunk = b""
            if m is None:
                break
            if self._accept(m):
                out.append(m)
        if not self._stream and self._mav.buf_len() > 0:
            self.bad_frames += 1  # truncated frame at the end of a datagram
            self._reset()
        return out

    def _decode_whole_frames(self, data: bytes, out: list[Message]) -> bytes:
        """Datagram fast path: hand each complete MAVLink 2 frame at the front of `data` straight to pymavlink's
        `decode` (CRC, signature, unpack: the very checks `parse_char` runs on it, without its per-frame buffer
        handling); returns the rest (from the first byte that does not start such a frame) for `parse_char`."""
        mav = self._mav
        i, n = 0, len(data)
        while n - i >= _MIN_FRAME:
            if data[i] != _r.PROTOCOL_MARKER_V2 or data[i + 2] & ~_r.MAVLINK_IFLAG_SIGNED:
                break
            end = i + data[i + 1] + _MIN_FRAME + (_SIGNATURE_LEN if data[i + 2] & _r.MAVLINK_IFLAG_SIGNED else 0)
            if end > n:
                break
            if self._ignored and data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16 in self._ignored:
                self.ignored_frames += 1
                i = end
                continue
            frame = bytearray(data[i:end])
            try:
                m = mav.decode(frame)
            except _r.MAVError as exc:
                m = _r.MAVLink_bad_data(frame, exc.message)
                mav.total_receive_errors += 1
            else:
                mav.total_packets_received += 1
            mav.total_bytes_received += end - i
            if self._accept(m):
                out.append(m)
            i = end
        return data[i:] if i else data

    def enable_signing(self, key: bytes, link_id: int, allow_unsigned: Callable[[int], bool] | None = None) -> None:
        """Sign outgoing frames with the 32-byte `key` on `link_id` (0..255) and reject incoming frames not
        signed with it, except message ids for which `allow_unsigned(msg_id)` is True. The signing clock
        starts at wall-clock time (as MAVProxy's), so peers accept the new stream."""
        if len(key) != 32:
            raise ValueError(f"signing key must be 32 bytes, got {len(key)}")
        if not 0 <= link_id <= 255:
            raise ValueError(f"link_id must be 0..255, got {link_id}")
        signing = self._mav.signing
        signing.secret_key = bytes(key)
        signing.sign_outgoing = True
        signing.link_id = link_id
        signing.timestamp = max(signing.timestamp, _signing_now())
        # Replay protection across restarts: pymavlink accepts a new stream up to 60 s behind our clock, so a
        # frame captured before this process started works again once. Refuse new streams older than now.
        self._not_before = signing.timestamp
        self._mav.check_signature = self._check_signature
        self._allow_unsigned = allow_unsigned
        signing.allow_unsigned_callback = self._allow if allow_unsigned is not None else None

    def _check_signature(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        """pymavlink's check, after refusing a new stream whose timestamp predates signing's start."""
        stream = (msgbuf[-13], src_system, src_component)
        if stream not in self._mav.signing.stream_timestamps:
            low, high = struct.unpack("<IH", msgbuf[-12:-6])
            if low + (high << 32) < self._not_before:
                self.old_streams_rejected += 1
                return False
        ok: bool = type(self._mav).check_signature(self._mav, msgbuf, src_system, src_component)
        return ok

    def disable_signing(self) -> None:
        """Stop signing and accept unsigned frames again."""
        signing = self._mav.signing
        signing.secret_key = None
        signing.sign_outgoing = False
        signing.allow_unsigned_callback = None
        self._allow_unsigned = None

    def _allow(self, _mav: Any, message_id: int) -> bool:
        return self._allow_unsigned is not None and self._allow_unsigned(message_id)

    def _accept(self, m: Any) -> bool:
        kind: str = m.get_type()
        if kind == "BAD_DATA":
            if m.reason != "Invalid signature":
                self.bad_frames += 1
            elif len(m.data) > 2 and m.data[2] & _r.MAVLINK_IFLAG_SIGNED:
                self.bad_signatures += 1
            else:
                self.unsigned_rejected += 1
            return False
        if kind.startswith("UNKNOWN_"):
            self.bad_frames += 1
            return False
        self.good_frames += 1
        if self.signing:
            if m.get_signed():
                self.good_signatures += 1
            else:
                self.unsigned_accepted += 1
        return True

    def _reset(self) -> None:
        self._mav.buf = bytearray()
        self._mav.buf_index = 0
        self._mav.expected_length = _r.HEADER_LEN_V1 + 2


def _signing_now() -> int:
    return int((time.time() - _SIGNING_EPOCH_S) * 100_000)


# --- connection --------------------------------------------------------------------------------------------
@functools.cache
def _mavutil() -> Any:
    """pymavlink.mavutil, imported without leaving its environment edits (MAVLINK_DIALECT) behind."""
    saved = {k: os.environ.get(k) for k in ("MAVLINK_DIALECT", "MAVLINK20")}
    from pymavlink import mavutil

    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
    return mavutil


class Connection:
    """A MAVLink 2 link over any pymavlink connection string, speaking the remus dialect.

    Connection strings (pymavlink `mavlink_connection`):
    - `udpin:HOST:PORT` binds and listens; replies go to every peer it has heard from, so it is mute until the
      peer sends first. `udp:HOST:PORT` is the same as `udpin:` (pymavlink's legacy default, input=True).
    - `udpout:HOST:PORT` sends to HOST:PORT from an ephemeral port; replies come back to that port.
      A vehicle pushing telemetry to a GCS listening on 14550 uses `udpout:127.0.0.1:14550`.
    - `tcp:HOST:PORT` (client), `tcpin:HOST:PORT` (server), or a serial device path (with `baud`).
    Only the transport is pymavlink's: frames go through `self.codec` (counters, signing). With `tlog_path`,
    every sent and received message is logged in pymavlink's tlog format (8-byte big-endian microseconds since
    the epoch + frame), readable by `mavlogdump.py`. `tlog_clock` stamps the frames: "wall" (the wall clock, as
    every ground station does) or "vehicle" (for lockstep runs, where the vehicle runs faster than real time:
    the wall time the log was opened plus the latest vehicle time received, from any message's `time_usec` or
    `time_boot_ms`, never going back), so that a tool's time axis is the vehicle's.
    """

    def __init__(
        self,
        conn_str: str,
        source_system: int,
        source_component: int,
        *,
        baud: int = 115200,
        tlog_path: str | Path | None = None,
        tlog_clock: Literal["wall", "vehicle"] = "wall",
    ) -> None:
        mavutil = _mavutil()
        self._conn: Any = mavutil.mavlink_connection(
            conn_str, baud=baud, source_system=source_system, source_component=source_component
        )
        datagram = isinstance(self._conn, mavutil.mavudp | mavutil.mavmcast)
        self.codec = Codec(source_system, source_component, stream=not datagram)
        self._tlog: IO[bytes] | None = None
        self._exhausted = False
        self._tlog_vehicle = tlog_clock == "vehicle"
        self._tlog_epoch_us = int(time.time() * 1e6)
        self._vehicle_us = 0
        if tlog_path is not None:
            try:
                self._tlog = open(tlog_path, "wb")  # noqa: SIM115 (lives as long as the connection)
            except OSError:
                self._conn.close()
                raise

    def send(self, msg: Message) -> None:
        """Encode and send one message (socket errors are swallowed by pymavlink, as on a lossy radio)."""
        frame = self.codec.encode(msg)
        self._conn.write(frame)
        self._log(frame)

    def send_many(self, msgs: Sequence[Message]) -> None:
        """Encode several messages and send them in one write (one UDP datagram): the receiver's codec parses
        every complete frame of a datagram, and one write per batch instead of one per frame halves a
        lockstep step's wake-ups."""
        frames = [self.codec.encode(m) for m in msgs]
        if frames:
            self._conn.write(b"".join(frames))
        for frame in frames:
            self._log(frame)

    def poll(self, timeout_s: float = 0.0, spin_s: float = 0.0) -> list[Message]:
        """Every message received so far, none discarded; waits up to `timeout_s` if none is there yet
        (returns immediately when 0).

        `spin_s` > 0 (datagram links only; ignored on stream links): busy-poll with non-blocking reads for up to
        that long (within `timeout_s`) before sleeping in select. It saves the sleeping process's wake-up on
        every frame, which dominates a lockstep exchange on one host, and burns a core while waiting: use it
        only in lockstep simulation, with each spinning process on a core of its own."""
        out = self._drain()
        if out or timeout_s <= 0:
            return out
        if spin_s > 0 and not self.codec.stream:
            now = time.perf_counter()
            end = now + min(spin_s, timeout_s)
            while now < end:
                out = self._drain()
                if out:
                    return out
                os.sched_yield()  # lets a task woken on this core (the peer, the GCS player) run at once
                now = time.perf_counter()
            timeout_s -= spin_s
            if timeout_s <= 0:
                return out
        if self._conn.select(timeout_s):
            out = self._drain()
        return out

    def enable_signing(self, key: bytes, link_id: int, allow_unsigned: Callable[[int], bool] | None = None) -> None:
        """See `Codec.enable_signing`."""
        self.codec.enable_signing(key, link_id, allow_unsigned)

    def close(self) -> None:
        """Close the transport and the tlog. Idempotent."""
        self._conn.close()
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None

    def __enter__(self) -> Connection:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def poll_budget(self, max_reads: int) -> tuple[list[Message], bool]:
        """Without waiting: the messages of at most `max_reads` reads (datagrams, or stream chunks), and True
        when the budget ran out (more may be waiting: it stays in the socket for the next call, where the
        kernel drops what no longer fits). For a loop whose own work must come first."""
        self._exhausted = False
        out = self._drain(max_reads)
        return out, self._exhausted

    def discard(self, max_reads: int) -> int:
        """Without waiting: read and drop at most `max_reads` datagrams undecoded (a flood the reader has no time
        for); returns how many. A stream link (tcp, serial) drops nothing: its framing would be lost."""
        if self.codec.stream:
            return 0
        n = 0
        while n < max_reads:
            try:
                data = self._conn.recv(_MAX_READ)
            except OSError:
                break
            if not data:
                break
            n += 1
        return n

    def _drain(self, limit: int | None = None) -> list[Message]:
        out: list[Message] = []
        reads = 0
        while True:
            if limit is not None and reads >= limit:
                self._exhausted = True
                break
            reads += 1
            try:
                data = self._conn.recv(_MAX_READ)
            except OSError:  # link reset (tcp): pymavlink reconnects on the next read/write
                break
            if not data:
                break
            msgs = self.codec.decode(bytes(data))
            for m in msgs:
                if self._tlog_vehicle:
                    self._observe_vehicle_time(m)
                self._log(m.get_msgbuf())
            out.extend(msgs)
        return out

    def _observe_vehicle_time(self, m: Message) -> None:
        fields = m.get_fieldnames()
        if "time_usec" in fields:
            t = int(m.time_usec)
        elif "time_boot_ms" in fields:
            t = int(m.time_boot_ms) * 1000
        else:
            return
        if 0 < t < 2**40:  # not a Unix time (some messages carry one in time_usec), at most ~12 days of boot
            self._vehicle_us = max(self._vehicle_us, t)

    def _log(self, frame: bytes | bytearray) -> None:
        if self._tlog is not None:
            stamp = self._tlog_epoch_us + self._vehicle_us if self._tlog_vehicle else int(time.time() * 1e6)
            self._tlog.write(struct.pack(">Q", stamp) + bytes(frame))
