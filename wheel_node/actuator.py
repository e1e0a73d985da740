"""Steering actuator: torque limit and slew-rate limit between command and pinion.

Input   tau_cmd   commanded torque                       Nm
Output  tau       torque applied to the pinion           Nm
Params  torque_limit_nm  |tau| <= limit                  Nm      (None: off)
        rate_limit_nm_s  |d tau / dt| <= limit           Nm/s    (None: off)

Both limits are off for thesis reproduction; ``ActuatorLimits.realistic()``
gives values of a column-drive EPS motor (about 40 Nm at the pinion, 20 kNm/s).
"""

from __future__ import annotations

from dataclasses import dataclass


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
        return cls(torque_limit_nm=40.0, rate_limit_nm_s=20_000.0)


class Actuator:
    """Clips the commanded torque to the limits; remembers the last output for the rate limit."""

    def __init__(self, limits: ActuatorLimits | None = None) -> None:
        self.limits = limits or ActuatorLimits()
        self.reset()

    def reset(self) -> None:
        self.torque = 0.0

    def apply(self, command_nm: float, dt: float) -> float:
        """Torque actually delivered over the next dt seconds."""
        tau = command_nm
        limit = self.limits.torque_limit_nm
        if limit is not None:
            tau = min(max(tau, -limit), limit)
        rate = self.limits.rate_limit_nm_s
        if rate is not None:
            step = rate * dt
            tau = min(max(tau, self.torque - step), self.torque + step)
        self.torque = tau
        return tau
