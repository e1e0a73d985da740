"""The ``predictor`` law's parts without a closed loop: its model equations, observer, delay statistics, timeline.

- the friction map's grid, the exact mean torque of a zero-order-held schedule;
- prediction (eq. P2) against the plant over a horizon on known torques, with
  the true friction on the map and with what the observer learned;
- the observer's covariance propagation against its dense matrix form, and
  what it learns (offset, inertia);
- the delay window's quantiles, the command timeline;
- without a wheel-sample record the law is its base law;
- the controller node's core hands the law the wheel's sample record.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pytest import approx

from controller_node.core import ControllerCore
from controller_node.laws.pid import PidController
from controller_node.predictor.delay_estimate import DelayWindow
from controller_node.predictor.law import CommandTimeline, PredictorController, PredictorParams
from controller_node.predictor.observer import D0, RATE, TH, B, DisturbanceObserver, ObserverParams, V, W
from controller_node.predictor.prediction import (
    map_position,
    map_slope,
    map_value,
    predict_state,
    preview_reference,
    torque_step_means,
)
from controller_node.registry import make_controller
from foundation.messages import HandwheelCommand, WheelState
from foundation.signals import Measurement, Reference, WheelSample
from wheel_node.plant import PlantParams, PlantState, SbwPlant

OBS = ObserverParams()
SCALE, SPACING, KNOTS = OBS.map_scale_rad_s, OBS.map_spacing, OBS.map_knots


def grid(horizon: float, steps: int) -> np.ndarray:
    """The edges of ``steps`` equal steps over [0, horizon]."""
    return np.linspace(0.0, horizon, steps + 1)


def knot_velocities() -> np.ndarray:
    return SCALE * np.sinh((np.arange(KNOTS) - KNOTS // 2) * SPACING)


# --- the friction map and the torque schedule ---------------------------------------------------------------


def test_map_interpolates_its_knots_and_holds_beyond_the_ends():
    weights = np.linspace(-3.0, 5.0, KNOTS) ** 2
    for i, v in enumerate(knot_velocities()):
        assert map_value(v, weights, SCALE, SPACING) == approx(weights[i], abs=1e-9)
    v0, v1 = knot_velocities()[20:22]
    assert map_value(0.5 * (v0 + v1), weights, SCALE, SPACING) == approx(
        0.5 * (weights[20] + weights[21]), rel=0.05
    )  # linear in asinh(v), nearly linear in v between close knots
    assert map_value(1e3, weights, SCALE, SPACING) == weights[-1]
    assert map_value(-1e3, weights, SCALE, SPACING) == weights[0]
    assert map_position(0.0, SCALE, SPACING, KNOTS) == (KNOTS // 2, 0.0)
    slope = map_slope(0.5 * (v0 + v1), weights, SCALE, SPACING)
    h = 1e-7
    fd = (
        map_value(0.5 * (v0 + v1) + h, weights, SCALE, SPACING)
        - map_value(0.5 * (v0 + v1) - h, weights, SCALE, SPACING)
    ) / (2 * h)
    assert slope == approx(fd, rel=1e-5)


def test_torque_step_means_are_exact_for_a_zero_order_held_schedule():
    rng = np.random.default_rng(3)
    breaks = np.concatenate(([0.0], np.sort(rng.uniform(0.0, 0.25, 40))))
    torques = rng.normal(size=len(breaks))
    horizon, steps = 0.3, 7
    fine = np.linspace(0.0, horizon, 300_001)[:-1] + 0.5e-6  # midpoints of 1 us cells
    held = torques[np.searchsorted(breaks, fine, side="right") - 1]
    expected = held.reshape(steps, -1).mean(axis=1) if 300_000 % steps == 0 else None
    means = torque_step_means(breaks, torques, grid(horizon, steps))
    edges = np.linspace(0.0, horizon, steps + 1)
    for k in range(steps):
        inside = (fine >= edges[k]) & (fine < edges[k + 1])
        assert means[k] == approx(held[inside].mean(), abs=2e-4)
    if expected is not None:
        assert means == approx(expected, abs=2e-4)


def test_torque_step_means_equal_the_cumulative_integral_interpolated():
    """Bit for bit the vector form (np.cumsum, np.interp): breaks repeated at 0 and mid-way, edges on breaks."""
    rng = np.random.default_rng(8)
    step = 0.004
    for pending in (0, 1, 3, 12):
        breaks = np.concatenate(([0.0, 0.0], np.sort(np.round(rng.uniform(0.0, 0.03, pending), 3)), [0.008]))
        breaks = np.sort(breaks)
        torques = rng.normal(size=len(breaks))
        for steps in (1, 2, 5, 9):
            edges = step * np.arange(steps + 1, dtype=float)
            knots = np.append(breaks, max(edges[-1], breaks[-1]) + 1.0)
            cumulative = np.concatenate(([0.0], np.cumsum(torques * np.diff(knots))))
            integral = np.interp(edges, knots, cumulative)
            expected = (integral[1:] - integral[:-1]) / (edges[1:] - edges[:-1])
            assert torque_step_means(breaks, torques, edges).tolist() == expected.tolist()


def test_reference_preview_is_the_second_order_hold():
    assert preview_reference(1.0, 2.0, 3.0, 0.5) == approx((1.0 + 1.0 + 0.375, 2.0 + 1.5, 3.0))
    # for sin(t) the remainder is at most H^3 / 6
    for t in (0.3, 1.7, 4.0):
        angle, _, _ = preview_reference(math.sin(t), math.cos(t), -math.sin(t), 0.3)
        assert abs(angle - math.sin(t + 0.3)) <= 0.3**3 / 6.0


# --- prediction against the plant ----------------------------------------------------------------------------


def run_plant(t0: float, state: PlantState, torques: np.ndarray, params: PlantParams | None = None) -> SbwPlant:
    plant = SbwPlant(params or PlantParams(), state)
    for k, tau in enumerate(torques):
        for j in range(4):
            plant.step(t0 + k * 1e-3 + j * 2.5e-4, float(tau), 2.5e-4)
    return plant


@pytest.mark.parametrize("horizon", [0.179, 0.3, 0.6])
@pytest.mark.parametrize(("t0", "angle", "velocity"), [(3.0, 0.2, 0.9), (10.0, -0.5, 0.05), (20.0, 0.1, -0.3)])
def test_prediction_with_the_true_model_matches_the_plant(horizon, t0, angle, velocity):
    """Eq. (P2) with d0, d0' and f taken from the plant: only the map's interpolation and the integrator differ."""
    truth = SbwPlant()
    weights = np.array([truth.friction(v) - truth.friction(0.0) for v in knot_velocities()])
    offset = truth.friction(0.0) + truth.disturbance(t0)
    rate = (truth.disturbance(t0 + 1e-3) - truth.disturbance(t0)) / 1e-3
    n = round(horizon / 1e-3)
    torques = 2.0 + 3.0 * np.sin(7e-3 * np.arange(n)) + np.random.default_rng(1).normal(0.0, 0.3, n)
    plant = run_plant(t0, PlantState(angle, velocity), torques)
    steps = math.ceil(horizon / PredictorParams().prediction_step_s)
    means = torque_step_means(1e-3 * np.arange(n), torques, grid(horizon, steps))
    th, v = predict_state(angle, velocity, means, horizon / steps, 0.14, 0.8, offset, rate, weights, SCALE, SPACING)
    assert math.degrees(abs(th - plant.angle)) < 0.1
    assert abs(v - plant.velocity) < 0.01


def pid_run(params: PlantParams, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """A PID-controlled plant tracking sin(t) without delay: its states (th, th') and torques per 1 ms tick."""
    plant, pid = SbwPlant(params), PidController()
    n = round(seconds / 1e-3)
    states, torques = np.empty((n, 2)), np.empty(n)
    for k in range(n):
        t = k * 1e-3
        states[k] = plant.angle, plant.velocity
        ref = Reference(math.sin(t), math.cos(t), -math.sin(t))
        torques[k] = tau = pid.step(Measurement(plant.angle, plant.velocity), ref, 1e-3).torque
        for j in range(4):
            plant.step(t + j * 2.5e-4, tau, 2.5e-4)
    return states, torques


def feed(observer: DisturbanceObserver, states: np.ndarray, torques: np.ndarray, start: int, stop: int) -> None:
    """Samples start..stop-1 into the observer (exact state), each interval under the torque applied in it."""
    for k in range(start, stop):
        if k == 0:
            observer.start(*states[0])
        else:
            observer.propagate(1e-3, torques[k - 1], 0.0, torques[k - 1])
            observer.correct(*states[k])


@pytest.mark.parametrize(
    "params",
    [
        PlantParams(),
        PlantParams(inertia_kgm2=0.112, damping_nms=0.64),
        PlantParams(inertia_kgm2=0.168, damping_nms=0.96),
    ],
    ids=["thesis", "J,B -20%", "J,B +20%"],
)
def test_prediction_with_the_learned_model_matches_the_plant(params):
    """From 8 s on, at instants 97 ms apart, the model the observer has learned by then predicts the plant's motion
    under the torques applied next: RMS error under 0.4 deg over 179 ms and 1 deg over 300 ms (``-s`` prints the
    errors); a disturbance held at its present value (no friction map, no ramp) misses by over twice that."""
    states, torques = pid_run(params, 12.0)
    for horizon, band in ((0.179, 0.4), (0.3, 1.0)):
        n, steps = round(horizon / 1e-3), math.ceil(horizon / PredictorParams().prediction_step_s)
        observer = DisturbanceObserver(0.14, 0.8)
        feed(observer, states, torques, 0, 8000)
        errors, held_errors, k = [], [], 8000
        for start in range(8000, len(torques) - n, 97):
            feed(observer, states, torques, k, start + 1)
            k = start + 1
            angle, velocity = observer.angle, observer.velocity
            plant = run_plant(start * 1e-3, PlantState(*states[start]), torques[start : start + n], params)
            means = torque_step_means(1e-3 * np.arange(n), torques[start : start + n], grid(horizon, steps))
            h, j, w = horizon / steps, observer.inertia, observer.weights
            d0, rate = observer.offset, observer.offset_rate
            th, _ = predict_state(angle, velocity, means, h, j, 0.8, d0, rate, w, SCALE, SPACING)
            errors.append(th - plant.angle)
            held = observer.disturbance(velocity)
            th_held, _ = predict_state(angle, velocity, means, h, j, 0.8, held, 0.0, np.zeros(KNOTS), SCALE, SPACING)
            held_errors.append(th_held - plant.angle)
        rms, rms_held = (math.degrees(math.sqrt(np.mean(np.square(e)))) for e in (errors, held_errors))
        print(f"\n{1e3 * horizon:.0f} ms prediction RMS error: learned model {rms:.3f} deg, held {rms_held:.3f} deg")
        assert rms < band
        assert rms_held > 2.0 * rms


# --- the observer ---------------------------------------------------------------------------------------------


def test_observer_covariance_propagation_is_f_p_f_transpose_plus_q():
    observer = DisturbanceObserver(0.14, 0.8)
    observer.start(0.1, 0.3)
    rng = np.random.default_rng(0)
    n = len(observer.z)
    a = 0.1 * rng.normal(size=(n, n))
    center = W + KNOTS // 2
    cov = a @ a.T + 0.01 * np.eye(n)
    cov[center, :] = cov[:, center] = 0.0
    observer.cov = cov.copy()
    observer.z[W:] = 0.3 * rng.normal(size=KNOTS)
    observer.z[center] = 0.0
    z = observer.z.copy()
    h, before, switch, after = 1e-3, 1.0, 4e-4, 1.5
    b, v0 = z[B], z[V]
    weights = z[W:].copy()
    index, frac = map_position(v0, SCALE, SPACING, KNOTS)
    mean = (before * switch + after * (h - switch)) / h
    net = mean - 0.8 * v0 - z[D0] - map_value(v0, weights, SCALE, SPACING)
    f = np.eye(n)
    row = {V: -h * b * (0.8 + map_slope(v0, weights, SCALE, SPACING)), D0: -h * b, B: h * net}
    row[W + index], row[W + index + 1] = -h * b * (1 - frac), -h * b * frac
    for j, c in row.items():
        f[V, j] += c
        if j != V:
            f[TH, j] += 0.5 * h * c
    f[TH, V] += h
    f[D0, RATE] += h
    q = np.zeros((n, n))
    psd = OBS.acceleration_psd
    q[TH, TH], q[TH, V], q[V, TH] = psd * h**3 / 3, psd * h * h / 2, psd * h * h / 2
    expected = f @ cov @ f.T + q
    np.fill_diagonal(
        expected,
        np.diag(expected) + np.minimum(observer._noise * h, np.maximum(observer._prior - np.diag(expected), 0.0)),
    )
    observer.propagate(h, before, switch, after)
    assert observer.cov == approx(expected, abs=1e-12)
    assert observer.cov[center].max() == 0.0  # f(0) stays pinned


@pytest.mark.parametrize("inertia", [0.112, 0.168])
def test_observer_learns_the_inertia_and_the_offset(inertia):
    """Exactly without the Stribeck term; with it, within 15 % (biased high): the map cannot follow the steep,
    locally destabilising band near standstill and b takes up the rest."""
    truth = SbwPlant()
    for stribeck, tolerance in ((0.0, 0.02), (1.0, 0.15)):
        states, torques = pid_run(PlantParams(inertia_kgm2=inertia, stribeck_nm=stribeck), 8.0)
        observer = DisturbanceObserver(0.14, 0.8)
        feed(observer, states, torques, 0, len(torques))
        print(f"\nJ {inertia} kg m^2, Stribeck {stribeck:g} Nm: learned {observer.inertia:.4f}")
        assert observer.inertia == approx(inertia, rel=tolerance)
    assert observer.offset == approx(truth.friction(0.0) + truth.disturbance(8.0), abs=0.3)
    assert map_value(0.0, observer.weights, SCALE, SPACING) == 0.0


def test_encoder_only_observer_estimates_the_velocity_better_than_the_model_free_kalman_filter():
    """From the encoder angle alone, the observer's velocity (driven by the torque it knows was applied) beats the
    loop's constant-velocity Kalman filter on the same readings by over 2x (``-s`` prints both): the prediction
    multiplies a velocity error by the horizon."""
    from controller_node.estimation.estimator import VelocityEstimator
    from wheel_node.sensor import Encoder

    plant, pid, encoder, kalman = SbwPlant(), PidController(), Encoder(), VelocityEstimator()
    observer = DisturbanceObserver(0.14, 0.8)
    errors, kalman_errors, tau = [], [], 0.0
    for k in range(8000):
        t = k * 1e-3
        reading = encoder.read(plant.angle)
        if k == 0:
            observer.start(reading, math.nan)
        else:
            observer.propagate(1e-3, tau, 0.0, tau)
            observer.correct(reading, math.nan)
        _, kalman_velocity = kalman.step(reading, 1e-3 if k else 0.0)
        if k > 3000:
            errors.append(observer.velocity - plant.velocity)
            kalman_errors.append(kalman_velocity - plant.velocity)
        ref = Reference(math.sin(t), math.cos(t), -math.sin(t))
        tau = pid.step(Measurement(plant.angle, plant.velocity), ref, 1e-3).torque
        for j in range(4):
            plant.step(t + j * 2.5e-4, tau, 2.5e-4)
    rms, rms_kalman = (math.sqrt(np.mean(np.square(e))) for e in (errors, kalman_errors))
    print(f"\nvelocity RMS error from the encoder: observer {rms:.4f} rad/s, constant-velocity Kalman {rms_kalman:.4f}")
    assert rms < 0.5 * rms_kalman


# --- delay statistics and the timeline ------------------------------------------------------------------------


def test_delay_window_quantiles_over_the_newest_values():
    window = DelayWindow(5)
    assert window.quantile(0.5) == 0.0 and len(window) == 0
    for d in (0.1, 0.5, 0.2, 0.4, 0.3):
        window.add(d)
    assert (window.quantile(0.0), window.quantile(0.5), window.quantile(1.0)) == (0.1, 0.3, 0.5)
    window.add(0.9)  # 0.1 leaves
    assert (window.quantile(0.0), window.quantile(1.0), window.newest) == (0.2, 0.9, 0.9)
    with pytest.raises(ValueError):
        DelayWindow(0)


def test_full_delay_window_keeps_the_newest_values_sorted():
    """Ties, a constant run and values leaving for larger and for smaller ones: the sorted row is the newest N."""
    rng = np.random.default_rng(5)
    delays = np.concatenate([np.round(rng.uniform(0.0, 0.02, 400), 3), np.full(60, 0.011), rng.uniform(0, 0.1, 200)])
    window = DelayWindow(37)
    for k, d in enumerate(delays):
        window.add(float(d))
        newest = sorted(float(x) for x in delays[max(0, k - 36) : k + 1])
        assert list(window.values[1, : len(window)]) == newest
        assert window.newest == float(d)


def test_timeline_finds_answers_overwrites_repeats_and_compacts():
    timeline = CommandTimeline()
    for seq in range(1, 10_001):
        timeline.add(seq, seq * 1e-3, float(seq))
        if seq % 7 == 0:
            timeline.forget_before(timeline.find(seq - 3))
    index = timeline.find(9_999)
    assert index >= 0 and timeline.torque[index] == 9_999.0 and timeline.stamp[index] == approx(9.999)
    assert timeline.find(10) == -1  # forgotten
    timeline.add(10_000, 10.0, -1.0)  # the same sample answered again: the newest torque is what acts
    assert timeline.torque[timeline.find(10_000)] == -1.0
    timeline.add(5, 0.005, 2.0)  # older than the newest: ignored
    assert timeline.find(5) == -1
    assert timeline.end - timeline.start <= 4096


# --- the law's interface ----------------------------------------------------------------------------------------


def test_without_a_sample_record_the_predictor_is_its_base_law():
    predictor = make_controller("predictor")
    pid = PidController(predictor.base.params)  # a twin of its base law (the PID at 20 rad/s)
    assert pid.params.kp == approx(168.0)
    for k in range(50):
        m, r = Measurement(0.1 * math.sin(k / 7), 0.2), Reference(0.05 * k, 0.1)
        assert predictor.step(m, r, 1e-3).torque == pid.step(m, r, 1e-3).torque


def test_predictor_params_are_validated():
    for bad, match in (
        ({"base": "predictor"}, "cannot be the predictor"),
        ({"max_delay_s": 0.0}, "max_delay_s"),
        ({"delay_quantile": 1.5}, "delay_quantile"),
        ({"max_steps": 0}, "max_steps"),
    ):
        with pytest.raises(ValueError, match=match):
            PredictorParams(**bad)
    with pytest.raises(ValueError, match="unknown base law 'nope'"):
        make_controller("predictor", {"base": "nope"})
    assert (
        make_controller("predictor", {"base": "artdc", "base_preset": "tuned", "max_steps": "90"}).base.params.omega
        == 20.0
    )


def test_controller_core_hands_the_law_the_wheel_sample():
    seen: list[WheelSample] = []

    class Spy(PredictorController):
        def _law(self, measurement, reference, dt):
            seen.append(measurement.sample)
            return super()._law(measurement, reference, dt)

    core = ControllerCore("predictor")
    core.law = Spy(PredictorParams(), PidController())
    core.on_reference(HandwheelCommand(seq=1, stamp_ns=1, angle_rad=0.1), 5_000_000_000)  # fresh: commanding
    state = WheelState(
        seq=7,
        stamp_ns=5_000_000_000,
        measured_angle_rad=0.25,
        applied_sample_seq=5,
        loop_delay_s=0.012,
        watchdog="fault",
    )
    assert core.on_state(state, 5_000_100_000) is not None
    sample = seen[-1]
    assert (sample.seq, sample.stamp_s, sample.sensor_angle) == (7, 5.0, 0.25)
    assert (sample.applied_sample_seq, sample.applied_loop_delay_s, sample.engaged) == (5, 0.012, False)
    assert math.isnan(sample.sensor_velocity) and math.isnan(sample.age_s)


def test_controller_core_reports_a_delay_beyond_range_in_the_law_status():
    """The node's status detail is ``law.status()``: fed a wheel that applies each command 1.3 s after its
    sample (beyond the law's 1 s), the core's law says so and runs its conservative mode."""
    core = ControllerCore("predictor")
    lag = 1300  # samples of 1 ms
    for k in range(1, 1600):
        core.on_reference(HandwheelCommand(seq=k, stamp_ns=k * 1_000_000, angle_rad=0.0), k * 1_000_000)  # fresh
        applied = k - lag if k > lag else 0
        state = WheelState(
            seq=k,
            stamp_ns=k * 1_000_000,
            measured_angle_rad=0.0,
            applied_sample_seq=applied,
            loop_delay_s=1.3 if applied else 0.0,
            watchdog="engaged",
        )
        assert core.on_state(state, k * 1_000_000 + 100_000) is not None
    assert core.law.gains()["mode"] == 1.0
    assert "delay 1300 ms beyond 1000 ms" in core.law.status()
    assert core.law.condition() == "conservative 1"  # the mode and its reason, without the figure the node logs
    core.law.reset()
    assert core.law.condition() == core.law.status() == ""
