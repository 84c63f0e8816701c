"""`sitl run --plant-file` with a bad plant file (in-process and through the processes): one line naming file
and field, exit status 2, nothing written."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

COEFF20 = Path(__file__).resolve().parents[2] / "sitl" / "plants" / "remus100_coeff20.toml"


def test_bad_plant_file_is_a_one_line_error_naming_file_and_field(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(COEFF20.read_text().replace("X_uu = ", "X_uu = 'fast' # "))
    for extra in (["--in-process"], []):
        out = subprocess.run(
            [sys.executable, "-m", "sitl.cli", "run", *extra, "--plant-file", str(bad), "--out", str(tmp_path / "o")],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert out.returncode == 2
        assert out.stderr.strip().count("\n") == 0
        assert str(bad) in out.stderr and "hydrodynamics.X_uu" in out.stderr
        assert not (tmp_path / "o").exists()
