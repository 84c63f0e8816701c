"""The mode outer loops (autopilot/manager/modes.py): stick scaling and signs, limits never exceeded, and holds that
converge when they close the loop around the real inner controller on the in-process plant."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from autopilot.control.factory import Kind, build_controller
from autopilot.manager.modes import (
    CENTRED,
    MODE_NAMES,
    FlightMode,
    Hold,
    ModeSettings,
    References,
    Sticks,
    capture,
    dead_band,
    depth_hold,
    manual,
    rate_limit,
    speed_from_stick,
    stabilize,
    sticks_from_manual_control,
    sticks_from_rc,
    surface,
)
from autopilot.model.dynamics import derivative, saturate
from autopilot.model.integrate import rk4_step
from autopilot.model.state import PHI, PSI, THETA, U, W, Z
from autopilot.model.vehicle import load_vehicle

S = ModeSettings()
axis = st.floats(-1.5, 1.5)
states = st.builds(
    lambda u, phi, theta, psi, z, w: _state(u, phi, theta, psi, z, w),
    st.floats(0.0, 2.5),
    st.floats(-0.3, 0.3),
    st.floats(-0.6, 0.6),
    st.floats(-math.pi, math.pi),
    st.floats(0.0, 100.0),
    st.floats(-0.5, 0.5),
)


def _state(u: float, phi: float = 0.0, theta: float = 0.0, psi: float = 0.0, z: float = 0.0, w: float = 0.0):  # type: ignore[no-untyped-def]
    x = np.zeros(12)
    x[U], x[W], x[PHI], x[THETA], x[PSI], x[Z] = u, w, phi, theta, psi, z
    return x


def test_ardusub_numbers_and_names() -> None:
    assert {m.name: int(m) for m in FlightMode} == {
        "STABILIZE": 0,
        "DEPTH_HOLD": 2,
        "GUIDED": 4,
        "SURFACE": 9,
        "MANUAL": 19,
    }
    assert set(MODE_NAMES) == set(FlightMode)


@given(st.floats(-2.0, 2.0), st.floats(0.0, 0.5))
def test_dead_band_is_odd_monotone_bounded_and_zero_inside(v: float, band: float) -> None:
    out = dead_band(v, band)
    assert -1.0 <= out <= 1.0
    assert dead_band(-v, band) == -out
    assert dead_band(min(v + 0.01, 2.0), band) >= out
    if abs(v) <= band:
        assert out == 0.0
    assert dead_band(1.0, band) == pytest.approx(1.0)


def test_manual_control_and_rc_scaling() -> None:
    assert sticks_from_manual_control(0, 500, 0) == CENTRED
    assert sticks_from_manual_control(1000, 1000, -1000) == Sticks(1.0, 1.0, -1.0)
    assert sticks_from_manual_control(5000, -50, 0) == Sticks(1.0, -1.0, 0.0)  # clipped
    rc = [1500] * 8
    rc[4], rc[2], rc[3] = 1900, 1100, 1700
    assert sticks_from_rc(rc) == Sticks(1.0, -1.0, 0.5)
    # 0 and UINT16_MAX release a channel: the axis keeps its previous value.
    assert sticks_from_rc([0, 0, 65535, 1500, 0, 0, 0, 0], Sticks(0.5, 0.25, 0.75)) == Sticks(0.5, 0.25, 0.0)


@given(axis, axis, axis, states)
def test_manual_yaw_stick_sign_gives_yaw_rate_sign_and_limits_hold(f: float, v: float, y: float, x) -> None:  # type: ignore[no-untyped-def]
    ref = manual(Sticks(f, v, y), x, S)
    lim = rate_limit(float(x[U]), S)
    assert abs(ref.q_rad_s) <= lim + 1e-12 and abs(ref.r_rad_s) <= lim + 1e-12
    assert 0.0 <= ref.u_m_s <= S.speed_max_m_s
    if abs(y) > S.dead_band and x[U] > 0.05:
        assert math.copysign(1.0, ref.r_rad_s) == math.copysign(1.0, y) and ref.r_rad_s != 0.0
        assert math.copysign(1.0, ref.q_rad_s or v) == math.copysign(1.0, v) or abs(v) <= S.dead_band
    if abs(y) <= S.dead_band:
        assert ref.r_rad_s == 0.0


@given(st.floats(0.0, 3.0))
def test_rate_limit_grows_with_speed_and_is_capped(u: float) -> None:
    lim = rate_limit(u, S)
    assert 0.0 <= lim <= S.rate_cap_rad_s
    assert rate_limit(u + 0.1, S) >= lim
    assert rate_limit(0.0, S) == 0.0


@given(axis, axis, axis, states, st.floats(-0.5, 0.5), st.floats(-4.0, 4.0), st.floats(0.0, 50.0))
def test_hold_modes_respect_limits(f, v, y, x, pitch, heading, depth) -> None:  # type: ignore[no-untyped-def]
    hold = Hold(pitch, heading, depth)
    lim = rate_limit(float(x[U]), S) + 1e-12
    for ref, new in (
        stabilize(hold, Sticks(f, v, y), x, 0.01, S),
        depth_hold(hold, Sticks(f, v, y), x, 0.01, S),
        (surface(hold, x, S), hold),
    ):
        assert abs(ref.q_rad_s) <= lim and abs(ref.r_rad_s) <= lim
        assert abs(new.pitch_rad) <= max(S.pitch_max_rad, abs(pitch)) + 1e-12
        assert (
            abs(math.remainder(new.heading_rad - x[PSI], math.tau))
            <= max(S.heading_lead_max_rad, abs(math.remainder(heading - x[PSI], math.tau))) + 1e-9
        )
        assert new.depth_m >= 0.0


def test_surface_climbs_nose_up_then_stops_at_the_surface() -> None:
    deep = surface(Hold(0.0, 0.0, 10.0), _state(1.0, z=10.0), S)
    assert deep.u_m_s == S.surface_speed_m_s and deep.q_rad_s > 0.0
    assert surface(Hold(0.0, 0.0, 0.0), _state(1.0, z=0.1), S) == References(0.0, 0.0, 0.0)


def test_depth_loop_asks_nose_up_when_too_deep() -> None:
    ref, new = depth_hold(Hold(0.0, 0.0, 5.0), CENTRED, _state(1.5, z=7.0), 0.01, S)
    assert new.pitch_rad > 0.0 and ref.q_rad_s > 0.0
    # Vertical stick up makes the held depth shallower, never above the surface.
    _, up = depth_hold(Hold(0.0, 0.0, 0.001), Sticks(0.5, 1.0, 0.0), _state(1.5), 1.0, S)
    assert up.depth_m == 0.0


def test_forward_stick_speed() -> None:
    assert speed_from_stick(0.0, S) == 0.0 and speed_from_stick(-1.0, S) == 0.0
    assert speed_from_stick(1.0, S) == pytest.approx(S.speed_max_m_s)


# ------------------------------------------------------------------ closed loop on the in-process plant
DT = 0.01


def _fly(mode: FlightMode, sticks_at, seconds: float, x0, ballast_n: float | None = 0.0):  # type: ignore[no-untyped-def]
    """Outer loop → LPV-MPC (the autopilot's default, its default parameters) → plant, on the true state."""
    vehicle = load_vehicle()
    if ballast_n is not None:
        vehicle = vehicle.with_ballast(ballast_n)
    ctrl = build_controller(Kind.LPV_MPC, vehicle)
    x = np.array(x0, dtype=float)
    ctrl.reset(np.array([0.0, 0.0, -vehicle.hydro.X_uu * x[U] ** 2]))
    hold = capture(x)
    n = round(seconds / DT)
    xs = np.zeros((n, 12))
    for k in range(n):
        sticks = sticks_at(k * DT)
        if mode is FlightMode.STABILIZE:
            ref, hold = stabilize(hold, sticks, x, DT, S)
        elif mode is FlightMode.DEPTH_HOLD:
            ref, hold = depth_hold(hold, sticks, x, DT, S)
        elif mode is FlightMode.SURFACE:
            ref = surface(hold, x, S)
        else:
            ref = manual(sticks, x, S)
        u = saturate(ctrl.step(x, ref.as_array()).u, vehicle)
        x = rk4_step(lambda s, u=u: derivative(s, u, vehicle, None), x, DT)
        xs[k] = x
    return xs


def test_depth_hold_keeps_depth_and_heading_through_a_speed_change() -> None:
    def sticks(t: float) -> Sticks:
        return Sticks(forward=0.6 if t < 25.0 else 0.8)  # 1.2 then 1.6 m/s

    xs = _fly(FlightMode.DEPTH_HOLD, sticks, 50.0, _state(1.2, z=10.0))
    settled = xs[int(5.0 / DT) :]
    assert np.max(np.abs(settled[:, Z] - 10.0)) < 0.2
    assert np.max(np.abs(np.degrees(settled[:, PSI]))) < 1.0
    assert np.mean(xs[-200:, U]) == pytest.approx(1.6, abs=0.05)


def test_depth_hold_trims_out_reserve_buoyancy() -> None:
    xs = _fly(FlightMode.DEPTH_HOLD, lambda t: Sticks(forward=0.75), 60.0, _state(1.5, z=10.0), ballast_n=None)
    assert np.max(np.abs(xs[-1000:, Z] - 10.0)) < 0.2


def test_stabilize_holds_pitch_and_follows_the_stick() -> None:
    def sticks(t: float) -> Sticks:
        return Sticks(forward=0.75, vertical=1.0 if 10.0 <= t < 12.0 else 0.0)  # +10° of pitch hold

    xs = _fly(FlightMode.STABILIZE, sticks, 25.0, _state(1.5, z=20.0))
    before, after = xs[int(4.0 / DT) : int(10.0 / DT)], xs[int(17.0 / DT) :]
    assert np.max(np.abs(np.degrees(before[:, THETA]))) < 1.0
    target = math.degrees(2.0 * S.pitch_stick_rad_s)
    assert np.max(np.abs(np.degrees(after[:, THETA]) - target)) < 1.0
    assert np.max(np.abs(np.degrees(xs[int(4.0 / DT) :, PSI]))) < 1.0


def test_manual_yaw_stick_turns_the_vehicle_its_way() -> None:
    for yaw in (0.6, -0.6):
        xs = _fly(FlightMode.MANUAL, lambda t, yaw=yaw: Sticks(forward=0.75, yaw=yaw), 10.0, _state(1.5, z=20.0))
        r_mean = float(np.mean(xs[-300:, 5]))
        assert math.copysign(1.0, r_mean) == math.copysign(1.0, yaw) and abs(r_mean) > math.radians(2.0)


def test_surface_brings_the_vehicle_up() -> None:
    xs = _fly(FlightMode.SURFACE, lambda t: CENTRED, 60.0, _state(1.0, z=8.0))
    assert np.min(xs[:, Z]) < 0.5
    assert np.max(np.degrees(xs[:, THETA])) < math.degrees(S.surface_pitch_rad) + 3.0


def test_mode_requests_as_ground_stations_send_them() -> None:
    from autopilot.manager.modes import ModeRequestError, requested_mode

    assert requested_mode(1, 19) is FlightMode.MANUAL
    assert requested_mode(1 | 128, 2) is FlightMode.DEPTH_HOLD  # MAVSDK's altitude control, armed flag set
    for base, custom, sub, reason in ((0, 19, 0, "CUSTOM_MODE_ENABLED"), (1, 3, 0, "mode 3 not implemented"),
                                      (1, 4, 3, "sub-mode 3 not implemented")):  # fmt: skip
        with pytest.raises(ModeRequestError, match=reason):
            requested_mode(base, custom, sub)


def test_available_modes_name_every_mode_once() -> None:
    from autopilot.gcs.mode_messages import available_modes, current_mode
    from messages import mav

    msgs = available_modes()
    assert [m.mode_index for m in msgs] == list(range(1, len(FlightMode) + 1))
    assert {m.custom_mode: m.mode_name for m in msgs} == {int(k): v for k, v in MODE_NAMES.items()}
    assert all(m.number_modes == len(FlightMode) for m in msgs)
    assert [m.custom_mode for m in available_modes(3)] == [msgs[2].custom_mode]
    with pytest.raises(ValueError):
        available_modes(99)
    cm = current_mode(FlightMode.SURFACE, FlightMode.DEPTH_HOLD)
    assert (cm.custom_mode, cm.intended_custom_mode) == (9, 2)
    assert mav.Codec(2, 2).decode(mav.Codec(1, 1).encode(msgs[0]))[0].mode_name == "MANUAL"
