"""Stream profiles per link: the radio profile fits a 57 600 baud radio with room to spare; every profile names
the same streams, all in the dialect; connection strings map to the right kind of link."""

from __future__ import annotations

import pytest

from autopilot.gcs.profiles import OFF, PROFILES, LinkKind, link_kind, link_load
from autopilot.gcs.streams import NEEDS_ORIGIN, StreamSchedule
from messages import mav

RADIO_BAUD = 57_600


@pytest.mark.parametrize("signed", [False, True])
def test_radio_profile_leaves_30_percent_of_a_57600_baud_radio(signed: bool) -> None:
    load = link_load(PROFILES[LinkKind.RADIO].intervals_s, RADIO_BAUD, signed=signed)
    assert load.line_bytes_per_s == 5760.0
    assert load.headroom >= 0.30, f"{load.bytes_per_s:.0f} B/s of {load.line_bytes_per_s:.0f}"


def test_network_profile_would_not_fit_the_radio() -> None:
    # Why the radio needs its own profile: the network streams alone take most of the line (issue 14: ~80 %).
    load = link_load(PROFILES[LinkKind.NETWORK].intervals_s, RADIO_BAUD)
    assert load.fraction > 0.7


def test_profiles_name_the_same_streams_of_the_dialect() -> None:
    names = {frozenset(p.intervals_s) for p in PROFILES.values()}
    assert len(names) == 1
    for name in next(iter(names)):
        assert mav.frame_max_len(name) > 0  # raises if the dialect has no such message
    for p in PROFILES.values():
        assert p.intervals_s["HEARTBEAT"] == 1.0  # ground stations time links out on it
        assert all(dt == OFF or dt > 0 for dt in p.intervals_s.values())


def test_off_streams_cost_nothing() -> None:
    assert link_load({"ODOMETRY": OFF}, RADIO_BAUD).bytes_per_s == 0.0
    assert link_load({"HEARTBEAT": 1.0}, RADIO_BAUD).bytes_per_s == mav.frame_max_len("HEARTBEAT")
    assert mav.frame_max_len("HEARTBEAT", signed=True) == mav.frame_max_len("HEARTBEAT") + 13


@pytest.mark.parametrize(
    ("conn", "kind"),
    [
        ("/dev/ttyUSB0,57600", LinkKind.RADIO),
        ("/dev/ttyAMA0", LinkKind.RADIO),
        ("/dev/pts/3,57600", LinkKind.RADIO),
        ("COM3", LinkKind.RADIO),
        ("udp:14550", LinkKind.NETWORK),
        ("udpout:127.0.0.1:14550", LinkKind.NETWORK),
        ("udpin:0.0.0.0:14550", LinkKind.NETWORK),
        ("tcp:127.0.0.1:5760", LinkKind.NETWORK),
        ("tcpin:0.0.0.0:5760", LinkKind.NETWORK),
    ],
)
def test_link_kind_from_the_connection_string(conn: str, kind: LinkKind) -> None:
    assert link_kind(conn) is kind


def test_a_schedule_starts_at_its_profile_and_set_message_interval_still_works() -> None:
    radio = StreamSchedule(PROFILES[LinkKind.RADIO])
    due = [name for t in (0.0, 0.1, 0.2, 0.3, 0.4, 0.5) for name in radio.telemetry_due(t)]
    assert "ODOMETRY" not in due and "ACTUATOR_OUTPUT_STATUS" not in due
    assert due.count("ATTITUDE") == 3  # 0.2 s: at 0.0 (first), 0.2 and 0.4
    assert radio.set_interval("ODOMETRY", 100_000) == mav.MAV_RESULT_ACCEPTED
    assert "ODOMETRY" in radio.telemetry_due(1.0)
    assert radio.set_interval("ODOMETRY", 0) == mav.MAV_RESULT_ACCEPTED  # back to the profile's default: off
    assert "ODOMETRY" not in [n for t in (2.0, 2.1, 2.2) for n in radio.telemetry_due(t)]


def test_streams_without_an_origin_have_no_slot() -> None:
    s = StreamSchedule(PROFILES[LinkKind.NETWORK], NEEDS_ORIGIN)
    assert "GLOBAL_POSITION_INT" not in s
    assert s.set_interval("GLOBAL_POSITION_INT", 100_000) == mav.MAV_RESULT_UNSUPPORTED
    assert "GLOBAL_POSITION_INT" in StreamSchedule(PROFILES[LinkKind.NETWORK])
