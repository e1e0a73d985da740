"""Hostile traffic on the control keys of a running loop: a rogue publisher and a flood.

Rogue (``tests/rogue_publisher.py rogue``): 10,000 messages on each of the
three control keys during a run - corrupted, truncated, garbage, unprotected,
invalid behind a correct CRC, foreign data ID, replayed, delayed, reordered and
copied. Every one reaches its receiver (a lossless publisher) and must be
counted in its class; none is accepted (each receiver's ok count never exceeds
what the real sender sent); no node crashes; the loop keeps tracking.

Flood (``rogue_publisher.py flood``): copies of the newest real messages at ten
times the loop rate on each control key. The loop stays engaged, the loop
delay stays bounded (latest value wins: no backlog builds up anywhere), every
copy is refused. The deadline-miss target (< 0.5 %) is measured in
``benchmarks/flood.py``, side by side with an unflooded run.
"""

from __future__ import annotations

import json
import time

import pytest

from foundation.e2e import E2E_CLASSES
from sbw.evaluation import engaged, live_run

# key -> (receiving node, its status stream name, the real sender and its counter of messages sent)
STREAMS = {
    "handwheel_command": ("controller", "handwheel", "handwheel", "published"),
    "wheel_state": ("controller", "state", "wheel", "samples"),
    "torque_command": ("wheel", "torque", "controller", "commands"),
}
NODES = ("wheel", "controller", "handwheel")
ROGUE_PER_KEY = 10_000


def counter(status, name: str) -> float:
    return status.counters.get(name, 0.0) if status is not None else 0.0


def statuses(cluster, observer, newer_than: dict | None = None) -> dict:
    """The newest status of each node (newer than ``newer_than``'s by a few, if given)."""
    out = {}
    for node in NODES:
        seq = newer_than[node].seq + 2 if newer_than else 0
        out[node] = cluster.wait_status(observer, node, lambda s, seq=seq: s.seq > seq, 5.0)
        assert out[node] is not None, f"no status from {node}\n{cluster.logs()}"
    return out


def run_rogue(cluster, mode: str, *flags: str) -> dict:
    endpoints = [f"tcp/127.0.0.1:{port}" for port in cluster.ports.mesh().values()]
    command = ["--vehicle", cluster.vehicle, *[x for e in endpoints for x in ("-e", e)], mode, *flags]
    child = cluster.spawn(f"rogue-{mode}", command, module="tests.rogue_publisher")
    code = child.process.wait(120.0)
    out = child.stderr_path.with_suffix(".out").read_text()
    assert code == 0, f"the rogue publisher exited with {code}: {out}\n{cluster.logs()}"
    return json.loads(out.strip().splitlines()[-1])


def deltas(before: dict, after: dict, node: str, stream: str) -> dict[str, float]:
    return {
        c: counter(after[node], f"e2e.{stream}.{c}") - counter(before[node], f"e2e.{stream}.{c}") for c in E2E_CLASSES
    }


@pytest.mark.zenoh
@pytest.mark.slow
def test_a_rogue_publisher_gets_nothing_accepted_and_every_message_counted_in_its_class(cluster):
    observer = cluster.observer()
    cluster.start_loop()
    cluster.wait_engaged(observer)
    time.sleep(0.5)
    before = statuses(cluster, observer)
    observer.clear()
    report = run_rogue(cluster, "rogue", "--per-key", str(ROGUE_PER_KEY), "--seconds", "4")
    snap = observer.snapshot()
    after = statuses(cluster, observer, newer_than=statuses(cluster, observer))
    cluster.assert_running(NODES)
    print()
    for key, (node, stream, sender, sent_counter) in STREAMS.items():
        sent = report["sent"][key]
        got = deltas(before, after, node, stream)
        real = counter(after[sender], sent_counter) - counter(before[sender], sent_counter)
        print(f"{key}: rogue sent {sum(sent.values())} {sent}; {node}'s E2E classes meanwhile {got}; real {real:.0f}")
        assert sum(sent.values()) >= ROGUE_PER_KEY
        corrupt = sum(sent[k] for k in ("flip", "truncate", "garbage", "unprotected", "invalid"))
        assert got["corrupt"] == corrupt, (key, got)
        assert got["wrong_id"] == sent["foreign"], (key, got)
        assert got["stale"] == sent["replay"] + sent["delayed"], (key, got)
        assert got["wrong_sequence"] + got["repeated"] == 2 * sent["reorder"] + sent["copy"], (key, got)
        assert got["wrong_sequence"] >= 2 * sent["reorder"], (key, got)
        assert got["ok"] + got["lost_some"] <= real, f"{key}: more accepted than the real sender sent: {got}"
        assert got["ok"] > 0.9 * real, f"{key}: the real stream suffered: {got}, real {real}"
        assert counter(after[node], f"e2e.{stream}.decoder_faults") == 0
    assert after["wheel"].state == "engaged"
    summary = live_run(engaged(snap.states)).summary("adaptive")
    print(f"tracking during the attack: RMS error {summary['rms_error_deg']:.3f} deg over {summary['samples']} samples")
    assert summary["rms_error_deg"] < 1.0, summary


@pytest.mark.zenoh
@pytest.mark.slow
def test_a_flood_at_ten_times_the_loop_rate_is_refused_without_a_backlog(cluster):
    observer = cluster.observer()
    cluster.start_loop()
    cluster.wait_engaged(observer)
    time.sleep(0.5)
    before = statuses(cluster, observer)
    observer.clear()
    report = run_rogue(cluster, "flood", "--rate", "10000", "--seconds", "4")
    snap = observer.snapshot()
    after = statuses(cluster, observer, newer_than=statuses(cluster, observer))
    cluster.assert_running(NODES)
    print()
    for key, (node, stream, _, _) in STREAMS.items():
        got = deltas(before, after, node, stream)
        flooded = report["sent"][key]["copy"]
        print(f"{key}: flooded {flooded} ({flooded / 4:.0f}/s); {node}'s E2E classes meanwhile {got}")
        assert flooded >= 0.9 * 4 * 10_000, "the flood did not reach ten times the loop rate"
        assert 0 < got["repeated"] + got["wrong_sequence"] <= flooded
        assert got["corrupt"] == got["wrong_id"] == 0
    wheel_before, wheel_after = before["wheel"], after["wheel"]
    trips = counter(wheel_after, "watchdog_trips") - counter(wheel_before, "watchdog_trips")
    ticks = counter(wheel_after, "ticks") - counter(wheel_before, "ticks")
    misses = counter(wheel_after, "deadline_misses") - counter(wheel_before, "deadline_misses")
    summary = live_run(engaged(snap.states)).summary("adaptive")
    delay = summary["loop_delay_ms"]
    print(
        f"during the flood: {misses:.0f} deadline misses in {ticks:.0f} ticks ({100 * misses / ticks:.2f} %), "
        f"loop delay p50 {delay['p50']:.2f} / p99 {delay['p99']:.2f} / max {delay['max']:.2f} ms, "
        f"{trips:.0f} watchdog trips, RMS error {summary['rms_error_deg']:.3f} deg"
    )
    assert trips == 0 and wheel_after.state == "engaged"
    assert delay["p99"] < 5.0, delay  # latest value wins: a queue would have grown without bound
    assert summary["rms_error_deg"] < 1.0, summary
