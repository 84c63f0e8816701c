"""The SITL's fault injection without sockets: link faults (loss, duplication, reordering) as one seeded
injector, and the --link-faults / --stuck-fin arguments."""

from __future__ import annotations

import argparse
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from sitl.faults import FaultInjector, LinkFaults, parse_link_faults, parse_stuck_fin


def test_no_faults_pass_everything_in_order() -> None:
    inj: FaultInjector[int] = FaultInjector(LinkFaults())
    assert inj.apply(range(100)) == list(range(100))
    assert (inj.dropped, inj.duplicated, inj.reordered) == (0, 0, 0)


@given(st.floats(0.0, 0.5), st.floats(0.0, 0.5), st.floats(0.0, 0.5), st.integers(0, 2**32), st.integers(1, 300))
def test_faults_are_counted_and_reproducible_by_seed(
    drop: float, dup: float, reorder: float, seed: int, n: int
) -> None:
    faults = LinkFaults(drop, dup, reorder, seed)
    a: FaultInjector[int] = FaultInjector(faults)
    out = a.apply(range(n)) + a.apply([])  # an item held back at the end stays held
    b: FaultInjector[int] = FaultInjector(faults)
    assert b.apply(range(n)) == out  # same seed, same traffic: same faults
    held = n - a.dropped + a.duplicated - len(out)
    assert held == 0 or (held == 1 and a.reordered > 0)  # at most the last reordered item is still held back
    assert set(out) <= set(range(n))


def test_a_reordered_item_comes_right_after_the_next_one() -> None:
    inj: FaultInjector[int] = FaultInjector(LinkFaults(reorder_p=1.0))
    assert inj.apply([1, 2, 3, 4]) == [2, 1, 4, 3]
    assert inj.reordered == 2


def test_link_faults_are_checked_and_parsed() -> None:
    with pytest.raises(ValueError, match="drop_p"):
        LinkFaults(drop_p=1.5)
    assert parse_link_faults("0.2,0.1,0.05,7") == LinkFaults(0.2, 0.1, 0.05, 7)
    for bad in ("0.2,0.1,0.1", "2,0,0,1", "a,b,c,d"):
        with pytest.raises(argparse.ArgumentTypeError, match="--link-faults"):
            parse_link_faults(bad)


def test_stuck_fin_is_parsed() -> None:
    fin = parse_stuck_fin("rudder:5:10")
    assert (fin.index, fin.t0_s) == (1, 10.0) and fin.angle_rad == pytest.approx(math.radians(5.0))
    with pytest.raises(argparse.ArgumentTypeError, match="--stuck-fin"):
        parse_stuck_fin("aileron:5:10")
