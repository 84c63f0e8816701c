"""Byte-level vehicle-link transports: one small interface and a Zenoh peer link.

A transport moves opaque frames (MAVLink 2 bytes; the codec lives elsewhere) on short named channels between
the autopilot and the vehicle (SITL). It knows nothing about message contents. httpx's transport + MockTransport
is the model: layers above take a `Transport`, and tests hand them the loopback pair of
tests/support/loopback.py.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import queue
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, Protocol, Self

if TYPE_CHECKING:
    import zenoh

Channel = Literal["sensor", "truth", "actuator", "control"]
Role = Literal["sitl", "autopilot"]
CHANNELS: tuple[Channel, ...] = ("sensor", "truth", "actuator", "control")

# Which channels each role receives; it publishes the rest plus "control", which runs both ways.
RECEIVES: dict[Role, tuple[Channel, ...]] = {
    "sitl": ("actuator", "control"),
    "autopilot": ("sensor", "truth", "control"),
}
PUBLISHES: dict[Role, tuple[Channel, ...]] = {
    "sitl": ("sensor", "truth", "control"),
    "autopilot": ("actuator", "control"),
}

POLLED_CAPACITY = 4096
"""Samples a polled ZenohTransport's FIFO channel holds before zenoh waits for room (two per lockstep step)."""
POLL_SLEEP_S = 0.0005
"""A polled ZenohTransport's wait between polls once its busy-poll time is over (s)."""

_VEHICLE_ID = re.compile(r"[A-Za-z0-9_-]+")
# Zenoh locators we accept: proto/host:port with an optional ?metadata or #config suffix.
_ENDPOINT = re.compile(r"(tcp|udp|tls|quic|ws)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):(\d{1,5})([?#].*)?")


@dataclass
class TransportStats:
    """Frame counters of one transport end (a snapshot when read through `Transport.stats`)."""

    frames_sent: int = 0
    """Frames handed to a live link."""
    frames_received: int = 0
    """Frames returned by `recv`."""
    send_errors: int = 0
    """Frames not sent: link down, no peer subscribed, or transport closed."""


class Transport(Protocol):
    """A bidirectional, frame-oriented link to one peer."""

    @property
    def stats(self) -> TransportStats: ...

    def send(self, channel: Channel, frame: bytes) -> None:
        """Queue `frame` on `channel`; never blocks on the peer, never raises on a down link (counts it)."""

    def recv(self, timeout_s: float, spin_s: float = 0.0) -> list[tuple[Channel, bytes]]:
        """Every frame received since the last call, in arrival order; waits up to `timeout_s` for the first
        one (0 = poll), busy-polling for up to `spin_s` of it before sleeping (lockstep speed; costs a core).
        Returns [] on timeout or once closed."""

    def peer_alive(self) -> bool: ...

    def close(self) -> None:
        """Release the link; idempotent."""


def check_channel(channel: str) -> None:
    if channel not in CHANNELS:
        raise ValueError(f"unknown channel {channel!r}; expected one of {CHANNELS}")


def drain(
    inbox: queue.SimpleQueue[tuple[Channel, bytes]], timeout_s: float, spin_s: float = 0.0
) -> list[tuple[Channel, bytes]]:
    """Everything in `inbox`; waits up to `timeout_s` for the first frame, the first `spin_s` of it busy."""
    if spin_s > 0 and timeout_s > 0 and inbox.empty():
        now = time.perf_counter()
        end = now + min(spin_s, timeout_s)
        while now < end and inbox.empty():
            # Yielding (GIL released) lets the receiving thread, woken on this core, run and fill the inbox;
            # with nothing else runnable it returns at once, so this is a busy wait.
            os.sched_yield()
            now = time.perf_counter()
        timeout_s = max(0.0, timeout_s - spin_s) if inbox.empty() else 0.0
    try:
        frames = [inbox.get(timeout=timeout_s) if timeout_s > 0 else inbox.get_nowait()]
    except queue.Empty:
        return []
    with contextlib.suppress(queue.Empty):
        while True:
            frames.append(inbox.get_nowait())
    return frames


# ---------------------------------------------------------------------------------------------------- zenoh


def _check_endpoint(endpoint: str) -> None:
    m = _ENDPOINT.fullmatch(endpoint)
    if m is None or int(m.group(3)) > 65535:
        raise ValueError(f"bad zenoh endpoint {endpoint!r}; expected e.g. 'tcp/127.0.0.1:7447'")


def import_zenoh() -> None:
    """Import zenoh (its native runtime, a few MB) into this module: done by the first Zenoh link configured, not
    by every process that imports the links (an autopilot on MAVLink links never needs it, issue 16)."""
    global zenoh  # the module, bound on first use
    import zenoh


def zenoh_config(listen: list[str], connect: list[str], low_latency: bool = False) -> zenoh.Config:
    """Peer config with explicit endpoints only: no multicast scouting, no gossip.

    `low_latency`: zenoh's low-latency unicast transport (frames written by the sending thread, no batching
    task; QoS off, so priorities and congestion control are not applied). It is negotiated per link: a peer
    without it gets the ordinary transport on that link (tested), so one end may ask for it alone."""
    import_zenoh()
    for endpoint in [*listen, *connect]:
        _check_endpoint(endpoint)
    if not listen and not connect:
        raise ValueError("a zenoh peer needs at least one listen or connect endpoint")
    cfg = {
        "mode": "peer",
        "listen": {"endpoints": listen},
        "connect": {"endpoints": connect},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    }
    if low_latency:
        cfg["transport"] = {"unicast": {"lowlatency": True, "qos": {"enabled": False}}}
    return zenoh.Config.from_json5(json.dumps(cfg))


# Transports not yet closed. Zenoh hangs the interpreter at exit if a session is still open, and plain atexit
# hooks run too late (after threading joins), so close them from threading's own pre-join hook.
_OPEN: set[ZenohTransport] = set()


def _close_all() -> None:
    for t in list(_OPEN):
        t.close()


_register_atexit: Callable[[Callable[[], None]], None] = threading._register_atexit  # type: ignore[attr-defined]
_register_atexit(_close_all)


def _matching(publisher: zenoh.Publisher) -> bool:
    # The 1.10 stubs say bool, but the property returns a MatchingStatus object, which is always truthy.
    status = publisher.matching_status
    return bool(getattr(status, "matching", status))


class ZenohTransport:
    """A zenoh peer session carrying frames on keys `remus/<vehicle_id>/<channel>`.

    Liveliness: this end declares `remus/<vehicle_id>/alive/<role>` and watches the other role's token.
    Declaration order (subscribers, publishers, then the token) means a peer that sees our token also sees
    our subscribers. Raises ValueError on a bad vehicle id, role or endpoint, zenoh.ZError if zenoh cannot
    open the session (e.g. listen port in use).

    Received frames reach `recv` in one of two ways. By default a callback on zenoh's thread queues them, and
    `recv` sleeps on that queue. `polled=True` (lockstep busy polling) keeps them in zenoh's own FIFO channel
    (POLLED_CAPACITY samples; when full, zenoh waits for room: nothing is dropped) and `recv` takes them from
    the calling thread: no hand-over of the GIL to zenoh's thread and back on every frame, which cost more
    than the frame itself. Waiting then polls the channel (busy for `spin_s`, then every POLL_SLEEP_S), so use
    it only where the link is busy. `low_latency`: see `zenoh_config`.
    """

    def __init__(
        self,
        vehicle_id: str,
        role: Role,
        listen: list[str],
        connect: list[str],
        *,
        polled: bool = False,
        low_latency: bool = False,
    ) -> None:
        if not _VEHICLE_ID.fullmatch(vehicle_id):
            raise ValueError(f"bad vehicle_id {vehicle_id!r}; expected one key chunk of [A-Za-z0-9_-]")
        if role not in RECEIVES:
            raise ValueError(f"bad role {role!r}; expected 'sitl' or 'autopilot'")
        config = zenoh_config(listen, connect, low_latency)
        self.vehicle_id, self.role, self.polled = vehicle_id, role, polled
        self._fifo: zenoh.Subscriber[zenoh.handlers.Handler[zenoh.Sample]] | None = None
        self._inbox: queue.SimpleQueue[tuple[Channel, bytes]] = queue.SimpleQueue()
        self._stats = TransportStats()
        self._peer_up = False
        self._closed = False
        self._publishers: dict[Channel, zenoh.Publisher] = {}
        self._entities: list[zenoh.Subscriber[Any] | zenoh.Publisher | zenoh.LivelinessToken] = []
        self._session = zenoh.open(config)
        _OPEN.add(self)
        try:
            self._declare()
        except BaseException:
            self.close()
            raise

    def _declare(self) -> None:
        prefix, s = f"remus/{self.vehicle_id}", self._session
        # One subscriber for all channels: zenoh runs each subscriber's callbacks on its own thread, so
        # per-channel subscribers would lose the arrival order across channels.
        self._receives = {f"{prefix}/{ch}": ch for ch in RECEIVES[self.role]}
        if self.polled:
            fifo: zenoh.handlers.FifoChannel[zenoh.Sample] = zenoh.handlers.FifoChannel(POLLED_CAPACITY)
            self._fifo = s.declare_subscriber(f"{prefix}/*", fifo, allowed_origin=zenoh.Locality.REMOTE)
            self._entities.append(self._fifo)
        else:
            sub = s.declare_subscriber(f"{prefix}/*", self._on_frame, allowed_origin=zenoh.Locality.REMOTE)
            self._entities.append(sub)
        for ch in PUBLISHES[self.role]:
            # truth is a diagnostic stream: drop it rather than stall the sender (not applied over the low-latency
            # transport, which has no QoS: there a full socket blocks every put).
            cc = zenoh.CongestionControl.DROP if ch == "truth" else zenoh.CongestionControl.BLOCK
            self._publishers[ch] = s.declare_publisher(
                f"{prefix}/{ch}", express=True, congestion_control=cc, allowed_destination=zenoh.Locality.REMOTE
            )
            self._entities.append(self._publishers[ch])
        other = "autopilot" if self.role == "sitl" else "sitl"
        live = s.liveliness()
        self._entities.append(live.declare_subscriber(f"{prefix}/alive/{other}", self._on_liveliness, history=True))
        self._entities.append(live.declare_token(f"{prefix}/alive/{self.role}"))

    # Callbacks run on zenoh threads: copy the bytes into Python state and return, no zenoh API calls.
    def _on_frame(self, sample: zenoh.Sample) -> None:
        channel = self._receives.get(str(sample.key_expr))
        if channel is not None:
            self._inbox.put((channel, sample.payload.to_bytes()))

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        # A bool, not a count: the history replay and the live stream may both report the same token.
        self._peer_up = sample.kind == zenoh.SampleKind.PUT

    @property
    def stats(self) -> TransportStats:
        return dataclasses.replace(self._stats)

    def send(self, channel: Channel, frame: bytes) -> None:
        publisher = self._publishers.get(channel)
        if publisher is None:
            check_channel(channel)
            raise ValueError(f"role {self.role!r} does not publish {channel!r}")
        try:
            if self._closed or not _matching(publisher):
                self._stats.send_errors += 1
                return
            publisher.put(frame)
        except zenoh.ZError:  # e.g. closed by a signal handler between the check and the put
            self._stats.send_errors += 1
            return
        self._stats.frames_sent += 1

    def recv(self, timeout_s: float, spin_s: float = 0.0) -> list[tuple[Channel, bytes]]:
        if self._closed:
            return []
        frames = self._poll_fifo(timeout_s, spin_s) if self.polled else drain(self._inbox, timeout_s, spin_s)
        self._stats.frames_received += len(frames)
        return frames

    def _take(self) -> list[tuple[Channel, bytes]]:
        """Every sample waiting in the polled FIFO channel, as (channel, frame); what was taken so far once the
        transport is closed (e.g. by a signal handler while waiting: the subscriber is then undeclared)."""
        assert self._fifo is not None
        out: list[tuple[Channel, bytes]] = []
        try:
            while not self._closed and (sample := self._fifo.try_recv()) is not None:
                channel = self._receives.get(str(sample.key_expr))
                if channel is not None:
                    out.append((channel, sample.payload.to_bytes()))
        except zenoh.ZError:
            if not self._closed:
                raise
        return out

    def _poll_fifo(self, timeout_s: float, spin_s: float) -> list[tuple[Channel, bytes]]:
        out = self._take()
        if out or timeout_s <= 0:
            return out
        now = time.perf_counter()
        end, spin_end = now + timeout_s, now + min(spin_s, timeout_s)
        while now < end:
            if now < spin_end:
                os.sched_yield()  # GIL released: zenoh's thread can fill the channel meanwhile
            else:
                time.sleep(min(POLL_SLEEP_S, end - now))
            if self._closed:
                return []
            out = self._take()
            if out:
                return out
            now = time.perf_counter()
        return out

    def peer_alive(self) -> bool:
        return not self._closed and self._peer_up

    def wait_for_peer(self, timeout_s: float) -> bool:
        """Block until the peer's token is seen and it subscribes to every channel we publish, so nothing
        sent after a True return is lost for want of a subscriber. False on timeout or once closed."""
        deadline = time.monotonic() + timeout_s
        while not self._closed:
            if self.peer_alive() and all(_matching(p) for p in self._publishers.values()):
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.005)
        return False

    def close(self) -> None:
        """Undeclare everything and close the session; idempotent, safe from a signal handler or finally."""
        if self._closed:
            return
        self._closed = True
        _OPEN.discard(self)
        for entity in reversed(self._entities):  # token first, so the peer sees us leave at once
            with contextlib.suppress(zenoh.ZError):
                entity.undeclare()
        with contextlib.suppress(zenoh.ZError):
            self._session.close()  # type: ignore[no-untyped-call]

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
