"""Echo peer for the transport tests: `python zenoh_peer_child.py VEHICLE ROLE LISTEN CONNECT`.

LISTEN and CONNECT are comma-separated endpoint lists ("" for none). Every frame received is sent back on the
same channel if this role publishes it, else on the role's first published channel. SIGTERM closes the
transport and exits 0.
"""

import signal
import sys
from typing import cast

from autopilot.links.transport import PUBLISHES, Role, ZenohTransport


def main(vehicle_id: str, role: Role, listen: str, connect: str) -> int:
    t = ZenohTransport(vehicle_id, role, [e for e in listen.split(",") if e], [e for e in connect.split(",") if e])
    try:
        signal.signal(signal.SIGTERM, lambda *_: t.close())
        if not t.wait_for_peer(10.0):
            return 1
        out = PUBLISHES[role]
        while t.peer_alive():
            for channel, frame in t.recv(0.05):
                t.send(channel if channel in out else out[0], frame)
        return 0
    finally:
        t.close()


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], cast(Role, sys.argv[2]), sys.argv[3], sys.argv[4]))
