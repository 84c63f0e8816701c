"""What makes the lockstep fast without changing it: packed sensor frames (byte-identical to pymavlink's), frames
the autopilot ignores undecoded, busy polling of the vehicle link and the CPU pinning that goes with it."""

from __future__ import annotations

import math
import os
import socket
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.spin import SpinCpu, SpinCpuError
from messages import mav
from sitl import procrun
from sitl.frames import step_frames
from sitl.sensors import SensorSuite
from tests.support.keys import KEY
from tests.support.loopback import LoopbackTransport

STEP_MESSAGES = ("ATTITUDE", "REMUS_DVL", "HIL_SENSOR", "HIL_STATE_QUATERNION", "REMUS_ACTUATOR")


_INT_RANGES = {
    f"{sign}int{bits}_t": (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if sign == "" else (0, 2**bits - 1)
    for sign in ("", "u")
    for bits in (8, 16, 32, 64)
}


def any_fields(name: str) -> st.SearchStrategy[dict[str, Any]]:
    """Any valid value for every field of `name` (numeric fields and arrays; no char fields in these)."""
    fields: dict[str, st.SearchStrategy[Any]] = {}
    for field, kind, length in mav.message_fields(name):
        one = st.floats(width=32, allow_nan=False) if kind == "float" else st.integers(*_INT_RANGES[kind])
        fields[field] = st.lists(one, min_size=length, max_size=length) if length else one
    return st.fixed_dictionaries(fields)


@settings(max_examples=80, deadline=None)
@given(data=st.data(), name=st.sampled_from(STEP_MESSAGES), seq=st.integers(0, 255))
def test_packed_message_frames_are_byte_identical_to_pymavlinks(data: st.DataObject, name: str, seq: int) -> None:
    fields = data.draw(any_fields(name))
    ours, theirs = mav.Codec(1, 25), mav.Codec(1, 25)
    ours._mav.seq = theirs._mav.seq = seq
    for _ in range(2):  # the sequence number advances the same way
        assert ours.encode(mav.packed_message(name, **fields)) == theirs.encode(mav.message(name, **fields))


def test_packed_all_zero_payload_keeps_one_byte_as_pymavlink_does() -> None:
    fields = dict(time_usec=0, vx=0.0, vy=0.0, vz=0.0, fom=0.0, valid=0)
    a, b = mav.Codec(1, 25), mav.Codec(1, 25)
    frame = a.encode(mav.packed_message("REMUS_DVL", **fields))
    assert frame == b.encode(mav.message("REMUS_DVL", **fields))
    assert frame[1] == 1


def test_packed_messages_are_framed_by_pymavlink_when_signing() -> None:
    a, b = mav.Codec(1, 25), mav.Codec(1, 25)
    for c in (a, b):
        c.enable_signing(KEY, 1)
        c._mav.signing.timestamp = 10**15  # the same signing clock on both (normally the wall clock)
    fields = dict(time_usec=10_000, step=1, stern_rad=0.1, rudder_rad=-0.1, thrust_n=3.0, armed=1)
    frame = a.encode(mav.packed_message("REMUS_ACTUATOR", **fields))
    assert frame == b.encode(mav.message("REMUS_ACTUATOR", **fields))
    peer = mav.Codec(1, 1)
    peer.enable_signing(KEY, 1)
    (m,) = peer.decode(frame)
    assert m.get_signed() and peer.good_signatures == 1


def test_packed_message_checks_fields_like_message() -> None:
    with pytest.raises(TypeError):
        mav.packed_message("REMUS_DVL", time_usec=0, vx=0.0)
    with pytest.raises(TypeError):
        mav.packed_message("REMUS_DVL", time_usec=0, vx=0.0, vy=0.0, vz=0.0, fom=0.0, valid=0, bogus=1)
    with pytest.raises(ValueError):
        mav.packed_message("REMUS_DVL", time_usec=-1, vx=0.0, vy=0.0, vz=0.0, fom=0.0, valid=0)
    with pytest.raises(ValueError):
        mav.packed_message("NO_SUCH_MESSAGE")
    m = mav.packed_message("HIL_SENSOR", **{f: 0 for f, _, _ in mav.message_fields("HIL_SENSOR") if f != "id"})
    assert m.id == 0 and mav.msg_type(m) == "HIL_SENSOR"  # extension field defaulted as in pymavlink


def test_step_frames_encode_as_the_pymavlink_messages_would() -> None:
    sensors, rng = SensorSuite(seed=3), np.random.default_rng(5)
    for k in range(60):  # covers DVL steps (valid and dropped) and the all-sensor step 0
        x = rng.normal(0.0, 1.0, 12)
        frames = step_frames(k, x, sensors.sample(k * 0.01, x))
        a, b = mav.Codec(1, 25), mav.Codec(1, 25)
        assert [a.encode(f) for f in frames] == [b.encode(f.to_message()) for f in frames]


def test_ignored_frames_are_skipped_undecoded_and_counted() -> None:
    tx, rx = mav.Codec(1, 25), mav.Codec(1, 1)
    rx.ignore(frozenset({mav.msg_id("HIL_STATE_QUATERNION")}))
    sensors, x = SensorSuite(seed=1), np.zeros(12)
    data = b"".join(tx.encode(f) for f in step_frames(0, x, sensors.sample(0.0, x)))
    names = [mav.msg_type(m) for m in rx.decode(data)]
    assert names == ["ATTITUDE", "REMUS_DVL", "HIL_SENSOR"]
    assert (rx.ignored_frames, rx.bad_frames, rx.good_frames) == (1, 0, 3)


def _udp_pair() -> tuple[mav.Connection, mav.Connection]:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = mav.Connection(f"udpin:127.0.0.1:{port}", 1, 25)
    client = mav.Connection(f"udpout:127.0.0.1:{port}", 1, 1)
    return server, client


def _hello(seq: int) -> mav.Message:
    return mav.message("REMUS_SIM_CONTROL", time_usec=0, step=0, command=0, seq=seq)


def test_connection_spin_receives_what_arrives_while_spinning_and_times_out_empty() -> None:
    server, client = _udp_pair()
    try:
        t0 = time.monotonic()
        assert server.poll(0.02, spin_s=0.01) == []
        assert time.monotonic() - t0 >= 0.019  # spun 10 ms, then slept the rest of the timeout
        sender = threading.Timer(0.002, client.send, (_hello(7),))
        sender.start()
        got = server.poll(1.0, spin_s=0.5)
        sender.join()
        assert [int(m.seq) for m in got] == [7]
        client.send(_hello(8))
        time.sleep(0.01)
        assert [int(m.seq) for m in server.poll(0.0, spin_s=0.5)] == [8]  # timeout 0: no spin, no wait
    finally:
        server.close()
        client.close()


def test_transport_spin_receives_a_frame_put_by_another_thread() -> None:
    a, b = LoopbackTransport.pair()
    sender = threading.Timer(0.002, a.send, ("sensor", b"x"))
    sender.start()
    assert b.recv(1.0, spin_s=0.5) == [("sensor", b"x")]
    sender.join()
    t0 = time.monotonic()
    assert b.recv(0.02, spin_s=0.005) == []
    assert time.monotonic() - t0 >= 0.019


def test_busy_poll_only_in_lockstep_with_two_cpus(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(os, "sched_getaffinity", lambda _pid: {3, 1, 2})
    assert procrun.busy_poll_cpus(realtime=False) == (1, 2)
    assert procrun.busy_poll_cpus(realtime=False, busy_poll=True) == (1, 2)
    assert procrun.busy_poll_cpus(realtime=False, busy_poll=False) is None
    assert procrun.busy_poll_cpus(realtime=True) is None
    assert procrun.busy_poll_cpus(realtime=True, busy_poll=True) is None
    monkeypatch.setattr(os, "sched_getaffinity", lambda _pid: {0})
    assert procrun.busy_poll_cpus(realtime=False) is None


def test_spin_cpu_needs_two_cpus(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(os, "sched_getaffinity", lambda _pid: {0})
    with pytest.raises(SpinCpuError, match="needs two CPUs"):
        SpinCpu(0)


@pytest.mark.parametrize(
    ("text", "cpus"), [("max 100000\n", math.inf), ("200000 100000\n", 2.0), ("garbage", math.inf)]
)
def test_cgroup_cpu_quota_is_read(tmp_path: Path, text: str, cpus: float) -> None:
    """Busy polling needs more than two CPUs' worth of quota: under a cgroup limit the spinners would throttle."""
    f = tmp_path / "cpu.max"
    f.write_text(text)
    assert procrun._cpu_quota(f) == cpus
    assert procrun._cpu_quota(tmp_path / "missing") == math.inf
