"""What the 1 kHz loop costs in CPU, per node and per thread, beside zenoh-python's own floor, in one run.

CPU time comes from ``/proc`` (``benchmarks.proc_cpu``): what each process and thread was given over a
window of ``--window`` s, robust to a shared machine (a process waiting for a core spends nothing).

(a) floor: a bare zenoh-python ping-pong between two processes at 1 kHz, a 330-byte JSON payload (a
    wheel state's size); the sender publishes with ``express``, ``DROP``, ``REAL_TIME`` from a loop on
    absolute deadlines and counts the echoes in a callback; the other side echoes from its callback.
    Both run as the nodes do (SCHED_FIFO ``--rt-priority``, CPU wake-up latency held, the nodes' Zenoh
    runtime setting ``foundation.zenoh_io.ZENOH_RUNTIME_SETTING``): what one stream each way costs before
    any of our code runs; and once more with Zenoh's default runtimes (``floor_zenoh_defaults``).
(b) the default demo (``sbw demo``: three nodes, the console's relay on the command path, the console,
    the demo's own evaluation) with a headless Chromium connected to the console (``--no-browser``:
    none), on two paths: ``lean`` (the binary wire, observers on the wheel's telemetry) and ``old``
    (``--wire json --observers full``: JSON on the wire, the console and the evaluation on the 1 kHz
    streams), ``--repeats`` times each, alternating which goes first. One browser serves every run: it is
    launched before the floor, and each run opens its page on that run's console and lets it settle before
    the window, so the browser's own start-up falls on neither path. Per process and thread: cores used;
    the nodes together, the whole demo (every process it started; the browser not counted); its
    end-to-end deadline misses and loop delay (the demo's own JSON). Each path's figures are the mean of
    its runs; every run is listed (``runs``).
(b') ``alone``: the three nodes of the lean path without the console, its relay or a browser
    (``sbw demo --no-console``), once per repeat: the nodes measured as the floor is, with nothing but
    themselves on the machine. Beside it, the nodes' share of the lean demo with a browser drawing (b):
    what the same nodes cost while a browser renders the scene on the other core (a software-WebGL page
    contends for both cores' caches and run queues).
(c) with ``--profile``: py-spy samples each node's Python threads in the first run of each path, after the
    CPU window (``benchmarks.stack_profile``): the share of its busy time per stage of the message path.

Targets (mean of each path's runs): the three nodes alone (b') at or under 0.6 of a core, the whole lean
demo with a browser connected (b) at or under 1.0 core, its end-to-end deadline misses under 0.5 % with the
console's relay in the path. Exit status 1
on a miss.

Run: ``python benchmarks/loop_cost.py [--window 20] [--repeats 2] [--no-browser] [--profile] [--json]``; it
publishes ``results/benchmarks/loop_cost.json`` (``benchmarks.results``). A live benchmark: the latencies
depend on what else the machine runs (the load average is published with the figures, and beside every run);
the CPU shares much less.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.loop_latency import PAYLOAD, endpoint_settings, free_port_block  # noqa: E402
from benchmarks.proc_cpu import CpuShare, children_of, measure  # noqa: E402
from benchmarks.results import Target, publish  # noqa: E402
from benchmarks.stack_profile import record, stages  # noqa: E402
from foundation.runtime import RateKeeper, request_realtime  # noqa: E402
from foundation.zenoh_io import ZENOH_RUNTIME_SETTING, control_publisher, open_session  # noqa: E402

TITLE = "CPU of the 1 kHz loop per node and thread, beside zenoh-python's ping-pong floor"
NODES = ("wheel", "controller", "handwheel")
PATHS = {"lean": [], "old": ["--wire", "json", "--observers", "full"], "alone": ["--no-console"]}
WITHOUT_BROWSER = ("alone",)  # paths that run no console, so no page either
PING, PONG = "bench/cost/ping", "bench/cost/pong"
START_TIMEOUT_S = 120.0  # the demo's processes on a loaded machine
PROFILE_S = 5.0  # py-spy per node
SETTLE_S = 5.0  # a page just connected draws its first frames (shader compilation) before the window
ZENOH_DEFAULTS = "()"  # ZENOH_RUNTIME naming no runtime: every one at Zenoh's defaults
MEANS = ("nodes_cores", "demo_cores", "e2e_deadline_miss_ratio", "deadline_miss_ratio", "rms_error_deg")  # per path


def log(message: str) -> None:
    print(f"[loop_cost] {message}", file=sys.stderr, flush=True)


# -- (a) the floor ------------------------------------------------------------------------------------------


def floor_echo(port: int, priority: int) -> None:
    """Child: echo every ping from the subscriber's callback until SIGTERM."""
    request_realtime("floor-echo", priority)
    with open_session(endpoint_settings(port, routed=False, listen=True), "echo") as session:
        pub = control_publisher(session, PONG)
        session.declare_subscriber(PING, lambda sample: pub.put(sample.payload.to_bytes()))
        stopped = threading.Event()
        signal.signal(signal.SIGTERM, lambda *_: stopped.set())
        stopped.wait()


def floor_ping(port: int, priority: int) -> None:
    """Child: publish the payload at 1 kHz on absolute deadlines, count echoes in a callback, until SIGTERM;
    print {"sent": n, "echoed": m} at the end."""
    request_realtime("floor-ping", priority)
    echoed = [0]
    stopped = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stopped.set())
    with open_session(endpoint_settings(port, routed=False, listen=False), "ping") as session:
        pub = control_publisher(session, PING)
        session.declare_subscriber(PONG, lambda _sample: echoed.__setitem__(0, echoed[0] + 1))
        rate = RateKeeper(1e-3)
        sent = 0
        while not stopped.is_set():
            rate.wait()
            pub.put(PAYLOAD)
            sent += 1
    print(json.dumps({"sent": sent, "echoed": echoed[0]}), flush=True)


def floor(window_s: float, priority: int, runtime: str) -> dict[str, object]:
    """(a): CPU of both sides of a bare 1 kHz ping-pong over ``window_s``, Zenoh's runtimes set by ``runtime``
    (``ZENOH_RUNTIME``)."""
    port = free_port_block(1)
    here = [sys.executable, __file__]
    env = {**os.environ, "ZENOH_RUNTIME": runtime}
    echo = subprocess.Popen([*here, "floor-echo", str(port), str(priority)], stdin=subprocess.DEVNULL, env=env)
    time.sleep(1.0)
    ping = subprocess.Popen(
        [*here, "floor-ping", str(port), str(priority)],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        time.sleep(5.0)  # sessions up, link established, past the start-up
        share = measure({"sender": ping.pid, "echo": echo.pid}, window_s)
    finally:
        for child in (ping, echo):
            child.send_signal(signal.SIGTERM)
        out, _ = ping.communicate(timeout=20)
        echo.wait(timeout=20)
    counts = json.loads(out.strip().splitlines()[-1]) if out.strip() else {}
    return {**share.as_dict(), "zenoh_runtime": runtime, "payload_bytes": len(PAYLOAD), **counts}


# -- (b) the demo --------------------------------------------------------------------------------------------


def process_name(pid: int) -> str:
    """The demo child's role: the ``sbw`` sub-command it runs (a relay by its --name)."""
    try:
        words = [w.decode() for w in Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0") if w]
    except OSError:
        return str(pid)
    if "sbw" not in words:
        return Path(words[0]).name if words else str(pid)
    command = words[words.index("sbw") + 1 :]
    if command and command[0] == "netdelay":
        return f"relay-{command[command.index('--name') + 1]}"
    return command[0] if command else "sbw"


@contextlib.contextmanager
def running_demo(flags: list[str], log_path: Path) -> Iterator[subprocess.Popen[str]]:
    """``sbw demo`` with ``flags`` until the loop closes; on exit SIGINT, so it prints its JSON and stops."""
    with open(log_path, "w") as err:
        demo = subprocess.Popen(
            [sys.executable, "-m", "sbw", "demo", "--duration", "3600", "--json", *flags],
            stdout=subprocess.PIPE,
            stderr=err,
            text=True,
            cwd=ROOT,
        )
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while "loop closed" not in log_path.read_text():
            if demo.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the demo did not close its loop: {log_path.read_text()[-2000:]}")
            time.sleep(0.1)
        yield demo
    finally:
        if demo.poll() is None:
            demo.send_signal(signal.SIGINT)


def demo_path(
    name: str, args: argparse.Namespace, browser: object, folder: Path, profiles: dict[str, object] | None
) -> dict[str, object]:
    """(b) one run on one path: connect a page of ``browser`` (None: no browser), let it settle, measure the CPU
    window, profile (into ``profiles``, if given), and read the demo's JSON."""
    base = free_port_block(12)
    http = base + 10
    flags = [*PATHS[name], "--port-base", str(base), "--console-port", str(http), "--vehicle", f"cost{base}"]
    flags += ["--rt-priority", str(args.rt_priority)]
    log(f"{name} path: sbw demo {' '.join(flags)}")
    page: contextlib.AbstractContextManager[object] = contextlib.nullcontext()
    out: dict[str, object] = {"flags": flags}
    with running_demo(flags, folder / f"demo-{name}-{base}.log") as demo:
        closed = time.monotonic()
        if browser is not None:
            from tests.support.browser_driver import console_page

            page = console_page(f"http://127.0.0.1:{http}/", browser=browser)
        with page:
            out["browser_ready_s"] = time.monotonic() - closed if browser is not None else None
            time.sleep(SETTLE_S)
            pids = {process_name(pid): pid for pid in children_of(demo.pid)}
            pids["demo"] = demo.pid  # its evaluation and its watcher
            log(f"{name} path: CPU of {sorted(pids)} for {args.window:g} s")
            load_before = os.getloadavg()[0]
            share = measure(pids, args.window)
            out["load_average_1min"] = (load_before + os.getloadavg()[0]) / 2
            if profiles is not None:
                profiles[name] = {
                    node: stages(path)
                    for node in NODES
                    if record(pids[node], PROFILE_S, path := folder / f"{name}-{node}.txt")
                }
        demo.send_signal(signal.SIGINT)
        stdout, _ = demo.communicate(timeout=60)
    result = json.loads(stdout)
    out.update(cpu_figures(share))
    out["e2e_deadline_miss_ratio"] = result["e2e_deadline_miss_ratio"]
    out["deadline_miss_ratio"] = result["deadline_miss_ratio"]
    out["loop_delay_ms"] = result["loop_delay_ms"]
    out["rms_error_deg"] = result["rms_error_deg"]
    out["samples"] = result["samples"]
    return out


def cpu_figures(share: CpuShare) -> dict[str, object]:
    return {"nodes_cores": share.of(NODES), "demo_cores": share.total, **share.as_dict()}


def mean_of_runs(runs: list[dict[str, object]]) -> dict[str, object]:
    """A path's figures: the mean of its runs' (per process, the loop delay's percentiles), and every run."""

    def mean(values: list[object]) -> float:
        return statistics.fmean(float(v) for v in values)  # type: ignore[arg-type]

    processes = sorted({name for run in runs for name in run["cores"]})  # type: ignore[attr-defined]
    delays = ("p50", "p99", "max")
    return {
        "repeats": len(runs),
        **{key: mean([run[key] for run in runs]) for key in MEANS},
        "cores": {p: mean([run["cores"].get(p, 0.0) for run in runs]) for p in processes},  # type: ignore[attr-defined]
        "loop_delay_ms": {d: mean([run["loop_delay_ms"][d] for run in runs]) for d in delays},  # type: ignore[index]
        "runs": runs,
    }


def measure_paths(args: argparse.Namespace, browser: object, folder: Path) -> tuple[dict, dict]:
    """(b) and (c): every path ``args.repeats`` times, alternating which goes first; (runs per path, profiles)."""
    runs: dict[str, list[dict[str, object]]] = {name: [] for name in PATHS}
    profiles: dict[str, object] = {}
    for repeat in range(args.repeats):
        order = list(PATHS) if repeat % 2 == 0 else list(reversed(PATHS))
        for name in order:
            wanted = profiles if args.profile and name not in profiles else None  # the first run of each path
            page_of = None if name in WITHOUT_BROWSER else browser
            runs[name].append(demo_path(name, args, page_of, folder, wanted))
    return runs, profiles


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--window", type=float, default=20.0, help="seconds of CPU measurement per part (default 20)")
    parser.add_argument("--repeats", type=int, default=2, help="runs of each path, alternating (default 2)")
    parser.add_argument("--rt-priority", type=int, default=50, help="SCHED_FIFO priority of the nodes and the floor")
    parser.add_argument("--no-browser", dest="browser", action="store_false", help="no headless Chromium")
    parser.add_argument("--profile", action="store_true", help="py-spy each node on each path (stages)")
    parser.add_argument("--keep", type=Path, default=None, help="keep the demos' logs and profiles in this folder")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be at least 1")
    if args.browser:
        from tests.support.browser_driver import missing_browser

        if (why := missing_browser()) is not None:
            print(f"loop_cost: no browser ({why}): run with --no-browser", file=sys.stderr)
            return 2
    result: dict[str, object] = {}
    with contextlib.ExitStack() as stack:
        browser = None
        if args.browser:  # launched first: its start-up is over before anything is measured
            from tests.support.browser_driver import chromium

            browser = stack.enter_context(chromium())
        log(f"floor: bare zenoh ping-pong at 1 kHz, {args.window:g} s, the nodes' runtime setting")
        result["floor"] = floor(args.window, args.rt_priority, ZENOH_RUNTIME_SETTING)
        log(f"floor: the same with Zenoh's default runtimes, {args.window:g} s")
        result["floor_zenoh_defaults"] = floor(args.window, args.rt_priority, ZENOH_DEFAULTS)
        if args.keep:
            args.keep.mkdir(parents=True, exist_ok=True)
        tmp = str(args.keep) if args.keep else stack.enter_context(tempfile.TemporaryDirectory(prefix="loop-cost-"))
        runs, profiles = measure_paths(args, browser, Path(tmp))
    for name in PATHS:
        result[name] = mean_of_runs(runs[name])
    if profiles:
        result["profile"] = profiles
    floor_cores = result["floor"]["total_cores"]  # type: ignore[index]
    lean, old, alone = result["lean"], result["old"], result["alone"]
    result["nodes_over_floor"] = alone["nodes_cores"] / floor_cores  # type: ignore[index,operator]
    result["nodes_with_browser_over_alone"] = lean["nodes_cores"] / alone["nodes_cores"]  # type: ignore[index,operator]
    result["lean_over_old"] = {
        "nodes": lean["nodes_cores"] / old["nodes_cores"],  # type: ignore[index,operator]
        "demo": lean["demo_cores"] / old["demo_cores"],  # type: ignore[index,operator]
    }
    note = (
        f"zenoh ping-pong floor {floor_cores:.3f} cores; mean of {args.repeats} runs; "
        f"{lean['nodes_cores']:.3f} in the demo with a browser drawing"  # type: ignore[index]
    )
    targets = [
        Target("the three nodes alone, lean path", alone["nodes_cores"], "<=", 0.6, "cores", note),  # type: ignore[index]
        Target("the whole demo with a browser connected, lean path", lean["demo_cores"], "<=", 1.0, "cores"),  # type: ignore[index]
        Target(
            "end-to-end deadline misses, console's relay in the path",
            100 * lean["e2e_deadline_miss_ratio"],  # type: ignore[index,operator]
            "<",
            0.5,
            "%",
        ),
    ]
    if args.json:
        print(json.dumps(result))
    else:
        for key in ("floor", "floor_zenoh_defaults"):
            print(f"(a) {key}: {result[key]}")
        for name in PATHS:
            r = result[name]
            print(
                f"(b) {name}, mean of {r['repeats']}: nodes {r['nodes_cores']:.3f} cores, "  # type: ignore[index]
                f"demo {r['demo_cores']:.3f}; {json.dumps(r['cores'])}; "  # type: ignore[index]
                f"e2e misses {100 * r['e2e_deadline_miss_ratio']:.3f} %"  # type: ignore[index,operator]
            )
    return publish("loop_cost", TITLE, result, targets, argv)


if __name__ == "__main__":
    if sys.argv[1:2] == ["floor-echo"]:
        floor_echo(int(sys.argv[2]), int(sys.argv[3]))
    elif sys.argv[1:2] == ["floor-ping"]:
        floor_ping(int(sys.argv[2]), int(sys.argv[3]))
    else:
        sys.exit(main())
