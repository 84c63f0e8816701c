"""numba's on-disk cache, or in-memory compilation when no cache directory is writable (a read-only container).

numba refuses to decorate a `cache=True` kernel when none of its cache locations (NUMBA_CACHE_DIR, the
package's __pycache__, the user-wide cache) is writable: "cannot cache function". `ensure_jit_cache` runs when
the `autopilot` package is imported, before any kernel module, asks numba's own locators whether one of them
can write, and if none can, makes caching a no-op: the kernels then compile in memory at every start (seconds,
not a crash) and a RuntimeWarning says so.
"""

from __future__ import annotations

import inspect
import warnings
from typing import Any


def _probe() -> None:  # pragma: no cover - never called: its file is what the locators are asked about
    pass


def cache_writable() -> bool:
    """True when one of numba's cache locators can write a cache for a kernel of this package."""
    from numba.core.caching import CacheImpl

    source = inspect.getfile(_probe)
    locators: list[Any] = list(CacheImpl._locator_classes)
    for locator in locators:
        try:
            if locator.from_function(_probe, source) is not None:
                return True
        except OSError:
            continue
    return False


def ensure_jit_cache() -> str | None:
    """Keep numba's cache if it can be written; else compile in memory. Returns the warning given, if any."""
    if cache_writable():
        return None
    from numba.core.dispatcher import Dispatcher

    # cache=True kernels then keep the NullCache every dispatcher starts with: compiled in memory.
    setattr(Dispatcher, "enable_caching", lambda self: None)  # noqa: B010 (a method replaced on purpose)
    text = "numba cache not writable (NUMBA_CACHE_DIR, package __pycache__, user cache): compiling in memory"
    warnings.warn(text, RuntimeWarning, stacklevel=2)
    return text
