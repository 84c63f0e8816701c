"""Closed-loop behaviour: start from rest with bumpless transfer, PID limits, scenario files, run outputs."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from autopilot.control.base import Mode
from autopilot.control.factory import Kind, build_controller, limits_of
from autopilot.control.pid import Pid, PidGains, PidSettings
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


def test_pid_fin_gains_scale_with_one_over_u_squared_without_a_bump() -> None:
    """Fin gains go as (u0 / u)^2 (fin authority ~ u^2); a speed change moves no output by itself."""
    lim = limits_of(VEH)
    s = PidSettings(q=PidGains(kp=0.5, ki=0.0), r=PidGains(kp=0.5, ki=0.0), schedule_speed_m_s=1.5)
    pid = Pid(s, lim)
    x, ref = np.zeros(12), np.array([0.0, 0.01, -0.01])
    out = {}
    for u in (0.75, 1.5, 3.0):
        pid.reset(np.zeros(3))
        x[0] = ref[0] = u
        out[u] = pid.step(x, ref).u
    assert out[1.5][0] == pytest.approx(-0.5 * 0.01) and out[1.5][1] == pytest.approx(0.5 * 0.01)
    assert out[3.0][:2] == pytest.approx(out[1.5][:2] / 4) and out[0.75][:2] == pytest.approx(out[1.5][:2] * 4)
    assert pid.gain_scale(0.1) == pid.gain_scale(s.schedule_min_speed_m_s) == pytest.approx((1.5 / 0.5) ** 2)
    # With an integral term built up at one speed, a new speed at zero error leaves the fins where they are.
    pid = Pid(PidSettings(), lim)
    pid.reset(np.zeros(3))
    x[0] = 1.0
    for _ in range(200):
        pid.step(x, np.array([1.0, 0.01, 0.01]))
    for _ in range(100):  # zero error: settle where the integral terms hold the fins (no rate limit active)
        held = pid.step(x, np.array([1.0, 0.0, 0.0])).u
    assert np.all(np.abs(held[:2]) > 1e-3)
    x[0] = 2.0
    np.testing.assert_allclose(pid.step(x, np.array([2.0, 0.0, 0.0])).u[:2], held[:2], atol=1e-6)


def test_pid_settings_checked() -> None:
    with pytest.raises(ValueError, match="dt_s"):
        PidSettings(dt_s=0.0)
    with pytest.raises(ValueError, match="schedule"):
        PidSettings(schedule_min_speed_m_s=2.0)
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


def test_travel_is_measured_on_the_actual_positions() -> None:
    """Effort is what the actuators did (slew-limited), the commands' own figures are kept apart."""
    scenario = parse_scenario(FROM_REST.replace("duration_s = 25.0", "duration_s = 20.0"), "s.toml")
    res = run_in_process(scenario, Kind.PID, progress=False)
    log = res.log
    slew = math.radians(VEH.limits.fin_rate_max_deg_s) * log.dt_s
    assert np.all(np.abs(np.diff(log.actual[:, :2], axis=0)) <= slew + 1e-12)
    m = compute_metrics(log, res.limits, "pid", "s")
    actual = np.sum(np.abs(np.diff(np.vstack([log.actual_initial, log.actual]), axis=0)), axis=0)
    np.testing.assert_allclose(m["effort"]["sum_abs_du"], actual)
    commanded = np.sum(np.abs(np.diff(np.vstack([log.u_initial, log.inputs]), axis=0)), axis=0)
    np.testing.assert_allclose(m["effort_commanded"]["sum_abs_du"], commanded)
    log.inputs[100:, 1] += 0.1  # a command the rudder could not follow within the tick: commanded travel only
    m2 = compute_metrics(log, res.limits, "pid", "s")
    assert m2["effort"] == m["effort"] and m2["effort_commanded"]["sum_abs_du"][1] > commanded[1] + 0.09
