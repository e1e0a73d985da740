"""Every registered control law in the offline closed loop (``sim.closed_loop``), plus Table 2.

One parametrized set of properties runs over ``controller_names()`` with the
registry's default gains and exact state feedback on th^d = sin(t): the run
stays finite and bounded, it is reproducible (``simulate`` resets every peer),
and a torque limit is honoured and flagged. The horizon is 3 s: with the
thesis's chapter-3 gains (as written) the ARTDC/AROLC error starts to grow
after about 4 s even without delay, which is a property of those gains, not of
the loop. Then the chapter-2 claims: the lambda = 100 law tracks sin(t) within
1 deg RMS, and the RMS errors order as in Table 2.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from controller_node.registry import controller_names, make_controller
from handwheel_node.profiles import Sine
from sim.closed_loop import ClosedLoop, SimConfig, SimResult, simulate
from sim.scenarios import TABLE_2, Conditions, run
from wheel_node.actuator import Actuator, ActuatorLimits
from wheel_node.plant import SbwPlant

NAMES = controller_names()
CONFIG = SimConfig(duration_s=3.0)


def sine_loop(name: str, torque_limit_nm: float | None = None, actuator: Actuator | None = None) -> ClosedLoop:
    return ClosedLoop(
        SbwPlant(),
        make_controller(name, torque_limit_nm=torque_limit_nm),
        Sine(),
        actuator=actuator or Actuator(),
    )


def assert_same_result(a: SimResult, b: SimResult) -> None:
    for f in dataclasses.fields(SimResult):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "gains":
            assert x.keys() == y.keys()
            for key in x:
                assert_array_equal(x[key], y[key], err_msg=f"gain {key}")
        elif isinstance(x, np.ndarray):
            assert_array_equal(x, y, err_msg=f.name)
        else:
            assert x == y, f.name


@pytest.mark.parametrize("name", NAMES)
def test_sine_tracking_stays_finite_and_bounded(name):
    res = simulate(sine_loop(name), CONFIG)
    assert res.diverged_at_s is None
    assert len(res.time) == CONFIG.ticks
    for array in (res.angle, res.velocity, res.torque_applied, res.surface, *res.gains.values()):
        assert np.all(np.isfinite(array))
    error = np.abs(res.angle - res.reference_angle)
    assert error.max() < 1.5  # rad, against a 1 rad reference
    assert error[-1000:].max() < 0.25  # the last second still tracks
    assert np.abs(res.velocity).max() < 50.0


@pytest.mark.parametrize("name", NAMES)
def test_rerun_is_identical(name):
    """The second run on the same objects starts from reset peers; a fresh loop gives the same."""
    loop = sine_loop(name)
    first = simulate(loop, CONFIG)
    second = simulate(loop, CONFIG)
    assert_same_result(first, second)
    assert_same_result(first, simulate(sine_loop(name), CONFIG))


@pytest.mark.parametrize("limit", [15.0, 1.0])
@pytest.mark.parametrize("name", NAMES)
def test_controller_torque_limit_is_honoured_and_flagged(name, limit):
    loop = sine_loop(name, torque_limit_nm=limit)
    raw: list[float] = []
    law = loop.controller._law  # the unclipped torque of each step, before the base class clips it

    def spy(measurement, reference, dt):
        torque, surface = law(measurement, reference, dt)
        raw.append(torque)
        return torque, surface

    loop.controller._law = spy  # type: ignore[method-assign]
    res = simulate(loop, CONFIG)
    unclipped = np.array(raw)
    assert len(unclipped) == CONFIG.ticks
    assert np.abs(res.torque_applied).max() <= limit
    assert_array_equal(res.torque_command, np.clip(unclipped, -limit, limit))
    assert_array_equal(res.saturated, np.abs(unclipped) > limit)
    if limit == 1.0:  # every law asks for more than 1 Nm at some point of this run
        assert res.saturated.any()
    assert res.diverged_at_s is None and np.all(np.isfinite(res.angle))


@pytest.mark.parametrize("name", NAMES)
def test_actuator_torque_limit_bounds_the_applied_torque(name):
    res = simulate(sine_loop(name, actuator=Actuator(ActuatorLimits(torque_limit_nm=2.0))), CONFIG)
    assert np.abs(res.torque_applied).max() <= 2.0
    assert np.all(np.isfinite(res.angle))
    assert not res.saturated.any()  # the law itself has no limit: the actuator clips silently


def test_adaptive_lambda_100_tracks_sin_t_within_1_deg():
    spec = TABLE_2[1]
    assert (spec.controller, spec.lambda_) == ("adaptive", 100.0)
    outcome = run(spec, Conditions(duration_s=5.0))
    r = outcome.result
    assert_allclose(r.reference_angle, np.sin(r.time), atol=1e-12)
    rms_deg = np.sqrt(np.mean(np.degrees(r.angle - r.reference_angle) ** 2))
    assert_allclose(outcome.metrics.rms_error_deg, rms_deg, rtol=1e-12)
    assert rms_deg < 1.0
    rms_torque = np.sqrt(np.mean(r.torque_applied**2))
    assert_allclose(outcome.metrics.rms_torque_nm, rms_torque, rtol=1e-12)


def test_table_2_error_ordering():
    asmc_spec, p100_spec, p50_spec = TABLE_2
    assert (asmc_spec.controller, p100_spec.lambda_, p50_spec.lambda_) == ("asmc", 100.0, 50.0)
    conditions = Conditions(duration_s=5.0)
    asmc, p100, p50 = (run(spec, conditions).metrics.rms_error_deg for spec in TABLE_2)
    assert p100 < p50 < asmc
