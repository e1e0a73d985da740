"""The cores and the offline simulator import and run without Zenoh or viser.

A fresh interpreter gets a ``sys.meta_path`` finder that refuses ``zenoh`` and
``viser`` (and their submodules) before anything else is imported; every core
module is imported and a 0.1 s closed-loop run is simulated. The node adapters
and the CLI (which do use Zenoh) are deliberately not in the list.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

CORE_MODULES = [
    "sbw.signals",
    "wheel_node.plant",
    "wheel_node.actuator",
    "wheel_node.sensor",
    "controller_node.base",
    "controller_node.adaptive",
    "controller_node.asmc",
    "controller_node.artdc",
    "controller_node.pid",
    "controller_node.registry",
    "controller_node.estimator",
    "controller_node.delay_bound",
    "handwheel_node.profiles",
    "handwheel_node.prefilter",
    "sim.delay",
    "sim.network",
    "sim.closed_loop",
    "sim.metrics",
    "sim.scenarios",
    "sim.report",
    "sim.figures",
]

SCRIPT = textwrap.dedent(
    """
    import importlib
    import importlib.abc
    import sys

    BLOCKED = ("zenoh", "viser")


    class Refuse(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in BLOCKED:
                raise ImportError(f"blocked for this test: {name}")
            return None


    sys.meta_path.insert(0, Refuse())
    try:
        import zenoh  # noqa: F401
    except ImportError:
        pass
    else:
        raise SystemExit("the blocker does not work")

    for name in MODULES:
        importlib.import_module(name)

    from controller_node.registry import make_controller
    from handwheel_node.profiles import Sine
    from sim.closed_loop import ClosedLoop, SimConfig, simulate
    from wheel_node.plant import SbwPlant

    result = simulate(ClosedLoop(SbwPlant(), make_controller("adaptive"), Sine()), SimConfig(duration_s=0.1))
    assert len(result.time) == 100 and result.diverged_at_s is None
    leaked = sorted(m for m in sys.modules if m.split(".")[0] in BLOCKED)
    assert not leaked, leaked
    print("ok", len(MODULES))
    """
)


def test_cores_import_and_simulate_without_zenoh_or_viser():
    code = f"MODULES = {CORE_MODULES!r}\n{SCRIPT}"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["ok", str(len(CORE_MODULES))]
