"""Closed-loop behaviour: start from rest with bumpless transfer, PID limits, scenario files, run outputs."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from autopilot.control.base import Mode
from autopilot.control.factory import Kind, build_controller, limits_of
from autopilot.control.pid import Pid, PidSettings
from autopilot.model.vehicle import load_vehicle
from sitl.metrics import compute_metrics
from sitl.runner import run_in_process
from sitl.scenario import ScenarioError, load_scenario, parse_scenario
from tests.support.scenarios import FROM_REST

VEH = load_vehicle().with_ballast(0.0)


@pytest.mark.parametrize("kind", [Kind.LPV_MPC, Kind.PID])
def test_start_from_rest_engages_without_a_jump(kind: Kind) -> None:
    scenario = parse_scenario(FROM_REST, "rest.toml")
    res = run_in_process(scenario, kind, progress=False)
    log = res.log
    modes = log.mode
    assert modes[0] == Mode.STARTUP
    main = Mode.LPV_MPC if kind is Kind.LPV_MPC else Mode.PID
    k = int(np.argmax(modes == main))
    assert k > 0 and modes[-1] == main
    assert log.states[k, 0] >= 0.5  # engaged at the engage speed
    du = np.abs(np.diff(log.inputs, axis=0))
    lim = np.array(res.limits.du_max)
    assert np.all(du <= lim + 1e-9)  # no jump at the hand-over (nor anywhere)
    assert np.all(du[k - 2 : k + 2] <= lim + 1e-9)
    assert abs(log.states[-1, 0] - 1.2) < 0.05
    assert abs(log.states[-1, 5] - math.radians(3.0)) < math.radians(0.5)


def test_pid_respects_limits_and_winds_up_no_further() -> None:
    lim = limits_of(VEH)
    pid = Pid(PidSettings(), lim)
    pid.reset(np.zeros(3))
    x = np.zeros(12)
    x[0] = 1.5
    for _ in range(500):  # an unreachable yaw-rate reference: the rudder saturates
        tick = pid.step(x, np.array([1.5, 0.0, 1.0]))
        assert np.all(np.asarray(lim.u_min) - 1e-12 <= tick.u) and np.all(tick.u <= np.asarray(lim.u_max) + 1e-12)
    assert tick.u[1] == pytest.approx(-lim.u_max[1])
    # Reference back to zero: conditional integration lets the rudder leave the limit at once.
    tick2 = pid.step(x, np.array([1.5, 0.0, 0.0]))
    assert abs(tick2.u[1]) < abs(tick.u[1])


def test_pid_settings_checked() -> None:
    with pytest.raises(ValueError, match="dt_s"):
        PidSettings(dt_s=0.0)
    with pytest.raises(ValueError, match="q"):
        PidSettings(q=dataclasses.replace(PidSettings().q, kp=-1.0))
    with pytest.raises(ValueError, match="unknown MPC setting"):
        build_controller(Kind.LPV_MPC, VEH, {"mpc": {"horizn": 5}})
    with pytest.raises(ValueError, match="horizon"):
        build_controller(Kind.LPV_MPC, VEH, {"mpc": {"horizon": 0}})


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ('name = "x"\nduration_s = 1.0\n[reference]\nv_m_s = {}', "v_m_s"),
        ('name = "x"\nduration_s = -1.0\n[reference]', "duration_s"),
        (
            'name = "x"\nduration_s = 1.0\n[reference.q_deg_s]\nsines = [{ t0_s = 1, t1_s = 2, amplitude = 1 }]',
            "period_s",
        ),
        ('name = "x"\nduration_s = 1.0\n[reference.u_m_s]\noffset = "fast"', "reference.u_m_s.offset"),
        ('name = "x"\nduration_s = 1.0\n[reference]\n[initial]\nspeed = 1', "initial.speed"),
        ("duration_s = 1.0\n[reference]", "name"),
    ],
)
def test_invalid_scenario_names_the_field(text: str, field: str) -> None:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, "bad.toml")
    assert field in str(info.value) and "bad.toml" in str(info.value)


def test_builtin_paper_scenario_spans_the_speed_range() -> None:
    s = load_scenario("paper")
    refs = s.references(np.arange(0.0, s.duration_s, 0.01))
    assert refs[:, 0].min() == pytest.approx(1.0) and refs[:, 0].max() == pytest.approx(2.0)
    assert np.abs(refs[:, 1]).max() > 0 and np.abs(refs[:, 2]).max() > 0
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario("no-such-scenario")


def test_compute_metrics_counts_violations() -> None:
    scenario = parse_scenario(FROM_REST.replace("duration_s = 25.0", "duration_s = 2.0"), "s.toml")
    res = run_in_process(scenario, Kind.PID, progress=False)
    m = compute_metrics(res.log, res.limits, "pid", "s")
    assert m["constraints"]["violations"] == 0
    res.log.inputs[10, 1] = 1.0  # a rudder jump far beyond the rate and absolute limits
    assert compute_metrics(res.log, res.limits, "pid", "s")["constraints"]["violations"] >= 1
