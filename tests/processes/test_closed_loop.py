"""`sitl run --in-process` as a program: the run outputs (metrics.json schema, log, figures) and the refusal to
overwrite without --force."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from tests.support.scenarios import FROM_REST


def test_metrics_schema_and_cli_outputs(tmp_path: Path) -> None:
    scen = tmp_path / "short.toml"
    scen.write_text(FROM_REST.replace("duration_s = 25.0", "duration_s = 8.0"))
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "sitl.cli", "run", "--in-process", "--scenario", str(scen), "--out", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    for sub in ("lpv-mpc", "pid"):
        m = json.loads((out / sub / "metrics.json").read_text())
        keys = {"controller", "scenario", "duration_s", "channels", "effort", "effort_commanded", "constraints"}
        assert set(m) == keys | {"solver"}
        assert set(m["channels"]) == {"u", "q", "r"}
        assert set(m["channels"]["q"]) == {"rmse", "iae", "max_abs"}
        assert len(m["effort"]["sum_abs_du"]) == 3 and set(m["effort_commanded"]) == set(m["effort"])
        assert set(m["solver"]) == {"p50_us", "p99_us", "max_us", "failures", "fallbacks"}
        assert (out / sub / "log.csv").stat().st_size > 0
        assert (out / sub / "fig6_controls.png").exists()
    assert (out / "fig3_q.png").exists()
    # Never overwrite without --force.
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert again.returncode == 2 and "--force" in again.stderr
