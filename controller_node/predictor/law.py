"""Delay-compensating law ``predictor`` (beyond the thesis): a base law fed the state predicted at actuation time.

Every torque command answers a stamped wheel sample, and the wheel reports, with
each sample, which command is acting and its measured loop delay (sample ->
actuation). All timing here is on the wheel's clock; no clock synchronisation.
At sample k (stamp t_k; x_k = [th_k, th'_k], the observer's estimate after it):

1. Timeline. Command j (answering sample j, stamp t_j, torque tau_j) acts from
   T_j = t_j + L_j: L_j measured for applied commands, L_hat (the
   ``delay_quantile`` of the last ``delay_window`` measured delays) for the
   pending ones, and the new command acts at t_k + H with the horizon
   H = max(L_hat, t_k - t_oldest pending) (a stall raises it at once).
2. Model (eq. P1), ``controller_node.predictor.prediction``:
       J th'' + B_hat th' = tau - d,   d = d0(t) + f(th')
   with J, d0, its rate and the friction map f learned by the disturbance
   observer, an EKF of the plant augmented with them (eqs. P3-P4,
   ``controller_node.predictor.observer``), from the raw sensor reading and
   the applied-torque timeline; it is also the state estimator x_k.
3. Prediction (eq. P2): x_hat(t_k + H) by integrating eq. (P1) from x_k over
   [t_k, t_k + H] under the torques already sent (the ZOH schedule of 1.),
   d0 extrapolated on its rate, f at the predicted velocity.
4. Reference preview (eq. P5): th^d, th^d', th^d'' extrapolated to the same
   instant, from the reference held now (second-order hold): by H - a, where a
   is the sample's age at the controller when the clocks are comparable
   (offline, one host), else by H (the reference is taken as current at t_k).
5. Base law (any registered law, ``base``): tau_k = base(x_hat, th^d_hat).

This is predictor feedback, u(t) = k(x(t + h)), the reduction of Artstein
(1982, IEEE TAC 27(4)) and the finite-spectrum assignment of Manitius & Olbrot
(1979, IEEE TAC 24(4)), in the form of Krstic (2009, "Delay Compensation for
Nonlinear, Adaptive, and PDE Systems") for a nonlinear model, computed
numerically from the measured, time-varying delay; the Smith predictor (Smith
1957) is its linear, constant-delay special case; the thesis cites all three
(chapter 3 introduction) and uses none. With an exact model and a known
delay, the loop is the base law's delay-free loop shifted by H; what remains
is the prediction error x(t + H) - x_hat(t + H), reported online
(``prediction_error_deg``: each sample against the prediction made for its time).

Degrade, never diverge: if H exceeds ``max_delay_s`` or the delays' spread
(q90 - q10) exceeds ``max_jitter_s``, the law switches to
a conservative mode (``mode`` 1; ``status()`` says why) and returns only after
``recover_s`` back in range. That mode keeps the prediction but replaces the
base law's high-gain feedback by the model's feedforward with a low-gain
feedback (``fallback_bandwidth_rad_s`` w_f, critically damped), eq. (P6):

    tau = J th^d_hat'' + B_hat th^d_hat' + d0(t_k + H) + f(th^d_hat') - J w_f^2 (e_hat + 2 e_hat' / w_f)

with e_hat = th_hat - th^d_hat at the predicted instant: most of the torque no
longer depends on the prediction's timing, and the rest is too slow (w_f * the
timing error << 1) to turn a timing error into an oscillation. It gives up
precision, not the wheel. A prediction that is not finite restarts the
observer from the sample (counted in ``prediction_resets``).
Without a sample record (``Measurement.sample`` None) the law is its base law.
Steps 1-5 at each sample are one compiled kernel on arrays this class holds
(``controller_node.predictor.kernel.predictor_law``, which calls the base law's
kernel through ``law_step``); the compiled offline loop calls the same kernel,
so the predictor runs in either engine, and the node runs the same function.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller_node.laws.base import ControlLaw
from controller_node.laws.dispatch import PREDICTOR_LAW_ID
from controller_node.predictor.delay_estimate import DelayWindow
from controller_node.predictor.kernel import (
    COUNTER_SLOTS,
    GAIN_NAMES,
    MODE_FALLBACK,
    MODE_PREDICT,
    P_BASE_ID,
    P_BASE_LIMIT,
    P_DELAY_CHECK,
    P_ERROR_FLOOR,
    P_ERROR_PSD,
    P_ERROR_WARMUP,
    P_ERROR_WINDOW,
    P_FALLBACK_W,
    P_MAX_DELAY,
    P_MAX_ERROR,
    P_MAX_JITTER,
    P_MAX_RECOVER,
    P_MAX_STEPS,
    P_PREVIEW,
    P_QUANTILE,
    P_RECOVER,
    P_SIZE,
    P_STEP,
    PREDICTIONS,
    REASON_DELAY,
    REASON_JITTER,
    REASON_PREDICTION,
    S_HORIZON,
    S_IN_RANGE_SINCE,
    S_JITTER,
    S_MODE,
    S_REASON,
    S_REASON_VALUE,
    S_RESETS,
    PredictorArrays,
    initial_scalars,
    predictor_law,
    publish_gains,
)
from controller_node.predictor.observer import DisturbanceObserver, ObserverParams
from controller_node.predictor.timeline import CommandTimeline
from foundation.signals import ControlOutput, Measurement, Reference, WheelSample

__all__ = ["MODE_FALLBACK", "MODE_PREDICT", "CommandTimeline", "PredictorController", "PredictorParams"]


@dataclass(frozen=True, slots=True)
class PredictorParams:
    base: str = "pid"  # the law fed the predicted state (any registered law but this one)
    base_preset: str = "bandwidth20"  # the PID at 20 rad/s (registry.PRESETS): the widest envelope measured
    inertia_nominal_kgm2: float = 0.14  # J_hat
    damping_nominal_nms: float = 0.8  # B_hat
    prediction_step_s: float = 0.004  # integration step of eq. (P2); longer for long horizons (max_steps)
    max_steps: int = 150
    delay_quantile: float = 0.5  # L_hat: this quantile of the measured delays
    delay_window: int = 500  # measured delays the statistics are taken over
    max_delay_s: float = 1.0  # beyond: fallback
    max_jitter_s: float = 0.018  # q90 - q10 of the delays beyond: fallback (measured edge ~0.022)
    recover_s: float = 1.0  # within range this long before the base law takes over again
    max_prediction_error_sigmas: float = 5.0  # recent RMS of the prediction errors in sigma(H) beyond: fallback
    prediction_error_floor_deg: float = 0.5  # sigma_0 of sigma(H) (kernel.expected_prediction_error)
    prediction_error_window_s: float = 0.5  # what "recent" is: the rolling mean square's time constant
    prediction_check_warmup_s: float = 2.0  # the check starts this long after the observer (re)started
    max_recover_s: float = 30.0  # the longest recovery after repeated fallbacks on the prediction error
    delay_check: bool = True  # a reported loop delay outside what the in-force reports allow is taken at its bound
    reference_preview: bool = True  # eq. (P5); False tracks the reference as it is now
    fallback_bandwidth_rad_s: float = 2.0  # w_f of eq. (P6)
    observer_acceleration_psd: float = 0.1  # (rad/s^2)^2/Hz: what the model misses, eq. (P3)
    observer_map_psd: float = 0.01  # Nm^2/s random walk of the friction map's weights
    observer_offset_rate_psd: float = 0.01  # (Nm/s)^2/s random walk of d0'

    def __post_init__(self) -> None:
        if self.base == "predictor":
            raise ValueError("predictor: the base law cannot be the predictor itself")
        positive = ("inertia_nominal_kgm2", "prediction_step_s", "max_delay_s", "fallback_bandwidth_rad_s")
        for name in (
            *positive,
            "max_prediction_error_sigmas",
            "prediction_error_floor_deg",
            "prediction_error_window_s",
        ):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"predictor: {name} must be positive, got {getattr(self, name)}")
        for name in ("damping_nominal_nms", "max_jitter_s", "recover_s", "prediction_check_warmup_s"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"predictor: {name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.delay_quantile <= 1.0:
            raise ValueError(f"predictor: delay_quantile must be in [0, 1], got {self.delay_quantile}")
        if self.max_steps < 1 or self.delay_window < 1:
            raise ValueError("predictor: max_steps and delay_window must be >= 1")
        if self.max_recover_s < self.recover_s:
            raise ValueError(
                f"predictor: max_recover_s must be >= recover_s ({self.recover_s}), got {self.max_recover_s}"
            )

    def observer(self) -> ObserverParams:
        return ObserverParams(
            acceleration_psd=self.observer_acceleration_psd,
            map_psd=self.observer_map_psd,
            offset_rate_psd=self.observer_offset_rate_psd,
        )


class PredictorController(ControlLaw):
    name = "predictor"
    law_id = PREDICTOR_LAW_ID  # its own kernel (controller_node.predictor.kernel), not a branch of law_step

    def __init__(self, params: PredictorParams, base: ControlLaw, torque_limit_nm: float | None = None) -> None:
        super().__init__(torque_limit_nm)
        if not base.compiled or base.law_id == PREDICTOR_LAW_ID:  # its kernel runs it, by law_id
            raise ValueError(f"predictor: the base law {type(base).__name__} has no kernel")
        self.params = params
        self.base = base
        self.GAINS = (*GAIN_NAMES, *(f"base_{name}" for name in base.GAINS))  # the kernel's gains vector, by name
        self.observer = DisturbanceObserver(params.inertia_nominal_kgm2, params.damping_nominal_nms, params.observer())
        self.delays = DelayWindow(params.delay_window)
        self.timeline = CommandTimeline()
        self.predictions = np.zeros((3, PREDICTIONS))  # (target time, th_hat, sigma) awaiting their instant
        self.vector = np.zeros(P_SIZE)
        v, p = self.vector, params
        v[P_BASE_ID], v[P_BASE_LIMIT] = base.law_id, base.torque_limit
        v[P_STEP], v[P_MAX_STEPS] = p.prediction_step_s, p.max_steps
        v[P_QUANTILE], v[P_MAX_DELAY], v[P_MAX_JITTER] = p.delay_quantile, p.max_delay_s, p.max_jitter_s
        v[P_RECOVER], v[P_PREVIEW] = p.recover_s, float(p.reference_preview)
        v[P_FALLBACK_W] = p.fallback_bandwidth_rad_s
        v[P_MAX_ERROR], v[P_ERROR_WINDOW] = p.max_prediction_error_sigmas, p.prediction_error_window_s
        v[P_ERROR_PSD], v[P_ERROR_FLOOR] = p.observer_acceleration_psd, math.radians(p.prediction_error_floor_deg)
        v[P_ERROR_WARMUP] = p.prediction_check_warmup_s
        v[P_MAX_RECOVER], v[P_DELAY_CHECK] = p.max_recover_s, float(p.delay_check)
        self.reset()

    def reset(self) -> None:
        self.base.reset()
        self.observer.reset()
        self.delays.reset()
        self.timeline.reset()
        self._base_initial = np.asarray(self.base.initial_state(), dtype=np.float64)
        self.scalars = initial_scalars()
        self.state = np.zeros(len(self.GAINS))  # the gains, as the base class reads them (ControlLaw.gains)
        self._sample: WheelSample | None = None
        publish_gains(self.state, self.scalars, self.observer.z, self.base.state)
        # what _law hands the kernel: bound here, where arrays are (re)made (the kernel advances them in place), and
        # a plain tuple (numba's fast call from Python: controller_node.predictor.kernel)
        self._kernel_state = tuple(self.kernel_arrays())

    @property
    def compiled(self) -> bool:
        return type(self)._law is PredictorController._law and "_law" not in vars(self)  # not a test's spy

    def kernel_arrays(self) -> PredictorArrays:
        """The kernel's state (advanced in place)."""
        obs, base = self.observer, self.base
        return PredictorArrays(
            params=self.vector,
            scalars=self.scalars,
            gains=self.state,
            base_vector=base.vector,
            base_state=base.state,
            base_initial=self._base_initial,
            observer_vector=obs.vector,
            z=obs.z,
            cov=obs.cov,
            noise=obs._noise,
            prior=obs._prior,
            observer_flags=obs.flags,
            timeline=self.timeline.data,
            timeline_bounds=self.timeline.bounds,
            window=self.delays.values,
            window_bounds=self.delays.bounds,
            predictions=self.predictions,
        )

    # -- diagnostics -------------------------------------------------------------------------------------------

    @property
    def horizon_s(self) -> float:
        return float(self.scalars[S_HORIZON])

    @property
    def jitter_s(self) -> float:
        return float(self.scalars[S_JITTER])

    @property
    def mode(self) -> int:
        return int(self.scalars[S_MODE])

    @property
    def prediction_resets(self) -> int:
        return int(self.scalars[S_RESETS])

    @property
    def in_range_since(self) -> float | None:
        """Wheel time since which the delay is back in range, in the conservative mode (None: not in range)."""
        since = float(self.scalars[S_IN_RANGE_SINCE])
        return None if math.isnan(since) else since

    @property
    def reason(self) -> str:
        """Why the law is in its conservative mode ("" when it predicts)."""
        if self.mode != MODE_FALLBACK:
            return ""
        p, code, value = self.params, int(self.scalars[S_REASON]), float(self.scalars[S_REASON_VALUE])
        if code == REASON_DELAY:
            cause = f"delay {1e3 * value:.0f} ms beyond {1e3 * p.max_delay_s:.0f} ms"
        elif code == REASON_JITTER:
            cause = (
                f"delay jitter {1e3 * value:.0f} ms beyond {1e3 * p.max_jitter_s:.0f} ms"
                " (a play-out delay on the wheel removes it)"
            )
        elif code == REASON_PREDICTION:
            cause = (
                f"prediction error {value:.1f} sigma beyond {p.max_prediction_error_sigmas:g} (the samples no longer"
                " match the predictions: a wrong delay, clock or model)"
            )
        else:
            raise AssertionError(f"conservative mode without a reason (code {code})")
        return f"conservative mode: {cause}"

    def status(self) -> str:
        return self.reason

    def condition(self) -> str:
        """The conservative mode and its reason's code ("" predicting)."""
        return "" if self.mode != MODE_FALLBACK else f"conservative {int(self.scalars[S_REASON])}"

    def counters(self) -> dict[str, int]:
        """Samples answered predicting and in the conservative mode, entries into it by reason (since a reset)."""
        return {name: int(self.scalars[slot]) for name, slot in COUNTER_SLOTS.items()}

    # -- the law -----------------------------------------------------------------------------------------------

    def step(self, measurement: Measurement, reference: Reference, dt: float) -> ControlOutput:
        out = super().step(measurement, reference, dt)
        if self._sample is not None:  # record_command's kernel (timeline_add) on the timeline's two arrays only
            self.timeline.add(self._sample.seq, self._sample.stamp_s, out.torque)
        return out

    def _law(self, measurement: Measurement, reference: Reference, dt: float) -> tuple[float, float]:
        sample = self._sample = measurement.sample
        if sample is None:  # nothing to predict with: the base law as it is
            out = self.base.step(measurement, reference, dt)
            publish_gains(self.state, self.scalars, self.observer.z, self.base.state)
            return out.torque, out.diagnostics.surface
        return predictor_law(  # type: ignore[no-any-return]
            self._kernel_state,
            float(sample.seq),
            float(sample.stamp_s),
            float(sample.sensor_angle),
            float(sample.sensor_velocity),
            float(sample.applied_sample_seq),
            float(sample.applied_loop_delay_s),
            bool(sample.engaged),
            float(sample.age_s),
            float(reference.angle),
            float(reference.velocity),
            float(reference.acceleration),
            float(dt),
        )
