"""The durable store (results.jsonl, appended and fsynced per run) and the columnar table built from it."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

TIMING_SUFFIXES = ("_us", "wall_s")  # columns that measure the machine, not the closed loop


RESULTS_JSONL = "results.jsonl"


def read_rows(path: Path) -> dict[str, dict[str, Any]]:
    """Finished rows by key. A torn last line (killed mid-write) is cut off so appends continue cleanly."""
    if not path.exists():
        return {}
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    if end < len(data):
        with path.open("r+b") as f:
            f.truncate(end)
    rows: dict[str, dict[str, Any]] = {}
    for line in data[:end].splitlines():
        if line.strip():
            row = json.loads(line)
            rows[row["key"]] = row
    return rows


class RowLog:
    """Append-only JSON lines, each flushed and fsynced before the next run is recorded."""

    def __init__(self, path: Path) -> None:
        self._f = path.open("a", encoding="utf-8")

    def append(self, row: dict[str, Any]) -> None:
        self._f.write(json.dumps(row, allow_nan=True) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        self._f.close()


def build_table(rows: Sequence[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Columns from rows (already in table order): float64, bool or str; a missing value is NaN / False / ''."""
    names: list[str] = []
    for r in rows:
        names.extend(k for k in r if k not in names)
    cols: dict[str, np.ndarray] = {}
    for name in names:
        vals = [r.get(name) for r in rows]
        present = [v for v in vals if v is not None]
        if len(present) == len(vals) and all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
            cols[name] = np.array(vals, dtype=np.int64)
        elif all(isinstance(v, bool) for v in present):
            cols[name] = np.array([bool(v) for v in vals], dtype=bool)
        elif all(isinstance(v, int | float) and not isinstance(v, bool) for v in present):
            cols[name] = np.array([math.nan if v is None else float(v) for v in vals], dtype=np.float64)
        else:
            cols[name] = np.array(["" if v is None else str(v) for v in vals], dtype=str)
    return cols


def write_table(cols: dict[str, np.ndarray], out: Path) -> None:
    np.savez_compressed(out / "results.npz", **cols)  # type: ignore[arg-type]
    names = list(cols)
    n = len(next(iter(cols.values()))) if cols else 0
    with (out / "results.csv").open("w", encoding="utf-8") as f:
        f.write(",".join(names) + "\n")
        for i in range(n):
            f.write(",".join(_csv_cell(cols[c][i]) for c in names) + "\n")


def _csv_cell(v: Any) -> str:
    if isinstance(v, np.floating):
        return repr(float(v))
    s = str(v)
    return '"' + s.replace('"', '""') + '"' if ("," in s or '"' in s) else s


def load_table(path: Path) -> dict[str, np.ndarray]:
    """``results.npz`` back as {column: array}."""
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def is_timing(column: str) -> bool:
    return column.endswith(TIMING_SUFFIXES)
