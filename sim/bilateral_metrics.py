"""What a bilateral run is judged by: stability, the feel's fidelity and truth, the port energies, tracking,
the return to centre.

stable            not diverged; the hand-wheel within its lock and the road wheel within the same (plus
                  ``BOUND_MARGIN_RAD``); and no sustained oscillation: over the last ``OSCILLATION_WINDOW_S`` the
                  hand-wheel's angle, less its least-squares fit on what the driver's intention explains
                  (a constant, a trend, and while a hand holds it the intended angle and velocity: a linear
                  driver and feel answer a sinusoidal intention with a combination of the two), has an RMS
                  of at most ``OSCILLATION_LIMIT_DEG``: what is left is the loop's own motion
fidelity_rms_pct  the road torque the motor rendered against the estimate it was made from (g d_hat of the
                  same feedback sample), RMS over the periods in which the road port's passivity controller
                  (tdpa, wave) or the wave's energy bound (wave, eq. W6) did not dissipate, in % of its peak
dissipating_pct   the share of periods left out of the fidelity: those in which the layer dissipated, in %
feel_rms_pct      the rendered road torque against g times the true rack torque at the same instant, in % of
                  the latter's peak (the delay's cost, and the estimate's)
energy_min_j      the least energy the road port's observer held (the credit included); the end-stop and
                  vehicle ports' beside it
rms_error_deg     the road wheel against the hand-wheel at the same instant, RMS
return_*          after the driver lets go (``DriverParams.release_s``): the overshoot past centre (deg of
                  hand-wheel) and the time until the hand-wheel stays within ``SETTLE_FRACTION`` of the release
                  angle (at least ``SETTLE_FLOOR_DEG``); None when the run has no release, the settle time
                  None as well when it never settles
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from handwheel_node.driver import grip_at
from sim.bilateral import BilateralResult

BOUND_MARGIN_RAD = 0.5
OSCILLATION_WINDOW_S = 3.0
OSCILLATION_LIMIT_DEG = 1.0
SETTLE_FRACTION = 0.05
SETTLE_FLOOR_DEG = 1.0


@dataclass(frozen=True)
class BilateralMetrics:
    stable: bool
    unstable_reason: str
    fidelity_rms_pct: float
    feel_rms_pct: float
    energy_min_j: float
    stop_energy_min_j: float
    vehicle_energy_min_j: float
    dissipated_j: float  # by the road port's controller, over the run
    dissipating_pct: float  # of the periods: the ones the fidelity leaves out
    rms_error_deg: float
    oscillation_rms_deg: float
    max_handwheel_deg: float
    return_overshoot_deg: float | None
    return_settle_s: float | None

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


def oscillation_rms_deg(result: BilateralResult) -> float:
    """The hand-wheel's motion over the last window that the intention does not explain (module docstring)."""
    rec, setup = result.recorded, result.setup
    window = round(OSCILLATION_WINDOW_S / setup.period_s)
    angle = rec.handwheel_angle[-window:]
    if len(angle) < 16 or not np.all(np.isfinite(angle)):
        return math.inf
    t = rec.time[-window:] - rec.time[-window:].mean()
    columns = [np.ones_like(t), t]
    if grip_at(setup.driver, float(rec.time[-1])).stiffness_nm_rad > 0.0:
        columns += [rec.intended_angle[-window:], rec.intended_velocity[-window:]]
    basis = np.column_stack(columns)
    fit, *_ = np.linalg.lstsq(basis, angle, rcond=None)
    rest = angle - basis @ fit
    return float(np.degrees(np.sqrt(np.mean(rest * rest))))


def return_to_centre(result: BilateralResult) -> tuple[float | None, float | None]:
    """(overshoot deg, settle s) after the release, (None, None) without one."""
    release = result.setup.driver.release_s
    rec = result.recorded
    if release is None or rec.time[-1] <= release:
        return None, None
    after = rec.time >= release
    angles = np.degrees(rec.handwheel_angle[after])
    start = angles[0]
    side = 1.0 if start >= 0.0 else -1.0
    overshoot = float(max(0.0, -side * angles.min() if side > 0 else side * angles.max()))
    band = max(SETTLE_FRACTION * abs(start), SETTLE_FLOOR_DEG)
    outside = np.flatnonzero(np.abs(angles) > band)
    if len(outside) == 0:
        return overshoot, 0.0
    last = outside[-1]
    if last == len(angles) - 1:
        return overshoot, None
    return overshoot, float(rec.time[after][last + 1] - release)


def stability(result: BilateralResult, oscillation_deg: float) -> tuple[bool, str]:
    rec, lock = result.recorded, result.setup.handwheel.lock_rad
    if result.diverged:
        return False, f"diverged at {result.diverged_at_s:.2f} s"
    bound = lock + BOUND_MARGIN_RAD
    if not (np.all(np.abs(rec.handwheel_angle) <= bound) and np.all(np.abs(rec.wheel_angle) <= bound)):
        return False, f"beyond {math.degrees(bound):.0f} deg"
    if not oscillation_deg <= OSCILLATION_LIMIT_DEG:
        return False, f"oscillating ({oscillation_deg:.2f} deg RMS)"
    return True, ""


def _rms_pct(error: np.ndarray, scale: np.ndarray) -> float:
    finite = np.isfinite(error) & np.isfinite(scale)
    if not finite.any():
        return math.nan
    peak = float(np.max(np.abs(scale[finite])))
    if peak == 0.0:
        return math.nan
    return float(100.0 * np.sqrt(np.mean(error[finite] ** 2)) / peak)


def bilateral_metrics(result: BilateralResult) -> BilateralMetrics:
    rec, gain = result.recorded, result.setup.feel.gain
    not_dissipating = np.diff(rec.road_dissipated, prepend=0.0) == 0.0
    fidelity = _rms_pct(
        np.where(not_dissipating, rec.felt_road - rec.sent_estimate, np.nan),
        np.where(not_dissipating, rec.sent_estimate, np.nan),
    )
    oscillation = oscillation_rms_deg(result)
    stable, reason = stability(result, oscillation)
    overshoot, settle = return_to_centre(result)
    return BilateralMetrics(
        stable=stable,
        unstable_reason=reason,
        fidelity_rms_pct=fidelity,
        feel_rms_pct=_rms_pct(rec.felt_road - gain * rec.rack_torque, gain * rec.rack_torque),
        energy_min_j=float(np.min(rec.road_energy)),
        stop_energy_min_j=float(np.min(rec.stop_energy)),
        vehicle_energy_min_j=float(np.min(rec.vehicle_energy)),
        dissipated_j=float(rec.road_dissipated[-1]),
        dissipating_pct=float(100.0 * np.mean(~not_dissipating)),
        rms_error_deg=float(np.degrees(np.sqrt(np.mean((rec.wheel_angle - rec.handwheel_angle) ** 2)))),
        oscillation_rms_deg=oscillation,
        max_handwheel_deg=float(np.degrees(np.max(np.abs(rec.handwheel_angle)))),
        return_overshoot_deg=overshoot,
        return_settle_s=settle,
    )
