"""StreamSchedule's quiet window (issue 16: telemetry_due returns at once between due times) changes no answer."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.gcs.streams import StreamSchedule

# Steps of the caller's clock (s): mostly forward by a loop pass, sometimes a jump back (a vehicle restart).
_STEPS = st.lists(st.one_of(st.floats(0.0, 0.05), st.floats(-30.0, 0.0), st.floats(0.0, 3.0)), max_size=300)


@given(_STEPS, st.lists(st.tuples(st.integers(0, 299), st.sampled_from([0.0, -1.0, 5e3, 2e5, 1e6]))))
@settings(max_examples=60, deadline=None)
def test_quiet_window_gives_the_same_streams_as_asking_every_slot(steps: list[float], changes: list) -> None:
    fast, slow = StreamSchedule(), StreamSchedule()
    names = [n for n in ("ATTITUDE", "SYS_STATUS", "REMUS_MPC_STATUS") if n in fast]
    when = dict(changes)
    now = 100.0
    for i, step in enumerate(steps):
        now = max(now + step, 0.0)
        if i in when:
            for s in (fast, slow):
                s.set_interval(names[i % len(names)], when[i])
        slow._quiet_from = float("inf")  # the reference asks every slot every time
        assert fast.telemetry_due(now) == slow.telemetry_due(now)


@given(_STEPS, st.lists(st.integers(0, 299), max_size=40))
@settings(max_examples=60, deadline=None)
def test_a_slot_taken_outside_telemetry_due_leaves_the_answers_as_asking_every_slot(
    steps: list[float], takes: list[int]
) -> None:
    """take_due on a telemetry stream moves its slot: the next telemetry_due must not trust the old quiet window
    (a taken slot and then the clock going back: the reference restarts the slot, a stale window would not)."""
    fast, slow = StreamSchedule(), StreamSchedule()
    names = [n for n in ("ATTITUDE", "SYS_STATUS", "REMUS_MPC_STATUS") if n in fast]
    now = 100.0
    for i, step in enumerate(steps):
        now = max(now + step, 0.0)
        if i in takes:
            name = names[i % len(names)]
            assert fast.take_due(name, now) == slow.take_due(name, now)
        slow._quiet_from = float("inf")
        assert fast.telemetry_due(now) == slow.telemetry_due(now)


def test_taking_a_slot_then_going_back_in_time_restarts_it_as_the_reference_does() -> None:
    fast = StreamSchedule()
    assert fast.telemetry_due(100.0)  # every stream due at first; the quiet window is set
    assert fast.take_due("ATTITUDE", 200.0)  # far later, taken by hand: its slot moves beyond 200 s
    # Back to 100.05 s (a vehicle restart): inside the old window, but the slot's clock went back.
    assert "ATTITUDE" in fast.telemetry_due(100.05)
