"""The EKF's measurement channels (autopilot.estimation.ekf): each sensor selects a contiguous slice of the filter
state (constant H) with its own R and chi-square gate; the channels of one instant are stacked into one update.
Holds the two small numba kernels of the update path (per-channel NIS, the finite-checked covariance trace)."""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from autopilot.estimation.ekf_settings import NA

Array = NDArray[np.float64]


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
    resets: int = 0
    """Times the channel's states were reset to its measurement after a run of rejections (EkfSettings.reset_streak)."""
    last_nis: float = math.nan
    """NIS of the last finite measurement, accepted or not (dimensionless)."""


def angle_residual(z: Array, hx: Array) -> Array:
    """z - h(x) with every component wrapped to [-pi, pi] (filterpy ``residual``)."""
    d = z - hx
    return np.asarray((d + np.pi) % (2.0 * np.pi) - np.pi, dtype=np.float64)


@dataclass(frozen=True)
class Channel:
    """A measurement that selects the contiguous state slice [first, first + dim): H is constant. Applied
    through `Stacked`, alone or with the other channels of the same instant."""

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
def block_nis(S: Array, y: Array, bounds: NDArray[np.int64], out: Array) -> None:  # pragma: no cover (numba)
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
def trace_if_finite(x: Array, P: Array, skip: NDArray[np.int64]) -> float:  # pragma: no cover (numba)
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
class Stacked:
    """Several channels as one measurement: H and R stacked block by block, each channel keeping its rows."""

    channels: tuple[Channel, ...]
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
    def of(cls, channels: tuple[Channel, ...]) -> Stacked:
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
            if ch.residual is angle_residual:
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
