"""One bilateral run offline: its parts as data, the arrays the compiled loop takes, the result it records.

``BilateralSetup`` holds every choice of a run (the hand-wheel device, the driver's intention and grips, the
feel, the passivity layer, the road, the law, the sensor, the four lines' delays); ``simulate_bilateral`` builds
the cores' kernel records from it, runs ``sim.bilateral_loop.run_bilateral`` and returns a
``BilateralResult``: the recorded arrays (``sim.bilateral_loop.Recorded``) and how the run ended. The lines:

  reference  hand-wheel -> vehicle side (the forward path of the teleoperation link)
  feedback   vehicle side -> hand-wheel (its backward path)
  command    controller -> wheel, sensor  wheel -> controller (inside the vehicle, as in ``sim.closed_loop``)

The laws are those with a kernel of ``controller_node.laws.dispatch.law_step`` (every registered law but the
predictor, whose own kernel keeps the wheel's sample records: with delays inside the vehicle use
``sim.closed_loop``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from controller_node.estimation.estimator import EstimatorParams, VelocityEstimator
from controller_node.estimation.rack_stiffness import STIFFNESS_SLOTS, StiffnessParams
from controller_node.estimation.rack_torque import OBSERVER_SLOTS, RackObserverParams
from controller_node.laws.dispatch import PREDICTOR_LAW_ID
from controller_node.reference_preview import PreviewParams
from controller_node.registry import make_controller
from controller_node.road_port import new_vehicle_port
from foundation.delay import delays_at, parse_delay
from foundation.port_energy import PassivityMode, passivity_code
from foundation.wave_variables import WAVE_IMPEDANCE_NMS, WAVE_SMOOTHING_S
from handwheel_node.bilateral import new_operator_port
from handwheel_node.core import parse_profile
from handwheel_node.driver import DriverParams, grip_schedule
from handwheel_node.feel import FeelParams, feel_coefficients
from handwheel_node.wheel_model import HandwheelParams, handwheel_coefficients
from sim.bilateral_loop import (
    FB_COLUMNS,
    REF_COLUMNS,
    SENSE_COLUMNS,
    HandwheelArrays,
    Lines,
    LoopSettings,
    Recorded,
    VehicleArrays,
    run_bilateral,
)
from sim.compiled_loop import kalman_arrays, reference_arrays
from sim.network import new_line
from wheel_node.actuator import ActuatorLimits, limit_value
from wheel_node.plant import PlantParams, plant_coefficients
from wheel_node.road import RACK_FORCES, RoadParams, road_coefficients
from wheel_node.sensor import EncoderParams


@dataclass(frozen=True, slots=True)
class LinkDelays:
    """The four lines' delay specs (``foundation.delay_grammar``)."""

    reference: str = "none"
    feedback: str = "none"
    command: str = "none"
    sensor: str = "none"

    @classmethod
    def each_way(cls, spec: str) -> LinkDelays:
        """The teleoperation link delayed both ways by ``spec``, the vehicle's own lines not."""
        return cls(reference=spec, feedback=spec)


@dataclass(frozen=True, slots=True)
class BilateralSetup:
    duration_s: float = 20.0
    period_s: float = 1e-3  # Ts
    substeps: int = 4
    intention: str = "sine"  # the driver's profile (handwheel_node.core.parse_profile)
    intention_hold_s: float | None = None  # from then on the driver holds the wheel still (None: never)
    driver: DriverParams = field(default_factory=DriverParams)
    handwheel: HandwheelParams = field(default_factory=HandwheelParams)
    feel: FeelParams = field(default_factory=FeelParams)
    passivity: PassivityMode = "tdpa"
    wave_impedance_nms: float = WAVE_IMPEDANCE_NMS  # b of foundation.wave_variables
    wave_smoothing_s: float = WAVE_SMOOTHING_S  # tau_r of its eq. (W5)
    preview: PreviewParams = field(default_factory=PreviewParams)
    rack_force: str = "thesis"  # "thesis": eq. dyn's disturbance; "single-track": wheel_node.road
    road: RoadParams = field(default_factory=RoadParams)
    stribeck: str = "as_written"  # the plant's friction form (and the rack observer's model of it)
    controller: str = "adaptive"
    gains: dict[str, float | bool | str] = field(default_factory=dict)
    actuator: ActuatorLimits = field(default_factory=ActuatorLimits)
    encoder: bool = False  # False: exact state feedback
    seed: int = 0  # the encoder's noise and the jitter draws
    delays: LinkDelays = field(default_factory=LinkDelays)
    ordered_network: bool = False
    initial_angle_rad: float = 0.0  # the hand-wheel's and the road wheel's at t = 0
    observer: RackObserverParams | None = None  # None: the defaults with the plant's friction form
    stiffness: StiffnessParams = field(default_factory=StiffnessParams)
    divergence_rad_s: float = 1e4

    def __post_init__(self) -> None:
        if self.rack_force not in RACK_FORCES:
            raise ValueError(f"rack force must be one of {', '.join(RACK_FORCES)}, got {self.rack_force!r}")
        passivity_code(self.passivity)
        if not self.wave_impedance_nms > 0.0:
            raise ValueError(f"the wave impedance must be positive, got {self.wave_impedance_nms}")
        if not (self.duration_s > 0.0 and self.period_s > 0.0 and self.substeps >= 1):
            raise ValueError("duration and period must be positive, substeps >= 1")
        if not math.isfinite(self.initial_angle_rad):
            raise ValueError("the initial angle must be finite")

    @property
    def ticks(self) -> int:
        return round(self.duration_s / self.period_s)

    def rack_observer(self) -> RackObserverParams:
        if self.observer is not None:
            return self.observer
        return RackObserverParams(signed_stribeck=self.stribeck == "signed")


@dataclass(frozen=True)
class BilateralResult:
    setup: BilateralSetup
    recorded: Recorded  # arrays of the ticks run
    diverged_at_s: float | None

    @property
    def diverged(self) -> bool:
        return self.diverged_at_s is not None


def simulate_bilateral(setup: BilateralSetup) -> BilateralResult:
    """Run ``setup`` compiled (``sim.bilateral_loop``)."""
    n, ts = setup.ticks, setup.period_s
    times = np.arange(n) * ts
    law = make_controller(setup.controller, setup.gains, torque_limit_nm=setup.actuator.torque_limit_nm)
    if not law.compiled or law.law_id == PREDICTOR_LAW_ID:
        raise ValueError(f"the bilateral loop runs the laws of law_step; {setup.controller!r} is not one of them")
    intention = reference_arrays(parse_profile(setup.intention), times)[:2].copy()
    if setup.intention_hold_s is not None:  # held still at the angle intended then
        held = times >= setup.intention_hold_s
        if held.any():
            first = int(np.argmax(held))
            intention[0, held], intention[1, held] = intention[0, first], 0.0
    hand = HandwheelArrays(
        model=handwheel_coefficients(setup.handwheel),
        feel=feel_coefficients(setup.feel),
        intention=intention,
        grips=grip_schedule(setup.driver, times),
        state=np.array([setup.initial_angle_rad, 0.0, 0.0]),
        port=new_operator_port(),
    )
    plant = PlantParams(stribeck=setup.stribeck)  # type: ignore[arg-type]
    encoder = EncoderParams(seed=setup.seed)
    noise = np.random.default_rng(encoder.seed).standard_normal(n) if setup.encoder else np.zeros(1)
    vehicle = VehicleArrays(
        plant=plant_coefficients(plant),
        road=road_coefficients(setup.road),
        road_enabled=setup.rack_force == "single-track",
        state=np.array([setup.initial_angle_rad, 0.0, 0.0, 0.0, 0.0]),
        torque_limit_nm=limit_value(setup.actuator.torque_limit_nm),
        rate_limit_nm_s=limit_value(setup.actuator.rate_limit_nm_s),
        encoder=setup.encoder,
        noise=noise,
        noise_std_rad=encoder.noise_std_rad,
        resolution_rad=encoder.resolution_rad,
        law_id=int(law.law_id),
        law_params=law.vector,
        law_state=law.state,
        law_torque_limit_nm=float(law.torque_limit),
        observer_params=setup.rack_observer().vector(),
        observer_state=np.zeros(OBSERVER_SLOTS),
        stiffness_params=setup.stiffness.vector(),
        stiffness_state=np.zeros(STIFFNESS_SLOTS),
        port=new_vehicle_port(),
    )
    estimator = VelocityEstimator(EstimatorParams()) if setup.encoder else None
    d, seed = setup.delays, setup.seed
    specs = ((d.reference, seed + 2), (d.feedback, seed + 3), (d.command, seed), (d.sensor, seed + 1))
    lines = Lines(
        setup.ordered_network,
        *(new_line(n + 1) for _ in specs),
        *(delays_at(parse_delay(spec, seed=line_seed), times) for spec, line_seed in specs),
        *(np.zeros((n, columns)) for columns in (REF_COLUMNS, FB_COLUMNS, SENSE_COLUMNS)),
    )
    recorded = Recorded(*(np.full(n, np.nan) for _ in Recorded._fields))
    settings = LoopSettings(
        ticks=n,
        start_s=0.0,
        period_s=ts,
        substeps=setup.substeps,
        divergence_rad_s=setup.divergence_rad_s,
        passivity=passivity_code(setup.passivity),
        wave_impedance=setup.wave_impedance_nms,
        wave_smoothing_s=setup.wave_smoothing_s,
        preview_cap_s=setup.preview.horizon_cap_s,
    )
    done, diverged = run_bilateral(settings, hand, vehicle, kalman_arrays(estimator, ts), lines, recorded)
    trimmed = Recorded(*(values[:done] for values in recorded))
    return BilateralResult(setup, trimmed, float(done * ts) if diverged else None)


def warm_bilateral() -> None:
    """Compile (or load) the bilateral loop's kernel."""
    simulate_bilateral(BilateralSetup(duration_s=0.002))
