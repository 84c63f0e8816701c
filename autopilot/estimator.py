"""Extended Kalman filter over the full 12-state plant, on filterpy's ExtendedKalmanFilter.

State x = [u v w p q r phi theta psi x y z] (body FRD m/s and rad/s, ZYX Euler rad, NED m; see autopilot.state).
Process model: the vehicle model itself (JitPlant, still water) driven by the applied inputs U, one RK4 step per
predict, with transition Jacobian F = I + (df/dx) dt and additive white process noise Q = diag(q) dt.
Measurements, each with its own R and a chi-square innovation gate:

    gyro -> [p q r],  AHRS -> [phi theta psi] (wrapped residual),  DVL -> [u v w],  depth -> z.

A measurement whose normalised innovation squared (NIS = y^T S^-1 y) exceeds the gate, or that is not finite,
is rejected and counted, and leaves state and covariance untouched. Yaw is kept in (-pi, pi].
The measurements of one instant go into one filterpy update (`update`): the rows of H, the block of R and the
gate stay each sensor's own, every sensor is gated against the same prior, and since every H here is a constant
selection with a block-diagonal R the result equals the sensor-by-sensor updates (up to rounding).
Pure: no clocks, no I/O; the caller passes dt and calls the update with each sensor that has a sample.
`prepare_predict` lets a caller compute the next predict ahead of time (off its critical path) without changing
the estimate; the `predict` with the same arguments then only installs it.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from numba import njit
from numpy.typing import NDArray
from scipy.stats import chi2

from autopilot.plant_jit import JitPlant, rk4_into, rk4_linearised_into
from autopilot.state import NU_IN, NX, PHI, PSI, THETA, P, U, X, Y, Z
from autopilot.vehicle import Vehicle

NA = NX + 2  # filter state: the plant's 12, then the horizontal ocean current [north, east] (m/s)
_DC = 1e-4  # current step of the finite-difference Jacobian (m/s)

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
    # - Velocities and rates: the model is the vehicle's own, driven by the applied inputs, so it is trusted
    #   (small PSDs): that is what lets the filter average the gyro noise down to ~0.05 sigma. Through the process
    #   pair the rate-estimate error adds to the controller's own error in quadrature, so it sets how close a
    #   noisy run comes to a noise-free one (q: 1.44x with these values, 1.62x with 5x larger ones). An
    #   ocean current would be a persistent acceleration error of a still-water model (with small PSDs the DVL
    #   pings fall out of the gate and the filter diverges), so the filter ESTIMATES the horizontal current as
    #   two extra random-walk states (q_current) and predicts with it; the public state stays the 12-state x.
    # - Angles and positions are exact integrals of the rates and velocities: small PSDs.
    q_velocity_m2_s3: float = 2e-6
    """PSD of the noise on du/dt, dv/dt, dw/dt (m^2/s^3)."""
    q_rate_rad2_s3: float = 1e-6
    """PSD of the noise on dp/dt, dq/dt, dr/dt (rad^2/s^3)."""
    q_angle_rad2_s: float = 1e-6
    """PSD of the noise on the Euler-angle rates (rad^2/s)."""
    q_position_m2_s: float = 1e-4
    """PSD of the noise on the NED position rates (m^2/s)."""
    q_current_m2_s3: float = 1e-5
    """PSD of the random walk of the estimated horizontal ocean current (m^2/s^3)."""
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
    max_cov_trace: float = 100.0
    """Bound on the trace of P without the unobserved x, y (mixed SI units); above it the filter has diverged."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"EkfSettings.{f.name} must be finite and > 0, got {value}")
        if not self.gate_probability < 1.0:
            raise ValueError(f"gate_probability must be < 1, got {self.gate_probability}")

    def process_psd(self) -> Array:
        """Diagonal of the continuous process-noise PSD (14,): the 12 states, then current north, east."""
        q = (self.q_velocity_m2_s3, self.q_rate_rad2_s3, self.q_angle_rad2_s, self.q_position_m2_s)
        return np.concatenate([np.repeat(np.array(q), 3), [self.q_current_m2_s3] * 2])

    def std0(self) -> Array:
        """Initial standard deviations (14,): the 12 states, then current north, east."""
        v, r, a = self.std0_velocity_m_s, self.std0_rate_rad_s, self.std0_roll_pitch_rad
        pos = self.std0_position_m
        c = self.std0_current_m_s
        return np.array([v, v, v, r, r, r, a, a, self.std0_yaw_rad, pos, pos, self.std0_depth_m, c, c])


class Sensor(enum.Enum):
    """The measurement channels of the EKF."""

    GYRO = "gyro"
    ATTITUDE = "attitude"
    DVL = "dvl"
    DEPTH = "depth"


@dataclass
class UpdateStats:
    """Counters of one measurement channel since the last reset."""

    accepted: int = 0
    """Measurements applied."""
    outliers: int = 0
    """Measurements rejected by the NIS gate."""
    nonfinite: int = 0
    """Measurements rejected for NaN or infinite values."""
    streak: int = 0
    """Current run of consecutive gate rejections."""
    last_nis: float = math.nan
    """NIS of the last finite measurement, accepted or not (dimensionless)."""


def wrap_pi(angle_rad: float) -> float:
    """Angle wrapped to (-pi, pi]."""
    a = math.remainder(angle_rad, 2.0 * math.pi)
    return math.pi if a == -math.pi else a


def _angle_residual(z: Array, hx: Array) -> Array:
    """z - h(x) with every component wrapped to [-pi, pi] (filterpy ``residual``)."""
    d = z - hx
    return np.asarray((d + np.pi) % (2.0 * np.pi) - np.pi, dtype=np.float64)


@dataclass(frozen=True)
class _Channel:
    """A measurement that selects the contiguous state slice [first, first + dim): H is constant. Applied
    through `_Stacked`, alone or with the other channels of the same instant."""

    sensor: Sensor
    first: int
    R: Array
    gate: float
    residual: Callable[[Array, Array], Array]
    H_const: Array = dataclasses.field(init=False)

    def __post_init__(self) -> None:
        H = np.zeros((self.dim, NA))
        H[:, self.first : self.first + self.dim] = np.eye(self.dim)
        H.setflags(write=False)
        object.__setattr__(self, "H_const", H)

    @property
    def dim(self) -> int:
        return int(self.R.shape[0])


@njit(cache=True)
def _block_nis(S: Array, y: Array, bounds: NDArray[np.int64], out: Array) -> None:  # pragma: no cover (numba)
    """out[b] = y_b^T S_bb^-1 y_b for the diagonal blocks [bounds[b], bounds[b + 1]) of S (Cholesky of each
    block); NaN for a block that is not positive definite (the gate then rejects it)."""
    for b in range(bounds.shape[0] - 1):
        a, n = bounds[b], bounds[b + 1] - bounds[b]
        L = np.zeros((n, n))
        v = np.empty(n)
        ok = True
        for i in range(n):
            for j in range(i + 1):
                acc = S[a + i, a + j]
                for k in range(j):
                    acc -= L[i, k] * L[j, k]
                if i == j:
                    if not acc > 0.0:
                        ok = False
                        break
                    L[i, i] = math.sqrt(acc)
                else:
                    L[i, j] = acc / L[j, j]
            if not ok:
                break
        if not ok:
            out[b] = math.nan
            continue
        nis = 0.0
        for i in range(n):  # forward substitution L v = y_b; NIS = |v|^2
            acc = y[a + i]
            for k in range(i):
                acc -= L[i, k] * v[k]
            v[i] = acc / L[i, i]
            nis += v[i] * v[i]
        out[b] = nis


@dataclass(frozen=True)
class _Stacked:
    """Several channels as one measurement: H and R stacked block by block, each channel keeping its rows."""

    channels: tuple[_Channel, ...]
    H_const: Array
    R: Array
    index: NDArray[np.intp]
    """State index of each measurement row (h(x) = x[index])."""
    angle_rows: NDArray[np.intp]
    """Rows whose residual is wrapped to [-pi, pi]."""
    bounds: NDArray[np.int64]
    """Row ranges [bounds[i], bounds[i + 1]) of channel i."""

    @classmethod
    def of(cls, channels: tuple[_Channel, ...]) -> _Stacked:
        H = np.vstack([ch.H_const for ch in channels])
        H.setflags(write=False)
        m = H.shape[0]
        R = np.zeros((m, m))
        bounds = np.zeros(len(channels) + 1, dtype=np.int64)
        angle: list[int] = []
        for i, ch in enumerate(channels):
            a = int(bounds[i])
            bounds[i + 1] = a + ch.dim
            R[a : a + ch.dim, a : a + ch.dim] = ch.R
            if ch.residual is _angle_residual:
                angle += range(a, a + ch.dim)
        index = np.concatenate([np.arange(ch.first, ch.first + ch.dim) for ch in channels])
        return cls(channels, H, R, index, np.array(angle, dtype=np.intp), bounds)

    def H(self, x: Array) -> Array:
        """filterpy's HJacobian: constant."""
        return self.H_const

    def hx(self, x: Array) -> Array:
        """filterpy's Hx: the selected states."""
        return x[self.index]

    def residual(self, z: Array, hx: Array) -> Array:
        """z - h(x), the angle rows wrapped (filterpy ``residual``)."""
        d = z - hx
        if self.angle_rows.size:
            d[self.angle_rows] = (d[self.angle_rows] + np.pi) % (2.0 * np.pi) - np.pi
        return d


@dataclass(frozen=True)
class _Prediction:
    """A predict computed ahead by `prepare_predict`: its arguments and the prior it gives."""

    key: tuple[bytes, float, bytes]
    x: Array
    P: Array


class _PlantEkf(ExtendedKalmanFilter):  # type: ignore[misc]  # filterpy is untyped
    """filterpy's EKF whose state prediction is the plant's RK4 step, computed beforehand by Estimator.predict."""

    x_next: Array

    def predict_x(self, u: object = 0) -> None:
        self.x = self.x_next


class Estimator:
    """EKF for the 12-state plant of one vehicle. Every method takes explicit inputs; nothing reads a clock."""

    def __init__(self, vehicle: Vehicle, settings: EkfSettings | None = None, x0: Array | None = None) -> None:
        self.settings = s = settings if settings is not None else EkfSettings()
        self._plant = JitPlant(vehicle)
        self._psd = s.process_psd()
        self._Q_dt = math.nan
        self._Q = np.zeros((NA, NA))
        self._still = np.zeros(3)

        def channel(
            sensor: Sensor, first: int, std: list[float], residual: Callable[[Array, Array], Array]
        ) -> _Channel:
            R = np.diag(np.square(std))
            return _Channel(sensor, first, R, float(chi2.ppf(s.gate_probability, len(std))), residual)

        rp, g, d = s.roll_pitch_std_rad, s.gyro_std_rad_s, s.dvl_std_m_s
        self._gyro = channel(Sensor.GYRO, P, [g, g, g], np.subtract)
        self._attitude = channel(Sensor.ATTITUDE, PHI, [rp, rp, s.yaw_std_rad], _angle_residual)
        self._dvl = channel(Sensor.DVL, U, [d, d, d], np.subtract)
        self._depth = channel(Sensor.DEPTH, Z, [s.depth_std_m], np.subtract)
        self._channels = {ch.sensor: ch for ch in (self._gyro, self._attitude, self._dvl, self._depth)}
        self._stacked: dict[tuple[int, ...], _Stacked] = {}
        self._nis = np.zeros(len(Sensor))
        self._pending: _Prediction | None = None
        self._ekf = _PlantEkf(dim_x=NA, dim_z=3)
        self._stats: dict[Sensor, UpdateStats] = {}
        self._fault: str | None = None
        self.reset(x0)

    def reset(self, x0: Array | None = None) -> None:
        """Restart from x0 (12,; zeros = at rest at the surface when None) with the initial covariance."""
        x = np.zeros(NX) if x0 is None else np.array(x0, dtype=np.float64)
        if x.shape != (NX,) or not np.all(np.isfinite(x)):
            raise ValueError(f"x0 must be a finite (12,) vector, got shape {x.shape}")
        x[PSI] = wrap_pi(float(x[PSI]))
        self._ekf.x = np.concatenate([x, np.zeros(2)])
        self._ekf.P = np.diag(np.square(self.settings.std0()))
        self._stats = {sensor: UpdateStats() for sensor in Sensor}
        self._fault = None
        self._pending = None

    def predict(self, U_applied: Array, dt: float, current_ned: Array | None = None) -> None:
        """Propagate state and covariance over dt (s) with the inputs U_applied = [delta_s, delta_r, X_prop] held.

        ``current_ned``: a known ocean current (3,) m/s NED to use in the model; None assumes still water.
        Raises ValueError (state unchanged) for non-finite inputs or dt <= 0. At the Euler singularity the state
        is left unchanged and the filter reports itself unhealthy until reset. If `prepare_predict` was called
        with the same arguments since the last update or reset, its result is installed (the same numbers).
        """
        key, Ua, c = self._predict_args(U_applied, dt, current_ned)
        pending, self._pending = self._pending, None
        ekf = self._ekf
        if pending is not None and pending.key == key:
            ekf.x, ekf.P = pending.x, pending.P
            ekf.x_prior, ekf.P_prior = pending.x.copy(), pending.P.copy()
            return
        if not self._propagate(Ua, dt, c):
            self._fault = f"pitch {math.degrees(float(ekf.x[THETA])):.2f} deg reached the Euler singularity"

    def prepare_predict(self, U_applied: Array, dt: float, current_ned: Array | None = None) -> None:
        """Compute what `predict(U_applied, dt, current_ned)` will do, leaving the estimate (x, P, health) as it
        is; that predict then only installs the result, unless an update or reset came in between. Same
        ValueError as predict; at the Euler singularity nothing is prepared (predict reports it)."""
        key, Ua, c = self._predict_args(U_applied, dt, current_ned)
        ekf = self._ekf
        self._pending = None
        saved = ekf.x, ekf.P, ekf.x_prior, ekf.P_prior  # filterpy's predict rebinds these, never mutates them
        if self._propagate(Ua, dt, c):
            self._pending = _Prediction(key, ekf.x, ekf.P)
        ekf.x, ekf.P, ekf.x_prior, ekf.P_prior = saved

    def _predict_args(
        self, U_applied: Array, dt: float, current_ned: Array | None
    ) -> tuple[tuple[bytes, float, bytes], Array, Array]:
        Ua = np.array(U_applied, dtype=np.float64)
        if Ua.shape != (NU_IN,) or not np.isfinite(Ua).all():
            raise ValueError(f"U must be a finite (3,) vector, got {U_applied!r}")
        c = self._still if current_ned is None else np.array(current_ned, dtype=np.float64)
        if c.shape != (3,) or not np.isfinite(c).all():
            raise ValueError(f"current_ned must be a finite (3,) vector, got {current_ned!r}")
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be finite and > 0, got {dt}")
        return (Ua.tobytes(), float(dt), c.tobytes()), Ua, c

    def _propagate(self, Ua: Array, dt: float, c_known: Array) -> bool:
        """filterpy's predict with the plant's RK4 step and its Jacobian; False (nothing changed) at the Euler
        singularity."""
        ekf = self._ekf
        x12 = np.ascontiguousarray(ekf.x[:NX])
        # The model's current: the known one if given, else the estimated horizontal current (states 12, 13).
        c = c_known + np.array([ekf.x[NX], ekf.x[NX + 1], 0.0])
        x_next, Phi = np.zeros(NA), np.eye(NA)
        x12_next, Phi12 = np.empty(NX), np.empty((NX, NX))
        if not rk4_linearised_into(x12, Ua, self._plant.params, self._plant.Minv, c, dt, x12_next, Phi12):
            return False
        x_next[:NX], x_next[NX:] = x12_next, ekf.x[NX:]
        Phi[:NX, :NX] = Phi12
        # d x_next / d current by central differences of the compiled RK4 step (4 small kernel calls).
        hi, lo = np.empty(NX), np.empty(NX)
        for j in range(2):
            dc = np.zeros(3)
            dc[j] = _DC
            rk4_into(x12, Ua, self._plant.params, self._plant.Minv, c + dc, dt, hi)
            rk4_into(x12, Ua, self._plant.params, self._plant.Minv, c - dc, dt, lo)
            Phi[:NX, NX + j] = (hi - lo) / (2.0 * _DC)
        x_next[PSI] = wrap_pi(float(x_next[PSI]))
        if dt != self._Q_dt:
            self._Q_dt = dt
            self._Q = np.diag(self._psd * dt)
        ekf.x_next, ekf.F, ekf.Q = x_next, Phi, self._Q
        ekf.predict()
        ekf.P = 0.5 * (ekf.P + ekf.P.T)  # keep P symmetric against rounding drift
        return True

    def update_gyro(self, z: Array) -> bool:
        """Apply body rates [p q r] (rad/s). True when applied, False when rejected (non-finite or gated out)."""
        return self.update({Sensor.GYRO: z})[Sensor.GYRO]

    def update_attitude(self, z: Array) -> bool:
        """Apply AHRS Euler angles [phi theta psi] (rad; any yaw branch). True when applied."""
        return self.update({Sensor.ATTITUDE: z})[Sensor.ATTITUDE]

    def update_dvl(self, z: Array) -> bool:
        """Apply DVL body velocity over ground [u v w] (m/s). True when applied."""
        return self.update({Sensor.DVL: z})[Sensor.DVL]

    def update_depth(self, z: float | Array) -> bool:
        """Apply depth z (m, positive down). True when applied."""
        return self.update({Sensor.DEPTH: z})[Sensor.DEPTH]

    def update(self, measurements: Mapping[Sensor, float | Array]) -> dict[Sensor, bool]:
        """Apply the measurements of one instant (units as in the update_* methods) in one filterpy update.

        Each sensor keeps its own rows of H, its own R block and its own NIS gate, all evaluated against the
        prior of this call: a non-finite or gated-out sensor is left out and counted, the others are applied.
        Returns, per sensor given, True when applied. Raises ValueError (nothing changed) for a wrong length.
        """
        values: list[tuple[_Channel, Array]] = []
        for sensor, z in measurements.items():
            ch = self._channels[sensor]
            za = np.array(z, dtype=np.float64).reshape(-1)
            if za.shape != (ch.dim,):
                raise ValueError(f"{ch.sensor.value} measurement must have {ch.dim} values, got {za.shape}")
            values.append((ch, za))
        self._pending = None
        result = {sensor: False for sensor in measurements}
        usable: list[tuple[_Channel, Array]] = []
        for ch, za in values:
            if np.isfinite(za).all():
                usable.append((ch, za))
            else:
                self._stats[ch.sensor].nonfinite += 1
        usable.sort(key=lambda item: item[0].first)  # one fixed row order per sensor set
        if not usable:
            return result
        ekf = self._ekf
        # Update, then gate each sensor on filterpy's own y and S (its block) and redo without the rejected
        # ones: the common (all accepted) path computes S and its inverse once. filterpy rebinds x and P, never
        # writes into them, so the prior needs no copy.
        x_prior, P_prior = ekf.x, ekf.P
        model = self._model(tuple(ch for ch, _ in usable))
        ekf.update(np.concatenate([za for _, za in usable]), model.H, model.hx, R=model.R, residual=model.residual)
        nis = self._nis[: len(usable)]
        _block_nis(ekf.S, np.asarray(ekf.y, dtype=np.float64), model.bounds, nis)
        accepted = [bool(nis[i] <= ch.gate) for i, (ch, _) in enumerate(usable)]  # also rejects NaN
        for i, (ch, _) in enumerate(usable):
            stats = self._stats[ch.sensor]
            stats.last_nis = float(nis[i])
            if accepted[i]:
                stats.accepted += 1
                stats.streak = 0
                result[ch.sensor] = True
            else:
                stats.outliers += 1
                stats.streak += 1
        if not all(accepted):
            ekf.x, ekf.P = x_prior, P_prior
            kept = [item for item, ok in zip(usable, accepted, strict=True) if ok]
            if not kept:
                return result
            model = self._model(tuple(ch for ch, _ in kept))
            ekf.update(np.concatenate([za for _, za in kept]), model.H, model.hx, R=model.R, residual=model.residual)
        ekf.x[PSI] = wrap_pi(float(ekf.x[PSI]))
        return result

    def _model(self, channels: tuple[_Channel, ...]) -> _Stacked:
        key = tuple(ch.first for ch in channels)  # ints: cheaper to hash than the Sensor members
        model = self._stacked.get(key)
        if model is None:
            model = self._stacked[key] = _Stacked.of(channels)
        return model

    @property
    def x(self) -> Array:
        """State estimate (12,), a copy."""
        return np.array(self._ekf.x[:NX], dtype=np.float64)

    @property
    def P(self) -> Array:
        """State covariance (12x12), a copy."""
        return np.array(self._ekf.P[:NX, :NX], dtype=np.float64)

    @property
    def current_ned(self) -> Array:
        """Estimated ocean current [north, east, 0] (m/s)."""
        return np.array([self._ekf.x[NX], self._ekf.x[NX + 1], 0.0])

    def std(self) -> Array:
        """Standard deviations sqrt(diag P) (12,), in state units."""
        return np.asarray(np.sqrt(np.clip(np.diag(self._ekf.P)[:NX], 0.0, None)), dtype=np.float64)

    def stats(self, sensor: Sensor) -> UpdateStats:
        """Counters of one measurement channel since the last reset (a copy)."""
        return dataclasses.replace(self._stats[sensor])

    @property
    def reason(self) -> str | None:
        """Why the filter is unhealthy, or None when it is healthy."""
        if self._fault is not None:
            return self._fault
        x, Pm = self._ekf.x, self._ekf.P
        if not math.isfinite(float(x.sum()) + float(Pm.sum())):  # one cheap test for the common, finite case
            if not np.all(np.isfinite(x)):
                return "state is not finite"
            if not np.all(np.isfinite(Pm)):
                return "covariance is not finite"
        trace = float(np.trace(Pm) - Pm[X, X] - Pm[Y, Y])  # x, y are dead-reckoned: their variance grows freely
        if trace > self.settings.max_cov_trace:
            return f"covariance trace {trace:.3g} above {self.settings.max_cov_trace:.3g}"
        for sensor, stats in self._stats.items():
            if stats.streak >= self.settings.reject_streak_max:
                return f"{sensor.value}: {stats.streak} consecutive measurements above the NIS gate"
        return None

    @property
    def healthy(self) -> bool:
        """False once the filter has diverged (see :attr:`reason`)."""
        return self.reason is None
