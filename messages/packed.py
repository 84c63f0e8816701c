"""Messages packed once, without a pymavlink message object: the SITL's per-step sensor frames.

`Codec.encode` frames a `PackedMessage` byte-identically to the pymavlink message built from the same fields.
"""

from __future__ import annotations

import functools
import inspect
import operator
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Final

from messages.dialect import DIALECT, FieldValue, Message, char_fields, message, message_class


@dataclass(frozen=True)
class _Layout:
    """What framing a message needs without pymavlink objects (from the generated class)."""

    name: str
    msg_id: int
    crc_extra: bytes
    packer: Callable[..., bytes]
    values: Callable[[dict[str, Any]], tuple[Any, ...]]
    """The field values in wire order (arrays still whole)."""
    fields: frozenset[str]
    arrays: tuple[tuple[int, int], ...]
    """(index in wire order, length) of the numeric array fields, flattened into the payload."""
    defaults: dict[str, Any]
    """Extension fields and their defaults (the only fields that may be left out)."""
    fieldnames: tuple[str, ...]


@functools.cache
def _layout(name: str) -> _Layout:
    cls = message_class(name)
    types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    order = tuple(cls.ordered_fieldnames)
    arrays = tuple(
        (i, int(n)) for i, (f, n) in enumerate(zip(order, cls.array_lengths, strict=True)) if n and types[f] != "char"
    )
    getter = operator.itemgetter(*order)
    values = getter if len(order) > 1 else lambda d: (getter(d),)
    params = inspect.signature(cls.__init__).parameters.values()
    defaults = {p.name: p.default for p in params if p.name != "self" and p.default is not p.empty}
    return _Layout(
        name, int(cls.id), bytes((cls.crc_extra,)), cls.unpacker.pack, values, frozenset(order), arrays, defaults,
        tuple(cls.fieldnames),
    )  # fmt: skip


def _crc(data: bytes, extra: bytes) -> int:
    """MAVLink's CRC-16/MCRF4XX over `data` then the CRC_EXTRA byte (pymavlink's x25crc, fastcrc if present)."""
    if DIALECT.mcrf4xx is not None:
        return int(DIALECT.mcrf4xx(extra, DIALECT.mcrf4xx(data, 0xFFFF)))
    crc = DIALECT.x25crc(data)
    crc.accumulate(extra)
    return int(crc.crc)


_HEADER_V2: Final = struct.Struct("<BBBBBBBHB")
_CRC: Final = struct.Struct("<H")


class PackedMessage:
    """A message whose payload is packed once, at construction, without a pymavlink message object.

    For the few messages sent every lockstep step (the SITL's sensor frames): `Codec.encode` frames it
    byte-identically to the pymavlink message built from the same fields (same header, sequence number,
    MAVLink 2 trailing-zero truncation and CRC; with signing on it packs that pymavlink message instead).
    Fields read back as attributes, as given. Build with `packed_message`.
    """

    __slots__ = ("_fields", "_layout", "_payload")

    def __init__(self, layout: _Layout, fields: dict[str, Any], payload: bytes) -> None:
        self._layout, self._fields, self._payload = layout, fields, payload

    def get_type(self) -> str:
        return self._layout.name

    def get_msgId(self) -> int:
        return self._layout.msg_id

    def get_srcSystem(self) -> int:
        return 0  # as a pymavlink message not yet packed

    def get_srcComponent(self) -> int:
        return 0

    def get_fieldnames(self) -> list[str]:
        return list(self._layout.fieldnames)

    def get_msgbuf(self) -> bytearray:
        return bytearray()  # not framed yet (frames come from Codec.encode)

    def __getattr__(self, name: str) -> Any:
        try:
            return self._fields[name]
        except KeyError:
            raise AttributeError(name) from None

    def to_message(self) -> Message:
        """The equivalent pymavlink message."""
        return message(self._layout.name, **self._fields)

    def frame(self, seq: int, source_system: int, source_component: int) -> bytes:
        """The unsigned MAVLink 2 frame, exactly as pymavlink's `pack` builds it."""
        lay, payload = self._layout, self._payload
        header = _HEADER_V2.pack(
            DIALECT.PROTOCOL_MARKER_V2, len(payload), 0, 0, seq, source_system, source_component,
            lay.msg_id & 0xFFFF, lay.msg_id >> 16,
        )  # fmt: skip
        frame = header + payload
        return frame + _CRC.pack(_crc(frame[1:], lay.crc_extra))


def packed_message(name: str, /, **fields: FieldValue) -> PackedMessage:
    """`message(name, **fields)` packed at once (see PackedMessage); the same fields are required.

    Raises ValueError for an unknown name or a value that does not fit its field, TypeError for unknown or
    missing fields."""
    lay = _layout(name)
    if fields.keys() != lay.fields:
        unknown = fields.keys() - lay.fields
        missing = sorted(lay.fields - fields.keys() - lay.defaults.keys())
        if unknown or missing:
            raise TypeError(f"{name}: unknown fields {sorted(unknown)}, missing fields {missing}")
        fields = {**lay.defaults, **fields}
    values: Sequence[Any] = lay.values(fields)
    if lay.arrays:
        flat = list(values)
        for i, n in reversed(lay.arrays):
            flat[i : i + 1] = [flat[i][j] for j in range(n)]
        values = flat
    if char_fields(name):
        values = [v.encode("ascii", errors="replace") if isinstance(v, str) else v for v in values]
    try:
        payload = lay.packer(*values)
    except (struct.error, IndexError, TypeError) as exc:
        raise ValueError(f"cannot encode {name}: {exc}") from exc
    return PackedMessage(lay, fields, payload.rstrip(b"\0") or payload[:1])  # MAVLink 2 truncation
