"""One interface for every control law, used identically by ``sim`` and ``controller_node``.

A law is a small object with ``reset()`` and ``step(measurement, reference, dt)``.
``step`` returns the torque and a diagnostics record (openpilot style: nothing
is logged, everything is returned). The base class applies the optional torque
limit and sets the saturation flag.

One source of equations: each law's arithmetic is a compiled kernel
(``foundation.jit``) of the uniform signature

    kernel(params, state, angle, velocity, ref_angle, ref_velocity, ref_acceleration, dt) -> (torque, surface)

that advances ``state`` (a float vector) in place. The class holds ``params``
(its dataclass packed as a vector, ``pack``) and ``state``, and calls the
kernel; the compiled offline loop (``sim.compiled_loop``) calls the same
kernel through ``controller_node.warmup.law_step`` by the law's ``law_id``.
The first ``len(GAINS)`` entries of ``state`` are the gains, by name.
"""

from __future__ import annotations

import math
from abc import ABC
from typing import Any, ClassVar

import numpy as np

from foundation.jit import njit
from foundation.signals import ControlOutput, Diagnostics, Measurement, Reference


@njit
def sat(x: float, epsilon: float) -> float:
    """Boundary-layer signum of eq. ``input rob``: x/|x| if |x| >= eps, else x/eps."""
    if x >= epsilon:
        return 1.0
    if x <= -epsilon:
        return -1.0
    return x / epsilon


@njit
def sgn(x: float) -> float:
    """Signum with sgn(0) = 0."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0


@njit
def tracking_error(angle: float, velocity: float, ref_angle: float, ref_velocity: float) -> tuple[float, float, float]:
    """e = th - th^d, e' = th' - th^d' and ||xi|| with xi = [e, e']^T."""
    e = angle - ref_angle
    e_dot = velocity - ref_velocity
    return e, e_dot, math.hypot(e, e_dot)


@njit
def limit_torque(torque: float, limit: float) -> tuple[float, bool]:
    """The optional symmetric torque limit (inf: off): (torque, saturated)."""
    if abs(torque) > limit:
        return math.copysign(limit, torque), True
    return torque, False


class ControlLaw(ABC):
    """Base of every law: ``reset()``, ``step()``, optional symmetric torque limit; the equations in ``kernel``."""

    name: ClassVar[str]
    law_id: ClassVar[int]  # the kernel's index in controller_node.warmup.law_step
    GAINS: ClassVar[tuple[str, ...]]
    kernel: ClassVar[Any]
    params: Any

    def __init__(self, torque_limit_nm: float | None = None) -> None:
        if torque_limit_nm is not None and torque_limit_nm <= 0.0:
            raise ValueError(f"torque_limit_nm must be positive or None, got {torque_limit_nm}")
        self.torque_limit_nm = torque_limit_nm
        self.torque_limit = math.inf if torque_limit_nm is None else float(torque_limit_nm)
        self.state = np.zeros(0)

    def setup(self) -> None:
        """Pack the params (after ``self.params`` is set) and reset the state."""
        self.vector = np.asarray(self.pack(), dtype=np.float64)
        self.reset()

    def pack(self) -> list[float]:
        """The params as the kernel's vector (the layout the kernel unpacks)."""
        return []

    def initial_state(self) -> list[float]:
        """The state vector after ``reset``."""
        return []

    @property
    def compiled(self) -> bool:
        """True when the law's equations are a kernel the compiled loop can call (``law_id``)."""
        overridden = type(self)._law is not ControlLaw._law or "_law" in vars(self)  # e.g. a test's spy
        return isinstance(getattr(type(self), "law_id", None), int) and not overridden

    def reset(self) -> None:
        """Return every internal state (adaptive gains, integrators) to its initial value."""
        self.state = np.asarray(self.initial_state(), dtype=np.float64)

    def gains(self) -> dict[str, float]:
        """Current adaptive gains (or fixed gains) by name, for diagnostics."""
        return dict(zip(self.GAINS, self.state[: len(self.GAINS)].tolist(), strict=True))  # tolist: Python floats

    def _law(self, measurement: Measurement, reference: Reference, dt: float) -> tuple[float, float]:
        """Compute (torque, surface) and advance the internal states by dt."""
        return self.kernel(  # type: ignore[no-any-return]
            self.vector,
            self.state,
            float(measurement.angle),
            float(measurement.velocity),
            float(reference.angle),
            float(reference.velocity),
            float(reference.acceleration),
            float(dt),
        )

    def status(self) -> str:
        """A short note on the law's condition for the node's status ("" when all is normal)."""
        return ""

    def condition(self) -> str:
        """What ``status`` is about, without its figures ("" when all is normal): the node logs each change."""
        return ""

    def counters(self) -> dict[str, int]:
        """Cumulative counts of the law's own events since its reset, by name, for the node's status ({}: none)."""
        return {}

    def step(self, measurement: Measurement, reference: Reference, dt: float) -> ControlOutput:
        torque, surface = self._law(measurement, reference, dt)
        torque, saturated = limit_torque(torque, self.torque_limit)
        return ControlOutput(float(torque), Diagnostics(float(surface), self.gains(), bool(saturated)))
