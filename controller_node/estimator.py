"""Kalman estimator of pinion angle and velocity from the angle encoder (filterpy).

Models (``model``):
  "cv"  x = [th, th']          constant velocity, white-noise acceleration (PSD q)
  "ca"  x = [th, th', th'']    constant acceleration, white-noise jerk (PSD q)
With ``torque_input`` the "cv" model becomes the nominal plant
    th'' = (tau - B_hat th') / J_hat + w,   w white (PSD q)
driven by the commanded torque as a known input u = tau.

Default "cv" with q = 30 (rad/s^2)^2/Hz, chosen in the 1 kHz loop over all
laws (in-loop FD/KF velocity error ratio about 5x for adaptive, pid and artdc;
"ca" needs q ~ 1e6 to keep the lambda = 100 law stable and is noisier). The
torque-input model (whose Q is that of the undamped double integrator, an
approximation) is worse here: the commanded torque mostly cancels the
unknown rack force and tire torque, so tau/J predicts accelerations (tens of
rad/s^2) that do not happen. Measured in benchmarks/kf_velocity.py.

Measurement z = th_meas, R = sigma_n^2 + LSB^2 / 12 (noise plus quantisation).
Each step takes its own dt (F, B, Q are rebuilt); ``step(None, ...)`` is a
missing sample: predict only, exactly filterpy's ``update(None)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

EstimatorModel = Literal["cv", "ca"]
DEFAULT_PSD = {"cv": 30.0, "ca": 1.0e6}  # tuned in the 1 kHz loop, see the module docstring


@dataclass(frozen=True, slots=True)
class EstimatorParams:
    model: EstimatorModel = "cv"
    torque_input: bool = False
    process_noise_psd: float | None = None  # q: (rad/s^2)^2/Hz for cv, (rad/s^3)^2/Hz for ca; None: per model
    measurement_std_rad: float = 2e-4  # sigma_n of the encoder
    resolution_rad: float = 2.0 * math.pi / 4096  # encoder LSB
    inertia_nominal_kgm2: float = 0.14  # J_hat
    damping_nominal_nms: float = 0.8  # B_hat

    def __post_init__(self) -> None:
        if self.model not in ("cv", "ca"):
            raise ValueError(f"estimator model must be 'cv' or 'ca', got {self.model!r}")
        if self.model == "ca" and self.torque_input:
            raise ValueError("torque_input applies to the 'cv' model only")
        if self.process_noise_psd is not None and self.process_noise_psd <= 0.0:
            raise ValueError("estimator process noise must be positive")
        if self.measurement_std_rad < 0.0 or self.resolution_rad <= 0.0:
            raise ValueError("estimator measurement noise and resolution must be positive")

    @property
    def q(self) -> float:
        """The process-noise PSD in use: the given one, or the model's tuned default."""
        if self.process_noise_psd is not None:
            return self.process_noise_psd
        return DEFAULT_PSD[self.model]

    @property
    def measurement_variance(self) -> float:
        return self.measurement_std_rad**2 + self.resolution_rad**2 / 12.0


class VelocityEstimator:
    def __init__(self, params: EstimatorParams | None = None, initial_angle: float | None = None) -> None:
        self.params = params or EstimatorParams()
        self._dim = 2 if self.params.model == "cv" else 3
        self.reset(initial_angle)

    def reset(self, angle: float | None = None) -> None:
        """Forget everything; with ``angle`` None the filter starts at its first sample."""
        from filterpy.kalman import KalmanFilter  # imported on first use: the compiled loop does not need it

        p = self.params
        kf = KalmanFilter(dim_x=self._dim, dim_z=1, dim_u=1 if p.torque_input else 0)
        kf.x = np.zeros((self._dim, 1))
        kf.x[0, 0] = 0.0 if angle is None else angle
        kf.P = self.initial_covariance()
        kf.H = np.eye(1, self._dim)
        kf.R = np.array([[p.measurement_variance]])
        self._kf = kf
        self.initialised = angle is not None
        self._cached_dt = -1.0
        self._cached: tuple[np.ndarray, np.ndarray | None, np.ndarray] = self._discretise(1e-3)

    def initial_covariance(self) -> np.ndarray:
        return np.diag([self.params.measurement_variance, 1.0, 100.0][: self._dim])

    def kalman_matrices(self, dt: float) -> dict[str, np.ndarray | float | bool]:
        """The filter's model at step dt as the compiled kernels take it (``controller_node.kalman``)."""
        f, b, q = self._discretise(dt)
        return {
            "f": f,
            "b": np.zeros(self._dim) if b is None else b[:, 0].copy(),
            "has_input": b is not None,
            "q": q,
            "h": self._kf.H[0].copy(),
            "r": float(self._kf.R[0, 0]),
            "p0": self.initial_covariance(),
        }

    @property
    def angle(self) -> float:
        return float(self._kf.x[0, 0])

    @property
    def velocity(self) -> float:
        return float(self._kf.x[1, 0])

    def step(self, measured_angle: float | None, dt: float, torque: float = 0.0) -> tuple[float, float]:
        """Predict over dt with the known torque, then update with the sample (None: missing)."""
        if not self.initialised and measured_angle is not None:
            self.reset(measured_angle)  # start at the first sample instead of a guess
            return self.angle, self.velocity
        if dt > 0.0:
            if dt != self._cached_dt:  # samples mostly come at one period: rebuild F, B, Q only when dt changes
                self._cached_dt, self._cached = dt, self._discretise(dt)
            f, b, q = self._cached
            if b is None:
                self._kf.predict(F=f, Q=q)  # x = Fx; P = FPF' + Q
            else:
                self._kf.predict(u=np.array([[torque]]), B=b, F=f, Q=q)  # x = Fx + Bu; P = FPF' + Q
        self._kf.update(None if measured_angle is None else np.array([[measured_angle]]))  # K = PH'(HPH' + R)^-1
        return self.angle, self.velocity

    def _discretise(self, dt: float) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        p = self.params
        q = p.q
        if p.model == "ca":
            f = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
            qm = q * np.array(
                [
                    [dt**5 / 20.0, dt**4 / 8.0, dt**3 / 6.0],
                    [dt**4 / 8.0, dt**3 / 3.0, dt**2 / 2.0],
                    [dt**3 / 6.0, dt**2 / 2.0, dt],
                ]
            )
            return f, None, qm
        qm = q * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])
        if not p.torque_input:
            return np.array([[1.0, dt], [0.0, 1.0]]), None, qm
        # exact zero-order-hold discretisation of th'' = -b th' + tau / J, b = B/J
        j, b = p.inertia_nominal_kgm2, p.damping_nominal_nms / p.inertia_nominal_kgm2
        decay = math.exp(-b * dt)
        gain = (1.0 - decay) / b  # int_0^dt e^{-b s} ds
        f = np.array([[1.0, gain], [0.0, decay]])
        bu = np.array([[(dt - gain) / (b * j)], [gain / j]])
        return f, bu, qm


def finite_difference_velocity(angles: np.ndarray, dt: float) -> np.ndarray:
    """Backward difference (th_k - th_{k-1}) / dt, the naive baseline (first sample 0)."""
    velocity = np.zeros_like(angles)
    velocity[1:] = np.diff(angles) / dt
    return velocity
