"""`UdpRelay`: a vehicle-link relay between the autopilot and the SITL that can inject frames."""

from __future__ import annotations

import select
import socket
import threading


class UdpRelay:
    """A UDP relay thread between the autopilot (udpout to `port`) and the SITL (udpin at `sitl_port`) that can
    inject frames toward the autopilot as if the vehicle sent them."""

    def __init__(self, sitl_port: int) -> None:
        self.ap_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.ap_side.bind(("127.0.0.1", 0))
        self.port = int(self.ap_side.getsockname()[1])
        self.sitl_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sitl_side.bind(("127.0.0.1", 0))
        self.sitl_addr = ("127.0.0.1", sitl_port)
        self.ap_addr: tuple[str, int] | None = None
        self.forwarded = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.ap_side, self.sitl_side], [], [], 0.05)
            for s in ready:
                data, addr = s.recvfrom(65535)
                self.forwarded += 1
                if s is self.ap_side:
                    self.ap_addr = addr
                    self.sitl_side.sendto(data, self.sitl_addr)
                elif self.ap_addr is not None:
                    self.ap_side.sendto(data, self.ap_addr)

    def inject(self, frame: bytes) -> None:
        if self.ap_addr is not None:
            self.ap_side.sendto(frame, self.ap_addr)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.ap_side.close()
        self.sitl_side.close()
