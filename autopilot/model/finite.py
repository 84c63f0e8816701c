"""The one finiteness check of an array, shared by the controllers and the estimator (the model is what both
may import)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray


def all_finite(a: NDArray[np.float64]) -> bool:
    """No NaN or infinity in a: one sum for the common case, the element test only when the sum is not finite
    (a sum of finite values can overflow)."""
    return math.isfinite(float(a.sum())) or bool(np.isfinite(a).all())
