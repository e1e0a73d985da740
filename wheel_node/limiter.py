"""Software travel and rate limits: a governor between the commanded torque and the actuator.

Whatever the controller asks, the torque handed to the actuator is clipped to

    K_v (v_min(th) - th')  <=  tau  <=  K_v (v_max(th) - th')
    v_max(th) = clip(k_p ( th_lim - th), -w_lim, w_lim)
    v_min(th) = clip(k_p (-th_lim - th), -w_lim, w_lim)

so the pinion may turn at most at w_lim, and ever slower as it nears +/- th_lim
(a first-order approach at rate k_p); beyond the limit, or faster than w_lim, a
bound becomes a restoring torque. Far from the limits and below the rate the
bounds are hundreds of Nm away and the command passes unchanged.

Defaults (``TravelLimits``): th_lim = 8.5 rad (487 deg), 0.49 rad (4 mm of rack)
short of the plant's end stop at 8.99 rad (``wheel_node.plant.EndStop``);
w_lim = 15 rad/s (860 deg/s at the column: above the 520 deg/s average peak rate
of drivers' successful avoidance manoeuvres and near the 850 deg/s of the failed
ones, Rice 1976 as reviewed in NHTSA DOT HS 809 875, "An Assessment of Human
Driver Steering Capability", 2005); K_v = 10 Nm s/rad (a velocity loop of
K_v / J = 71 rad/s on J = 0.14 kg m^2); k_p = 20 1/s. Measured on the thesis
plant (``tests/test_safety_core.py``): driven outward with the actuator's full
40 Nm, the pinion stops short of the end stop and never exceeds w_lim by more
than the disturbance can push it.

The governor reads the pinion's angle and velocity at each plant sub-step, as a
motor controller reads its own rotor sensor; the law's encoder and estimator
are not involved.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class TravelLimits:
    angle_limit_rad: float = 8.5  # th_lim
    rate_limit_rad_s: float = 15.0  # w_lim
    velocity_gain_nms: float = 10.0  # K_v, Nm per rad/s of velocity error
    approach_rate_1_s: float = 20.0  # k_p, allowed velocity per rad of remaining travel

    def __post_init__(self) -> None:
        for name in ("angle_limit_rad", "rate_limit_rad_s", "velocity_gain_nms", "approach_rate_1_s"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"travel limits: {name} must be positive")


class TravelLimiter:
    """Clips a commanded torque so the pinion respects the angle and rate limits."""

    def __init__(self, limits: TravelLimits | None = None) -> None:
        self.limits = limits or TravelLimits()
        self.active = False  # the last call changed the command

    def bounds(self, angle: float, velocity: float) -> tuple[float, float]:
        """(lowest, highest) torque allowed now, Nm."""
        lim = self.limits
        w, k = lim.rate_limit_rad_s, lim.approach_rate_1_s
        v_max = min(max(k * (lim.angle_limit_rad - angle), -w), w)
        v_min = min(max(k * (-lim.angle_limit_rad - angle), -w), w)
        return lim.velocity_gain_nms * (v_min - velocity), lim.velocity_gain_nms * (v_max - velocity)

    def apply(self, torque_nm: float, angle: float, velocity: float) -> float:
        low, high = self.bounds(angle, velocity)
        limited = min(max(torque_nm, low), high)
        self.active = limited != torque_nm
        return limited
