"""`sitl evaluate` as a program: JSON rows with ratios, and a bad plant file refused in one line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from tests.support.scenarios import cruise

SHORT = cruise("short", 3.0, "ramps = [{ t0_s = 1.0, t1_s = 1.5, amplitude = 2.0 }]")


def test_evaluate_prints_json_rows_with_ratios(tmp_path: Path) -> None:
    sc = tmp_path / "short.toml"
    sc.write_text(SHORT)
    cmd = [sys.executable, "-m", "sitl.cli", "evaluate", "--scenarios", str(sc), "--only", "in-process", "--json"]
    done = subprocess.run([*cmd, "--quiet"], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    rows = json.loads(done.stdout)
    assert len(rows) == 1 and rows[0]["scenario"] == "short" and rows[0]["how"] == "in-process"
    r = rows[0]
    assert r["ratios"]["q"] == r["rmse_q_deg_s"][0] / r["rmse_q_deg_s"][1]
    assert set(r["met"]) == {"u", "q", "r", "travel"}


def test_evaluate_refuses_a_bad_plant_file_in_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[mass]\n")
    cmd = [sys.executable, "-m", "sitl.cli", "evaluate", "--plant-file", str(bad), "--quiet"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stderr.strip().count("\n") == 0 and str(bad) in done.stderr
