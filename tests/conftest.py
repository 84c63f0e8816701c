"""Shared test settings."""

from __future__ import annotations

import os

from hypothesis import settings

# Processes the tests start get one BLAS thread, as the deployment's units and run_processes give them.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

# Timing is never asserted in tests (benchmarks measure it); numba compiles on first call.
settings.register_profile("project", deadline=None)
settings.load_profile("project")
