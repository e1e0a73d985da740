"""Wheel node adapter: runs ``WheelCore`` in real time over Zenoh.

Every period (1 kHz by default, absolute deadlines) it publishes a wheel-state
sample; between samples it sleeps on the torque input and applies a command
the moment one arrives. Status at 10 Hz: rate, lateness, deadline misses
(wheel-local: this loop's tick finishing late; end-to-end: a sample's command not applied before
the next sample, from ``WheelCore``), loop delay percentiles, watchdog state, counters.
"""

from __future__ import annotations

import argparse
import threading
import time

from foundation.keys import Keys
from foundation.messages import TorqueCommand
from foundation.node import node_io
from foundation.runtime import Cadence, RateKeeper, RollingStats, request_realtime
from foundation.zenoh_io import control_publisher, subscribe_latest
from foundation.zenoh_settings import ZenohSettings
from wheel_node.actuator import Actuator, ActuatorLimits
from wheel_node.plant import PlantParams, PlantState, SbwPlant
from wheel_node.sensor import Encoder, EncoderParams
from wheel_node.wheel import WheelCore, WheelParams


def build_core(args: argparse.Namespace) -> WheelCore:
    limits = ActuatorLimits.realistic() if args.torque_limit is None else ActuatorLimits(args.torque_limit, None)
    if args.no_actuator_limits:
        limits = ActuatorLimits()
    return WheelCore(
        SbwPlant(PlantParams(stribeck=args.stribeck), PlantState(args.initial_angle, 0.0)),
        Actuator(limits),
        Encoder(EncoderParams(seed=args.seed)),
        wheel_params(args),
    )


def wheel_params(args: argparse.Namespace) -> WheelParams:
    """The wheel's settings from its flags; an unset limit keeps WheelParams' default."""
    limits = {"max_command_age_s": args.max_command_age, "remembered_samples": args.remembered_samples}
    return WheelParams(
        watchdog_timeout_s=args.watchdog_timeout,
        playout_delay_s=args.playout_delay,
        **{name: value for name, value in limits.items() if value is not None},
    )


def run(args: argparse.Namespace, stop: threading.Event) -> int:
    request_realtime("wheel", args.rt_priority)
    core = build_core(args)
    keys = Keys(args.vehicle)
    with node_io("wheel", ZenohSettings.from_args(args), keys) as io:
        state_pub = control_publisher(io.session, keys.wheel_state)
        _sub, torque_in = subscribe_latest(io.session, keys.torque_command)
        rate = RateKeeper(1.0 / args.rate, spin_s=args.spin)
        delays = RollingStats()
        status = Cadence(0.1)
        t_rate, ticks_at = time.monotonic(), 0
        measured_rate = 0.0
        while not stop.is_set():
            lateness = rate.wait(wake=torque_in.event)
            now = time.monotonic_ns()
            torque_in.event.clear()  # before take(): a command arriving now sets it again
            command = io.decode(TorqueCommand, torque_in.take())
            if command is not None:
                core.on_command(command, now)
            if lateness is None:
                continue  # woken by a command; the tick's deadline is still ahead
            state_pub.put(core.sample(now).encode())
            rate.done()
            core.check_watchdog(now)
            for _, delay in core.take_new_delays():
                delays.add(delay)
            if status.due():
                elapsed = time.monotonic() - t_rate
                measured_rate = (rate.ticks - ticks_at) / elapsed if elapsed > 0 else 0.0
                t_rate, ticks_at = time.monotonic(), rate.ticks
                p50, p99, late_max = rate.lateness_ns.summary()
                d50, d99, d_max = delays.summary()
                e2e = core.e2e_deadline_miss_ratio
                io.publish_status(
                    core.state,
                    {
                        **({} if e2e is None else {"e2e_deadline_miss_ratio": e2e}),
                        "rate_hz": measured_rate,
                        "lateness_p50_us": p50 / 1e3,
                        "lateness_p99_us": p99 / 1e3,
                        "lateness_max_us": late_max / 1e3,
                        **rate.miss_metric(),
                        "loop_delay_p50_ms": d50 * 1e3,
                        "loop_delay_p99_ms": d99 * 1e3,
                        "loop_delay_max_ms": d_max * 1e3,
                        "plant_time_s": core.plant_time_s,
                        "playout_delay_ms": core.params.playout_delay_s * 1e3,
                        "angle_rad": core.plant.angle,
                        "torque_nm": core.actuator.torque,
                        "max_command_age_ms": core.params.max_command_age_s * 1e3,
                        "remembered_samples": core.params.remembered_samples,
                        "watchdog_timeout_ms": core.params.watchdog_timeout_s * 1e3,
                    },
                    {
                        **vars(core.counters),
                        "ticks": rate.ticks,
                        "deadline_misses": rate.misses,
                        "skipped_deadlines": rate.skipped,
                        "torque_received": torque_in.received,
                        "torque_overwritten": torque_in.overwritten,
                    },
                )
    return 0
