"""Settings of the EKF (autopilot.estimation.ekf): noise model, initial uncertainty, fault thresholds, and the layout
of the filter state beyond the plant's 12 (the horizontal current and the six lumped biases)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autopilot.model.state import NX

NC = NX  # first index of the horizontal ocean current [north, east] (m/s) in the filter state
NB = NX + 2  # first index of the six body-acceleration biases [u v w p q r] (m/s^2, rad/s^2)
NA = NX + 8  # filter state: the plant's 12, the current (2), the biases (6)


Array = NDArray[np.float64]


@dataclass(frozen=True)
class EkfSettings:
    """Noise model, initial uncertainty and fault thresholds of the EKF. Standard deviations are 1 sigma."""

    # Measurement noise: the same figures as sitl.sensors.SensorSettings' defaults, duplicated on purpose because
    # the autopilot never imports the simulator. The gyro's constant bias (0.001 rad/s) is 0.25 % of its white
    # noise variance and is not modelled.
    gyro_std_rad_s: float = 0.02
    """Gyro white noise per axis (rad/s)."""
    roll_pitch_std_rad: float = 0.005
    """AHRS roll and pitch noise (rad)."""
    yaw_std_rad: float = 0.01
    """AHRS yaw noise (rad)."""
    dvl_std_m_s: float = 0.01
    """DVL body-velocity noise per component (m/s)."""
    depth_std_m: float = 0.02
    """Depth noise (m)."""

    # Process noise: power spectral densities of white noise driving each state's derivative; Q = diag(q) dt.
    # The process model is the plant itself, so Q stands for what it cannot know: an unknown ocean current (the
    # model assumes still water), coefficient errors, fin-servo lag under a rate-limited command.
    # - Rates: the 1-D steady state of a random walk seen every dt with noise R has posterior sigma
    #   ~ (q dt R)^(1/4) = (5e-4 * 0.01 * 4e-4)^(1/4) = 6.7e-3 rad/s, a third of the raw gyro noise (the AHRS
    #   brings the measured figure to ~0.25); the rates may still wander sqrt(5e-4) = 0.022 rad/s in 1 s from
    #   the model.
    # - Rates: the model is the vehicle's own, driven by the applied inputs, so it is trusted
    #   (small PSDs): that is what lets the filter average the gyro noise down to ~0.05 sigma. Through the process
    #   pair the rate-estimate error adds to the controller's own error in quadrature, so it sets how close a
    #   noisy run comes to a noise-free one (q: 1.44x with these values, 1.62x with 5x larger ones). An
    #   ocean current would be a persistent acceleration error of a still-water model (with small PSDs the DVL
    #   pings fall out of the gate and the filter diverges), so the filter ESTIMATES the horizontal current as
    #   two extra random-walk states (q_current) and predicts with it; the public state stays the 12-state x.
    # - Model error (coefficients +-20 %, buoyancy +-5 %) is a persistent acceleration error of the same kind,
    #   and a large one (a 5 % buoyancy error is ~15 N, ~0.3 m/s^2 in heave): with only the small PSDs above the
    #   filter trusts a wrong model, its rate errors exceed the raw gyro noise and it gates good measurements.
    #   So it also estimates lumped biases on the six body accelerations as random walks (q_bias_*): they
    #   absorb the steady part of the model error, and the controller predicts with them (offset-free MPC).
    #   What they cannot follow between two DVL pings (0.2 s) is the velocity PSD: at 2e-6 a 5 % buoyancy error
    #   gated a quarter of the good pings; 3e-4 gates none (DVL noise 0.01 m/s against a 0.008 m/s spread over
    #   0.2 s), and the rates, which the gyro and the trusted rate model carry, stay at ~0.2 of the gyro noise.
    # - But the velocity PSD is also what the rate estimates pay for: the model couples heave into pitch (M_w, Z_q)
    #   and sway into yaw (N_v, Y_r), so a loosely held w, v is a loosely predicted q, r. Heave needs no such
    #   PSD: its model error (a ballast error, coefficient errors at near-constant w) is a slowly varying force
    #   the heave bias follows; a buoyancy error's part that changes with the attitude, (W - B) sin(theta), is in
    #   surge. Measured (scripts/estimator_floor.py, LPV-MPC in closed loop on the estimate) with heave at 1e-6
    #   instead of 3e-4: q error -13..-24 % (paper 0.243 -> 0.185 deg/s; the model-error runs 0.248 -> 0.195,
    #   0.240 -> 0.209), r unchanged (0.200 -> 0.201, 0.230 -> 0.228) but one model-error run 0.224 -> 0.255,
    #   gated measurements 2/1/2 -> 3/1/1 (the gate's false alarms). Sway stays: lower, it gave r -20 % on the paper
    #   scenario but +44 % (0.323) in a model-error run, where the wrong sway model drags the yaw rate.
    # - Angles and positions are exact integrals of the rates and velocities: small PSDs.
    q_velocity_m2_s3: float = 3e-4
    """PSD of the noise on du/dt and dv/dt (surge and sway; m^2/s^3)."""
    q_heave_m2_s3: float = 1e-6
    """PSD of the noise on dw/dt (heave; m^2/s^3)."""
    q_rate_rad2_s3: float = 1e-6
    """PSD of the noise on dp/dt, dq/dt, dr/dt (rad^2/s^3)."""
    q_angle_rad2_s: float = 1e-6
    """PSD of the noise on the Euler-angle rates (rad^2/s)."""
    q_position_m2_s: float = 1e-4
    """PSD of the noise on the NED position rates (m^2/s)."""
    q_current_m2_s3: float = 1e-5
    """PSD of the random walk of the estimated horizontal ocean current (m^2/s^3)."""
    q_bias_linear_m2_s5: float = 1e-4
    """PSD of the random walk of the lumped biases on du/dt, dv/dt, dw/dt (m^2/s^5)."""
    q_bias_angular_rad2_s5: float = 1e-5
    """PSD of the random walk of the lumped biases on dp/dt, dq/dt, dr/dt (rad^2/s^5)."""
    std0_bias_linear_m_s2: float = 0.3
    """Initial standard deviation of each linear-acceleration bias (m/s^2)."""
    std0_bias_angular_rad_s2: float = 0.1
    """Initial standard deviation of each angular-acceleration bias (rad/s^2)."""
    std0_current_m_s: float = 0.3
    """Initial standard deviation of each horizontal current component (m/s)."""

    # Initial uncertainty (used by the constructor and reset).
    std0_velocity_m_s: float = 0.5
    """Initial std of u, v, w (m/s)."""
    std0_rate_rad_s: float = 0.1
    """Initial std of p, q, r (rad/s)."""
    std0_roll_pitch_rad: float = 0.1
    """Initial std of phi, theta (rad)."""
    std0_yaw_rad: float = math.pi
    """Initial std of psi (rad): unknown until the first AHRS sample."""
    std0_position_m: float = 10.0
    """Initial std of the NED x, y (m)."""
    std0_depth_m: float = 1.0
    """Initial std of z (m)."""

    # Gating and health.
    gate_probability: float = 1.0 - 1e-4
    """Chi-square probability of the NIS gate: a consistent filter rejects 1 in 10^4 good measurements."""
    reject_streak_max: int = 25
    """Consecutive gated-out measurements of one sensor after which the filter is declared diverged."""
    reset_streak: int = 10
    """Consecutive gated-out DVL pings (2 s at 5 Hz) after which the velocity states are reset to the ping (and
    their covariance to its R, uncorrelated), as PX4's ekf2 resets its velocity after a fusion timeout: model error
    (a ±20 % plant in a cross current) can carry the predicted velocity out of the gate of a good DVL. Once per run
    of rejections: a DVL that still disagrees afterwards reaches reject_streak_max and the filter is unhealthy as
    before. At reject_streak_max or above it never resets."""
    max_cov_trace: float = 100.0
    """Bound on the trace of P without the unobserved x, y (mixed SI units); above it the filter has diverged."""
    max_speed_m_s: float = 10.0
    """Bound on each body velocity |u|, |v|, |w| (m/s; the REMUS 100 tops out near 2.5): beyond it the estimate is
    not of this vehicle (a diverged filter, or one started from implausible sensor values) however small P is."""
    max_rate_rad_s: float = 6.0
    """Bound on each body rate |p|, |q|, |r| (rad/s), likewise."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"EkfSettings.{f.name} must be finite and > 0, got {value}")
        if not self.gate_probability < 1.0:
            raise ValueError(f"gate_probability must be < 1, got {self.gate_probability}")

    def process_psd(self) -> Array:
        """Diagonal of the continuous process-noise PSD (NA,): the 12 states, current north, east, the biases."""
        qv = [self.q_velocity_m2_s3, self.q_velocity_m2_s3, self.q_heave_m2_s3]
        q = (self.q_rate_rad2_s3, self.q_angle_rad2_s, self.q_position_m2_s)
        qb = (self.q_bias_linear_m2_s5, self.q_bias_angular_rad2_s5)
        rest = [np.repeat(np.array(q), 3), [self.q_current_m2_s3] * 2, np.repeat(np.array(qb), 3)]
        return np.concatenate([qv, *rest])

    def std0(self) -> Array:
        """Initial standard deviations (NA,): the 12 states, current north, east, the biases."""
        v, r, a = self.std0_velocity_m_s, self.std0_rate_rad_s, self.std0_roll_pitch_rad
        pos = self.std0_position_m
        c = self.std0_current_m_s
        bl, ba = self.std0_bias_linear_m_s2, self.std0_bias_angular_rad_s2
        std = [v, v, v, r, r, r, a, a, self.std0_yaw_rad, pos, pos, self.std0_depth_m, c, c]
        return np.array(std + [bl] * 3 + [ba] * 3)
