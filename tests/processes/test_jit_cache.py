"""The autopilot imports and compiles from a read-only tree (a mount namespace made read-only)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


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
