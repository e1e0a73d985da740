"""One interface for every control law, used identically by ``sim`` and ``controller_node``.

A law is a small object with ``reset()`` and ``step(measurement, reference, dt)``.
``step`` returns the torque and a diagnostics record (openpilot style: nothing
is logged, everything is returned). The base class applies the optional torque
limit and sets the saturation flag; laws only implement ``_law`` and ``gains``.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import ClassVar

from foundation.signals import ControlOutput, Diagnostics, Measurement, Reference


def sat(x: float, epsilon: float) -> float:
    """Boundary-layer signum of eq. ``input rob``: x/|x| if |x| >= eps, else x/eps."""
    if x >= epsilon:
        return 1.0
    if x <= -epsilon:
        return -1.0
    return x / epsilon


def sgn(x: float) -> float:
    """Signum with sgn(0) = 0."""
    return (x > 0.0) - (x < 0.0)


def tracking_error(measurement: Measurement, reference: Reference) -> tuple[float, float, float]:
    """e = th - th^d, e' = th' - th^d' and ||xi|| with xi = [e, e']^T."""
    e = measurement.angle - reference.angle
    e_dot = measurement.velocity - reference.velocity
    return e, e_dot, math.hypot(e, e_dot)


class ControlLaw(ABC):
    """Base of every law: ``reset()``, ``step()``, optional symmetric torque limit."""

    name: ClassVar[str]

    def __init__(self, torque_limit_nm: float | None = None) -> None:
        if torque_limit_nm is not None and torque_limit_nm <= 0.0:
            raise ValueError(f"torque_limit_nm must be positive or None, got {torque_limit_nm}")
        self.torque_limit_nm = torque_limit_nm

    @abstractmethod
    def reset(self) -> None:
        """Return every internal state (adaptive gains, integrators) to its initial value."""

    @abstractmethod
    def _law(self, measurement: Measurement, reference: Reference, dt: float) -> tuple[float, float]:
        """Compute (torque, surface) and advance the internal states by dt."""

    @abstractmethod
    def gains(self) -> dict[str, float]:
        """Current adaptive gains (or fixed gains) by name, for diagnostics."""

    def status(self) -> str:
        """A short note on the law's condition for the node's status ("" when all is normal)."""
        return ""

    def step(self, measurement: Measurement, reference: Reference, dt: float) -> ControlOutput:
        torque, surface = self._law(measurement, reference, dt)
        saturated = False
        limit = self.torque_limit_nm
        if limit is not None and abs(torque) > limit:
            torque = math.copysign(limit, torque)
            saturated = True
        return ControlOutput(torque, Diagnostics(surface, self.gains(), saturated))
