"""Reference preview: the references the autopilot knows will take effect over the controller's horizon (held
timed setpoints), assembled without sockets; the same trajectory in the in-process runner; the controllers that
use it (LPV-MPC, the NMPC peer) and the one that does not (the PID), and a closed loop that acts ahead of a step.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.app import Autopilot
from autopilot.control.base import Array, Disturbance, Tick, horizon_references
from autopilot.control.factory import Kind, build_controller
from autopilot.manager.modes import FlightMode
from autopilot.manager.setpoints import TimedSchedule, TimedSetpoint, preview_references
from autopilot.model.vehicle import load_vehicle
from messages import mav
from sitl.runner import run_in_process
from sitl.scenario import parse_scenario
from sitl.setpoints import command, held_references, timed_profile, timed_setpoint
from tests.support.fakes import feed_step, from_gcs, make_core
from tests.support.scenarios import cruise

STEP = 10_000
GCS = (255, 190)
REF = np.array([1.0, 0.0, 0.0])
NEVER = 10**12  # a setpoint timeout that never fires


def sp(t_usec: int, u: float, q: float = 0.0, r: float = 0.0) -> TimedSetpoint:
    return TimedSetpoint(t_usec, u, q, r, GCS)


def applied_tick_by_tick(ref: Array, held: list[TimedSetpoint], now: int, steps: int) -> Array:
    """What the vehicle core would have in force at each of the next ticks: TimedSchedule.due, tick by tick."""
    sched = TimedSchedule()
    for s in held:
        sched.hold(s)
    cur, out = ref.copy(), np.zeros((steps, 3))
    for i in range(1, steps + 1):
        for s in sched.due(now + i * STEP):
            cur = np.array([s.u_m_s, s.q_rad_s, s.r_rad_s])
        out[i - 1] = cur
    return out


# ------------------------------------------------------------------ assembly from the held setpoints (pure)


def test_the_preview_fills_a_given_buffer_in_place_with_the_same_references() -> None:
    """The vehicle core hands its own (MPC_N, 3) buffer, so that its tick allocates nothing: same rows, same
    object back, and a buffer left over from an earlier tick is overwritten whole."""
    held = [sp(25_000, 1.2), sp(50_000, 1.4, q=0.01)]
    buf = np.full((10, 3), 99.0)
    got = preview_references(REF, held, 0, STEP, 10, 0, NEVER, buf)
    assert got is buf
    np.testing.assert_array_equal(got, preview_references(REF, held, 0, STEP, 10, 0, NEVER))
    assert preview_references(REF, [sp(500_000, 1.5)], 0, STEP, 10, 0, NEVER, buf) is None


def test_held_setpoints_are_previewed_as_the_zero_order_hold_of_what_takes_effect_at_each_tick() -> None:
    held = [sp(25_000, 1.2), sp(50_000, 1.4, q=0.01), sp(200_000, 2.0)]  # the last beyond a 10-tick horizon
    out = preview_references(REF, held, 0, STEP, 10, 0, NEVER)
    assert out is not None and out.shape == (10, 3)
    np.testing.assert_array_equal(out[:2, 0], [1.0, 1.0])  # ticks at 10, 20 ms: the reference in force
    np.testing.assert_array_equal(out[2:4, 0], [1.2, 1.2])  # 25 ms takes effect at the 30 ms tick
    np.testing.assert_array_equal(out[4:, 0], [1.4] * 6)
    np.testing.assert_array_equal(out[4:, 1], [0.01] * 6)


@settings(max_examples=200, deadline=None)
@given(
    now_steps=st.integers(0, 50),
    offsets=st.lists(st.integers(1, 400_000), min_size=0, max_size=12, unique=True),
    steps=st.integers(1, 30),
)
def test_the_preview_is_exactly_what_the_schedule_applies_tick_by_tick(
    now_steps: int, offsets: list[int], steps: int
) -> None:
    now = now_steps * STEP
    held = [sp(now + o, 1.0 + 0.01 * j, r=0.001 * j) for j, o in enumerate(sorted(offsets))]
    out = preview_references(REF, held, now, STEP, steps, now, NEVER)
    expected = applied_tick_by_tick(REF, held, now, steps)
    if out is None:
        np.testing.assert_array_equal(expected, np.tile(REF, (steps, 1)))
    else:
        np.testing.assert_array_equal(out, expected)


def test_a_setpoint_replaced_mid_horizon_is_previewed_with_its_replacement() -> None:
    sched = TimedSchedule()
    sched.hold(sp(30_000, 1.2))
    sched.hold(sp(60_000, 1.5))
    sched.hold(sp(60_000, 1.7))  # the same time again: replaces it
    out = preview_references(REF, sched.held(), 0, STEP, 8, 0, NEVER)
    assert out is not None
    np.testing.assert_array_equal(out[:, 0], [1.0, 1.0, 1.2, 1.2, 1.2, 1.7, 1.7, 1.7])


def test_nothing_within_the_horizon_is_no_preview() -> None:
    assert preview_references(REF, [], 0, STEP, 10, 0, NEVER) is None
    assert preview_references(REF, [sp(500_000, 1.5)], 0, STEP, 10, 0, NEVER) is None


def test_a_stale_schedule_ends_the_preview_where_the_setpoint_timeout_would_fire() -> None:
    # Last setpoint took effect at 0, timeout 50 ms: 30 ms renews it (until 80 ms), but the next is held for
    # 140 ms, after the timeout fires at the 90 ms tick: neither it nor anything after it is previewed.
    held = [sp(30_000, 1.2), sp(140_000, 1.6), sp(150_000, 1.8)]
    out = preview_references(REF, held, 0, STEP, 20, 0, 50_000)
    assert out is not None
    np.testing.assert_array_equal(out[:2, 0], [1.0, 1.0])
    np.testing.assert_array_equal(out[2:, 0], [1.2] * 18)  # held from the last previewed setpoint on


# ------------------------------------------------------------------ in the vehicle core


class Recorder:
    """The core's controller, recording the preview each tick was given (a test double: the real controller
    still steps)."""

    def __init__(self, inner: object) -> None:
        self.inner = inner
        self.previews: list[Array | None] = []
        self.refs: list[Array] = []

    def __getattr__(self, name: str) -> object:
        return getattr(self.inner, name)

    def step(self, x: Array, ref: Array, disturbance: Disturbance | None = None, preview: Array | None = None) -> Tick:
        self.refs.append(np.array(ref))
        self.previews.append(None if preview is None else np.array(preview))
        tick: Tick = self.inner.step(x, ref, disturbance, preview)  # type: ignore[attr-defined]
        return tick


@pytest.fixture
def app() -> Autopilot:
    """An armed autopilot core on fake links at step 0, its controller recorded."""
    core, _gcs, _link = make_core()
    feed_step(core, 0)
    core.on_gcs(from_gcs(timed_setpoint(0, 1.2, 0.0, 0.0)))  # the reference in force before arming
    core.on_gcs(from_gcs(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 21196.0)))
    assert core.core.armed
    core.core.ctrl = Recorder(core.core.ctrl)  # type: ignore[assignment]
    return core


def recorder(app: Autopilot) -> Recorder:
    rec = app.core.ctrl
    assert isinstance(rec, Recorder)
    return rec


def test_the_core_previews_its_timed_setpoints_over_the_horizon_and_applies_them_as_previewed(app: Autopilot) -> None:
    n = int(app.core.params["MPC_N"])
    for t, u in ((30_000, 1.25), (70_000, 1.5)):
        app.on_gcs(from_gcs(timed_setpoint(t, u, 0.0, 0.0)))
    feed_step(app, 1)
    rec = recorder(app)
    first = rec.previews[-1]
    assert first is not None and first.shape == (n, 3)
    for k in range(2, 2 + n):
        feed_step(app, k)
    # Row i of tick 1's preview is the reference in force at tick 1 + i + 1 ... as applied.
    applied = np.array(rec.refs[1 : 1 + n])
    np.testing.assert_allclose(first, applied, atol=1e-6)  # float32 on the wire
    assert rec.previews[-1] is None  # everything held has taken effect: nothing left to preview


def test_a_live_setpoint_cancels_the_preview(app: Autopilot) -> None:
    app.on_gcs(from_gcs(timed_setpoint(50_000, 1.5, 0.0, 0.0)))
    feed_step(app, 1)
    assert recorder(app).previews[-1] is not None
    assert app.core.live_rates(0.0, 0.01)  # cancels the timed schedule
    feed_step(app, 2)
    assert recorder(app).previews[-1] is None


def test_no_preview_outside_guided(app: Autopilot) -> None:
    app.on_gcs(from_gcs(timed_setpoint(50_000, 1.5, 0.0, 0.0)))
    feed_step(app, 1)
    assert recorder(app).previews[-1] is not None
    app.core.set_mode(FlightMode.DEPTH_HOLD)
    feed_step(app, 3)
    assert recorder(app).previews[-1] is None


def test_the_previewed_end_is_where_the_core_enters_the_setpoint_failsafe(app: Autopilot) -> None:
    app.core.set_param("FS_SP_TIMEOUT", 0.1)
    app.on_gcs(from_gcs(timed_setpoint(50_000, 1.25, 0.0, 0.0)))
    app.on_gcs(from_gcs(timed_setpoint(300_000, 1.5, 0.0, 0.0)))  # after the timeout: never in force in time
    feed_step(app, 1)
    first = recorder(app).previews[-1]
    assert first is not None
    assert not np.any(np.isclose(first[:, 0], 1.5))
    fired_at = None
    for k in range(2, 30):
        feed_step(app, k)
        if app.core.fs.setpoint and fired_at is None:
            fired_at = k
    # The timeout runs from the 50 ms setpoint: 0.16 s - 0.05 s > 0.1 s at tick 16, as the preview assumed.
    assert fired_at == 16


# ------------------------------------------------------------------ the same trajectory in-process


_STEP = cruise("r_step", 3.0, "steps = [{ t_s = 2.0, amplitude = 2.0 }]")


def test_in_process_references_are_the_timed_profiles_hold() -> None:
    sc = parse_scenario(_STEP)
    msgs, _ = timed_profile(sc, 0, sc.duration_s)
    t_usec = np.arange(301, dtype=np.int64) * STEP
    held = held_references(sc, t_usec)
    sched = TimedSchedule()
    for m in msgs:
        sched.hold(TimedSetpoint(int(m.time_usec), m.speed_m_s, m.pitch_rate_rad_s, m.yaw_rate_rad_s, GCS))
    cur = np.zeros(3)
    for k, t in enumerate(t_usec):
        for s in sched.due(int(t)):
            cur = np.array([s.u_m_s, s.q_rad_s, s.r_rad_s])
        np.testing.assert_allclose(held[k], cur, atol=1e-6)  # what a lockstep autopilot has in force


def test_horizon_references_hold_the_last_row_and_the_reference_without_preview() -> None:
    out = np.zeros((4, 3))
    preview = np.array([[1.0, 0.0, 0.1], [1.1, 0.0, 0.2]])
    np.testing.assert_array_equal(horizon_references(REF, preview, out)[:, 2], [0.1, 0.2, 0.2, 0.2])
    np.testing.assert_array_equal(horizon_references(REF, None, out), np.tile(REF, (4, 1)))
    np.testing.assert_array_equal(horizon_references(REF, preview[:0], out), np.tile(REF, (4, 1)))


# ------------------------------------------------------------------ closed loop: acting ahead of a step


def rudder(kind: Kind, preview: bool) -> tuple[Array, Array, int]:
    """(t, commanded rudder rad, horizon) of an in-process yaw-rate step at 2 s (in force from the 2.0 s tick)."""
    ctrl = build_controller(kind, load_vehicle(), {"mpc": {"preview": preview}})
    log = run_in_process(parse_scenario(_STEP), kind, controller=ctrl, progress=False).log
    horizon = getattr(ctrl.main, "mpc", None)
    n = horizon.settings.horizon if horizon is not None else 0
    return log.t, log.inputs[:, 1], n


def test_preview_moves_the_rudder_before_a_yaw_rate_step_and_holding_does_not() -> None:
    t, ahead, n = rudder(Kind.LPV_MPC, preview=True)
    _, held, _ = rudder(Kind.LPV_MPC, preview=False)
    _, pid, _ = rudder(Kind.PID, preview=True)
    step_s, dt = 2.0, 0.01
    before_window = t < step_s - n * dt - 1e-9  # the step not yet within the horizon: the same plan either way
    window = (t >= step_s - n * dt - 1e-9) & (t < step_s - 1e-9)  # the step within the horizon, not yet in force
    np.testing.assert_allclose(ahead[before_window], held[before_window], atol=1e-9)
    # Previewed: the rudder moves ahead of the step, the way a starboard turn (+r) needs (negative rudder:
    # positive rudder turns to port), by degrees; held, it only follows straight running's slow roll-yaw
    # oscillation (a few tenths of a degree either way, for every controller) until the step is in force.
    lead = ahead[window] - held[window]
    assert lead.min() < -np.radians(1.0)
    assert lead[-1] < -np.radians(1.0)  # the tick before the step: well into the turn's direction
    assert np.ptp(held[window]) < 0.25 * np.ptp(ahead[window])
    # The PID has no preview: nothing but that oscillation before the step either.
    assert np.ptp(pid[window]) < 0.25 * np.ptp(ahead[window])
