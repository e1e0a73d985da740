"""The hand-wheel node with ``--handwheel bilateral``: the hand-wheel model in real time at the loop rate.

Each period (``handwheel_node.operator_loop.OperatorLoop``): the newest road feedback (``RoadFeedback`` on
.../controller/feedback, E2E-checked in its callback: status counters ``e2e.feedback.*``) gives the feel the
motor renders through the passivity layer; the hand-wheel's measured state goes out as the reference
(``HandwheelCommand``, as in the reference mode) with, every ``PORT_PERIODS`` periods, its port beside it
(``HandwheelPort``: the echo of the feedback's stamp, the time it was held by this node's clock, the feel
gain, the passivity layer and the forward wave's integral and energy: eq. W5 rebuilds the wave from the
integral, so a port every ``PORT_PERIODS`` periods carries it whole, within the receiver's tau_r); the model
then moves over the period under the driver's arms. Settings: a ``HandwheelSetting`` changes the driver's
intention (the profile) as in the reference mode, a ``FeelSetting`` on .../handwheel/feel the grip, the
passivity layer and the feel gain. Every ``TELEMETRY_PERIODS`` periods the record of each goes out as a
``BilateralTelemetry`` on .../handwheel/telemetry (what the console plots and ``sbw demo --json`` judges); the
status (10 Hz) holds the newest torques, each port's energy and dissipation and the feel gain; its state names
the passivity layer and the grip.
"""

from __future__ import annotations

import argparse
import math
import threading
import time
from typing import get_origin

from foundation.e2e import E2EParams
from foundation.keys import Keys
from foundation.messages import (
    BilateralTelemetry,
    FeelSetting,
    HandwheelCommand,
    HandwheelPort,
    HandwheelSetting,
    RoadFeedback,
    field_kinds,
)
from foundation.node import NodeIO
from foundation.runtime import Cadence, RateKeeper
from foundation.zenoh_io import ProtectedPublisher, status_publisher, subscribe_latest, subscribe_protected
from handwheel_node.core import HandwheelCore
from handwheel_node.operator_loop import Feedback, OperatorLoop, OperatorSample, operator_params, warm_operator

NS = 1_000_000_000
TELEMETRY_PERIODS = 20  # periods per BilateralTelemetry: 50 Hz at 1 kHz, within a message's size
# periods per HandwheelPort: 100 Hz at 1 kHz. The echo measures a round trip whenever it comes, and the feel
# gain changes at the operator's pace: the vehicle side holds the age it measured (controller_node.road_feedback)
PORT_PERIODS = 10
RECORD_FIELDS = tuple(name for name, kind in field_kinds(BilateralTelemetry) if get_origin(kind) is tuple)  # per period


class TelemetryRecord:
    """The periods since the last ``BilateralTelemetry``, from the first feedback on."""

    def __init__(self, start_ns: int) -> None:
        self.start_ns = start_ns
        self._seq = 0
        self._columns: dict[str, list[float]] = {name: [] for name in RECORD_FIELDS}

    def add(self, sample: OperatorSample) -> None:
        if math.isnan(sample.sent_estimate_nm):
            return  # before the first feedback: nothing to judge the feel by
        values = (
            sample.t, sample.angle, sample.velocity, sample.intended_angle, sample.intended_velocity,
            sample.driver_torque_nm, sample.motor_torque_nm, sample.felt_road_nm, sample.sent_estimate_nm,
            sample.road_energy_j, sample.road_dissipated_j, sample.stop_energy_j, sample.stop_dissipated_j,
            sample.vehicle_energy_j,
        )  # fmt: skip
        for column, value in zip(self._columns.values(), values, strict=True):
            column.append(value)

    def __len__(self) -> int:
        return len(self._columns["time_s"])

    def close(self, now_ns: int, loop: OperatorLoop) -> BilateralTelemetry:
        self._seq += 1
        message = BilateralTelemetry(
            seq=self._seq,
            stamp_ns=now_ns,
            start_ns=self.start_ns,
            grip=loop.grip_name,
            passivity=loop.passivity,
            feel_gain=loop.feel.gain,
            **{name: tuple(column) for name, column in self._columns.items()},
        )
        for column in self._columns.values():
            column.clear()
        return message


def bilateral_loop(args: argparse.Namespace, stop: threading.Event, core: HandwheelCore, io: NodeIO, keys: Keys):
    params = operator_params(args)
    warm_operator(params)
    operator = OperatorLoop(core, params)
    command_pub = ProtectedPublisher(io.session, keys.handwheel_command, args.wire)
    port_pub = ProtectedPublisher(io.session, keys.handwheel_port, args.wire)
    telemetry_pub = status_publisher(io.session, keys.handwheel_telemetry)
    _s1, setting_in = subscribe_latest(io.session, keys.handwheel_set)
    _s2, feel_in = subscribe_latest(io.session, keys.handwheel_feel)
    e2e = E2EParams(max_age_s=args.e2e_max_age)
    _s3, feedback_in = subscribe_protected(io.session, keys.road_feedback, RoadFeedback, e2e)
    rate = RateKeeper(1.0 / args.rate, spin_s=0.0)
    status = Cadence(0.1)
    start_ns = time.monotonic_ns()
    record = TelemetryRecord(start_ns)
    feedback: RoadFeedback | None = None
    received_ns = last_t = ports_sent = 0
    setting_error = ""
    while not stop.is_set():
        rate.wait()
        now = time.monotonic_ns()
        t = (now - start_ns) / NS
        if (outcome := apply_settings(io, operator, setting_in.take(), feel_in.take(), t)) is not None:
            setting_error = outcome
        newest = feedback_in.take()
        if newest is not None:
            feedback, received_ns = newest, now
        view = None if feedback is None else _feedback(feedback)
        sample = operator.step(t, t - last_t if last_t else 1.0 / args.rate, view)
        last_t = t
        seq = rate.ticks
        command_pub.put(
            HandwheelCommand(
                seq=seq,
                stamp_ns=now,
                angle_rad=sample.angle,
                velocity_rad_s=sample.velocity,
                acceleration_rad_s2=sample.acceleration,
                profile=core.spec,
            )
        )
        if seq % PORT_PERIODS == 1:  # its own counter: the E2E check delivers only a message one ahead
            echo, held = (0, 0.0) if feedback is None else (feedback.stamp_ns, (now - received_ns) / NS)
            ports_sent += 1
            wave_integral, wave_energy = operator.forward_wave
            port = HandwheelPort(
                seq=ports_sent,
                stamp_ns=now,
                echo_stamp_ns=echo,
                held_s=held,
                feel_gain=operator.feel.gain,
                passivity=operator.passivity,
                wave_integral=wave_integral,
                wave_energy_j=wave_energy,
            )
            port_pub.put(port)
        record.add(sample)
        if len(record) >= TELEMETRY_PERIODS:
            telemetry_pub.put(record.close(now, operator).encode())
        if status.due():
            metrics = {name: value for name, value in sample._asdict().items() if name != "t" and math.isfinite(value)}
            metrics["feel_gain"] = operator.feel.gain
            counters = {"published": seq, "ticks": rate.ticks, "deadline_misses": rate.misses}
            counters.update(feedback_in.counters("feedback"))
            state = f"bilateral {operator.passivity} {operator.grip_name}"
            io.publish_status(state, {**metrics, **rate.miss_metric()}, counters, detail=setting_error)


def _feedback(message: RoadFeedback) -> Feedback:
    return Feedback(
        message.rack_torque_nm,
        message.rack_stiffness_nm_rad,
        message.wheel_angle_rad,
        message.credit_j,
        message.vehicle_energy_j,
        message.wave_energy_j,
    )


def apply_settings(
    io: NodeIO, operator: OperatorLoop, setting: bytes | None, feel: bytes | None, t: float
) -> str | None:
    """Apply a HandwheelSetting (the intention) and a FeelSetting, counting a refused one: the reason of a
    refusal, "" when what came was applied, None when nothing came."""
    intention = io.decode(HandwheelSetting, setting)
    chosen = io.decode(FeelSetting, feel)
    if intention is None and chosen is None:
        return None
    error = ""
    try:
        if intention is not None and intention.profile == "manual":
            operator.intention.set_target(intention.target_angle_rad, t)
        elif intention is not None:
            operator.intention.set_profile(intention.profile, t)
    except ValueError as exc:
        io.count_rejected(HandwheelSetting.SCHEMA)
        error = str(exc)
    try:
        if chosen is not None:
            operator.set_feel(chosen.grip, chosen.passivity, chosen.feel_gain, t)
    except ValueError as exc:
        io.count_rejected(FeelSetting.SCHEMA)
        error = str(exc)
    return error
