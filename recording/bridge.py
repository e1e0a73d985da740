"""Live view in Foxglove: the vehicle's keys served over Foxglove's WebSocket protocol (foxglove-sdk).

A thin adapter with the recorder's structure: the Zenoh callback only queues,
the pump's thread maps each sample to the same channels and schemas as a
recording (``recording.channels``) and logs them to ``foxglove`` channels of
its own context, created the first time each one carries a message (Foxglove
then sees it advertised). foxglove-sdk is an optional extra; nothing else in
the project imports it.
"""

from __future__ import annotations

from typing import Any

import foxglove
import zenoh

from foundation.keys import Keys
from recording.car_frames import CarFrames, FrameSettings
from recording.channels import ChannelMap, ChannelSpec, Outgoing
from recording.foxglove_schemas import LogLevel
from recording.pump import SamplePump
from recording.tap import VehicleTap


class FoxgloveSink:
    """Outgoing messages to foxglove-sdk channels (one per ChannelSpec) of one context."""

    def __init__(self, context: foxglove.Context) -> None:
        self.context = context
        self._channels: dict[ChannelSpec, foxglove.Channel] = {}

    def write(self, message: Outgoing) -> None:
        channel = self._channels.get(message.channel)
        if channel is None:
            spec = message.channel
            schema = foxglove.Schema(name=spec.schema_name, encoding=spec.schema_encoding, data=spec.schema_data)
            channel = foxglove.Channel(
                spec.topic, schema=schema, message_encoding=spec.message_encoding, context=self.context
            )
            self._channels[spec] = channel
        channel.log(message.data, log_time=message.log_time_ns)

    def flush(self) -> None:
        pass  # the server sends as it goes

    def close(self) -> None:
        for channel in self._channels.values():
            channel.close()


class FoxgloveBridge:
    def __init__(
        self, session: zenoh.Session, keys: Keys, host: str, port: int, frames: FrameSettings | None = None
    ) -> None:
        self.context = foxglove.Context()
        try:
            self.server = foxglove.start_server(name=f"sbw {keys.vehicle}", host=host, port=port, context=self.context)
        except RuntimeError as exc:  # foxglove-sdk reports a busy port so
            raise ValueError(f"cannot serve Foxglove on {host}:{port}: {exc}") from None
        self.sink = FoxgloveSink(self.context)
        self.mapper = ChannelMap(keys, CarFrames(frames))
        self.pump = SamplePump(self.mapper, self.sink, flush_period_s=1.0)
        self.pump.log(LogLevel.INFO, f"bridging {keys.everything}", name="foxglove")
        self.tap = VehicleTap(session, keys, self.pump)

    @property
    def port(self) -> int:
        return self.server.port

    def close(self) -> dict[str, Any]:
        self.tap.close()
        self.pump.close()
        self.sink.close()
        self.server.stop()
        return {"written": self.pump.stats.written, "channels": dict(self.mapper.counts)}
