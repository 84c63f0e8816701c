"""Shared test settings."""

from __future__ import annotations

from hypothesis import settings

# Timing is never asserted in tests (benchmarks measure it); numba compiles on first call.
settings.register_profile("project", deadline=None)
settings.load_profile("project")
