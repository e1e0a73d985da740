"""Tracking metrics of a run: RMS error (deg), RMS torque (Nm), max error (deg)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class TrackingMetrics:
    rms_error_deg: float
    rms_torque_nm: float
    max_error_deg: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def tracking_metrics(angle: np.ndarray, reference: np.ndarray, torque: np.ndarray) -> TrackingMetrics:
    """Metrics over equally spaced samples of th, th^d (rad) and applied tau (Nm)."""
    error_deg = np.degrees(np.asarray(angle) - np.asarray(reference))
    return TrackingMetrics(
        rms_error_deg=float(np.sqrt(np.mean(error_deg**2))),
        rms_torque_nm=float(np.sqrt(np.mean(np.square(torque)))),
        max_error_deg=float(np.max(np.abs(error_deg))),
    )
