"""Field-by-field checks of parsed TOML documents, shared by the scenario and campaign file formats.

Every check raises ``err(path, field, message)``, the caller's own error class, so that each format keeps its
exception type while the rules (and their wording) live in one place.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Iterable
from typing import Any

ErrorFactory = Callable[[str, str | None, str], Exception]


class FieldError(ValueError):
    """A file is unreadable or a field in it is wrong; the message names the file and the field path."""

    def __init__(self, path: str, field_name: str | None, message: str) -> None:
        super().__init__(f"{path}: {field_name}: {message}" if field_name else f"{path}: {message}")
        self.path = path
        self.field_name = field_name


def number(err: ErrorFactory, path: str, where: str, v: object, lo: float = -math.inf) -> float:
    """A finite int or float (not a bool), at least ``lo``."""
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < lo:
        cond = "a finite number" if lo == -math.inf else f"a finite number >= {lo:g}"
        raise err(path, where, f"must be {cond}, got {v!r}")
    return float(v)


def integer(err: ErrorFactory, path: str, where: str, v: object, lo: int) -> int:
    """An int (not a bool), at least ``lo``."""
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise err(path, where, f"must be an integer >= {lo}, got {v!r}")
    return v


def table(err: ErrorFactory, path: str, where: str, v: object, allowed: set[str] | None) -> dict[str, Any]:
    """A TOML table whose keys are all in ``allowed`` (None: any keys)."""
    if not isinstance(v, dict):
        raise err(path, where, "must be a table")
    if allowed is not None:
        extra = sorted(set(v) - allowed)
        if extra:
            raise err(path, f"{where}.{extra[0]}" if where else extra[0], "unknown field")
    return v


def document(err: ErrorFactory, text: str, path: str, allowed: set[str], required: Iterable[str]) -> dict[str, Any]:
    """Parse ``text`` as TOML: only ``allowed`` top-level keys, every ``required`` one, and a non-empty ``name``."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise err(path, None, f"not valid TOML: {exc}") from exc
    top = table(err, path, "", doc, allowed)
    for key in required:
        if key not in top:
            raise err(path, key, "missing field")
    if "name" in top and (not isinstance(top["name"], str) or not top["name"]):
        raise err(path, "name", "must be a non-empty string")
    return top
