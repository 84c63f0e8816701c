"""Command parameters (autopilot/gcs/commands.py): NaN in an unused parameter is ignored, NaN in a used one is its
default or a refusal with the reason; COMMAND_INT maps onto COMMAND_LONG's parameters."""

from __future__ import annotations

import math

import pytest

from autopilot.gcs.commands import CommandParamError, command_params, params_of_command_int
from messages import mav

NAN = math.nan


def test_mavsdk_style_nan_in_unused_params_is_ignored() -> None:
    assert command_params(mav.MAV_CMD_COMPONENT_ARM_DISARM, [1.0, NAN, NAN, NAN, NAN, NAN, NAN])[:2] == [1.0, 0.0]
    speed = command_params(mav.MAV_CMD_DO_CHANGE_SPEED, [1.0, 1.2, -1.0, NAN, NAN, NAN, NAN])
    assert speed[1] == 1.2
    req = command_params(mav.MAV_CMD_REQUEST_MESSAGE, [148.0, NAN, NAN, NAN, NAN, NAN, NAN])
    assert req[:2] == [148.0, 0.0]


def test_nan_in_a_used_param_without_default_is_refused_with_the_reason() -> None:
    with pytest.raises(CommandParamError, match="param1"):
        command_params(mav.MAV_CMD_COMPONENT_ARM_DISARM, [NAN] * 7)
    with pytest.raises(CommandParamError, match="param2 is inf"):
        command_params(mav.MAV_CMD_DO_CHANGE_SPEED, [1.0, math.inf, 0, 0, 0, 0, 0])


def test_nan_speed_means_no_change() -> None:
    assert command_params(mav.MAV_CMD_DO_CHANGE_SPEED, [NAN] * 7)[1] == -1.0


def test_unknown_commands_pass_unread() -> None:
    assert math.isnan(command_params(31000, [NAN] * 7)[0])


def test_command_int_maps_onto_command_long() -> None:
    assert params_of_command_int(1.0, 2.0, 3.0, 4.0, 5, 6, 7.0) == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]
