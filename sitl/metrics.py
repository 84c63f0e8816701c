"""Closed-loop metrics with the stable metrics.json schema (docs/running.md "metrics.json")."""

from __future__ import annotations

from typing import Any

import numpy as np

from autopilot.control.base import Limits, Status
from sitl.log import RunLog

# Commands cross the MAVLink link as float32: a command on a limit can come back up to ~3e-8 beyond it.
# A violation is anything beyond float32 resolution of the limit (1e-6 absolute, plus 1e-6 relative).
_CONSTRAINT_TOL = 1e-6


def compute_metrics(log: RunLog, limits: Limits, controller: str, scenario: str) -> dict[str, Any]:
    t, dt = log.t, log.dt_s
    y = log.states[:, [0, 4, 5]]
    e = log.refs - y
    channels = {
        name: {
            "rmse": float(np.sqrt(np.mean(e[:, i] ** 2))),
            "iae": float(np.sum(np.abs(e[:, i])) * dt),
            "max_abs": float(np.max(np.abs(e[:, i]))),
        }
        for i, name in enumerate(("u", "q", "r"))
    }
    u = log.inputs
    du = np.diff(np.vstack([log.u_initial[None, :], u]), axis=0)
    lo, hi, dmax = np.array(limits.u_min), np.array(limits.u_max), np.array(limits.du_max)
    bad = (
        np.any(np.abs(du) > dmax * (1 + _CONSTRAINT_TOL) + _CONSTRAINT_TOL, axis=1)
        | np.any(u < lo - _CONSTRAINT_TOL * (1 + np.abs(lo)), axis=1)
        | np.any(u > hi + _CONSTRAINT_TOL * (1 + np.abs(hi)), axis=1)
        | ~np.all(np.isfinite(u), axis=1)
    )
    actual0 = log.u_initial if log.actual_initial is None else log.actual_initial
    timed = log.tick_us[np.isfinite(log.tick_us)]
    tick_us = timed if timed.size else np.zeros(1)
    status = log.status
    return {
        "controller": controller,
        "scenario": scenario,
        "duration_s": float(t[-1] - t[0] + dt) if len(t) else 0.0,
        "channels": channels,
        "effort": _effort(log.actual, actual0, lo, hi),
        "effort_commanded": _effort(u, log.u_initial, lo, hi),
        "constraints": {"violations": int(np.sum(bad))},
        "solver": {
            "p50_us": float(np.percentile(tick_us, 50)),
            "p99_us": float(np.percentile(tick_us, 99)),
            "max_us": float(np.max(tick_us)),
            "failures": int(np.sum((status == Status.FAILED) | (status == Status.INACCURATE))),
            "fallbacks": int(np.sum(log.fallback)),
        },
    }


def _effort(u: np.ndarray, u0: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> dict[str, list[float]]:
    """Travel sum |du| from u0, sum u^2, and the fraction of ticks on a limit, per input [stern, rudder, thrust]."""
    du = np.diff(np.vstack([u0[None, :], u]), axis=0)
    sat = (u <= lo + 1e-9) | (u >= hi - 1e-9)
    return {
        "sum_abs_du": [float(v) for v in np.sum(np.abs(du), axis=0)],
        "sum_sq_u": [float(v) for v in np.sum(u**2, axis=0)],
        "saturated_fraction": [float(v) for v in np.mean(sat, axis=0)],
    }
