"""Virtual network: a delay line, the offline stand-in for a Zenoh link.

A packet sent at t arrives at t + h(t) (per-packet transport delay; for slowly
varying h this is the thesis's input delay tau(t - h(t))). ``receive(t)`` hands
out the newest packet that has arrived by t, like the wheel node's depth-1 ring
channel. Two kinds of channel:

- reordering (the default, ``ordered=False``): a packet overtaken by a newer
  one (possible under jitter) is dropped and counted;
- order-preserving (``ordered=True``, what TCP and the ``netdelay`` relay do):
  no packet overtakes an earlier one, arrival_k = max(t_k + h(t_k), arrival_{k-1}),
  so a late packet holds back the ones behind it (head-of-line blocking).

``send(..., not_before=T)`` holds a packet until T after its network arrival:
the wheel's play-out buffer, which applies a command at its sample's stamp plus
a fixed delay (the hold is at the receiver, so it does not hold back the
packets behind it on an ordered channel).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass
from typing import Generic, TypeVar

from foundation.delay import DelayModel

T = TypeVar("T")

_ARRIVAL_TOLERANCE_S = 1e-12


@dataclass(frozen=True, slots=True)
class Delivery(Generic[T]):
    value: T
    sent_at: float
    delay_s: float
    sequence: int


class DelayLine(Generic[T]):
    def __init__(self, model: DelayModel, ordered: bool = False) -> None:
        self.model = model
        self.ordered = ordered
        self.reset()

    def reset(self) -> None:
        self.model.reset()
        self._pending: list[tuple[float, int, float, T]] = []
        self._sequence = 0
        self.current: Delivery[T] | None = None
        self.dropped = 0
        self._last_arrival = -math.inf

    def send(self, t: float, value: T, not_before: float = -math.inf) -> None:
        """Send at t; it arrives after the model's delay, and not before ``not_before`` (a play-out buffer)."""
        self._sequence += 1
        arrival = t + self.model.delay_at(t)
        if self.ordered:  # release = max(t + h(t), previous release)
            arrival = self._last_arrival = max(arrival, self._last_arrival)
        arrival = max(arrival, not_before)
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
