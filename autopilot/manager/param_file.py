"""Parameters persisted across restarts: a text file of `NAME VALUE` lines (MAVProxy's .parm layout, so
`param load` / `param save` files can be exchanged), written atomically, refused whole with the reason when bad.

`format_params` / `parse_params` are pure; `save_params` / `load_params` are the only I/O (called by the
process shell). A file is applied all or nothing: every line is checked by the parameter table's own validation
on a copy before anything takes effect.
"""

from __future__ import annotations

import copy
import math
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Protocol, TypeVar


class ParamFileError(ValueError):
    """A parameter file refused: the message names the file, the line and the reason."""


class _Table(Protocol):
    @property
    def names(self) -> tuple[str, ...]: ...
    def __getitem__(self, name: str) -> float: ...
    def set(self, name: str, value: float) -> float: ...


T = TypeVar("T", bound=_Table)

HEADER = "# REMUS autopilot parameters: NAME VALUE per line (written by the autopilot; MAVProxy .parm layout)\n"


def format_params(table: _Table) -> str:
    """Every parameter, one `NAME VALUE` line each, in table order; values round-trip exactly (repr)."""
    return HEADER + "".join(f"{name} {_value_text(table[name])}\n" for name in table.names)


def parse_params(text: str, source: str = "<string>") -> list[tuple[str, float]]:
    """(name, value) pairs of a parameter file, in file order. Blank lines and `#` comments are skipped; a
    comma may separate name and value (QGC / Mission Planner exports). ParamFileError on the first bad line."""
    out: list[tuple[str, float]] = []
    seen: set[str] = set()
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].replace(",", " ").strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) != 2:
            raise ParamFileError(f"{source}:{lineno}: expected 'NAME VALUE', got {raw.strip()!r}")
        name, value_text = parts
        try:
            value = float(value_text)
        except ValueError:
            raise ParamFileError(f"{source}:{lineno}: {name}: {value_text!r} is not a number") from None
        if not math.isfinite(value):
            raise ParamFileError(f"{source}:{lineno}: {name}: {value_text!r} is not finite")
        if name in seen:
            raise ParamFileError(f"{source}:{lineno}: {name} appears twice")
        seen.add(name)
        out.append((name, value))
    return out


def apply_params(table: T, pairs: Iterable[tuple[str, float]], source: str = "<string>") -> T:
    """A copy of `table` with every pair applied through its validation (`table.set`); `table` is unchanged.
    ParamFileError naming the parameter and the reason if any value is refused (unknown, out of range, ...)."""
    candidate = copy.copy(table)
    for name, value in pairs:
        try:
            candidate.set(name, value)
        except (KeyError, ValueError) as exc:
            raise ParamFileError(f"{source}: {exc}") from None
    return candidate


# ------------------------------------------------------------------------------------------ I/O (the shell's)
def save_params(path: Path, table: _Table) -> None:
    """Write the table to `path` atomically: a temporary file in the same directory, flushed and fsynced, then
    renamed over `path` (a crash leaves the old file or the new one, never half of one)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="ascii") as f:
            f.write(format_params(table))
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)  # the rename itself survives a power cut
    finally:
        os.close(dir_fd)


def load_params(path: Path, table: T) -> T:
    """`table` with the file's values applied, or `table` itself when the file does not exist (first boot).
    ParamFileError (nothing applied) if the file cannot be read or any line or value is refused."""
    path = Path(path)
    try:
        text = path.read_text(encoding="ascii")
    except FileNotFoundError:
        return table
    except (OSError, UnicodeDecodeError) as exc:
        raise ParamFileError(f"{path}: cannot read: {exc}") from None
    return apply_params(table, parse_params(text, str(path)), str(path))


def _value_text(v: float) -> str:
    return str(int(v)) if v == int(v) and abs(v) < 2**31 else repr(v)
