"""Sensor models of the SITL: gyro, AHRS attitude, DVL and depth, sampled from the true plant state.

Deterministic: the same settings, seed and sequence of sample times give the same frames. Each sensor draws from
its own random stream (spawned from the seed), so changing one sensor's rate or settings leaves the others'
noise unchanged. Rates run on simulation time: a sensor samples at the first call with t at or past its next
multiple of 1/rate (t = 0 samples every sensor), and it never samples twice for one period.

Frames: gyro and DVL in body FRD, attitude as ZYX Euler angles, depth positive down (the plant's z).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autopilot.model.state import PHI, PSI, P, R, U, W, Z
from messages.wire import depth_to_abs_pressure_hpa

Array = NDArray[np.float64]

_T_EPS_S = 1e-9  # tolerance for "t reached a multiple of 1/rate", absorbs rounding of t = n * dt


@dataclass(frozen=True)
class SensorSettings:
    """Noise, bias, rates and availability of the simulated sensors. Standard deviations are 1 sigma."""

    gyro_noise_rad_s: float = 0.02
    """White noise on each gyro axis, per sample (rad/s)."""
    gyro_bias_rad_s: float = 0.001
    """Std of the per-run constant gyro bias, drawn once per axis at construction (rad/s)."""
    gyro_rate_hz: float = 100.0
    """Gyro sample rate (Hz)."""
    attitude_noise_rad: float = 0.005
    """AHRS roll and pitch white noise, per sample (rad)."""
    yaw_noise_rad: float = 0.01
    """AHRS yaw white noise, per sample (rad)."""
    attitude_rate_hz: float = 100.0
    """AHRS sample rate (Hz)."""
    dvl_noise_m_s: float = 0.01
    """DVL white noise on each body velocity component, per sample (m/s)."""
    dvl_rate_hz: float = 5.0
    """DVL ping rate (Hz)."""
    dvl_dropout_probability: float = 0.05
    """Probability that a DVL ping is invalid (lost bottom lock), independent per ping. Not scaled by noise_scale."""
    dvl_outages_s: tuple[tuple[float, float], ...] = ()
    """Windows [t0, t1) of simulation time (s) in which every DVL ping is invalid. Not scaled by noise_scale."""
    depth_noise_m: float = 0.02
    """White noise on depth (m), i.e. on the pressure reading expressed in metres of sea water."""
    depth_rate_hz: float = 100.0
    """Depth (pressure) sample rate (Hz)."""
    noise_scale: float = 1.0
    """Multiplier on every noise and bias std: 0 gives the true values, 1 the figures above."""

    def __post_init__(self) -> None:
        for name in ("gyro_rate_hz", "attitude_rate_hz", "dvl_rate_hz", "depth_rate_hz"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in (
            "gyro_noise_rad_s",
            "gyro_bias_rad_s",
            "attitude_noise_rad",
            "yaw_noise_rad",
            "dvl_noise_m_s",
            "depth_noise_m",
            "noise_scale",
        ):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.dvl_dropout_probability <= 1.0:
            raise ValueError(f"dvl_dropout_probability must be in [0, 1], got {self.dvl_dropout_probability}")
        for t0, t1 in self.dvl_outages_s:
            if not t1 > t0:
                raise ValueError(f"DVL outage window ({t0}, {t1}) must have t1 > t0")


@dataclass(frozen=True)
class SensorFrame:
    """Sensor outputs at one simulation time. A field is None when that sensor has no sample at this time."""

    t_s: float
    """Simulation time of the samples (s)."""
    gyro_rad_s: Array | None = None
    """Body angular rates [p q r] (rad/s), with noise and bias."""
    attitude_rad: Array | None = None
    """AHRS Euler angles [phi theta psi] (rad), yaw wrapped to (-pi, pi]."""
    dvl_m_s: Array | None = None
    """DVL body velocity over ground [u v w] (m/s); all NaN when the ping is invalid."""
    dvl_valid: bool = False
    """True when a DVL ping happened at this time and has bottom lock."""
    depth_m: float | None = None
    """Depth below the surface (m, positive down), from the pressure sensor."""

    @property
    def abs_pressure_hpa(self) -> float | None:
        """The depth sample as the absolute pressure (hPa) the SITL sends on the wire."""
        return None if self.depth_m is None else depth_to_abs_pressure_hpa(self.depth_m)


def wrap_pi(angle_rad: float) -> float:
    """Angle wrapped to (-pi, pi]."""
    a = math.remainder(angle_rad, 2.0 * math.pi)
    return math.pi if a == -math.pi else a


class _Schedule:
    """Fires at t = n / rate for n = 0, 1, 2, ... on simulation time (at most once per period)."""

    def __init__(self, rate_hz: float) -> None:
        self.rate_hz = rate_hz
        self.next_n = 0

    def due(self, t_s: float) -> bool:
        if t_s + _T_EPS_S < self.next_n / self.rate_hz:
            return False
        self.next_n = math.floor((t_s + _T_EPS_S) * self.rate_hz) + 1
        return True


class SensorSuite:
    """All sensors of one simulated vehicle. ``seed``: an int, or a Generator to draw the per-sensor streams from."""

    def __init__(self, settings: SensorSettings | None = None, seed: int | np.random.Generator = 0) -> None:
        self.settings = s = settings if settings is not None else SensorSettings()
        root = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        self._rng_gyro, self._rng_att, self._rng_dvl, self._rng_depth = root.spawn(4)
        self._scale = s.noise_scale
        self.gyro_bias_rad_s: Array = self._rng_gyro.normal(0.0, 1.0, 3) * s.gyro_bias_rad_s * s.noise_scale
        """The bias drawn for this run (rad/s, body), exposed for tests and logs."""
        self._att_std = np.array([s.attitude_noise_rad, s.attitude_noise_rad, s.yaw_noise_rad]) * s.noise_scale
        self._gyro = _Schedule(s.gyro_rate_hz)
        self._att = _Schedule(s.attitude_rate_hz)
        self._dvl = _Schedule(s.dvl_rate_hz)
        self._depth = _Schedule(s.depth_rate_hz)
        self._last_t_s = -math.inf

    def sample(self, t_s: float, x_true: Array) -> SensorFrame:
        """Frame of the sensors due at simulation time t_s (s) for the true plant state x_true (12,).

        Times must not decrease. Does not modify x_true.
        """
        if t_s < self._last_t_s:
            raise ValueError(f"sample time went back from {self._last_t_s} s to {t_s} s")
        self._last_t_s = t_s
        s = self.settings
        gyro = att = dvl = None
        dvl_valid = False
        depth = None
        if self._gyro.due(t_s):
            noise = self._rng_gyro.normal(0.0, 1.0, 3) * (s.gyro_noise_rad_s * self._scale)
            gyro = x_true[P : R + 1] + self.gyro_bias_rad_s + noise
        if self._att.due(t_s):
            att = x_true[PHI : PSI + 1] + self._rng_att.normal(0.0, 1.0, 3) * self._att_std
            att[2] = wrap_pi(float(att[2]))
        if self._dvl.due(t_s):
            noise = self._rng_dvl.normal(0.0, 1.0, 3) * (s.dvl_noise_m_s * self._scale)
            dropped = self._rng_dvl.random() < s.dvl_dropout_probability  # drawn every ping: keeps the stream aligned
            dvl_valid = not dropped and not any(t0 <= t_s < t1 for t0, t1 in s.dvl_outages_s)
            dvl = x_true[U : W + 1] + noise if dvl_valid else np.full(3, np.nan)
        if self._depth.due(t_s):
            depth = float(x_true[Z]) + float(self._rng_depth.normal()) * s.depth_noise_m * self._scale
        return SensorFrame(t_s, gyro, att, dvl, dvl_valid, depth)
