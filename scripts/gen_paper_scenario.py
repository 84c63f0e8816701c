"""Write autopilot/data/paper_scenario.npz: the paper scenario evaluated, for `autopilot bench` (which must not
import the simulator). Re-run after changing sitl/scenarios/paper.toml; tests/test_bench.py checks that the
stored data still agrees with the scenario and that the autopilot's closed loop reproduces `sitl`'s.

    .venv/bin/python scripts/gen_paper_scenario.py
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from autopilot.replay import DATA_PATH, ScenarioData, save_scenario  # noqa: E402
from sitl.runner import DT_S  # noqa: E402
from sitl.scenario import Scenario, load_scenario  # noqa: E402
from sitl.setpoints import held_references  # noqa: E402


def evaluate(scenario: Scenario) -> ScenarioData:
    """The scenario as the closed loop consumes it (sitl.runner.run_in_process's inputs)."""
    if scenario.vehicle_file is not None:
        raise ValueError("the stored scenario uses the nominal vehicle file")
    n = round(scenario.duration_s / DT_S)
    return ScenarioData(
        name=scenario.name,
        dt_s=DT_S,
        refs=held_references(scenario, np.arange(n, dtype=np.int64) * round(DT_S * 1e6)),
        x0=np.array(scenario.x0, dtype=np.float64),
        current_ned_m_s=np.array(scenario.current_ned_m_s, dtype=np.float64),
        ballast_n=scenario.ballast_n,
        controller=scenario.controller,
    )


def main() -> int:
    argparse.ArgumentParser(description=__doc__).parse_args()  # --help only: no options
    data = evaluate(load_scenario("paper"))
    save_scenario(DATA_PATH, data)
    print(f"wrote {DATA_PATH.relative_to(ROOT)} ({DATA_PATH.stat().st_size} bytes, {data.refs.shape[0]} ticks)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
