"""The recorder: a passive Zenoh participant writing every message under ``sbw/<vehicle>/**`` to an MCAP file.

A thin adapter. Its subscriber callback only appends (receive time, key,
payload) to the pump's queue; the pump's thread maps and writes
(``recording.pump``, ``recording.channels``) and flushes the file every
``flush_period_s``. Liveliness changes of the nodes go to the log channel.
The file gets three metadata records at once (``sbw.run``: the run's
configuration as given; ``sbw.provenance``: versions, host, commit;
``sbw.recording``: the recorder's settings and clock anchor) and, when closed
cleanly, ``sbw.recording_summary`` (counts per channel, unknown payloads by
reason, the writer queue's high-water mark).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from foundation.keys import Keys
from recording.car_frames import CarFrames, FrameSettings
from recording.channels import ChannelMap
from recording.foxglove_schemas import LogLevel
from recording.mcap_file import McapSink
from recording.provenance import provenance
from recording.pump import Clock, SamplePump
from recording.tap import VehicleTap

TIME_NOTE = (
    "log_time: receive time, the recorder's wall clock at start plus its monotonic time since (ns since the Unix "
    "epoch); publish_time: the source's time.monotonic_ns() stamp; sequence: the source's counter (low 32 bits)"
)


@dataclass(frozen=True, slots=True)
class RecorderSettings:
    flush_period_s: float = 0.5  # at most about this much is lost if the recorder is killed
    frames: FrameSettings = field(default_factory=FrameSettings)
    writer_priority: int = 0  # SCHED_FIFO priority of the writer thread (0: normal), see recording.pump


class Recorder:
    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        path: str | Path,
        run: Mapping[str, object] | None = None,
        settings: RecorderSettings | None = None,
    ) -> None:
        self.settings = settings or RecorderSettings()
        self.keys = keys
        self.path = Path(path)
        self.started_s = time.monotonic()
        self.sink = McapSink(self.path)
        clock = Clock()
        self.sink.add_metadata("sbw.run", {"vehicle": keys.vehicle, **(run or {})})
        self.sink.add_metadata("sbw.provenance", provenance())
        self.sink.add_metadata(
            "sbw.recording",
            {
                "key_expression": keys.everything,
                "flush_period_s": self.settings.flush_period_s,
                "frame_rate_hz": self.settings.frames.rate_hz,
                "wall_anchor_ns": clock.wall_anchor_ns,
                "monotonic_anchor_ns": clock.monotonic_anchor_ns,
                "times": TIME_NOTE,
            },
        )
        self.sink.flush()  # a valid file (header and metadata) from the first moment
        self.mapper = ChannelMap(keys, CarFrames(self.settings.frames))
        self.pump = SamplePump(
            self.mapper, self.sink, self.settings.flush_period_s, clock, thread_priority=self.settings.writer_priority
        )
        self.pump.log(LogLevel.INFO, f"recording {keys.everything} to {self.path}")
        self.tap = VehicleTap(session, keys, self.pump)

    def summary(self) -> dict[str, Any]:
        stats = self.pump.stats
        return {
            "path": str(self.path),
            "duration_s": time.monotonic() - self.started_s,
            "received": stats.received,
            "written": stats.written,
            "channels": dict(sorted(self.mapper.counts.items())),
            "unknown_payloads": dict(self.mapper.unknown),
            "max_batch": stats.max_batch,
            "flushes": stats.flushes,
            "write_errors": stats.write_errors,
        }

    def close(self) -> dict[str, Any]:
        """Stop receiving, write what is queued, close the file with its summary and footer."""
        self.tap.close()
        self.pump.log(LogLevel.INFO, "recording stopped")
        self.pump.close()
        summary = self.summary()
        self.sink.close({**summary, "closed_cleanly": True})
        summary["bytes"] = self.path.stat().st_size
        return summary
