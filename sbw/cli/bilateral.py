"""``sbw sim run --handwheel bilateral``: one offline run of the bilateral loop, its verdict as JSON keys.

The hand-wheel model held by the driver model (``--driver``, ``--grip-change``, ``--intention``), the feel
through the passivity layer (``--passivity``), the vehicle side tracking the hand-wheel's measured angle; the
teleoperation link's two paths delayed by ``--reference-delay`` and ``--feedback-delay``, the vehicle's own
(``--delay``, ``--sensor-delay``) as in the reference mode. The keys a script reads: ``stable``,
``fidelity_rms_pct``, ``feel_rms_pct``, ``energy_min_j``, ``rms_error_deg``, ``return_overshoot_deg``,
``return_settle_s`` (``sim.bilateral_metrics``).
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from foundation.delay_grammar import DELAY_HELP

HANDWHEEL_MODES = ("reference", "bilateral")
# The choices of the modules that define them, written out so that building the parser loads no numba kernel
# (``sbw --help`` stays fast, a wheel in front of a drive loads no simulation); tests/test_cli_sim.py holds
# each equal to its module's.
PASSIVITY_MODES = ("none", "tdpa", "wave")  # foundation.port_energy
GRIP_NAMES = ("hands-off", "light", "firm")  # handwheel_node.driver
FEEL_KINDS = ("plain", "predictive")  # handwheel_node.feel
DEVICES = ("production", "g923")  # handwheel_node.wheel_model
RACK_FORCES = ("thesis", "single-track")  # wheel_node.road


def add_handwheel_mode(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--handwheel",
        choices=HANDWHEEL_MODES,
        default="reference",
        help="reference: the profile is the reference, no feedback (default); bilateral: the hand-wheel model, "
        "held by the driver model, with the feel through the passivity layer",
    )


def add_operator_arguments(g: argparse._ArgumentGroup) -> None:
    """The hand-wheel side's options: the passivity layer, the driver, the feel, the device."""
    g.add_argument("--passivity", choices=PASSIVITY_MODES, default="tdpa", help="passivity layer (default tdpa)")
    g.add_argument("--driver", choices=GRIP_NAMES, default="firm", help="the driver's grip at the start")
    g.add_argument("--grip-change", action="append", default=[], metavar="T:GRIP", help="the grip becomes GRIP at T s")
    g.add_argument("--feel", choices=FEEL_KINDS, default="plain", help="plain or predictive feel (default plain)")
    g.add_argument("--feel-gain", type=float, default=None, help="g, the rack torque's scale in the feel")
    g.add_argument("--device", choices=DEVICES, default="production", help="the hand-wheel (motor limit)")


def add_rack_force_arguments(g: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """The plant's load: the thesis's disturbance or the single-track road model at a speed."""
    g.add_argument(
        "--rack-force",
        choices=RACK_FORCES,
        default="thesis",
        help="the plant's load: thesis (eq. dyn's disturbance, default) or single-track (the road model at --speed)",
    )
    g.add_argument("--speed", type=float, default=None, help="the road model's speed in km/h (default 30)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The bilateral options of ``sbw sim run`` (ignored by ``--handwheel reference``)."""

    add_handwheel_mode(p)
    g = p.add_argument_group("bilateral (with --handwheel bilateral)")
    add_operator_arguments(g)
    g.add_argument(
        "--intention", default=None, help="the driver's intended angle, a hand-wheel profile (default sine:A:W)"
    )
    g.add_argument("--intention-hold", type=float, default=None, metavar="S", help="hold the wheel still from S s")
    add_rack_force_arguments(g)
    g.add_argument("--reference-delay", default="none", help=f"hand-wheel -> vehicle {DELAY_HELP}")
    g.add_argument("--feedback-delay", default="none", help="vehicle -> hand-wheel delay profile (same forms)")
    g.add_argument("--wave-impedance", type=float, default=None, help="b of the wave variables, Nm s/rad")
    g.add_argument("--initial-angle", type=float, default=0.0, help="the hand-wheel's and road wheel's angle, rad")


def setup_from(args: argparse.Namespace) -> Any:
    """The ``BilateralSetup`` of the command line (ValueError with a one-line reason)."""
    from dataclasses import replace

    from controller_node.registry import parse_gains
    from handwheel_node.driver import DriverParams, parse_grip_changes
    from handwheel_node.feel import FeelParams
    from handwheel_node.wheel_model import DEVICES
    from sim.bilateral import BilateralSetup, LinkDelays
    from wheel_node.actuator import ActuatorLimits
    from wheel_node.road import RoadParams

    if args.controller == "predictor":
        raise ValueError("--handwheel bilateral runs the laws without their own delay kernel: not the predictor")
    feel = FeelParams(kind=args.feel)
    if args.feel_gain is not None:
        feel = replace(feel, gain=args.feel_gain)
    setup = BilateralSetup(
        duration_s=args.duration,
        period_s=args.dt,
        substeps=args.substeps,
        intention=args.intention or f"sine:{args.amplitude!r}:{args.omega!r}",
        intention_hold_s=args.intention_hold,
        driver=DriverParams(args.driver, parse_grip_changes(args.grip_change)),
        handwheel=DEVICES[args.device],
        feel=feel,
        passivity=args.passivity,
        rack_force=args.rack_force,
        road=RoadParams() if args.speed is None else RoadParams(speed_kmh=args.speed),
        stribeck=args.stribeck,
        controller=args.controller,
        gains=parse_gains(args.gain),
        actuator=ActuatorLimits(args.torque_limit, args.rate_limit),
        encoder=args.sensor == "encoder",
        seed=args.seed,
        delays=LinkDelays(args.reference_delay, args.feedback_delay, args.delay, args.sensor_delay),
        ordered_network=args.channel == "ordered",
        initial_angle_rad=args.initial_angle,
    )
    if args.wave_impedance is not None:
        setup = replace(setup, wave_impedance_nms=args.wave_impedance)
    return setup


def run_bilateral(args: argparse.Namespace) -> dict[str, Any]:
    """The JSON payload of one bilateral run."""
    from sim.bilateral import simulate_bilateral
    from sim.bilateral_metrics import bilateral_metrics

    setup = setup_from(args)
    result = simulate_bilateral(setup)
    metrics = bilateral_metrics(result).as_dict()
    return finite(
        {
            "handwheel": "bilateral",
            "passivity": setup.passivity,
            "driver": args.driver,
            "controller": args.controller,
            **metrics,
            "diverged_at_s": result.diverged_at_s,
            "conditions": {
                "intention": setup.intention,
                "grip_changes": list(args.grip_change),
                "feel": setup.feel.kind,
                "feel_gain": setup.feel.gain,
                "rack_force": setup.rack_force,
                "speed_kmh": setup.road.speed_kmh,
                "duration_s": setup.duration_s,
                "reference_delay": setup.delays.reference,
                "feedback_delay": setup.delays.feedback,
                "delay": setup.delays.command,
                "sensor_delay": setup.delays.sensor,
                "sensor": args.sensor,
                "device": args.device,
            },
        }
    )


def live_bilateral(args: argparse.Namespace, snap: Any) -> dict[str, Any]:
    """``sbw demo --handwheel bilateral --json``'s ``bilateral`` object: ``run_bilateral``'s metrics on what the
    observer saw (``sim.bilateral_live``), with the record's periods and time span."""
    from handwheel_node.operator_loop import operator_params
    from sim.bilateral import BilateralSetup
    from sim.bilateral_live import live_result
    from sim.bilateral_metrics import bilateral_metrics

    operator = operator_params(args)
    setup = BilateralSetup(
        duration_s=args.duration,
        period_s=1.0 / args.rate,
        driver=operator.driver,
        handwheel=operator.handwheel,
        feel=operator.feel,
        passivity=operator.passivity,
        rack_force=args.rack_force,
        controller=args.controller,
        initial_angle_rad=args.initial_angle,
    )
    try:
        metrics: dict[str, Any] = bilateral_metrics(live_result(setup, snap.handwheel, snap.telemetry)).as_dict()
    except ValueError as exc:
        metrics = {"stable": False, "unstable_reason": f"no bilateral record: {exc}"}
    periods = [t for w in snap.handwheel for t in w.time_s]
    span = {"periods": len(periods), "span_s": max(periods) - min(periods) if periods else 0.0}
    conditions = {"passivity": args.passivity, "driver": args.driver, "rack_force": args.rack_force}
    return finite({"handwheel": "bilateral", **conditions, **metrics, **span})


def text(p: dict[str, Any]) -> str:
    def number(key: str, unit: str) -> str:
        value = p.get(key)
        return "-" if value is None else f"{value:.3g} {unit}"

    verdict = "stable" if p["stable"] else f"UNSTABLE ({p['unstable_reason']})"
    return (
        f"bilateral, {p['passivity']}, {p['driver']} grip: {verdict}; road wheel vs hand-wheel "
        f"{number('rms_error_deg', 'deg')} RMS; fidelity {number('fidelity_rms_pct', '%')}, feel "
        f"{number('feel_rms_pct', '%')}; road port energy min {number('energy_min_j', 'J')}; return "
        f"{number('return_overshoot_deg', 'deg')} overshoot, settled in {number('return_settle_s', 's')}"
    )


def finite(value: Any) -> Any:
    """``value`` with every non-finite float as None (JSON has no NaN)."""
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
