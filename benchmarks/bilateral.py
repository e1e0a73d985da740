"""The bilateral steering loop against its targets, offline: stability under delay, return to centre, fidelity,
feel, position, the end stop's z-width and the weave test's measures.

Every run is a manoeuvre of ``sim.bilateral_scenarios`` on the road's rack force (``wheel_node.road``, 30 km/h),
the vehicle's road wheel held by the PID law (the registry's gains) through the realistic actuator (40 Nm,
20 kNm/s), the teleoperation link delayed the same both ways, constant or with jitter (uniform within 20 % of
the delay, per packet, the newest value wins), with exact state feedback and with the encoder and its Kalman
estimator. The matrix: passivity none, tdpa, wave x delay 0, 10, 50, 100, 150, 300, 500 ms each way x constant,
jitter x the manoeuvres sine (light grip, firm grip; then held still), release (hands-off after a step to
90 deg) and let-go (hands-off during the sine) x sensor exact, encoder. What each verdict means is
``sim.bilateral_metrics``'s.

Targets:
  1. tdpa and wave stable in every case of the matrix, up to 500 ms each way (1 s round trip);
  2. their road port's observer never below -1e-9 J (round-off);
  3. the hands-off return (release and let-go): no overshoot beyond 10 deg of hand-wheel, settled within 3 s,
     at every delay up to 150 ms each way;
  4. fidelity (the rendered road torque against the estimate it was made from, where the passivity
     controller does not dissipate) at or under 5 % of its peak, in every case;
  5. position: with a firm grip at 179 ms each way (constant), the road wheel against the hand-wheel at or
     under 1 deg RMS after the first 5 s (the predictor's figure, ``benchmarks/predictor_targets.py``, whose
     rows report the same window), exact state, tdpa;
  6. stretch: the predictive feel (eq. F6) nearer the true rack torque than the plain one at 100 ms each way
     (tdpa, firm sine, exact state);
  7. the negative control: the loop without a passivity layer unstable in some case (else targets 1-2 prove
     nothing).
Reported beside them (no target): where the loop without a passivity layer first fails, per manoeuvre; the
feel against the true rack torque per delay (what the delay costs); the end stop's z-width (the stiffest k_e
without chatter, ``sim.steering_feel``) per delay with and without tdpa; the weave test's measures at
100 km/h per mode and delay; the wave layer's worst fidelity and hands-off return over the matrix per wave
impedance b (``WAVE_IMPEDANCES``), the trade that sets b.

Run: ``python benchmarks/bilateral.py [--json] [--quick]`` (``--quick``: exact state and constant delays only);
it publishes ``results/benchmarks/bilateral.json`` (``benchmarks.results``). Exit status 0 when every target is
met, 1 otherwise.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # this tree's modules, ahead of an editable install

from benchmarks.results import Target, json_ready, publish
from handwheel_node.feel import FeelParams
from sbw.cli.common import emit
from sim.bilateral import BilateralSetup, simulate_bilateral
from sim.bilateral_metrics import bilateral_metrics
from sim.bilateral_scenarios import delay_spec, end_stop, let_go, release, sine, weave
from sim.steering_feel import chatters, weave_measures
from wheel_node.actuator import ActuatorLimits

TITLE = "The bilateral steering loop under delay: stability, return to centre, fidelity, feel, z-width"
MODES = ("none", "tdpa", "wave")
DELAYS_S = (0.0, 0.01, 0.05, 0.1, 0.15, 0.3, 0.5)
RETURN_DELAY_S = 0.15
POSITION_DELAY_S = 0.179
STRETCH_DELAY_S = 0.1
POSITION_WINDOW_S = 5.0
ENERGY_FLOOR_J = -1e-9
Z_WIDTH_DELAYS_S = (0.0, 0.05, 0.15, 0.5)
WAVE_IMPEDANCES = (0.6, 0.7, 0.8, 1.0)  # b, Nm s/rad, about the default (sim.bilateral.BilateralSetup)
Z_WIDTH_STIFFNESS = (100.0, 300.0, 1000.0, 3000.0, 10000.0, 15000.0, 20000.0, 30000.0)
MANOEUVRES: dict[str, Callable[..., BilateralSetup]] = {
    "sine, light grip": lambda mode, delay, **kw: sine(mode, delay, "light", **kw),
    "sine, firm grip": lambda mode, delay, **kw: sine(mode, delay, "firm", **kw),
    "release after a step": release,
    "let go during the sine": let_go,
}
VEHICLE = {"controller": "pid", "actuator": ActuatorLimits.realistic()}


def run_case(
    manoeuvre: str, mode: str, seconds: float, jitter: bool, encoder: bool, **changes: object
) -> dict[str, Any]:
    setup = MANOEUVRES[manoeuvre](mode, delay_spec(seconds, jitter), encoder=encoder, **VEHICLE, **changes)
    m = bilateral_metrics(simulate_bilateral(setup))
    return {
        "manoeuvre": manoeuvre,
        "passivity": mode,
        "delay_ms": round(1e3 * seconds),
        "jitter": jitter,
        "sensor": "encoder" if encoder else "exact",
        **m.as_dict(),
    }


def matrix(quick: bool, modes: tuple[str, ...] = MODES, **changes: object) -> list[dict[str, Any]]:
    rows = []
    for encoder in (False,) if quick else (False, True):
        for jitter in (False,) if quick else (False, True):
            for seconds in DELAYS_S:
                if jitter and seconds == 0.0:
                    continue
                for manoeuvre in MANOEUVRES:
                    for mode in modes:
                        rows.append(run_case(manoeuvre, mode, seconds, jitter, encoder, **changes))
    return rows


def returns_to_150ms(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows with a hands-off return, at delays up to ``RETURN_DELAY_S`` each way (targets 3)."""
    return [r for r in rows if r["return_overshoot_deg"] is not None and r["delay_ms"] <= 1e3 * RETURN_DELAY_S]


def wave_impedance_trade(quick: bool, rows_at_default: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The wave layer's worst fidelity and hands-off return (to 150 ms) per impedance b, on the whole matrix: the
    wave's damping b th_h' saturates the motor in a fast release (fidelity), a smaller b lets a released wheel
    overshoot (return). ``rows_at_default``: the matrix's wave rows, the default b's (not run again)."""
    out = []
    default = BilateralSetup().wave_impedance_nms
    for b in WAVE_IMPEDANCES:
        rows = rows_at_default if b == default else matrix(quick, ("wave",), wave_impedance_nms=b)
        returns = returns_to_150ms(rows)
        out.append({
            "wave_impedance_nms": b,
            "default": b == default,
            "fidelity_worst_pct": worst([r["fidelity_rms_pct"] for r in rows]),
            "return_overshoot_worst_deg": worst([r["return_overshoot_deg"] for r in returns]),
            "return_settle_worst_s": worst([r["return_settle_s"] for r in returns]),
            "unstable_cases": sum(not r["stable"] for r in rows),
        })  # fmt: skip
    return out


def first_failures(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per manoeuvre and sensor: the smallest constant delay at which the loop without a passivity layer fails."""
    out = []
    for sensor in sorted({r["sensor"] for r in rows}):
        for manoeuvre in MANOEUVRES:
            failing = [
                r for r in rows
                if r["passivity"] == "none" and r["manoeuvre"] == manoeuvre and r["sensor"] == sensor
                and not r["jitter"] and not r["stable"]
            ]  # fmt: skip
            first = min(failing, key=lambda r: r["delay_ms"]) if failing else None
            out.append({
                "manoeuvre": manoeuvre,
                "sensor": sensor,
                "first_unstable_delay_ms": None if first is None else first["delay_ms"],
                "how": "" if first is None else first["unstable_reason"],
            })  # fmt: skip
    return out


def selected(rows: list[dict[str, Any]], modes: tuple[str, ...], **match: object) -> list[dict[str, Any]]:
    return [r for r in rows if r["passivity"] in modes and all(r[k] == v for k, v in match.items())]


def worst(values: list[float | None], pick: Callable[[list[float]], float] = max) -> float:
    """The worst of ``values``; NaN (never met) when a value is missing."""
    if not values or any(v is None or not math.isfinite(v) for v in values):
        return math.nan
    return float(pick(values))  # type: ignore[arg-type]


def position_rms(mode: str, feel: FeelParams | None = None) -> dict[str, float]:
    """RMS of road wheel minus hand-wheel, firm grip at 179 ms each way: after 5 s, and the whole run."""
    changes: dict[str, Any] = {} if feel is None else {"feel": feel}
    rec = simulate_bilateral(sine(mode, delay_spec(POSITION_DELAY_S), "firm", **VEHICLE, **changes)).recorded
    error = np.degrees(rec.wheel_angle - rec.handwheel_angle)
    late = rec.time >= POSITION_WINDOW_S
    return {"rms_after_5s_deg": float(np.sqrt(np.mean(error[late] ** 2))), "rms_deg": float(np.sqrt(np.mean(error**2)))}


def feel_per_delay() -> list[dict[str, Any]]:
    """The felt road torque against the true rack torque (tdpa, firm sine, exact), plain and predictive feel."""
    rows = []
    for seconds in DELAYS_S:
        row: dict[str, Any] = {"delay_ms": round(1e3 * seconds)}
        for kind in ("plain", "predictive"):
            setup = sine("tdpa", delay_spec(seconds), "firm", feel=FeelParams(kind=kind), **VEHICLE)
            row[f"{kind}_feel_rms_pct"] = bilateral_metrics(simulate_bilateral(setup)).feel_rms_pct
        rows.append(row)
    return rows


def z_width() -> list[dict[str, Any]]:
    """The stiffest end stop rendered without chatter, per delay, without and with tdpa (exact state)."""
    rows = []
    for seconds in Z_WIDTH_DELAYS_S:
        row: dict[str, Any] = {"delay_ms": round(1e3 * seconds)}
        for mode in ("none", "tdpa"):
            quiet = [
                k
                for k in Z_WIDTH_STIFFNESS
                if not chatters(simulate_bilateral(end_stop(mode, delay_spec(seconds), k, **VEHICLE)))
            ]
            row[f"{mode}_z_width_nm_rad"] = max(quiet) if quiet else None
        rows.append(row)
    return rows


def weave_table() -> list[dict[str, Any]]:
    rows = []
    for mode in MODES:
        for seconds in (0.0, 0.1):
            measures = weave_measures(simulate_bilateral(weave(mode, delay_spec(seconds), **VEHICLE)))
            rows.append({"passivity": mode, "delay_ms": round(1e3 * seconds), **measures.as_dict()})
    return rows


def measure(quick: bool) -> tuple[dict[str, Any], list[Target]]:
    rows = matrix(quick)
    layered = ("tdpa", "wave")
    targets = []
    for mode in layered:
        mine = selected(rows, (mode,))
        unstable = [r for r in mine if not r["stable"]]
        targets.append(
            Target(f"{mode}: unstable cases of {len(mine)}", len(unstable), "==", 0, "", "up to 500 ms each way")
        )
        targets.append(
            Target(
                f"{mode}: least road-port energy",
                worst([r["energy_min_j"] for r in mine], min),
                ">=",
                ENERGY_FLOOR_J,
                "J",
                "round-off",
            )
        )
    for mode in layered:
        returns = returns_to_150ms(selected(rows, (mode,)))
        targets.append(
            Target(
                f"{mode}: hands-off return overshoot, to 150 ms",
                worst([r["return_overshoot_deg"] for r in returns]),
                "<=",
                10.0,
                "deg",
                "of hand-wheel",
            )
        )
        targets.append(
            Target(
                f"{mode}: hands-off return settle time, to 150 ms",
                worst([r["return_settle_s"] for r in returns]),
                "<=",
                3.0,
                "s",
                "within 5 % of 90 deg",
            )
        )
    for mode in layered:
        targets.append(
            Target(
                f"{mode}: fidelity, worst case",
                worst([r["fidelity_rms_pct"] for r in selected(rows, (mode,))]),
                "<=",
                5.0,
                "%",
                "RMS, of the estimate's peak",
            )
        )
    position = {mode: position_rms(mode) for mode in MODES}
    targets.append(
        Target(
            "tdpa: firm grip at 179 ms each way, road wheel vs hand-wheel",
            position["tdpa"]["rms_after_5s_deg"],
            "<=",
            1.0,
            "deg",
            "RMS after 5 s, exact state",
        )
    )
    feel = feel_per_delay()
    at_stretch = next(r for r in feel if r["delay_ms"] == round(1e3 * STRETCH_DELAY_S))
    targets.append(
        Target(
            "predictive feel vs plain at 100 ms each way",
            at_stretch["predictive_feel_rms_pct"] - at_stretch["plain_feel_rms_pct"],
            "<",
            0.0,
            "%",
            "feel RMS difference, tdpa, firm",
        )
    )
    unstable_none = [r for r in selected(rows, ("none",)) if not r["stable"]]
    targets.append(Target("none: unstable cases (the negative control)", len(unstable_none), ">=", 1, "", ""))
    figures = {
        "none_first_failure": first_failures(rows),
        "position_179ms": [{"passivity": m, **v} for m, v in position.items()],
        "feel_per_delay": feel,
        "z_width": z_width(),
        "weave_100kmh": weave_table(),
        "wave_impedance": wave_impedance_trade(quick, selected(rows, ("wave",))),
        "matrix": rows,
    }
    return figures, targets


# fmt: on


def text(p: dict[str, Any]) -> str:
    lines = ["where the loop without a passivity layer first fails (constant delay each way):"]
    for r in p["none_first_failure"]:
        at = (
            "never (to 500 ms)"
            if r["first_unstable_delay_ms"] is None
            else f"{r['first_unstable_delay_ms']} ms ({r['how']})"
        )
        lines.append(f"  {r['manoeuvre']:<24} {r['sensor']:<8} {at}")
    lines.append("feel against the true rack torque, RMS % (tdpa, firm sine): delay  plain  predictive")
    for r in p["feel_per_delay"]:
        lines.append(f"  {r['delay_ms']:>5} ms  {r['plain_feel_rms_pct']:6.1f}  {r['predictive_feel_rms_pct']:6.1f}")
    lines.append("z-width, the stiffest end stop without chatter (Nm/rad): delay  none  tdpa")
    for r in p["z_width"]:
        lines.append(f"  {r['delay_ms']:>5} ms  {r['none_z_width_nm_rad']}  {r['tdpa_z_width_nm_rad']}")
    lines.append("wave impedance b: worst fidelity %, return overshoot deg and settle s to 150 ms")
    for r in p["wave_impedance"]:
        mark = " (default)" if r["default"] else ""
        lines.append(
            f"  b {r['wave_impedance_nms']:g}{mark}: {r['fidelity_worst_pct']:.2f} %, "
            f"{r['return_overshoot_worst_deg']:.2f} deg, {r['return_settle_worst_s']:.2f} s"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="exact state and constant delays only")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    figures, targets = measure(args.quick)
    emit(json_ready(figures) if args.json else figures, args.json, text)
    return publish("bilateral", TITLE, figures, targets, argv)


if __name__ == "__main__":
    sys.exit(main())
