"""Steering actuator: torque limit and slew-rate limit between command and pinion.

Input   tau_cmd   commanded torque                       Nm
Output  tau       torque applied to the pinion           Nm
Params  torque_limit_nm  |tau| <= limit                  Nm      (None: off)
        rate_limit_nm_s  |d tau / dt| <= limit           Nm/s    (None: off)

Both limits are off for thesis reproduction; ``ActuatorLimits.realistic()``
gives values of a column-drive EPS motor (about 40 Nm at the pinion, 20 kNm/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from foundation.jit import njit
from foundation.signals import ACTUATOR_TORQUE_LIMIT_NM


@dataclass(frozen=True, slots=True)
class ActuatorLimits:
    torque_limit_nm: float | None = None
    rate_limit_nm_s: float | None = None

    def __post_init__(self) -> None:
        for name in ("torque_limit_nm", "rate_limit_nm_s"):
            value = getattr(self, name)
            if value is not None and value <= 0.0:
                raise ValueError(f"{name} must be positive or None, got {value}")

    @classmethod
    def realistic(cls) -> ActuatorLimits:
        return cls(torque_limit_nm=ACTUATOR_TORQUE_LIMIT_NM, rate_limit_nm_s=20_000.0)


@njit
def actuator_torque(
    command_nm: float, previous_nm: float, torque_limit_nm: float, rate_limit_nm_s: float, dt: float
) -> float:
    """Torque delivered over the next dt: |tau| <= torque limit, |tau - previous| <= rate limit dt (inf: off)."""
    tau = command_nm
    if torque_limit_nm < math.inf:
        tau = min(max(tau, -torque_limit_nm), torque_limit_nm)
    if rate_limit_nm_s < math.inf:
        step = rate_limit_nm_s * dt
        tau = min(max(tau, previous_nm - step), previous_nm + step)
    return tau


def limit_value(limit: float | None) -> float:
    """A limit as the kernels take it: None (off) is inf."""
    return math.inf if limit is None else float(limit)


class Actuator:
    """Clips the commanded torque to the limits; remembers the last output for the rate limit."""

    def __init__(self, limits: ActuatorLimits | None = None) -> None:
        self.limits = limits or ActuatorLimits()
        self.torque_limit = limit_value(self.limits.torque_limit_nm)
        self.rate_limit = limit_value(self.limits.rate_limit_nm_s)
        self.reset()

    def reset(self) -> None:
        self.torque = 0.0

    def apply(self, command_nm: float, dt: float) -> float:
        """Torque actually delivered over the next dt seconds."""
        self.torque = actuator_torque(float(command_nm), self.torque, self.torque_limit, self.rate_limit, float(dt))
        return self.torque
