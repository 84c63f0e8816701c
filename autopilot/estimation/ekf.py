"""Extended Kalman filter over the full 12-state plant, on filterpy's ExtendedKalmanFilter.

State x = [u v w p q r phi theta psi x y z] (body FRD m/s and rad/s, ZYX Euler rad, NED m; see autopilot.model.state).
Process model: the vehicle model itself (JitPlant) in the estimated horizontal ocean current, driven by the applied
inputs U (the modelled actual actuator positions), one RK4 step per predict, plus estimated lumped biases on the
six body accelerations (what the model gets wrong: coefficient errors, a ballast error), with transition Jacobian
F = I + (df/dx) dt and additive white process noise Q = diag(q) dt.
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
from numba import njit
from numpy.typing import NDArray
from scipy.special import gammaincinv

from autopilot.estimation.filterpy_ekf import ExtendedKalmanFilter
from autopilot.model.kinematics import wrap_pi
from autopilot.model.plant_jit import JitPlant, rk4_into, rk4_linearised_into
from autopilot.model.state import NU_IN, NX, PHI, PSI, THETA, P, U, X, Y, Z
from autopilot.model.vehicle import Vehicle

NC = NX  # first index of the horizontal ocean current [north, east] (m/s) in the filter state
NB = NX + 2  # first index of the six body-acceleration biases [u v w p q r] (m/s^2, rad/s^2)
NA = NX + 8  # filter state: the plant's 12, the current (2), the biases (6)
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
    # - Angles and positions are exact integrals of the rates and velocities: small PSDs.
    q_velocity_m2_s3: float = 3e-4
    """PSD of the noise on du/dt, dv/dt, dw/dt (m^2/s^3)."""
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
        """Diagonal of the continuous process-noise PSD (NA,): the 12 states, current north, east, the biases."""
        q = (self.q_velocity_m2_s3, self.q_rate_rad2_s3, self.q_angle_rad2_s, self.q_position_m2_s)
        qb = (self.q_bias_linear_m2_s5, self.q_bias_angular_rad2_s5)
        return np.concatenate([np.repeat(np.array(q), 3), [self.q_current_m2_s3] * 2, np.repeat(np.array(qb), 3)])

    def std0(self) -> Array:
        """Initial standard deviations (NA,): the 12 states, current north, east, the biases."""
        v, r, a = self.std0_velocity_m_s, self.std0_rate_rad_s, self.std0_roll_pitch_rad
        pos = self.std0_position_m
        c = self.std0_current_m_s
        bl, ba = self.std0_bias_linear_m_s2, self.std0_bias_angular_rad_s2
        std = [v, v, v, r, r, r, a, a, self.std0_yaw_rad, pos, pos, self.std0_depth_m, c, c]
        return np.array(std + [bl] * 3 + [ba] * 3)


class Sensor(enum.Enum):
    """The measurement channels of the EKF."""

    # Members are singletons compared by identity: hash them so too (Enum's own hashes the name in Python, and a
    # lockstep step hashes a dozen of them).
    __hash__ = object.__hash__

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


def _all_finite(a: Array) -> bool:
    """No NaN or infinity in a: one sum for the common case, the element test only when the sum is not finite
    (a sum of finite values can overflow)."""
    return math.isfinite(float(a.sum())) or bool(np.isfinite(a).all())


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
    slot: int
    """Index of the channel in state order (by `first`): its bit in a model key and its counters' index."""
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


@njit(cache=True)
def _trace_if_finite(x: Array, P: Array, skip: NDArray[np.int64]) -> float:  # pragma: no cover (numba)
    """trace(P) without the diagonal entries listed in skip, or NaN when x or P holds a non-finite value."""
    for v in x:
        if not math.isfinite(v):
            return math.nan
    for v in P.flat:
        if not math.isfinite(v):
            return math.nan
    t = 0.0
    for i in range(P.shape[0]):
        t += P[i, i]
    for i in skip:
        t -= P[i, i]
    return t


@dataclass(frozen=True)
class _Stacked:
    """Several channels as one measurement: H and R stacked block by block, each channel keeping its rows."""

    channels: tuple[_Channel, ...]
    H_const: Array
    R: Array
    index: NDArray[np.intp]
    """State index of each measurement row (h(x) = x[index])."""
    angle_rows: tuple[int, ...]
    """Rows whose residual is wrapped to [-pi, pi]."""
    bounds: NDArray[np.int64]
    """Row ranges [bounds[i], bounds[i + 1]) of channel i."""
    slot_rows: dict[int, slice]
    """The rows of each channel by its slot, for filling `z`."""
    z: Array
    """Scratch for the stacked measurement: filterpy deep-copies z, so the buffer is reused between updates."""
    nis: Array
    """Scratch for the NIS of each channel."""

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
        rows = {ch.slot: slice(int(bounds[i]), int(bounds[i + 1])) for i, ch in enumerate(channels)}
        return cls(channels, H, R, index, tuple(angle), bounds, rows, np.zeros(m), np.zeros(len(channels)))

    def H(self, x: Array) -> Array:
        """filterpy's HJacobian: constant."""
        return self.H_const

    def hx(self, x: Array) -> Array:
        """filterpy's Hx: the selected states."""
        return x[self.index]

    def residual(self, z: Array, hx: Array) -> Array:
        """z - h(x), the angle rows wrapped (filterpy ``residual``)."""
        d = z - hx
        for i in self.angle_rows:  # Python float % is numpy's remainder (sign of the divisor), bit for bit
            d[i] = (float(d[i]) + math.pi) % (2.0 * math.pi) - math.pi
        return d


@dataclass(frozen=True)
class _Prediction:
    """A predict computed ahead by `prepare_predict`: its arguments and the prior it gives."""

    key: tuple[bytes, float, bytes]
    x: Array
    P: Array
    x_prior: Array
    P_prior: Array
    """filterpy's own copies of the prior, installed as they are (the same as an unprepared predict)."""


def chi2_quantile(probability: float, dof: int) -> float:
    """The chi-square quantile (scipy.stats.chi2.ppf) as scipy.stats computes it, 2 P^-1(dof / 2, probability)
    with P the regularised lower incomplete gamma, without importing scipy.stats (~45 MB, issue 16)."""
    return float(2.0 * gammaincinv(0.5 * dof, probability))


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
        self._still.setflags(write=False)
        # Scratch of _propagate: copied out (x_next, Phi) or only read by filterpy's predict (F), so reusable.
        self._c = np.zeros(3)
        # The four perturbed currents of the finite difference: c + dc_north, c - dc_north, c + dc_east, c - dc_east
        # (c - dc computed as c + (-dc): the same in IEEE arithmetic).
        self._dc4 = np.array([[_DC, 0.0, 0.0], [-_DC, 0.0, 0.0], [0.0, _DC, 0.0], [0.0, -_DC, 0.0]])
        self._c4 = np.zeros((4, 3))
        self._hi, self._lo = np.zeros(NX), np.zeros(NX)
        self._x12_next, self._Phi12 = np.zeros(NX), np.zeros((NX, NX))
        self._Phi = np.eye(NA)
        self._untraced = np.array([X, Y], dtype=np.int64)

        def channel(
            sensor: Sensor, first: int, std: list[float], residual: Callable[[Array, Array], Array], slot: int
        ) -> _Channel:
            R = np.diag(np.square(std))
            return _Channel(sensor, first, R, chi2_quantile(s.gate_probability, len(std)), residual, slot)

        rp, g, d = s.roll_pitch_std_rad, s.gyro_std_rad_s, s.dvl_std_m_s
        # Slots in state order: a model's rows are its channels in slot order, whatever order they come in.
        self._dvl = channel(Sensor.DVL, U, [d, d, d], np.subtract, 0)
        self._gyro = channel(Sensor.GYRO, P, [g, g, g], np.subtract, 1)
        self._attitude = channel(Sensor.ATTITUDE, PHI, [rp, rp, s.yaw_std_rad], _angle_residual, 2)
        self._depth = channel(Sensor.DEPTH, Z, [s.depth_std_m], np.subtract, 3)
        order = (self._dvl, self._gyro, self._attitude, self._depth)
        assert [ch.first for ch in order] == sorted(ch.first for ch in order)
        self._channels = {ch.sensor: ch for ch in order}
        self._order = order
        # One stacked model per set of channels, keyed by the bit mask of their slots.
        self._stacked = [
            _Stacked.of(tuple(ch for ch in order if key >> ch.slot & 1)) if key else None
            for key in range(1 << len(order))
        ]
        self._pending: _Prediction | None = None
        self._ekf = _PlantEkf(dim_x=NA, dim_z=3)
        self._stats: dict[Sensor, UpdateStats] = {}
        self._slot_stats: tuple[UpdateStats, ...] = ()
        self._fault: str | None = None
        self.reset(x0)
        _trace_if_finite(self._ekf.x, self._ekf.P, self._untraced)  # compile (or load) the kernel now, not mid-run

    def reset(self, x0: Array | None = None) -> None:
        """Restart from x0 (12,; zeros = at rest at the surface when None) with the initial covariance."""
        x = np.zeros(NX) if x0 is None else np.array(x0, dtype=np.float64)
        if x.shape != (NX,) or not np.all(np.isfinite(x)):
            raise ValueError(f"x0 must be a finite (12,) vector, got shape {x.shape}")
        x[PSI] = wrap_pi(float(x[PSI]))
        self._ekf.x = np.concatenate([x, np.zeros(NA - NX)])
        self._ekf.P = np.diag(np.square(self.settings.std0()))
        self._stats = {sensor: UpdateStats() for sensor in Sensor}
        self._slot_stats = tuple(self._stats[ch.sensor] for ch in self._order)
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
            ekf.x, ekf.P, ekf.x_prior, ekf.P_prior = pending.x, pending.P, pending.x_prior, pending.P_prior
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
            self._pending = _Prediction(key, ekf.x, ekf.P, ekf.x_prior, ekf.P_prior)
        ekf.x, ekf.P, ekf.x_prior, ekf.P_prior = saved

    def _predict_args(
        self, U_applied: Array, dt: float, current_ned: Array | None
    ) -> tuple[tuple[bytes, float, bytes], Array, Array]:
        Ua = np.array(U_applied, dtype=np.float64)
        if Ua.shape != (NU_IN,) or not _all_finite(Ua):
            raise ValueError(f"U must be a finite (3,) vector, got {U_applied!r}")
        c, c_key = self._still, b""  # still water: nothing to check or key on
        if current_ned is not None:
            c = np.array(current_ned, dtype=np.float64)
            if c.shape != (3,) or not _all_finite(c):
                raise ValueError(f"current_ned must be a finite (3,) vector, got {current_ned!r}")
            c_key = c.tobytes()
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be finite and > 0, got {dt}")
        return (Ua.tobytes(), float(dt), c_key), Ua, c

    def _propagate(self, Ua: Array, dt: float, c_known: Array) -> bool:
        """filterpy's predict with the plant's RK4 step and its Jacobian; False (nothing changed) at the Euler
        singularity."""
        ekf = self._ekf
        x = ekf.x
        x12 = np.ascontiguousarray(x[:NX])
        # The model's current: the known one if given, else the estimated horizontal current (states 12, 13).
        c = self._c
        c[0], c[1], c[2] = c_known[0] + x[NC], c_known[1] + x[NC + 1], c_known[2] + 0.0
        x12_next, Phi12, Phi = self._x12_next, self._Phi12, self._Phi
        params, Minv = self._plant.params, self._plant.Minv
        if not rk4_linearised_into(x12, Ua, params, Minv, c, dt, x12_next, Phi12):
            return False
        x_next = np.empty(NA)  # becomes the state: a new array every time
        x_next[:NX], x_next[NX:] = x12_next, x[NX:]
        # The biases act on the body accelerations over the step: + b dt on u..r (their dt^2 effect on the
        # angles and positions is left out, as the Jacobian's). Their Jacobian block dt I is set once (init).
        x_next[U : U + 6] += x[NB:NA] * dt
        Phi[:NX, :NX] = Phi12  # the rows of the current and of the biases keep [0 I]
        # d x_next / d current by central differences of the compiled RK4 step (4 small kernel calls).
        hi, lo, c4 = self._hi, self._lo, self._c4
        np.add(c, self._dc4, out=c4)
        for j in range(2):
            rk4_into(x12, Ua, params, Minv, c4[2 * j], dt, hi)
            rk4_into(x12, Ua, params, Minv, c4[2 * j + 1], dt, lo)
            Phi[:NX, NX + j] = (hi - lo) / (2.0 * _DC)
        x_next[PSI] = wrap_pi(float(x_next[PSI]))
        if dt != self._Q_dt:
            self._Q_dt = dt
            self._Q = np.diag(self._psd * dt)
            Phi[U : U + 6, NB:NA] = dt * np.eye(6)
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
        given: list[tuple[_Channel, Array]] = []
        key = 0
        for sensor, z in measurements.items():
            ch = self._channels[sensor]
            za = np.asarray(z, dtype=np.float64).reshape(-1)  # read only: copied into the model's z below
            if za.shape != (ch.dim,):
                raise ValueError(f"{ch.sensor.value} measurement must have {ch.dim} values, got {za.shape}")
            given.append((ch, za))
            key |= 1 << ch.slot
        self._pending = None
        result = dict.fromkeys(measurements, False)
        if not key:
            return result
        model = self._fill(key, given)
        if not math.isfinite(float(model.z.sum())):  # rare: find the non-finite sensors and leave them out
            for ch, za in given:
                if not np.isfinite(za).all():
                    self._slot_stats[ch.slot].nonfinite += 1
                    key &= ~(1 << ch.slot)
            if not key:
                return result
            model = self._fill(key, given)
        ekf = self._ekf
        # Update, then gate each sensor on filterpy's own y and S (its block) and redo without the rejected
        # ones: the common (all accepted) path computes S and its inverse once. filterpy rebinds x and P, never
        # writes into them, so the prior needs no copy.
        x_prior, P_prior = ekf.x, ekf.P
        ekf.update(model.z, model.H, model.hx, R=model.R, residual=model.residual)
        nis = model.nis
        _block_nis(ekf.S, np.asarray(ekf.y, dtype=np.float64), model.bounds, nis)
        kept = key
        for i, ch in enumerate(model.channels):
            stats = self._slot_stats[ch.slot]
            stats.last_nis = v = float(nis[i])
            if v <= ch.gate:  # also rejects NaN
                stats.accepted += 1
                stats.streak = 0
                result[ch.sensor] = True
            else:
                stats.outliers += 1
                stats.streak += 1
                kept &= ~(1 << ch.slot)
        if kept != key:
            ekf.x, ekf.P = x_prior, P_prior
            if not kept:
                return result
            model = self._fill(kept, given)
            ekf.update(model.z, model.H, model.hx, R=model.R, residual=model.residual)
        ekf.x[PSI] = wrap_pi(float(ekf.x[PSI]))
        return result

    def _fill(self, key: int, given: list[tuple[_Channel, Array]]) -> _Stacked:
        """The stacked model of the channels in `key` (a bit mask of slots), its z filled from `given`."""
        model = self._stacked[key]
        assert model is not None
        z, rows = model.z, model.slot_rows
        for ch, za in given:
            if key >> ch.slot & 1:
                z[rows[ch.slot]] = za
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
        return np.array([self._ekf.x[NC], self._ekf.x[NC + 1], 0.0])

    @property
    def bias(self) -> Array:
        """Estimated lumped biases (6,) on [du/dt dv/dt dw/dt dp/dt dq/dt dr/dt] (m/s^2, rad/s^2), a copy: the model
        error the filter has absorbed, for the controller to predict with (``autopilot.control.base.Disturbance``)."""
        return np.array(self._ekf.x[NB:NA], dtype=np.float64)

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
        # x, y are dead-reckoned: their variance grows freely and stays out of the trace.
        trace = _trace_if_finite(x, Pm, self._untraced)
        if math.isnan(trace):
            if not np.all(np.isfinite(x)):
                return "state is not finite"
            return "covariance is not finite"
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
