"""filterpy's ExtendedKalmanFilter, imported with `filterpy.stats` loaded lazily (so without scipy.stats).

`import filterpy` imports every filterpy subpackage, `filterpy.stats` among them, and that imports scipy.stats:
~45 MB of the autopilot's memory and over a second of its start (issue 16), for one function the EKF module
takes from it (`logpdf`, read only by the EKF's `log_likelihood` property, which the autopilot never reads).
While filterpy is imported here, `filterpy.stats` is a stand-in module (PEP 562): its `logpdf` and any other name
asked of it import the real `filterpy.stats` on first use. The stand-in leaves `sys.modules` right after, so
a later `import filterpy.stats` loads the real package (and rebinds `filterpy.stats`); `ExtendedKalmanFilter`
is filterpy's own class, unchanged. When filterpy is already imported, nothing is stood in.
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import Any

_STATS = "filterpy.stats"


def _real_stats() -> types.ModuleType:
    stand_in = sys.modules.get(_STATS)
    if isinstance(stand_in, _LazyStats):
        del sys.modules[_STATS]
    return importlib.import_module(_STATS)


def _logpdf(*args: Any, **kwargs: Any) -> Any:
    return _real_stats().logpdf(*args, **kwargs)


class _LazyStats(types.ModuleType):
    """`filterpy.stats` until something uses it: then the real module answers."""

    logpdf = staticmethod(_logpdf)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(_real_stats(), name)


def _import() -> Any:
    if "filterpy" in sys.modules:
        from filterpy.kalman import ExtendedKalmanFilter

        return ExtendedKalmanFilter
    sys.modules[_STATS] = _LazyStats(_STATS)
    try:
        from filterpy.kalman import ExtendedKalmanFilter
    finally:
        if isinstance(sys.modules.get(_STATS), _LazyStats):
            del sys.modules[_STATS]
    return ExtendedKalmanFilter


ExtendedKalmanFilter: Any = _import()
