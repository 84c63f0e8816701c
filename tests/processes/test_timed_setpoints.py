"""Two lockstep runs of the paper scenario's time-varying profile, sent as REMUS_TIMED_SETPOINTs, are
byte-identical."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from autopilot.control.factory import Kind
from sitl.procrun import run_processes
from sitl.scenario import load_scenario


def test_lockstep_runs_of_a_time_varying_profile_are_byte_identical(tmp_path: Path) -> None:
    """The paper scenario's references change from 2.5 s (q) and 5.5 s (r) on; the player sends them as timed
    setpoints ahead of the vehicle clock, so two runs give the same truth log byte for byte."""
    sc = load_scenario("paper")
    refs = sc.references(np.arange(0.0, 8.0, 0.01))
    assert np.ptp(refs[:, 1]) > 0.05 and np.ptp(refs[:, 2]) > 0.05
    a = run_processes(sc, Kind.LPV_MPC, tmp_path / "a", duration_s=8.0)
    b = run_processes(sc, Kind.LPV_MPC, tmp_path / "b", duration_s=8.0)
    assert a.returncodes == b.returncodes == {"sitl": 0, "autopilot": 0}
    assert not any("late" in t for t in a.statustexts + b.statustexts)
    assert a.truth_csv is not None and b.truth_csv is not None
    data = a.truth_csv.read_bytes()
    assert len(data.splitlines()) == 801
    assert data == b.truth_csv.read_bytes()
