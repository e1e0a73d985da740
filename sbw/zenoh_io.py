"""Zenoh session and config helpers: the shared flags, loopback defaults, QoS, latest-value inputs.

Flags follow zenoh-python's examples (``-m/--mode -e/--connect -l/--listen
-c/--config --cfg KEY:VALUE --no-multicast-scouting``). With none of
``-e/-l/-c`` given, a node uses the loopback default: peer mode, listening on
its own port of 127.0.0.1 and connecting to the other nodes' ports, multicast
scouting off; so three nodes started by hand on one machine find each other
with nothing to configure.

Control traffic is latest-value-wins: publishers use CongestionControl.DROP,
Priority.REAL_TIME and express; subscribers hand the newest payload to the
loop through ``Latest`` (a callback that only stores bytes and sets an event).
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from dataclasses import dataclass, field

import zenoh

DEFAULT_PORTS = {"wheel": 7451, "controller": 7452, "handwheel": 7453, "console": 7454}
ROUTER_PORT = 7447
LOOPBACK = "127.0.0.1"


def add_zenoh_args(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("zenoh")
    g.add_argument("--vehicle", default="demo", help="vehicle name: keys live under sbw/<vehicle>/ (default demo)")
    g.add_argument("-m", "--mode", choices=("peer", "client", "router"), default=None, help="zenoh session mode")
    g.add_argument("-e", "--connect", action="append", default=[], metavar="ENDPOINT", help="endpoint to connect to")
    g.add_argument("-l", "--listen", action="append", default=[], metavar="ENDPOINT", help="endpoint to listen on")
    g.add_argument("-c", "--config", default=None, metavar="FILE", help="zenoh JSON5 configuration file")
    g.add_argument("--cfg", action="append", default=[], metavar="KEY:VALUE", help="set a config key (JSON5 value)")
    g.add_argument("--no-multicast-scouting", action="store_true", help="disable multicast scouting")


@dataclass(frozen=True, slots=True)
class ZenohSettings:
    """The zenoh part of a node's command line, independent of argparse."""

    mode: str | None = None
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config_file: str | None = None
    cfg: tuple[str, ...] = ()
    no_multicast_scouting: bool = False

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> ZenohSettings:
        return cls(
            mode=args.mode,
            connect=tuple(args.connect),
            listen=tuple(args.listen),
            config_file=args.config,
            cfg=tuple(args.cfg),
            no_multicast_scouting=args.no_multicast_scouting,
        )

    def as_flags(self) -> list[str]:
        """The same settings as command-line flags (for the launcher)."""
        flags: list[str] = []
        if self.mode:
            flags += ["-m", self.mode]
        for endpoint in self.connect:
            flags += ["-e", endpoint]
        for endpoint in self.listen:
            flags += ["-l", endpoint]
        if self.config_file:
            flags += ["-c", self.config_file]
        for item in self.cfg:
            flags += ["--cfg", item]
        if self.no_multicast_scouting:
            flags.append("--no-multicast-scouting")
        return flags


def loopback_mesh(node: str, ports: dict[str, int] | None = None) -> ZenohSettings:
    """Peer on 127.0.0.1: listen on the node's port, connect to every other node's port."""
    ports = ports or DEFAULT_PORTS
    own = ports.get(node)
    listen = (f"tcp/{LOOPBACK}:{own}",) if own is not None else ()
    others = tuple(f"tcp/{LOOPBACK}:{port}" for name, port in ports.items() if name != node)
    return ZenohSettings(mode="peer", connect=others, listen=listen, no_multicast_scouting=True)


def build_config(settings: ZenohSettings, node: str) -> zenoh.Config:
    """A zenoh.Config from the settings; the loopback mesh when nothing is given. ValueError on bad input."""
    if not (settings.connect or settings.listen or settings.config_file):
        mesh = loopback_mesh(node)
        settings = ZenohSettings(
            mode=settings.mode or mesh.mode,
            connect=mesh.connect if (settings.mode or "peer") == "peer" else (f"tcp/{LOOPBACK}:{ROUTER_PORT}",),
            listen=mesh.listen if (settings.mode or "peer") == "peer" else (),
            cfg=settings.cfg,
            no_multicast_scouting=True,
        )
    try:
        conf = zenoh.Config.from_file(settings.config_file) if settings.config_file else zenoh.Config()
        if settings.mode:
            conf.insert_json5("mode", json.dumps(settings.mode))
        if settings.connect:
            conf.insert_json5("connect/endpoints", json.dumps(list(settings.connect)))
        if settings.listen:
            conf.insert_json5("listen/endpoints", json.dumps(list(settings.listen)))
        if settings.no_multicast_scouting:
            conf.insert_json5("scouting/multicast/enabled", "false")
        for item in settings.cfg:
            key, sep, value = item.partition(":")
            if not sep:
                raise ValueError(f"--cfg takes KEY:VALUE, got {item!r}")
            conf.insert_json5(key, value)
    except zenoh.ZError as exc:
        raise ValueError(f"zenoh configuration: {exc}") from None
    return conf


def open_session(settings: ZenohSettings, node: str) -> zenoh.Session:
    conf = build_config(settings, node)
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        raise ValueError(f"cannot open a zenoh session: {exc}") from None


def control_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """Latest-value-wins control traffic: drop under congestion, real-time priority, no batching."""
    return session.declare_publisher(
        key,
        encoding=zenoh.Encoding.APPLICATION_JSON,
        congestion_control=zenoh.CongestionControl.DROP,
        priority=zenoh.Priority.REAL_TIME,
        express=True,
    )


def status_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    return session.declare_publisher(
        key, encoding=zenoh.Encoding.APPLICATION_JSON, congestion_control=zenoh.CongestionControl.DROP
    )


@dataclass
class Latest:
    """Subscriber callback keeping only the newest payload (a depth-1 ring); never blocks, never decodes."""

    event: threading.Event = field(default_factory=threading.Event)
    received: int = 0
    overwritten: int = 0
    arrival_ns: int = 0  # time.monotonic_ns() when the newest payload arrived
    _payload: bytes | None = None
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def __call__(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        arrival = time.monotonic_ns()
        with self._lock:
            self.arrival_ns = arrival
            if self._payload is not None:
                self.overwritten += 1
            self._payload = payload
            self.received += 1
        self.event.set()

    def take(self) -> bytes | None:
        """The newest payload since the last take (None if nothing new)."""
        with self._lock:
            payload, self._payload = self._payload, None
            self.event.clear()
        return payload


def subscribe_latest(session: zenoh.Session, key: str) -> tuple[zenoh.Subscriber, Latest]:
    latest = Latest()
    return session.declare_subscriber(key, latest), latest
