"""The ground station's share of the loop: a bounded budget of wall time per step period for reading, decoding
and answering GCS input, in small slices with the vehicle link served between them; under a sustained flood what
the budget cannot take is dropped undecoded and counted, so that no input stream delays the control step or
queues stale commands."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

from messages.mav import Message

GCS_WINDOW_S = 0.01
"""The budget is refilled every this long (wall clock): one step period of the 100 Hz loop."""
GCS_BUDGET_S = 0.0005
"""Wall time per window for GCS input (read, decode, verify, answer): a fifth of the step period. A ground
station at human speed needs well under a tenth of it; the floods of scripts/floods.py fit on an idle core."""
GCS_SLICE_READS = 4
"""Datagrams read and answered between two looks at the vehicle link (each a few tens of µs)."""
GCS_FLOOD_WINDOWS = 10
"""Input is dropped only once this many windows in a row ran out of budget with input waiting (a sustained
flood, 0.1 s): a short burst behind one slow answer waits for the next window instead."""
GCS_DROP_READS = 2000
"""At most this many datagrams dropped undecoded per loop pass once the window's budget is spent."""
LOCKSTEP_READS_PER_PASS = 32
"""Lockstep: GCS datagrams read per loop pass, all answered before the vehicle link is looked at again. The
vehicle waits for the autopilot there (no deadline to protect), and input is never interleaved with a sensor
step by the wall clock or dropped, so that a run is the same byte for byte however the machine is loaded."""


class GcsInput(Protocol):
    """What the intake needs of a GCS connection (messages.mav.Connection)."""

    def poll_budget(self, max_reads: int) -> tuple[list[Message], bool]: ...

    def discard(self, max_reads: int) -> int: ...


@dataclass
class IntakeCounts:
    budget_hits: int = 0
    """Windows whose budget ran out with input still waiting."""
    dropped: int = 0
    """Datagrams dropped undecoded (the budget was spent): a flood, or a loop starved of CPU."""


class GcsIntake:
    """Serves a GCS connection within GCS_BUDGET_S of wall time per GCS_WINDOW_S. `serve()` is called once per
    loop pass, after the vehicle link was served; `vehicle_first()` is called between slices and serves a sensor
    step that arrived meanwhile before any more GCS input."""

    def __init__(
        self,
        conn: GcsInput,
        handle: Callable[[Message], None],
        vehicle_first: Callable[[], None],
        clock: Callable[[], float],
        budget_s: float = GCS_BUDGET_S,
        lockstep: bool = False,
    ) -> None:
        self.conn, self.handle, self.vehicle_first, self.clock = conn, handle, vehicle_first, clock
        self.budget_s = budget_s
        self.lockstep = lockstep
        self.count = IntakeCounts()
        self._window = -GCS_WINDOW_S
        self._spent = 0.0
        self._hit = False
        self._streak = 0

    @property
    def over_budget(self) -> bool:
        """This window's budget ran out with input still waiting (it waits for the next window): the loop should
        not wake for GCS input until then."""
        return self._hit

    def serve(self) -> int:
        """One pass: GCS input until the window's budget is spent or none waits; returns the datagrams dropped.
        Lockstep: up to LOCKSTEP_READS_PER_PASS datagrams, nothing dropped."""
        if self.lockstep:
            msgs, more = self.conn.poll_budget(LOCKSTEP_READS_PER_PASS)
            self._answer(msgs)
            self.count.budget_hits += more
            return 0
        start = self.clock()
        if start - self._window >= GCS_WINDOW_S:
            self._streak = self._streak + 1 if self._hit else 0
            self._window, self._spent, self._hit = start, 0.0, False
        more = True
        while more and self._spent < self.budget_s:
            msgs, more = self.conn.poll_budget(GCS_SLICE_READS)
            self._answer(msgs)
            now = self.clock()
            self._spent += now - start
            start = now
            if more:
                self.vehicle_first()  # its own time is not the GCS's: the clock restarts after it
                start = self.clock()
        if not more:
            return 0
        self.count.budget_hits += not self._hit
        self._hit = True
        if self._streak < GCS_FLOOD_WINDOWS:
            return 0  # it waits for the next window
        dropped = self.conn.discard(GCS_DROP_READS)
        self.count.dropped += dropped
        return dropped

    def _answer(self, msgs: Sequence[Message]) -> None:
        for m in msgs:
            self.handle(m)
