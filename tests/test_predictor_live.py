"""The ``predictor`` law live: the three nodes as processes over Zenoh on loopback, the same law code as offline.

Without injected delay the loop delay is the loopback's (under a millisecond),
so the predictor's horizon is about that and it must track as its base law
does; its status reports the horizon it measures and that it predicts (mode 0).
"""

from __future__ import annotations

import time

import pytest

from sbw.evaluation import engaged, live_run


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
    print(
        f"\npredictor live: RMS error {summary['rms_error_deg']:.3f} deg, max {summary['max_error_deg']:.2f} deg, "
        f"loop delay p50 {summary['loop_delay_ms']['p50']:.2f} ms, horizon {status.metrics['gain.horizon_ms']:.2f} ms, "
        f"compute p50 {status.metrics['compute_p50_us']:.0f} us"
    )
    assert status.state == "predictor" and status.detail == ""
    assert summary["samples"] > 2000
    assert summary["rms_error_deg"] < 1.0  # the adaptive law's live figure is ~0.2 deg
    assert status.metrics["gain.mode"] == 0.0
    assert 0.0 < status.metrics["gain.horizon_ms"] < 20.0
