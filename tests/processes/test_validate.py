"""`sitl validate` as a program: the JSON output and a bad vehicle file."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path


def test_cli_json() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "sitl.cli", "validate", "--json"], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    rows = json.loads(out.stdout)
    assert len({r["name"] for r in rows}) == len(rows) == 7  # the names: tests/test_validate.py
    for r in rows:
        assert set(r) == {"name", "expected", "measured", "tolerance", "unit", "passed"}


def test_cli_bad_vehicle_file(tmp_path: Path) -> None:
    bad = tmp_path / "v.toml"
    bad.write_text("[mass]\n")
    out = subprocess.run(
        [sys.executable, "-m", "sitl.cli", "validate", "--vehicle", str(bad)], capture_output=True, text=True
    )
    assert out.returncode == 2
    assert "mass.weight_n" in out.stderr
