"""scripts/process_cost.py runs end to end: a real-time pair, armed with setpoints, figures in its --json."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_process_cost_script_measures_a_real_time_pair(tmp_path: Path) -> None:
    out = tmp_path / "cost.json"
    cmd = [sys.executable, str(ROOT / "scripts" / "process_cost.py"), "--seconds", "0.5", "--no-cold"]
    done = subprocess.run([*cmd, "--json", str(out)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    cost = json.loads(out.read_text())
    assert cost["armed"] is True
    assert cost["cold_ready_s"] is None
    for key in ("disarmed_us_per_step", "armed_us_per_step", "rss_steady_mb", "warm_heartbeat_s", "import_rss_mb"):
        assert cost[key] > 0, key
    assert cost["warm_heartbeat_s"] <= cost["warm_ready_s"]
    assert "CPU armed" in done.stdout
