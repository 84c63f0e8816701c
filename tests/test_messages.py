"""The REMUS MAVLink dialect, its generated code, messages.mav's Codec and Connection."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from messages import mav
from messages.generated import remus
from tests.support.keys import KEY
from tests.support.messages import heartbeat, mpc_status, poll_until

REPO = Path(__file__).resolve().parent.parent
CUSTOM = {"REMUS_MPC_STATUS": 42000, "REMUS_DVL": 42001, "REMUS_ACTUATOR": 42002, "REMUS_SIM_CONTROL": 42003}

_INTS = {"uint8_t": 8, "uint16_t": 16, "uint32_t": 32, "uint64_t": 64}


def field_values(name: str) -> st.SearchStrategy[dict[str, Any]]:
    """Any valid value for every field of message `name`, from the dialect's own field types."""
    cls: Any = getattr(remus, f"MAVLink_{name.lower()}_message")
    fields: dict[str, st.SearchStrategy[Any]] = {}
    for field, kind in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        if kind == "float":
            fields[field] = st.floats(width=32, allow_nan=False)
        else:
            fields[field] = st.integers(0, 2 ** _INTS[kind] - 1)
    return st.fixed_dictionaries(fields)


# --- generated code ----------------------------------------------------------------------------------------


def test_custom_message_ids() -> None:
    assert {name: mav.msg_id(name) for name in CUSTOM} == CUSTOM
    assert mav.msg_name(42002) == "REMUS_ACTUATOR"
    assert mav.msg_name(41999) is None
    with pytest.raises(ValueError, match="unknown MAVLink message"):
        mav.message("NOT_A_MESSAGE")


# --- codec -------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(CUSTOM))
@given(data=st.data())
def test_custom_message_round_trip(name: str, data: st.DataObject) -> None:
    fields = data.draw(field_values(name))
    frame = mav.Codec(1, 1).encode(mav.message(name, **fields))
    assert frame[0] == 0xFD  # MAVLink 2
    decoder = mav.Codec(255, 190)
    (m,) = decoder.decode(frame)
    assert mav.msg_type(m) == name
    assert mav.to_dict(m) == fields
    assert mav.source(m) == (1, 1)
    assert (decoder.good_frames, decoder.bad_frames) == (1, 0)


def test_char_fields_take_str() -> None:
    codec = mav.Codec(1, 1)
    text = mav.message("STATUSTEXT", severity=mav.MAV_SEVERITY_INFO, text="armed")
    param = mav.message("PARAM_VALUE", param_id="MPC_Q_U", param_value=2.5, param_type=9, param_count=1, param_index=0)
    decoded = mav.Codec(255, 190).decode(codec.encode(text) + codec.encode(param))
    assert [m.text for m in decoded[:1]] == ["armed"]
    assert decoded[1].param_id == "MPC_Q_U"


def test_out_of_range_field_is_a_value_error() -> None:
    with pytest.raises(ValueError, match="cannot encode"):
        mav.Codec(1, 1).encode(mpc_status(time_usec=-1))


@given(garbage=st.binary(max_size=300))
def test_garbage_never_raises_and_resyncs(garbage: bytes) -> None:
    clean = bytes(b for b in garbage if b not in (0xFD, 0xFE))  # no frame markers: cannot swallow the frame
    decoder = mav.Codec(255, 190)
    assert isinstance(decoder.decode(garbage), list)
    (m,) = decoder.decode(clean + mav.Codec(1, 1).encode(heartbeat()))
    assert mav.msg_type(m) == "HEARTBEAT"
    assert decoder.bad_frames >= (1 if clean else 0)


def test_truncated_frames_are_counted_and_dropped() -> None:
    frame = mav.Codec(1, 1).encode(mpc_status())
    decoder = mav.Codec(255, 190)
    for n in range(1, len(frame)):
        assert decoder.decode(frame[:n]) == []
        assert decoder.bad_frames == n
    assert len(decoder.decode(frame)) == 1  # the parser state is clean after each datagram


def test_stream_mode_joins_split_frames() -> None:
    frame = mav.Codec(1, 1).encode(mpc_status())
    decoder = mav.Codec(255, 190, stream=True)
    assert decoder.decode(frame[:7]) == []
    assert [mav.msg_type(m) for m in decoder.decode(frame[7:])] == ["REMUS_MPC_STATUS"]
    assert decoder.bad_frames == 0


def test_every_single_bit_flip_is_rejected() -> None:
    frame = mav.Codec(1, 1).encode(mpc_status())
    decoder = mav.Codec(255, 190)
    for bit in range(8 * len(frame)):
        flipped = bytearray(frame)
        flipped[bit // 8] ^= 1 << (bit % 8)
        before = decoder.bad_frames
        assert decoder.decode(bytes(flipped)) == [], bit
        assert decoder.bad_frames > before, bit
    assert decoder.good_frames == 0


# --- signing -----------------------------------------------------------------------------------------------
def signed(key: bytes = KEY, link_id: int = 0) -> mav.Codec:
    codec = mav.Codec(1, 1)
    codec.enable_signing(key, link_id)
    return codec


def test_signed_frames_need_the_same_key() -> None:
    receiver = mav.Codec(255, 190)
    receiver.enable_signing(KEY, 1)
    frame = signed().encode(mpc_status())
    assert [mav.msg_type(m) for m in receiver.decode(frame)] == ["REMUS_MPC_STATUS"]
    assert receiver.decode(frame) == []  # replay: the signature timestamp must increase
    assert receiver.decode(signed(key=bytes(32)).encode(mpc_status())) == []
    assert receiver.decode(mav.Codec(1, 1).encode(mpc_status())) == []
    assert (receiver.good_signatures, receiver.bad_signatures, receiver.unsigned_rejected) == (1, 2, 1)
    assert (receiver.good_frames, receiver.bad_frames) == (1, 0)


def test_allow_unsigned_lets_chosen_ids_through() -> None:
    receiver = mav.Codec(255, 190)
    receiver.enable_signing(KEY, 1, allow_unsigned=lambda msg_id: msg_id == 0)
    plain = mav.Codec(1, 1)
    assert len(receiver.decode(plain.encode(heartbeat()))) == 1
    assert receiver.decode(plain.encode(mpc_status())) == []
    assert (receiver.unsigned_accepted, receiver.unsigned_rejected) == (1, 1)
    receiver.disable_signing()
    assert len(receiver.decode(plain.encode(mpc_status()))) == 1


def test_signing_key_must_be_32_bytes() -> None:
    with pytest.raises(ValueError, match="32 bytes"):
        mav.Codec(1, 1).enable_signing(b"short", 0)


# --- connection --------------------------------------------------------------------------------------------


def test_udp_pair_exchanges_messages(udp_pair: tuple[mav.Connection, mav.Connection]) -> None:
    gcs, autopilot = udp_pair
    assert gcs.poll(0) == []  # non-blocking when nothing is there
    autopilot.send(heartbeat())
    autopilot.send(mpc_status())
    got = poll_until(gcs, "REMUS_MPC_STATUS")
    assert [mav.msg_type(m) for m in got] == ["HEARTBEAT", "REMUS_MPC_STATUS"]  # none discarded
    assert got[0].type == mav.MAV_TYPE_SUBMARINE and mav.source(got[0]) == (1, 1)
    gcs.send(mav.message("STATUSTEXT", severity=mav.MAV_SEVERITY_INFO, text="hi"))  # udpin answers its peer
    assert [m.text for m in poll_until(autopilot, "STATUSTEXT")] == ["hi"]


def test_signed_connection_pair(udp_pair: tuple[mav.Connection, mav.Connection]) -> None:
    gcs, autopilot = udp_pair
    gcs.enable_signing(KEY, 0)
    autopilot.send(heartbeat())  # unsigned: rejected
    autopilot.enable_signing(KEY, 1)
    autopilot.send(mpc_status())
    got = poll_until(gcs, "REMUS_MPC_STATUS")
    assert [mav.msg_type(m) for m in got] == ["REMUS_MPC_STATUS"]
    assert (gcs.codec.good_signatures, gcs.codec.unsigned_rejected) == (1, 1)


def _decode_by_parse_char(data: bytes) -> tuple[list[tuple[str, bytes]], int]:
    """Reference datagram decode: pymavlink's parse_char frame by frame (what Codec.decode did before its fast
    path). Returns (type, frame bytes) of every delivered message and the bad-frame count."""
    codec = mav.Codec(255, 190)
    out: list[mav.Message] = []
    chunk = data
    while True:
        m = codec._mav.parse_char(chunk)
        chunk = b""
        if m is None:
            break
        if codec._accept(m):
            out.append(m)
    bad = codec.bad_frames + (1 if codec._mav.buf_len() > 0 else 0)
    return [(mav.msg_type(m), bytes(m.get_msgbuf())) for m in out], bad


_PIECES = st.one_of(
    st.binary(max_size=40),
    st.just(mav.Codec(1, 25).encode(heartbeat())),
    st.just(mav.Codec(1, 25).encode(mpc_status())),
    st.builds(lambda n: mav.Codec(1, 25).encode(mpc_status())[:n], st.integers(1, 20)),  # truncated
    st.builds(lambda b: bytes([0xFD, b]) + bytes(20), st.integers(0, 255)),  # a marker with a wrong length
)


@given(pieces=st.lists(_PIECES, max_size=8))
def test_datagram_fast_path_decodes_like_parse_char(pieces: list[bytes]) -> None:
    """Codec.decode hands whole frames straight to pymavlink's decode: the same messages and bad-frame count as
    parsing the datagram byte stream with parse_char."""
    data = b"".join(pieces)
    codec = mav.Codec(255, 190)
    got = [(mav.msg_type(m), bytes(m.get_msgbuf())) for m in codec.decode(data)]
    want, bad = _decode_by_parse_char(data)
    assert got == want
    assert codec.bad_frames == bad


def test_datagram_fast_path_checks_signatures() -> None:
    signer = mav.Codec(1, 25)
    signer.enable_signing(KEY, 1)
    decoder = mav.Codec(255, 190)
    decoder.enable_signing(KEY, 1)
    plain = mav.Codec(1, 25).encode(mpc_status())
    frames = signer.encode(heartbeat()) + plain + signer.encode(mpc_status())
    assert [mav.msg_type(m) for m in decoder.decode(frames)] == ["HEARTBEAT", "REMUS_MPC_STATUS"]
    assert decoder.good_signatures == 2 and decoder.unsigned_rejected == 1


def test_standard_modes_messages_match_pymavlink_development_xml() -> None:
    # AVAILABLE_MODES / CURRENT_MODE are copied into remus.xml from development.xml: same id and CRC extra, so
    # any ground station built on the development dialect decodes them.
    from pymavlink.dialects.v20 import development

    from messages.generated import remus

    for name in ("available_modes", "current_mode"):
        ours, theirs = getattr(remus, f"MAVLink_{name}_message"), getattr(development, f"MAVLink_{name}_message")
        assert (ours.id, ours.crc_extra, ours.fieldnames) == (theirs.id, theirs.crc_extra, theirs.fieldnames)
