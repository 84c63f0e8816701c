"""MAVLink FTP, refused: every request is answered at once with a NAK (AUTOPILOT_VERSION does not advertise FTP),
so a ground station that tries FTP first (MAVProxy's parameter download) falls back to the parameter protocol
instead of waiting for its timeout. Opens are refused with FileNotFound, anything else with UnknownCommand."""

from __future__ import annotations

from messages import mav
from messages.mav import Message

FTP_NAK, FTP_ACK = 129, 128  # MAVLink FTP opcodes (payload byte 3)
FTP_OPEN_OPCODES = frozenset({3, 4, 6, 11, 14})  # ListDirectory, OpenFileRO, CreateFile, OpenFileWO, CalcFileCRC32
FTP_ERR_UNKNOWN_COMMAND, FTP_ERR_FILE_NOT_FOUND = 7, 10


def ftp_nak(request: Message) -> Message | None:
    """The NAK answering FILE_TRANSFER_PROTOCOL `request` (None for an ACK or NAK: replies are never answered).
    Its sequence number is the request's + 1, its session the request's, addressed to the request's sender."""
    req = list(request.payload)
    opcode = req[3]
    if opcode in (FTP_ACK, FTP_NAK):
        return None
    seq = (req[0] | req[1] << 8) + 1 & 0xFFFF
    error = FTP_ERR_FILE_NOT_FOUND if opcode in FTP_OPEN_OPCODES else FTP_ERR_UNKNOWN_COMMAND
    payload = [seq & 0xFF, seq >> 8, req[2], FTP_NAK, 1, opcode, 0, 0, 0, 0, 0, 0, error]
    src_sys, src_comp = mav.source(request)
    return mav.message(
        "FILE_TRANSFER_PROTOCOL",
        target_network=0,
        target_system=src_sys,
        target_component=src_comp,
        payload=payload + [0] * (251 - len(payload)),
    )
