"""The autopilot's parameter table: names (<= 16 chars, MAVLink PARAM_* protocol), ranges and validation.

Every parameter is a float on the wire (MAV_PARAM_TYPE_REAL32). A value is accepted only if it is finite, inside
its range, integral where the parameter is a count or an enum, and (for the MPC parameters) if the MpcSettings
built from the whole table with it is valid: that check is the controllers' (the shell injects it,
autopilot.control.factory.params_check), so the table builds no controller and knows no vehicle. It holds no I/O
and no clock.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from autopilot.control.base import ENGAGE_SPEED_M_S, Kind
from autopilot.control.mpc import PRODUCT_MPC, MpcSettings


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: its name, range and meaning."""

    name: str
    """MAVLink param_id (<= 16 ASCII chars)."""
    default: float
    """Value at boot."""
    lo: float
    """Smallest accepted value (inclusive)."""
    hi: float
    """Largest accepted value (inclusive)."""
    doc: str
    """Meaning and unit."""
    integer: bool = False
    """Only integral values are accepted (counts, enums)."""


_MPC_DEFAULTS = {f.name: f.default for f in dataclasses.fields(MpcSettings)}
# The weights at boot are the product's tuned ones, as every other caller of mpc_settings gets: the parameters
# override the whole MpcSettings, so Table 1 defaults here silently replaced TUNED_MPC in the process.
_Q: Any = PRODUCT_MPC["Q"]
_S: Any = PRODUCT_MPC["S"]
_R: Any = PRODUCT_MPC["R"]
_DU: Any = _MPC_DEFAULTS["du_max"]
_N: Any = PRODUCT_MPC["horizon"]
_PREVIEW: Any = PRODUCT_MPC["preview"]

SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("MPC_N", float(_N), 1, 100, "MPC prediction/control horizon (steps)", integer=True),
    ParamSpec("MPC_Q_U", _Q[0], 0.0, 1e6, "MPC running weight on speed error (1/(m/s)^2)"),
    ParamSpec("MPC_Q_Q", _Q[1], 0.0, 1e6, "MPC running weight on pitch-rate error (1/(rad/s)^2)"),
    ParamSpec("MPC_Q_R", _Q[2], 0.0, 1e6, "MPC running weight on yaw-rate error (1/(rad/s)^2)"),
    ParamSpec("MPC_S_U", _S[0], 0.0, 1e6, "MPC terminal weight on speed error"),
    ParamSpec("MPC_S_Q", _S[1], 0.0, 1e6, "MPC terminal weight on pitch-rate error"),
    ParamSpec("MPC_S_R", _S[2], 0.0, 1e6, "MPC terminal weight on yaw-rate error"),
    ParamSpec("MPC_R_DS", _R[0], 1e-6, 1e6, "MPC weight on stern-plane increments (1/rad^2)"),
    ParamSpec("MPC_R_DR", _R[1], 1e-6, 1e6, "MPC weight on rudder increments (1/rad^2)"),
    ParamSpec("MPC_R_X", _R[2], 1e-6, 1e6, "MPC weight on thrust increments (1/N^2)"),
    ParamSpec("LIM_DDS_DEG", math.degrees(_DU[0]), 0.01, 13.6, "largest stern-plane change per tick (deg)"),
    ParamSpec("LIM_DDR_DEG", math.degrees(_DU[1]), 0.01, 13.6, "largest rudder change per tick (deg)"),
    ParamSpec("LIM_DX_N", _DU[2], 0.01, 10.0, "largest thrust change per tick (N)"),
    ParamSpec("ENGAGE_SPD", ENGAGE_SPEED_M_S, 0.1, 2.0, "speed above which the main controller engages (m/s)"),
    ParamSpec("FS_SP_TIMEOUT", 1.0, 0.1, 60.0, "setpoint or stick loss failsafe timeout, vehicle time (s)"),
    ParamSpec("FS_SENS_TIMEOUT", 0.5, 0.05, 10.0, "sensor-stale failsafe timeout, wall clock, real time (s)"),
    ParamSpec("CTRL_KIND", 0.0, 0, 1, "controller: 0 LPV-MPC, 1 PID", integer=True),
    ParamSpec(
        "FS_ACTION", 0.0, 0, 1, "on setpoint/stick loss: 0 hold depth+heading at FS_SPEED, 1 surface", integer=True
    ),
    ParamSpec("FS_SPEED", 1.0, 0.6, 2.0, "speed of the hold failsafe (m/s)"),
    ParamSpec("FS_EST_ACTION", 0.0, 0, 1, "estimator failure: 0 resume when back, 1 surface (latched)", integer=True),
    # Added after the others: a ground station's cached PARAM_VALUE indices stay valid.
    ParamSpec(
        "MPC_PREVIEW", float(_PREVIEW), 0, 1, "MPC reference preview: 0 hold, 1 the timed setpoints held", integer=True
    ),
)

CONTROLLER_PARAMS = frozenset(s.name for s in SPECS if s.name.startswith(("MPC_", "LIM_", "ENGAGE", "CTRL")))
"""Parameters whose change rebuilds the controller (bumpless)."""

_KINDS = (Kind.LPV_MPC, Kind.PID)


class ParamError(ValueError):
    """A PARAM_SET refused: unknown name, out of range or an invalid MPC configuration."""


Check = Callable[[dict[str, Any]], None]
"""Validates the controller overrides of a candidate table (``ParamTable.controller_overrides``), raising
ValueError when they make an invalid controller."""


class ParamTable:
    """Current parameter values, in `SPECS` order (the PARAM_VALUE index). ``check`` (None: none) validates every
    candidate table's controller overrides before a value is accepted."""

    def __init__(self, kind: Kind = Kind.LPV_MPC, check: Check | None = None) -> None:
        self._check = check
        self._specs = {s.name: s for s in SPECS}
        self._values = {s.name: float(s.default) for s in SPECS}
        self._values["CTRL_KIND"] = float(_KINDS.index(kind))

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in SPECS)

    def __len__(self) -> int:
        return len(SPECS)

    def spec(self, name: str) -> ParamSpec:
        """The spec of `name` (KeyError if unknown)."""
        return self._specs[name]

    def index(self, name: str) -> int:
        """Index of `name` (KeyError if unknown)."""
        if name not in self._specs:
            raise KeyError(name)
        return self.names.index(name)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def set(self, name: str, value: float) -> float:
        """Validate and apply; returns the value now in force. Raises ParamError (table unchanged) if refused."""
        spec = self._specs.get(name)
        if spec is None:
            raise ParamError(f"unknown parameter {name}")
        if not math.isfinite(value) or not spec.lo <= value <= spec.hi:
            raise ParamError(f"{name} {value:g} out of range {spec.lo:g}..{spec.hi:g}")
        if spec.integer and value != round(value):
            raise ParamError(f"{name} must be an integer")
        candidate = dict(self._values)
        candidate[name] = float(round(value)) if spec.integer else float(value)
        try:
            if self._check is not None:
                self._check(_controller_overrides(candidate))
        except ValueError as exc:
            raise ParamError(f"{name} rejected: {exc}") from exc
        self._values = candidate
        return self._values[name]

    @property
    def kind(self) -> Kind:
        return _KINDS[int(self._values["CTRL_KIND"])]

    def controller_overrides(self) -> dict[str, Any]:
        """Overrides for `build_controller` from the current values."""
        return _controller_overrides(self._values)


def _controller_overrides(v: dict[str, float]) -> dict[str, Any]:
    return {"mpc": _mpc_overrides(v), "engage_speed_m_s": v["ENGAGE_SPD"]}


def _mpc_overrides(v: dict[str, float]) -> dict[str, Any]:
    return {
        "horizon": int(v["MPC_N"]),
        "preview": bool(v["MPC_PREVIEW"]),
        "Q": (v["MPC_Q_U"], v["MPC_Q_Q"], v["MPC_Q_R"]),
        "S": (v["MPC_S_U"], v["MPC_S_Q"], v["MPC_S_R"]),
        "R": (v["MPC_R_DS"], v["MPC_R_DR"], v["MPC_R_X"]),
        "du_max": (math.radians(v["LIM_DDS_DEG"]), math.radians(v["LIM_DDR_DEG"]), v["LIM_DX_N"]),
    }
