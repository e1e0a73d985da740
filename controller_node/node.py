"""Controller node adapter: ``ControllerCore`` driven by each wheel-state sample over Zenoh.

Event-driven: it sleeps on the wheel-state input; each new sample (the newest,
latest-value-wins) gives one Kalman update, one law step and one torque
command. The newest hand-wheel command is the reference; a ControllerSelection
on .../controller/select switches the law and gains at runtime.
"""

from __future__ import annotations

import argparse
import threading
import time

from controller_node.loop import ControllerCore, ControllerLoopParams
from sbw.commands_sim import parse_gains
from sbw.keys import Keys
from sbw.messages import ControllerSelection, HandwheelCommand, WheelState
from sbw.node import node_io
from sbw.runtime import Cadence, RollingStats, request_realtime
from sbw.zenoh_io import control_publisher, subscribe_latest
from sbw.zenoh_settings import ZenohSettings


def run(args: argparse.Namespace, stop: threading.Event) -> int:
    request_realtime("controller", args.rt_priority)
    core = ControllerCore(args.controller, parse_gains(args.gain), params=ControllerLoopParams(), preset=args.preset)
    keys = Keys(args.vehicle)
    with node_io("controller", ZenohSettings.from_args(args), keys) as io:
        torque_pub = control_publisher(io.session, keys.torque_command)
        _s1, state_in = subscribe_latest(io.session, keys.wheel_state)
        _s2, reference_in = subscribe_latest(io.session, keys.handwheel_command)
        _s3, select_in = subscribe_latest(io.session, keys.controller_select)
        compute_us = RollingStats()
        status = Cadence(0.1)
        selection_error = ""
        while not stop.is_set():
            state_in.event.wait(0.05)
            now = time.monotonic_ns()
            selection = io.decode(ControllerSelection, select_in.take())
            if selection is not None:
                try:
                    core.select(selection.controller, selection.gains, selection.preset)
                    selection_error = ""
                except ValueError as exc:
                    io.count_rejected(ControllerSelection.SCHEMA)
                    selection_error = str(exc)
            reference = io.decode(HandwheelCommand, reference_in.take())
            if reference is not None:
                core.on_reference(reference, now)
            state = io.decode(WheelState, state_in.take())
            if state is not None:
                command = core.on_state(state, now)
                if command is not None:
                    torque_pub.put(command.encode())
                    compute_us.add((time.monotonic_ns() - now) / 1e3)
            if status.due():
                p50, p99 = compute_us.percentiles(50, 99)
                io.publish_status(
                    core.controller_name,
                    {
                        "compute_p50_us": p50,
                        "compute_p99_us": p99,
                        **{f"gain.{k}": v for k, v in core.law.gains().items()},
                    },
                    {**vars(core.counters), "state_overwritten": state_in.overwritten},
                    detail=selection_error,
                )
    return 0
