"""Fault injection of the SITL vehicle: a lossy link (seeded loss, duplication, reordering) and a jammed fin.

`LinkFaults` says how often each link fault happens; `FaultInjector` applies it to a stream of frames or
messages, one direction at a time; `FaultyLink` wraps a vehicle link so that what it receives goes through one
(`sitl vehicle --link-faults`). The tests' loopback transport (tests/support/loopback.py) uses the same
injector, so a fault means the same on either side. No I/O here.
"""

from __future__ import annotations

import argparse
import math
import random
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Generic, TypeVar

if TYPE_CHECKING:
    from autopilot.links.vehicle import VehicleLink
    from messages.mav import Message

T = TypeVar("T")


@dataclass(frozen=True)
class LinkFaults:
    """How often a link loses, duplicates and reorders what it carries, and the seed that decides."""

    drop_p: float = 0.0
    """Probability an item is silently lost."""
    duplicate_p: float = 0.0
    """Probability an item is delivered twice."""
    reorder_p: float = 0.0
    """Probability an item is held back and delivered right after the next one."""
    seed: int = 0
    """Seed of the `random.Random` that decides; same seed and traffic give the same faults."""

    def __post_init__(self) -> None:
        for name in ("drop_p", "duplicate_p", "reorder_p"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")


def parse_link_faults(text: str) -> LinkFaults:
    """`DROP,DUP,REORDER,SEED`, e.g. `0.2,0.1,0.1,7` (the `--link-faults` argument)."""
    try:
        d, u, r, seed = text.split(",")
        return LinkFaults(float(d), float(u), float(r), int(seed))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(
            f"--link-faults wants DROP,DUP,REORDER,SEED with probabilities in [0, 1], got {text!r}"
        ) from exc


class FaultInjector(Generic[T]):
    """One direction of a faulty link: `apply` returns what gets through, in delivery order, and counts."""

    def __init__(self, faults: LinkFaults) -> None:
        self.faults = faults
        self._rng = random.Random(faults.seed)
        self._held: list[T] = []  # at most one item, delivered right after the next one that gets through
        self.dropped = self.duplicated = self.reordered = 0

    def apply(self, items: Iterable[T]) -> list[T]:
        f, out = self.faults, []
        for item in items:
            x = self._rng.random()
            if x < f.drop_p:
                self.dropped += 1
                continue
            if x < f.drop_p + f.reorder_p and not self._held:
                self.reordered += 1
                self._held.append(item)
                continue
            out.append(item)
            if self._held:
                out.extend(self._held)
                self._held.clear()
            if self._rng.random() < f.duplicate_p:
                self.duplicated += 1
                out.append(item)
        return out


class FaultyLink:
    """A vehicle link losing, duplicating and reordering the messages it receives (what it sends is intact)."""

    def __init__(self, inner: VehicleLink, faults: LinkFaults) -> None:
        self.inner = inner
        self.injector: FaultInjector[Message] = FaultInjector(faults)

    def send(self, msg: Message) -> None:
        self.inner.send(msg)

    def send_many(self, msgs: Sequence[Message]) -> None:
        self.inner.send_many(msgs)

    def poll(self, timeout_s: float, spin_s: float = 0.0) -> list[Message]:
        return self.injector.apply(self.inner.poll(timeout_s, spin_s))

    def peer_alive(self) -> bool | None:
        return self.inner.peer_alive()

    def close(self) -> None:
        self.inner.close()


_FINS = {"stern": 0, "rudder": 1}


@dataclass(frozen=True)
class StuckFin:
    """A fin jammed at `angle_rad` from vehicle time `t0_s` on."""

    index: int
    """0 stern plane, 1 rudder (the input order)."""
    angle_rad: float
    t0_s: float


def parse_stuck_fin(text: str) -> StuckFin:
    """`rudder:DEG:T0` or `stern:DEG:T0` (the `--stuck-fin` argument)."""
    try:
        fin, deg, t0 = text.split(":")
        jam = StuckFin(_FINS[fin], math.radians(float(deg)), float(t0))
        if not (math.isfinite(jam.angle_rad) and math.isfinite(jam.t0_s)):
            raise ValueError(text)
        return jam
    except (ValueError, KeyError) as exc:
        raise argparse.ArgumentTypeError(f"--stuck-fin wants FIN:DEG:T0 with FIN stern|rudder, got {text!r}") from exc
