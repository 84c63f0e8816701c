"""Where a busy-polling process runs (--spin-cpu N): its polling thread alone on CPU N, its other threads off it.

A lockstep exchange on one host is a ping-pong: while one process works, the other busy-polls (--spin-us) on a
core of its own. A Zenoh session adds runtime threads that receive and send every frame; on the spinner's core
they wait for it to yield, and each frame pays for the switch. With `--spin-cpu N` the process first moves
itself to every allowed CPU but N, so the threads zenoh starts when the link opens live there (on the core of
the peer, which is idle in its turn: it spins and yields), then moves its main thread alone to N. A MAVLink
link has no such threads; the main thread simply runs on N. (Checked in a Zenoh run of sitl run: every zenoh
thread of both processes on the other CPU, each main thread alone on its own.)
"""

from __future__ import annotations

import argparse
import os

SPIN_IDLE_S = 0.5
"""--spin-us busy-polls only while a peer frame arrived within this wall time (a stopped peer costs no core)."""


class SpinCpuError(ValueError):
    """--spin-cpu cannot be honoured here (CPU not allowed, or a single CPU)."""


class SpinCpu:
    """Call `before_links()` before any link opens and `after_links()` once they are open (same thread)."""

    def __init__(self, cpu: int) -> None:
        allowed = os.sched_getaffinity(0)
        if cpu not in allowed:
            raise SpinCpuError(f"--spin-cpu {cpu}: not a CPU this process may use (allowed: {sorted(allowed)})")
        if len(allowed) < 2:
            raise SpinCpuError(f"--spin-cpu {cpu}: needs two CPUs, this process may use only {sorted(allowed)}")
        self.cpu = cpu
        self.others = allowed - {cpu}

    def before_links(self) -> None:
        """The calling thread, and so every thread started from it (or from those) from now on, off the polling
        CPU. Threads that already exist keep their affinity (start BLAS pools with one thread: sitl run does)."""
        os.sched_setaffinity(0, self.others)

    def after_links(self) -> None:
        """The calling (polling) thread alone onto the polling CPU; threads started before stay off it. Raises
        SpinCpuError if the CPU was taken away meanwhile (e.g. by taskset or a cgroup change)."""
        try:
            os.sched_setaffinity(0, {self.cpu})  # Linux: pid 0 is the calling thread only
        except OSError as exc:
            raise SpinCpuError(f"--spin-cpu {self.cpu}: cannot run there any more ({exc.strerror})") from exc


def spin_cpu_option(parser: argparse.ArgumentParser, cpu: int | None, spin_us: int) -> SpinCpu | None:
    """--spin-cpu as given with --spin-us: None when not given; a parser error (exit 2) when it cannot be
    honoured or comes without busy polling."""
    if cpu is None:
        return None
    if not spin_us:
        parser.error("--spin-cpu places a busy-polling thread: it needs --spin-us")
    try:
        return SpinCpu(cpu)
    except SpinCpuError as exc:
        parser.error(str(exc))


def add_spin_arguments(parser: argparse.ArgumentParser, spin_help: str, cpu_help: str) -> None:
    """--spin-us N (busy-poll the link up to N us, default 0 = never) and --spin-cpu C (with it: where), as both
    lockstep peers take them; each shell says in its help what polling means for it."""
    parser.add_argument("--spin-us", type=non_negative_int, default=0, metavar="N", help=spin_help)
    parser.add_argument("--spin-cpu", type=non_negative_int, default=None, metavar="C", help=cpu_help)


def non_negative_int(text: str) -> int:
    """argparse type: a whole number >= 0 (also used by `sitl vehicle`)."""
    try:
        n = int(text)
    except ValueError:
        n = -1
    if n < 0:
        raise argparse.ArgumentTypeError(f"want a whole number >= 0, got {text!r}")
    return n
