"""Busy polling and CPU pinning as the programs see them: refused in real time or without spinning, and the
main thread alone on its CPU with earlier threads on the others."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from autopilot import cli as autopilot_cli


def test_spinning_is_off_by_default_and_refused_in_real_time() -> None:
    assert autopilot_cli.build_parser().parse_args([]).spin_us == 0
    assert "busy-poll the vehicle link" in autopilot_cli.build_parser().format_help()
    for module in ("autopilot.cli", "sitl.vehicle_sim"):
        res = subprocess.run(
            [sys.executable, "-m", module, "--realtime", "--spin-us", "500"],
            capture_output=True,
            timeout=60,
            check=False,
        )
        assert res.returncode == 2 and b"lockstep runs only" in res.stderr


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--spin-cpu", "0"], b"needs --spin-us"),
        (["--spin-us", "500", "--spin-cpu", "4096"], b"not a CPU this process may use"),
    ],
)
def test_spin_cpu_is_refused_without_spinning_or_on_a_cpu_not_allowed(extra: list[str], message: bytes) -> None:
    for module in ("autopilot.cli", "sitl.vehicle_sim"):
        res = subprocess.run([sys.executable, "-m", module, *extra], capture_output=True, timeout=60, check=False)
        assert res.returncode == 2 and message in res.stderr, res.stderr


_PLACEMENT = """
import json, os, threading
from autopilot.spin import SpinCpu
allowed = os.sched_getaffinity(0)
spin = SpinCpu(min(allowed))
spin.before_links()
seen = {}
ready, done = threading.Event(), threading.Event()
def worker():  # a thread a link would start (zenoh's runtime)
    ready.set(); done.wait(5); seen["worker"] = sorted(os.sched_getaffinity(0))
t = threading.Thread(target=worker); t.start(); ready.wait(5)
spin.after_links()
seen["main"] = sorted(os.sched_getaffinity(0))
done.set(); t.join()
print(json.dumps([seen["main"], seen["worker"], sorted(allowed)]))
"""


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs")
def test_spin_cpu_puts_the_main_thread_alone_on_its_cpu_and_earlier_threads_on_the_others() -> None:
    res = subprocess.run([sys.executable, "-c", _PLACEMENT], capture_output=True, text=True, timeout=60, check=True)
    main, worker, allowed = json.loads(res.stdout)
    assert main == [allowed[0]]
    assert worker == allowed[1:]
