"""SITL sensor models: determinism, rates on sim time, noise statistics, DVL dropouts and outages."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.model.state import NX, PSI, P, R, U, W, Z
from messages.wire import abs_pressure_hpa_to_depth, depth_to_abs_pressure_hpa
from sitl.sensors import (
    SensorFrame,
    SensorSettings,
    SensorSuite,
)

TRUTH = np.array([1.5, 0.05, -0.02, 0.01, -0.03, 0.04, 0.05, -0.1, 3.1, 10.0, -4.0, 12.0])


def _run(suite: SensorSuite, duration_s: float, dt: float = 0.01, x: np.ndarray = TRUTH) -> list[SensorFrame]:
    return [suite.sample(i * dt, x) for i in range(round(duration_s / dt))]


def _stack(frames: list[SensorFrame], name: str) -> np.ndarray:
    return np.array([getattr(f, name) for f in frames if getattr(f, name) is not None], dtype=np.float64)


def test_same_seed_same_frames_and_different_seed_differs() -> None:
    a, b, c = (_run(SensorSuite(SensorSettings(), s), 3.0) for s in (7, 7, 8))
    for name in ("gyro_rad_s", "attitude_rad", "dvl_m_s", "depth_m"):
        assert np.array_equal(_stack(a, name), _stack(b, name), equal_nan=True)
        assert not np.array_equal(_stack(a, name), _stack(c, name), equal_nan=True)
    assert [f.dvl_valid for f in a] == [f.dvl_valid for f in b]


def test_generator_seed_is_accepted_and_deterministic() -> None:
    a = _run(SensorSuite(seed=np.random.default_rng(3)), 1.0)
    b = _run(SensorSuite(seed=np.random.default_rng(3)), 1.0)
    assert np.array_equal(_stack(a, "gyro_rad_s"), _stack(b, "gyro_rad_s"))


def test_a_sensors_noise_does_not_depend_on_another_sensors_rate() -> None:
    a = _run(SensorSuite(SensorSettings(dvl_rate_hz=5.0), 1), 2.0)
    b = _run(SensorSuite(SensorSettings(dvl_rate_hz=10.0), 1), 2.0)
    assert np.array_equal(_stack(a, "gyro_rad_s"), _stack(b, "gyro_rad_s"))


@pytest.mark.parametrize("dt", [0.01, 0.004, 0.003, 0.001])
def test_sample_counts_over_10_s(dt: float) -> None:
    frames = _run(SensorSuite(seed=0), 10.0, dt)
    assert len(_stack(frames, "gyro_rad_s")) == 1000
    assert len(_stack(frames, "attitude_rad")) == 1000
    assert len(_stack(frames, "depth_m")) == 1000
    assert len(_stack(frames, "dvl_m_s")) == 50
    assert not any(f.dvl_valid for f in frames if f.dvl_m_s is None)


def test_time_must_not_go_back() -> None:
    suite = SensorSuite()
    suite.sample(1.0, TRUTH)
    with pytest.raises(ValueError, match="back"):
        suite.sample(0.5, TRUTH)


def test_noise_statistics_match_the_settings() -> None:
    s = SensorSettings(dvl_dropout_probability=0.0)
    suite = SensorSuite(s, seed=11)
    x = TRUTH.copy()
    x[PSI] = 0.3  # away from the wrap so the yaw error is plain subtraction
    frames = _run(suite, 200.0, x=x)
    gyro_err = _stack(frames, "gyro_rad_s") - x[P : R + 1]
    att_err = _stack(frames, "attitude_rad") - x[6:9]
    dvl_err = _stack(frames, "dvl_m_s") - x[U : W + 1]
    depth_err = _stack(frames, "depth_m") - x[Z]
    # The bias is constant: the mean gyro error is the drawn bias, the spread is the white noise.
    assert np.allclose(gyro_err.mean(axis=0), suite.gyro_bias_rad_s, atol=4 * 0.02 / math.sqrt(len(gyro_err)))
    assert np.allclose(gyro_err.std(axis=0), s.gyro_noise_rad_s, rtol=0.1)
    assert np.allclose(att_err.std(axis=0), [0.005, 0.005, 0.01], rtol=0.1)
    assert np.allclose(dvl_err.std(axis=0), s.dvl_noise_m_s, rtol=0.1)
    assert depth_err.std() == pytest.approx(s.depth_noise_m, rel=0.1)
    assert abs(depth_err.mean()) < 4 * 0.02 / math.sqrt(len(depth_err))


def test_gyro_bias_is_drawn_once_per_run_with_the_set_std() -> None:
    biases = np.array([SensorSuite(seed=k).gyro_bias_rad_s for k in range(400)])
    assert biases.std() == pytest.approx(0.001, rel=0.1)
    suite = SensorSuite(SensorSettings(gyro_noise_rad_s=0.0), seed=5)
    gyro = _stack(_run(suite, 1.0), "gyro_rad_s")
    assert np.allclose(gyro, TRUTH[P : R + 1] + suite.gyro_bias_rad_s, rtol=0.0, atol=1e-15)


def test_yaw_is_wrapped() -> None:
    x = TRUTH.copy()
    x[PSI] = math.pi - 1e-4  # noise pushes it across +pi half of the time
    yaw = _stack(_run(SensorSuite(seed=2), 5.0, x=x), "attitude_rad")[:, 2]
    assert np.all((yaw > -math.pi) & (yaw <= math.pi))
    assert np.any(yaw < 0.0) and np.any(yaw > 0.0)


def test_dvl_dropout_rate() -> None:
    frames = [f for f in _run(SensorSuite(seed=4), 400.0) if f.dvl_m_s is not None]
    invalid = [f for f in frames if not f.dvl_valid]
    assert len(frames) == 2000
    assert 0.035 < len(invalid) / len(frames) < 0.065  # 0.05 +- 3.4 binomial sigma
    assert all(np.all(np.isnan(f.dvl_m_s)) for f in invalid if f.dvl_m_s is not None)


def test_dvl_outage_windows() -> None:
    s = SensorSettings(dvl_dropout_probability=0.0, dvl_outages_s=((2.0, 4.0), (6.0, 6.5)))
    frames = [f for f in _run(SensorSuite(s, seed=1), 10.0) if f.dvl_m_s is not None]
    for f in frames:
        in_outage = 2.0 <= f.t_s < 4.0 or 6.0 <= f.t_s < 6.5
        assert f.dvl_valid is not in_outage, f.t_s


def test_noise_scale_zero_gives_truth() -> None:
    s = SensorSettings(noise_scale=0.0, dvl_dropout_probability=0.0)
    for f in _run(SensorSuite(s, seed=9), 2.0):
        assert f.gyro_rad_s is not None and np.array_equal(f.gyro_rad_s, TRUTH[P : R + 1])
        assert f.attitude_rad is not None and np.array_equal(f.attitude_rad, TRUTH[6:9])
        assert f.depth_m == TRUTH[Z]
        if f.dvl_m_s is not None:
            assert f.dvl_valid and np.array_equal(f.dvl_m_s, TRUTH[U : W + 1])


def test_truth_is_not_modified() -> None:
    x = TRUTH.copy()
    _run(SensorSuite(seed=0), 1.0, x=x)
    assert np.array_equal(x, TRUTH) and x.shape == (NX,)


def test_pressure_encoding_round_trip() -> None:
    assert depth_to_abs_pressure_hpa(0.0) == 1013.25
    assert depth_to_abs_pressure_hpa(10.0) == pytest.approx(1013.25 + 1025 * 9.81 * 10 / 100)
    assert abs_pressure_hpa_to_depth(depth_to_abs_pressure_hpa(37.5)) == pytest.approx(37.5, abs=1e-12)
    frame = SensorSuite(SensorSettings(noise_scale=0.0)).sample(0.0, TRUTH)
    assert frame.abs_pressure_hpa == pytest.approx(depth_to_abs_pressure_hpa(TRUTH[Z]))


@pytest.mark.parametrize(
    "kwargs",
    [{"gyro_rate_hz": 0.0}, {"depth_noise_m": -1.0}, {"dvl_dropout_probability": 1.5}, {"dvl_outages_s": ((3, 2),)}],
)
def test_invalid_settings_are_rejected(kwargs: dict[str, object]) -> None:
    with pytest.raises(ValueError):
        SensorSettings(**kwargs)  # type: ignore[arg-type]
