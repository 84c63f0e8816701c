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
The settings live in autopilot.estimation.ekf_settings, the measurement channels in
autopilot.estimation.measurements.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.special import gammaincinv

from autopilot.estimation.ekf_settings import NA, NB, NC, EkfSettings
from autopilot.estimation.filterpy_ekf import ExtendedKalmanFilter
from autopilot.estimation.measurements import (
    Channel,
    Sensor,
    Stacked,
    UpdateStats,
    angle_residual,
    block_nis,
    trace_if_finite,
)
from autopilot.model.finite import all_finite
from autopilot.model.kinematics import wrap_pi
from autopilot.model.plant_jit import JitPlant, rk4_transition_into
from autopilot.model.state import NU_IN, NX, PHI, PSI, THETA, P, U, X, Y, Z
from autopilot.model.vehicle import Vehicle

__all__ = ["EkfSettings", "Estimator", "Sensor", "UpdateStats"]

_DC = 1e-4  # current step of the finite-difference Jacobian (m/s)

Array = NDArray[np.float64]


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
        self._x12_next, self._Phi12, self._dx_dc = np.zeros(NX), np.zeros((NX, NX)), np.zeros((NX, 2))
        self._Phi = np.eye(NA)
        self._untraced = np.array([X, Y], dtype=np.int64)

        def channel(
            sensor: Sensor, first: int, std: list[float], residual: Callable[[Array, Array], Array], slot: int
        ) -> Channel:
            R = np.diag(np.square(std))
            return Channel(sensor, first, R, chi2_quantile(s.gate_probability, len(std)), residual, slot)

        rp, g, d = s.roll_pitch_std_rad, s.gyro_std_rad_s, s.dvl_std_m_s
        # Slots in state order: a model's rows are its channels in slot order, whatever order they come in.
        self._dvl = channel(Sensor.DVL, U, [d, d, d], np.subtract, 0)
        self._gyro = channel(Sensor.GYRO, P, [g, g, g], np.subtract, 1)
        self._attitude = channel(Sensor.ATTITUDE, PHI, [rp, rp, s.yaw_std_rad], angle_residual, 2)
        self._depth = channel(Sensor.DEPTH, Z, [s.depth_std_m], np.subtract, 3)
        order = (self._dvl, self._gyro, self._attitude, self._depth)
        assert [ch.first for ch in order] == sorted(ch.first for ch in order)
        self._channels = {ch.sensor: ch for ch in order}
        self._order = order
        # One stacked model per set of channels, keyed by the bit mask of their slots.
        self._stacked = [
            Stacked.of(tuple(ch for ch in order if key >> ch.slot & 1)) if key else None
            for key in range(1 << len(order))
        ]
        self._pending: _Prediction | None = None
        self._ekf = _PlantEkf(dim_x=NA, dim_z=3)
        self._stats: dict[Sensor, UpdateStats] = {}
        self._slot_stats: tuple[UpdateStats, ...] = ()
        self._fault: str | None = None
        self.reset(x0)
        trace_if_finite(self._ekf.x, self._ekf.P, self._untraced)  # compile (or load) the kernel now, not mid-run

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
        if Ua.shape != (NU_IN,) or not all_finite(Ua):
            raise ValueError(f"U must be a finite (3,) vector, got {U_applied!r}")
        c, c_key = self._still, b""  # still water: nothing to check or key on
        if current_ned is not None:
            c = np.array(current_ned, dtype=np.float64)
            if c.shape != (3,) or not all_finite(c):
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
        # The RK4 step, its Jacobian and d x_next / d current by central differences, in one compiled call.
        if not rk4_transition_into(
            x12, Ua, self._plant.params, self._plant.Minv, c, dt, _DC, x12_next, Phi12, self._dx_dc
        ):
            return False
        x_next = np.empty(NA)  # becomes the state: a new array every time
        x_next[:NX], x_next[NX:] = x12_next, x[NX:]
        # The biases act on the body accelerations over the step: + b dt on u..r (their dt^2 effect on the
        # angles and positions is left out, as the Jacobian's). Their Jacobian block dt I is set once (init).
        x_next[U : U + 6] += x[NB:NA] * dt
        Phi[:NX, :NX] = Phi12  # the rows of the current and of the biases keep [0 I]
        Phi[:NX, NX : NX + 2] = self._dx_dc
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
        given: list[tuple[Channel, Array]] = []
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
        block_nis(ekf.S, np.asarray(ekf.y, dtype=np.float64), model.bounds, nis)
        kept = key
        reset: Channel | None = None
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
                if ch.sensor is Sensor.DVL and stats.streak == self.settings.reset_streak:
                    reset = ch
        if kept != key:
            ekf.x, ekf.P = x_prior, P_prior
            if kept:
                model = self._fill(kept, given)
                ekf.update(model.z, model.H, model.hx, R=model.R, residual=model.residual)
        if reset is not None:
            self._reset_to(reset, next(za for ch, za in given if ch is reset))
        ekf.x[PSI] = wrap_pi(float(ekf.x[PSI]))
        return result

    def _reset_to(self, ch: Channel, z: Array) -> None:
        """The channel's states set to its measurement z, their covariance to its R and uncorrelated with the
        rest (the streak goes on: only an accepted measurement ends it)."""
        ekf = self._ekf
        sl = slice(ch.first, ch.first + ch.dim)
        x, Pm = np.array(ekf.x, dtype=np.float64), np.array(ekf.P, dtype=np.float64)  # filterpy's may be the prior
        x[sl] = z
        Pm[sl, :] = 0.0
        Pm[:, sl] = 0.0
        Pm[sl, sl] = ch.R
        ekf.x, ekf.P = x, Pm
        self._slot_stats[ch.slot].resets += 1

    def _fill(self, key: int, given: list[tuple[Channel, Array]]) -> Stacked:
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
        # maximum, not clip: the same values (NaN stays NaN), without np.clip's dispatch (asked every step)
        std: Array = np.sqrt(np.maximum(self._ekf.P.diagonal()[:NX], 0.0))
        return std

    def stats(self, sensor: Sensor) -> UpdateStats:
        """Counters of one measurement channel since the last reset (a copy)."""
        return dataclasses.replace(self._stats[sensor])

    @property
    def reason(self) -> str | None:
        """Why the filter is unhealthy, or None when it is healthy."""
        if self._fault is not None:
            return self._fault
        x, Pm, s = self._ekf.x, self._ekf.P, self.settings
        # x, y are dead-reckoned: their variance grows freely and stays out of the trace.
        trace = trace_if_finite(x, Pm, self._untraced)
        if math.isnan(trace):
            if not np.all(np.isfinite(x)):
                return "state is not finite"
            return "covariance is not finite"
        if trace > s.max_cov_trace:
            return f"covariance trace {trace:.3g} above {s.max_cov_trace:.3g}"
        if max(abs(x[U]), abs(x[U + 1]), abs(x[U + 2])) > s.max_speed_m_s:
            return f"speed estimate beyond {s.max_speed_m_s:g} m/s"
        if max(abs(x[P]), abs(x[P + 1]), abs(x[P + 2])) > s.max_rate_rad_s:
            return f"rate estimate beyond {s.max_rate_rad_s:g} rad/s"
        for sensor, stats in self._stats.items():
            if stats.streak >= s.reject_streak_max:
                return f"{sensor.value}: {stats.streak} consecutive measurements above the NIS gate"
        return None

    @property
    def healthy(self) -> bool:
        """False once the filter has diverged (see :attr:`reason`)."""
        return self.reason is None
