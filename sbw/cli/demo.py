"""``sbw demo``: the three nodes (and a router if routed) as separate processes on loopback.

Without ``--duration`` it runs until Ctrl-C, printing a status line a second;
with ``--duration S`` it measures S seconds of closed loop (from the moment the
wheel engages) and prints a summary (``--json``: one JSON object). Every child
is stopped within 2 s either way, and every Zenoh session is closed.

``--net-delay`` (command path), ``--sensor-net-delay``, ``--reference-net-delay``
and ``--feedback-net-delay`` (a bilateral hand-wheel's road feedback, the
reference's link back) put ``sbw netdelay`` relays on the links that carry
those paths (``sbw.demo.relays``), and size the wheel's command-age and sample
limits for the largest loop delay the profiles can make. With the console,
the command path always gets a relay (at ``none`` unless ``--net-delay`` is
given; ``--no-console-relay`` leaves it out): the console's delay control
changes the profiles of every path with a relay, up to
``sbw.demo.cluster.CONSOLE_MAX_DELAY_S`` (or ``--max-net-delay``), and the
wheel's limits cover that range.

``--record FILE`` records the whole run to MCAP: an ``sbw record`` child started
before the nodes and stopped after them, with the run's configuration as the
file's ``sbw.run`` metadata.

``--handwheel bilateral`` runs the hand-wheel model live (``sbw handwheel --handwheel
bilateral``: the profile is the driver's intention), the controller sends it the
road's feedback, and ``--json`` adds a ``bilateral`` object with the keys of ``sbw
sim run --handwheel bilateral`` computed on what the observer saw
(``sim.bilateral_live``).

The processes themselves (plan, start, stop) are ``sbw.demo.cluster``.
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Any

from foundation.delay_grammar import DELAY_HELP
from sbw.cli.bilateral import add_handwheel_mode, add_operator_arguments, add_rack_force_arguments
from sbw.cli.common import UsageError, emit
from sbw.cli.nodes import (
    CONTROLLERS,
    PROFILE_HELP,
    add_clock_arg,
    add_estimator_arg,
    add_gain_arg,
    add_playout_arg,
    add_reference_rate_arg,
    add_rt_priority_arg,
    add_wire_arg,
)

if TYPE_CHECKING:
    from foundation.messages import NodeStatus

CROWDED_CORES = 2  # at most this many cores, the real-time 1 kHz loop leaves a browser little (docs/console.md)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="run the three nodes over Zenoh on this machine (the main job)")
    p.add_argument("--controller", choices=CONTROLLERS, default="adaptive", help="control law (default adaptive)")
    add_gain_arg(p)
    add_estimator_arg(p)
    add_clock_arg(p)
    p.add_argument("--profile", default="sine", help=PROFILE_HELP)
    p.add_argument("--topology", choices=("p2p", "routed"), default=None, help="p2p mesh (default) or via a router")
    p.add_argument("--secure", action="store_true", help="routed, mutual TLS, passwords, access control (test CA)")
    p.add_argument("--duration", type=float, default=None, help="measure S seconds of closed loop, then stop")
    p.add_argument(
        "--settle",
        type=float,
        default=0.0,
        metavar="S",
        help="with --duration: start measuring S seconds after the loop closes (default 0: at once)",
    )
    p.add_argument("--rate", type=float, default=1000.0, help="wheel loop rate in Hz (default 1000)")
    p.add_argument("--initial-angle", type=float, default=0.0, help="pinion angle at engagement, rad")
    p.add_argument(
        "--no-actuator-limits", action="store_true", help="no torque or rate limit at the wheel (thesis conditions)"
    )
    add_playout_arg(p)
    add_reference_rate_arg(p, "--wheel-reference-rate")
    p.add_argument("--port-base", type=int, default=7451, help="first of the nodes' loopback ports (default 7451)")
    p.add_argument("--router-port", type=int, default=7447, help="router port for --topology routed (default 7447)")
    p.add_argument("--vehicle", default="demo", help="vehicle name (keys under sbw/<vehicle>/)")
    add_rt_priority_arg(p, default=50)
    p.add_argument("--console-port", type=int, default=8080, help="port of the browser console (default 8080)")
    p.add_argument("--no-console", action="store_true", help="do not start the browser console")
    p.add_argument(
        "--no-console-relay",
        action="store_true",
        help="no relay on the command path for the console's delay control unless --net-delay is given "
        "(the control is shown disabled; the loop skips the relay's own cost: benchmarks/relay_overhead.py)",
    )
    add_wire_arg(p)
    p.add_argument(
        "--observers",
        choices=("telemetry", "full"),
        default="telemetry",
        help="what the demo's evaluation and the console read: the wheel's 50 Hz telemetry (default) or "
        "the 1 kHz streams (full)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object (with --duration)")
    add_handwheel_mode(p)
    b = p.add_argument_group("bilateral (with --handwheel bilateral: the profile is the driver's intention)")
    add_operator_arguments(b)
    add_rack_force_arguments(p)  # the wheel's load; the speed is also the console's at the start
    p.add_argument("--record", type=Path, default=None, metavar="FILE.mcap", help="record the run to an MCAP file")
    g = p.add_argument_group("network delay (a relay on the link that carries the path; none given: no relay)")
    g.add_argument("--net-delay", metavar="PROFILE", help=f"command path, controller -> wheel: {DELAY_HELP}")
    g.add_argument("--sensor-net-delay", metavar="PROFILE", help="sensor path, wheel -> controller (same forms)")
    g.add_argument("--reference-net-delay", metavar="PROFILE", help="reference path, hand-wheel -> controller")
    g.add_argument(
        "--feedback-net-delay", metavar="PROFILE", help="feedback path, controller -> a bilateral hand-wheel"
    )
    g.add_argument(
        "--relay-port-base", type=int, default=None, help="first of the relays' 4 ports (default port-base + 4)"
    )
    g.add_argument(
        "--max-net-delay",
        type=float,
        default=None,
        metavar="S",
        help="largest loop delay the wheel's limits must cover (default: the profiles' largest, sensor + command)",
    )
    p.set_defaults(handler=run_demo)


def run_demo(args: argparse.Namespace) -> int:
    import sbw.reports.evaluation  # noqa: F401 (imported now: later, its import time would delay the window)
    from foundation.runtime import stop_on_signals
    from sbw.demo.cluster import plan_demo, running_demo

    if args.duration is not None and args.duration <= 0.0:
        raise UsageError(f"--duration must be positive, got {args.duration}")
    if not args.settle >= 0.0:
        raise UsageError(f"--settle must be >= 0, got {args.settle}")
    if args.json and args.duration is None:
        raise UsageError("--json needs --duration (a live demo prints a status line a second)")
    plan = plan_demo(args)
    with stop_on_signals() as stop, running_demo(args, plan) as demo:
        if not args.no_console:
            print(f"console: http://127.0.0.1:{args.console_port}/", file=sys.stderr, flush=True)
            if (hint := _crowded_browser_hint(args.rate, os.cpu_count() or 1)) is not None:
                print(hint, file=sys.stderr, flush=True)
        result = _supervise(args, demo, stop)
    codes = demo.exit_codes
    if args.record is not None:
        print(f"sbw demo: recorded to {args.record} (recorder exit {codes.get('recorder')})", file=sys.stderr)
    if result is None:
        print(f"sbw demo: stopped; exit codes {codes}", file=sys.stderr)
        return 0
    result["exit_codes"] = codes
    delay, relays, wheel_limits = plan.delay, plan.relays, plan.wheel_limits
    result["net_delay"] = {
        "command": delay.command,
        "sensor": delay.sensor,
        "reference": delay.reference,
        "feedback": delay.feedback,
        "relays": {
            p.name: {"client": p.client, "server": p.server, "port": p.listen_port, "up": p.up, "down": p.down}
            for p in relays
        },
    }
    result["wheel_limits"] = {"max_command_age_s": wheel_limits[0], "remembered_samples": wheel_limits[1]}
    if args.record is not None:
        result["recording"] = str(args.record)
    emit(result, args.json, _text)
    return 0


def _supervise(args: argparse.Namespace, demo: Any, stop: threading.Event) -> dict[str, Any] | None:
    """Wait for the loop to close, then measure (``--duration``) or report live until stopped."""
    from sbw.demo.cluster import wait_engaged

    if not wait_engaged(demo, stop):
        return None
    print("sbw demo: loop closed" + ("" if args.duration else "; Ctrl-C stops"), file=sys.stderr, flush=True)
    if args.duration is not None:
        return _measure(args, demo.observer, stop)
    _live(demo.observer, demo.group, stop)
    return None


def _measure(args: argparse.Namespace, observer: Any, stop: threading.Event) -> dict[str, Any]:
    from foundation.messages import SAFE_STATES
    from sbw.reports.evaluation import counter_delta, deadline_miss_ratio, e2e_deadline_miss_ratio

    stop.wait(args.settle)  # the engagement's transient, left out of the window
    before, law_before = observer.status("wheel"), observer.status("controller")
    observer.clear()
    stop.wait(args.duration)
    after = observer.status("wheel")
    snap = observer.snapshot()
    controller = snap.status["controller"].state if "controller" in snap.status else args.controller
    if after is None:
        raise UsageError(f"no wheel status in {args.duration:g} s of measurement: no deadline ratios")
    run = observed_run(snap, observer.full_rate)
    if run.samples == 0 and after.state in SAFE_STATES:
        why = _why_safe(after)
        raise UsageError(f"the wheel went to its safe state ({why}) before any command of the window was applied")
    result: dict[str, Any] = run.summary(controller)
    result["deadline_miss_ratio"] = deadline_miss_ratio(before, after)  # wheel-local: its tick late
    result["e2e_deadline_miss_ratio"] = e2e_deadline_miss_ratio(before, after)  # command not applied by the next
    result["topology"] = args.topology
    result["wire"] = args.wire
    result["observers"] = args.observers
    result["secure"] = args.secure
    result["duration_s"] = args.duration
    result["settle_s"] = args.settle
    law_after = snap.status.get("controller")
    if law_after is not None:  # the law's own counters (law.*, e.g. the samples in each mode) over the window
        names = [name for name in law_after.counters if name.startswith("law.")]
        result["law_counters"] = {name: counter_delta(law_before, law_after, name) for name in names}
    result["profile"] = args.profile
    result["nodes_alive"] = sorted(snap.alive)
    result["node_status"] = {
        name: {"state": s.state, "metrics": s.metrics, "counters": s.counters} for name, s in snap.status.items()
    }
    if getattr(args, "handwheel", "reference") == "bilateral":
        from sbw.cli.bilateral import live_bilateral

        result["bilateral"] = live_bilateral(args, snap)
    result["interrupted"] = stop.is_set()
    return result


def _crowded_browser_hint(rate_hz: float, cores: int) -> str | None:
    """A word for the operator whose browser shares a small machine with a fast loop, or None."""
    if cores > CROWDED_CORES or rate_hz < 1000.0:
        return None
    return (
        f"sbw demo: {cores} core(s) here: a browser on this machine gets little CPU beside the "
        f"{rate_hz:g} Hz loop, so its page is slow to connect; --rate 500 leaves it room "
        "(what a browser costs the loop: docs/results.md#console_load)"
    )


def _why_safe(wheel: NodeStatus) -> str:
    """The wheel's safe state and the trips its counters name, e.g. "tripped: tracking_error"."""
    causes = [name.removeprefix("trips_") for name, n in wheel.counters.items() if name.startswith("trips_") and n]
    causes += ["watchdog"] * bool(wheel.counters.get("watchdog_trips"))
    return f"{wheel.state}: {', '.join(causes) or 'no cause counted'}"


def observed_run(snap: Any, full_rate: bool) -> Any:
    """The run an observer saw: from the 1 kHz wheel states (``full_rate``) or from the wheel's telemetry."""
    from sbw.reports.evaluation import engaged, live_run, windowed_run

    return live_run(engaged(snap.states)) if full_rate else windowed_run(snap.telemetry)


def _live(observer: Any, group: Any, stop: threading.Event) -> None:
    while not stop.wait(1.0):
        dead = group.exited()
        if dead:
            print(f"sbw demo: {', '.join(c.name for c in dead)} exited; stopping", file=sys.stderr)
            return
        snap = observer.snapshot()
        observer.clear()
        wheel = snap.status.get("wheel")
        controller = snap.status.get("controller")
        try:
            s = observed_run(snap, observer.full_rate).summary(controller.state if controller else "?")
        except ValueError:
            print(f"sbw demo: waiting for the loop (alive: {sorted(snap.alive)})", file=sys.stderr, flush=True)
            continue
        delay = s["loop_delay_ms"]
        print(
            f"t={wheel.metrics.get('plant_time_s', 0.0) if wheel else 0.0:7.1f}s  "
            f"{s['controller']:<8} RMS err {s['rms_error_deg']:6.3f} deg  max {s['max_error_deg']:6.3f}  "
            f"tau {s['rms_torque_nm']:6.2f} Nm  delay p50 {delay['p50'] or 0:5.2f} ms  "
            f"misses {_percent(wheel, 'deadline_miss_ratio')} (e2e {_percent(wheel, 'e2e_deadline_miss_ratio')})  "
            f"wheel {wheel.state if wheel else '?'}  alive {','.join(sorted(snap.alive))}",
            flush=True,
        )


def _text(r: dict[str, Any]) -> str:
    d = r["loop_delay_ms"]
    injected = {k: v for k, v in r["net_delay"].items() if k != "relays" and v is not None}
    return (
        f"{r['controller']} over {r['topology']}{' (secured)' * r['secure']}, {r['duration_s']:g} s, "
        f"{r['samples']} samples: "
        f"RMS error {r['rms_error_deg']:.3f} deg (max {r['max_error_deg']:.3f}), "
        f"RMS torque {r['rms_torque_nm']:.3f} Nm\n"
        f"loop delay p50 {d['p50']:.3f} ms, p99 {d['p99']:.3f} ms, max {d['max']:.3f} ms; "
        f"deadline misses: wheel-local {100 * r['deadline_miss_ratio']:.3f} %, "
        f"end-to-end {100 * r['e2e_deadline_miss_ratio']:.3f} %"
        + ("\ninjected: " + ", ".join(f"{k} {v}" for k, v in injected.items()) if injected else "")
    )


def demo_args(argv: list[str]) -> argparse.Namespace:
    """``sbw demo``'s flags parsed, defaults filled in: how another command (``sbw sweep --live``) runs a demo."""
    from sbw.cli.common import OneLineParser

    parser = OneLineParser(prog="sbw")
    register(parser.add_subparsers(dest="command", parser_class=OneLineParser))
    return parser.parse_args(["demo", *argv])


def _percent(status: Any, metric: str) -> str:
    """A ratio from a node's status as a percentage, '-' when the status or the metric is missing."""
    value = status.metrics.get(metric) if status else None
    return "-" if value is None else f"{100 * value:.2f}%"
