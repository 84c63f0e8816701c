"""The dependency directions of the packages, read from the source (every import statement, lazy ones included):
model <- control <- manager <- the shells; estimation beside control, without the QP solvers; the autopilot never
imports the simulator; the simulator uses no autopilot process module; pymavlink only inside messages/; no test
double in a product package."""

from __future__ import annotations

import ast
import re
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PRODUCT = ("autopilot", "sitl", "messages")

# What each autopilot package may import from the autopilot (besides itself and the leaf helpers, is_leaf); the
# shell modules (app, cli, bench, replay, ...) may import any of them.
ALLOWED: dict[str, set[str]] = {
    "autopilot.model": set(),
    "autopilot.control": {"autopilot.model"},
    "autopilot.estimation": {"autopilot.model"},
    "autopilot.manager": {"autopilot.model", "autopilot.control", "autopilot.estimation"},
    "autopilot.gcs": {"autopilot.model", "autopilot.control", "autopilot.estimation", "autopilot.manager"},
    "autopilot.links": set(),
}
# Modules of the autopilot process the simulator must not load (it may use the pure model and controllers for
# its in-process runs, the links and the small process helpers: cliargs, shutdown, spin, runlog).
PROCESS_MODULES = (
    "autopilot.app",
    "autopilot.cli",
    "autopilot.manager",
    "autopilot.gcs",
    "autopilot.estimation",
    "autopilot.watchdog",
    "autopilot.bench",
    "autopilot.bench_peers",
    "autopilot.replay",
)
TEST_DOUBLE = re.compile(r"(Fake|Mock|Stub|Dummy|Failing|Slow|Loopback)[A-Z]\w*|\w*(Fuzzer|Relay)")


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@cache
def sources() -> dict[str, Path]:
    """Every product module (the generated dialect aside) by its dotted name."""
    out = {}
    for pkg in PRODUCT:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            if "generated" not in path.parts:
                out[module_name(path)] = path
    return out


@cache
def imports(module: str) -> frozenset[str]:
    """Every module named by an import statement of `module`, anywhere in the file (`from a import b` names a,
    and a.b too when that is a product module)."""
    names: set[str] = set()
    tree = ast.parse(sources()[module].read_text(), str(sources()[module]))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module is not None and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names if f"{node.module}.{a.name}" in sources())
    return frozenset(names)


def within(name: str, package: str) -> bool:
    return name == package or name.startswith(package + ".")


def is_leaf(module: str) -> bool:
    """A small helper every layer may use (autopilot.textfile, autopilot.jit_cache): a module of the autopilot
    that imports nothing from it."""
    return module in sources() and not any(within(n, "autopilot") for n in imports(module))


def closure(module: str) -> set[str]:
    """`module` and every product module it imports, transitively."""
    seen, todo = set(), [module]
    while todo:
        m = todo.pop()
        if m in seen or m not in sources():
            continue
        seen.add(m)
        todo.extend(imports(m))
    return seen


def test_each_autopilot_package_imports_only_the_packages_below_it() -> None:
    wrong = []
    for package, allowed in ALLOWED.items():
        for module in sources():
            if not within(module, package):
                continue
            for name in imports(module):
                inside = within(name, "autopilot") and name != "autopilot" and not within(name, package)
                if inside and not any(within(name, a) for a in allowed) and not is_leaf(name):
                    wrong.append(f"{module} imports {name}")
    assert wrong == []


def test_the_model_imports_nothing_from_the_controllers() -> None:
    model = [m for m in sources() if within(m, "autopilot.model")]
    assert model and not any(within(n, "autopilot.control") for m in model for n in imports(m))


def test_the_parameter_table_builds_no_controller() -> None:
    """The rebuild and the MPC check are injected (autopilot.control.factory.params_check by the shell)."""
    assert not any(within(n, "autopilot.control.factory") for n in imports("autopilot.manager.params"))


def test_the_estimator_does_not_pull_the_qp_solvers() -> None:
    for module in (m for m in sources() if within(m, "autopilot.estimation")):
        pulled = {n for m in closure(module) for n in imports(m) if n.split(".")[0] in ("osqp", "daqp")}
        assert pulled == set(), f"{module} pulls {pulled} through {sorted(closure(module))}"


def test_the_autopilot_never_imports_the_simulator() -> None:
    for module in (m for m in sources() if within(m, "autopilot")):
        assert not any(within(n, "sitl") for n in imports(module)), module


def test_the_simulator_uses_no_autopilot_process_module() -> None:
    for module in (m for m in sources() if within(m, "sitl")):
        used = [n for n in imports(module) if any(within(n, p) for p in PROCESS_MODULES)]
        assert used == [], f"{module} imports {used}"


def test_pymavlink_is_imported_only_inside_messages() -> None:
    for module in (m for m in sources() if not within(m, "messages")):
        assert not any(within(n, "pymavlink") for n in imports(module)), module


def test_messages_import_nothing_from_the_processes() -> None:
    for module in (m for m in sources() if within(m, "messages")):
        assert not any(within(n, "autopilot") or within(n, "sitl") for n in imports(module)), module


def test_no_test_double_in_a_product_package() -> None:
    for module, path in sources().items():
        assert not any(within(n, "tests") for n in imports(module)), module
        classes = [n.name for n in ast.walk(ast.parse(path.read_text())) if isinstance(n, ast.ClassDef)]
        assert [c for c in classes if TEST_DOUBLE.fullmatch(c)] == [], module
