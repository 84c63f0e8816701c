"""PID baseline (the paper's comparison): three independent loops with anti-windup and the MPC's limits.

    thrust  <- PID(e_u),   e_u = u_ref - u
    stern   <- -PID(e_q),  e_q = q_ref - q   (+stern pitches the nose down, so the sign is inverted)
    rudder  <- -PID(e_r),  e_r = r_ref - r   (+rudder turns to port)

Fin authority goes as u^2 (Z = Z_uuds u^2 delta_s, N = N_uudr u^2 delta_r), so the fin loops are gain-scheduled
with the measured forward speed: their gains are the settings' at ``schedule_speed_m_s`` times
(schedule_speed_m_s / u)^2, with u held at ``schedule_min_speed_m_s`` or more. The integral is kept as the
integral TERM (the sum of ki(u) e dt, in output units), so a gain that moves with the speed moves no output.
Derivative on the measurement through a first-order filter (no derivative kick on reference steps);
anti-windup by conditional integration (the integrator freezes while the output is held by an absolute or
rate limit in the direction the error pushes) and by keeping the integral term within the actuator range.
The default gains come from scripts/tune.py, which chooses them and the MPC weights by one procedure (same
objective, same budget, the tuning scenarios only, EKF-output-level noise on the feedback; docs/evaluation.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autopilot.control.base import Array, Disturbance, Limits, Mode, Tick
from autopilot.model.state import Q, R, U

_MEAS = (U, Q, R)
_SIGN = np.array([-1.0, -1.0, 1.0])  # output sign per loop, in plant input order [stern, rudder, thrust]
_LOOP_OF_INPUT = (1, 2, 0)  # stern <- q loop, rudder <- r loop, thrust <- u loop


@dataclass(frozen=True)
class PidGains:
    """Gains of one loop: output = kp e + ki integral(e) dt - kd d(y)/dt (SI: N or rad per unit error)."""

    kp: float
    ki: float
    kd: float = 0.0


@dataclass(frozen=True)
class PidSettings:
    """Defaults: result of scripts/tune.py (see its header and docs/evaluation.md for the method)."""

    u: PidGains = PidGains(kp=2.849, ki=45.13)
    """speed loop: thrust N per m/s of speed error"""
    q: PidGains = PidGains(kp=11.99, ki=1.274, kd=0.05589)
    """pitch-rate loop: stern-plane rad per rad/s of pitch-rate error, at schedule_speed_m_s"""
    r: PidGains = PidGains(kp=4.785, ki=3.163, kd=0.5674)
    """yaw-rate loop: rudder rad per rad/s of yaw-rate error, at schedule_speed_m_s"""
    dt_s: float = 0.01
    """tick period"""
    derivative_tau_s: float = 0.05
    """time constant of the derivative filter"""
    fins_enabled: bool = True
    """False: hold the fins neutral (the start-up speed loop)"""
    schedule_speed_m_s: float = 1.5
    """forward speed at which the fin gains q, r are the values above (m/s); elsewhere x (this / u)^2"""
    schedule_min_speed_m_s: float = 0.5
    """the fin gains stop growing below this forward speed (m/s): at most (schedule / min)^2 times the above"""

    def __post_init__(self) -> None:
        if self.dt_s <= 0:
            raise ValueError("dt_s must be > 0")
        if not 0 < self.schedule_min_speed_m_s <= self.schedule_speed_m_s:
            raise ValueError("need 0 < schedule_min_speed_m_s <= schedule_speed_m_s")
        if self.derivative_tau_s < 0:
            raise ValueError("derivative_tau_s must be >= 0")
        for name in ("u", "q", "r"):
            g: PidGains = getattr(self, name)
            if min(g.kp, g.ki, g.kd) < 0 or not all(np.isfinite([g.kp, g.ki, g.kd])):
                raise ValueError(f"{name}: PID gains must be finite and >= 0")


class Pid:
    """The three-loop PID behind the :class:`~autopilot.control.base.Controller` interface."""

    def __init__(self, settings: PidSettings, limits: Limits, mode: Mode = Mode.PID) -> None:
        self.settings, self.limits, self.mode = settings, limits, mode
        g = [settings.u, settings.q, settings.r]
        # Gains in plant input order [stern, rudder, thrust].
        self._kp = np.array([g[i].kp for i in _LOOP_OF_INPUT])
        self._ki = np.array([g[i].ki for i in _LOOP_OF_INPUT])
        self._kd = np.array([g[i].kd for i in _LOOP_OF_INPUT])
        self._fin = np.array([True, True, False])  # the loops whose gains follow (schedule_speed / u)^2
        self._iterm = np.zeros(3)
        # The integral term is kept within the actuator range (in each loop's own sign), so that a bumpless
        # start with a large proportional term cannot leave the integrator far outside it.
        lo, hi = np.asarray(limits.u_min) * _SIGN, np.asarray(limits.u_max) * _SIGN
        self._i_lo, self._i_hi = np.minimum(lo, hi), np.maximum(lo, hi)
        self._dfilt = np.zeros(3)
        self._y_last = np.zeros(3)
        self._u_last = np.zeros(3)
        self._fresh = True

    def reset(self, u_prev: Array) -> None:
        self._u_last = np.array(u_prev, dtype=float)
        self._fresh = True

    def gain_scale(self, u_m_s: float) -> float:
        """(schedule_speed / u)^2 with u held within [schedule_min_speed, inf): the fin loops' gain factor."""
        s = self.settings
        u = max(u_m_s, s.schedule_min_speed_m_s) if np.isfinite(u_m_s) else s.schedule_speed_m_s
        return float((s.schedule_speed_m_s / u) ** 2)

    def step(self, x: Array, ref: Array, disturbance: Disturbance | None = None, preview: Array | None = None) -> Tick:
        """One tick; ``disturbance`` is not used (the integrators take out a constant one), nor ``preview``: a
        standard PID acts on the error now and has no preview of the references to come."""
        s = self.settings
        y = np.array([x[_MEAS[i]] for i in _LOOP_OF_INPUT])
        r = np.array([ref[i] for i in _LOOP_OF_INPUT])
        e = r - y
        scale = np.where(self._fin, self.gain_scale(float(x[U])), 1.0)
        kp, ki, kd = self._kp * scale, self._ki * scale, self._kd * scale
        if self._fresh:
            # Bumpless: start the integral terms where the last applied command already is.
            self._y_last, self._dfilt = y.copy(), np.zeros(3)
            self._iterm = np.where(self._ki > 0, self._u_last * _SIGN - kp * e, 0.0)
            self._clamp_integral()
            self._fresh = False
        a = s.dt_s / (s.derivative_tau_s + s.dt_s)
        self._dfilt += a * ((y - self._y_last) / s.dt_s - self._dfilt)
        self._y_last = y
        raw = _SIGN * (kp * e + self._iterm - kd * self._dfilt)
        if not s.fins_enabled:
            raw[0:2] = 0.0
        u = self.limits.clip(raw, self._u_last)
        # Conditional integration: integrate unless the limited output is pinned in the error's direction.
        pinned = (u != raw) & (np.sign(raw - u) == np.sign(_SIGN * e))
        self._iterm += np.where(pinned, 0.0, ki * e * s.dt_s)
        self._clamp_integral()
        self._u_last = u
        return Tick(u=u, mode=self.mode)

    def _clamp_integral(self) -> None:
        self._iterm = np.where(self._ki > 0, np.clip(self._iterm, self._i_lo, self._i_hi), 0.0)
