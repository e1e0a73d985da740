"""The demo's processes as one context: plan them (ports, relays, wheel limits), start them, stop them all.

``sbw demo`` and ``sbw sweep --live`` share it. ``plan_demo`` checks the demo's flags (a bad one is a
``DemoPlanError`` before any child starts); ``running_demo`` starts the router (routed), the delay relays
(``sbw.demo.relays``), the nodes and a passive observer, yields them, and on exit closes the observer's
session and stops every child (``ProcessGroup.stop``), whatever happened inside; ``wait_engaged``
waits for the loop to close.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from foundation.keys import Keys
from foundation.zenoh_settings import Ports, ZenohSettings
from sbw.demo.launcher import ProcessGroup
from sbw.demo.relays import NetDelay, RelayPlan

if TYPE_CHECKING:
    from sbw.demo.watcher import VehicleWatcher

ENGAGE_TIMEOUT_S = 30.0
CONSOLE_MAX_DELAY_S = 0.3  # the console's delay slider ends here (or at the profiles' largest, if larger)
RELAY_START_TIMEOUT_S = 30.0  # a relay's port listens once Python and numpy are loaded: seconds on a busy machine
RECORDER_BELOW_NODES = 10  # SCHED_FIFO levels between the nodes and the recorder
RECORDER_START_S = 60.0  # the recorder's own start-up (imports, session) on a loaded machine
RECORDER_STOP_S = 60.0  # it writes what it has queued (a backlog on a loaded machine), then the footer


class DemoPlanError(ValueError):
    """A demo flag that cannot work, found before any child starts (the command line: one line, exit status 2)."""


class DemoDidNotStart(DemoPlanError):
    """A child exited, or a port or the closed loop did not come up in time (a loaded machine, a port in use)."""


@dataclass(frozen=True)
class DemoPlan:
    """Where everything of one demo goes: derived from its flags, checked, nothing started yet."""

    topology: str
    keys: Keys
    ports: Ports
    delay: NetDelay
    relays: list[RelayPlan]
    wheel_limits: tuple[float, int]  # (max_command_age_s, remembered_samples)
    direct: ZenohSettings  # the observer's (and the relays' own sessions') settings
    delay_control: tuple[list[str], float] = ([], 0.0)  # the console's paths (PATH=RELAY:DIRECTION), slider end s


@dataclass
class RunningDemo:
    observer: VehicleWatcher
    group: ProcessGroup
    secure: bool
    exit_codes: dict[str, int] = field(default_factory=dict)  # filled once every child has stopped


def plan_demo(args: argparse.Namespace) -> DemoPlan:
    """The demo's plan from its flags (``sbw demo``'s namespace); DemoPlanError for a bad one."""
    from controller_node.registry import make_params, parse_gains, resolve_gains
    from handwheel_node.core import parse_profile
    from sbw.demo.launcher import observer_settings
    from sbw.demo.relays import delay_paths, demo_delay, plan_relays, through_relays
    from wheel_node.core import WheelParams

    if not 1024 <= args.port_base <= 65000:
        raise DemoPlanError(f"--port-base must be in 1024..65000, got {args.port_base}")
    record = getattr(args, "record", None)
    if record is not None and (record.exists() or not record.parent.is_dir()):
        why = "exists (recordings are never overwritten)" if record.exists() else "is not in a folder"
        raise DemoPlanError(f"--record {record} {why}")
    # bad choices are usage errors here, not a dead child later
    parse_profile(args.profile)
    make_params(args.controller, resolve_gains(args.controller, args.preset, parse_gains(args.gain)))
    if args.secure and args.topology == "p2p":
        raise DemoPlanError("--secure runs through a router (authentication and access control live there): not p2p")
    topology = "routed" if args.secure else args.topology or "p2p"
    args.topology = topology
    ports = Ports(args.port_base, args.router_port)
    console_relay = not (args.no_console or getattr(args, "no_console_relay", False) or args.secure)
    feedback = getattr(args, "feedback_net_delay", None)
    if feedback is not None and not bilateral(args):
        raise DemoPlanError("--feedback-net-delay delays a bilateral hand-wheel's feedback: add --handwheel bilateral")
    if bilateral(args) and args.controller == "predictor":
        raise DemoPlanError("--handwheel bilateral runs the laws without their own delay kernel: not the predictor")
    delay = demo_delay(args.net_delay, args.sensor_net_delay, args.reference_net_delay, console_relay, feedback)
    if args.secure and delay.any:  # the relays' own sessions have no identity in the secured router's policy
        raise DemoPlanError("--secure and the --*net-delay relays do not combine yet: inject delay unsecured")
    relays = plan_relays(topology, ports, _relay_port_base(args, ports, delay.any), delay)
    direct = through_relays("observer", observer_settings(topology, ports), relays)  # type: ignore[arg-type]
    controlled = [] if args.no_console else delay_paths(relays, delay)
    control_max_s, wheel_limits = _wheel_limits(args, delay, controlled)
    WheelParams(playout_delay_s=getattr(args, "playout_delay", 0.0), max_command_age_s=wheel_limits[0])
    return DemoPlan(
        topology, Keys(args.vehicle), ports, delay, relays, wheel_limits, direct, (controlled, control_max_s)
    )


def node_commands(
    args: argparse.Namespace, wheel_limits: tuple[float, int], delay_control: tuple[list[str], float] = ([], 0.0)
) -> dict[str, list[str]]:
    """The ``sbw`` sub-commands of each node, without Zenoh flags; ``delay_control``: the console's delay
    paths (``PATH=RELAY:DIRECTION``) and its slider's end in s."""
    common = ["--vehicle", args.vehicle]
    gains = [item for g in args.gain for item in ("--gain", g)]
    rt = ["--rt-priority", str(args.rt_priority)]
    law = ["--controller", args.controller, "--preset", args.preset]
    age, samples = wheel_limits
    fresh = ["--e2e-max-age", repr(age)]  # a path's delay may vary by as much as the loop delay the limits cover
    limits = ["--max-command-age", repr(age), "--remembered-samples", str(samples), *fresh]
    actuator = ["--no-actuator-limits"] if args.no_actuator_limits else []  # the wheel's and the law's alike
    playout = getattr(args, "playout_delay", 0.0)  # the wheel's play-out buffer (sbw demo --playout-delay)
    wheel = ["wheel", "--rate", str(args.rate), "--initial-angle", str(args.initial_angle), *limits, *actuator]
    wheel += ["--playout-delay", repr(playout)] if playout else []
    wheel += ["--reference-rate", repr(args.wheel_reference_rate)]
    wheel += rack_force_flags(args)
    wire = ["--wire", getattr(args, "wire", "binary")]
    estimation = ["--estimator", args.estimator, "--clock", args.clock]
    commands = {
        "wheel": [*wheel, *wire, *rt, *common],
        "controller": ["controller", *law, *gains, *estimation, *actuator, *fresh, *wire, *rt, *common],
        "handwheel": ["handwheel", "--profile", args.profile, "--rate", str(args.rate), *wire, *rt, *common],
    }
    if not args.no_console:
        paths, max_s = delay_control
        control = [item for path in paths for item in ("--net-delay-path", path)]
        control += ["--max-net-delay-ms", repr(round(max_s * 1e3, 3))] if paths else []
        console = ["console", "--port", str(args.console_port), *law, "--profile", args.profile]
        console += ["--observe", "full"] if full_rate_observers(args) else []
        speed = getattr(args, "speed", None)
        console += [] if speed is None else ["--speed", repr(speed)]
        commands["console"] = [*console, *control, *common]
    if bilateral(args):
        commands["controller"] += ["--handwheel", "bilateral"]
        commands["handwheel"] += ["--handwheel", "bilateral", *operator_flags(args), *fresh]
        commands["handwheel"] += ["--initial-angle", str(args.initial_angle)]
        if "console" in commands:
            commands["console"] += ["--handwheel", "bilateral"]
    return commands


@contextmanager
def running_demo(args: argparse.Namespace, plan: DemoPlan, log: TextIO | None = None) -> Iterator[RunningDemo]:
    """Start the router, the relays, the nodes and the observer; stop them all on exit.

    The children's output and the table of what runs where go to ``log`` (default: stderr).
    """
    from foundation.zenoh_io import open_session
    from sbw.demo.launcher import describe, node_settings, router_settings, wait_for_port
    from sbw.demo.relays import relay_session, through_relays
    from sbw.demo.watcher import VehicleWatcher
    from sbw.security.config import secure_layout

    out = log or sys.stderr
    group = ProcessGroup(log=log)
    recorder = ProcessGroup(log=log)  # stopped after the nodes, so their last lines and statuses are in the file
    ports = plan.ports
    with secure_layout(args.secure, plan.keys, ports.router) as secure:
        running: RunningDemo | None = None
        try:
            if plan.topology == "routed":
                settings = secure.router_settings() if secure else router_settings(ports)
                rt = ["--rt-priority", str(args.rt_priority)]
                group.start("router", ["router", *rt, *settings.as_flags()], describe(settings))
                if not wait_for_port(ports.router):  # clients give up at once on a router not yet listening
                    raise DemoDidNotStart(f"the router did not listen on port {ports.router}")
            observing = secure.node_settings("observer") if secure else plan.direct
            if args.record is not None:  # before the nodes: it sees them come up
                recording = secure.node_settings("recorder") if secure else observing
                child = recorder.start(
                    "recorder", [*recorder_command(args, plan.wheel_limits), *recording.as_flags()], describe(recording)
                )
                _wait_for_recording(args.record, child)
            for relay in plan.relays:  # before the nodes: they connect through them
                where = f"{relay.client} -> :{relay.listen_port} -> {relay.server} :{relay.target_port}"
                settings = relay_session(relay, plan.direct)
                group.start(f"relay-{relay.name}", relay.command(args.vehicle, args.rt_priority, settings), where)
                if not wait_for_port(relay.listen_port, RELAY_START_TIMEOUT_S):
                    raise DemoDidNotStart(f"the {relay.name} relay did not listen on port {relay.listen_port}")
            for name, command in node_commands(args, plan.wheel_limits, plan.delay_control).items():
                if secure:
                    settings = secure.node_settings(name)
                else:
                    settings = through_relays(name, node_settings(plan.topology, name, ports), plan.relays)  # type: ignore[arg-type]
                group.start(name, [*command, *settings.as_flags()], describe(settings))
            setup = f"{plan.topology}{', secured' if secure else ''}"
            print(f"sbw demo ({setup}, {args.controller}, profile {args.profile}):", file=out)
            print(group.table(), file=out, flush=True)
            if recorder.children:
                print(recorder.table(), file=out, flush=True)
            session = open_session(observing, "observer")
            try:
                watcher = VehicleWatcher(
                    session, plan.keys, full_rate=full_rate_observers(args), bilateral=bilateral(args)
                )
                running = RunningDemo(watcher, group, secure is not None)
                try:
                    yield running
                finally:
                    running.observer.close()
            finally:
                session.close()
        finally:
            codes = group.stop()
            codes.update(recorder.stop(timeout_s=RECORDER_STOP_S))
            if running is not None:
                running.exit_codes = codes


def rack_force_flags(args: argparse.Namespace) -> list[str]:
    """The wheel's ``--rack-force`` and ``--speed`` of ``sbw demo`` (none: the thesis's load, as always)."""
    rack_force, speed = getattr(args, "rack_force", "thesis"), getattr(args, "speed", None)
    flags = [] if rack_force == "thesis" else ["--rack-force", rack_force]
    return flags + ([] if speed is None else ["--speed", repr(speed)])


def operator_flags(args: argparse.Namespace) -> list[str]:
    """The hand-wheel side's flags of ``sbw demo --handwheel bilateral`` (``sbw.cli.bilateral``), for its child."""
    flags = ["--passivity", args.passivity, "--driver", args.driver, "--feel", args.feel, "--device", args.device]
    flags += [item for change in args.grip_change for item in ("--grip-change", change)]
    return flags + ([] if args.feel_gain is None else ["--feel-gain", repr(args.feel_gain)])


def bilateral(args: argparse.Namespace) -> bool:
    """``--handwheel bilateral``: the hand-wheel model, the road's feedback (``sbw sweep --live`` has neither)."""
    return getattr(args, "handwheel", "reference") == "bilateral"


def full_rate_observers(args: argparse.Namespace) -> bool:
    """``--observers full``: the demo's evaluation and the console read the 1 kHz streams (else the telemetry)."""
    return getattr(args, "observers", "telemetry") == "full"


def run_config(args: argparse.Namespace, wheel_limits: tuple[float, int] | None = None) -> dict[str, str]:
    """The run's configuration for a recording's ``sbw.run`` metadata (what ``sbw sim replay`` reads back): with
    the wheel's limits (``plan_demo``'s), the watchdog settings the wheel runs with, which the replay models."""
    from controller_node.registry import parse_gains, resolve_gains
    from wheel_node.core import WheelParams
    from wheel_node.simulated import SimulationParams

    config = {
        "recorded_by": "sbw demo --record",
        "controller": args.controller,
        "preset": args.preset,
        "gains": json.dumps(resolve_gains(args.controller, args.preset, parse_gains(args.gain))),
        "profile": args.profile,
        # the seam for network-delay injection: a demo flag --net-delay PROFILE is recorded here as given
        "injected_delay": str(getattr(args, "net_delay", None) or "none"),
        "topology": args.topology,
        "wire": getattr(args, "wire", "binary"),
        "secure": str(args.secure).lower(),
        "rate_hz": str(args.rate),
        "initial_angle_rad": str(args.initial_angle),
        "rt_priority": str(args.rt_priority),
        "console": str(not args.no_console).lower(),
        "duration_s": "until stopped" if args.duration is None else str(args.duration),
        "wheel": "sbw wheel defaults: encoder seed 0, stribeck as_written, actuator "
        + ("without limits (--no-actuator-limits)" if args.no_actuator_limits else "40 Nm and 20000 Nm/s"),
        "command_line": " ".join(["sbw", *sys.argv[1:]]),
    }
    if wheel_limits is not None:  # the demo's wheel: its defaults but the command-age limit the plan sizes
        wheel, simulation = WheelParams(max_command_age_s=wheel_limits[0]), SimulationParams()
        for name in ("watchdog_timeout_s", "max_command_age_s", "recovery_hysteresis_s"):
            config[f"wheel_{name}"] = repr(getattr(wheel, name))
        config["wheel_safe_damping_nms"] = repr(simulation.safe_damping_nms)
    return config


def recorder_command(args: argparse.Namespace, wheel_limits: tuple[float, int] | None = None) -> list[str]:
    """``sbw record`` for ``--record``: the run's configuration as metadata, its writer real-time below the nodes.

    Below every node (``recorder_priority``): a recorder must never delay a
    node's publications (a process that preempts a node's sending thread holds
    it off its core, and a DROP publisher held off drops what it would have
    sent). Above the machine's normal processes: what a recorder has received
    and not yet written is lost if it dies, and at normal priority, beside
    real-time nodes that fill the cores, its writer can fall far more than a
    flush period behind. Only the writer thread runs real-time: Zenoh's receive
    threads only queue, and at normal priority they never take a core from a
    node. ``benchmarks/recorder_load.py`` measures the loop's deadline misses
    and delay with and without a recorder (``--recorder-rt-priority`` for
    another priority), ``tests/test_recording_live.py`` what a SIGKILLed
    recorder loses.
    """
    meta = [item for key, value in run_config(args, wheel_limits).items() for item in ("--meta", f"{key}={value}")]
    priority = ["--rt-priority", str(recorder_priority(args.rt_priority))]
    return ["record", "-o", str(args.record), "--vehicle", args.vehicle, *priority, *meta]


def recorder_priority(node_priority: int) -> int:
    """The recorder's SCHED_FIFO priority beside nodes at ``node_priority``: 10 below, at least 1; 0 (normal)
    beside nodes at normal priority or at 1."""
    return max(node_priority - RECORDER_BELOW_NODES, 1) if node_priority > 1 else 0


def _wait_for_recording(path: Path, child: Any) -> None:
    """The recorder writes the file's header and metadata just before it subscribes."""
    deadline = time.monotonic() + RECORDER_START_S
    while not (path.exists() and path.stat().st_size > 0):
        if child.process.poll() is not None or time.monotonic() > deadline:
            raise DemoPlanError(f"the recorder did not start writing {path}")
        time.sleep(0.05)


def wait_engaged(demo: RunningDemo, stop: threading.Event, timeout_s: float = ENGAGE_TIMEOUT_S) -> bool:
    """Wait until the wheel reports the loop engaged: True, or False if ``stop`` was set first.

    DemoDidNotStart if a child exits or the loop does not close within ``timeout_s``.
    """
    deadline = time.monotonic() + timeout_s
    while not stop.is_set():
        if demo.observer.watchdog() == "engaged":
            return True
        dead = demo.group.exited()
        if dead or time.monotonic() > deadline:
            why = f"{', '.join(c.name for c in dead)} exited" if dead else f"no closed loop after {timeout_s:.0f} s"
            raise DemoDidNotStart(f"the demo did not start: {why}")
        time.sleep(0.05)
    return False


def _relay_port_base(args: argparse.Namespace, ports: Ports, wanted: bool) -> int:
    """The relays' first port: ``--relay-port-base``, else the first block after the nodes' clear of the router
    and of the console's page."""
    from sbw.demo.relays import relay_ports

    taken = {*ports.mesh().values(), *([ports.router] if args.topology == "routed" else [])}
    taken |= set() if args.no_console else {args.console_port}
    if args.relay_port_base is None:
        base = args.port_base + 4
        while set(relay_ports(args.topology, base)) & taken:
            base += 1
        return base
    base = args.relay_port_base
    if wanted and (not 1024 <= base <= 65000 or set(relay_ports(args.topology, base)) & taken):
        clear = f"clear of the nodes' and the console's ports {sorted(taken)}"
        raise DemoPlanError(f"--relay-port-base {base}: needs 1024..65000, {clear}")
    return base


def _wheel_limits(args: argparse.Namespace, delay: NetDelay, controlled: list[str]) -> tuple[float, tuple[float, int]]:
    """The console's delay-slider end (s), and the wheel's command-age and sample limits for the largest loop
    delay this run can see: the profiles', or the slider's end on each loop path the console controls."""
    from foundation.delay import parse_delay
    from wheel_node.core import limits_for_delay

    loop_paths = ("command", "sensor")
    models = {path: parse_delay(spec) for path, spec in asdict(delay).items() if spec is not None}  # bad: exit 2
    largest = sum(models[path].max_delay_s for path in loop_paths if path in models)
    control_max_s = max([CONSOLE_MAX_DELAY_S, *(m.max_delay_s for m in models.values())])
    if controlled:
        largest = max(largest, control_max_s * sum(p.partition("=")[0] in loop_paths for p in controlled))
    if args.max_net_delay is not None:
        if not 0.0 <= args.max_net_delay < float("inf"):
            raise DemoPlanError(f"--max-net-delay must be >= 0, got {args.max_net_delay}")
        if controlled and args.max_net_delay == 0.0:
            raise DemoPlanError("--max-net-delay 0 leaves the console's delay control no range (or --no-console-relay)")
        largest = control_max_s = args.max_net_delay
    return control_max_s, limits_for_delay(largest, args.rate)
