"""Wheel node adapter: runs ``WheelCore`` in real time over Zenoh, in front of a simulated or a CANopen actuator.

Every period (1 kHz by default, absolute deadlines) it publishes a wheel-state
sample, and every 20 ms the telemetry of the samples since (``wheel_node.telemetry``:
the newest sample and every applied command's delay and error, for observers that
need not take the 1 kHz stream); between samples it sleeps on the torque input and applies a command
the moment one arrives, and it wakes at the watchdog's deadline, so the safe
state follows the last command by the timeout, not by the timeout plus a tick.
Torque commands are E2E-checked as the loop takes them, each on its arrival
time (``foundation.zenoh_io.ProtectedLatest``); only ok ones reach the core. An
ArmCommand on .../wheel/arm re-arms a tripped wheel (and resets the E2E check of
the torque stream). Status at 10 Hz: rate, lateness, deadline
misses (wheel-local: this loop's tick finishing late, or without a sample;
end-to-end: a sample's command not applied before the next sample, from
``WheelCore``), loop delay percentiles, state and why (``detail``), safe-state
latency, counters (the core's, the E2E classes ``e2e.torque.*``, a drive's
``can.*`` and ``drive.*``).

The actuator (``--actuator``): ``sim``, the plant simulated in this process (a
sample at each tick); ``canopen``, a CiA 402 drive on a CAN bus
(``wheel_node.drive.master``: a SYNC at each tick, the sample once the drive's
feedback for it has come, the drive's target sent whenever it changes).

Beside the loop's own traffic, two low-rate inputs (``SideInputs``): the
hand-wheel's commands, the reference of the wheel's own tracking-error check
(``wheel_node.reference``), thinned to ``--reference-rate`` by Zenoh itself
(its ingress downsampling, before any Python callback: a subscription at the
hand-wheel's full rate costs the 1 kHz loop's process CPU,
``benchmarks/wheel_reference_cost.py``) and E2E-checked as the decimated
stream it is (``e2e.handwheel.*``; 0 turns it off, and the check then cannot
judge the error); and the controller's clock requests on
.../clock/wheel/request, stamped on arrival in the subscriber callback (t2)
and answered from the loop with a ClockReply (t3: just before it is sent;
``foundation.clock``).

The rack force (``--rack-force``, ``--actuator sim`` only): the thesis's
disturbance (the default), or the single-track road model at ``--speed``
km/h (``wheel_node.simulated``), whose speed then follows the console's
(``ConsoleView`` on .../console/view, a side input); the status then holds
``road.speed_kmh``, ``road.lateral_acceleration_m_s2`` and
``road.rack_torque_nm``.
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from foundation.can_settings import CanSettings
from foundation.clock_server import answer
from foundation.e2e import E2EParams
from foundation.keys import Keys
from foundation.messages import ArmCommand, ClockRequest, ConsoleView, HandwheelCommand, TorqueCommand
from foundation.node import NodeIO, node_io
from foundation.runtime import Cadence, RateKeeper, RollingStats, request_realtime
from foundation.zenoh_io import (
    Latest,
    ProtectedLatest,
    ProtectedPublisher,
    StampedLatest,
    control_publisher,
    status_publisher,
    subscribe_latest,
    subscribe_protected,
    subscribe_stamped,
)
from foundation.zenoh_settings import ZenohSettings
from wheel_node.core import WheelCore, WheelParams
from wheel_node.limiter import TravelLimits
from wheel_node.supervision import LossOfControlParams
from wheel_node.telemetry import TelemetryWindow

TELEMETRY_PERIOD_S = 0.02  # observers read the loop at 50 Hz (WheelTelemetry): the console draws at 30 Hz


def build_link(args: argparse.Namespace, params: WheelParams):
    """The actuator of ``--actuator`` and its side of the loop; ValueError (a usage error) on bad settings."""
    if args.actuator != "sim" and getattr(args, "rack_force", "thesis") != "thesis":
        raise ValueError("--rack-force single-track needs the simulated plant (--actuator sim)")
    if args.actuator == "sim":  # the plant's simulation (and numba) only then
        from wheel_node.simulated import SimulatedLink, actuation_from_args

        return SimulatedLink(actuation_from_args(args, params.limits))
    from wheel_node.drive.actuation import DriveParams  # python-can and canopen only with a drive
    from wheel_node.drive.master import CanopenLink
    from wheel_node.drive.scaling import load_config

    config = load_config(Path(args.drive_config))
    timeout = args.watchdog_timeout
    if config.heartbeat_timeout_ms / 1e3 > timeout:
        raise ValueError(
            f"the drive's heartbeat_timeout_ms ({config.heartbeat_timeout_ms}) must be within --watchdog-timeout"
        )
    drive = DriveParams(feedback_timeout_s=timeout, heartbeat_timeout_s=config.heartbeat_timeout_ms / 1e3)
    return CanopenLink(CanSettings.from_args(args), config, drive, timeout)


def wheel_params(args: argparse.Namespace) -> WheelParams:
    """The wheel's settings from its flags; an unset limit keeps WheelParams' default."""
    limits = {"max_command_age_s": args.max_command_age, "remembered_samples": args.remembered_samples}
    return WheelParams(
        watchdog_timeout_s=args.watchdog_timeout,
        recovery_hysteresis_s=args.recovery_hysteresis,
        limits=None if args.no_travel_limits else TravelLimits(args.angle_limit, args.angle_rate_limit),
        loss_of_control=None if args.no_loss_of_control else LossOfControlParams(),
        playout_delay_s=args.playout_delay,
        **{name: value for name, value in limits.items() if value is not None},
    )


def thinned(settings: ZenohSettings, key: str, rate_hz: float) -> ZenohSettings:
    """The session's settings with the puts on ``key`` it receives downsampled to ``rate_hz`` by Zenoh (a
    ``--cfg`` of the user's own on ``downsampling`` comes after, and wins)."""
    rule = {"messages": ["put"], "flows": ["ingress"], "rules": [{"key_expr": key, "freq": rate_hz}]}
    return replace(settings, cfg=(f"downsampling:{json.dumps([rule])}", *settings.cfg))


@dataclass
class SideInputs:
    """The wheel's low-rate inputs beside its loop: its own reference, the controller's clock requests, and with
    the single-track road model the console's speed."""

    reference_in: ProtectedLatest[HandwheelCommand] | None  # None: --reference-rate 0
    clock_in: StampedLatest
    clock_pub: object  # the ClockReply publisher
    clock_replies: int = 0
    speed_in: Latest | None = None  # ConsoleView on .../console/view (None: the thesis's rack force)
    set_speed: Callable[[float], float] | None = None  # the road model's, returning the speed it runs at

    def serve(self, core: WheelCore, io: NodeIO, now_ns: int) -> None:
        """Hand the newest reference to the core, answer the newest clock request (t3: now, as it is sent)."""
        reference = self.reference_in.take() if self.reference_in is not None else None
        if reference is not None:
            core.on_reference(reference, now_ns)
        asked = self.clock_in.take_stamped()
        request = io.decode(ClockRequest, asked[0]) if asked is not None else None
        if request is not None:
            self.clock_replies += 1
            reply = answer(request, asked[1], self.clock_replies, time.monotonic_ns())  # type: ignore[index]
            self.clock_pub.put(reply.encode())  # type: ignore[attr-defined]
        if self.speed_in is not None and self.set_speed is not None:
            view = io.decode(ConsoleView, self.speed_in.take())
            if view is not None:
                self.set_speed(view.speed_kmh)

    def reset(self) -> None:
        if self.reference_in is not None:
            self.reference_in.reset()

    def counters(self) -> dict[str, float]:
        own = self.reference_in.counters("handwheel") if self.reference_in is not None else {}
        return {**own, "clock_replies": self.clock_replies}


def side_inputs(
    args: argparse.Namespace, io: NodeIO, keys: Keys, e2e: E2EParams, wake: threading.Event, link
) -> SideInputs:
    reference_in = None
    if args.reference_rate > 0.0:
        thin = replace(e2e, decimated=args.reference_rate < args.rate)
        _sub, reference_in = subscribe_protected(io.session, keys.handwheel_command, HandwheelCommand, thin)
    _clock_sub, clock_in = subscribe_stamped(io.session, keys.clock_request("wheel"), wake)
    side = SideInputs(reference_in, clock_in, control_publisher(io.session, keys.clock_reply("wheel")))
    if getattr(args, "rack_force", "thesis") == "single-track":  # build_link's: the simulated plant
        _view_sub, side.speed_in = subscribe_latest(io.session, keys.console_view)
        side.set_speed = link.actuation.set_speed
    return side


def run(args: argparse.Namespace, stop: threading.Event) -> int:
    params = wheel_params(args)
    link = build_link(args, params)
    core = WheelCore(link.actuation, params)
    link.prepare()
    request_realtime("wheel", args.rt_priority)
    keys = Keys(args.vehicle)
    if not args.reference_rate >= 0.0:
        raise ValueError(f"--reference-rate must be >= 0, got {args.reference_rate}")
    settings = ZenohSettings.from_args(args)
    if 0.0 < args.reference_rate < args.rate:
        settings = thinned(settings, keys.handwheel_command, args.reference_rate)
    with node_io("wheel", settings, keys) as io:
        state_pub = ProtectedPublisher(io.session, keys.wheel_state, args.wire)
        e2e = E2EParams(max_age_s=args.e2e_max_age)
        wake = threading.Event()  # a torque command, a re-arm, a clock request or a drive's feedback
        _sub, torque_in = subscribe_protected(io.session, keys.torque_command, TorqueCommand, e2e, wake)
        _arm_sub, arm_in = subscribe_latest(io.session, keys.arm, wake)
        side = side_inputs(args, io, keys, e2e, wake, link)
        telemetry_pub = status_publisher(io.session, keys.wheel_telemetry)
        try:
            link.start(wake, args.drive_timeout)  # woken by the drive's feedback too
        except RuntimeError as exc:  # DriveSetupError: no drive, or not the configured one
            io.log(f"actuator set-up failed: {exc}", "error")
            link.close()
            return 1
        try:
            loop(args, stop, core, link, io, state_pub, telemetry_pub, torque_in, arm_in, side, wake)
        finally:
            link.close()
            totals = link.all_counters()
            if totals:  # a drive's link: what went over the bus in the whole run (sbw benchmarks read it)
                io.log(f"actuator link totals: {json.dumps(totals)}")
    return 0


def loop(args, stop, core, link, io, state_pub, telemetry_pub, torque_in, arm_in, side, wake) -> None:
    rate = RateKeeper(1.0 / args.rate, spin_s=args.spin)
    delays = RollingStats()
    status = Cadence(0.1)
    telemetry, window = Cadence(TELEMETRY_PERIOD_S), TelemetryWindow()
    t_rate, ticks_at = time.monotonic(), 0
    awaiting_sample = False
    while not stop.is_set():
        lateness = rate.wait(wake=wake, until_ns=earliest(core.watchdog_deadline_ns(), link.deadline_ns()))
        now = time.monotonic_ns()
        wake.clear()  # before take(): a command arriving now sets it again
        if lateness is not None:
            if awaiting_sample:  # the last tick's sample never came (a drive's feedback lost): a missed deadline
                rate.misses += 1
            link.tick(now)
            awaiting_sample = True
        stamp = link.poll(now)
        command = torque_in.take()
        if command is not None:
            core.on_command(command, now)
        arm = io.decode(ArmCommand, arm_in.take())
        if arm is not None and core.arm(now, arm.operator):
            torque_in.reset()  # the torque stream starts over too (e.g. a controller whose clock restarted)
            side.reset()
        side.serve(core, io, now)
        core.check_actuator(now)
        core.check_watchdog(now)
        core.supervise(now)
        if stamp is not None:
            state = core.sample(stamp)
            state_pub.put(state)
            rate.done()
            awaiting_sample = False
            for applied in core.take_new_commands():
                delays.add(applied.loop_delay_s)
                window.add_command(applied)
            window.add_sample(state)
            if telemetry.due() or window.full:
                telemetry_pub.put(window.close(state).encode())
        link.transmit(now)
        if lateness is None or not status.due():  # on ticks, with or without a sample (a drive's feedback lost)
            continue
        elapsed = time.monotonic() - t_rate
        measured_rate = (rate.ticks - ticks_at) / elapsed if elapsed > 0 else 0.0
        t_rate, ticks_at = time.monotonic(), rate.ticks
        publish_status(io, core, link, rate, delays, torque_in, measured_rate, side)


def earliest(*deadlines: int | None) -> int | None:
    due = [d for d in deadlines if d is not None]
    return min(due) if due else None


def publish_status(io, core, link, rate, delays, torque_in, measured_rate: float, side: SideInputs) -> None:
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
            "angle_rad": core.actuation.angle_rad,
            "torque_nm": core.actuation.torque_nm,
            "max_command_age_ms": core.params.max_command_age_s * 1e3,
            "remembered_samples": core.params.remembered_samples,
            "watchdog_timeout_ms": core.params.watchdog_timeout_s * 1e3,
            "recovery_hysteresis_ms": core.params.recovery_hysteresis_s * 1e3,
            "safe_state_latency_ms": core.last_safe_state_latency_s * 1e3,
            "last_trip_ns": float(core.last_trip_ns),
            **link.metrics(),
        },
        {
            **vars(core.counters),
            "ticks": rate.ticks,
            "deadline_misses": rate.misses,
            "skipped_deadlines": rate.skipped,
            "torque_received": torque_in.received,
            **torque_in.counters("torque"),
            **side.counters(),
            **link.all_counters(),
        },
        detail=core.reason or link.detail(),
    )
