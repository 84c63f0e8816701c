"""MAVLink 2 framing: the `Codec` that encodes, decodes, counts and signs every frame on both links."""

from __future__ import annotations

import struct
import time
from collections.abc import Callable
from typing import Any, Final

from messages.dialect import DIALECT, MIN_FRAME_LEN, SIGNATURE_LEN, Message
from messages.packed import PackedMessage

_SIGNING_EPOCH_S: Final = 1420070400  # MAVLink 2 signing timestamps count 10 us units since 2015-01-01 UTC


class Codec:
    """MAVLink 2 encoder/decoder for one (source_system, source_component), with optional signing.

    `decode` never raises. Datagram mode (default) treats each `decode` call as whole frames, as on UDP and
    Zenoh, where one payload is one or more complete frames: a trailing partial frame is counted bad and
    dropped. Stream mode (TCP, serial) keeps a partial frame for the next call.
    Counters: `good_frames` delivered; `bad_frames` rejected chunks (garbage, bad CRC or length, truncated,
    unknown message id: unknown ids cannot be CRC- or signature-checked); with signing on also
    `good_signatures`, `bad_signatures` (signed, wrong key or replayed timestamp, rejected),
    `unsigned_rejected`, `unsigned_accepted` (let through by `allow_unsigned`, including badly signed frames
    of an allowed id: pymavlink's rule), `old_streams_rejected` (a stream this codec has not seen yet whose
    first timestamp is older than signing's start: a frame captured before a restart, replayed; also counted
    in `bad_signatures`).
    """

    def __init__(self, source_system: int, source_component: int, *, stream: bool = False) -> None:
        self._mav: Any = DIALECT.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self._mav.robust_parsing = True  # bad data comes back as BAD_DATA instead of MAVError
        self._stream = stream
        self._allow_unsigned: Callable[[int], bool] | None = None
        self._ignored: frozenset[int] = frozenset()
        self.ignored_frames = 0
        self.good_frames = 0
        self.bad_frames = 0
        self.good_signatures = 0
        self.bad_signatures = 0
        self.unsigned_accepted = 0
        self.unsigned_rejected = 0
        self.old_streams_rejected = 0
        self._not_before = 0

    def ignore(self, message_ids: frozenset[int]) -> None:
        """Datagram mode: skip whole frames of these ids without decoding them (no CRC, signature or unpack work;
        counted in `ignored_frames`, neither good nor bad), for a receiver that has no use for them (the
        autopilot and the SITL's ground truth). Frames reached by the byte-wise fallback are decoded as usual."""
        self._ignored = frozenset(message_ids)

    @property
    def stream(self) -> bool:
        """True in stream mode (TCP, serial), False in datagram mode (UDP, Zenoh)."""
        return self._stream

    @property
    def signing(self) -> bool:
        """True when signing is enabled (outgoing frames signed, incoming frames checked)."""
        return self._mav.signing.secret_key is not None

    def encode(self, msg: Message) -> bytes:
        """One MAVLink 2 frame (signed if signing is enabled). ValueError if a field is out of range."""
        signing = self._mav.signing
        if signing.sign_outgoing:
            # Follow the wall clock (pymavlink only adds 1 per frame): a peer that restarts sees a fresh stream
            # within its 60 s acceptance window however long this side has run.
            signing.timestamp = max(signing.timestamp, _signing_now())
        if type(msg) is PackedMessage:
            if not signing.sign_outgoing:
                packed = msg.frame(self._mav.seq, self._mav.srcSystem, self._mav.srcComponent)
                self._mav.seq = (self._mav.seq + 1) % 256
                return packed
            msg = msg.to_message()
        try:
            frame: bytes = msg.pack(self._mav)
        except struct.error as exc:
            raise ValueError(f"cannot encode {msg.get_type()}: {exc}") from exc
        self._mav.seq = (self._mav.seq + 1) % 256
        return frame

    def decode(self, data: bytes) -> list[Message]:
        """Every valid message in `data`, in order; invalid frames are skipped and counted, never raised."""
        out: list[Message] = []
        chunk = data if self._stream else self._decode_whole_frames(data, out)
        while chunk or self._mav.buf_len() or self._stream:
            try:
                m = self._mav.parse_char(chunk)
            except Exception:  # robust parsing should make this unreachable; a bad frame must never escape
                self.bad_frames += 1
                self._reset()
                break
            chunk = b""
            if m is None:
                break
            if self._accept(m):
                out.append(m)
        if not self._stream and self._mav.buf_len() > 0:
            self.bad_frames += 1  # truncated frame at the end of a datagram
            self._reset()
        return out

    def _decode_whole_frames(self, data: bytes, out: list[Message]) -> bytes:
        """Datagram fast path: hand each complete MAVLink 2 frame at the front of `data` straight to pymavlink's
        `decode` (CRC, signature, unpack: the very checks `parse_char` runs on it, without its per-frame buffer
        handling); returns the rest (from the first byte that does not start such a frame) for `parse_char`."""
        mav = self._mav
        i, n = 0, len(data)
        while n - i >= MIN_FRAME_LEN:
            if data[i] != DIALECT.PROTOCOL_MARKER_V2 or data[i + 2] & ~DIALECT.MAVLINK_IFLAG_SIGNED:
                break
            end = i + data[i + 1] + MIN_FRAME_LEN + (SIGNATURE_LEN if data[i + 2] & DIALECT.MAVLINK_IFLAG_SIGNED else 0)
            if end > n:
                break
            if self._ignored and data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16 in self._ignored:
                self.ignored_frames += 1
                i = end
                continue
            frame = bytearray(data[i:end])
            try:
                m = mav.decode(frame)
            except DIALECT.MAVError as exc:
                m = DIALECT.MAVLink_bad_data(frame, exc.message)
                mav.total_receive_errors += 1
            else:
                mav.total_packets_received += 1
            mav.total_bytes_received += end - i
            if self._accept(m):
                out.append(m)
            i = end
        return data[i:] if i else data

    def enable_signing(self, key: bytes, link_id: int, allow_unsigned: Callable[[int], bool] | None = None) -> None:
        """Sign outgoing frames with the 32-byte `key` on `link_id` (0..255) and reject incoming frames not
        signed with it, except message ids for which `allow_unsigned(msg_id)` is True. The signing clock
        starts at wall-clock time (as MAVProxy's), so peers accept the new stream."""
        if len(key) != 32:
            raise ValueError(f"signing key must be 32 bytes, got {len(key)}")
        if not 0 <= link_id <= 255:
            raise ValueError(f"link_id must be 0..255, got {link_id}")
        signing = self._mav.signing
        signing.secret_key = bytes(key)
        signing.sign_outgoing = True
        signing.link_id = link_id
        signing.timestamp = max(signing.timestamp, _signing_now())
        # Replay protection across restarts: pymavlink accepts a new stream up to 60 s behind our clock, so a
        # frame captured before this process started works again once. Refuse new streams older than now.
        self._not_before = signing.timestamp
        self._mav.check_signature = self._check_signature
        self._allow_unsigned = allow_unsigned
        signing.allow_unsigned_callback = self._allow if allow_unsigned is not None else None

    def _check_signature(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        """pymavlink's check, after refusing a new stream whose timestamp predates signing's start."""
        stream = (msgbuf[-13], src_system, src_component)
        if stream not in self._mav.signing.stream_timestamps:
            low, high = struct.unpack("<IH", msgbuf[-12:-6])
            if low + (high << 32) < self._not_before:
                self.old_streams_rejected += 1
                return False
        ok: bool = type(self._mav).check_signature(self._mav, msgbuf, src_system, src_component)
        return ok

    def disable_signing(self) -> None:
        """Stop signing and accept unsigned frames again."""
        signing = self._mav.signing
        signing.secret_key = None
        signing.sign_outgoing = False
        signing.allow_unsigned_callback = None
        self._allow_unsigned = None

    def _allow(self, _mav: Any, message_id: int) -> bool:
        return self._allow_unsigned is not None and self._allow_unsigned(message_id)

    def _accept(self, m: Any) -> bool:
        kind: str = m.get_type()
        if kind == "BAD_DATA":
            if m.reason != "Invalid signature":
                self.bad_frames += 1
            elif len(m.data) > 2 and m.data[2] & DIALECT.MAVLINK_IFLAG_SIGNED:
                self.bad_signatures += 1
            else:
                self.unsigned_rejected += 1
            return False
        if kind.startswith("UNKNOWN_"):
            self.bad_frames += 1
            return False
        self.good_frames += 1
        if self.signing:
            if m.get_signed():
                self.good_signatures += 1
            else:
                self.unsigned_accepted += 1
        return True

    def _reset(self) -> None:
        self._mav.buf = bytearray()
        self._mav.buf_index = 0
        self._mav.expected_length = DIALECT.HEADER_LEN_V1 + 2


def _signing_now() -> int:
    return int((time.time() - _SIGNING_EPOCH_S) * 100_000)
