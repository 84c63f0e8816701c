"""An in-process vehicle-link `Transport` pair for tests (httpx's MockTransport is the model), with the SITL's
link faults (`sitl.faults`) on each direction."""

from __future__ import annotations

import dataclasses
import queue
import threading

from autopilot.links.transport import Channel, TransportStats, check_channel, drain
from sitl.faults import FaultInjector, LinkFaults


class LoopbackTransport:
    """One end of an in-process link built by `LoopbackTransport.pair()`; thread-safe."""

    def __init__(self, faults: LinkFaults | None = None) -> None:
        self._inbox: queue.SimpleQueue[tuple[Channel, bytes]] = queue.SimpleQueue()
        self._peer: LoopbackTransport | None = None
        self._faults: FaultInjector[tuple[Channel, bytes]] = FaultInjector(faults or LinkFaults())
        self._lock = threading.Lock()
        self._stats = TransportStats()
        self._closed = False

    @classmethod
    def pair(cls, faults: LinkFaults | None = None) -> tuple[LoopbackTransport, LoopbackTransport]:
        """Two connected ends; `faults` applies to both directions (the second uses seed + 1)."""
        a = cls(faults)
        b = cls(dataclasses.replace(faults, seed=faults.seed + 1) if faults else None)
        a._peer, b._peer = b, a
        return a, b

    @property
    def stats(self) -> TransportStats:
        return dataclasses.replace(self._stats)

    def send(self, channel: Channel, frame: bytes) -> None:
        check_channel(channel)
        with self._lock:
            if not self.peer_alive() or self._peer is None:
                self._stats.send_errors += 1
                return
            self._stats.frames_sent += 1
            for item in self._faults.apply([(channel, bytes(frame))]):
                self._peer._inbox.put(item)

    def recv(self, timeout_s: float, spin_s: float = 0.0) -> list[tuple[Channel, bytes]]:
        frames = [] if self._closed else drain(self._inbox, timeout_s, spin_s)
        self._stats.frames_received += len(frames)
        return frames

    def peer_alive(self) -> bool:
        return not self._closed and self._peer is not None and not self._peer._closed

    def close(self) -> None:
        self._closed = True
