"""EKF on a simulated open-loop run: rate accuracy, DVL outage, gating, non-finite input, divergence."""

from __future__ import annotations

import dataclasses
import math
import pickle
from functools import lru_cache

import numpy as np
import pytest

from autopilot.estimation.ekf import EkfSettings, Estimator, Sensor
from autopilot.estimation.measurements import trace_if_finite
from autopilot.model.plant_jit import JitPlant
from autopilot.model.state import NX, PSI, THETA, Q, R, U, W, Z
from autopilot.model.vehicle import load_vehicle
from sitl.scenario import parse_scenario
from sitl.sensors import SensorSettings, SensorSuite
from tests.support.estimator_loop import fly_estimator
from tests.support.scenarios import MODEL_ERROR_MANOEUVRES, mismatched_vehicle

VEH = load_vehicle()
DT = 0.01
GYRO_SIGMA = 0.02  # rad/s, the default gyro white noise of the SITL
X0 = np.array([1.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 5.0])


def _inputs(t: float) -> np.ndarray:
    """Stern plane and rudder sweeps (rad) at the thrust that holds ~1.5 m/s (N)."""
    return np.array([0.1 * math.sin(0.5 * t), 0.12 * math.sin(0.3 * t + 1.0), 3.86])


@lru_cache(maxsize=4)
def _truth(duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    """True states (n, 12) and the inputs applied after each (n, 3), RK4 at DT."""
    plant = JitPlant(VEH)
    n = round(duration_s / DT)
    xs, us = np.empty((n, NX)), np.empty((n, 3))
    x = X0.copy()
    for i in range(n):
        xs[i], us[i] = x, _inputs(i * DT)
        x = plant.rk4_step(x, us[i], DT)
    return xs, us


@dataclasses.dataclass
class Run:
    est: Estimator
    truth: np.ndarray
    error: np.ndarray  # estimate - truth after each tick's updates (n, 12), yaw wrapped
    std: np.ndarray  # (n, 12)


def _run(seed: int, sensors: SensorSettings | None = None, duration_s: float = 20.0) -> Run:
    truth, inputs = _truth(duration_s)
    suite = SensorSuite(sensors, seed)
    est = Estimator(VEH, x0=X0 + np.array([0.05, 0, 0, 0.01, 0.01, -0.01, 0.02, -0.02, 0.05, 0, 0, 0.2]))
    err, std = np.empty_like(truth), np.empty_like(truth)
    for i, x in enumerate(truth):
        if i > 0:
            est.predict(inputs[i - 1], DT)
        f = suite.sample(i * DT, x)
        if f.gyro_rad_s is not None:
            est.update_gyro(f.gyro_rad_s)
        if f.attitude_rad is not None:
            est.update_attitude(f.attitude_rad)
        if f.dvl_m_s is not None:
            est.update_dvl(f.dvl_m_s)  # invalid pings are NaN: the EKF must reject them itself
        if f.depth_m is not None:
            est.update_depth(f.depth_m)
        err[i] = est.x - x
        std[i] = est.std()
    err[:, PSI] = np.remainder(err[:, PSI] + math.pi, 2 * math.pi) - math.pi
    return Run(est, truth, err, std)


def _rms(a: np.ndarray) -> np.ndarray:
    return np.asarray(np.sqrt(np.mean(np.square(a), axis=0)))


@pytest.mark.parametrize("seed", range(5))
def test_rate_error_is_below_half_the_gyro_noise(seed: int) -> None:
    run = _run(seed)
    rms = _rms(run.error[100:])  # after the first second
    assert rms[Q] <= 0.5 * GYRO_SIGMA and rms[R] <= 0.5 * GYRO_SIGMA, rms[Q : R + 1]
    assert run.est.healthy, run.est.reason
    # Consistent enough: the errors are of the size the filter claims.
    assert np.all(np.mean(np.abs(run.error[100:]) / run.std[100:], axis=0)[[Q, R, THETA, PSI, Z]] < 1.5)


def test_dvl_outage_grows_velocity_std_and_recovers() -> None:
    # DVL pings every 0.2 s; the outage covers [5, 15) s. Index 480 is just after the last ping before it.
    run = _run(1, SensorSettings(dvl_outages_s=((5.0, 15.0),)), duration_s=25.0)
    std, err = run.std[:, U : W + 1], run.error[:, U : W + 1]
    assert np.all(std[1495] > 1.2 * std[480])  # the filter knows it is coasting on the model
    assert std[1000:1500, 0].min() > std[480:500, 0].max()  # beyond the growth between two pings
    assert np.all(np.abs(err[500:1500]) < 4.0 * std[500:1500])  # kept predicting, and consistently
    assert np.all(std[1500:1600].min(axis=0) < 0.8 * std[1495])  # the pings after the outage are taken
    rms_out, rms_after = _rms(err[500:1500]), _rms(err[1700:])
    assert rms_after[0] < rms_out[0] and np.all(rms_after < 0.015), (rms_out, rms_after)  # converged back
    stats = run.est.stats(Sensor.DVL)
    assert stats.nonfinite >= 50 and stats.outliers == 0 and run.est.healthy


def _converged() -> Estimator:
    """A fresh filter after 3 s of the run."""
    return _run(0, duration_s=3.0).est


def test_wild_measurements_are_rejected_and_counted() -> None:
    est = _converged()
    x, P, before = est.x, est.P, {s: est.stats(s) for s in Sensor}
    assert not est.update_gyro(np.array([2.0, -2.0, 2.0]))
    assert not est.update_depth(x[Z] + 5.0)
    assert not est.update_dvl(np.array([0.0, 0.0, 0.0]))
    assert not est.update_attitude(x[6:9] + np.array([0.0, 0.5, 0.0]))
    assert np.array_equal(est.x, x) and np.array_equal(est.P, P)
    for sensor in Sensor:
        s, s0 = est.stats(sensor), before[sensor]
        assert s.outliers == s0.outliers + 1 and s.accepted == s0.accepted and s.last_nis > 100.0
    assert est.healthy
    assert est.update_gyro(x[3:6])  # a good one is still taken


def test_non_finite_input_is_rejected_without_touching_the_state() -> None:
    est = _converged()
    x, P, before = est.x, est.P, {s: est.stats(s).nonfinite for s in Sensor}
    assert not est.update_gyro(np.array([np.nan, 0.0, 0.0]))
    assert not est.update_attitude(np.array([0.0, np.inf, 0.0]))
    assert not est.update_depth(math.nan)
    assert not est.update_dvl(np.full(3, np.nan))
    for bad_u, bad_dt in ((np.array([0.0, np.nan, 3.0]), DT), (np.zeros(3), 0.0), (np.zeros(3), math.inf)):
        with pytest.raises(ValueError):
            est.predict(bad_u, bad_dt)
    with pytest.raises(ValueError):
        est.update_gyro(np.zeros(2))
    assert np.array_equal(est.x, x) and np.array_equal(est.P, P)
    assert all(est.stats(s).nonfinite == before[s] + 1 for s in Sensor) and est.healthy


def test_yaw_stays_wrapped_across_pi() -> None:
    x0 = X0.copy()
    x0[PSI], x0[R] = math.pi - 0.01, 0.2
    est = Estimator(VEH, x0=x0)
    for _ in range(20):
        est.predict(np.array([0.0, 0.0, 3.86]), DT)
    assert -math.pi < est.x[PSI] < 0.0
    assert est.update_attitude(np.array([0.0, 0.0, -math.pi + 0.03]))  # the residual is wrapped, not 2 pi
    assert -math.pi < est.x[PSI] <= math.pi


def test_non_finite_state_is_unhealthy_until_reset() -> None:
    est = Estimator(VEH, x0=X0)
    est.predict(np.array([0.0, 0.0, 1e308]), 1.0)  # finite but absurd thrust overflows the state
    assert not est.healthy and est.reason is not None and "not finite" in est.reason
    est.reset(X0)
    assert est.healthy and est.reason is None


def test_exploding_covariance_is_unhealthy() -> None:
    est = Estimator(VEH, EkfSettings(q_rate_rad2_s3=1e5), x0=X0)
    assert est.healthy
    est.predict(np.array([0.0, 0.0, 3.86]), DT)
    assert not est.healthy and est.reason is not None and "trace" in est.reason


@pytest.mark.parametrize(("index", "value", "word"), [(U, 40.0, "speed"), (R, -30.0, "rate")])
def test_an_estimate_beyond_the_vehicles_envelope_is_unhealthy(index: int, value: float, word: str) -> None:
    """A filter started from implausible sensor values (a fuzzed HIL_SENSOR did it) has a small P and would pass
    the trace bound while its state runs away (1e22 seen); the envelope check ends it at once."""
    x0 = X0.copy()
    x0[index] = value
    est = Estimator(VEH, x0=x0)
    assert not est.healthy and est.reason is not None and word in est.reason
    est.reset(X0)
    assert est.healthy


def test_persistent_gate_rejections_are_unhealthy() -> None:
    est = _converged()
    for _ in range(est.settings.reject_streak_max):
        assert est.healthy
        est.update_gyro(np.array([3.0, 3.0, 3.0]))
    assert not est.healthy and est.reason is not None and est.reason.startswith("gyro")
    est.reset(X0)
    assert est.healthy and est.stats(Sensor.GYRO).outliers == 0


def test_a_run_of_rejected_dvl_pings_resets_the_velocity_once() -> None:
    """Model error can carry the predicted velocity out of a good DVL's gate (a ±20 % plant in a cross current did,
    through the processes): after reset_streak rejections in a row the velocity is reset to the ping, the
    following consistent pings are accepted again and the filter stays healthy."""
    est = _converged()
    ping = est.x[U : U + 3] + np.array([0.0, -0.5, 0.0])  # far outside the gate of a converged filter
    for k in range(est.settings.reset_streak):
        assert not est.update_dvl(ping)
        assert est.stats(Sensor.DVL).resets == (1 if k == est.settings.reset_streak - 1 else 0)
    np.testing.assert_array_equal(est.x[U : U + 3], ping)
    P = est.P
    np.testing.assert_array_equal(P[U : U + 3, U + 3 :], 0.0)  # uncorrelated with the rest
    assert est.update_dvl(ping) and est.stats(Sensor.DVL).streak == 0
    assert est.healthy


def test_a_dvl_that_keeps_disagreeing_after_the_reset_is_unhealthy() -> None:
    est = _converged()
    base = est.x[U : U + 3]
    for k in range(est.settings.reject_streak_max):
        assert est.healthy
        est.update_dvl(base + np.array([0.0, (-1.0) ** k * (0.5 + 0.1 * k), 0.0]))  # garbage: never twice alike
    assert est.stats(Sensor.DVL).resets == 1
    assert not est.healthy and est.reason is not None and est.reason.startswith("dvl")


def test_gimbal_lock_is_unhealthy_not_an_exception() -> None:
    x0 = X0.copy()
    x0[THETA] = math.pi / 2
    est = Estimator(VEH, x0=x0)
    est.predict(np.zeros(3), DT)
    assert not est.healthy and est.reason is not None and "singularity" in est.reason
    assert np.array_equal(est.x, x0)


def test_copies_and_bad_x0() -> None:
    est = Estimator(VEH, x0=X0)
    est.x[0] = 99.0
    est.P[0, 0] = 99.0
    assert est.x[0] == X0[0] and est.P[0, 0] == 0.25
    assert np.allclose(est.std(), EkfSettings().std0()[:12])
    with pytest.raises(ValueError):
        Estimator(VEH, x0=np.full(NX, np.nan))
    with pytest.raises(ValueError):
        EkfSettings(q_rate_rad2_s3=-1.0)


def test_unknown_ocean_current_is_estimated() -> None:
    """A 0.25 m/s current the filter is not told about: it is estimated, and the filter stays healthy."""

    veh = load_vehicle().with_ballast(0.0)
    plant = JitPlant(veh)
    current = np.array([0.15, -0.2, 0.0])
    x = np.zeros(12)
    x[0] = 1.5
    est = Estimator(veh, EkfSettings(), x0=x.copy())
    sensors = SensorSuite(SensorSettings(), 3)
    for k in range(4000):
        t = k * 0.01
        U = np.array([math.radians(5) * math.sin(0.5 * t), math.radians(4) * math.sin(0.3 * t + 1), 3.86])
        f = sensors.sample(t, x)
        est.update_gyro(f.gyro_rad_s)
        est.update_attitude(f.attitude_rad)
        if f.dvl_m_s is not None and f.dvl_valid:
            est.update_dvl(f.dvl_m_s)
        if f.depth_m is not None:
            est.update_depth(f.depth_m)
        est.predict(U, 0.01)
        x = plant.rk4_step(x, U, 0.01, current_ned=current)
    assert est.healthy, est.reason
    assert np.allclose(est.current_ned[:2], current[:2], atol=0.02)


def _measurements(est: Estimator, seed: int = 5) -> dict[Sensor, float | np.ndarray]:
    """One instant's gyro, attitude, DVL and depth samples near the filter's own estimate."""
    rng = np.random.default_rng(seed)
    x = est.x
    return {
        Sensor.GYRO: x[3:6] + rng.normal(0.0, 0.02, 3),
        Sensor.ATTITUDE: x[6:9] + rng.normal(0.0, 0.005, 3),
        Sensor.DVL: x[U : W + 1] + rng.normal(0.0, 0.01, 3),
        Sensor.DEPTH: float(x[Z] + rng.normal(0.0, 0.02)),
    }


def test_one_stacked_update_equals_the_sensor_by_sensor_updates() -> None:
    stacked, sequential = _converged(), _converged()
    z = _measurements(stacked)
    assert all(stacked.update(z).values())
    for sensor, value in z.items():
        assert sequential.update({sensor: value})[sensor]
    assert np.allclose(stacked.x, sequential.x, rtol=0.0, atol=1e-12)
    assert np.allclose(stacked.P, sequential.P, rtol=0.0, atol=1e-12)
    assert all(stacked.stats(s).accepted == sequential.stats(s).accepted for s in Sensor)


def test_a_gated_out_sensor_leaves_the_others_of_its_instant_applied() -> None:
    est, without = _converged(), _converged()
    z = _measurements(est)
    bad = dict(z)
    bad[Sensor.ATTITUDE] = est.x[6:9] + np.array([0.0, 0.5, 0.0])
    bad[Sensor.DVL] = np.full(3, np.nan)
    outliers, nonfinite = est.stats(Sensor.ATTITUDE).outliers, est.stats(Sensor.DVL).nonfinite
    result = est.update(bad)
    assert result == {Sensor.GYRO: True, Sensor.ATTITUDE: False, Sensor.DVL: False, Sensor.DEPTH: True}
    assert est.stats(Sensor.ATTITUDE).outliers == outliers + 1 and est.stats(Sensor.DVL).nonfinite == nonfinite + 1
    without.update({Sensor.GYRO: z[Sensor.GYRO], Sensor.DEPTH: z[Sensor.DEPTH]})
    assert np.allclose(est.x, without.x, rtol=0.0, atol=1e-12) and np.allclose(est.P, without.P, rtol=0.0, atol=1e-12)


def test_prepared_predict_is_the_same_predict_and_leaves_the_estimate_alone() -> None:
    est, plain = _converged(), _converged()
    U_in, x, P = np.array([0.05, -0.02, 3.5]), est.x, est.P
    est.prepare_predict(U_in, DT)
    assert np.array_equal(est.x, x) and np.array_equal(est.P, P) and est.healthy
    est.predict(U_in, DT)
    plain.predict(U_in, DT)
    assert np.array_equal(est.x, plain.x) and np.array_equal(est.P, plain.P)
    # Other arguments, or an update in between: predicted afresh from the current estimate.
    est.prepare_predict(U_in, DT)
    est.predict(U_in, 2 * DT)
    plain.predict(U_in, 2 * DT)
    assert np.array_equal(est.x, plain.x) and np.array_equal(est.P, plain.P)
    z = _measurements(est)
    est.prepare_predict(U_in, DT)
    est.update(z)
    plain.update(z)
    est.predict(U_in, DT)
    plain.predict(U_in, DT)
    assert np.array_equal(est.x, plain.x) and np.array_equal(est.P, plain.P)


def test_a_finite_measurement_whose_sum_overflows_is_gated_not_counted_non_finite() -> None:
    est, without = _converged(), _converged()
    z = _measurements(est)
    z[Sensor.DVL] = np.array([1e308, 1e308, 0.0])  # every value finite, their sum is not
    before = est.stats(Sensor.DVL)
    with np.errstate(all="ignore"):  # the gated-out trial update overflows on the way
        result = est.update(z)
    assert result == {Sensor.GYRO: True, Sensor.ATTITUDE: True, Sensor.DVL: False, Sensor.DEPTH: True}
    after = est.stats(Sensor.DVL)
    assert after.nonfinite == before.nonfinite and after.outliers == before.outliers + 1
    without.update({s: v for s, v in z.items() if s is not Sensor.DVL})
    assert np.array_equal(est.x, without.x) and np.array_equal(est.P, without.P)


def test_an_instant_with_no_usable_measurement_leaves_the_estimate_alone() -> None:
    est = _converged()
    x, P = est.x, est.P
    nan3 = np.full(3, np.nan)
    before = {s: est.stats(s) for s in Sensor}
    all_bad = {Sensor.GYRO: nan3, Sensor.ATTITUDE: nan3, Sensor.DVL: nan3, Sensor.DEPTH: math.nan}
    assert not any(est.update(all_bad).values())
    assert all(est.stats(s).nonfinite == before[s].nonfinite + 1 for s in Sensor)
    far = {Sensor.GYRO: est.x[3:6] + 3.0, Sensor.DEPTH: float(est.x[Z]) + 50.0}  # finite, both far outside the gate
    assert est.update(far) == {Sensor.GYRO: False, Sensor.DEPTH: False}
    assert np.array_equal(est.x, x) and np.array_equal(est.P, P)
    assert all(est.stats(s).outliers == before[s].outliers + 1 for s in (Sensor.GYRO, Sensor.DEPTH))
    assert est.update({}) == {}


def test_the_order_the_measurements_come_in_does_not_matter() -> None:
    a, b = _converged(), _converged()
    z = _measurements(a)
    a.update(z)
    b.update(dict(reversed(list(z.items()))))
    assert np.array_equal(a.x, b.x) and np.array_equal(a.P, b.P)


def test_trace_if_finite_is_the_trace_without_x_y_or_nan() -> None:
    rng = np.random.default_rng(2)
    skip = np.array([9, 10], dtype=np.int64)
    for _ in range(20):
        x, P = rng.normal(size=14), rng.normal(size=(14, 14))
        expected = float(np.trace(P) - P[9, 9] - P[10, 10])
        assert math.isclose(trace_if_finite(x, P, skip), expected, rel_tol=1e-12, abs_tol=1e-12)
        i, j = rng.integers(0, 14, 2)
        bad = P.copy()
        bad[i, j] = rng.choice([np.nan, np.inf, -np.inf])
        assert math.isnan(trace_if_finite(x, bad, skip))
        x[i] = np.nan
        assert math.isnan(trace_if_finite(x, P, skip))


def test_sensor_keys_survive_a_pickle_round_trip() -> None:
    table = {s: s.value for s in Sensor}
    for s in Sensor:
        back = pickle.loads(pickle.dumps(s))
        assert back is s and table[back] == s.value and hash(back) == hash(s)


def test_fin_monitor_reports_a_persistent_gyro_residual_once() -> None:
    # The autopilot's consumer of the EKF's one-step gyro residual (autopilot.estimation.fins.FinMonitor).
    from autopilot.estimation.fins import FIN_FAULT_HOLD_S, FIN_RESIDUAL_LIMIT_RAD_S, FIN_SETTLE_S, FinMonitor

    fins = FinMonitor()
    steps = round((FIN_SETTLE_S + FIN_FAULT_HOLD_S + 1.5) / DT)
    texts = [fins.observe(0.0, 0.05, DT, True) for _ in range(steps)]
    assert [t for t in texts if t is not None] == ["fault: rudder not responding"]
    assert fins.residual[0] == 0.0 and fins.residual[1] > FIN_RESIDUAL_LIMIT_RAD_S[1]
    assert fins.observe(math.nan, 0.05, DT, True) is None  # a non-finite residual resets the hold timers
    assert fins.observe(0.0, 0.05, DT, False) is None


@pytest.mark.parametrize(
    ("seed", "buoyancy_error", "current"), [(1, 0.05, (0.0, 0.3, 0.0)), (2, -0.05, (0.3, 0.0, 0.0))]
)
def test_model_error_keeps_the_filter_healthy_ungated_and_below_the_gyro_noise(
    seed: int, buoyancy_error: float, current: tuple[float, float, float]
) -> None:
    """±20 % coefficients, ±5 % buoyancy and a 0.3 m/s current the filter is not told about, in closed loop
    (LPV-MPC on the estimate, the estimator's current and biases): healthy, no good measurement gated, q and r
    errors well below the raw gyro noise, and no fin-fault alarm from the gyro residual."""
    sc = parse_scenario(MODEL_ERROR_MANOEUVRES)
    # The closed loop the figures of docs/control.md were measured in (N = 10, reference held): the controller is
    # this estimator test's driver, and the gate's false-alarm count depends on the trajectory it flies.
    overrides = {"mpc": {"horizon": 10, "preview": False}}
    plant_vehicle = mismatched_vehicle(seed, buoyancy_error)
    run = fly_estimator(sc, plant_vehicle, np.array(current), seed, controller=overrides, watch_fins=True)
    est = run.estimator
    assert est.healthy, est.reason
    outliers = {s.value: est.stats(s).outliers for s in Sensor}
    assert sum(outliers.values()) <= 2, outliers  # of ~6 100 measurements (the 1e-4 gate's false alarms: ~0.6)
    rms = _rms(run.err[100:])
    assert rms[Q] < 0.3 * GYRO_SIGMA and rms[R] < 0.3 * GYRO_SIGMA, np.degrees(rms[Q : R + 1])
    assert not run.fin_faults
    assert np.allclose(est.current_ned[:2], current[:2], atol=0.05)
