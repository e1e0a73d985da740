"""Controller node adapter: ``ControllerCore`` driven by each wheel-state sample over Zenoh.

Event-driven: it sleeps until a wheel-state sample, a selection or a re-arm
arrives (at most 50 ms, to notice a silent stream); each new wheel-state sample
(the newest, latest-value-wins) gives one Kalman update, one law step and one
torque command. Hand-wheel commands do not wake it: the ones that arrived since
the last wake-up are taken just before the sample is answered. Wheel states and
hand-wheel commands are E2E-checked as the loop takes them, every one in
arrival order on its arrival time (``foundation.zenoh_io.ProtectedLatest``);
only ok messages reach the core (status counters ``e2e.state.*``,
``e2e.handwheel.*``). The newest hand-wheel command is the reference; a ControllerSelection on
.../controller/select switches the law and gains at runtime; an ArmCommand on
.../wheel/arm clears latched stream faults and resets the E2E checks. The
status's ``detail`` says why the controller is not commanding, if it is not.

The wheel's clock (``--clock exchange``, the default): a ClockRequest to the
wheel every ``CLOCK_EXCHANGE_PERIOD_S`` on .../clock/wheel/request, over the
same link as the commands; its ClockReply on .../clock/wheel/reply comes back
over the samples' link and is stamped on arrival in its subscriber callback
(t4). The status carries the estimate (``clock.*``: offset, round trip, error
bound, drift) and the law's own counters (``law.*``: for the ``predictor``,
the samples it answered predicting and in its conservative mode).

``--handwheel bilateral``: the reference is previewed over its echoed age and each
sample's road feedback goes to the hand-wheel (``controller_node.road_feedback_link``).
"""

from __future__ import annotations

import argparse
import threading
import time

from controller_node.core import CLOCK_EXCHANGE_PERIOD_S, ControllerCore, ControllerLoopParams
from controller_node.estimation.estimator import EstimatorParams
from controller_node.registry import parse_gains
from controller_node.road_feedback_link import bilateral_port
from controller_node.supervision import StreamLimits
from controller_node.warmup import warm
from foundation.e2e import E2EParams
from foundation.keys import Keys
from foundation.messages import ArmCommand, ClockReply, ControllerSelection, HandwheelCommand, WheelState
from foundation.node import node_io
from foundation.runtime import Cadence, RollingStats, request_realtime
from foundation.zenoh_io import (
    ProtectedPublisher,
    control_publisher,
    subscribe_latest,
    subscribe_protected,
    subscribe_stamped,
)
from foundation.zenoh_settings import ZenohSettings


def build_core(args: argparse.Namespace) -> ControllerCore:
    """The controller core of the command line; ValueError (a usage error) on a bad law, gain or limit."""
    streams = StreamLimits(
        handwheel_timeout_s=args.handwheel_timeout,
        sensor_timeout_s=args.sensor_timeout,
        recovery_s=args.recovery_time,
        max_angle_rad=args.max_angle,
    )
    return ControllerCore(
        args.controller,
        parse_gains(args.gain),
        estimator=EstimatorParams(model=args.estimator),
        params=ControllerLoopParams(streams=streams, torque_limit_nm=_law_torque_limit(args), clock=args.clock),
        preset=args.preset,
    )


def _law_torque_limit(args: argparse.Namespace) -> float | None:
    """The law's output limit: the wheel actuator's (``--torque-limit``), none with ``--no-actuator-limits``."""
    if args.no_actuator_limits:
        return None
    if not args.torque_limit > 0.0:
        raise ValueError(f"--torque-limit must be positive, got {args.torque_limit}")
    return args.torque_limit


def run(args: argparse.Namespace, stop: threading.Event) -> int:
    core = build_core(args)
    warm()  # every law's kernel compiled (or loaded from the disk cache) before the loop, so a switch compiles nothing
    request_realtime("controller", args.rt_priority)
    keys = Keys(args.vehicle)
    e2e = E2EParams(max_age_s=args.e2e_max_age)
    with node_io("controller", ZenohSettings.from_args(args), keys) as io:
        torque_pub = ProtectedPublisher(io.session, keys.torque_command, args.wire)
        wake = threading.Event()  # a sample, a selection or a re-arm: the references are read at each wake-up
        _s1, state_in = subscribe_protected(io.session, keys.wheel_state, WheelState, e2e, wake)
        _s2, reference_in = subscribe_protected(io.session, keys.handwheel_command, HandwheelCommand, e2e)
        _s3, select_in = subscribe_latest(io.session, keys.controller_select, wake)
        _s4, arm_in = subscribe_latest(io.session, keys.arm, wake)
        _s5, clock_in = subscribe_stamped(io.session, keys.clock_reply("wheel"), wake)
        clock_pub = control_publisher(io.session, keys.clock_request("wheel"))
        clock_due = Cadence(CLOCK_EXCHANGE_PERIOD_S)
        road = bilateral_port(args, io, keys, e2e, wake)
        compute_us = RollingStats()
        status = Cadence(0.1)
        selection_error = ""
        law_condition = ""  # the law's own word on its mode (a predictor's conservative mode and why), logged on change
        while not stop.is_set():
            wake.wait(0.05)
            wake.clear()
            now = time.monotonic_ns()
            replied = clock_in.take_stamped()
            if replied is not None:
                reply = io.decode(ClockReply, replied[0])
                if reply is not None:
                    core.on_clock_reply(reply, replied[1])
            arm = io.decode(ArmCommand, arm_in.take())
            if arm is not None and core.arm(now):
                state_in.reset()
                reference_in.reset()
            reference = reference_in.take()
            if reference is not None:
                core.on_reference(reference if road is None else road.previewed(reference, now), now)
            state = state_in.take()
            if state is not None:
                command = core.on_state(state, now)
                if command is not None:
                    torque_pub.put(command)
                    compute_us.add((time.monotonic_ns() - now) / 1e3)
                if road is not None:
                    road.answer(state, command, now)
            selection = io.decode(ControllerSelection, select_in.take())
            if selection is not None:
                try:
                    core.select(selection.controller, selection.gains, selection.preset)
                    selection_error = ""
                except ValueError as exc:
                    io.count_rejected(ControllerSelection.SCHEMA)
                    selection_error = f"rejected selection: {exc}"
            if clock_due.due():  # off the critical path: after the sample's command went out
                request = core.clock_request(time.monotonic_ns())
                if request is not None:
                    clock_pub.put(request.encode())
            if status.due():
                law_status = core.law.status()
                if core.law.condition() != law_condition:
                    law_condition = core.law.condition()
                    level = "warning" if law_condition else "info"
                    io.log(f"{core.controller_name}: {law_status or 'normal operation'}", level)
                commanding = core.commanding(now)
                p50, p99, _ = compute_us.summary()
                io.publish_status(
                    core.controller_name,
                    {
                        "compute_p50_us": p50,
                        "compute_p99_us": p99,
                        "commanding": float(commanding),
                        **{f"gain.{k}": v for k, v in core.law.gains().items()},
                        "clock.measured": float(args.clock == "exchange"),
                        **core.clock_status(now).metrics("clock"),
                        **({} if road is None else road.metrics()),
                    },
                    {
                        **vars(core.counters),
                        **vars(core.supervisor.counters),
                        **state_in.counters("state"),
                        **reference_in.counters("handwheel"),
                        **{f"law.{k}": v for k, v in core.law.counters().items()},
                        **({} if road is None else road.counters()),
                    },
                    detail="; ".join(x for x in (core.stop_reason(now), law_status, selection_error) if x),
                )
    return 0
