"""SIGTERM and SIGINT as a stop request the process shells poll, robust to threads started by libraries.

Python runs a signal handler in the main thread once the C-level handler has flagged the signal. With a zenoh
session open, processes were seen (rarely, under heavy load) to ignore that SIGTERM and every later SIGTERM
and SIGINT: the disposition was still Python's, but the handler never ran. So `StopSignals` also blocks
both signals in the calling (main) thread, which every thread started afterwards (zenoh's runtime, its
callback threads) inherits; a blocked signal stays pending for the process and the poll takes it with
sigtimedwait(0). Threads that existed before (OpenBLAS's workers, unless OPENBLAS_NUM_THREADS=1) may still
receive it; for them the ordinary handler stays installed.
"""

from __future__ import annotations

import gc
import signal
from types import FrameType

STOP_SIGNALS = frozenset({signal.SIGTERM, signal.SIGINT})


class StopSignals:
    """Call it to ask whether SIGTERM or SIGINT arrived. Create it in the main thread, before opening links."""

    def __init__(self) -> None:
        self.signal: int | None = None
        for sig in STOP_SIGNALS:
            signal.signal(sig, self._on_signal)
        signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)

    def _on_signal(self, sig: int, _frame: FrameType | None) -> None:
        self.signal = sig

    def __call__(self) -> bool:
        if self.signal is None:
            info = signal.sigtimedwait(STOP_SIGNALS, 0)
            if info is not None:
                self.signal = info.si_signo
        return self.signal is not None


def exit_code(code: int) -> int:
    """`code`, after freezing the heap: for a process's entry point, once its main has returned (links and logs
    closed). The interpreter's last garbage collection at exit then skips every object alive now. With numba,
    scipy and numpy loaded that collection took ~0.2 s here, and a lockstep run waits for the SITL's exit; the
    objects left are reclaimed with the process (reference cycles among them are not finalized). Not for
    in-process callers of a main(): a test process would keep those objects."""
    gc.freeze()
    return code
