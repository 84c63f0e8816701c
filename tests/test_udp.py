"""messages/udp.py: UDP connection strings served without pymavlink.mavutil, as pymavlink's mavudp serves them."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from messages import mav
from messages.udp import UdpSocket, open_udp
from sitl.procrun import free_port


def _recv(sock: UdpSocket, timeout_s: float = 2.0) -> bytes:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        sock.select(0.05)
        data = sock.recv()
        if data:
            return data
    return b""


def test_a_listening_socket_is_mute_until_heard_then_answers_every_peer_it_heard() -> None:
    port = free_port()
    server = open_udp(f"udpin:127.0.0.1:{port}")
    a, b = open_udp(f"udpout:127.0.0.1:{port}"), open_udp(f"udpout:127.0.0.1:{port}")
    assert server is not None and a is not None and b is not None
    try:
        server.write(b"nobody")  # no peer heard yet: dropped, not an error
        a.write(b"from a")
        assert _recv(server) == b"from a"
        server.write(b"to a")
        assert _recv(a) == b"to a"
        b.write(b"from b")
        assert _recv(server) == b"from b"
        server.write(b"to both")
        assert _recv(a) == b"to both" and _recv(b) == b"to both"
        assert server.recv() == b""  # nothing waiting: empty, never blocks
    finally:
        for s in (server, a, b):
            s.close()


def test_udp_is_the_legacy_listening_form_and_other_strings_are_not_served() -> None:
    port = free_port()
    sock = open_udp(f"udp:127.0.0.1:{port}")
    assert sock is not None and sock.listen
    sock.close()
    for spec in ("tcp:127.0.0.1:5760", "udpbcast:127.0.0.1:14550", "/dev/ttyUSB0", "mcast:"):
        assert open_udp(spec) is None
    with pytest.raises(ValueError, match="host:port"):
        open_udp("udpin:14550")


def test_a_send_to_a_closed_port_is_swallowed_as_pymavlink_does() -> None:
    sock = open_udp(f"udpout:127.0.0.1:{free_port()}")
    assert sock is not None
    try:
        sock.write(b"x")  # ECONNREFUSED comes back on the next call: neither raises
        sock.write(b"y")
        assert sock.recv() == b""
    finally:
        sock.close()


def test_a_connection_over_udp_carries_messages_both_ways_and_gives_select_its_descriptor() -> None:
    port = free_port()
    with (
        mav.Connection(f"udpin:127.0.0.1:{port}", 255, 190) as gcs,
        mav.Connection(f"udpout:127.0.0.1:{port}", 1, 1) as ap,
    ):
        assert isinstance(gcs.fileno(), int) and isinstance(ap.fileno(), int)
        ap.send(mav.message("REMUS_SIM_CONTROL", time_usec=1, step=0, command=0, seq=7, session=3))
        (m,) = gcs.poll(2.0)
        assert mav.msg_type(m) == "REMUS_SIM_CONTROL" and m.seq == 7 and mav.source(m) == (1, 1)
        gcs.send(mav.message("REMUS_SIM_CONTROL", time_usec=2, step=0, command=1, seq=8, session=3))
        (back,) = ap.poll(2.0)
        assert back.seq == 8 and mav.source(back) == (255, 190)


def test_udp_connections_do_not_import_mavutil() -> None:
    code = (
        "import sys; from messages import mav; from sitl.procrun import free_port; p = free_port(); "
        "a = mav.Connection(f'udpin:127.0.0.1:{p}', 1, 1); b = mav.Connection(f'udpout:127.0.0.1:{p}', 1, 1); "
        "a.close(); b.close(); print('pymavlink.mavutil' in sys.modules)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.split() == ["False"]


def test_the_real_time_loop_waits_on_both_links_and_wakes_for_input() -> None:
    from autopilot.app import AppConfig, Autopilot, wait_readable
    from autopilot.control.factory import Kind, params_check
    from autopilot.links.vehicle import MavlinkVehicleLink
    from autopilot.manager.params import ParamTable
    from autopilot.model.vehicle import load_vehicle

    vehicle = load_vehicle()
    gcs_port, vehicle_port = free_port(), free_port()
    with mav.Connection(f"udpin:127.0.0.1:{gcs_port}", 255, 190):  # where the GCS link sends
        gcs = mav.Connection(f"udpout:127.0.0.1:{gcs_port}", 1, 1)
        link = MavlinkVehicleLink(f"udpin:127.0.0.1:{vehicle_port}", 1, 1)
        try:
            cfg = AppConfig(vehicle=vehicle, params=ParamTable(Kind.PID, params_check(vehicle)), realtime=True)
            app = Autopilot(cfg, gcs, link)
            fds = app._select_fds()
            assert fds == [link.fileno(), gcs.fileno()]
            wait_readable([gcs.fileno() or -1], 0.0)  # nothing sent to us yet: returns, nothing read
            sender = open_udp(f"udpout:127.0.0.1:{vehicle_port}")
            assert sender is not None
            sender.write(b"\xfd")  # a byte on the vehicle link ends the wait
            wait_readable(fds, 30.0)
            assert link.poll(0.0) == [] and link.codec.bad_frames == 1  # it was there to read (and is garbage)
            sender.close()
        finally:
            link.close()
            gcs.close()
