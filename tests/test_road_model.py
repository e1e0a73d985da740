"""The rack force from the road (``wheel_node.road``) against its equations: brush tyre, single-track, pinion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wheel_node.plant import PlantParams, PlantState, SbwPlant, plant_coefficients
from wheel_node.road import (
    RoadModel,
    RoadParams,
    brush_tyre,
    road_coefficients,
    single_track,
    steady_lateral_gain,
)

C, GRIP, HALF = 100e3, 7000.0, 0.09


def test_the_brush_tyre_is_linear_at_small_slip():
    """F_y = C alpha and M_z = -(a_c / 3) F_y as alpha -> 0 (t_p0 = a_c / 3)."""
    alpha = 1e-5
    lateral, aligning = brush_tyre(alpha, C, GRIP, HALF)
    assert lateral == pytest.approx(C * math.tan(alpha), rel=1e-3)
    assert aligning == pytest.approx(-HALF / 3.0 * lateral, rel=1e-3)


def test_the_brush_tyre_saturates_and_its_trail_falls_to_zero():
    sliding = 3.0 * GRIP / C  # theta |tan alpha| = 1
    slips = np.linspace(1e-4, 0.99 * sliding, 200)
    forces, trails = [], []
    for a in slips:
        lateral, aligning = brush_tyre(math.atan(a), C, GRIP, HALF)
        forces.append(lateral)
        trails.append(-aligning / lateral)
    assert np.all(np.diff(forces) > 0.0) and forces[-1] < GRIP  # rises to the limit of grip ...
    assert np.all(np.diff(trails) < 0.0)  # ... while the pneumatic trail shrinks
    assert brush_tyre(math.atan(1.5 * sliding), C, GRIP, HALF) == (GRIP, 0.0)  # all sliding: mu F_z, no trail
    assert brush_tyre(-math.atan(1.5 * sliding), C, GRIP, HALF) == (-GRIP, 0.0)
    s = 0.5  # eq.: F_y = mu F_z (3 s - 3 s^2 + s^3), M_z = -mu F_z a_c s (1 - s)^3
    lateral, aligning = brush_tyre(math.atan(s * 3.0 * GRIP / C), C, GRIP, HALF)
    assert lateral == pytest.approx(GRIP * (3 * s - 3 * s * s + s**3), rel=1e-12)
    assert aligning == pytest.approx(-GRIP * HALF * s * (1 - s) ** 3, rel=1e-12)


def test_the_road_torque_at_the_pinion_is_the_kingpin_moment_through_the_ratio():
    p = RoadParams()
    road = road_coefficients(p)
    angle = 0.3  # rad of pinion: delta = 0.025 rad, at rest (v_y = r = 0): alpha_f = delta
    _, _, torque = single_track(road, angle, 0.0, 0.0)
    lateral, aligning = brush_tyre(angle / p.steering_ratio, p.front_cornering_n_rad, road.front_grip_n, HALF)
    assert torque == pytest.approx((p.mechanical_trail_m * lateral - aligning) / p.steering_ratio, rel=1e-12)
    assert torque > 0.0  # centring: it resists the turn


def steady_turn(speed_kmh: float, angle: float, seconds: float = 6.0) -> RoadModel:
    """The vehicle driven at a held pinion angle until it turns steadily (the pinion held by its own law)."""
    model = RoadModel(RoadParams(speed_kmh=speed_kmh))
    for _ in range(round(seconds / 1e-3)):
        vy_dot, r_dot, _ = single_track(model.packed, angle, model.lateral_velocity, model.yaw_rate)
        model.lateral_velocity += 1e-3 * vy_dot
        model.yaw_rate += 1e-3 * r_dot
    return model


def test_a_steady_turn_reaches_the_linear_single_tracks_lateral_acceleration():
    for speed in (30.0, 100.0):
        angle = 0.01  # small slip, where the brush tyre is the linear one
        model = steady_turn(speed, angle)
        assert model.lateral_acceleration(angle) == pytest.approx(
            steady_lateral_gain(RoadParams(speed_kmh=speed)) * angle, rel=0.01
        )


def test_the_feel_stiffens_with_speed_and_lightens_at_the_limit():
    angle = 0.2
    slow, fast = steady_turn(30.0, angle), steady_turn(90.0, angle)
    assert fast.road_torque(angle) > 1.5 * slow.road_torque(angle)
    torques = [steady_turn(60.0, a).road_torque(a) for a in (0.5, 1.0, 4.0)]
    assert torques[1] > torques[0] and torques[2] < torques[1]  # past the peak of the aligning torque


def test_the_road_plant_uses_the_plants_own_damping_friction_and_stops():
    """With the vehicle straight and the pinion at rest, the held torque alone acts: th'' = tau / J (the friction
    of the microscopic motion within the step, 1e-3 of it)."""
    plant = SbwPlant(PlantParams(stribeck="signed"))
    model = RoadModel()
    _, w = model.step(plant.packed, 0.0, 0.0, 1.4, 1e-6)
    assert w == pytest.approx(1.4 / 0.14 * 1e-6, rel=1e-3)
    assert plant_coefficients(plant.params).damping_nms == 0.8


def test_too_low_a_speed_is_refused():
    with pytest.raises(ValueError):
        RoadParams(speed_kmh=1.0)


# -- live: the wheel node's simulated plant with the road's load ----------------------------------------------


def test_the_wheels_road_model_is_the_offline_loops_on_the_same_torque_trace():
    """The offline bilateral loop (single-track, 60 km/h, no actuator limits: the torque held over each period is
    the one recorded) against the live wheel's simulated plant fed that torque, period by period: the same
    angle trace and the same road torque, to round-off (both integrate RK4 in sub-steps of 0.25 ms)."""
    from sim.bilateral import BilateralSetup, simulate_bilateral
    from wheel_node.actuator import Actuator, ActuatorLimits
    from wheel_node.road import RoadPlant
    from wheel_node.simulated import SimulatedActuation

    road = RoadParams(speed_kmh=60.0)
    setup = BilateralSetup(duration_s=2.0, rack_force="single-track", road=road, actuator=ActuatorLimits())
    rec = simulate_bilateral(setup).recorded
    plant = RoadPlant(RoadModel(road), PlantParams(stribeck=setup.stribeck), PlantState(setup.initial_angle_rad, 0.0))
    live = SimulatedActuation(plant, Actuator())
    angles, torques = [], []
    for torque in rec.applied_torque:
        angles.append(live.angle_rad)
        torques.append(live.plant.disturbance(live.time_s))
        live.advance(setup.period_s, float(torque), None)
    assert np.max(np.abs(rec.rack_torque)) > 0.5  # the road's torque is there to compare
    np.testing.assert_allclose(angles, rec.wheel_angle, rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(torques, rec.rack_torque, rtol=0.0, atol=1e-9)


def test_the_thesis_wheel_reports_no_road_and_the_road_wheel_its_speed():
    import argparse

    from sbw.cli.nodes import wheel_args
    from wheel_node.simulated import SimulatedLink, actuation_from_args

    parser = argparse.ArgumentParser()
    wheel_args(parser)
    thesis = SimulatedLink(actuation_from_args(parser.parse_args([]), None))
    assert thesis.metrics() == {}
    with pytest.raises(ValueError):
        thesis.actuation.set_speed(50.0)
    road = SimulatedLink(
        actuation_from_args(parser.parse_args(["--rack-force", "single-track", "--speed", "50"]), None)
    )
    assert road.metrics()["road.speed_kmh"] == 50.0
    assert road.actuation.set_speed(0.0) == pytest.approx(3.6)  # the model's least speed (MIN_SPEED_M_S)


HOLD_RAD = 0.5  # the hand-wheel held at 29 deg: a steady turn, linear at the low speed, half the grip at the high
LOW_KMH, HIGH_KMH = 20.0, 80.0
STEADY_S = 3.0  # the yaw and lateral dynamics settle (their time constants are well under a second)


@pytest.mark.zenoh
@pytest.mark.slow
def test_live_the_rack_torque_rises_with_the_speed_the_console_sets(tmp_path):
    """The wheel node with the single-track road, the hand-wheel held still; the console's speed (a ConsoleView,
    published here as the console does) raised at runtime: the wheel's status reports the speed, and the lateral
    acceleration and the rack torque rise with it (at the low speed a_y is the linear single-track's)."""
    import time

    from foundation.messages import ConsoleView
    from sbw.demo.launcher import Ports
    from tests.support.processes import Cluster, find_free_ports

    free = find_free_ports(5)
    cluster = Cluster(Ports(free[0], free[4]), f"road{free[0]}", tmp_path)
    try:
        observer = cluster.observer()
        cluster.start_node("wheel", extra=["--rack-force", "single-track", "--speed", repr(LOW_KMH)])
        cluster.start_node("controller")
        cluster.start_node("handwheel", extra=["--profile", f"hold:{HOLD_RAD}"])
        cluster.wait_engaged(observer)
        view = cluster.publisher(cluster.session(), cluster.keys.console_view)

        def steady(speed_kmh: float):
            status = cluster.wait_status(observer, "wheel", lambda s: s.metrics["road.speed_kmh"] == speed_kmh, 10.0)
            assert status is not None, f"the wheel did not report {speed_kmh} km/h\n{cluster.logs()}"
            time.sleep(STEADY_S)
            return observer.status("wheel").metrics

        low = steady(LOW_KMH)
        for seq in range(1, 4):  # as the console does: on change, then again
            view.put(ConsoleView(seq=seq, stamp_ns=time.monotonic_ns(), speed_kmh=HIGH_KMH).encode())
            time.sleep(0.2)
        high = steady(HIGH_KMH)
        cluster.assert_running()
    finally:
        codes = cluster.close()
    assert all(code == 0 for code in codes.values()), codes
    print(f"\nheld {HOLD_RAD} rad: {LOW_KMH:g} km/h a_y {low['road.lateral_acceleration_m_s2']:.3f} m/s^2, rack "
          f"{low['road.rack_torque_nm']:.3f} Nm; {HIGH_KMH:g} km/h a_y {high['road.lateral_acceleration_m_s2']:.3f} "
          f"m/s^2, rack {high['road.rack_torque_nm']:.3f} Nm")  # fmt: skip
    linear = steady_lateral_gain(RoadParams(speed_kmh=LOW_KMH)) * low["angle_rad"]
    assert low["road.lateral_acceleration_m_s2"] == pytest.approx(linear, rel=0.05)
    assert high["road.lateral_acceleration_m_s2"] > 4.0 * low["road.lateral_acceleration_m_s2"] > 0.0
    assert high["road.rack_torque_nm"] > 4.0 * low["road.rack_torque_nm"] > 0.0
