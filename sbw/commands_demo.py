"""``sbw demo``: the three nodes (and a router if routed) as separate processes on loopback.

Without ``--duration`` it runs until Ctrl-C, printing a status line a second;
with ``--duration S`` it measures S seconds of closed loop (from the moment the
wheel engages) and prints a summary (``--json``: one JSON object). Every child
is stopped within 2 s either way, and every Zenoh session is closed.

``--net-delay`` (command path), ``--sensor-net-delay`` and
``--reference-net-delay`` put ``sbw netdelay`` relays on the links that carry
those paths (``sbw.relays``), and size the wheel's command-age and sample
limits for the largest loop delay the profiles can make.
``--record FILE`` records the whole run to MCAP: an ``sbw record`` child started
before the nodes and stopped after them, with the run's configuration as the
file's ``sbw.run`` metadata.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from foundation.delay_grammar import DELAY_HELP
from sbw.cli_common import UsageError, emit
from sbw.commands_nodes import CONTROLLERS, PROFILE_HELP, add_estimator_arg, add_gain_arg, add_rt_priority_arg

ENGAGE_TIMEOUT_S = 30.0
RELAY_START_TIMEOUT_S = 30.0  # a relay's port listens once Python and numpy are loaded: seconds on a busy machine
RECORDER_START_S = 60.0  # the recorder's own start-up (imports, session) on a loaded machine
RECORDER_STOP_S = 60.0  # it writes what it has queued (a backlog on a loaded machine), then the footer


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="run the three nodes over Zenoh on this machine (the main job)")
    p.add_argument("--controller", choices=CONTROLLERS, default="adaptive", help="control law (default adaptive)")
    add_gain_arg(p)
    add_estimator_arg(p)
    p.add_argument("--profile", default="sine", help=PROFILE_HELP)
    p.add_argument("--topology", choices=("p2p", "routed"), default=None, help="p2p mesh (default) or via a router")
    p.add_argument("--secure", action="store_true", help="routed, mutual TLS, passwords, access control (test CA)")
    p.add_argument("--duration", type=float, default=None, help="measure S seconds of closed loop, then stop")
    p.add_argument("--rate", type=float, default=1000.0, help="wheel loop rate in Hz (default 1000)")
    p.add_argument("--initial-angle", type=float, default=0.0, help="pinion angle at engagement, rad")
    p.add_argument("--port-base", type=int, default=7451, help="first of the nodes' loopback ports (default 7451)")
    p.add_argument("--router-port", type=int, default=7447, help="router port for --topology routed (default 7447)")
    p.add_argument("--vehicle", default="demo", help="vehicle name (keys under sbw/<vehicle>/)")
    add_rt_priority_arg(p, default=50)
    p.add_argument("--console-port", type=int, default=8080, help="port of the browser console (default 8080)")
    p.add_argument("--no-console", action="store_true", help="do not start the browser console")
    p.add_argument("--record", type=Path, default=None, metavar="FILE.mcap", help="record the run to an MCAP file")
    p.add_argument("--json", action="store_true", help="print one JSON object (with --duration)")
    g = p.add_argument_group("network delay (a relay on the link that carries the path; none given: no relay)")
    g.add_argument("--net-delay", metavar="PROFILE", help=f"command path, controller -> wheel: {DELAY_HELP}")
    g.add_argument("--sensor-net-delay", metavar="PROFILE", help="sensor path, wheel -> controller (same forms)")
    g.add_argument("--reference-net-delay", metavar="PROFILE", help="reference path, hand-wheel -> controller")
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


def node_commands(args: argparse.Namespace, wheel_limits: tuple[float, int]) -> dict[str, list[str]]:
    """The ``sbw`` sub-commands of each node, without Zenoh flags."""
    common = ["--vehicle", args.vehicle]
    gains = [item for g in args.gain for item in ("--gain", g)]
    rt = ["--rt-priority", str(args.rt_priority)]
    law = ["--controller", args.controller, "--preset", args.preset]
    age, samples = wheel_limits
    limits = ["--max-command-age", repr(age), "--remembered-samples", str(samples)]
    commands = {
        "wheel": ["wheel", "--rate", str(args.rate), "--initial-angle", str(args.initial_angle), *limits, *rt, *common],
        "controller": ["controller", *law, *gains, "--estimator", args.estimator, *rt, *common],
        "handwheel": ["handwheel", "--profile", args.profile, "--rate", str(args.rate), *rt, *common],
    }
    if not args.no_console:
        commands["console"] = ["console", "--port", str(args.console_port), *law, "--profile", args.profile, *common]
    return commands


def run_config(args: argparse.Namespace) -> dict[str, str]:
    """The run's configuration for a recording's ``sbw.run`` metadata (what ``sbw sim replay`` reads back)."""
    from controller_node.registry import parse_gains, resolve_gains

    return {
        "recorded_by": "sbw demo --record",
        "controller": args.controller,
        "preset": args.preset,
        "gains": json.dumps(resolve_gains(args.controller, args.preset, parse_gains(args.gain))),
        "profile": args.profile,
        # the seam for network-delay injection: a demo flag --net-delay PROFILE is recorded here as given
        "injected_delay": str(getattr(args, "net_delay", None) or "none"),
        "topology": args.topology,
        "secure": str(args.secure).lower(),
        "rate_hz": str(args.rate),
        "initial_angle_rad": str(args.initial_angle),
        "rt_priority": str(args.rt_priority),
        "console": str(not args.no_console).lower(),
        "duration_s": "until stopped" if args.duration is None else str(args.duration),
        "wheel": "sbw wheel defaults: encoder seed 0, stribeck as_written, actuator 40 Nm and 20000 Nm/s",
        "command_line": " ".join(["sbw", *sys.argv[1:]]),
    }


def recorder_command(args: argparse.Namespace) -> list[str]:
    """``sbw record`` for ``--record``: the run's configuration as metadata, at normal priority.

    Below every node (they run SCHED_FIFO): a recorder must never delay a
    node's publications (measured before the hand-wheel ran real-time: its
    commands were dropped under load).
    """
    meta = [item for key, value in run_config(args).items() for item in ("--meta", f"{key}={value}")]
    return ["record", "-o", str(args.record), "--vehicle", args.vehicle, *meta]


def _wait_for_recording(path: Path, child: Any) -> None:
    """The recorder writes the file's header and metadata just before it subscribes."""
    deadline = time.monotonic() + RECORDER_START_S
    while not (path.exists() and path.stat().st_size > 0):
        if child.process.poll() is not None or time.monotonic() > deadline:
            raise UsageError(f"the recorder did not start writing {path}")
        time.sleep(0.05)


def run_demo(args: argparse.Namespace) -> int:
    from controller_node.registry import make_params, parse_gains, resolve_gains
    from foundation.keys import Keys
    from foundation.runtime import stop_on_signals
    from foundation.zenoh_io import open_session
    from handwheel_node.source import parse_profile
    from sbw.launcher import (
        Ports,
        ProcessGroup,
        describe,
        node_settings,
        observer_settings,
        router_settings,
        wait_for_port,
    )
    from sbw.observer import Observer
    from sbw.relays import NetDelay, plan_relays, relay_session, through_relays
    from sbw.secure_config import secure_layout

    if args.duration is not None and args.duration <= 0.0:
        raise UsageError(f"--duration must be positive, got {args.duration}")
    if args.json and args.duration is None:
        raise UsageError("--json needs --duration (a live demo prints a status line a second)")
    if not 1024 <= args.port_base <= 65000:
        raise UsageError(f"--port-base must be in 1024..65000, got {args.port_base}")
    if args.record is not None and (args.record.exists() or not args.record.parent.is_dir()):
        why = "exists (recordings are never overwritten)" if args.record.exists() else "is not in a folder"
        raise UsageError(f"--record {args.record} {why}")
    # bad choices are usage errors here, not a dead child later
    parse_profile(args.profile)
    make_params(args.controller, resolve_gains(args.controller, args.preset, parse_gains(args.gain)))
    if args.secure and args.topology == "p2p":
        raise UsageError("--secure runs through a router (authentication and access control live there): not p2p")
    args.topology = "routed" if args.secure else args.topology or "p2p"
    keys = Keys(args.vehicle)
    ports = Ports(args.port_base, args.router_port)
    delay = NetDelay(args.net_delay, args.sensor_net_delay, args.reference_net_delay)
    if args.secure and delay.any:  # the relays' own sessions have no identity in the secured router's policy
        raise UsageError("--secure and the --*net-delay relays do not combine yet: inject delay unsecured")
    relays = plan_relays(args.topology, ports, _relay_port_base(args, ports, delay.any), delay)
    wheel_limits = _wheel_limits(args, delay)
    direct = through_relays("observer", observer_settings(args.topology, ports), relays)
    group = ProcessGroup()
    recorder = ProcessGroup()  # stopped after the nodes, so their last lines and statuses are in the file
    with stop_on_signals() as stop, secure_layout(args.secure, keys, ports.router) as secure:
        try:
            if args.topology == "routed":
                settings = secure.router_settings() if secure else router_settings(ports)
                rt = ["--rt-priority", str(args.rt_priority)]
                group.start("router", ["router", *rt, *settings.as_flags()], describe(settings))
                if not wait_for_port(ports.router):  # clients give up at once on a router not yet listening
                    raise UsageError(f"the router did not listen on port {ports.router}")
            observing = secure.node_settings("observer") if secure else direct
            if args.record is not None:  # before the nodes: it sees them come up
                recording = secure.node_settings("recorder") if secure else observing
                child = recorder.start(
                    "recorder", [*recorder_command(args), *recording.as_flags()], describe(recording)
                )
                _wait_for_recording(args.record, child)
            for plan in relays:  # before the nodes: they connect through them
                where = f"{plan.client} -> :{plan.listen_port} -> {plan.server} :{plan.target_port}"
                settings = relay_session(plan, direct)
                group.start(f"relay-{plan.name}", plan.command(args.vehicle, args.rt_priority, settings), where)
                if not wait_for_port(plan.listen_port, RELAY_START_TIMEOUT_S):
                    raise UsageError(f"the {plan.name} relay did not listen on port {plan.listen_port}")
            for name, command in node_commands(args, wheel_limits).items():
                if secure:
                    settings = secure.node_settings(name)
                else:
                    settings = through_relays(name, node_settings(args.topology, name, ports), relays)
                group.start(name, [*command, *settings.as_flags()], describe(settings))
            setup = f"{args.topology}{', secured' if secure else ''}"
            print(f"sbw demo ({setup}, {args.controller}, profile {args.profile}):", file=sys.stderr)
            print(group.table(), file=sys.stderr, flush=True)
            if recorder.children:
                print(recorder.table(), file=sys.stderr, flush=True)
            if not args.no_console:
                print(f"console: http://127.0.0.1:{args.console_port}/", file=sys.stderr, flush=True)
            session = open_session(observing, "observer")
            try:
                observer = Observer(session, keys)
                try:
                    result = _supervise(args, observer, group, stop)
                finally:
                    observer.close()
            finally:
                session.close()
        finally:
            codes = group.stop()
            codes.update(recorder.stop(timeout_s=RECORDER_STOP_S))
    if args.record is not None:
        print(f"sbw demo: recorded to {args.record} (recorder exit {codes.get('recorder')})", file=sys.stderr)
    if result is None:
        print(f"sbw demo: stopped; exit codes {codes}", file=sys.stderr)
        return 0
    result["exit_codes"] = codes
    result["net_delay"] = {
        "command": delay.command,
        "sensor": delay.sensor,
        "reference": delay.reference,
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


def _relay_port_base(args: argparse.Namespace, ports: Any, wanted: bool) -> int:
    """The relays' first port: ``--relay-port-base``, else the first block after the nodes' clear of the router."""
    from sbw.relays import relay_ports

    taken = {*ports.mesh().values(), *([ports.router] if args.topology == "routed" else [])}
    if args.relay_port_base is None:
        base = args.port_base + 4
        while set(relay_ports(args.topology, base)) & taken:
            base += 1
        return base
    base = args.relay_port_base
    if wanted and (not 1024 <= base <= 65000 or set(relay_ports(args.topology, base)) & taken):
        raise UsageError(f"--relay-port-base {base}: needs 1024..65000, clear of the nodes' ports {sorted(taken)}")
    return base


def _wheel_limits(args: argparse.Namespace, delay: Any) -> tuple[float, int]:
    """The wheel's command-age and sample limits for the largest loop delay this run can see."""
    from foundation.delay import parse_delay
    from wheel_node.wheel import limits_for_delay

    models = {path: parse_delay(spec) for path, spec in asdict(delay).items() if spec is not None}  # bad: exit 2
    largest = sum(models[path].max_delay_s for path in ("command", "sensor") if path in models)
    if args.max_net_delay is not None:
        if not 0.0 <= args.max_net_delay < float("inf"):
            raise UsageError(f"--max-net-delay must be >= 0, got {args.max_net_delay}")
        largest = args.max_net_delay
    return limits_for_delay(largest, args.rate)


def _supervise(args: argparse.Namespace, observer: Any, group: Any, stop: threading.Event) -> dict[str, Any] | None:
    """Wait for the loop to close, then measure (``--duration``) or report live until stopped."""
    deadline = time.monotonic() + ENGAGE_TIMEOUT_S
    while not stop.is_set():
        state = observer.latest_state()
        if state is not None and state.watchdog == "engaged":
            break
        dead = group.exited()
        if dead or time.monotonic() > deadline:
            why = (
                f"{', '.join(c.name for c in dead)} exited"
                if dead
                else f"no closed loop after {ENGAGE_TIMEOUT_S:.0f} s"
            )
            raise UsageError(f"the demo did not start: {why}")
        time.sleep(0.05)
    if stop.is_set():
        return None
    print("sbw demo: loop closed" + ("" if args.duration else "; Ctrl-C stops"), file=sys.stderr, flush=True)
    if args.duration is not None:
        return _measure(args, observer, stop)
    _live(observer, group, stop)
    return None


def _measure(args: argparse.Namespace, observer: Any, stop: threading.Event) -> dict[str, Any]:
    from sbw.evaluation import deadline_miss_ratio, e2e_deadline_miss_ratio, engaged, live_run

    before = observer.status("wheel")
    observer.clear()
    stop.wait(args.duration)
    after = observer.status("wheel")
    snap = observer.snapshot()
    controller = snap.status["controller"].state if "controller" in snap.status else args.controller
    result: dict[str, Any] = live_run(engaged(snap.states)).summary(controller)
    if after is None:
        raise UsageError(f"no wheel status in {args.duration:g} s of measurement: no deadline ratios")
    result["deadline_miss_ratio"] = deadline_miss_ratio(before, after)  # wheel-local: its tick late
    result["e2e_deadline_miss_ratio"] = e2e_deadline_miss_ratio(before, after)  # command not applied by the next
    result["topology"] = args.topology
    result["secure"] = args.secure
    result["duration_s"] = args.duration
    result["profile"] = args.profile
    result["nodes_alive"] = sorted(snap.alive)
    result["node_status"] = {
        name: {"state": s.state, "metrics": s.metrics, "counters": s.counters} for name, s in snap.status.items()
    }
    result["interrupted"] = stop.is_set()
    return result


def _live(observer: Any, group: Any, stop: threading.Event) -> None:
    from sbw.evaluation import engaged, live_run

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
            s = live_run(engaged(snap.states)).summary(controller.state if controller else "?")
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


def _percent(status: Any, metric: str) -> str:
    """A ratio from a node's status as a percentage, '-' when the status or the metric is missing."""
    value = status.metrics.get(metric) if status else None
    return "-" if value is None else f"{100 * value:.2f}%"
