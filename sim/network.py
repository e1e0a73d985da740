"""Virtual network: a latest-value-wins delay line, the offline stand-in for a Zenoh link.

A packet sent at t arrives at t + h(t) (per-packet transport delay; for slowly
varying h this is the thesis's input delay tau(t - h(t))). ``receive(t)`` hands
out the newest packet that has arrived by t; a packet overtaken by a newer one
(possible under jitter) is dropped, like the wheel node's depth-1 ring channel.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass
from typing import Generic, TypeVar

from sim.delay import DelayModel

T = TypeVar("T")

_ARRIVAL_TOLERANCE_S = 1e-12


@dataclass(frozen=True, slots=True)
class Delivery(Generic[T]):
    value: T
    sent_at: float
    delay_s: float
    sequence: int


class DelayLine(Generic[T]):
    def __init__(self, model: DelayModel) -> None:
        self.model = model
        self.reset()

    def reset(self) -> None:
        self.model.reset()
        self._pending: list[tuple[float, int, float, T]] = []
        self._sequence = 0
        self.current: Delivery[T] | None = None
        self.dropped = 0

    def send(self, t: float, value: T) -> None:
        self._sequence += 1
        arrival = t + self.model.delay_at(t)
        heapq.heappush(self._pending, (arrival, self._sequence, t, value))

    def receive(self, t: float) -> Delivery[T] | None:
        """The newest packet arrived by t (None before the first arrival)."""
        pending = self._pending
        while pending and pending[0][0] <= t + _ARRIVAL_TOLERANCE_S:
            arrival, sequence, sent_at, value = heapq.heappop(pending)
            if self.current is not None and sequence < self.current.sequence:
                self.dropped += 1
                continue
            self.current = Delivery(value, sent_at, arrival - sent_at, sequence)
        return self.current
