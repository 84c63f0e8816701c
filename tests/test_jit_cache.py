"""A read-only install (no writable numba cache) still starts: kernels compile in memory, with a warning."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numba
import pytest
from numba.core.caching import CacheImpl
from numba.core.dispatcher import Dispatcher

from autopilot.jit_cache import cache_writable, ensure_jit_cache

REPO = Path(__file__).resolve().parent.parent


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


@pytest.mark.skipif(os.geteuid() != 0 or shutil.which("unshare") is None, reason="needs root and unshare -m")
def test_autopilot_imports_from_a_read_only_tree(tmp_path: Path) -> None:
    # The whole checkout (package __pycache__ included) read-only in a private mount namespace, no cache dir.
    script = (
        f"mount --bind -o ro {REPO} {REPO} && NUMBA_CACHE_DIR={REPO}/no-such-dir HOME={REPO} "
        f"{sys.executable} -W default -c 'import autopilot.control.factory, autopilot.estimation.ekf; print(\"ok\")'"
    )
    probe = subprocess.run(["unshare", "-m", "true"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip("unshare -m not permitted here")
    r = subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "ok" and "compiling in memory" in r.stderr
