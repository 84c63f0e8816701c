"""Process-run metrics: the SITL's truth and the autopilot's own run log, tick by tick, nothing filled in."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from autopilot.control.base import Limits, Mode, Status
from autopilot.control.factory import limits_of
from autopilot.model.actuators import trim_position
from autopilot.runlog import RUN_LOG_COLUMNS, RunLogWriter
from sitl.metrics import compute_metrics
from sitl.procrun import read_truth
from sitl.runner import scenario_vehicle
from sitl.scenario import parse_scenario
from sitl.truth_log import TruthLog

SCENARIO = parse_scenario('name = "t"\nduration_s = 0.1\n[initial]\nu_m_s = 1.5\n[reference.u_m_s]\noffset = 1.5\n')


def _files(tmp: Path) -> tuple[Path, Path]:
    truth, ap = tmp / "truth.csv", tmp / "ap.csv"
    log, writer = TruthLog(truth), RunLogWriter(ap)
    x = np.zeros(12)
    x[0] = 1.5
    for k in range(10):
        cmd = np.array([0.01 * k, 0.0, 5.0])
        log.row(k * 0.01, x, cmd, True, np.array([0.005 * k, 0.0, 4.0]))
        if k in (3, 4, 7):  # the autopilot logged these ticks only; tick 4 fell back
            row = {c: "0" for c in RUN_LOG_COLUMNS}
            row.update(t_s=f"{k * 0.01:.4f}", mode=str(int(Mode.LPV_MPC)), solver_status=str(int(Status.FAILED)))
            row.update(fallback="1" if k == 4 else "0", solve_us=f"{100 + k}")
            writer.row([row[c] for c in RUN_LOG_COLUMNS])
    log.close()
    writer.close()
    return truth, ap


def test_counters_come_from_the_autopilot_log_and_are_not_forward_filled(tmp_path: Path) -> None:
    truth, ap = _files(tmp_path)
    log = read_truth(truth, SCENARIO, 10, ap)
    assert list(np.flatnonzero(log.status == Status.FAILED)) == [3, 4, 7]
    assert list(np.flatnonzero(log.fallback)) == [4]
    assert np.all(log.status[[0, 1, 2, 5, 6, 8, 9]] == Status.NOT_RUN)
    assert list(np.flatnonzero(np.isfinite(log.solve_us))) == [3, 4, 7] and log.solve_us[7] == 107.0
    m = compute_metrics(log, scenario_limits(), "lpv-mpc", "t")
    assert m["solver"]["failures"] == 3 and m["solver"]["fallbacks"] == 1
    assert m["solver"]["p50_us"] == 104.0


def test_travel_is_the_sitls_actual_positions_from_trim(tmp_path: Path) -> None:
    truth, ap = _files(tmp_path)
    log = read_truth(truth, SCENARIO, 10, ap)
    np.testing.assert_allclose(log.actual[:, 0], 0.005 * np.arange(10))
    np.testing.assert_allclose(log.inputs[:, 0], 0.01 * np.arange(10))
    np.testing.assert_allclose(log.u_initial, trim_position(scenario_vehicle(SCENARIO), 1.5))
    m = compute_metrics(log, scenario_limits(), "lpv-mpc", "t")
    assert (
        m["effort"]["sum_abs_du"][0] == np.float64(0.045).round(12) or abs(m["effort"]["sum_abs_du"][0] - 0.045) < 1e-9
    )
    assert abs(m["effort_commanded"]["sum_abs_du"][0] - 0.09) < 1e-9


def scenario_limits() -> Limits:
    return limits_of(scenario_vehicle(SCENARIO))
