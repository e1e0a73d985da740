"""Input-delay models h(t) for the virtual network, and the ``--delay`` spec parser.

Each model answers ``delay_at(t)``: the delay in seconds of a packet sent at t.
Specs: ``none``, ``const:S``, ``thesis`` (h(t) = 0.02 |sin(0.01 t)|, chapter 3),
``jitter:LO:HI`` (uniform in [LO, HI] s per packet, seeded), ``trace:FILE``
(CSV of t, delay in s; linear interpolation, held at the ends).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from handwheel_node.profiles import load_trace


class DelayModel(Protocol):
    def delay_at(self, t: float) -> float: ...

    def reset(self) -> None: ...

    @property
    def max_delay_s(self) -> float: ...


@dataclass(frozen=True, slots=True)
class NoDelay:
    def delay_at(self, t: float) -> float:
        return 0.0

    def reset(self) -> None:
        pass

    @property
    def max_delay_s(self) -> float:
        return 0.0


@dataclass(frozen=True, slots=True)
class ConstantDelay:
    seconds: float

    def __post_init__(self) -> None:
        if not 0.0 <= self.seconds < math.inf:
            raise ValueError(f"constant delay must be finite and >= 0 s, got {self.seconds}")

    def delay_at(self, t: float) -> float:
        return self.seconds

    def reset(self) -> None:
        pass

    @property
    def max_delay_s(self) -> float:
        return self.seconds


@dataclass(frozen=True, slots=True)
class ThesisDelay:
    """h(t) = amplitude |sin(omega t)|, thesis chapter 3: 0.02 |sin(0.01 t)|."""

    amplitude_s: float = 0.02
    omega_rad_s: float = 0.01

    def delay_at(self, t: float) -> float:
        return self.amplitude_s * abs(math.sin(self.omega_rad_s * t))

    def reset(self) -> None:
        pass

    @property
    def max_delay_s(self) -> float:
        return self.amplitude_s


@dataclass(slots=True)
class JitterDelay:
    """Independent uniform delay per packet in [low_s, high_s], reproducible from ``seed``."""

    low_s: float
    high_s: float
    seed: int = 0
    _rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not 0.0 <= self.low_s <= self.high_s < math.inf:
            raise ValueError(f"jitter needs finite 0 <= LO <= HI, got {self.low_s}:{self.high_s}")
        self.reset()

    def delay_at(self, t: float) -> float:
        return float(self._rng.uniform(self.low_s, self.high_s))

    def reset(self) -> None:
        self._rng = np.random.default_rng(self.seed)

    @property
    def max_delay_s(self) -> float:
        return self.high_s


@dataclass(frozen=True, slots=True)
class TraceDelay:
    """A recorded delay trace: (t, delay) pairs, e.g. the loop delay a live run measured."""

    times_s: np.ndarray
    delays_s: np.ndarray

    def __post_init__(self) -> None:
        if np.any(self.delays_s < 0.0):
            raise ValueError("trace delays must be >= 0")

    @classmethod
    def from_file(cls, path: str | Path) -> TraceDelay:
        times, delays = load_trace(path)
        return cls(times, delays)

    def delay_at(self, t: float) -> float:
        return float(np.interp(t, self.times_s, self.delays_s))

    def reset(self) -> None:
        pass

    @property
    def max_delay_s(self) -> float:
        return float(self.delays_s.max())


def parse_delay(spec: str, seed: int = 0) -> DelayModel:
    """Build a delay model from a ``--delay`` spec; ValueError with a one-line reason otherwise."""
    kind, _, rest = spec.partition(":")
    try:
        if kind == "none" and not rest:
            return NoDelay()
        if kind == "thesis" and not rest:
            return ThesisDelay()
        if kind == "const":
            return ConstantDelay(float(rest))
        if kind == "jitter":
            bounds = rest.split(":")
            if len(bounds) != 2:
                raise ValueError("jitter takes two bounds, jitter:LO:HI")
            return JitterDelay(float(bounds[0]), float(bounds[1]), seed)
        if kind == "trace" and rest:
            return TraceDelay.from_file(rest)
    except ValueError as exc:
        raise ValueError(f"bad delay {spec!r}: {exc}") from None
    raise ValueError(f"bad delay {spec!r}: use none, const:S, thesis, jitter:LO:HI or trace:FILE")
