"""``sbw sweep``: every law's delay tolerance, offline (RMS error vs command-path delay, tolerated delays, figure).

The sweep itself is ``sim.sweep`` (pure); this module parses the flags, runs it over a process pool
with a progress bar on stderr, and prints the table or the JSON.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from sbw.cli_common import UsageError, emit
from sbw.progress import ProgressBar


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep",
        help="every law's delay tolerance, offline: RMS error vs command-path delay, 0-300 ms",
        description="Every registered law and preset against command-path delay, offline (thesis plant and "
        "disturbances, sin(t) of 1 rad). A law's tolerated delay is the largest swept delay at which it and every "
        "smaller one stay at or under 5 deg RMS without losing the wheel.",
    )
    p.add_argument(
        "--controllers",
        default=None,
        metavar="LIST",
        help="comma-separated laws, NAME (the thesis's gains) or NAME/PRESET (default: every law and preset)",
    )
    p.add_argument(
        "--delays",
        default=None,
        metavar="LIST",
        help="comma-separated command-path delays in s (default: 0-300 ms, every 1 ms to 30 ms, coarser beyond)",
    )
    p.add_argument(
        "--profile",
        choices=("const", "jitter"),
        default="const",
        help="const: every packet delayed d; jitter: uniform in [0.8 d, 1.2 d] per packet, seeded",
    )
    p.add_argument("--duration", type=float, default=40.0, metavar="S", help="seconds per run (default 40)")
    p.add_argument("--sensor", choices=("exact", "encoder"), default="exact", help="exact state or encoder + Kalman")
    p.add_argument(
        "--seed", type=int, default=0, metavar="N", help="seed of the jitter and the encoder noise (every row)"
    )
    p.add_argument("--workers", type=int, default=None, metavar="N", help="worker processes (default: every core)")
    p.add_argument("--figure", type=Path, default=None, metavar="PATH", help="write the RMS-vs-delay PNG there")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=run_sweep_command)


def run_sweep_command(args: argparse.Namespace) -> int:
    from sim.sweep import (
        DEFAULT_DELAYS_S,
        SweepConditions,
        default_workers,
        registered_laws,
        run_sweep,
        sweep_cases,
        sweep_payload,
    )

    laws = _split(args.controllers, "--controllers") if args.controllers is not None else registered_laws()
    delays = _delays(args.delays) if args.delays is not None else list(DEFAULT_DELAYS_S)
    workers = default_workers() if args.workers is None else args.workers
    if workers < 1:
        raise UsageError(f"--workers must be >= 1, got {workers}")
    if not 0.0 < args.duration < math.inf:
        raise UsageError(f"--duration must be positive, got {args.duration}")
    conditions = SweepConditions(args.profile, args.duration, args.sensor, args.seed)
    cases = sweep_cases(laws, delays, conditions)
    with ProgressBar(f"sweep {len(cases)} runs, {workers} workers") as bar:
        rows = run_sweep(cases, workers, bar)
    payload: dict[str, Any] = {**sweep_payload(rows, conditions), "workers": workers}
    if args.figure is not None:
        from sim.figures import sweep_figure

        payload["figure"] = str(sweep_figure(rows, payload["bounds"], args.figure, _title(conditions)))
    emit(payload, args.json, _text)
    return 0


def _split(value: str, flag: str) -> list[str]:
    items = [item.strip() for item in value.split(",")]
    if not all(items):
        raise UsageError(f"{flag} takes a comma-separated list without empty items, got {value!r}")
    return items


def _delays(value: str) -> list[float]:
    delays = []
    for item in _split(value, "--delays"):
        try:
            delays.append(float(item))
        except ValueError:
            raise UsageError(f"--delays takes seconds, got {item!r}") from None
    return delays


def _title(conditions: Any) -> str:
    sensor = "exact state" if conditions.sensor == "exact" else "encoder + Kalman"
    return (
        f"Delay tolerance, offline: {conditions.profile} command-path delay, sin(t), "
        f"{conditions.duration_s:g} s, {sensor}"
    )


def _cell(row: dict[str, Any], tolerance_deg: float) -> str:
    if row["lost"]:
        return f"lost@{row['lost_at_s']:.2f}s"
    mark = "*" if row["rms_error_deg"] > tolerance_deg else ""
    return f"{row['rms_error_deg']:.3f}{mark}"


def _text(p: dict[str, Any]) -> str:
    from sim.sweep import law_label

    rows, c = p["rows"], p["conditions"]
    laws = list(dict.fromkeys(law_label(r["controller"], r["preset"]) for r in rows))
    delays = sorted({r["delay_s"] for r in rows})
    cells = {(law_label(r["controller"], r["preset"]), r["delay_s"]): _cell(r, c["tolerance_deg"]) for r in rows}
    width = max(12, *(len(law) + 2 for law in laws))
    lines = [
        f"RMS tracking error (deg) vs {c['profile']} command-path delay, offline, {c['duration_s']:g} s, "
        f"{c['trajectory']}, {c['sensor']} feedback",
        f"(* over {c['tolerance_deg']:g} deg; lost@T: the wheel was lost at T s, {c['loss']})",
        "",
        f"{'delay (ms)':>10}" + "".join(f"{law:>{width}}" for law in laws),
    ]
    for d in delays:
        lines.append(f"{1e3 * d:>10.1f}" + "".join(f"{cells.get((law, d), '-'):>{width}}" for law in laws))
    b = p["bounds"]
    lines += [
        "",
        f"tolerated delay (largest swept delay at which the law and every smaller one stay <= "
        f"{c['tolerance_deg']:g} deg RMS without loss):",
    ]
    for law, tolerated in p["tolerated"].items():
        if tolerated is not None:
            shown = f"{1e3 * tolerated:7.1f} ms"
        else:
            first = min((r for r in rows if law_label(r["controller"], r["preset"]) == law), key=lambda r: r["delay_s"])
            cell = _cell(first, c["tolerance_deg"])
            shown = f"   none: fails at the smallest delay swept ({1e3 * first['delay_s']:g} ms: {cell})"
        lines.append(f"  {law:<{width}}{shown}")
    lines.append(
        f"bounds at the thesis's gains: Lemma 3.3 (ARTDC) {1e3 * b['artdc_max_delay_s']:.1f} ms, "
        f"eq. max2 (AROLC) {1e3 * b['arolc_max_delay_s']:.1f} ms"
    )
    if "figure" in p:
        lines.append(f"figure: {p['figure']}")
    return "\n".join(lines)
