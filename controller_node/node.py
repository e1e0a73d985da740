"""Controller node adapter: ``ControllerCore`` driven by each wheel-state sample over Zenoh.

Event-driven: it sleeps until any input arrives; each new wheel-state sample
(the newest, latest-value-wins) gives one Kalman update, one law step and one
torque command. References usually arrive between samples and are decoded
then, off the sample-to-torque path. The newest hand-wheel command is the reference; a ControllerSelection
on .../controller/select switches the law and gains at runtime.
"""

from __future__ import annotations

import argparse
import threading
import time

from controller_node.estimator import EstimatorParams
from controller_node.loop import ControllerCore, ControllerLoopParams
from controller_node.registry import parse_gains
from foundation.keys import Keys
from foundation.messages import ControllerSelection, HandwheelCommand, WheelState
from foundation.node import node_io
from foundation.runtime import Cadence, RollingStats, request_realtime
from foundation.zenoh_io import control_publisher, subscribe_latest
from foundation.zenoh_settings import ZenohSettings


def run(args: argparse.Namespace, stop: threading.Event) -> int:
    request_realtime("controller", args.rt_priority)
    core = ControllerCore(
        args.controller,
        parse_gains(args.gain),
        estimator=EstimatorParams(model=args.estimator),
        params=ControllerLoopParams(),
        preset=args.preset,
    )
    keys = Keys(args.vehicle)
    with node_io("controller", ZenohSettings.from_args(args), keys) as io:
        torque_pub = control_publisher(io.session, keys.torque_command)
        wake = threading.Event()  # any input: a reference arriving between samples is handled off the critical path
        _s1, state_in = subscribe_latest(io.session, keys.wheel_state, wake)
        _s2, reference_in = subscribe_latest(io.session, keys.handwheel_command, wake)
        _s3, select_in = subscribe_latest(io.session, keys.controller_select, wake)
        compute_us = RollingStats()
        status = Cadence(0.1)
        selection_error = ""
        while not stop.is_set():
            wake.wait(0.05)
            wake.clear()
            now = time.monotonic_ns()
            reference = io.decode(HandwheelCommand, reference_in.take())
            if reference is not None:
                core.on_reference(reference, now)
            state = io.decode(WheelState, state_in.take())
            if state is not None:
                command = core.on_state(state, now)
                if command is not None:
                    torque_pub.put(command.encode())
                    compute_us.add((time.monotonic_ns() - now) / 1e3)
            selection = io.decode(ControllerSelection, select_in.take())
            if selection is not None:
                try:
                    core.select(selection.controller, selection.gains, selection.preset)
                    selection_error = ""
                except ValueError as exc:
                    io.count_rejected(ControllerSelection.SCHEMA)
                    selection_error = f"rejected selection: {exc}"
            if status.due():
                p50, p99, _ = compute_us.summary()
                io.publish_status(
                    core.controller_name,
                    {
                        "compute_p50_us": p50,
                        "compute_p99_us": p99,
                        **{f"gain.{k}": v for k, v in core.law.gains().items()},
                    },
                    {**vars(core.counters), "state_overwritten": state_in.overwritten},
                    detail="; ".join(note for note in (core.law.status(), selection_error) if note),
                )
    return 0
