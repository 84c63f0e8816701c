"""The loop comes first, socket-free: the ground station's budget per step period (autopilot.gcs.intake), the
wall-clock stall detector (autopilot.watchdog) and what the core does after a stall."""

from __future__ import annotations

import numpy as np

from autopilot.estimation.readiness import CONVERGE_WINDOW_S
from autopilot.gcs.intake import (
    GCS_BUDGET_S,
    GCS_FLOOD_WINDOWS,
    GCS_SLICE_READS,
    GCS_WINDOW_S,
    LOCKSTEP_READS_PER_PASS,
    GcsIntake,
)
from autopilot.manager.modes import FlightMode
from autopilot.watchdog import STALL_WALL_S, StallDetector
from messages import mav
from messages.mav import Message
from tests.support.fakes import feed_step, make_core

HANDLE_S = 100e-6
"""What answering one message costs on the fake clock."""
BEAT = mav.message("HEARTBEAT", type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=0, mavlink_version=3)


class Backlog:
    """A GCS connection with `n` datagrams waiting (each one message) and a fake clock."""

    def __init__(self, n: int) -> None:
        self.waiting = n
        self.now = 0.0
        self.discarded = 0

    def poll_budget(self, max_reads: int) -> tuple[list[Message], bool]:
        k = min(max_reads, self.waiting)
        self.waiting -= k
        return [BEAT] * k, k == max_reads

    def discard(self, max_reads: int) -> int:
        k = min(max_reads, self.waiting)
        self.waiting -= k
        self.discarded += k
        return k


def _intake(conn: Backlog, log: list[str], lockstep: bool = False) -> GcsIntake:
    def handle(_m: Message) -> None:
        conn.now += HANDLE_S
        log.append("gcs")

    return GcsIntake(conn, handle, lambda: log.append("vehicle"), lambda: conn.now, lockstep=lockstep)


def test_lockstep_input_is_never_interleaved_with_a_step_nor_dropped_however_long_it_takes() -> None:
    """The vehicle waits for the autopilot in lockstep: a pass answers its share of GCS input before the vehicle
    link is looked at again, whatever the wall clock says, so a run does not depend on the machine's load (the
    budgeted intake made the lockstep byte-identity tests fail)."""
    conn, log = Backlog(5 * LOCKSTEP_READS_PER_PASS), []
    intake = _intake(conn, log, lockstep=True)
    passes = 0
    while conn.waiting:
        assert intake.serve() == 0
        passes += 1
    assert passes == 5 and log == ["gcs"] * (5 * LOCKSTEP_READS_PER_PASS)
    assert conn.discarded == 0 and intake.count.dropped == 0


def test_a_burst_over_the_budget_waits_for_the_next_window() -> None:
    conn, log = Backlog(50), []
    intake = _intake(conn, log)
    assert not intake.over_budget
    assert intake.serve() == 0 and 0 < conn.waiting < 50  # the rest waits: not a sustained flood
    assert intake.over_budget  # the real-time loop then waits for the vehicle link only, not spinning on input
    conn.now += GCS_WINDOW_S
    while conn.waiting:
        assert intake.serve() == 0
        conn.now += GCS_WINDOW_S
    assert log.count("gcs") == 50 and intake.count.dropped == 0


def test_a_flood_gets_its_budget_per_window_and_the_rest_is_dropped_and_counted() -> None:
    conn, log = Backlog(1000), []
    intake = _intake(conn, log)
    for _ in range(GCS_FLOOD_WINDOWS):  # a sustained flood: every window ran out of budget
        conn.waiting = 1000
        assert intake.serve() == 0
        conn.now += GCS_WINDOW_S
    hits = intake.count.budget_hits
    conn.waiting = 1000
    log.clear()
    dropped = intake.serve()
    handled = log.count("gcs")
    assert GCS_BUDGET_S / HANDLE_S <= handled <= GCS_BUDGET_S / HANDLE_S + GCS_SLICE_READS  # one slice at most over
    assert dropped == 1000 - handled and conn.waiting == 0  # nothing stale queues for the next window
    assert intake.count.dropped == dropped and intake.count.budget_hits == hits + 1
    assert log.count("vehicle") >= handled // GCS_SLICE_READS - 1  # the vehicle link looked at between slices
    conn.waiting, conn.now = 1000, conn.now + 0.1 * GCS_WINDOW_S
    log.clear()
    intake.serve()  # the same window: its budget is spent, all dropped
    assert log.count("gcs") == 0 and intake.count.dropped == 2000 - handled and intake.count.budget_hits == hits + 1
    conn.waiting, conn.now = 1000, conn.now + GCS_WINDOW_S
    intake.serve()  # the next window: a fresh budget
    assert log.count("gcs") == handled and intake.count.budget_hits == hits + 2


def test_input_within_the_budget_is_all_answered_and_nothing_dropped() -> None:
    conn, log = Backlog(3), []
    intake = _intake(conn, log)
    assert intake.serve() == 0
    assert log == ["gcs"] * 3 and intake.count.dropped == 0 and intake.count.budget_hits == 0


def test_the_stall_detector_reports_a_pause_longer_than_its_threshold_once() -> None:
    stall = StallDetector()
    assert stall.observe(10.0) is None  # the first pass
    assert stall.observe(10.0 + 0.9 * STALL_WALL_S) is None
    t = 10.0 + 0.9 * STALL_WALL_S
    assert stall.observe(t + 3.0) == 3.0
    assert stall.observe(t + 3.001) is None


def test_after_a_stall_the_core_commands_neutral_until_the_new_estimate_converged() -> None:
    app, gcs, _link = make_core()
    for k in range(150):
        feed_step(app, k)
    core = app.core
    core.stalled(3.0)
    assert core.fs.estimator and core.estimator.needs_init and np.all(core.u_last == 0.0)
    converged_k = None
    for k in range(450, 450 + int(2 * CONVERGE_WINDOW_S / 0.01)):
        feed_step(app, k)
        if converged_k is None and not core.fs.estimator:
            converged_k = k
    assert converged_k is not None and (converged_k - 450) * 0.01 >= CONVERGE_WINDOW_S
    texts = [str(m.text) for m in gcs.sent if mav.msg_type(m) == "STATUSTEXT"]
    assert "failsafe: loop stalled 3.0 s" in texts and "failsafe cleared: estimator healthy" in texts
    assert core.count.stalls == 1


def test_a_stall_takes_the_estimator_failsafes_action_surfacing_when_set() -> None:
    """A stall enters the same estimator failsafe as an unhealthy filter, so FS_EST_ACTION 1 surfaces it too."""
    app, gcs, _link = make_core()
    for k in range(150):
        feed_step(app, k)
    core = app.core
    core.set_param("FS_EST_ACTION", 1.0)
    assert core.arm(True, True, (255, 190)).result == mav.MAV_RESULT_ACCEPTED
    core.stalled(3.0)
    texts = [str(m.text) for m in gcs.sent if mav.msg_type(m) == "STATUSTEXT"]
    assert core.fs.estimator and core.pilot.mode is FlightMode.SURFACE
    assert "failsafe: loop stalled 3.0 s" in texts and "failsafe: surfacing (mode SURFACE)" in texts
