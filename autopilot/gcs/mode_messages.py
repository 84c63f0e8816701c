"""The modes as ground stations learn them (MAVLink standard-modes protocol): one AVAILABLE_MODES per mode, with
its ArduSub number and name, and CURRENT_MODE. Pure builders."""

from __future__ import annotations

from autopilot.manager.modes import MODE_NAMES, FlightMode
from messages import mav
from messages.mav import Message

MODE_ORDER = (FlightMode.MANUAL, FlightMode.STABILIZE, FlightMode.DEPTH_HOLD, FlightMode.GUIDED, FlightMode.SURFACE)
"""AVAILABLE_MODES.mode_index order (1-based)."""

_STANDARD = {FlightMode.DEPTH_HOLD: mav.MAV_STANDARD_MODE_ALTITUDE_HOLD}
_ADVANCED = frozenset({FlightMode.MANUAL})  # rate control: for a trained pilot


def available_modes(index: int = 0) -> list[Message]:
    """AVAILABLE_MODES for mode `index` (1-based), or for every mode with index 0 (MAV_CMD_REQUEST_MESSAGE's
    param2). ValueError for an index that does not exist."""
    if not 0 <= index <= len(MODE_ORDER):
        raise ValueError(f"AVAILABLE_MODES index {index} out of 1..{len(MODE_ORDER)}")
    wanted = range(1, len(MODE_ORDER) + 1) if index == 0 else [index]
    return [_available(i) for i in wanted]


def _available(index: int) -> Message:
    mode = MODE_ORDER[index - 1]
    return mav.message(
        "AVAILABLE_MODES",
        number_modes=len(MODE_ORDER),
        mode_index=index,
        standard_mode=_STANDARD.get(mode, mav.MAV_STANDARD_MODE_NON_STANDARD),
        custom_mode=int(mode),
        properties=mav.MAV_MODE_PROPERTY_ADVANCED if mode in _ADVANCED else 0,
        mode_name=MODE_NAMES[mode],
    )


def current_mode(mode: FlightMode, intended: FlightMode) -> Message:
    """CURRENT_MODE: the mode in force and the one last commanded (they differ while a failsafe overrides)."""
    return mav.message(
        "CURRENT_MODE",
        standard_mode=_STANDARD.get(mode, mav.MAV_STANDARD_MODE_NON_STANDARD),
        custom_mode=int(mode),
        intended_custom_mode=int(intended),
    )
