"""The read-only MAVLink FTP server and the component metadata it serves, without sockets: sequence numbers,
sessions, reads and bursts up to and past the end of a file, refusals of everything else."""

from __future__ import annotations

import json
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from autopilot.gcs.component_metadata import (
    GENERAL_FILE,
    PARAMETER_FILE,
    ComponentMetadata,
    mavlink_crc32,
    parameter_file,
)
from autopilot.gcs.ftp import (
    ERR_EOF,
    ERR_FILE_NOT_FOUND,
    ERR_INVALID_SESSION,
    ERR_NO_SESSIONS,
    ERR_UNKNOWN_COMMAND,
    FTP_ACK,
    FTP_NAK,
    MAX_DATA,
    OP_BURST_READ_FILE,
    OP_LIST_DIRECTORY,
    OP_OPEN_FILE_RO,
    OP_READ_FILE,
    OP_RESET_SESSIONS,
    OP_TERMINATE_SESSION,
    PAYLOAD_LEN,
    FtpPacket,
    FtpServer,
)

CONTENT = bytes(range(256)) * 3 + b"tail"  # 772 bytes: three full packets and a short one


def request(opcode: int, seq: int = 10, session: int = 0, offset: int = 0, data: bytes = b"", size: int = -1) -> bytes:
    n = len(data) if size < 0 else size
    return FtpPacket(seq, session, opcode, n, 0, 0, offset, data).encode()


def reply(server: FtpServer, payload: bytes) -> FtpPacket:
    out = server.handle(payload, (255, 190))
    assert out is not None and len(out) == PAYLOAD_LEN
    return FtpPacket.decode(out)


def opened(server: FtpServer, name: str = "f.bin") -> int:
    r = reply(server, request(OP_OPEN_FILE_RO, data=f"/{name}".encode() + b"\0"))
    assert r.opcode == FTP_ACK
    return r.session


def test_open_answers_the_size_with_the_next_sequence_number() -> None:
    server = FtpServer({"f.bin": CONTENT})
    r = reply(server, request(OP_OPEN_FILE_RO, seq=41, data=b"/f.bin"))
    assert (r.seq, r.opcode, r.req_opcode, r.size) == (42, FTP_ACK, OP_OPEN_FILE_RO, 4)
    assert struct.unpack("<I", r.data) == (len(CONTENT),)
    assert reply(server, request(OP_OPEN_FILE_RO, seq=0xFFFF, data=b"f.bin")).seq == 0  # wraps
    nak = reply(server, request(OP_OPEN_FILE_RO, data=b"/nope"))
    assert (nak.opcode, nak.size, nak.data) == (FTP_NAK, 1, bytes([ERR_FILE_NOT_FOUND]))


def test_read_file_gives_the_bytes_at_the_offset_and_eof_past_the_end() -> None:
    server = FtpServer({"f.bin": CONTENT})
    s = opened(server)
    got = b""
    while True:
        r = reply(server, request(OP_READ_FILE, session=s, offset=len(got), size=MAX_DATA))
        if r.opcode == FTP_NAK:
            assert r.data == bytes([ERR_EOF]) and r.req_opcode == OP_READ_FILE
            break
        assert r.offset == len(got) and r.size == len(r.data) <= MAX_DATA
        got += r.data
    assert got == CONTENT
    assert reply(server, request(OP_READ_FILE, session=s, offset=10**6)).data == bytes([ERR_EOF])
    assert reply(server, request(OP_READ_FILE, session=s, offset=5, size=3)).data == CONTENT[5:8]


def test_sessions_are_checked_terminated_limited_and_reset() -> None:
    server = FtpServer({"f.bin": CONTENT}, max_sessions=2)
    a, b = opened(server), opened(server)
    assert a != b
    full = reply(server, request(OP_OPEN_FILE_RO, data=b"f.bin"))
    assert full.opcode == FTP_NAK and full.data == bytes([ERR_NO_SESSIONS])
    assert reply(server, request(OP_TERMINATE_SESSION, session=a)).opcode == FTP_ACK
    assert reply(server, request(OP_READ_FILE, session=a)).data == bytes([ERR_INVALID_SESSION])
    assert reply(server, request(OP_TERMINATE_SESSION, session=a)).data == bytes([ERR_INVALID_SESSION])
    assert reply(server, request(OP_RESET_SESSIONS)).opcode == FTP_ACK
    assert server.sessions == {}
    assert reply(server, request(OP_BURST_READ_FILE, session=b)).data == bytes([ERR_INVALID_SESSION])


def burst(server: FtpServer, session: int, offset: int = 0, seq: int = 20) -> list[FtpPacket]:
    assert server.handle(request(OP_BURST_READ_FILE, seq=seq, session=session, offset=offset, size=MAX_DATA)) is None
    packets: list[FtpPacket] = []
    while server.bursting:
        step = server.pump()
        assert 0 < len(step) <= server.burst_packets  # bounded work per loop pass
        packets += [FtpPacket.decode(p) for p, _ in step]
    return packets


def test_burst_streams_the_file_with_advancing_sequence_and_completes() -> None:
    server = FtpServer({"f.bin": CONTENT}, burst_packets=2)
    packets = burst(server, opened(server))
    assert [p.seq for p in packets] == list(range(21, 21 + len(packets)))
    assert all(p.req_opcode == OP_BURST_READ_FILE and p.opcode == FTP_ACK for p in packets)
    assert b"".join(p.data for p in packets) == CONTENT
    assert [p.burst_complete for p in packets] == [0, 0, 0, 1]  # the short last chunk ends the burst
    assert [p.offset for p in packets] == [0, 239, 478, 717]


def test_burst_of_an_exact_multiple_ends_with_eof_and_past_the_end_is_refused() -> None:
    server = FtpServer({"f.bin": bytes(2 * MAX_DATA)})
    s = opened(server)
    packets = burst(server, s)
    assert [p.opcode for p in packets] == [FTP_ACK, FTP_ACK, FTP_NAK] and packets[-1].data == bytes([ERR_EOF])
    nak = reply(server, request(OP_BURST_READ_FILE, session=s, offset=2 * MAX_DATA))
    assert nak.data == bytes([ERR_EOF]) and not server.bursting


def test_burst_packets_go_to_the_requester_and_stop_at_terminate() -> None:
    server = FtpServer({"f.bin": CONTENT}, burst_packets=1)
    s = opened(server)
    server.handle(request(OP_BURST_READ_FILE, session=s), (7, 42))
    assert [to for _, to in server.pump()] == [(7, 42)]
    server.handle(request(OP_TERMINATE_SESSION, session=s))
    assert server.pump() == [] and not server.bursting


def test_list_directory_names_every_file_with_its_size() -> None:
    server = FtpServer({"b.json": b"12345", "a.json": b"x"})
    r = reply(server, request(OP_LIST_DIRECTORY, data=b"/"))
    assert r.opcode == FTP_ACK and r.data == b"Fa.json\t1\0Fb.json\t5\0"
    assert reply(server, request(OP_LIST_DIRECTORY, offset=2, data=b"/")).data == bytes([ERR_EOF])
    assert reply(server, request(OP_LIST_DIRECTORY, data=b"/etc")).data == bytes([ERR_FILE_NOT_FOUND])


REFUSED = [(6, ERR_FILE_NOT_FOUND), (11, ERR_FILE_NOT_FOUND), (7, ERR_UNKNOWN_COMMAND), (8, ERR_UNKNOWN_COMMAND),
           (0, ERR_UNKNOWN_COMMAND), (200, ERR_UNKNOWN_COMMAND)]  # fmt: skip


@pytest.mark.parametrize(("opcode", "error"), REFUSED)
def test_writes_and_unknown_opcodes_are_refused(opcode: int, error: int) -> None:
    r = reply(FtpServer({"f.bin": CONTENT}), request(opcode, seq=3, session=2))
    assert (r.seq, r.session, r.opcode, r.req_opcode, r.data) == (4, 2, FTP_NAK, opcode, bytes([error]))


def test_replies_are_never_answered() -> None:
    server = FtpServer({"f.bin": CONTENT})
    assert server.handle(request(FTP_ACK)) is None and server.handle(request(FTP_NAK)) is None


@given(st.binary(min_size=0, max_size=PAYLOAD_LEN))
def test_any_payload_gets_at_most_one_well_formed_reply(payload: bytes) -> None:
    server = FtpServer({"f.bin": CONTENT})
    out = server.handle(payload)
    assert out is None or len(out) == PAYLOAD_LEN
    assert len(server.pump()) <= server.burst_packets


def test_mavlink_crc32_is_the_table_crc_of_px4s_generator() -> None:
    table = []
    for i in range(256):
        k = i
        for _ in range(8):
            k = (k >> 1) ^ 0xEDB88320 if k & 1 else k >> 1
        table.append(k)
    crc = 0
    for byte in CONTENT:
        crc = (crc >> 8) ^ table[(crc & 0xFF) ^ byte]
    assert mavlink_crc32(CONTENT) == crc


def test_general_metadata_names_the_parameter_file_with_its_crc() -> None:
    meta = ComponentMetadata.build("1.2.3")
    general = json.loads(meta.files[GENERAL_FILE])
    assert general["version"] == 1 and general["firmwareVersion"] == "1.2.3"
    (entry,) = general["metadataTypes"]
    assert entry == {"type": 1, "uri": f"mftp:///{PARAMETER_FILE}", "fileCrc": mavlink_crc32(parameter_file())}
    assert meta.files[PARAMETER_FILE] == parameter_file()
    params = json.loads(meta.files[PARAMETER_FILE])
    assert params["version"] == 1 and all({"name", "type"} <= p.keys() for p in params["parameters"])
    msg = meta.message(1234)
    assert (msg.uri, msg.file_crc, msg.time_boot_ms) == ("mftp:///general.json", meta.general_crc, 1234)
