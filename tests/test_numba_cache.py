"""numba's on-disk cache of a compiled function is invalidated only when the function's own file changes, yet it
holds the machine code of every kernel it calls, also those of other files. A module whose cached kernels call
into other files therefore keeps a revision constant (bumped by hand) and, next to it, the hash of those files'
source: this test finds the callees of every cached kernel and fails, saying what to write, when the hash is
stale, that is when a callee changed and the bump was forgotten (editing the hash changes the caller's file, so
numba recompiles it)."""

from __future__ import annotations

import hashlib
import importlib
import inspect
import pkgutil
import types
from pathlib import Path
from typing import Any

from numba.core.registry import CPUDispatcher

import autopilot

ROOT = Path(autopilot.__file__).resolve().parent.parent


def _modules() -> list[types.ModuleType]:
    names = [m.name for m in pkgutil.walk_packages(autopilot.__path__, "autopilot.")]
    out = []
    for name in names:
        try:
            out.append(importlib.import_module(name))
        except ImportError:  # an optional extra (casadi for the NMPC peer) not installed
            continue
    return out


def _python_function(obj: Any) -> types.FunctionType | None:
    if isinstance(obj, CPUDispatcher):
        return obj.py_func  # type: ignore[no-any-return]
    return obj if isinstance(obj, types.FunctionType) else None


def _codes(code: types.CodeType) -> list[types.CodeType]:
    return [code, *(c for k in code.co_consts if isinstance(k, types.CodeType) for c in _codes(k))]


def callee_files(kernel: CPUDispatcher) -> set[Path]:
    """The files of every function `kernel` compiles in (what its code names, transitively), but its own."""
    own = Path(inspect.getfile(kernel.py_func)).resolve()
    seen: set[types.FunctionType] = set()
    todo = [kernel.py_func]
    files: set[Path] = set()
    while todo:
        fn = todo.pop()
        if fn in seen:
            continue
        seen.add(fn)
        names = {n for c in _codes(fn.__code__) for n in c.co_names}
        for name in names:
            callee = _python_function(fn.__globals__.get(name))
            if callee is None or not callee.__module__.startswith("autopilot."):
                continue
            files.add(Path(inspect.getfile(callee)).resolve())
            todo.append(callee)
    return files - {own}


def sources_hash(files: set[Path]) -> str:
    h = hashlib.sha256()
    for f in sorted(files):
        h.update(str(f.relative_to(ROOT)).encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def cached_kernels(module: types.ModuleType) -> list[CPUDispatcher]:
    return [
        v
        for v in vars(module).values()
        if isinstance(v, CPUDispatcher)
        and v.py_func.__module__ == module.__name__
        and v._cache.__class__.__name__ != "NullCache"
    ]


def test_every_cached_kernel_calling_another_file_has_its_callees_hash_up_to_date() -> None:
    checked = []
    for module in _modules():
        files = set().union(*(callee_files(k) for k in cached_kernels(module)))
        if not files:
            continue
        names = [n for n in vars(module) if n.endswith("_SOURCES") and n[:-8] + "_REVISION" in vars(module)]
        listed = ", ".join(str(f.relative_to(ROOT)) for f in sorted(files))
        want = sources_hash(files)
        assert len(names) == 1, (
            f"{module.__name__}: its cached kernels compile in {listed}; give it a _X_REVISION and, next to it, "
            f"_X_SOURCES = {want!r}"
        )
        rev = names[0][:-8] + "_REVISION"
        assert getattr(module, names[0]) == want, (
            f"{module.__name__}: {listed} changed since {rev} was last bumped: numba's cache would keep the old "
            f"machine code. Bump {rev} and set {names[0]} = {want!r}"
        )
        checked.append(module.__name__)
    assert "autopilot.control.tick" in checked and "autopilot.control.riccati" in checked


def test_the_callees_of_the_fused_tick_are_found() -> None:
    from autopilot.control import tick

    files = {str(f.relative_to(ROOT)) for f in callee_files(tick.compiled_tick)}
    assert {"autopilot/model/lpv.py", "autopilot/control/condense.py", "autopilot/control/gi.py"} <= files
    assert "autopilot/model/forces.py" in files  # through lpv's kernels: transitive
