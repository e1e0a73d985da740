"""``sbw wheel|controller|handwheel|router|drive-sim|handwheel-sim``: one node, a router or a simulated CAN device.

The flags live here and the node adapters are imported only when a node
runs, so ``sbw sim`` and ``sbw --help`` never load Zenoh (nor python-can).
``sbw drive-sim`` plays a CiA 402 servo drive and ``sbw handwheel-sim`` a
hand-wheel unit on a CAN bus, for ``sbw wheel --actuator canopen`` and ``sbw
handwheel --input can`` (docs/can-hardware.md).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable
from pathlib import Path

from foundation.can_settings import add_can_args
from foundation.signals import ACTUATOR_TORQUE_LIMIT_NM
from foundation.zenoh_settings import LOOPBACK, ROUTER_PORT, ZenohSettings, add_zenoh_args
from sbw.cli.bilateral import HANDWHEEL_MODES, add_handwheel_mode, add_operator_arguments, add_rack_force_arguments

CONTROLLERS = (
    "adaptive",
    "asmc",
    "artdc",
    "arolc",
    "pid",
    "predictor",
)  # controller_node.registry.CONTROLLERS (tested)
ESTIMATOR_MODELS, DEFAULT_ESTIMATOR = ("cv", "ca", "disturbance"), "cv"  # controller_node.estimation.estimator (tested)
CLOCKS = ("exchange", "system")  # controller_node.core.CLOCK_SOURCES (tested); offline also "oracle" (sim.clocks)
DRIVE_CONFIG = "wheel_node/drive/drive.toml"  # wheel_node.drive.scaling.DEFAULT_CONFIG (tested)
HANDWHEEL_DBC = "handwheel_node/devices/handwheel.dbc"  # handwheel_node.devices.can_codec.DEFAULT_DBC (tested)
ACTUATORS = ("sim", "canopen")
PROFILE_HELP = (
    "sine[:A[:W]], step[:A[:P]], chirp[:A[:F0[:F1[:T]]]], hold[:A], manual[:A], trace:FILE (default sine = sin(t))"
)


def add_gain_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", default="", help="a named gain set of the law (artdc, arolc: tuned)")
    p.add_argument("--gain", action="append", default=[], metavar="NAME=VALUE", help="override a gain of the law")


def add_estimator_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--estimator",
        choices=ESTIMATOR_MODELS,
        default=DEFAULT_ESTIMATOR,
        help=f"Kalman model of the velocity estimate (default {DEFAULT_ESTIMATOR}; "
        "see controller_node.estimation.estimator)",
    )


def add_clock_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--clock",
        choices=CLOCKS,
        default=CLOCKS[0],
        help="the wheel's clock as the controller knows it: exchange (an NTP-style offset measured over the loop's "
        "own links, which assumes symmetric paths; default) or system (the hosts' clocks agree: one host, chrony, "
        "PTP)",
    )


def add_rt_priority_arg(p: argparse.ArgumentParser, default: int = 0) -> None:
    p.add_argument(
        "--rt-priority", type=int, default=default, help=f"SCHED_FIFO priority 1-99 (0: normal; default {default})"
    )


def add_playout_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--playout-delay",
        type=float,
        default=0.0,
        help="de-jitter: the wheel applies each command at its sample's time + S (default 0: on arrival)",
    )


def plant_args(p: argparse.ArgumentParser) -> None:
    """The simulated plant, actuator and encoder (``sbw wheel --actuator sim``, ``sbw drive-sim``)."""
    p.add_argument("--initial-angle", type=float, default=0.0, help="pinion angle at engagement, rad (default 0)")
    p.add_argument("--stribeck", choices=("as_written", "signed"), default="as_written", help="friction form")
    p.add_argument("--torque-limit", type=float, default=None, help="actuator torque limit, Nm (default 40)")
    p.add_argument("--no-actuator-limits", action="store_true", help="no torque or rate limit (thesis conditions)")
    p.add_argument("--no-end-stops", action="store_true", help="a plant without rack end stops (the thesis's)")
    p.add_argument("--seed", type=int, default=0, help="encoder noise seed")


def add_repository_file_arg(p: argparse.ArgumentParser, flag: str, relative: str, what: str) -> None:
    """A FILE flag whose default is a file of this repository."""
    default = Path(__file__).resolve().parents[2] / relative
    p.add_argument(flag, default=str(default), metavar="FILE", help=f"{what} (default: {relative})")


def add_drive_config_arg(p: argparse.ArgumentParser) -> None:
    add_repository_file_arg(p, "--drive-config", DRIVE_CONFIG, "the drive's TOML file: node ID, EDS, scaling")


def wheel_args(p: argparse.ArgumentParser) -> None:
    add_rt_priority_arg(p)
    p.add_argument("--rate", type=float, default=1000.0, help="loop rate in Hz (default 1000)")
    p.add_argument(
        "--actuator",
        choices=ACTUATORS,
        default="sim",
        help="sim: the plant simulated in this process; canopen: a CiA 402 drive on a CAN bus (default sim)",
    )
    plant_args(p)
    add_rack_force_arguments(p)  # --actuator sim: the load the simulated plant meets
    add_drive_config_arg(p)
    p.add_argument(
        "--drive-timeout",
        type=float,
        default=10.0,
        help="--actuator canopen: seconds to wait for the drive (default 10)",
    )
    add_can_args(p)
    p.add_argument("--watchdog-timeout", type=float, default=0.05, help="seconds without a command before fault")
    p.add_argument(
        "--max-command-age",
        type=float,
        default=None,
        metavar="S",
        help="refuse a command whose sample is older than S seconds: the loop delay allowed (default 0.2)",
    )
    p.add_argument(
        "--remembered-samples",
        type=int,
        default=None,
        metavar="N",
        help="samples a command may answer; cover max-command-age at the rate (default 512)",
    )
    p.add_argument(
        "--recovery-hysteresis",
        type=float,
        default=0.0,
        help="after a watchdog fault, seconds of valid commands before re-engaging (default 0: the first)",
    )
    p.add_argument("--angle-limit", type=float, default=8.5, help="software pinion angle limit, rad (default 8.5)")
    p.add_argument(
        "--angle-rate-limit", type=float, default=15.0, help="software pinion rate limit, rad/s (default 15)"
    )
    p.add_argument("--no-travel-limits", action="store_true", help="no software angle or rate limit")
    p.add_argument("--no-loss-of-control", action="store_true", help="do not trip on a lost wheel")
    add_e2e_arg(p)
    add_wire_arg(p)
    add_playout_arg(p)
    add_reference_rate_arg(p, "--reference-rate")
    p.add_argument("--spin", type=float, default=0.0, help="busy-wait this long (s) before each deadline (default 0)")


def add_reference_rate_arg(p: argparse.ArgumentParser, flag: str) -> None:
    p.add_argument(
        flag,
        type=float,
        default=50.0,
        metavar="HZ",
        help="the hand-wheel's commands the wheel takes for its own tracking-error check, thinned by Zenoh to this "
        "rate (default 50; at or above the loop rate: all; 0: none, and the check cannot judge the error)",
    )


def add_e2e_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--e2e-max-age",
        type=float,
        default=0.2,
        help="E2E freshness: a control message this much slower than its stream's fastest is stale (default 0.2 s)",
    )


def add_wire_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--wire",
        choices=("binary", "json"),
        default="binary",
        help="form of the control messages this node sends: binary (default) or json, readable by hand "
        "(foundation.wire); a node reads either",
    )


def controller_args(p: argparse.ArgumentParser) -> None:
    add_rt_priority_arg(p)
    p.add_argument("--controller", choices=CONTROLLERS, default="adaptive", help="control law (default adaptive)")
    add_gain_arg(p)
    add_estimator_arg(p)
    add_clock_arg(p)
    p.add_argument(
        "--handwheel-timeout", type=float, default=0.1, help="stop commanding after this long without a reference, s"
    )
    p.add_argument(
        "--sensor-timeout", type=float, default=0.05, help="a wheel-state stream silent this long is lost, s"
    )
    p.add_argument(
        "--recovery-time", type=float, default=0.2, help="fresh messages of a lost stream for this long to resume, s"
    )
    p.add_argument(
        "--max-angle", type=float, default=10.0, help="a reference or measured angle beyond this is implausible, rad"
    )
    p.add_argument(
        "--torque-limit",
        type=float,
        default=ACTUATOR_TORQUE_LIMIT_NM,
        help="the law's torque limit, Nm: the wheel actuator's, so the law knows the torque it gets (default "
        f"{ACTUATOR_TORQUE_LIMIT_NM:g}, the wheel's)",
    )
    p.add_argument("--no-actuator-limits", action="store_true", help="the law unlimited, as a wheel run with this flag")
    add_e2e_arg(p)
    add_wire_arg(p)
    p.add_argument(
        "--handwheel",
        choices=HANDWHEEL_MODES,
        default="reference",
        help="bilateral: track a bilateral hand-wheel (its reference previewed over its echoed age) and send it "
        "the road's feedback each sample (default reference)",
    )


def add_dbc_arg(p: argparse.ArgumentParser) -> None:
    add_repository_file_arg(p, "--dbc", HANDWHEEL_DBC, "the hand-wheel unit's DBC")


def handwheel_args(p: argparse.ArgumentParser) -> None:
    add_rt_priority_arg(p)  # a stalled hand-wheel stops the loop (the controller's stream watch)
    p.add_argument("--profile", default=None, help=f"{PROFILE_HELP}; with --input profile only")
    p.add_argument("--rate", type=float, default=1000.0, help="publish rate in Hz (default 1000)")
    add_wire_arg(p)
    p.add_argument(
        "--input",
        choices=("profile", "can"),
        default="profile",
        help="profile: the reference is --profile; can: a hand-wheel unit on a CAN bus (default profile)",
    )
    p.add_argument(
        "--handwheel-ratio", type=float, default=1.0, help="pinion rad per hand-wheel rad, --input can (default 1)"
    )
    p.add_argument(
        "--input-timeout", type=float, default=0.05, help="no hand-wheel frame for this long: publish nothing, s"
    )
    p.add_argument(
        "--input-bandwidth", type=float, default=60.0, help="the hand-wheel's pre-filter, rad/s (default 60)"
    )
    add_dbc_arg(p)
    add_can_args(p)
    add_handwheel_mode(p)
    g = p.add_argument_group("bilateral (with --handwheel bilateral: the profile is the driver's intention)")
    add_operator_arguments(g)
    g.add_argument("--initial-angle", type=float, default=0.0, help="the hand-wheel's angle at the start, rad")
    add_e2e_arg(p)


def handwheel_sim_args(p: argparse.ArgumentParser) -> None:
    add_rt_priority_arg(p)
    p.add_argument("--profile", default="sine", help=f"the driver's hand-wheel angle: {PROFILE_HELP}")
    p.add_argument("--rate", type=float, default=1000.0, help="frames per second (default 1000)")
    add_dbc_arg(p)
    add_can_args(p)


def console_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--host", default="127.0.0.1", help="address the page is served on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8080, help="port of the page (default 8080)")
    p.add_argument("--controller", choices=CONTROLLERS, default="adaptive", help="the law the nodes start with")
    p.add_argument("--preset", default="", help="its preset (artdc, arolc: tuned)")
    p.add_argument("--profile", default="sine", help="the profile the hand-wheel node starts with")
    p.add_argument("--steering-ratio", type=float, default=12.0, help="pinion : road-wheel angle (default 12)")
    p.add_argument("--speed", type=float, default=30.0, help="the car's speed at the start, km/h (default 30)")
    p.add_argument("--rate", type=float, default=30.0, help="browser update rate in Hz (default 30)")
    p.add_argument(
        "--observe",
        choices=("telemetry", "full"),
        default="telemetry",
        help="read the wheel's 50 Hz telemetry (default) or the 1 kHz wheel state and hand-wheel command",
    )
    p.add_argument(
        "--net-delay-path",
        action="append",
        default=[],
        metavar="PATH=RELAY:DIRECTION",
        help="a loop path a running sbw netdelay relay carries, for the console's delay control "
        "(command=wheel:up; repeat per path; none: the control is shown disabled)",
    )
    p.add_argument(
        "--max-net-delay-ms",
        type=float,
        default=300.0,
        help="the delay control's largest magnitude, ms (default 300; sbw demo sets the wheel's covered range)",
    )
    p.add_argument(
        "--handwheel",
        choices=HANDWHEEL_MODES,
        default="reference",
        help="bilateral: also the road-feel panel of a bilateral hand-wheel (default reference)",
    )


NODES: dict[str, tuple[str, Callable[[argparse.ArgumentParser], None], str]] = {
    "wheel": ("wheel_node.node", wheel_args, "the wheel node: SBW plant in real time, encoder, actuator, watchdog"),
    "controller": ("controller_node.node", controller_args, "the controller node: Kalman filter + law per sample"),
    "handwheel": ("handwheel_node.node", handwheel_args, "the hand-wheel node: the driver's reference"),
    "console": ("console.node", console_args, "the operator console in the browser (viser)"),
}


def drive_sim_args(p: argparse.ArgumentParser) -> None:
    add_rt_priority_arg(p)
    plant_args(p)
    add_rack_force_arguments(p)  # --actuator sim: the load the simulated plant meets
    add_drive_config_arg(p)
    add_can_args(p)
    p.add_argument(
        "--faults-from-stdin",
        action="store_true",
        help="read fault commands, one a line: emcy [CODE], heartbeat-loss, stuck-position, drop-tpdo, drop-rpdo, "
        "bad-feedback [N], clear, stats",
    )


DEVICES: dict[str, tuple[str, Callable[[argparse.ArgumentParser], None], str]] = {
    "drive-sim": (
        "wheel_node.drive_sim.process",
        drive_sim_args,
        "a simulated CiA 402 servo drive on a CAN bus, the SBW plant behind it",
    ),
    "handwheel-sim": ("handwheel_node.unit_sim", handwheel_sim_args, "a simulated hand-wheel unit on a CAN bus (DBC)"),
}


def register(sub: argparse._SubParsersAction) -> None:
    for name, (module, add_args, helptext) in NODES.items():
        p = sub.add_parser(name, help=helptext)
        add_args(p)
        add_zenoh_args(p)
        p.set_defaults(handler=_node_handler(module))
    for name, (module, add_args, helptext) in DEVICES.items():
        p = sub.add_parser(name, help=helptext)
        add_args(p)
        p.set_defaults(handler=_node_handler(module))
    p = sub.add_parser("router", help="a Zenoh router (a Python session in router mode) for multi-machine use")
    add_rt_priority_arg(p)
    add_zenoh_args(p)
    p.set_defaults(handler=run_router)


def _node_handler(module: str) -> Callable[[argparse.Namespace], int]:
    def handler(args: argparse.Namespace) -> int:
        from foundation.runtime import stop_on_signals

        run = importlib.import_module(module).run
        with stop_on_signals(restore=False) as stop:
            return int(run(args, stop))

    return handler


def run_router(args: argparse.Namespace) -> int:
    from foundation.runtime import request_realtime, stop_on_signals
    from foundation.zenoh_io import open_session

    request_realtime("router", args.rt_priority)  # in a routed loop the router is on the critical path
    settings = ZenohSettings.from_args(args)
    listen = settings.listen or (() if settings.config_file else (f"tcp/{LOOPBACK}:{ROUTER_PORT}",))
    settings = ZenohSettings(
        mode="router",
        connect=settings.connect,
        listen=listen,
        config_file=settings.config_file,
        cfg=settings.cfg,
        no_multicast_scouting=settings.no_multicast_scouting or not settings.config_file,
    )
    with stop_on_signals(restore=False) as stop:
        session = open_session(settings, "router")
        try:
            where = ", ".join(listen) or "the config file's endpoints"
            print(f"[router] zenoh id {session.zid()} listening on {where}", file=sys.stderr, flush=True)
            stop.wait()
        finally:
            session.close()
            print("[router] stopped: zenoh session closed", file=sys.stderr, flush=True)
    return 0
