"""MAVLink FTP, read-only, over a fixed table of in-memory files (the component metadata): OpenFileRO, ReadFile,
BurstReadFile, TerminateSession, ResetSessions and ListDirectory of the root. Every other request is answered at
once with a NAK: opens for writing with FileNotFound, anything else with UnknownCommand, so a ground station that
tries FTP for something we do not serve (MAVProxy's `@PARAM/param.pck`) falls back at once instead of waiting for
its timeout.

Wire format (mavlink.io "File Transfer Protocol"; PX4's mavlink_ftp.cpp and ArduPilot's AP_Filesystem serve the
same): FILE_TRANSFER_PROTOCOL.payload is a 12-byte header, little-endian

    0 seq_number u16 · 2 session u8 · 3 opcode u8 · 4 size u8 · 5 req_opcode u8 · 6 burst_complete u8 ·
    7 padding u8 · 8 offset u32 · 12 data[239]

A reply's seq_number is the request's + 1, its req_opcode the request's opcode; a NAK carries the error code in
data[0] (size 1). A burst is a stream of ACKs with advancing seq_number from the requested offset; the chunk that
ends short of a full packet carries burst_complete = 1, and a burst that starts at or reaches the end of the file
ends with NAK EndOfFile (ArduPilot's convention; pymavlink's mavftp and MAVSDK read both).

`FtpServer` is pure (no sockets, no clock): `handle` answers one request payload, `pump` sends the next few
packets of a running burst. The shell calls `pump` once per loop pass, so a burst costs at most
`burst_packets` packets per pass: the control loop comes first.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping
from dataclasses import dataclass

from messages import mav

HEADER = struct.Struct("<HBBBBBBI")
PAYLOAD_LEN = 251
MAX_DATA = PAYLOAD_LEN - HEADER.size  # 239

# opcodes (payload byte 3) and error codes (NAK data[0]): the dialect's MAV_FTP_OPCODE and MAV_FTP_ERR enums
OP_TERMINATE_SESSION, OP_RESET_SESSIONS = mav.MAV_FTP_OPCODE_TERMINATESESSION, mav.MAV_FTP_OPCODE_RESETSESSION
OP_LIST_DIRECTORY, OP_OPEN_FILE_RO = mav.MAV_FTP_OPCODE_LISTDIRECTORY, mav.MAV_FTP_OPCODE_OPENFILERO
OP_READ_FILE, OP_BURST_READ_FILE = mav.MAV_FTP_OPCODE_READFILE, mav.MAV_FTP_OPCODE_BURSTREADFILE
FTP_ACK, FTP_NAK = mav.MAV_FTP_OPCODE_ACK, mav.MAV_FTP_OPCODE_NAK
# The opens (and the CRC, which names a file) not served: FileNotFound. ListDirectory and OpenFileRO are served.
FTP_REFUSED_OPENS = frozenset(
    {mav.MAV_FTP_OPCODE_CREATEFILE, mav.MAV_FTP_OPCODE_OPENFILEWO, mav.MAV_FTP_OPCODE_CALCFILECRC}
)
ERR_INVALID_SESSION, ERR_NO_SESSIONS = mav.MAV_FTP_ERR_INVALIDSESSION, mav.MAV_FTP_ERR_NOSESSIONSAVAILABLE
ERR_EOF, ERR_UNKNOWN_COMMAND, ERR_FILE_NOT_FOUND = (
    mav.MAV_FTP_ERR_EOF,
    mav.MAV_FTP_ERR_UNKNOWNCOMMAND,
    mav.MAV_FTP_ERR_FILENOTFOUND,
)


@dataclass(frozen=True)
class FtpPacket:
    """One decoded FILE_TRANSFER_PROTOCOL payload."""

    seq: int
    session: int
    opcode: int
    size: int
    req_opcode: int
    burst_complete: int
    offset: int
    data: bytes

    @classmethod
    def decode(cls, payload: bytes) -> FtpPacket:
        raw = bytes(payload).ljust(PAYLOAD_LEN, b"\0")
        seq, session, opcode, size, req_opcode, burst, _pad, offset = HEADER.unpack_from(raw)
        return cls(seq, session, opcode, size, req_opcode, burst, offset, raw[HEADER.size : HEADER.size + size])

    def encode(self) -> bytes:
        """The 251-byte payload; `size` is sent as given (a read request carries a size and no data)."""
        head = HEADER.pack(
            self.seq & 0xFFFF, self.session, self.opcode, self.size, self.req_opcode, self.burst_complete, 0,
            self.offset,
        )  # fmt: skip
        return (head + self.data).ljust(PAYLOAD_LEN, b"\0")


def _path(data: bytes) -> str:
    """A request's path: up to the first NUL, without leading slashes (the URI `mftp:///x` names `/x`)."""
    return data.split(b"\0", 1)[0].decode("utf-8", "replace").lstrip("/")


@dataclass
class _Burst:
    session: int
    offset: int
    seq: int
    chunk: int
    source: tuple[int, int]


class FtpServer:
    """Read-only MAVLink FTP over `files` (name → content; names without a leading slash, one flat directory).
    At most `max_sessions` files open at once; a burst sends at most `burst_packets` packets per `pump`."""

    def __init__(self, files: Mapping[str, bytes], max_sessions: int = 4, burst_packets: int = 4) -> None:
        self.files = dict(files)
        self.max_sessions = max_sessions
        self.burst_packets = burst_packets
        self.sessions: dict[int, str] = {}
        self._burst: _Burst | None = None

    @property
    def bursting(self) -> bool:
        return self._burst is not None

    def handle(self, payload: bytes, source: tuple[int, int] = (0, 0)) -> bytes | None:
        """The reply payload to request `payload` from `source` (system, component); None for an ACK or NAK
        (replies are never answered) and for a burst that started (its packets come from `pump`)."""
        req = FtpPacket.decode(payload)
        if req.opcode in (FTP_ACK, FTP_NAK):
            return None
        if req.opcode == OP_OPEN_FILE_RO:
            return self._open(req)
        if req.opcode == OP_READ_FILE:
            return self._read(req)
        if req.opcode == OP_BURST_READ_FILE:
            return self._start_burst(req, source)
        if req.opcode == OP_TERMINATE_SESSION:
            if self.sessions.pop(req.session, None) is None:
                return _nak(req, ERR_INVALID_SESSION)
            if self._burst is not None and self._burst.session == req.session:
                self._burst = None
            return _ack(req)
        if req.opcode == OP_RESET_SESSIONS:
            self.sessions.clear()
            self._burst = None
            return _ack(req)
        if req.opcode == OP_LIST_DIRECTORY:
            return self._list(req)
        return _nak(req, ERR_FILE_NOT_FOUND if req.opcode in FTP_REFUSED_OPENS else ERR_UNKNOWN_COMMAND)

    def _open(self, req: FtpPacket) -> bytes:
        name = _path(req.data)
        if name not in self.files:
            return _nak(req, ERR_FILE_NOT_FOUND)
        free = next((s for s in range(256) if s not in self.sessions), None)
        if free is None or len(self.sessions) >= self.max_sessions:
            return _nak(req, ERR_NO_SESSIONS)
        self.sessions[free] = name
        return _ack(req, session=free, data=struct.pack("<I", len(self.files[name])))

    def _reading(self, req: FtpPacket) -> tuple[bytes, int] | bytes:
        """For a ReadFile or BurstReadFile request: the session's file and the chunk length asked for (a size
        of 0 or over MAX_DATA means MAX_DATA), or the NAK that refuses it (no such session, offset at the end)."""
        name = self.sessions.get(req.session)
        if name is None:
            return _nak(req, ERR_INVALID_SESSION)
        content = self.files[name]
        if req.offset >= len(content):
            return _nak(req, ERR_EOF)
        return content, req.size if 0 < req.size <= MAX_DATA else MAX_DATA

    def _read(self, req: FtpPacket) -> bytes:
        reading = self._reading(req)
        if not isinstance(reading, tuple):
            return reading
        content, n = reading
        return _ack(req, offset=req.offset, data=content[req.offset : req.offset + n])

    def _start_burst(self, req: FtpPacket, source: tuple[int, int]) -> bytes | None:
        reading = self._reading(req)
        if not isinstance(reading, tuple):
            return reading
        self._burst = _Burst(req.session, req.offset, req.seq + 1, reading[1], source)  # a new burst replaces the old
        return None

    def pump(self) -> list[tuple[bytes, tuple[int, int]]]:
        """The next packets of the running burst (at most `burst_packets`), each with its destination."""
        b = self._burst
        if b is None:
            return []  # every loop pass asks: nothing to build
        out: list[tuple[bytes, tuple[int, int]]] = []
        content = self.files[self.sessions[b.session]]
        while b is not None and len(out) < self.burst_packets:
            data = content[b.offset : b.offset + b.chunk]
            if not data:
                pkt = FtpPacket(b.seq, b.session, FTP_NAK, 1, OP_BURST_READ_FILE, 0, b.offset, bytes([ERR_EOF]))
                done = True
            else:
                done = len(data) < b.chunk
                pkt = FtpPacket(b.seq, b.session, FTP_ACK, len(data), OP_BURST_READ_FILE, int(done), b.offset, data)
                b.offset += len(data)
                b.seq = b.seq + 1 & 0xFFFF
            out.append((pkt.encode(), b.source))
            if done:
                self._burst = b = None
        return out

    def _list(self, req: FtpPacket) -> bytes:
        if _path(req.data) not in ("", "."):
            return _nak(req, ERR_FILE_NOT_FOUND)
        entries = [f"F{name}\t{len(content)}".encode() + b"\0" for name, content in sorted(self.files.items())]
        if req.offset >= len(entries):
            return _nak(req, ERR_EOF)
        data = b""
        for entry in entries[req.offset :]:
            if len(data) + len(entry) > MAX_DATA:
                break
            data += entry
        return _ack(req, offset=req.offset, data=data)


def _ack(req: FtpPacket, *, session: int | None = None, offset: int = 0, data: bytes = b"") -> bytes:
    s = req.session if session is None else session
    return FtpPacket(req.seq + 1, s, FTP_ACK, len(data), req.opcode, 0, offset, data).encode()


def _nak(req: FtpPacket, error: int) -> bytes:
    return FtpPacket(req.seq + 1, req.session, FTP_NAK, 1, req.opcode, 0, 0, bytes([error])).encode()
