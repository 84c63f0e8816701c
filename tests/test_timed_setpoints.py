"""REMUS_TIMED_SETPOINT: setpoints that take effect at a vehicle time (the autopilot core in-process); the
repeatable lockstep run they make possible is in tests/processes/."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.app import Autopilot
from autopilot.manager.setpoints import MAX_TIMED_SETPOINTS
from messages import mav
from messages.mav import Message
from sitl.scenario import load_scenario
from sitl.setpoints import command, setpoint, timed_profile, timed_setpoint
from tests.support.fakes import feed_step, from_gcs, make_core

STEP_US = 10_000


def timed(t_usec: int, u: float = 1.2, q: float = 0.0, r: float = 0.0) -> Message:
    return from_gcs(timed_setpoint(t_usec, u, q, r))


@pytest.fixture
def app() -> Autopilot:
    """A fresh autopilot core on fake links, its clock at step 0, armed by GCS 255/190."""
    core, _gcs, _link = make_core()
    feed_step(core, 0)
    core.on_gcs(from_gcs(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 21196.0)))
    assert core.core.armed
    return core


def texts(core: Autopilot) -> list[str]:
    return list(core.core.count.status)


def test_timed_setpoints_take_effect_at_their_vehicle_time_in_order(app: Autopilot) -> None:
    # Values exact in the wire's float32. Sent out of order: the schedule sorts them.
    app.on_gcs(timed(10 * STEP_US, u=1.375, r=0.25))
    app.on_gcs(timed(5 * STEP_US, u=1.25, q=0.0625, r=0.125))
    app.on_gcs(timed(5 * STEP_US, u=1.25, q=0.0625, r=0.1875))  # the same time again: replaces the first
    seen = []
    for k in range(1, 13):
        feed_step(app, k)
        seen.append(tuple(float(v) for v in app.core.ref))
    assert seen[:4] == [(1.0, 0.0, 0.0)] * 4  # the boot default until 50 ms
    assert seen[4:9] == [(1.25, 0.0625, 0.1875)] * 5
    assert seen[9:] == [(1.375, 0.0, 0.25)] * 3
    assert app.core.count.late_setpoints == 0 and app.core.count.rejected_setpoints == 0
    assert app.core.last_setpoint_s == pytest.approx(0.1)  # the timeout runs from the time it took effect


def test_a_late_timed_setpoint_takes_effect_at_once_and_is_counted(app: Autopilot) -> None:
    for k in range(1, 4):
        feed_step(app, k)
    app.on_gcs(timed(2 * STEP_US, r=0.125))
    assert app.core.count.late_setpoints == 1 and float(app.core.ref[2]) == 0.125
    assert any("late" in t for t in texts(app))


@pytest.mark.parametrize(
    ("t_usec", "u", "q", "why"),
    [
        (STEP_US, math.nan, 0.0, "non-finite"),
        (STEP_US, 3.0, 0.0, "envelope"),
        (STEP_US, 1.0, 0.5, "envelope"),
        (61_000_000, 1.0, 0.0, "ahead"),
    ],
)
def test_bad_timed_setpoints_are_rejected(app: Autopilot, t_usec: int, u: float, q: float, why: str) -> None:
    app.on_gcs(timed(t_usec, u=u, q=q))
    assert app.core.count.rejected_setpoints == 1 and not app.core.timed
    assert any(why in t for t in texts(app))


def test_a_full_schedule_rejects_new_times_and_keeps_what_it_holds(app: Autopilot) -> None:
    for i in range(MAX_TIMED_SETPOINTS):
        app.on_gcs(timed((2 * i + 2) * STEP_US, r=0.25 if i == 0 else 0.0))
    app.on_gcs(timed((2 * MAX_TIMED_SETPOINTS + 2) * STEP_US))  # after all held ones
    app.on_gcs(timed(3 * STEP_US))  # between held ones: must not push the earliest out
    assert len(app.core.timed) == MAX_TIMED_SETPOINTS and app.core.count.rejected_setpoints == 2
    app.on_gcs(timed(4 * STEP_US, r=0.125))  # a time already held: replaced, not rejected
    assert app.core.count.rejected_setpoints == 2
    feed_step(app, 1)
    feed_step(app, 2)
    assert float(app.core.ref[2]) == 0.25
    feed_step(app, 4)
    assert float(app.core.ref[2]) == 0.125


def test_a_stale_duplicate_does_not_bring_an_old_reference_back(app: Autopilot) -> None:
    app.on_gcs(timed(2 * STEP_US, r=0.25))
    app.on_gcs(timed(4 * STEP_US, r=0.0))
    for k in range(1, 6):
        feed_step(app, k)
    app.on_gcs(timed(2 * STEP_US, r=0.25))  # the step-2 frame again, long after
    assert float(app.core.ref[2]) == 0.0 and app.core.count.late_setpoints == 0
    app.on_gcs(timed(5 * STEP_US, r=0.125))  # newer than the last applied but already due: late, applied
    assert float(app.core.ref[2]) == 0.125 and app.core.count.late_setpoints == 1


def test_arming_drops_timed_setpoints_queued_by_another_gcs() -> None:
    core, _gcs, _link = make_core()
    feed_step(core, 0)
    other = mav.message(
        "REMUS_TIMED_SETPOINT",
        time_usec=5 * STEP_US,
        target_system=1,
        target_component=1,
        speed_m_s=1.0,
        pitch_rate_rad_s=0.0,
        yaw_rate_rad_s=0.25,
    )
    (foreign,) = mav.Codec(1, 1).decode(mav.Codec(200, 190).encode(other))
    core.on_gcs(foreign)
    core.on_gcs(timed(6 * STEP_US, r=0.125))  # ours (255/190)
    core.on_gcs(from_gcs(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 21196.0)))
    assert [e.time_usec for e in core.core.timed.held()] == [6 * STEP_US]
    assert any("other GCSs dropped" in t for t in texts(core))


@pytest.mark.parametrize("how", ["live rate setpoint", "live speed setpoint", "disarm"])
def test_live_setpoints_and_disarming_cancel_the_schedule(app: Autopilot, how: str) -> None:
    app.on_gcs(timed(50 * STEP_US, r=0.25))
    if how == "live rate setpoint":
        app.on_gcs(from_gcs(setpoint(0.0, 0.05)))
    elif how == "live speed setpoint":
        app.on_gcs(from_gcs(command(mav.MAV_CMD_DO_CHANGE_SPEED, 1.0, 1.1, -1.0)))
    else:
        app.on_gcs(from_gcs(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)))
    assert not app.core.timed
    assert any(t.startswith("timed setpoints cancelled") for t in texts(app))
    for k in range(1, 60):
        feed_step(app, k)
    assert float(app.core.ref[2]) != 0.25


def test_timed_profile_walks_the_grid_once_with_the_half_period_lead() -> None:
    sc = load_scenario("paper")
    first, nxt = timed_profile(sc, 0, 2.0)
    again, same = timed_profile(sc, nxt, 2.0)
    assert [m.time_usec for m in first] == [k * 20_000 for k in range(101)] and (again, same) == ([], nxt)
    ref = sc.references(np.array([3.01]))[0]
    (m,) = [m for m in timed_profile(sc, nxt, 3.0)[0] if m.time_usec == 3_000_000]
    assert (m.speed_m_s, m.pitch_rate_rad_s, m.yaw_rate_rad_s) == pytest.approx(tuple(ref), abs=1e-6)
