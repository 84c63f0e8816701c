"""A MAVLink 2 connection: pymavlink's transports (connection strings, sockets, serial, tcp reconnect) under this
package's `Codec`. `pymavlink.mavutil` is imported lazily, here only."""

from __future__ import annotations

import functools
import os
import struct
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Final, Literal

from messages.codec import Codec
from messages.dialect import Message

_MAX_READ: Final = 65535


@functools.cache
def _mavutil() -> Any:
    """pymavlink.mavutil, imported without leaving its environment edits (MAVLINK_DIALECT) behind."""
    saved = {k: os.environ.get(k) for k in ("MAVLINK_DIALECT", "MAVLINK20")}
    from pymavlink import mavutil

    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
    return mavutil


class Connection:
    """A MAVLink 2 link over any pymavlink connection string, speaking the remus dialect.

    Connection strings (pymavlink `mavlink_connection`):
    - `udpin:HOST:PORT` binds and listens; replies go to every peer it has heard from, so it is mute until the
      peer sends first. `udp:HOST:PORT` is the same as `udpin:` (pymavlink's legacy default, input=True).
    - `udpout:HOST:PORT` sends to HOST:PORT from an ephemeral port; replies come back to that port.
      A vehicle pushing telemetry to a GCS listening on 14550 uses `udpout:127.0.0.1:14550`.
    - `tcp:HOST:PORT` (client), `tcpin:HOST:PORT` (server), or a serial device path (with `baud`).
    Only the transport is pymavlink's: frames go through `self.codec` (counters, signing). With `tlog_path`,
    every sent and received message is logged in pymavlink's tlog format (8-byte big-endian microseconds since
    the epoch + frame), readable by `mavlogdump.py`. `tlog_clock` stamps the frames: "wall" (the wall clock, as
    every ground station does) or "vehicle" (for lockstep runs, where the vehicle runs faster than real time:
    the wall time the log was opened plus the latest vehicle time received, from any message's `time_usec` or
    `time_boot_ms`, never going back), so that a tool's time axis is the vehicle's.
    """

    def __init__(
        self,
        conn_str: str,
        source_system: int,
        source_component: int,
        *,
        baud: int = 115200,
        tlog_path: str | Path | None = None,
        tlog_clock: Literal["wall", "vehicle"] = "wall",
    ) -> None:
        mavutil = _mavutil()
        self._conn: Any = mavutil.mavlink_connection(
            conn_str, baud=baud, source_system=source_system, source_component=source_component
        )
        datagram = isinstance(self._conn, mavutil.mavudp | mavutil.mavmcast)
        self.codec = Codec(source_system, source_component, stream=not datagram)
        self._tlog: IO[bytes] | None = None
        self._exhausted = False
        self._tlog_vehicle = tlog_clock == "vehicle"
        self._tlog_epoch_us = int(time.time() * 1e6)
        self._vehicle_us = 0
        if tlog_path is not None:
            try:
                self._tlog = open(tlog_path, "wb")  # noqa: SIM115 (lives as long as the connection)
            except OSError:
                self._conn.close()
                raise

    def send(self, msg: Message) -> None:
        """Encode and send one message (socket errors are swallowed by pymavlink, as on a lossy radio)."""
        frame = self.codec.encode(msg)
        self._conn.write(frame)
        self._log(frame)

    def send_many(self, msgs: Sequence[Message]) -> None:
        """Encode several messages and send them in one write (one UDP datagram): the receiver's codec parses
        every complete frame of a datagram, and one write per batch instead of one per frame halves a
        lockstep step's wake-ups."""
        frames = [self.codec.encode(m) for m in msgs]
        if frames:
            self._conn.write(b"".join(frames))
        for frame in frames:
            self._log(frame)

    def poll(self, timeout_s: float = 0.0, spin_s: float = 0.0) -> list[Message]:
        """Every message received so far, none discarded; waits up to `timeout_s` if none is there yet
        (returns immediately when 0).

        `spin_s` > 0 (datagram links only; ignored on stream links): busy-poll with non-blocking reads for up to
        that long (within `timeout_s`) before sleeping in select. It saves the sleeping process's wake-up on
        every frame, which dominates a lockstep exchange on one host, and burns a core while waiting: use it
        only in lockstep simulation, with each spinning process on a core of its own."""
        out = self._drain()
        if out or timeout_s <= 0:
            return out
        if spin_s > 0 and not self.codec.stream:
            now = time.perf_counter()
            end = now + min(spin_s, timeout_s)
            while now < end:
                out = self._drain()
                if out:
                    return out
                os.sched_yield()  # lets a task woken on this core (the peer, the GCS player) run at once
                now = time.perf_counter()
            timeout_s -= spin_s
            if timeout_s <= 0:
                return out
        if self._conn.select(timeout_s):
            out = self._drain()
        return out

    def enable_signing(self, key: bytes, link_id: int, allow_unsigned: Callable[[int], bool] | None = None) -> None:
        """See `Codec.enable_signing`."""
        self.codec.enable_signing(key, link_id, allow_unsigned)

    def close(self) -> None:
        """Close the transport and the tlog. Idempotent."""
        self._conn.close()
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None

    def __enter__(self) -> Connection:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def poll_budget(self, max_reads: int) -> tuple[list[Message], bool]:
        """Without waiting: the messages of at most `max_reads` reads (datagrams, or stream chunks), and True
        when the budget ran out (more may be waiting: it stays in the socket for the next call, where the
        kernel drops what no longer fits). For a loop whose own work must come first."""
        self._exhausted = False
        out = self._drain(max_reads)
        return out, self._exhausted

    def discard(self, max_reads: int) -> int:
        """Without waiting: read and drop at most `max_reads` datagrams undecoded (a flood the reader has no time
        for); returns how many. A stream link (tcp, serial) drops nothing: its framing would be lost."""
        if self.codec.stream:
            return 0
        return sum(1 for _ in self._reads(max_reads))

    def _reads(self, limit: int | None) -> Iterator[bytes]:
        """What the transport holds, one read at a time without waiting, at most `limit` reads (None: until it
        is empty); sets `_exhausted` when the limit, not an empty transport, ended them."""
        reads = 0
        while True:
            if limit is not None and reads >= limit:
                self._exhausted = True
                return
            reads += 1
            try:
                data = self._conn.recv(_MAX_READ)
            except OSError:  # link reset (tcp): pymavlink reconnects on the next read/write
                return
            if not data:
                return
            yield data

    def _drain(self, limit: int | None = None) -> list[Message]:
        out: list[Message] = []
        for data in self._reads(limit):
            msgs = self.codec.decode(bytes(data))
            for m in msgs:
                if self._tlog_vehicle:
                    self._observe_vehicle_time(m)
                self._log(m.get_msgbuf())
            out.extend(msgs)
        return out

    def _observe_vehicle_time(self, m: Message) -> None:
        fields = m.get_fieldnames()
        if "time_usec" in fields:
            t = int(m.time_usec)
        elif "time_boot_ms" in fields:
            t = int(m.time_boot_ms) * 1000
        else:
            return
        if 0 < t < 2**40:  # not a Unix time (some messages carry one in time_usec), at most ~12 days of boot
            self._vehicle_us = max(self._vehicle_us, t)

    def _log(self, frame: bytes | bytearray) -> None:
        if self._tlog is not None:
            stamp = self._tlog_epoch_us + self._vehicle_us if self._tlog_vehicle else int(time.time() * 1e6)
            self._tlog.write(struct.pack(">Q", stamp) + bytes(frame))
