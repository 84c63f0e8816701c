"""What ground stations ask for at connect time: AUTOPILOT_VERSION, and MAVLink FTP (read-only component metadata:
anything else is NAKed at once so that they fall back to the parameter protocol without waiting). The autopilot
core in-process."""

from __future__ import annotations

import pytest

from autopilot.app import Autopilot
from autopilot.gcs.streams import VERSION
from messages import mav
from messages.mav import Message
from sitl.setpoints import command
from tests.support.fakes import FakeGcs, from_gcs, make_core


@pytest.fixture
def core() -> tuple[Autopilot, FakeGcs]:
    app, gcs, _link = make_core()
    return app, gcs


def sent(gcs: FakeGcs, kind: str) -> list[Message]:
    return [m for m in gcs.sent if mav.msg_type(m) == kind]


@pytest.mark.parametrize(
    "request_msg",
    [
        command(mav.MAV_CMD_REQUEST_MESSAGE, float(mav.msg_id("AUTOPILOT_VERSION"))),
        command(mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1.0),
    ],
)
def test_autopilot_version_on_request(core: tuple[Autopilot, FakeGcs], request_msg: Message) -> None:
    app, gcs = core
    app.on_gcs(from_gcs(request_msg))
    (ack,) = sent(gcs, "COMMAND_ACK")
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    (version,) = sent(gcs, "AUTOPILOT_VERSION")
    assert version.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert version.capabilities & mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    assert version.flight_sw_version >> 8 == VERSION[0] << 16 | VERSION[1] << 8 | VERSION[2]


def ftp(seq: int, session: int, opcode: int) -> Message:
    payload = [seq & 0xFF, seq >> 8, session, opcode] + [0] * 247
    return mav.message("FILE_TRANSFER_PROTOCOL", target_network=0, target_system=1, target_component=1, payload=payload)


# OpenFileRO of no file: FileNotFound; Read and Terminate of a session never opened: InvalidSession; CreateFile:
# FileNotFound; WriteFile: UnknownCommand
@pytest.mark.parametrize(("opcode", "error"), [(4, 10), (5, 4), (1, 4), (6, 10), (7, 7)])
def test_ftp_requests_get_an_immediate_nak(core: tuple[Autopilot, FakeGcs], opcode: int, error: int) -> None:
    app, gcs = core
    app.on_gcs(from_gcs(ftp(0xFFFF, 3, opcode)))
    (reply,) = sent(gcs, "FILE_TRANSFER_PROTOCOL")
    p = list(reply.payload)
    assert (reply.target_system, reply.target_component) == (255, 190)
    assert p[0] | p[1] << 8 == 0  # seq + 1, wrapped
    assert (p[2], p[3], p[4], p[5], p[12]) == (3, 129, 1, opcode, error)  # session, NAK, size, req_opcode, error


def test_ftp_replies_are_not_answered(core: tuple[Autopilot, FakeGcs]) -> None:
    app, gcs = core
    for opcode in (128, 129):
        app.on_gcs(from_gcs(ftp(1, 0, opcode)))
    assert not sent(gcs, "FILE_TRANSFER_PROTOCOL")
