"""Nothing but the NMPC peer imports CasADi (checked in a fresh interpreter)."""

from __future__ import annotations

import subprocess
import sys


def test_nothing_else_imports_casadi() -> None:
    code = (
        "import sys\n"
        "import autopilot.bench, autopilot.control.factory, autopilot.cli, sitl.cli, sitl.runner\n"
        "assert 'casadi' not in sys.modules, 'casadi imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
