"""The ``predictor`` law in the offline closed loop: under delay, model mismatch and the encoder; beyond its range.

Short runs (10 s of sin(t) on the thesis plant), so each band is on the RMS
error after the start (t >= 5 s) and on "not lost" (no divergence, max error
under 45 deg); the 40 s targets of issue 9 are measured by
``benchmarks/predictor_targets.py``. The bands hold the measured values with
a margin of about 2-3x (docs/thesis-notes.md gives the measurements); every
one is far below what the best thesis law reaches at the same delay (it loses
the wheel beyond ~50 ms). Also: the play-out buffer turns jitter into a
constant loop delay; beyond its range the law says so and keeps the wheel
bounded; the same law code runs in the node core (``ControllerCore``).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from controller_node.registry import make_controller
from sim.scenarios import Conditions, RunSpec, run

BASE = Conditions(duration_s=10.0)


def late_rms_deg(outcome) -> float:
    r = outcome.result
    error = np.degrees(r.angle - r.reference_angle)[r.time >= 5.0]
    return float(np.sqrt(np.mean(error**2)))


def predictor_run(conditions: Conditions, **gains):
    return run(RunSpec("predictor", "predictor", gains), conditions)


def trace_csv(tmp_path) -> str:
    """A delay trace that wanders between 80 and 140 ms (a random walk of 0.1 s steps, seeded)."""
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 12.0, 0.1)
    delay = np.clip(0.11 + np.cumsum(rng.normal(0.0, 0.004, len(t))), 0.08, 0.14)
    path = tmp_path / "delay.csv"
    np.savetxt(path, np.column_stack([t, delay]), delimiter=",")
    return str(path)


CASES = {
    # name: (conditions, band on the RMS after 5 s, deg)
    "constant 179 ms": (replace(BASE, delay="const:0.179"), 0.5),
    "constant 300 ms": (replace(BASE, delay="const:0.3"), 1.5),
    "round trip 150 + 150 ms": (replace(BASE, delay="const:0.15", sensor_delay="const:0.15"), 2.0),
    "jitter 80-120 ms": (replace(BASE, delay="jitter:0.08:0.12"), 0.5),
    "J, B -20 % at 179 ms": (replace(BASE, delay="const:0.179", plant_inertia_kgm2=0.112, plant_damping_nms=0.64), 0.5),
    "J, B +20 % at 179 ms": (replace(BASE, delay="const:0.179", plant_inertia_kgm2=0.168, plant_damping_nms=0.96), 0.5),
    "encoder + Kalman at 179 ms": (replace(BASE, delay="const:0.179", sensor="encoder"), 1.5),
}


@pytest.mark.parametrize("name", list(CASES))
def test_predictor_tracks_through_the_delay(name):
    conditions, band = CASES[name]
    outcome = predictor_run(conditions)
    rms = late_rms_deg(outcome)
    print(f"\n{name}: RMS after 5 s {rms:.3f} deg (band {band}), max {outcome.metrics.max_error_deg:.2f} deg")
    assert outcome.result.diverged_at_s is None and outcome.metrics.max_error_deg < 45.0
    assert rms <= band
    assert np.nanmax(outcome.result.gains["mode"]) == 0.0  # in range: never the conservative mode


def test_predictor_tracks_a_delay_trace(tmp_path):
    outcome = predictor_run(replace(BASE, delay=f"trace:{trace_csv(tmp_path)}"))
    rms = late_rms_deg(outcome)
    print(f"\ntrace 80-140 ms: RMS after 5 s {rms:.3f} deg")
    assert outcome.result.diverged_at_s is None and rms <= 1.0


def test_thesis_law_loses_the_wheel_where_the_predictor_tracks():
    """The point of the law, in one pair: the tuned ARTDC at 179 ms (its own Lemma 3.3 bound) against the predictor."""
    conditions = replace(BASE, delay="const:0.179")
    artdc = run(RunSpec("artdc tuned", "artdc", {"omega": 20.0, "epsilon": 0.01, "alpha0": 500.0}), conditions)
    assert artdc.result.diverged_at_s is not None or artdc.metrics.max_error_deg >= 45.0
    assert late_rms_deg(predictor_run(conditions)) < 0.5


def test_without_delay_the_predictor_is_as_good_as_its_base_law():
    predictor = predictor_run(BASE)
    base = run(RunSpec("pid", "pid", {"kp": 168.0, "ki": 1120.0, "kd": 7.6}), BASE)  # the bandwidth20 preset
    assert predictor.metrics.rms_error_deg <= 1.2 * base.metrics.rms_error_deg


def test_playout_buffer_turns_jitter_into_a_constant_loop_delay():
    # the predictor: a law that tracks under this delay (a PID without prediction diverges within 0.5 s)
    outcome = predictor_run(replace(BASE, duration_s=2.0, delay="jitter:0.02:0.06", playout_delay_s=0.07))
    assert outcome.result.diverged_at_s is None
    delays = outcome.result.loop_delay_s[~np.isnan(outcome.result.loop_delay_s)]
    assert len(delays) > 1500 and np.allclose(delays, 0.07, atol=1e-9)
    jittered = predictor_run(replace(BASE, duration_s=2.0, delay="jitter:0.02:0.06"))
    spread = np.ptp(jittered.result.loop_delay_s[~np.isnan(jittered.result.loop_delay_s)])
    # without the buffer the jitter reaches the wheel (the newest-wins channel drops overtaken commands, so the
    # applied ones span less than the 40 ms injected: ~17 ms measured)
    assert spread > 0.01


@pytest.mark.parametrize(
    ("delay", "reason"), [("const:1.2", "delay 1200 ms beyond 1000 ms"), ("jitter:0.05:0.5", "delay jitter")]
)
def test_beyond_its_range_the_law_says_so_and_keeps_the_wheel_bounded(delay, reason):
    conditions = replace(BASE, duration_s=15.0, delay=delay)
    law = make_controller("predictor")
    from foundation.delay import parse_delay
    from handwheel_node.profiles import Sine
    from sim.closed_loop import ClosedLoop, SimConfig, simulate
    from wheel_node.plant import SbwPlant

    result = simulate(
        ClosedLoop(SbwPlant(), law, Sine(), command_delay=parse_delay(conditions.delay, seed=0)),
        SimConfig(conditions.duration_s),
    )
    mode = result.gains["mode"]
    print(
        f"\n{delay}: conservative mode {np.nanmean(mode):.0%} of the time, max |th| "
        f"{math.degrees(np.max(np.abs(result.angle))):.0f} deg; {law.status()}"
    )
    assert result.diverged_at_s is None
    assert np.nanmean(mode[result.time > 5.0]) > 0.9 and reason in law.status()
    assert np.max(np.abs(result.angle)) < math.radians(180.0)  # bounded: the reference spans +-57 deg
    assert law.gains()["mode"] == 1.0
