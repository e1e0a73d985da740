"""The ``predictor`` law live: the three nodes as processes over Zenoh on loopback, the same law code as offline.

Without injected delay the loop delay is the loopback's (under a millisecond),
so the predictor's horizon is about that and it must track as its base law
does. With 100 ms injected on the command link (``sbw demo --net-delay``, the
``netdelay`` relay) it measures that horizon and holds the wheel; with 100 ms on
each of the command and sensor links, the round trip the clock exchange is made
for, it measures the wheel's clock across the relay too (one host: the offset
is zero, within the error bound the exchange reports).

Every check of the law's mode is over the whole run: its counters of the samples
answered predicting and in its conservative mode (``law.*`` in the controller's
status), not the mode of the last status.
"""

from __future__ import annotations

import json
import subprocess
import time

import pytest

from sbw.reports.evaluation import engaged, live_run
from tests.support.demo_process import unique_vehicle
from tests.support.processes import find_free_ports


def conservative_samples(counters: dict[str, float]) -> tuple[float, float]:
    """(samples answered in the conservative mode, samples answered) over the law's whole run."""
    conservative = counters["law.samples_conservative"]
    return conservative, conservative + counters["law.samples_predicting"]


def why_conservative(law: dict, result: dict) -> str:
    """What a failed check needs to say: the law's entries into its conservative mode by reason, its state, and
    the loop delay the demo measured."""
    entries = {k: v for k, v in law["counters"].items() if k.startswith("law.fallbacks_")}
    relays = {name: s["metrics"] for name, s in result["node_status"].items() if name.startswith("netdelay")}
    return (
        f"law {law['state']!r} {law.get('detail', '')!r}, entries {entries}, loop delay {result['loop_delay_ms']}, "
        f"relays {relays}"
    )


@pytest.mark.zenoh
def test_predictor_tracks_live_without_injected_delay(cluster):
    observer = cluster.observer()
    cluster.start_node("wheel")
    cluster.start_node("controller", extra=["--controller", "predictor"])
    cluster.start_node("handwheel")
    cluster.wait_engaged(observer)
    time.sleep(2.0)  # past the bumpless engagement
    observer.clear()
    time.sleep(5.0)
    cluster.assert_running()
    snap = observer.snapshot()
    status = snap.status["controller"]
    summary = live_run(engaged(snap.states)).summary(status.state)
    conservative, answered = conservative_samples(status.counters)
    print(
        f"\npredictor live: RMS error {summary['rms_error_deg']:.3f} deg, max {summary['max_error_deg']:.2f} deg, "
        f"loop delay p50 {summary['loop_delay_ms']['p50']:.2f} ms, horizon {status.metrics['gain.horizon_ms']:.2f} ms, "
        f"compute p50 {status.metrics['compute_p50_us']:.0f} us, conservative {conservative:.0f} of {answered:.0f}"
    )
    assert status.state == "predictor" and status.detail == ""
    assert summary["samples"] > 2000
    assert summary["rms_error_deg"] < 1.0  # as a thesis law tracks live (sbw demo --duration 10 --json: the adaptive's)
    assert answered > 5000 and conservative == 0.0
    assert 0.0 < status.metrics["gain.horizon_ms"] < 20.0


def demo_law(ports, demo_runner, *delays: str) -> tuple[dict, dict, dict[str, float], float, float]:
    """The demo's result, its controller's final status and metrics, and ``conservative_samples`` of the run."""
    result = demo_json(ports, demo_runner, *delays)
    law = result["node_status"]["controller"]
    return result, law, law["metrics"], *conservative_samples(law["counters"])


def demo_json(ports, demo_runner, *delays: str) -> dict:
    relay_base = find_free_ports(4)[0]
    args = ["--duration", "6", "--json", "--no-console", "--port-base", str(ports.base), "--vehicle", unique_vehicle()]
    args += ["--relay-port-base", str(relay_base), "--controller", "predictor", *delays]
    demo = demo_runner(args)
    try:
        code = demo.process.wait(240.0)  # starting five processes takes minutes on a saturated machine
    except subprocess.TimeoutExpired:
        pytest.fail(f"the demo did not finish within 240 s:\n{demo.stderr[-3000:]}")
    assert code == 0, demo.stderr[-3000:]
    return json.loads(demo.stdout)


@pytest.mark.zenoh
def test_predictor_tracks_live_through_100_ms_of_injected_command_delay(ports, demo_runner):
    """``sbw demo --controller predictor --net-delay const:0.1``: the relay delays every command 100 ms; the law
    measures that horizon from the wheel's reports and keeps predicting. The band is the sweep's tolerance (5 deg
    RMS, over the whole run with its start); every thesis law loses the wheel at this delay. With all the delay on
    one path the clock exchange's offset is off by half of it (what the error bound allows), so the reference is
    previewed that much short; the round trip below is the case the exchange is for, and
    ``benchmarks/predictor_live.py`` measures the targets."""
    result, law, m, conservative, answered = demo_law(ports, demo_runner, "--net-delay", "const:0.1")
    print(
        f"\npredictor live at 100 ms: RMS {result['rms_error_deg']:.3f} deg, max {result['max_error_deg']:.2f} deg, "
        f"horizon {m['gain.horizon_ms']:.1f} ms, clock offset {m['clock.offset_ms']:+.1f} ms "
        f"(bound {m['clock.error_bound_ms']:.1f}), compute p99 {m['compute_p99_us']:.0f} us"
    )
    assert result["loop_delay_ms"]["p50"] >= 100.0
    assert 100.0 <= m["gain.horizon_ms"] < 120.0  # the relay's 100 ms + the loopback's own
    assert law["state"] == "predictor" and answered > 3000 and conservative == 0.0, why_conservative(law, result)
    assert 40.0 < m["clock.offset_ms"] <= m["clock.error_bound_ms"]  # half the asymmetry, within its bound
    assert result["rms_error_deg"] <= 5.0 and result["samples"] > 3000


@pytest.mark.zenoh
def test_predictor_measures_the_wheels_clock_through_a_100_ms_round_trip(ports, demo_runner):
    """100 ms on each of the command and sensor links: the exchange's round trip is 200 ms and, the paths being
    symmetric, its offset is the true one (zero on one host) within a millisecond; the law predicts over the
    200 ms loop throughout and tracks within the sweep's 5 deg, measured from 3 s after the loop closed (as
    ``benchmarks/predictor_live.py`` does: the exchange needs a few round trips before its offset holds)."""
    delays = ("--net-delay", "const:0.1", "--sensor-net-delay", "const:0.1", "--settle", "3")
    result, law, m, conservative, answered = demo_law(ports, demo_runner, *delays)
    print(
        f"\npredictor live, 100 ms each way: RMS {result['rms_error_deg']:.3f} deg, horizon {m['gain.horizon_ms']:.1f} "
        f"ms, clock offset {m['clock.offset_ms']:+.3f} ms, round trip {m['clock.round_trip_ms']:.1f} ms"
    )
    assert 200.0 <= m["clock.round_trip_ms"] < 220.0 and abs(m["clock.offset_ms"]) < 1.0
    assert 200.0 <= m["gain.horizon_ms"] < 230.0, why_conservative(law, result)
    assert answered > 3000 and conservative == 0.0, why_conservative(law, result)
    assert result["rms_error_deg"] <= 5.0 and result["samples"] > 3000
