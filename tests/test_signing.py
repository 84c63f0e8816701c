"""MAVLink 2 signing: the key file rules and the unsigned-exposure warning (against a running autopilot:
tests/processes/test_signing.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from autopilot.cli import exposure_warning
from autopilot.cli import main as autopilot_main
from autopilot.links.signing import SigningKeyError, load_signing_key
from autopilot.links.vehicle import exposed_host
from messages import codec, mav
from sitl.setpoints import command
from tests.support.keys import KEY, PASSPHRASE, PASSPHRASE_KEY, key_file

# ------------------------------------------------------------------------------------------------ key files

FORCE = 21196.0  # COMMAND_LONG param2 that forces arming


def test_key_file_passphrase_is_hashed_like_mavproxy(tmp_path: Path) -> None:
    assert load_signing_key(key_file(tmp_path, f"{PASSPHRASE}\n".encode())) == PASSPHRASE_KEY
    assert load_signing_key(key_file(tmp_path, PASSPHRASE.encode(), name="k2")) == PASSPHRASE_KEY


def test_key_file_of_32_bytes_is_the_raw_key(tmp_path: Path) -> None:
    raw = bytes(range(32))
    assert load_signing_key(key_file(tmp_path, raw)) == raw


@pytest.mark.parametrize(
    ("data", "mode", "why"),
    [
        (b"a long enough passphrase\n", 0o640, "group/others"),
        (b"a long enough passphrase\n", 0o604, "group/others"),
        (b"short\n", 0o600, "too short"),
        (b"", 0o600, "too short"),
        (b"\xff\xfe\x00" * 5, 0o600, "neither"),
    ],
)
def test_bad_key_files_are_refused_naming_the_file(tmp_path: Path, data: bytes, mode: int, why: str) -> None:
    p = key_file(tmp_path, data, mode)
    with pytest.raises(SigningKeyError, match=why) as err:
        load_signing_key(p)
    assert str(p) in str(err.value)


def test_missing_key_file_is_refused_and_the_autopilot_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "nope.key"
    with pytest.raises(SigningKeyError, match=r"nope\.key"):
        load_signing_key(missing)
    assert autopilot_main(["--vehicle", "udpout:127.0.0.1:9", "--signing-key", str(missing)]) == 2
    assert "nope.key" in capsys.readouterr().err


def test_exposed_host_finds_links_reachable_from_the_network() -> None:
    assert exposed_host("udpin:0.0.0.0:14550") == "0.0.0.0"
    assert exposed_host("tcpin:192.168.1.5:5760") == "192.168.1.5"
    assert exposed_host("udpout:10.0.0.2:14550") == "10.0.0.2"
    assert exposed_host("udpin::14550") == "0.0.0.0"
    assert exposed_host("udpout:127.0.0.1:14550") is None
    assert exposed_host("tcp:localhost:5760") is None
    assert exposed_host("/dev/ttyUSB0") is None


# ------------------------------------------------------------------------------------------------ processes


def test_unsigned_link_open_to_the_network_is_warned_about(tmp_path: Path) -> None:
    """The warning path without opening a non-loopback socket: exposed_host drives it (stderr + STATUSTEXT)."""
    text = exposure_warning("udpin:0.0.0.0:14550", None)
    assert text is not None and "WITHOUT MAVLink signing" in text and "0.0.0.0" in text
    assert exposure_warning("udpin:0.0.0.0:14550", PASSPHRASE_KEY) is None
    assert exposure_warning("udpout:127.0.0.1:14550", None) is None


# ------------------------------------------------------------------------------------------- replay after a restart
def test_a_frame_signed_before_the_receiver_started_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    clock = iter(range(1_000_000, 10**9, 1000))
    monkeypatch.setattr(codec, "_signing_now", lambda: next(clock))
    before_restart = mav.Codec(1, 1)  # the autopilot that was running: accepts it once
    before_restart.enable_signing(KEY, 0)
    gcs = mav.Codec(255, 190)
    gcs.enable_signing(KEY, 0)
    captured = gcs.encode(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, FORCE))
    restarted = mav.Codec(1, 1)  # the autopilot after a restart, same key: started after the capture
    restarted.enable_signing(KEY, 0)
    assert len(before_restart.decode(captured)) == 1
    assert restarted.decode(captured) == []
    assert restarted.old_streams_rejected == 1 and restarted.bad_signatures == 1
    fresh = gcs.encode(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, FORCE))
    assert len(restarted.decode(fresh)) == 1  # the live ground station is not locked out
