"""The house is a one-way stack, and the cores run without Zenoh or viser.

Static rules, read from every module's imports (function-local ones too): each package imports only
the floors below it (``LAYERS``), each subpackage only the siblings below it (``SUBLAYERS``), no core
imports an adapter (the modules that talk Zenoh) or Zenoh/viser/foxglove-sdk, and there is no import
cycle between modules or between folders. Each rule is also shown to catch a violation planted in a
small fake tree.

At run time, a fresh interpreter gets a ``sys.meta_path`` finder that refuses
``zenoh``, ``viser`` and ``foxglove`` (and their submodules) before anything else is
imported; every core module is imported and a 0.1 s closed-loop run is
simulated.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import textwrap
from collections.abc import Iterable
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

NODES = ("wheel_node", "controller_node", "handwheel_node")
# package -> the project packages it may import besides itself (the floors below it)
LAYERS: dict[str, frozenset[str]] = {
    "foundation": frozenset(),
    **{node: frozenset({"foundation"}) for node in NODES},
    "netdelay": frozenset({"foundation"}),  # the delay relay stands beside the nodes
    "console": frozenset({"foundation", *NODES}),
    "recording": frozenset({"foundation", *NODES, "console"}),  # the car model of the console, for Foxglove frames
    "sim": frozenset({"foundation", *NODES}),
    "sbw": frozenset({"foundation", *NODES, "netdelay", "console", "recording", "sim"}),
}
APPLICATION = "sbw"
# inside a package, subpackage -> the sibling subpackages it may import; a subpackage never imports its
# package's own modules (they sit above it: a node's plumbing, the application's entry points)
SUBLAYERS: dict[str, frozenset[str]] = {
    "controller_node.laws": frozenset(),
    "controller_node.estimation": frozenset(),
    "controller_node.predictor": frozenset({"controller_node.laws"}),  # a base law fed the predicted state
    "sbw.security": frozenset(),
    "sbw.reports": frozenset(),
    "sbw.demo": frozenset({"sbw.security", "sbw.reports"}),
    "sbw.montecarlo": frozenset(),
    "sbw.cli": frozenset({"sbw.demo", "sbw.security", "sbw.reports", "sbw.montecarlo"}),
}
# modules that open Zenoh sessions or serve the browser: everything else below the application is a core
ADAPTERS = frozenset(
    {
        "foundation.zenoh_io",
        "foundation.node",
        *(f"{node}.node" for node in NODES),
        "handwheel_node.bilateral_node",  # the bilateral hand-wheel's loop: its publishers and subscribers
        "controller_node.road_feedback_link",  # the controller's link to a bilateral hand-wheel
        "netdelay.relay",  # sockets and threads
        "netdelay.node",
        "console.node",
        "console.feel_panel",
        "console.plots",  # viser's charts
        "console",
        "recording.tap",
        "recording.recorder",
        "recording.bridge",
        "foundation.can_bus",  # python-can sockets
        "wheel_node.drive.master",  # the drive's CANopen master
        "wheel_node.drive_sim.process",  # the simulated drive's CANopen node
        "handwheel_node.devices.can_bus",  # the hand-wheel unit's frames
        "handwheel_node.unit_sim",  # the simulated hand-wheel unit
    }
)
# foxglove: the optional foxglove-sdk; can, canopen: python-can and the CANopen stack (buses and sockets)
FOREIGN_ADAPTER_PACKAGES = ("zenoh", "viser", "foxglove", "can", "canopen")


def project_modules(root: Path, packages: Iterable[str]) -> dict[str, Path]:
    """Module name -> file, for every .py file of the given top-level packages under root."""
    modules: dict[str, Path] = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            name = ".".join(path.relative_to(root).with_suffix("").parts)
            modules[name.removesuffix(".__init__")] = path
    return modules


def imports_of(path: Path, module: str) -> set[str]:
    """Every absolute module name an import statement in the file names (relative ones resolved)."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parts, base] if base else parts)
            names.add(base)
            names.update(f"{base}.{alias.name}" for alias in node.names)
    return names


def import_graph(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Module -> the project modules it imports (a name resolves to its longest known prefix)."""

    def resolve(name: str) -> str | None:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {}
    for module, path in modules.items():
        targets = {resolve(name) for name in imports_of(path, module)}
        graph[module] = {t for t in targets if t is not None and t != module}
    return graph


def layer_violations(modules: dict[str, Path], layers: dict[str, frozenset[str]]) -> list[str]:
    graph = import_graph(modules)
    out = []
    for module, targets in graph.items():
        package = module.split(".")[0]
        for target in sorted(targets):
            other = target.split(".")[0]
            if other != package and other not in layers[package]:
                out.append(f"{module} imports {target}: {package} may import only {sorted(layers[package])}")
    return out


def subpackage_of(module: str, sublayers: dict[str, frozenset[str]]) -> str | None:
    return next((sub for sub in sublayers if module == sub or module.startswith(f"{sub}.")), None)


def sublayer_violations(modules: dict[str, Path], sublayers: dict[str, frozenset[str]]) -> list[str]:
    """A subpackage importing a sibling it may not, or a module of its own package outside every subpackage."""
    out = []
    for module, targets in import_graph(modules).items():
        here = subpackage_of(module, sublayers)
        if here is None:
            continue
        package = here.rpartition(".")[0]
        for target in sorted(targets):
            if target.split(".")[0] != package.split(".")[0]:
                continue
            there = subpackage_of(target, sublayers)
            if there != here and there not in sublayers[here]:
                out.append(f"{module} imports {target}: {here} may import only {sorted(sublayers[here])}")
    return out


def core_violations(modules: dict[str, Path], adapters: frozenset[str], application: str) -> list[str]:
    """Cores (not adapters, not the application) importing an adapter, the application, Zenoh or viser."""
    graph = import_graph(modules)
    out = []
    for module, path in modules.items():
        if module in adapters or module.split(".")[0] == application:
            continue
        for target in sorted(graph[module]):
            if target in adapters or target.split(".")[0] == application:
                out.append(f"core {module} imports {target}")
        for name in sorted(imports_of(path, module)):
            if name.split(".")[0] in FOREIGN_ADAPTER_PACKAGES:
                out.append(f"core {module} imports {name}")
    return out


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one node (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = 0
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def folder_graph(graph: dict[str, set[str]], modules: dict[str, Path]) -> dict[str, set[str]]:
    """Folder (the directory holding a module; a subpackage is its own) -> the folders its modules import."""
    out: dict[str, set[str]] = {}
    for module, targets in graph.items():
        here = modules[module].parent
        out.setdefault(str(here), set()).update(str(modules[t].parent) for t in targets if modules[t].parent != here)
    return out


def the_project() -> dict[str, Path]:
    return project_modules(REPO, LAYERS)


def test_every_package_imports_only_the_floors_below_it():
    assert layer_violations(the_project(), LAYERS) == []


def test_every_subpackage_imports_only_the_siblings_below_it():
    assert sublayer_violations(the_project(), SUBLAYERS) == []


def test_no_core_imports_an_adapter_the_application_zenoh_or_viser():
    assert core_violations(the_project(), ADAPTERS, APPLICATION) == []


def test_no_import_cycle_between_modules_or_folders():
    modules = the_project()
    graph = import_graph(modules)
    assert cycles(graph) == []
    assert cycles(folder_graph(graph, modules)) == []


def test_the_rules_catch_planted_violations(tmp_path):
    files = {
        "foundation/__init__.py": "",
        "foundation/keys.py": "from sim import loop\n",  # the foundation reaching up
        "wheel_node/__init__.py": "",
        "wheel_node/plant.py": "def f():\n    from wheel_node.node import run\n",  # a core importing its adapter
        "wheel_node/node.py": "import zenoh\nfrom controller_node import law\n",  # one node importing another
        "controller_node/__init__.py": "",
        "controller_node/law.py": "from . import other\n",
        "controller_node/other.py": "from .law import x\n",  # a module cycle (relative imports)
        "controller_node/core.py": "",
        "controller_node/laws/__init__.py": "",
        "controller_node/laws/pid.py": "from controller_node.predictor.law import x\nfrom controller_node import core",
        "controller_node/predictor/__init__.py": "",
        "controller_node/predictor/law.py": "from controller_node.laws.pid import y\n",
        "sim/__init__.py": "",
        "sim/loop.py": "import viser\nfrom sbw import cli\nfrom foundation.keys import Keys\n",
        "sbw/__init__.py": "",
        "sbw/cli.py": "",
    }
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    layers = {k: LAYERS[k] for k in ("foundation", "wheel_node", "controller_node", "sim", "sbw")}
    modules = project_modules(tmp_path, layers)
    layered = layer_violations(modules, layers)
    assert any(v.startswith("foundation.keys imports sim.loop") for v in layered)
    assert any(v.startswith("wheel_node.node imports controller_node.law") for v in layered)
    assert any(v.startswith("sim.loop imports sbw.cli") for v in layered)
    core = core_violations(modules, frozenset({"wheel_node.node"}), "sbw")
    assert "core wheel_node.plant imports wheel_node.node" in core
    assert "core sim.loop imports viser" in core
    assert "core sim.loop imports sbw.cli" in core
    assert ["controller_node.law", "controller_node.other"] in cycles(import_graph(modules))
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    sub = {"controller_node.laws": frozenset(), "controller_node.predictor": frozenset({"controller_node.laws"})}
    stacked = sublayer_violations(modules, sub)
    assert any(v.startswith("controller_node.laws.pid imports controller_node.predictor.law") for v in stacked)
    assert any(v.startswith("controller_node.laws.pid imports controller_node.core") for v in stacked)
    assert not any(v.startswith("controller_node.predictor.law") for v in stacked)  # laws are below it
    planted = folder_graph(import_graph(modules), modules)
    assert [str(tmp_path / "foundation"), str(tmp_path / "sim")] in cycles(planted)  # keys <-> loop


CORE_MODULES = sorted(
    module
    for module in the_project()
    if module.split(".")[0] not in (APPLICATION, "console") and module not in ADAPTERS and "." in module
)

SCRIPT = textwrap.dedent(
    """
    import importlib
    import importlib.abc
    import sys

    BLOCKED = ("zenoh", "viser", "foxglove")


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
