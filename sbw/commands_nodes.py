"""``sbw wheel|controller|handwheel|router``: run one node (or a Zenoh router) in this process."""

from __future__ import annotations

import argparse
import sys
import threading
from collections.abc import Callable

from sbw.runtime import stop_on_signals
from sbw.zenoh_io import LOOPBACK, ROUTER_PORT, ZenohSettings, add_zenoh_args, open_session

NodeRun = Callable[[argparse.Namespace, threading.Event], int]


def register(sub: argparse._SubParsersAction) -> None:
    from controller_node import node as controller
    from handwheel_node import node as handwheel
    from wheel_node import node as wheel

    for name, module, helptext in (
        ("wheel", wheel, "the wheel node: SBW plant in real time, encoder, actuator, watchdog"),
        ("controller", controller, "the controller node: Kalman filter + control law per wheel sample"),
        ("handwheel", handwheel, "the hand-wheel node: the driver's reference at the loop rate"),
    ):
        p = sub.add_parser(name, help=helptext)
        module.add_args(p)
        add_zenoh_args(p)
        p.set_defaults(handler=_node_handler(module.run))
    p = sub.add_parser("router", help="a Zenoh router (a Python session in router mode) for multi-machine use")
    add_zenoh_args(p)
    p.set_defaults(handler=run_router)


def _node_handler(run: NodeRun) -> Callable[[argparse.Namespace], int]:
    def handler(args: argparse.Namespace) -> int:
        with stop_on_signals() as stop:
            return run(args, stop)

    return handler


def run_router(args: argparse.Namespace) -> int:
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
    with stop_on_signals() as stop:
        session = open_session(settings, "router")
        try:
            print(
                f"[router] zenoh id {session.zid()} listening on {', '.join(listen) or 'config'}",
                file=sys.stderr,
                flush=True,
            )
            stop.wait()
        finally:
            session.close()
    return 0
