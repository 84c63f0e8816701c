"""A zenoh peer in a child process: frames both ways, liveliness, exit on SIGTERM, and exit without close()."""

import signal
import subprocess
import sys
from pathlib import Path

from autopilot.links.transport import (
    ZenohTransport,
)
from tests.support import free_port
from tests.support.procs import reaped
from tests.support.wait import collect, wait_until

CHILD = Path(__file__).with_name("zenoh_peer_child.py")


def test_zenoh_peer_in_child_process_exchanges_frames_and_exits_on_sigterm() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with ZenohTransport("remus2", "autopilot", [endpoint], []) as autopilot:
        cmd = [sys.executable, str(CHILD), "remus2", "sitl", "", endpoint]
        with reaped(subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)) as child:
            assert autopilot.wait_for_peer(10.0)
            for i in range(100):
                autopilot.send("actuator", bytes([i]))
            assert collect(autopilot, 100) == [("sensor", bytes([i])) for i in range(100)]
            child.send_signal(signal.SIGTERM)
            assert wait_until(lambda: not autopilot.peer_alive(), 5.0)
            _, err = child.communicate(timeout=10.0)
            assert child.returncode == 0, err.decode()


def test_process_that_forgets_close_still_exits() -> None:
    code = (
        "from autopilot.links.transport import ZenohTransport\n"
        f"t = ZenohTransport('remus3', 'sitl', ['tcp/127.0.0.1:{free_port()}'], [])\n"
    )
    with reaped(subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.PIPE)) as proc:
        _, err = proc.communicate(timeout=10.0)
        assert proc.returncode == 0, err.decode()
