"""Reading a text file a user named, with an error that says what is wrong with it.

Shared by the loaders of vehicle files (autopilot.model.vehicle), scenarios and campaign specs (sitl): each
passes its own error class, so each format keeps its exception type while the wording lives here once.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

ErrorFactory = Callable[[str, str | None, str], Exception]
"""``err(path, field, message)``: the caller's error class (field None: the file as a whole)."""


def read_utf8(path: str | Path, err: ErrorFactory) -> str:
    """The text of ``path``; ``err(path, None, ...)`` if it cannot be read or is not UTF-8 (the offending byte and
    its offset named)."""
    p = Path(path)
    try:
        return p.read_text(encoding="utf-8")
    except OSError as exc:
        raise err(str(p), None, f"cannot read: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise err(str(p), None, f"not UTF-8 text (byte {exc.object[exc.start]:#04x} at offset {exc.start})") from exc
