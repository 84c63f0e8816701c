"""Run one of pymavlink's tools with the REMUS dialect, so that REMUS_* messages decode like standard ones:

    python -m messages.with_dialect mavlogdump.py --types REMUS_MPC_STATUS runs/paper/lpv-mpc/telemetry.tlog
    python -m messages.with_dialect mavlogdump.py --format csv --types ATTITUDE,REMUS_MPC_STATUS telemetry.tlog

pymavlink's tools load a dialect by name from `pymavlink.dialects.v20` (`--dialect NAME`); the generated module
(messages/generated/remus.py) is registered there under the name `remus` for this process only (nothing is
copied into the installed pymavlink), MAVLINK20 is set, and `--dialect remus` is added unless given. The tool
is looked up beside this Python (the venv's bin/) or on PATH.
"""

from __future__ import annotations

import os
import runpy
import shutil
import sys
from pathlib import Path


def tool_path(name: str) -> Path:
    """Where pymavlink's script `name` is installed (FileNotFoundError if nowhere)."""
    here = Path(sys.executable).parent / name
    found = here if here.exists() else shutil.which(name)
    if found is None:
        raise FileNotFoundError(f"pymavlink tool {name!r} not found beside {sys.executable} or on PATH")
    return Path(found)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if not args:
        print(__doc__, file=sys.stderr)
        return 2
    os.environ["MAVLINK20"] = "1"
    import pymavlink.dialects.v20 as dialects

    from messages.generated import remus

    sys.modules["pymavlink.dialects.v20.remus"] = remus
    dialects.remus = remus
    rest = (
        args[1:]
        if any(a == "--dialect" or a.startswith("--dialect=") for a in args[1:])
        else ["--dialect", "remus", *args[1:]]
    )
    path = tool_path(args[0])
    sys.argv = [str(path), *rest]
    runpy.run_path(str(path), run_name="__main__")
    return 0


if __name__ == "__main__":
    sys.exit(main())
