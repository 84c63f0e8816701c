"""The ground stations' setpoint schedule without sockets: live rate setpoints every period with a speed command
when the speed changes, and a timed profile sent ahead of the vehicle clock, each setpoint once."""

from __future__ import annotations

import math

from messages import mav
from sitl.scenario import parse_scenario
from sitl.setpoints import SETPOINT_LEAD_S, SETPOINT_PERIOD_S, TIMED_AHEAD_S, SetpointPlayer, scenario_references

RAMP = """
name = "ramp"
duration_s = 4.0
[reference.u_m_s]
offset = 1.0
ramps = [{ t0_s = 1.0, t1_s = 2.0, amplitude = 0.5 }]
[reference.r_deg_s]
offset = 2.0
"""


def kinds(msgs: list[mav.Message]) -> list[str]:
    return [mav.msg_type(m) for m in msgs]


def test_live_setpoints_every_period_and_a_speed_command_when_the_speed_changes() -> None:
    player = SetpointPlayer(scenario_references(parse_scenario(RAMP, "ramp.toml")))
    first = player.due(0.0)
    assert kinds(first) == ["COMMAND_LONG", "SET_ATTITUDE_TARGET"]
    assert first[0].command == mav.MAV_CMD_DO_CHANGE_SPEED and first[0].param2 == 1.0
    assert first[1].body_yaw_rate == math.radians(2.0)
    assert player.due(SETPOINT_PERIOD_S / 2) == []  # not due yet
    assert kinds(player.due(SETPOINT_PERIOD_S)) == ["SET_ATTITUDE_TARGET"]  # same speed: no command
    during_ramp = player.due(1.5)
    assert kinds(during_ramp) == ["COMMAND_LONG", "SET_ATTITUDE_TARGET"]
    assert during_ramp[0].param2 == 1.0 + 0.5 * (0.5 + SETPOINT_LEAD_S)  # half a period ahead
    assert during_ramp[1].time_boot_ms == 1500


def test_fixed_rates_without_a_speed_send_no_speed_command() -> None:
    player = SetpointPlayer(lambda _t: (None, 0.01, -0.02))
    assert kinds(player.due(0.0)) == ["SET_ATTITUDE_TARGET"]
    assert SetpointPlayer(None).due(0.0) == []  # nothing to fly


def test_the_timed_profile_goes_out_ahead_of_the_clock_each_setpoint_once() -> None:
    scenario = parse_scenario(RAMP, "ramp.toml")
    player = SetpointPlayer(None, scenario)
    assert player.timed
    sent = player.due(0.0)
    assert len(sent) == round(TIMED_AHEAD_S / SETPOINT_PERIOD_S) + 1  # the grid from 0 to 2 s
    assert player.due(0.0) == []
    sent += player.due(0.5)
    sent += player.due(10.0)  # past the end: up to the scenario's last grid time only
    times = [int(m.time_usec) for m in sent]
    assert times == sorted(set(times)) and times[-1] == round(scenario.duration_s * 1e6)
    assert len(times) == round(scenario.duration_s / SETPOINT_PERIOD_S) + 1
