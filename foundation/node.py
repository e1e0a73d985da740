"""What every node adapter shares: session + liveliness token + status and log publishers, and decode-or-count.

A node's log lines go to stderr and, as ``NodeLog`` messages, to ``.../log/<node>``
(recordings and the Foxglove bridge show them); lines printed before the session
opens or after it closes reach stderr only.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TypeVar

import zenoh

from foundation.keys import Keys
from foundation.messages import MAX_STRING, LogLevel, Message, MessageError, NodeLog, NodeStatus
from foundation.zenoh_io import open_session, status_publisher
from foundation.zenoh_settings import ZenohSettings

M = TypeVar("M", bound=Message)


@dataclass
class NodeIO:
    name: str
    keys: Keys
    session: zenoh.Session
    started_s: float = field(default_factory=time.monotonic)
    rejected: dict[str, int] = field(default_factory=dict)
    _status_seq: int = 0
    _decoder_faults: int = 0
    _status_pub: zenoh.Publisher | None = None
    _log_pub: zenoh.Publisher | None = None
    _log_seq: int = 0

    def decode(self, cls: type[M], payload: bytes | None) -> M | None:
        """Decode a payload, or count it as rejected (by schema) and return None. Never raises."""
        if payload is None:
            return None
        try:
            return cls.decode(payload)
        except MessageError:
            self.count_rejected(cls.SCHEMA)
        except Exception as exc:  # a decoder bug must not take the node down: count it, say it once
            self.count_rejected(cls.SCHEMA)
            if not self._decoder_faults:
                self.log(f"rejected a {cls.SCHEMA} the decoder did not expect: {exc!r}", "warning")
            self._decoder_faults += 1
        return None

    def log(self, text: str, level: LogLevel = "info") -> None:
        """One log line: ``[node] text`` on stderr, and a ``NodeLog`` on ``.../log/<node>``. Never raises."""
        print(f"[{self.name}] {text}", file=sys.stderr, flush=True)
        try:
            if self._log_pub is None:
                self._log_pub = status_publisher(self.session, self.keys.log(self.name))
            self._log_seq += 1
            line = NodeLog(
                seq=self._log_seq, stamp_ns=time.monotonic_ns(), node=self.name, level=level, text=text[:MAX_STRING]
            )
            self._log_pub.put(line.encode())
        except zenoh.ZError:
            pass  # the line is on stderr; a closing session must not take the node down

    def count_rejected(self, schema: str) -> None:
        """A message that decoded but was refused (a bad selection or setting), or did not decode."""
        self.rejected[schema] = self.rejected.get(schema, 0) + 1

    def publish_status(
        self, state: str, metrics: Mapping[str, float], counters: Mapping[str, float], detail: str = ""
    ) -> None:
        if self._status_pub is None:
            self._status_pub = status_publisher(self.session, self.keys.status(self.name))
        values = dict(counters)
        values.update({f"rejected.{schema}": n for schema, n in self.rejected.items()})
        self._status_seq += 1
        status = NodeStatus(
            seq=self._status_seq,
            stamp_ns=time.monotonic_ns(),
            node=self.name,
            state=state,
            uptime_s=time.monotonic() - self.started_s,
            metrics={k: float(v) for k, v in metrics.items()},
            counters={k: float(v) for k, v in values.items()},
            detail=detail,
        )
        self._status_pub.put(status.encode())


@contextmanager
def node_io(name: str, settings: ZenohSettings, keys: Keys) -> Iterator[NodeIO]:
    """Open the session, declare the node's liveliness token; close everything on exit."""
    session = open_session(settings, name)
    try:
        token = session.liveliness().declare_token(keys.alive(name))
        io = NodeIO(name, keys, session)
        io.log(f"up: zenoh id {session.zid()}, keys under {keys.prefix}/")
        yield io
        io.log("stopping")
        token.undeclare()
    finally:
        session.close()
        print(f"[{name}] stopped: zenoh session closed", file=sys.stderr, flush=True)
