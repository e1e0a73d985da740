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
2. Model (eq. P1), ``controller_node.prediction``:
       J th'' + B_hat th' = tau - d,   d = d0(t) + f(th')
   with J, d0, its rate and the friction map f learned by the disturbance
   observer, an EKF of the plant augmented with them (eqs. P3-P4,
   ``controller_node.disturbance_observer``), from the raw sensor reading and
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
The hot-path equations are functions of floats and arrays
(``controller_node.prediction``; the observer's on its two arrays z, P), so a
move to numba (issue 12) is mechanical.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from controller_node.base import ControlLaw, tracking_error
from controller_node.delay_estimate import DelayWindow
from controller_node.disturbance_observer import DisturbanceObserver, ObserverParams
from controller_node.prediction import predict_state, preview_reference, torque_step_means
from foundation.signals import ControlOutput, Measurement, Reference, WheelSample

MODE_PREDICT, MODE_FALLBACK = 0, 1
_CAPACITY = 4096  # remembered commands (4 s at 1 kHz): more than any horizon in range
_MAX_INTERVAL_S = 0.05  # longer gaps between samples teach the observer nothing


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
    reference_preview: bool = True  # eq. (P5); False tracks the reference as it is now
    fallback_bandwidth_rad_s: float = 2.0  # w_f of eq. (P6)
    observer_acceleration_psd: float = 0.1  # (rad/s^2)^2/Hz: what the model misses, eq. (P3)
    observer_map_psd: float = 0.01  # Nm^2/s random walk of the friction map's weights
    observer_offset_rate_psd: float = 0.01  # (Nm/s)^2/s random walk of d0'

    def __post_init__(self) -> None:
        if self.base == "predictor":
            raise ValueError("predictor: the base law cannot be the predictor itself")
        for name in ("inertia_nominal_kgm2", "prediction_step_s", "max_delay_s", "fallback_bandwidth_rad_s"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"predictor: {name} must be positive, got {getattr(self, name)}")
        for name in ("damping_nominal_nms", "max_jitter_s", "recover_s"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"predictor: {name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.delay_quantile <= 1.0:
            raise ValueError(f"predictor: delay_quantile must be in [0, 1], got {self.delay_quantile}")
        if self.max_steps < 1 or self.delay_window < 1:
            raise ValueError("predictor: max_steps and delay_window must be >= 1")

    def observer(self) -> ObserverParams:
        return ObserverParams(
            acceleration_psd=self.observer_acceleration_psd,
            map_psd=self.observer_map_psd,
            offset_rate_psd=self.observer_offset_rate_psd,
        )


class CommandTimeline:
    """The commands sent, by the sample they answer: stamp, torque, and (once reported) when each acted."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.seq = np.zeros(2 * _CAPACITY, dtype=np.int64)
        self.stamp = np.zeros(2 * _CAPACITY)
        self.torque = np.zeros(2 * _CAPACITY)
        self.start = self.end = 0  # live entries [start, end), seq increasing

    def add(self, seq: int, stamp_s: float, torque: float) -> None:
        if self.end > self.start and self.seq[self.end - 1] >= seq:  # the same sample answered again
            if self.seq[self.end - 1] == seq:
                self.torque[self.end - 1] = torque
            return
        if self.end == len(self.seq):  # compact: keep the newest _CAPACITY entries
            keep = slice(max(self.start, self.end - _CAPACITY), self.end)
            n = keep.stop - keep.start
            for array in (self.seq, self.stamp, self.torque):
                array[:n] = array[keep]
            self.start, self.end = 0, n
        self.seq[self.end], self.stamp[self.end], self.torque[self.end] = seq, stamp_s, torque
        self.end += 1

    def find(self, seq: int) -> int:
        """Index of the entry answering ``seq``, or -1."""
        i = self.start + int(np.searchsorted(self.seq[self.start : self.end], seq))
        return i if i < self.end and self.seq[i] == seq else -1

    def forget_before(self, index: int) -> None:
        self.start = max(self.start, index)


@dataclass
class _Applied:
    """The command in force, as the wheel last reported it."""

    seq: int = 0
    torque: float = 0.0
    time_s: float = -math.inf  # when it started acting (wheel clock)


class PredictorController(ControlLaw):
    name = "predictor"

    def __init__(self, params: PredictorParams, base: ControlLaw, torque_limit_nm: float | None = None) -> None:
        super().__init__(torque_limit_nm)
        self.params = params
        self.base = base
        self.observer = DisturbanceObserver(params.inertia_nominal_kgm2, params.damping_nominal_nms, params.observer())
        self.delays = DelayWindow(params.delay_window)
        self.timeline = CommandTimeline()
        self.reset()

    def reset(self) -> None:
        self.base.reset()
        self.observer.reset()
        self.delays.reset()
        self.timeline.reset()
        self._applied = _Applied()
        self._previous_stamp = -math.inf
        self._predictions: deque[tuple[float, float]] = deque()  # (target time, predicted th)
        self._prediction_error_sq = 0.0  # rolling mean square of th - th_hat at the predicted instant, rad^2
        self.horizon_s = 0.0
        self.jitter_s = 0.0
        self.mode = MODE_PREDICT
        self.reason = ""
        self._in_range_since: float | None = None
        self.prediction_resets = 0
        self._sample: WheelSample | None = None
        self._interval_torque = 0.0  # the torque in force at the previous sample

    def gains(self) -> dict[str, float]:
        return {
            "horizon_ms": 1e3 * self.horizon_s,
            "delay_jitter_ms": 1e3 * self.jitter_s,
            "prediction_error_deg": math.degrees(math.sqrt(self._prediction_error_sq)),
            "disturbance_nm": self.observer.offset,
            "mode": float(self.mode),
            "prediction_resets": float(self.prediction_resets),
            **{f"base_{k}": v for k, v in self.base.gains().items()},
        }

    def status(self) -> str:
        return self.reason if self.mode == MODE_FALLBACK else ""

    def step(self, measurement: Measurement, reference: Reference, dt: float) -> ControlOutput:
        out = super().step(measurement, reference, dt)
        if self._sample is not None:
            self.timeline.add(self._sample.seq, self._sample.stamp_s, out.torque)
        return out

    # -- the law -----------------------------------------------------------------------------------------------

    def _law(self, measurement: Measurement, reference: Reference, dt: float) -> tuple[float, float]:
        sample = self._sample = measurement.sample
        if sample is None:  # nothing to predict with: the base law as it is
            out = self.base.step(measurement, reference, dt)
            return out.torque, out.diagnostics.surface
        self._record_applied(sample)
        self._observe(sample)
        self._score_prediction(sample.stamp_s, self.observer.angle)
        first_pending = self._first_pending()
        horizon = self._horizon(sample, first_pending)
        self._choose_mode(sample.stamp_s, horizon)
        angle, velocity = self._predict(sample, horizon, first_pending)
        if not (math.isfinite(angle) and math.isfinite(velocity)):
            self.prediction_resets += 1
            self.observer.reset()
            self.observer.start(sample.sensor_angle, sample.sensor_velocity)
            angle, velocity = self.observer.angle, self.observer.velocity
        self._predictions.append((sample.stamp_s + horizon, angle))
        ahead = horizon if math.isnan(sample.age_s) else max(0.0, horizon - sample.age_s)
        if self.params.reference_preview and ahead > 0.0:
            ref = reference
            reference = Reference(*preview_reference(ref.angle, ref.velocity, ref.acceleration, ahead))
        predicted = Measurement(angle, velocity)
        if self.mode == MODE_FALLBACK:
            return self._fallback(predicted, reference, horizon)
        out = self.base.step(predicted, reference, dt)
        return out.torque, out.diagnostics.surface

    def _record_applied(self, sample: WheelSample) -> None:
        """Take in the wheel's report of the command in force (each applied command's delay enters once)."""
        seq = sample.applied_sample_seq
        if seq == 0 or seq == self._applied.seq:
            return
        timeline = self.timeline
        index = timeline.find(seq)
        if index < 0:  # not ours (sent before a reset or a switch of law): its torque is unknown
            self._applied = _Applied(seq, self._applied.torque, sample.stamp_s)
            return
        stamp = float(timeline.stamp[index])
        self.delays.add(sample.applied_loop_delay_s)
        self._applied = _Applied(seq, float(timeline.torque[index]), stamp + sample.applied_loop_delay_s)
        timeline.forget_before(index)

    def _observe(self, sample: WheelSample) -> None:
        """Eqs. (P3)-(P4) over the interval since the previous sample, under the applied-torque timeline."""
        obs = self.observer
        t0, self._previous_stamp = self._previous_stamp, sample.stamp_s
        torque_before, self._interval_torque = self._interval_torque, self._applied.torque
        h = sample.stamp_s - t0
        if not (obs.initialised and sample.engaged and 0.0 < h <= _MAX_INTERVAL_S):
            obs.start(sample.sensor_angle, sample.sensor_velocity)  # the torque was not ours, or too long ago
            return
        switch = min(max(self._applied.time_s - t0, 0.0), h)  # the new command acted from here
        obs.propagate(h, torque_before, switch, self._applied.torque)
        obs.correct(sample.sensor_angle, sample.sensor_velocity)

    def _horizon(self, sample: WheelSample, first_pending: int) -> float:
        """H: when the command computed now will act, counted from the sample's stamp."""
        delays = self.delays
        horizon = 0.0
        if len(delays):
            self.jitter_s = delays.quantile(0.9) - delays.quantile(0.1)
            horizon = delays.quantile(self.params.delay_quantile)
        if first_pending < self.timeline.end:  # pending commands have been waiting at least this long
            horizon = max(horizon, sample.stamp_s - float(self.timeline.stamp[first_pending]))
        self.horizon_s = horizon
        return horizon

    def _predict(self, sample: WheelSample, horizon: float, first_pending: int) -> tuple[float, float]:
        """Eq. (P2): x_hat(t_k + H) from the observer's estimate, under the torques in force and pending."""
        obs = self.observer
        if horizon <= 0.0:
            return obs.angle, obs.velocity
        p = self.params
        timeline = self.timeline
        pending = slice(first_pending, timeline.end)
        now = sample.stamp_s
        breaks = np.concatenate(([0.0], np.maximum(timeline.stamp[pending] + horizon - now, 0.0)))
        torques = np.concatenate(([self._applied.torque], timeline.torque[pending]))
        steps = min(p.max_steps, max(1, math.ceil(horizon / p.prediction_step_s)))
        means = torque_step_means(breaks, torques, (horizon / steps) * np.arange(steps + 1.0))
        return predict_state(
            obs.angle,
            obs.velocity,
            means,
            horizon / steps,
            obs.inertia,
            p.damping_nominal_nms,
            obs.offset,
            obs.offset_rate,
            obs.weights,
            obs.params.map_scale_rad_s,
            obs.params.map_spacing,
        )

    def _first_pending(self) -> int:
        """Index of the oldest command not yet reported applied (the entry after the one in force)."""
        index = self.timeline.find(self._applied.seq) if self._applied.seq else -1
        return index + 1 if index >= 0 else self.timeline.start

    def _score_prediction(self, now: float, angle: float) -> None:
        """Compare this sample with the prediction made for its instant (rolling mean square over ~1 s)."""
        predictions = self._predictions
        match = None
        while predictions and predictions[0][0] <= now + 5e-4:
            match = predictions.popleft()
        if match is not None and now - match[0] < 2e-3:
            self._prediction_error_sq += 1e-3 * ((angle - match[1]) ** 2 - self._prediction_error_sq)

    # -- degrade, never diverge --------------------------------------------------------------------------------

    def _choose_mode(self, now: float, horizon: float) -> None:
        p = self.params
        reason = ""
        if horizon > p.max_delay_s:
            reason = f"delay {1e3 * horizon:.0f} ms beyond {1e3 * p.max_delay_s:.0f} ms"
        elif self.jitter_s > p.max_jitter_s:
            reason = (
                f"delay jitter {1e3 * self.jitter_s:.0f} ms beyond {1e3 * p.max_jitter_s:.0f} ms"
                " (a play-out delay on the wheel removes it)"
            )
        if reason:
            self.mode, self.reason, self._in_range_since = MODE_FALLBACK, f"conservative mode: {reason}", None
            return
        if self.mode == MODE_FALLBACK:
            if self._in_range_since is None:
                self._in_range_since = now
            if now - self._in_range_since >= p.recover_s:
                self.mode, self.reason = MODE_PREDICT, ""
                self.base.reset()

    def _fallback(self, predicted: Measurement, reference: Reference, horizon: float) -> tuple[float, float]:
        """Eq. (P6): the model's feedforward and a low-gain feedback on the predicted state."""
        p, obs = self.params, self.observer
        e, e_dot, _ = tracking_error(predicted.angle, predicted.velocity, reference.angle, reference.velocity)
        w = p.fallback_bandwidth_rad_s
        inertia = obs.inertia
        disturbance = obs.disturbance(reference.velocity) + obs.offset_rate * horizon  # d0 + f at the instant
        feedforward = inertia * reference.acceleration + p.damping_nominal_nms * reference.velocity + disturbance
        return feedforward - inertia * w * w * (e + 2.0 * e_dot / w), e
