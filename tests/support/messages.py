"""Sample messages and a poll-until helper for tests of the MAVLink links."""

from __future__ import annotations

import time
from collections.abc import Callable

from messages import mav


def heartbeat() -> mav.Message:
    return mav.message(
        "HEARTBEAT",
        type=mav.MAV_TYPE_SUBMARINE,
        autopilot=mav.MAV_AUTOPILOT_GENERIC,
        base_mode=mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        custom_mode=0,
        system_status=mav.MAV_STATE_STANDBY,
        mavlink_version=3,
    )


def mpc_status(time_usec: int = 1_000_000) -> mav.Message:
    return mav.message(
        "REMUS_MPC_STATUS",
        time_usec=time_usec,
        solve_time_us=850,
        qp_iterations=12,
        solver_status=mav.REMUS_SOLVER_STATUS_OK,
        cost=3.5,
        active_constraints=2,
        fallback_count=0,
        controller=mav.REMUS_CONTROLLER_LPV_MPC,
    )


def poll_until(conn: mav.Connection, kind: str, timeout_s: float = 5.0) -> list[mav.Message]:
    """Poll until a message of type `kind` arrives; every message received is returned."""
    got: list[mav.Message] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and kind not in {mav.msg_type(m) for m in got}:
        got += conn.poll(0.1)
    return got


def is_msg(kind: str, **fields: object) -> Callable[[mav.Message], bool]:
    """A predicate: a message of type `kind` whose `fields` have these values."""
    return lambda m: mav.msg_type(m) == kind and all(getattr(m, k) == v for k, v in fields.items())
