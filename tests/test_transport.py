"""Vehicle-link transports: the tests' loopback pair, and real zenoh peers on 127.0.0.1 in-process."""

import signal
import threading
import time
from collections.abc import Iterator

import pytest

from autopilot.links import transport
from autopilot.links.transport import Channel, Role, ZenohTransport
from sitl.faults import LinkFaults
from tests.support import free_port
from tests.support.loopback import LoopbackTransport
from tests.support.wait import collect, wait_until

# ---------------------------------------------------------------------------------------------------- loopback


def test_loopback_round_trips_in_order_per_channel() -> None:
    a, b = LoopbackTransport.pair()
    assert a.recv(0) == [] and a.peer_alive()
    sent: list[tuple[Channel, bytes]] = [(ch, bytes([i])) for i in range(50) for ch in ("sensor", "truth")]
    for ch, frame in sent:
        a.send(ch, frame)
    b.send("actuator", b"u")
    assert b.recv(0.1) == sent
    assert a.recv(0.1) == [("actuator", b"u")]
    assert a.stats.frames_sent == 100 and b.stats.frames_received == 100
    with pytest.raises(ValueError, match="unknown channel"):
        a.send("nope", b"")  # type: ignore[arg-type]


def test_loopback_close_is_idempotent_and_counts_sends_on_a_down_link() -> None:
    a, b = LoopbackTransport.pair()
    b.close()
    b.close()
    assert not a.peer_alive() and not b.peer_alive()
    a.send("sensor", b"x")
    assert a.stats.send_errors == 1 and a.stats.frames_sent == 0


def faulty_run(seed: int) -> list[tuple[Channel, bytes]]:
    a, b = LoopbackTransport.pair(LinkFaults(drop_p=0.1, duplicate_p=0.1, reorder_p=0.1, seed=seed))
    for i in range(500):
        a.send("sensor", i.to_bytes(2, "big"))
    return b.recv(0)


def test_loopback_faults_are_reproducible_by_seed() -> None:
    run = faulty_run(7)
    assert run == faulty_run(7) and run != faulty_run(8)
    seqs = [int.from_bytes(f, "big") for _, f in run]
    assert len(set(seqs)) < 500  # some dropped
    assert len(seqs) > len(set(seqs))  # some duplicated
    assert seqs != sorted(seqs)  # some reordered
    with pytest.raises(ValueError, match="drop_p"):
        LinkFaults(drop_p=1.5)


# ---------------------------------------------------------------------------------------------------- zenoh


# (who listens, polled + low-latency ends): one end alone polled exercises the negotiation with an ordinary peer,
# the listener ("sitl") or the connecting end ("autopilot").
@pytest.fixture(
    params=[
        ("sitl", ()),
        ("autopilot", ()),
        ("sitl", ("sitl", "autopilot")),
        ("sitl", ("sitl",)),
        ("sitl", ("autopilot",)),
    ],
    ids=[
        "sitl_listens",
        "autopilot_listens",
        "both_polled_low_latency",
        "listener_alone_polled_low_latency",
        "connector_alone_polled_low_latency",
    ],
)
def zenoh_pair(request: pytest.FixtureRequest) -> Iterator[tuple[ZenohTransport, ZenohTransport]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    listener, polled = request.param
    opened: list[ZenohTransport] = []

    def open_end(role: Role, listens: bool) -> ZenohTransport:
        fast = role in polled
        ends = ([endpoint], []) if listens else ([], [endpoint])
        return ZenohTransport("remus1", role, *ends, polled=fast, low_latency=fast)

    try:
        # The listener opens first, so the connecting side links at once instead of on its retry timer.
        if listener == "sitl":
            opened.append(open_end("sitl", True))
            opened.append(open_end("autopilot", False))
        else:
            opened.append(open_end("autopilot", True))
            opened.append(open_end("sitl", False))
        sitl, autopilot = sorted(opened, key=lambda t: t.role != "sitl")
        yield sitl, autopilot
    finally:
        for t in opened:
            t.close()


def test_zenoh_peers_deliver_every_frame_in_order_both_ways(
    zenoh_pair: tuple[ZenohTransport, ZenohTransport],
) -> None:
    sitl, autopilot = zenoh_pair
    assert sitl.wait_for_peer(5.0) and autopilot.wait_for_peer(5.0)
    n = 1000
    for i in range(n):
        sitl.send("sensor" if i % 2 else "control", i.to_bytes(4, "big"))
        autopilot.send("actuator" if i % 2 else "control", i.to_bytes(4, "big"))
    for receiver, channel in ((autopilot, "sensor"), (sitl, "actuator")):
        frames = collect(receiver, n)
        assert frames == [("control" if i % 2 == 0 else channel, i.to_bytes(4, "big")) for i in range(n)]
    assert sitl.stats.frames_sent == n and autopilot.stats.frames_received == n
    assert sitl.stats.send_errors == 0
    with pytest.raises(ValueError, match="does not publish"):
        sitl.send("actuator", b"")


def test_polled_zenoh_recv_waits_spinning_then_sleeping_and_returns_what_arrived(
    zenoh_pair: tuple[ZenohTransport, ZenohTransport],
) -> None:
    sitl, autopilot = zenoh_pair
    assert sitl.wait_for_peer(5.0) and autopilot.wait_for_peer(5.0)
    for receiver, sender, channel in ((autopilot, sitl, "sensor"), (sitl, autopilot, "actuator")):
        t0 = time.monotonic()
        assert receiver.recv(0.03, spin_s=0.01) == []
        assert time.monotonic() - t0 >= 0.029  # spun 10 ms, then waited the rest of the timeout
        for delay in (0.002, 0.05):  # arrives while spinning; arrives after the spin, while waiting
            timer = threading.Timer(delay, sender.send, (channel, b"late"))
            timer.start()
            got = receiver.recv(2.0, spin_s=0.01)
            timer.join()
            assert got == [(channel, b"late")]
        t0 = time.monotonic()
        assert receiver.recv(0.0, spin_s=0.5) == []  # timeout 0: no spin, no wait
        assert time.monotonic() - t0 < 0.25


def test_zenoh_recv_returns_empty_when_a_signal_handler_closes_it_while_waiting(
    zenoh_pair: tuple[ZenohTransport, ZenohTransport],
) -> None:
    """close() is safe from a signal handler: a recv waiting meanwhile returns [] (polled: its subscriber is
    undeclared under it, and zenoh raises on a read from it; callback: its queue is no longer read)."""
    _sitl, autopilot = zenoh_pair
    assert autopilot.wait_for_peer(5.0)
    previous = signal.signal(signal.SIGALRM, lambda *_: autopilot.close())
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.05)  # during the wait after the 20 ms spin
        assert autopilot.recv(1.0, spin_s=0.02) == []
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)
    assert autopilot.recv(0.1, spin_s=0.02) == []


def test_polled_zenoh_channel_full_makes_zenoh_wait_and_loses_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(transport, "POLLED_CAPACITY", 8)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with (
        ZenohTransport("remus4", "sitl", [endpoint], [], polled=True, low_latency=True) as sitl,
        ZenohTransport("remus4", "autopilot", [], [endpoint], polled=True, low_latency=True) as autopilot,
    ):
        assert sitl.wait_for_peer(5.0) and autopilot.wait_for_peer(5.0)
        n = 300  # far beyond the 8 the receiving channel holds while nobody reads it
        for i in range(n):
            sitl.send("sensor", i.to_bytes(4, "big"))
        time.sleep(0.2)
        assert collect(autopilot, n) == [("sensor", i.to_bytes(4, "big")) for i in range(n)]


def test_zenoh_peer_alive_follows_the_other_session(
    zenoh_pair: tuple[ZenohTransport, ZenohTransport],
) -> None:
    sitl, autopilot = zenoh_pair
    assert autopilot.wait_for_peer(5.0)
    sitl.close()
    sitl.close()
    assert wait_until(lambda: not autopilot.peer_alive(), 3.0)
    autopilot.send("actuator", b"lost")
    assert autopilot.stats.send_errors == 1
    assert not autopilot.wait_for_peer(0.05)


@pytest.mark.parametrize("vehicle_id", ["", "a/b", "remus*", "r 1", "**"])
def test_bad_vehicle_id_is_rejected(vehicle_id: str) -> None:
    with pytest.raises(ValueError, match="vehicle_id"):
        ZenohTransport(vehicle_id, "sitl", ["tcp/127.0.0.1:7447"], [])


@pytest.mark.parametrize(
    "endpoint", ["127.0.0.1:7447", "tcp/127.0.0.1", "tcp/127.0.0.1:99999", "tcp/:7447", "bogus/x:1"]
)
def test_bad_endpoint_is_rejected(endpoint: str) -> None:
    with pytest.raises(ValueError, match="endpoint") as info:
        ZenohTransport("remus1", "autopilot", [], [endpoint])
    assert repr(endpoint) in str(info.value)
    with pytest.raises(ValueError, match="at least one"):
        ZenohTransport("remus1", "autopilot", [], [])
