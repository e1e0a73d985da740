"""The road-feel panel of a bilateral hand-wheel in a real headless Chromium, on ``sbw demo --handwheel bilateral``.

A module of its own: its page loads in a browser with no other console page drawing beside it (two software-WebGL
pages on 2 cores, the 1 kHz loop's included, can keep a page from connecting within ``console_page``'s wait).
The loop runs at 500 Hz, as in tests/test_console_browser.py (whose docstring says why).
"""

from __future__ import annotations

import pytest

from tests.support.browser_driver import choose, console_page, label, missing_browser, set_slider, wait_until
from tests.support.processes import find_free_ports
from tests.support.relayed_demo import LiveDemo

pytestmark = [pytest.mark.browser, pytest.mark.zenoh, pytest.mark.slow]
if (why := missing_browser()) is not None:
    pytestmark.append(pytest.mark.skip(reason=why))

LOOP_RATE_HZ = 500.0  # room for Chromium on 2 cores
FEEL_GAIN = 0.5  # from the run's 0.3
FEEL_PLOT = "torque at the hand-wheel (Nm)"


def test_the_road_feel_panel_draws_and_sets_the_bilateral_hand_wheel(relayed_demo) -> None:
    """``sbw demo --handwheel bilateral --passivity tdpa`` with its console: the panel plots the felt, driver and
    rack torques and shows the gauge, both moving with the run; the feel gain and the passivity layer changed in
    the page reach the hand-wheel node (its status), and its telemetry comes back to the panel."""
    console_port = find_free_ports(1)[0]
    bilateral = ["--handwheel", "bilateral", "--passivity", "tdpa"]
    demo: LiveDemo = relayed_demo("p2p", ["--rate", str(LOOP_RATE_HZ), *bilateral], console_port=console_port)
    demo.wait_engaged()
    status = demo.node_status("handwheel", lambda s: s.state == "bilateral tdpa firm")
    assert status.metrics["feel_gain"] != FEEL_GAIN
    with console_page(f"http://127.0.0.1:{console_port}/") as page:
        for text in ("Grip", "Passivity", "Feel gain"):
            assert label(page, text).count() == 1, text  # type: ignore[attr-defined]
        plot = page.locator(".uplot", has_text=FEEL_PLOT)  # type: ignore[attr-defined]
        for series in ("felt", "driver", "rack (g d_hat)"):
            assert plot.get_by_text(series, exact=True).count() >= 1, series
        readout = page.locator("p", has_text="passivity tdpa").first  # type: ignore[attr-defined]
        readout.wait_for(timeout=30_000)  # the hand-wheel's telemetry reached the panel
        first, drawn = readout.inner_text(), plot.screenshot()
        assert "hands on (firm grip)" in first and "felt" in first and "Nm" in first
        assert wait_until(lambda: readout.inner_text() != first, 10.0), "the gauge does not move"
        assert wait_until(lambda: plot.screenshot() != drawn, 10.0), "the plot does not move"
        set_slider(page, "Feel gain", FEEL_GAIN)
        choose(page, "Passivity", "none")
        status = demo.node_status(
            "handwheel", lambda s: s.state == "bilateral none firm" and s.metrics["feel_gain"] == FEEL_GAIN, 30.0
        )
        shown = f"passivity none, feel gain {FEEL_GAIN:g}"
        page.get_by_text(shown, exact=False).first.wait_for(timeout=30_000)  # type: ignore[attr-defined]
    assert status.detail == ""  # applied, none refused
    print(f"\nfeel panel: {first!r}; the hand-wheel then ran {status.state!r}, gain {status.metrics['feel_gain']}")
