"""The operator console in a real headless Chromium: the page, steering from it, switching the law (the road-feel
panel of a bilateral hand-wheel: tests/test_feel_panel_browser.py).

The nodes and the console run as separate processes over Zenoh on loopback;
the test watches the vehicle with its own Zenoh session, so each check is on
what the nodes do, not on what the page shows.

The loop runs at 500 Hz, as in tests/test_console_net_delay.py (whose
docstring says why): on 2 cores the 1 kHz Python loop leaves software-WebGL
Chromium too little CPU to render the page and take its screenshots within the
test's waits. Nothing checked here depends on the rate.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from sbw.demo.launcher import node_settings
from tests.support.browser_driver import (
    choose,
    console_page,
    label,
    missing_browser,
    screenshot_spread,
    set_slider,
    wait_until,
)
from tests.support.processes import Cluster, find_free_ports

pytestmark = [pytest.mark.browser, pytest.mark.zenoh, pytest.mark.slow]
if (why := missing_browser()) is not None:
    pytestmark.append(pytest.mark.skip(reason=why))

STEER_DEG = -100.0  # beyond the sine's +/-57 deg: only the slider can bring the wheel there
STEER_TOLERANCE_DEG = 2.0
FOLLOW_WITHIN_S = 15.0
LOOP_RATE_HZ = 500.0  # room for Chromium on 2 cores (module docstring)


@pytest.fixture(scope="module")
def vehicle(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict]:
    """wheel, controller, handwheel and console processes on their own ports, and an observer."""
    from sbw.demo.launcher import Ports

    free = find_free_ports(6)
    cluster = Cluster(Ports(free[0], free[4]), f"browser{free[0]}", tmp_path_factory.mktemp("console-nodes"))
    http_port = free[5]
    try:
        observer = cluster.observer()
        cluster.start_loop(rate_hz=LOOP_RATE_HZ)
        cluster.spawn(
            "console",
            [
                "console",
                "--port",
                str(http_port),
                "--vehicle",
                cluster.vehicle,
                *node_settings("p2p", "console", cluster.ports).as_flags(),
            ],
        )
        cluster.wait_engaged(observer, timeout_s=40.0)
        yield {"url": f"http://127.0.0.1:{http_port}/", "observer": observer, "cluster": cluster}
    finally:
        codes = cluster.close()
        assert all(code == 0 for code in codes.values()), f"{codes}\n{cluster.logs()}"


@pytest.fixture(scope="module")
def page(vehicle: dict) -> Iterator[object]:
    with console_page(vehicle["url"]) as page:
        yield page


def test_page_shows_the_scene_and_the_controls(page: object, tmp_path_factory: pytest.TempPathFactory) -> None:
    for text in ("Hand-wheel (deg)", "Profile", "Speed (km/h)", "Law"):
        assert label(page, text).count() == 1, text  # type: ignore[attr-defined]
    for title in ("angle (deg)", "tracking error (deg)", "torque (Nm)", "loop delay (ms)"):
        assert page.get_by_text(title, exact=True).count() >= 1, title  # type: ignore[attr-defined]
    nodes = page.evaluate("Object.keys(window.__viserSceneTree.getState())")  # type: ignore[attr-defined]
    for node in ("/car/body", "/car/fl/tire", "/car/fl_ghost/tire", "/handwheel/rim", "/world/ground", "/car/rack"):
        assert node in nodes, node
    time.sleep(3.0)  # a few rendered frames
    shot = Path(tmp_path_factory.mktemp("console")) / "console.png"
    page.screenshot(path=str(shot))  # type: ignore[attr-defined]
    spread = screenshot_spread(shot)
    assert shot.stat().st_size > 20_000
    assert spread > 12.0, f"the 3D view looks blank (grey-level spread {spread:.1f})"


def test_the_wheel_follows_the_hand_wheel_slider(page: object, vehicle: dict) -> None:
    observer = vehicle["observer"]
    assert abs(math.degrees(observer.latest_state().true_angle_rad) - STEER_DEG) > 30.0

    def following() -> bool:
        state = observer.latest_state()
        return state is not None and abs(math.degrees(state.true_angle_rad) - STEER_DEG) < STEER_TOLERANCE_DEG

    start = time.monotonic()
    set_slider(page, "Hand-wheel (deg)", STEER_DEG)
    assert wait_until(following, FOLLOW_WITHIN_S), (
        f"the wheel did not reach {STEER_DEG} deg within {FOLLOW_WITHIN_S} s"
        f" (last {math.degrees(observer.latest_state().true_angle_rad):.2f} deg)"
    )
    settle_s = time.monotonic() - start
    held = [following() for _ in range(10) if time.sleep(0.1) is None]  # and it holds there for a second
    assert all(held), f"the wheel did not hold the hand-wheel angle: {held}"
    print(f"wheel within {STEER_TOLERANCE_DEG} deg of the slider's {STEER_DEG} deg {settle_s:.2f} s after the input")


def test_switching_the_law_in_the_browser_changes_the_controller_node(page: object, vehicle: dict) -> None:
    observer = vehicle["observer"]
    assert wait_until(lambda: (s := observer.status("controller")) is not None and s.state == "adaptive", 10.0)
    choose(page, "Law", "PID")
    assert wait_until(lambda: observer.status("controller").state == "pid", 10.0), (
        f"the controller node runs {observer.status('controller').state!r}, not pid"
    )
    switches = observer.status("controller").counters["switches"]
    choose(page, "Law", "ARTDC tuned (ch. 3)")
    assert wait_until(lambda: observer.status("controller").state == "artdc", 10.0)
    status = observer.status("controller")
    assert status.counters["switches"] == switches + 1
    assert status.metrics["gain.gamma0"] > 0.0  # ARTDC's own adaptive gains are reported
