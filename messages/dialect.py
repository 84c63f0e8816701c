"""The generated REMUS dialect (messages/generated/remus.py: common.xml plus the REMUS_* messages) as the rest of
`messages` uses it: the message type, message construction by keyword and the frame sizes.

pymavlink is untyped: `DIALECT` keeps its `Any` in one place. Nothing outside `messages/` imports this module;
callers use `messages.mav`, which re-exports `Message`, `FieldValue` and `message`.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any, Final, Protocol

from messages.generated import remus as _remus

DIALECT: Any = _remus
"""The generated module (its `MAVLink` class, message classes and enum constants)."""


class Message(Protocol):
    """A MAVLink message (a pymavlink `MAVLink_message`): fields are attributes in the units of the XML;
    char[] fields read back as `str`."""

    def get_type(self) -> str: ...
    def get_msgId(self) -> int: ...
    def get_srcSystem(self) -> int: ...
    def get_srcComponent(self) -> int: ...
    def get_fieldnames(self) -> list[str]: ...
    def get_msgbuf(self) -> bytearray: ...
    def __getattr__(self, name: str) -> Any: ...


FieldValue = int | float | str | bytes | Sequence[float]

MIN_FRAME_LEN: Final[int] = DIALECT.HEADER_LEN_V2 + 2
"""MAVLink 2 header + CRC: a frame is this plus its payload (plus the signature)."""
SIGNATURE_LEN: Final[int] = DIALECT.MAVLINK_SIGNATURE_BLOCK_LEN


@functools.cache
def message_class(name: str) -> Any:
    cls = getattr(DIALECT, f"MAVLink_{name.lower()}_message", None)
    if cls is None or getattr(cls, "msgname", None) != name:
        raise ValueError(f"unknown MAVLink message {name!r} (not in the remus dialect)")
    return cls


@functools.cache
def char_fields(name: str) -> frozenset[str]:
    cls = message_class(name)
    return frozenset(n for n, t in zip(cls.fieldnames, cls.fieldtypes, strict=True) if t == "char")


def message(name: str, /, **fields: FieldValue) -> Message:
    """Build message `name` (e.g. "HEARTBEAT", "REMUS_ACTUATOR") from its fields by keyword.

    All non-extension fields are required; char[] fields take `str` (encoded as ASCII, '?' for anything else).
    Raises ValueError for an unknown message name, TypeError for unknown or missing fields.
    """
    cls = message_class(name)
    chars = char_fields(name)
    if chars:
        fields = {
            k: v.encode("ascii", errors="replace") if k in chars and isinstance(v, str) else v
            for k, v in fields.items()
        }
    msg: Message = cls(**fields)
    return msg
