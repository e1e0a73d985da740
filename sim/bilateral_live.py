"""A live bilateral run as the offline loop records one, so ``sim.bilateral_metrics`` judges both alike.

A live run's record comes from two streams an observer reads: the hand-wheel's ``BilateralTelemetry`` (every
loop period: its state, the driver, the motor, the road part rendered, the estimate it came from, the ports'
energies) and the wheel's ``WheelTelemetry`` (about 50 Hz: its newest sample's true angle and velocity and
the plant's time). ``live_result`` puts them on the hand-wheel's periods, as ``sim.bilateral_loop.Recorded``:
the hand-wheel's columns as they are, the wheel's truth interpolated linearly at each period's instant
(both nodes stamp with the machine's monotonic clock: ``sbw demo`` runs them on one machine; this is the
evaluation's clock, no law reads it), and the true rack torque the wheel met then, the thesis's disturbance
at the plant's time (``wheel_node.plant.disturbance``, eq. dyn) when the wheel runs the thesis's load; with the
single-track road (``setup.rack_force``) the true rack torque is left NaN: the wheel's telemetry does not carry
the road's torque (its status does, at 10 Hz), so the feel against it is not judged live.
Periods outside the wheel's samples are left out, and so are those of the first ``ENGAGEMENT_SETTLE_S``.
Nothing the record does not hold is made up: the law's reference, the applied torque and the lateral
acceleration stay NaN (no metric reads them).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from foundation.messages import BilateralTelemetry, WheelTelemetry
from sim.bilateral import BilateralResult, BilateralSetup
from sim.bilateral_loop import Recorded
from wheel_node.plant import PlantParams, disturbance, plant_coefficients

NS = 1_000_000_000
# The controller joins the driver's reference bumplessly after engaging (``controller_node.core``: an offset
# decaying through the pre-filter's third-order dynamics, about 1 s); an offline run starts aligned. A live
# record is judged from this long after the wheel's first sample in it: the decay twice over.
ENGAGEMENT_SETTLE_S = 2.0
COLUMNS = {  # Recorded's field: BilateralTelemetry's
    "time": "time_s",
    "handwheel_angle": "handwheel_angle_rad",
    "handwheel_velocity": "handwheel_velocity_rad_s",
    "intended_angle": "intended_angle_rad",
    "intended_velocity": "intended_velocity_rad_s",
    "driver_torque": "driver_torque_nm",
    "motor_torque": "motor_torque_nm",
    "felt_road": "felt_road_nm",
    "sent_estimate": "sent_estimate_nm",
    "road_energy": "road_energy_j",
    "road_dissipated": "road_dissipated_j",
    "stop_energy": "stop_energy_j",
    "stop_dissipated": "stop_dissipated_j",
    "vehicle_energy": "vehicle_energy_j",
}


def handwheel_columns(windows: Sequence[BilateralTelemetry]) -> dict[str, np.ndarray]:
    """The windows' periods in order (each window once, by its seq), as ``Recorded``'s fields."""
    unique = sorted({w.seq: w for w in windows}.values(), key=lambda w: w.seq)
    return {field: np.array([v for w in unique for v in getattr(w, name)]) for field, name in COLUMNS.items()}


def live_result(
    setup: BilateralSetup,
    windows: Sequence[BilateralTelemetry],
    wheel: Sequence[WheelTelemetry],
    plant: PlantParams | None = None,
    settle_s: float = ENGAGEMENT_SETTLE_S,
) -> BilateralResult:
    """The live run as a ``BilateralResult`` (module docstring); ValueError without enough of either stream."""
    if not windows or len(wheel) < 2:
        raise ValueError("a live bilateral record needs the hand-wheel's telemetry and at least two wheel samples")
    columns = handwheel_columns(windows)
    start_ns = windows[0].start_ns
    instants = start_ns / NS + columns["time"]  # the machine's monotonic clock, s
    samples = sorted({w.sample_seq: w for w in wheel}.values(), key=lambda w: w.stamp_ns)
    stamps = np.array([w.stamp_ns / NS for w in samples])
    inside = (instants >= stamps[0] + settle_s) & (instants <= stamps[-1])
    if not inside.any():
        raise ValueError("the hand-wheel's record and the wheel's samples do not overlap")
    at = instants[inside]
    plant_time = np.interp(at, stamps, [w.plant_time_s for w in samples])
    coefficients = plant_coefficients(plant or PlantParams())
    n = int(inside.sum())
    nan = np.full(n, np.nan)
    recorded = Recorded(
        **{field: values[inside] for field, values in columns.items()},
        wheel_angle=np.interp(at, stamps, [w.true_angle_rad for w in samples]),
        wheel_velocity=np.interp(at, stamps, [w.true_velocity_rad_s for w in samples]),
        reference_angle=nan,
        rack_torque=nan
        if setup.rack_force != "thesis"
        else np.array([disturbance(coefficients, float(t)) for t in plant_time]),
        rack_estimate=columns["sent_estimate"][inside] / setup.feel.gain if setup.feel.gain > 0.0 else nan,
        lateral_acceleration=nan,
        applied_torque=nan,
    )
    return BilateralResult(setup, recorded, None)
