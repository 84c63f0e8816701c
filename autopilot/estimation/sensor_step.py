"""The EKF front end: the frames of one vehicle step assembled into a sensor step, and the estimator run on it.

A sensor step is one HIL_SENSOR (gyro, absolute pressure: the lockstep trigger) with the ATTITUDE and REMUS_DVL
frames of the same vehicle time, if they came (frames of another time are not used). The front end converts
pressure to depth, applies the thruster's first-order lag to the command last sent (the input the EKF predicts
with) and prepares the next step's predict ahead of time, off the lockstep's critical path.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autopilot.estimation.ekf import EkfSettings, Estimator, Sensor
from autopilot.model.actuators import ActuatorModel
from autopilot.model.state import PHI, PSI, P, Q, R, U, W, Z
from autopilot.model.vehicle import Vehicle
from messages import wire
from messages.mav import Message

Array = NDArray[np.float64]

MAX_PREDICT_DT_S = 1.0
"""A larger step in vehicle time between sensor frames re-initialises the EKF instead of predicting across it."""


def _finite(*values: float) -> bool:
    return all(math.isfinite(float(v)) for v in values)


@dataclass(frozen=True)
class SensorStep:
    """One completed sensor step: what the vehicle measured at vehicle time `time_usec`."""

    time_usec: int
    """Vehicle time of the HIL_SENSOR (µs), exactly as received."""
    gyro_rad_s: Array
    """Body angular rates p, q, r (rad/s, FRD); may hold non-finite values (the EKF skips them)."""
    depth_m: float
    """Depth from the absolute pressure (m, positive down); may be non-finite."""
    attitude_rad: Array | None
    """Roll, pitch, yaw (rad, ZYX Euler) from the ATTITUDE of this step, None if none came (or not finite)."""
    dvl_m_s: Array | None
    """Body velocity u, v, w (m/s) from a valid REMUS_DVL of this step, None otherwise."""


class SensorStepAssembler:
    """Keeps the latest ATTITUDE and REMUS_DVL; a HIL_SENSOR completes the step. Non-finite frames are counted
    in `invalid` (an ATTITUDE or DVL frame is then dropped; a HIL_SENSOR still makes a step, the EKF skips the
    non-finite values)."""

    def __init__(self) -> None:
        self._attitude: Message | None = None
        self._dvl: Message | None = None
        self.invalid = 0

    def offer(self, m: Message, kind: str) -> SensorStep | None:
        """Take one vehicle frame of type `kind` (ATTITUDE, REMUS_DVL or HIL_SENSOR): the step it completes."""
        if kind == "ATTITUDE":
            ok = _finite(m.roll, m.pitch, m.yaw)
            self._attitude = m if ok else None
        elif kind == "REMUS_DVL":
            ok = int(m.valid) != 1 or _finite(m.vx, m.vy, m.vz)
            self._dvl = m if ok else None
        else:
            if not _finite(m.xgyro, m.ygyro, m.zgyro, m.abs_pressure):
                self.invalid += 1
            return self._complete(m)
        if not ok:
            self.invalid += 1
        return None

    def _complete(self, m: Message) -> SensorStep:
        t_usec = int(m.time_usec)
        att, dvl = self._attitude, self._dvl
        att_ok = att is not None and int(att.time_boot_ms) == wire.boot_ms(t_usec)
        dvl_ok = dvl is not None and int(dvl.time_usec) == t_usec and int(dvl.valid) == 1
        return SensorStep(
            time_usec=t_usec,
            gyro_rad_s=np.array([m.xgyro, m.ygyro, m.zgyro], dtype=float),
            depth_m=wire.abs_pressure_hpa_to_depth(float(m.abs_pressure)),
            attitude_rad=np.array([att.roll, att.pitch, att.yaw], dtype=float) if att_ok and att else None,
            dvl_m_s=np.array([dvl.vx, dvl.vy, dvl.vz], dtype=float) if dvl_ok and dvl else None,
        )


@dataclass(frozen=True)
class GyroResidual:
    """Measured minus EKF-predicted pitch and yaw rate over one predict (the fin monitor's input)."""

    q_rad_s: float
    r_rad_s: float
    dt_s: float
    speed_m_s: float
    """The predicted forward speed u (m/s)."""


@dataclass(frozen=True)
class EstimateOutcome:
    """What one sensor step did to the estimator."""

    residual: GyroResidual | None = None
    """Set when the step predicted (not at an initialisation)."""
    failure: str | None = None
    """Why the estimate was dropped (the EKF is re-initialised from the next attitude), None if it was not."""
    updated: bool = False
    """The measurements were fused and the filter is healthy."""


class EstimatorFrontEnd:
    """The EKF and what it is fed with: initialisation from a step's attitude (and DVL), the applied input
    (the actuator model's actual positions: fin slew, thrust lag), predict, update, and the predict made ahead for
    the next step."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.ekf = Estimator(vehicle, EkfSettings())
        self._actuators = ActuatorModel.of(vehicle)
        self._position = np.zeros(3)
        """The actuator positions the actuator model reached with the commands sent: what the EKF predicts with."""
        self._applied: tuple[bytes, bytes, float, Array] | None = None
        """The last `_applied_input` (position, command, dt, result): the predict made ahead and the next step's
        predict ask the same question."""
        self.needs_init = True
        """No estimate yet (or dropped): the next step with an attitude initialises the filter."""

    def estimate(self, step: SensorStep, prev_usec: int | None, u_last: Array) -> EstimateOutcome:
        """Fuse one sensor step; `prev_usec`: vehicle time of the previous step, `u_last`: the command sent then."""
        stepped = not self.needs_init and prev_usec is not None
        if self.needs_init:
            if step.attitude_rad is None:
                return EstimateOutcome()
            self._initialise(step)
        measurements: dict[Sensor, float | Array] = {Sensor.GYRO: step.gyro_rad_s, Sensor.DEPTH: step.depth_m}
        if step.attitude_rad is not None:
            measurements[Sensor.ATTITUDE] = step.attitude_rad
        if step.dvl_m_s is not None:
            measurements[Sensor.DVL] = step.dvl_m_s
        residual = None
        with np.errstate(all="ignore"):  # a diverging filter is reported by the outcome, not by numpy warnings
            if stepped and prev_usec is not None:
                dt = (step.time_usec - prev_usec) * 1e-6
                if dt > MAX_PREDICT_DT_S:  # a jump in vehicle time: start the estimate again from the sensors
                    return self._failed("vehicle time jumped")
                self._position = u_applied = self._applied_input(u_last, dt)
                with contextlib.suppress(ValueError):
                    self.ekf.predict(u_applied, dt)  # installs the prediction made ahead when dt and inputs match
                x, gyro = self.ekf.x, step.gyro_rad_s
                residual = GyroResidual(float(gyro[1] - x[Q]), float(gyro[2] - x[R]), dt, float(x[U]))
            try:
                self.ekf.update(measurements)  # one filterpy update; each sensor keeps its own model and gate
            except (ValueError, np.linalg.LinAlgError):
                return self._failed("update failed", residual)
        if not self.ekf.healthy:
            return self._failed(str(self.ekf.reason), residual)
        return EstimateOutcome(residual=residual, updated=True)

    def _initialise(self, step: SensorStep) -> None:
        assert step.attitude_rad is not None
        x0 = np.zeros(12)
        x0[PHI : PSI + 1] = step.attitude_rad
        if np.all(np.isfinite(step.gyro_rad_s)):
            x0[P : R + 1] = step.gyro_rad_s
        if math.isfinite(step.depth_m):
            x0[Z] = step.depth_m
        if step.dvl_m_s is not None:
            x0[U : W + 1] = step.dvl_m_s
        self.ekf.reset(x0)
        self.needs_init = False

    def _failed(self, reason: str, residual: GyroResidual | None = None) -> EstimateOutcome:
        self.needs_init = True
        return EstimateOutcome(residual=residual, failure=reason)

    def _applied_input(self, u_last: Array, dt: float) -> Array:
        """The actuator positions after dt (s) of the command last sent, held over the step as the plant holds
        them (autopilot.model.actuators: the fins slew at their rate limit, the thrust follows its lag): the
        inputs the EKF predicts with. A new array; the positions themselves are not advanced."""
        pos, cmd, memo = self._position.tobytes(), np.asarray(u_last, dtype=np.float64).tobytes(), self._applied
        if memo is not None and memo[0] == pos and memo[1] == cmd and memo[2] == dt:
            return memo[3].copy()
        out = self._actuators.step(self._position, u_last, max(dt, 0.0))
        self._applied = (pos, cmd, dt, out.copy())
        return out

    @property
    def actuator_position(self) -> Array:
        """The modelled actual actuator positions [stern rad, rudder rad, thrust N] (a copy)."""
        return self._position.copy()

    def predict_ahead(self, u_last: Array, dt: float) -> None:
        """Prepare the EKF predict of the next step, assuming it comes dt (s) later with the command `u_last`
        just sent: the next step then only installs it (a different dt or input is predicted afresh)."""
        if self.needs_init:
            return
        with contextlib.suppress(ValueError), np.errstate(all="ignore"):
            self.ekf.prepare_predict(self._applied_input(u_last, dt), dt)
