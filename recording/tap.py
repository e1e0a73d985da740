"""A vehicle's Zenoh traffic into a pump: every key under ``sbw/<vehicle>/`` and the nodes' liveliness.

Samples queue in Zenoh's own FIFO channel (Rust side: no Python and no GIL on
Zenoh's receive path, so a busy recorder never makes Zenoh push back on the
publishers); the pump's thread polls it. Liveliness changes are rare: a
callback that queues them. Shared by the recorder and the Foxglove bridge.
"""

from __future__ import annotations

from typing import Any

import zenoh

from foundation.keys import Keys
from recording.pump import SamplePump

FIFO_SAMPLES = 65_536  # about 20 s of a 1 kHz loop's three streams, should the pump's thread be held up


class VehicleTap:
    def __init__(self, session: zenoh.Session, keys: Keys, pump: SamplePump) -> None:
        self.pump = pump
        subscriber = session.declare_subscriber(keys.everything, zenoh.handlers.FifoChannel(FIFO_SAMPLES))
        self._fifo = subscriber.handler
        self._entities: list[Any] = [
            subscriber,
            session.liveliness().declare_subscriber(keys.all_alive, self._on_alive, history=True),
        ]
        pump.attach(self._take)

    def _take(self) -> tuple[str, bytes] | None:
        try:
            sample = self._fifo.try_recv()
        except zenoh.ZError:  # undeclared and empty
            return None
        return None if sample is None else (str(sample.key_expr), sample.payload.to_bytes())

    def _on_alive(self, sample: zenoh.Sample) -> None:
        self.pump.offer_alive(str(sample.key_expr).rsplit("/", 1)[-1], sample.kind == zenoh.SampleKind.PUT)

    def close(self) -> None:
        """Stop receiving (idempotent); what Zenoh had queued stays for the pump to take."""
        for entity in self._entities:
            entity.undeclare()
        self._entities.clear()
