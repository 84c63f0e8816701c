"""A read-only install (no writable numba cache) still starts: kernels compile in memory, with a warning."""

from __future__ import annotations

from pathlib import Path

import numba
import pytest
from numba.core.caching import CacheImpl
from numba.core.dispatcher import Dispatcher

from autopilot.jit_cache import cache_writable, ensure_jit_cache

REPO = Path(__file__).resolve().parents[1]


def test_no_writable_locator_compiles_in_memory(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(Dispatcher, "enable_caching", Dispatcher.enable_caching)  # restored after the test
    monkeypatch.setattr(CacheImpl, "_locator_classes", [])
    assert not cache_writable()
    with pytest.warns(RuntimeWarning, match="compiling in memory"):
        assert ensure_jit_cache() is not None

    @numba.njit(cache=True)
    def twice(x: float) -> float:
        return 2.0 * x

    assert twice(2.0) == 4.0


def test_writable_cache_is_kept() -> None:
    assert cache_writable() and ensure_jit_cache() is None
