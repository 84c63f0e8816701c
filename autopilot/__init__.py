"""The REMUS 100 LPV-MPC autopilot."""

from autopilot.jit_cache import ensure_jit_cache as _ensure_jit_cache

_ensure_jit_cache()  # before any compiled kernel is decorated: a read-only install must still start
