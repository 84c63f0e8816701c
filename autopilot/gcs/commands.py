"""COMMAND_LONG / COMMAND_INT parameters as the autopilot's handlers read them (pure, no I/O).

common.xml lets a sender put NaN in a parameter it does not use ("NaN = use the default"), and MAVSDK does so
in every command. `command_params` therefore reads only the parameters a command uses: NaN in an unused one is
ignored, NaN in a used one takes that parameter's default if it has one, and is refused with the reason only
where the command cannot do without a value. COMMAND_INT carries params 5 and 6 as integers (x, y) and 7 as a
float (z): `params_of_command_int` turns them back into the seven floats of COMMAND_LONG, so both messages are
handled by the same code.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType

from messages import mav

REQUIRED = math.nan
"""Marker default: the parameter has no default, NaN there is refused."""


@dataclass(frozen=True)
class ParamUse:
    """Which parameters (1-based) a command reads, each with the value NaN stands for (REQUIRED: none)."""

    defaults: Mapping[int, float]


USES: Mapping[int, ParamUse] = MappingProxyType(
    {
        mav.MAV_CMD_COMPONENT_ARM_DISARM: ParamUse({1: REQUIRED, 2: 0.0}),
        mav.MAV_CMD_DO_SET_MODE: ParamUse({1: REQUIRED, 2: REQUIRED, 3: 0.0}),
        mav.MAV_CMD_DO_CHANGE_SPEED: ParamUse({2: -1.0}),  # NaN speed: "no change", as -1
        mav.MAV_CMD_SET_MESSAGE_INTERVAL: ParamUse({1: REQUIRED, 2: 0.0}),  # NaN interval: the default rate
        mav.MAV_CMD_REQUEST_MESSAGE: ParamUse({1: REQUIRED, 2: 0.0}),
        mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: ParamUse({1: 1.0}),
    }
)


class CommandParamError(ValueError):
    """A used parameter is not finite and has no default: the reason, for the refusal's STATUSTEXT."""


def command_params(command: int, params: Sequence[float]) -> list[float]:
    """The seven parameters with NaN resolved for `command` (unused ones 0.0). CommandParamError naming the
    parameter if a used one is ±inf, or NaN without a default. Unknown commands: every parameter passes as is
    (they are answered UNSUPPORTED without being read)."""
    use = USES.get(command)
    if use is None:
        return [float(p) for p in params]
    out = [0.0] * 7
    for i, default in use.defaults.items():
        v = float(params[i - 1])
        if math.isnan(v) and not math.isnan(default):
            v = default
        if not math.isfinite(v):
            raise CommandParamError(f"command {command}: param{i} is {v} (it has no default)")
        out[i - 1] = v
    return out


def params_of_command_int(p1: float, p2: float, p3: float, p4: float, x: int, y: int, z: float) -> list[float]:
    """COMMAND_INT's parameters as COMMAND_LONG's seven floats (x and y are params 5 and 6 as integers)."""
    return [p1, p2, p3, p4, float(x), float(y), z]
