"""The bilateral loop's live parts without Zenoh: the hand-wheel's real-time loop, the controller's road port,
the telemetry, and the record ``sbw demo --json`` judges (``sim.bilateral_live``).

- the hand-wheel publishes its measured angle, not the driver's intention, and moves as eq. (H1) says;
- a grip change at runtime is eq. (D2) from the grip held then; an unknown grip or a layer the live loop does
  not run changes nothing;
- an active feedback (an estimate that feeds energy into the hand-wheel's motion): with ``tdpa`` the road
  port's energy stays non-negative, with ``none`` it goes negative (the negative control);
- the vehicle's preview is eq. (A1)-(A2) of the echo, its horizon slewed so the reference never jumps; its rack
  observer and credit are the offline kernels';
- with ``wave`` the vehicle joins the running channel at the hand-wheel's angle, its reference is eq. (W4) of
  the forward wave the ports carry, and its feedback carries the backward wave of eq. (W3); a run never switches
  into or out of ``wave``;
- a telemetry window of ``TELEMETRY_PERIODS`` extreme periods fits a message;
- ``live_result`` puts the wheel's truth on the hand-wheel's periods, the rack torque eq. dyn's at the plant's
  time, and leaves out the engagement's settling.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller_node.estimation.rack_torque import OBSERVER_SLOTS, RackObserverParams, rack_observer_update
from controller_node.road_feedback import AGE_SLEW, VehicleRoadPort
from foundation.messages import (
    MAX_PAYLOAD_BYTES,
    BilateralTelemetry,
    HandwheelCommand,
    HandwheelPort,
    TorqueCommand,
    WheelState,
    WheelTelemetry,
)
from foundation.tdpa import road_credit
from foundation.wave_variables import WAVE_IMPEDANCE_NMS, WAVE_SMOOTHING_S, forward_wave, new_wave, wave_send
from handwheel_node.bilateral_node import PORT_PERIODS, TELEMETRY_PERIODS, TelemetryRecord
from handwheel_node.core import HandwheelCore
from handwheel_node.driver import GRIPS, DriverParams, blend_grip, grip_at
from handwheel_node.operator_loop import Feedback, OperatorLoop, OperatorParams, OperatorSample
from sim.bilateral import BilateralSetup
from sim.bilateral_live import ENGAGEMENT_SETTLE_S, live_result
from wheel_node.plant import PlantParams, disturbance, plant_coefficients

NS = 1_000_000_000
DT = 1e-3


def run_operator(loop: OperatorLoop, seconds: float, feedback: Feedback | None) -> list[OperatorSample]:
    return [loop.step(k * DT, DT, feedback) for k in range(round(seconds / DT))]


def test_the_reference_is_the_hand_wheels_measured_angle_not_the_intention():
    loop = OperatorLoop(HandwheelCore("sine"), OperatorParams(driver=DriverParams("light")))
    samples = run_operator(loop, 2.0, Feedback(2.0, 0.0, 0.0, 0.0, 0.0))
    angles = np.array([s.angle for s in samples])
    intended = np.array([s.intended_angle for s in samples])
    assert np.max(np.abs(angles - intended)) > 0.05  # a light grip against 2 Nm of road: the wheel lags the hands
    assert samples[-1].angle != loop.angle  # the sample is the period's start; the model moved on
    # eq. (H1): the model's acceleration is what moved it over the last period
    assert loop.velocity == pytest.approx(samples[-1].velocity + DT * samples[-1].acceleration, abs=0.05)


def test_a_grip_change_at_runtime_blends_from_the_grip_held_then():
    loop = OperatorLoop(HandwheelCore("hold"), OperatorParams(driver=DriverParams("firm")))
    loop.set_feel("hands-off", "tdpa", 0.3, t=1.0)
    params = loop.driver
    assert loop.grip_name == "hands-off"
    midway = grip_at(params, 1.0 + 0.5 * params.change_s)
    expected = blend_grip(GRIPS["firm"], GRIPS["hands-off"], 0.5)
    assert midway == pytest.approx(tuple(expected))
    for bad in (("clenched", "tdpa", 0.3), ("firm", "wave", 0.3), ("firm", "tdpa", -1.0)):
        with pytest.raises(ValueError):
            loop.set_feel(*bad, t=2.0)
    assert (loop.grip_name, loop.passivity, loop.feel.gain) == ("hands-off", "tdpa", 0.3)


@pytest.mark.parametrize("mode", ["none", "tdpa"])
def test_tdpa_keeps_an_active_road_port_passive_live(mode):
    """The estimate follows the hand-wheel's velocity with the sign that pushes it on: energy out of the port."""
    loop = OperatorLoop(HandwheelCore("sine"), OperatorParams(driver=DriverParams("light"), passivity=mode))
    energies = []
    for k in range(3000):
        active = Feedback(-4.0 * loop.velocity / loop.feel.gain, 0.0, 0.0, 0.0, 0.0)
        energies.append(loop.step(k * DT, DT, active).road_energy_j)
    if mode == "tdpa":
        assert min(energies) >= -1e-9
    else:
        assert min(energies) < -0.1


def test_the_vehicle_previews_the_reference_over_the_echoed_age_without_a_jump():
    port = VehicleRoadPort()
    command = HandwheelCommand(seq=1, stamp_ns=1, angle_rad=0.2, velocity_rad_s=1.5)
    arrival = 4 * NS + 250_000_000
    assert port.previewed(command, arrival).angle_rad == 0.2  # no echo yet: a = 0
    port.on_port(HandwheelPort(seq=1, stamp_ns=1, echo_stamp_ns=4 * NS, held_s=0.05, feel_gain=0.3), arrival)
    age = 0.5 * (0.25 - 0.05)  # eq. (A1) at the port's arrival
    assert port.measured_age_s == pytest.approx(age)
    angles = [port.previewed(command, arrival + k * 1_000_000).angle_rad for k in range(1, 400)]
    steps = np.abs(np.diff([0.2, *angles]))
    assert steps.max() <= AGE_SLEW * 1e-3 * 1.5 + 1e-12  # the horizon slews: no jump for the supervisor
    assert angles[-1] == pytest.approx(0.2 + age * 1.5)  # eq. (A2) once it has caught up
    port.on_port(HandwheelPort(seq=2, stamp_ns=2), 9 * NS)  # no echo in it (a restarted hand-wheel): a = 0
    assert port.measured_age_s == 0.0


def test_a_run_switches_between_none_and_tdpa_but_never_into_or_out_of_wave():
    for start, refused in (("tdpa", "wave"), ("none", "wave"), ("wave", "tdpa"), ("wave", "none")):
        loop = OperatorLoop(HandwheelCore("hold"), OperatorParams(passivity=start))
        with pytest.raises(ValueError, match="wave channel"):
            loop.set_feel("light", refused, 0.5, t=1.0)
        assert (loop.passivity, loop.grip_name, loop.feel.gain) == (start, "firm", 0.3)  # nothing changed
    loop.set_feel("light", "wave", 0.5, t=1.0)
    assert (loop.passivity, loop.grip_name, loop.feel.gain) == ("wave", "light", 0.5)


def wave_port(seq: int, sender: np.ndarray, gain: float) -> HandwheelPort:
    return HandwheelPort(
        seq=seq, stamp_ns=seq, feel_gain=gain, passivity="wave", wave_integral=sender[0], wave_energy_j=sender[1]
    )


def test_the_vehicle_joins_a_running_wave_channel_and_tracks_the_hand_wheel_through_it():
    """No road (g = 0), so no backward wave: f_h = b th_h' and u_h = sqrt(2b) th_h' (eq. W1-W2), and the road
    wheel's reference x_v of eq. (W4) moves as the hand-wheel moved since the join, late by the rebuilding."""
    b = WAVE_IMPEDANCE_NMS
    sender, port = new_wave(), VehicleRoadPort()
    angle = lambda t: 0.4 * math.sin(2.0 * min(t, 2.0))  # noqa: E731  moves, then holds still from 2 s
    join_at, references = 500, []
    for k in range(4000):
        t = k * DT
        velocity = (angle(t + DT) - angle(t)) / DT
        if k >= join_at and k % PORT_PERIODS == 0:  # the vehicle side comes up at 0.5 s
            port.on_port(wave_port(k, sender, gain=0.0), k * 1_000_000)  # the integral up to t, as angle(t)
        wave_send(sender, forward_wave(b, b * velocity, velocity), DT)
        if k >= join_at:
            command = HandwheelCommand(seq=k + 1, stamp_ns=k + 1, angle_rad=angle(t), velocity_rad_s=velocity)
            references.append(port.previewed(command, k * 1_000_000).angle_rad)
    assert references[0] == angle(join_at * DT)  # joined where the hand-wheel was: no jump
    assert np.max(np.abs(np.diff(references))) < 1.5 * 0.8 * DT * PORT_PERIODS  # and none later
    assert references[-1] == pytest.approx(angle(4.0), abs=1e-6)  # caught up once it holds still
    lag = np.array(references[: 1500 - join_at]) - np.array([angle(k * DT) for k in range(join_at, 1500)])
    assert 0.0 < np.max(np.abs(lag)) < 0.8 * (WAVE_SMOOTHING_S + PORT_PERIODS * DT)  # late by about tau_r


def test_the_vehicle_sends_the_rack_torques_backward_wave_energy():
    """eq. (W3): w_v = F / sqrt(2b), F = g d_hat, its energy summed over the intervals between references."""
    b, gain, estimate = WAVE_IMPEDANCE_NMS, 0.5, 2.0
    port = VehicleRoadPort()
    port.on_port(wave_port(1, new_wave(), gain), 0)
    port.estimate_nm = estimate  # d_hat, as the observer would hold it
    command = HandwheelCommand(seq=1, stamp_ns=1)
    for k in range(101):
        port.previewed(command, k * 1_000_000)  # the first joins; 100 intervals of 1 ms follow
    feedback = port.on_sample(WheelState(seq=1, stamp_ns=1), None, 0)
    w = gain * estimate / math.sqrt(2.0 * b)
    assert feedback.wave_energy_j == pytest.approx(100 * DT * 0.5 * w * w)


def test_the_road_port_runs_the_offline_kernels_on_each_sample():
    port = VehicleRoadPort()
    port.on_port(HandwheelPort(seq=1, stamp_ns=1, feel_gain=0.5), 0)
    observer, params = np.zeros(OBSERVER_SLOTS), RackObserverParams().vector()
    credit, estimate = 0.0, 0.0
    for k in range(1, 200):
        velocity, torque = math.sin(0.01 * k), 3.0 * math.cos(0.02 * k)
        state = WheelState(seq=k, stamp_ns=k * 1_000_000, measured_angle_rad=0.001 * k, applied_torque_nm=torque)
        feedback = port.on_sample(state, TorqueCommand(seq=k, stamp_ns=k, estimated_velocity_rad_s=velocity), k)
        if k > 1:
            estimate = rack_observer_update(observer, params, velocity, torque, 1e-3)
            credit = road_credit(credit, feedback.vehicle_energy_j)
        assert feedback.rack_torque_nm == pytest.approx(estimate)
        assert feedback.credit_j == pytest.approx(credit)
    assert feedback.stamp_ns == 199 and feedback.rack_torque_nm != 0.0


def test_a_full_telemetry_window_fits_a_message():
    loop = OperatorLoop(HandwheelCore("hold"))
    record = TelemetryRecord(start_ns=2**62)
    extreme = -1.2345678901234567e5
    sample = OperatorSample(1e8 + 0.123456789, *([extreme] * (len(OperatorSample._fields) - 1)))
    record.add(sample._replace(sent_estimate_nm=math.nan))  # before the first feedback: not recorded
    for _ in range(TELEMETRY_PERIODS):
        record.add(sample)
    message = record.close(2**62, loop)
    assert len(message.time_s) == TELEMETRY_PERIODS and len(record) == 0
    payload = message.encode()
    assert len(payload) <= MAX_PAYLOAD_BYTES and BilateralTelemetry.decode(payload) == message


def test_live_result_puts_the_wheels_truth_on_the_hand_wheels_periods():
    start_ns, periods = 100 * NS, 4000
    times = np.arange(periods) * DT
    windows = [
        BilateralTelemetry(
            seq=w + 1,
            stamp_ns=start_ns,
            start_ns=start_ns,
            feel_gain=0.3,
            **{name: tuple(values) for name, values in _columns(times[w * 20 : (w + 1) * 20]).items()},
        )
        for w in range(periods // 20)
    ]
    wheel = [  # 50 Hz, the plant's clock 7 s ahead of the hand-wheel's
        WheelTelemetry(
            seq=k + 1,
            stamp_ns=start_ns + k * 20_000_000,
            sample_seq=k + 1,
            plant_time_s=7.0 + 0.02 * k,
            true_angle_rad=0.01 * k,
            true_velocity_rad_s=0.5,
        )
        for k in range(200)
    ]
    setup = BilateralSetup(duration_s=4.0)
    rec = live_result(setup, list(reversed(windows)), wheel).recorded  # any order: by seq
    assert rec.time[0] == pytest.approx(ENGAGEMENT_SETTLE_S) and rec.time[-1] == pytest.approx(3.98)
    np.testing.assert_allclose(rec.wheel_angle, 0.01 * rec.time / 0.02)  # linear, exactly interpolated
    plant = plant_coefficients(PlantParams())
    np.testing.assert_allclose(rec.rack_torque, [disturbance(plant, 7.0 + t) for t in rec.time])
    np.testing.assert_allclose(rec.handwheel_angle, np.sin(rec.time))


def _columns(times: np.ndarray) -> dict[str, np.ndarray]:
    names = [name for name in BilateralTelemetry.__dataclass_fields__ if name.endswith(("_s", "_rad", "_nm", "_j"))]
    columns = {name: np.zeros_like(times) for name in names if name != "time_s"}
    columns["time_s"], columns["handwheel_angle_rad"] = times, np.sin(times)
    return columns


def test_the_consoles_feel_gauge_fills_towards_the_torques_sign_and_saturates():
    from console.feel_panel import GAUGE_CELLS, GAUGE_FULL_NM, gauge

    half = GAUGE_CELLS // 2
    left, right = gauge(-GAUGE_FULL_NM / 2).strip("`").split("`")[0].split("|")
    assert left.count("#") == half // 2 and right.count("#") == 0 and left.endswith("#")
    assert gauge(10 * GAUGE_FULL_NM).split("|")[1].startswith("#" * half)


# -- live: the whole loop over real Zenoh and the delay relay -----------------------------------------------

LIVE_S = 10.0
WAVE_LIVE_S = 6.0  # the record from 2 s after engagement must hold the oscillation window (3 s) that judges it
EACH_WAY = "const:0.1"
FIDELITY_TARGET_PCT = 5.0  # the targets, as benchmarks/bilateral.py checks them offline
POSITION_TARGET_DEG = 1.0
ENERGY_FLOOR_J = -1e-9
SIDE_BY_SIDE = ("stable", "fidelity_rms_pct", "feel_rms_pct", "energy_min_j", "vehicle_energy_min_j",
                "dissipated_j", "rms_error_deg", "oscillation_rms_deg", "max_handwheel_deg")  # fmt: skip


def live_beside_offline(demo_runner, ports, passivity: str, seconds: float) -> tuple[dict, dict, dict]:
    """(the demo's JSON, its ``bilateral`` keys, the offline run's) at 100 ms each way: the benchmark's vehicle
    (PID, the realistic actuator, the wheel's encoder), a firm grip; both printed side by side."""
    import json
    import subprocess

    from sim.bilateral import LinkDelays, simulate_bilateral
    from sim.bilateral_metrics import bilateral_metrics
    from tests.support.demo_process import unique_vehicle
    from tests.support.processes import find_free_ports
    from wheel_node.actuator import ActuatorLimits

    relay_base = find_free_ports(4)[0]
    args = ["--handwheel", "bilateral", "--passivity", passivity, "--driver", "firm", "--controller", "pid"]
    args += ["--reference-net-delay", EACH_WAY, "--feedback-net-delay", EACH_WAY, "--duration", repr(seconds)]
    args += ["--json", "--no-console", "--port-base", str(ports.base), "--relay-port-base", str(relay_base)]
    demo = demo_runner([*args, "--vehicle", unique_vehicle()])
    try:
        code = demo.process.wait(240.0)
    except subprocess.TimeoutExpired:
        pytest.fail(f"the demo did not finish within 240 s:\n{demo.stderr[-3000:]}")
    assert code == 0, f"exit status {code}:\n{demo.stderr[-3000:]}"
    result = json.loads(demo.stdout)
    live = result["bilateral"]
    setup = BilateralSetup(
        duration_s=seconds,
        passivity=passivity,  # type: ignore[arg-type]
        driver=DriverParams("firm"),
        controller="pid",
        actuator=ActuatorLimits.realistic(),
        encoder=True,
        delays=LinkDelays.each_way(EACH_WAY),
    )
    offline = bilateral_metrics(simulate_bilateral(setup)).as_dict()
    print(f"\n{'100 ms each way, ' + passivity + ', firm grip':<24} {'live':>12} {'offline':>12}")
    for key in SIDE_BY_SIDE:
        print(f"{key:<24} {_figure(live[key]):>12} {_figure(offline[key]):>12}")
    print(f"live: {live['periods']} periods over {live['span_s']:.1f} s; wheel deadline misses "
          f"{result['deadline_miss_ratio']:.4f}, the loop's {result['e2e_deadline_miss_ratio']:.4f}")  # fmt: skip
    assert result["net_delay"]["relays"]["handwheel"]["down"] == EACH_WAY  # the feedback crossed the relay
    counters = result["node_status"]["handwheel"]["counters"]
    assert counters["e2e.feedback.ok"] > 1000 and counters["e2e.feedback.corrupt"] == 0
    return result, live, offline


@pytest.mark.zenoh
@pytest.mark.slow
def test_live_at_100_ms_each_way_with_tdpa_beside_offline(ports, demo_runner):
    """The live loop against its offline run; both within the offline targets. The live record is judged from
    2 s after engagement."""
    _, live, offline = live_beside_offline(demo_runner, ports, "tdpa", LIVE_S)
    assert live["stable"], live["unstable_reason"]
    assert live["fidelity_rms_pct"] <= FIDELITY_TARGET_PCT
    assert live["rms_error_deg"] <= POSITION_TARGET_DEG
    assert live["energy_min_j"] >= ENERGY_FLOOR_J
    assert offline["stable"] and offline["rms_error_deg"] <= POSITION_TARGET_DEG


@pytest.mark.zenoh
@pytest.mark.slow
def test_live_at_100_ms_each_way_with_wave_variables_beside_offline(ports, demo_runner):
    """The wave channel live (its reference, its waves in the port and the feedback) against its offline run:
    stable, the road port passive, as offline. The wave channel's compliance puts the road wheel behind the
    hand-wheel, live and offline alike (docs/bilateral.md): its tracking is printed, not held to tdpa's target."""
    result, live, offline = live_beside_offline(demo_runner, ports, "wave", WAVE_LIVE_S)
    assert live["stable"], live["unstable_reason"]
    assert live["energy_min_j"] >= ENERGY_FLOOR_J
    assert offline["stable"] and offline["energy_min_j"] >= ENERGY_FLOOR_J
    assert result["node_status"]["handwheel"]["state"] == "bilateral wave firm"
    assert result["node_status"]["controller"]["counters"]["e2e.port.ok"] > 100  # the forward wave came


def _figure(value: object) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)
