"""filterpy's ExtendedKalmanFilter, imported with `filterpy.stats` and `filterpy.discrete_bayes` loaded lazily (so
without scipy.stats and scipy.ndimage).

`import filterpy` imports every filterpy subpackage: `filterpy.stats` imports scipy.stats (~45 MB of the
autopilot's memory and over a second of its start, issue 16) for one function the EKF module takes from it
(`logpdf`, read only by the EKF's `log_likelihood` property, which the autopilot never reads), and
`filterpy.discrete_bayes` imports scipy.ndimage (~5 MB, ~0.9 s at start under load) for filters the autopilot
does not use. While filterpy is imported here, those two are stand-in modules (PEP 562): `logpdf`, and any other
name asked of them, import the real subpackage on first use. The stand-ins leave `sys.modules` right after, so a
later `import filterpy.stats` loads the real package (and rebinds `filterpy.stats`); `ExtendedKalmanFilter` is
filterpy's own class, unchanged. When filterpy is already imported, nothing is stood in.
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import Any

_STATS = "filterpy.stats"
_LAZY = (_STATS, "filterpy.discrete_bayes")


def _real(name: str) -> types.ModuleType:
    if isinstance(sys.modules.get(name), _Lazy):
        del sys.modules[name]
    return importlib.import_module(name)


def _logpdf(*args: Any, **kwargs: Any) -> Any:
    return _real(_STATS).logpdf(*args, **kwargs)


class _Lazy(types.ModuleType):
    """A filterpy subpackage until something uses it: then the real module answers."""

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(_real(self.__name__), name)


class _LazyStats(_Lazy):
    """`filterpy.stats`: its `logpdf` is bound by filterpy's EKF module at import, so it is there already."""

    logpdf = staticmethod(_logpdf)


def _import() -> Any:
    if "filterpy" in sys.modules:
        from filterpy.kalman import ExtendedKalmanFilter

        return ExtendedKalmanFilter
    for name in _LAZY:
        sys.modules[name] = _LazyStats(name) if name == _STATS else _Lazy(name)
    try:
        from filterpy.kalman import ExtendedKalmanFilter
    finally:
        for name in _LAZY:
            if isinstance(sys.modules.get(name), _Lazy):
                del sys.modules[name]
    return ExtendedKalmanFilter


ExtendedKalmanFilter: Any = _import()
