"""The loop delay as the predictor sees it: quantiles of the last measured delays, on the wheel's clock.

Each applied command's loop delay (its sample's stamp to its actuation, which
the wheel measures and reports) enters once. Under jitter the wheel applies
only the commands that arrive in order (a late one is overtaken and dropped),
so these are the delays of the torques that actually act, which is what the
prediction needs. The window is kept sorted (insertion O(n) in C, a lookup
O(1)): cheap at 1 kHz for a few hundred values; no clock is read.
"""

from __future__ import annotations

import bisect
from collections import deque


class DelayWindow:
    def __init__(self, size: int = 500) -> None:
        if size < 1:
            raise ValueError(f"delay window size must be >= 1, got {size}")
        self.size = size
        self.reset()

    def reset(self) -> None:
        self._order: deque[float] = deque()
        self._sorted: list[float] = []

    def __len__(self) -> int:
        return len(self._sorted)

    def add(self, delay_s: float) -> None:
        if len(self._order) == self.size:
            old = self._order.popleft()
            del self._sorted[bisect.bisect_left(self._sorted, old)]
        self._order.append(delay_s)
        bisect.insort(self._sorted, delay_s)

    def quantile(self, q: float) -> float:
        """The q-quantile (nearest rank) of the window; 0 when empty."""
        values = self._sorted
        if not values:
            return 0.0
        return values[min(len(values) - 1, max(0, round(q * (len(values) - 1))))]

    @property
    def newest(self) -> float:
        return self._order[-1] if self._order else 0.0
