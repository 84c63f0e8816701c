"""The ground-station protocol without sockets: stream builders and their schedule, status text and rejection
rate limiting, FTP and component metadata through the station, routing by target and owner."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.app import AppConfig, controller_builder
from autopilot.control.factory import Kind, params_check
from autopilot.gcs.component_metadata import GENERAL_FILE
from autopilot.gcs.ftp import ERR_FILE_NOT_FOUND, ERR_UNKNOWN_COMMAND, FTP_ACK, FTP_NAK
from autopilot.gcs.position import Origin, geodetic_from_ned
from autopilot.gcs.protocol import GroundStation
from autopilot.gcs.status import REJECT_TEXT_PERIOD_S, StatusReporter
from autopilot.gcs.streams import MIN_STREAM_INTERVAL_S, STREAMS, LinkErrors, StreamContext, StreamSchedule
from autopilot.manager.core import StepAnswer, VehicleCore
from autopilot.manager.params import ParamTable
from autopilot.model.kinematics import J1, euler_to_quaternion
from autopilot.model.state import PSI, X, Y, Z
from autopilot.model.vehicle import load_vehicle
from messages import mav
from messages.mav import Message
from tests.support.fakes import FakeGcs

VEHICLE = load_vehicle(None)


class Outbox(FakeGcs):
    """Stands in for the GCS connection: every message is encoded (unencodable output fails) and kept."""

    def kinds(self) -> list[str]:
        return [mav.msg_type(m) for m in self.sent]


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def station() -> tuple[GroundStation, Outbox, list[StepAnswer]]:
    out, answers = Outbox(), []
    status = StatusReporter(out.send, Clock())
    params = ParamTable(Kind.PID, params_check(VEHICLE))
    core = VehicleCore(VEHICLE, params, status, controller_builder(AppConfig(vehicle=VEHICLE, params=params)))
    gs = GroundStation(
        core,
        out,
        status,
        (1, 1),
        VEHICLE.limits,
        lambda: LinkErrors(0, 0),
        answers.append,  # type: ignore[arg-type]
    )
    return gs, out, answers


def from_gcs(m: Message, src: tuple[int, int] = (255, 190)) -> Message:
    (decoded,) = mav.Codec(1, 1).decode(mav.Codec(*src).encode(m))
    return decoded


def command(cmd: int, *params: float, target: int = 1) -> Message:
    p = [*params, *[0.0] * (7 - len(params))]
    return mav.message(
        "COMMAND_LONG", target_system=target, target_component=1, command=cmd, confirmation=0,
        param1=p[0], param2=p[1], param3=p[2], param4=p[3], param5=p[4], param6=p[5], param7=p[6],
    )  # fmt: skip


def test_every_registered_builder_makes_an_encodable_message_of_its_name() -> None:
    gs, _out, _ = station()
    ctx = StreamContext(gs.core, VEHICLE.limits, 1, lambda: LinkErrors(3, 2), Origin(43.0, -70.7))
    codec = mav.Codec(1, 1)
    for name, spec in STREAMS.items():
        m = spec.build(ctx)
        assert mav.msg_type(m) == name
        codec.encode(m)


def test_global_position_is_the_ekf_position_placed_from_the_origin() -> None:
    gs, _out, _ = station()
    origin = Origin(43.0, -70.7, 2.0)
    x = np.zeros(12)
    x[X], x[Y], x[Z], x[PSI] = 1000.0, -500.0, 12.5, math.radians(90.0)
    gs.core.ekf.reset(x)
    m = STREAMS["GLOBAL_POSITION_INT"].build(
        StreamContext(gs.core, VEHICLE.limits, 1, lambda: LinkErrors(0, 0), origin)
    )
    lat, lon, _ = geodetic_from_ned(origin, 1000.0, -500.0, 12.5)
    assert (m.lat, m.lon, m.alt, m.relative_alt) == (round(lat * 1e7), round(lon * 1e7), -10500, -12500)
    assert m.hdg == 9000 and lat > 43.0 and lon < -70.7
    home = STREAMS["HOME_POSITION"].build(StreamContext(gs.core, VEHICLE.limits, 1, lambda: LinkErrors(0, 0), origin))
    assert (home.latitude, home.longitude, home.altitude) == (430000000, -707000000, 2000)


def test_sys_status_reports_the_link_errors() -> None:
    gs, _out, _ = station()
    m = STREAMS["SYS_STATUS"].build(StreamContext(gs.core, VEHICLE.limits, 1, lambda: LinkErrors(70000, 4)))
    assert m.errors_comm == 65535 and m.errors_count1 == 4


def test_the_quaternion_is_the_rotation_j1() -> None:
    phi, theta, psi = 0.3, -0.2, 2.5
    w, x, y, z = euler_to_quaternion(phi, theta, psi)
    R = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    assert np.allclose(J1(phi, theta, psi), np.array(R), rtol=0.0, atol=1e-12)


def test_schedule_paces_streams_and_honours_interval_requests() -> None:
    s = StreamSchedule()
    assert "AUTOPILOT_VERSION" not in s  # on request only
    assert "ATTITUDE" in s.telemetry_due(10.0)
    assert "ATTITUDE" not in s.telemetry_due(10.05)
    assert s.set_interval("ATTITUDE", 1.0) == mav.MAV_RESULT_ACCEPTED  # 1 us: raised to the floor
    assert s.take_due("ATTITUDE", 20.0) and s.take_due("ATTITUDE", 20.0 + MIN_STREAM_INTERVAL_S)
    assert s.set_interval("HEARTBEAT", -1.0) == mav.MAV_RESULT_DENIED
    assert s.set_interval("AUTOPILOT_VERSION", 0.0) == mav.MAV_RESULT_UNSUPPORTED
    assert s.set_interval("ODOMETRY", -1.0) == mav.MAV_RESULT_ACCEPTED and not s.take_due("ODOMETRY", 30.0)


def test_rejections_are_announced_at_most_once_per_period_then_summed() -> None:
    out, clock = Outbox(), Clock()
    status = StatusReporter(out.send, clock)
    for _ in range(5):
        status.reject("bad input")  # one reason: announced once a period, the repeats counted with it
    assert [m.text for m in out.sent] == ["bad input"]
    clock.t += REJECT_TEXT_PERIOD_S
    status.report_rejections(clock.t, signing_rejections=0)
    assert out.sent[-1].text == "bad input (x4)"
    clock.t += REJECT_TEXT_PERIOD_S
    status.report_rejections(clock.t, signing_rejections=3)
    assert out.sent[-1].text == "signing: 3 frames rejected" and list(status.history)[-1] == out.sent[-1].text


def ftp_request(opcode: int, seq: int = 7, session: int = 2) -> Message:
    payload = [seq & 0xFF, seq >> 8, session, opcode] + [0] * 247
    return from_gcs(
        mav.message("FILE_TRANSFER_PROTOCOL", target_network=0, target_system=1, target_component=1, payload=payload)
    )


@pytest.mark.parametrize(("opcode", "error"), [(6, ERR_FILE_NOT_FOUND), (7, ERR_UNKNOWN_COMMAND)])
def test_ftp_writes_are_refused_with_a_nak_answering_the_request(opcode: int, error: int) -> None:
    gs, out, _ = station()
    gs.on_message(ftp_request(opcode))
    (nak,) = out.sent
    p = list(nak.payload)
    assert p[:6] == [8, 0, 2, FTP_NAK, 1, opcode] and p[12] == error
    assert (nak.target_system, nak.target_component) == (255, 190)
    gs.on_message(ftp_request(FTP_NAK))
    assert len(out.sent) == 1  # replies are never answered


def test_component_metadata_is_requested_and_its_file_opened_over_ftp() -> None:
    gs, out, _ = station()
    gs.on_message(from_gcs(command(mav.MAV_CMD_REQUEST_MESSAGE, 397.0)))
    assert out.kinds() == ["COMMAND_ACK", "COMPONENT_METADATA"] and out.sent[0].result == mav.MAV_RESULT_ACCEPTED
    uri = out.sent[1].uri
    assert uri == f"mftp:///{GENERAL_FILE}" and out.sent[1].file_crc == gs.metadata.general_crc
    path = list(uri.removeprefix("mftp://").encode())
    payload = [7, 0, 0, 4, len(path), 0, 0, 0, 0, 0, 0, 0, *path]
    gs.on_message(from_gcs(mav.message("FILE_TRANSFER_PROTOCOL", target_network=0, target_system=1,
                                       target_component=1, payload=payload + [0] * (251 - len(payload)))))  # fmt: skip
    ack = list(out.sent[-1].payload)
    assert ack[3] == FTP_ACK and int.from_bytes(bytes(ack[12:16]), "little") == len(gs.metadata.files[GENERAL_FILE])


def test_messages_for_another_system_are_ignored() -> None:
    gs, out, _ = station()
    gs.on_message(from_gcs(command(mav.MAV_CMD_DO_SET_MODE, 1.0, 4.0, target=2)))
    assert "COMMAND_ACK" not in out.kinds()


def test_while_armed_only_the_owner_commands_but_anyone_may_ask_for_telemetry() -> None:
    gs, out, answers = station()
    gs.on_message(from_gcs(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 21196.0)))
    assert gs.core.armed and gs.core.owner == (255, 190)
    assert answers == []  # no step in hand: nothing to answer again
    out.sent.clear()
    gs.on_message(from_gcs(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0.0), src=(200, 190)))
    assert gs.core.armed and gs.core.count.foreign == 1
    assert out.sent[-1].result == mav.MAV_RESULT_DENIED
    msg_id = float(mav.msg_id("AUTOPILOT_VERSION"))
    gs.on_message(from_gcs(command(mav.MAV_CMD_REQUEST_MESSAGE, msg_id), src=(200, 190)))
    assert out.kinds()[-2:] == ["COMMAND_ACK", "AUTOPILOT_VERSION"]


def test_parameter_protocol_answers_with_param_value() -> None:
    gs, out, _ = station()
    gs.on_message(from_gcs(mav.message("PARAM_REQUEST_LIST", target_system=1, target_component=1)))
    assert out.kinds().count("PARAM_VALUE") == len(gs.core.params)
    out.sent.clear()
    gs.on_message(
        from_gcs(
            mav.message(
                "PARAM_SET", target_system=1, target_component=1, param_id="NOPE", param_value=1.0, param_type=9
            )
        )
    )
    assert "PARAM_ERROR" in [mav.msg_type(m) for m in out.sent]  # an unknown name: DOES_NOT_EXIST
    assert gs.core.count.rejected_params == 1
