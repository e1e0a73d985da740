"""The simulated actuator and encoder: the SBW plant integrated in this process (``wheel_node.actuation``).

Between two calls the plant is integrated in RK4 sub-steps of at most ``max_substep_s`` under
the command in force: engaged, the governor's torque (``wheel_node.limiter``, at each
sub-step's angle and velocity, as a motor controller reads its rotor sensor); in the safe
state, the active short circuit of the motor, a pure damping torque tau = -c th'. Either goes
through the actuator's torque and slew limits (``wheel_node.actuator``). The encoder
(``wheel_node.sensor``) reads the true angle.

The rack force (``--rack-force``): the thesis's time-varying disturbance of eq. ``dyn`` (the default,
``SbwPlant``), or the single-track road model (``wheel_node.road.RoadPlant``, the RK4 of (th, th', v_y, r)
at the same sub-steps) at a speed set at runtime (``set_speed``). Either is the plant whose ``step`` the
sub-steps call, so the default's loop is exactly the thesis plant's.
"""

from __future__ import annotations

import argparse
import math
import threading
from dataclasses import dataclass

from wheel_node.actuator import Actuator, ActuatorLimits
from wheel_node.core import WheelCore, WheelParams
from wheel_node.limiter import TravelLimiter, TravelLimits
from wheel_node.plant import EndStop, PlantParams, PlantState, SbwPlant
from wheel_node.plant import warm as warm_plant
from wheel_node.road import RACK_FORCES, RoadModel, RoadParams, RoadPlant
from wheel_node.sensor import Encoder, EncoderParams


@dataclass(frozen=True, slots=True)
class SimulationParams:
    max_substep_s: float = 2.5e-4
    safe_damping_nms: float = 5.0  # active short circuit: tau = -c th'

    def __post_init__(self) -> None:
        for name in ("max_substep_s", "safe_damping_nms"):
            if not 0.0 < getattr(self, name) < math.inf:
                raise ValueError(f"wheel: {name} must be positive and finite, got {getattr(self, name)}")


class SimulatedActuation:
    """Plant, actuator and encoder in this process; never faults, always ready."""

    def __init__(
        self,
        plant: SbwPlant | None = None,
        actuator: Actuator | None = None,
        encoder: Encoder | None = None,
        params: SimulationParams | None = None,
    ) -> None:
        self.plant = plant or SbwPlant()
        self.actuator = actuator or Actuator()
        self.encoder = encoder or Encoder()
        self.params = params or SimulationParams()
        self.time_s = 0.0

    def set_speed(self, speed_kmh: float) -> float:
        """The road model's speed from now on (``RoadModel.set_speed``); ValueError without the road model."""
        if not isinstance(self.plant, RoadPlant):
            raise ValueError("the wheel runs the thesis's rack force: it has no speed")
        return self.plant.road.set_speed(speed_kmh)

    def road_metrics(self) -> dict[str, float]:
        """The road model's speed, lateral acceleration a_y and torque at the pinion now (none without it)."""
        if not isinstance(self.plant, RoadPlant):
            return {}
        road, angle = self.plant.road, self.plant.angle
        return {
            "road.speed_kmh": road.params.speed_kmh,
            "road.lateral_acceleration_m_s2": road.lateral_acceleration(angle),
            "road.rack_torque_nm": road.road_torque(angle),
        }

    @property
    def angle_rad(self) -> float:
        return self.plant.angle

    @property
    def velocity_rad_s(self) -> float:
        return self.plant.velocity

    @property
    def torque_nm(self) -> float:
        return self.actuator.torque

    @property
    def torque_limit_nm(self) -> float | None:
        return self.actuator.limits.torque_limit_nm

    def read_angle(self) -> float:
        return self.encoder.read(self.plant.angle)

    def advance(self, seconds: float, torque_nm: float | None, limiter: TravelLimiter | None) -> int:
        remaining, max_step, limited = seconds, self.params.max_substep_s, 0
        while remaining > 1e-12:
            h = min(max_step, remaining)
            if torque_nm is None:  # the safe state: the active short circuit
                command = -self.params.safe_damping_nms * self.plant.velocity
            elif limiter is not None:
                command = limiter.apply(torque_nm, self.plant.angle, self.plant.velocity)
                limited += limiter.active
            else:
                command = torque_nm
            torque = self.actuator.apply(command, h)
            self.plant.step(self.time_s, torque, h)
            self.time_s += h
            remaining -= h
        return limited

    def command(self, torque_nm: float | None, limiter: TravelLimiter | None) -> int:
        return 0  # integrated from now on under the new command: nothing to send

    def ready(self) -> bool:
        return True

    def fault(self, now_ns: int) -> None:
        return None

    def rearm(self, now_ns: int) -> None:
        return None


def warm_kernels() -> None:
    """Compile or load the plant, actuator and encoder kernels (the adapter calls it before its loop)."""
    warm_plant()
    Actuator(ActuatorLimits.realistic()).apply(1.0, 1e-3)
    Encoder().read(0.0)
    road = SimulatedActuation(RoadPlant(RoadModel()))
    road.advance(1e-3, 1.0, None)
    road.road_metrics()


def simulated_core(
    plant: SbwPlant | None = None,
    actuator: Actuator | None = None,
    encoder: Encoder | None = None,
    params: WheelParams | None = None,
    simulation: SimulationParams | None = None,
) -> WheelCore:
    """A wheel core in front of the simulated plant, actuator and encoder (each its default unless given)."""
    return WheelCore(SimulatedActuation(plant, actuator, encoder, simulation), params)


def actuation_from_args(
    args: argparse.Namespace, travel: TravelLimits | None, counts_per_rev: int | None = None
) -> SimulatedActuation:
    """The plant, actuator and encoder of the command line's plant flags (``sbw wheel``, ``sbw drive-sim``);
    ``counts_per_rev`` for an encoder other than the default's. ValueError on an angle limit beyond the end stop."""
    limits = ActuatorLimits.realistic() if args.torque_limit is None else ActuatorLimits(args.torque_limit, None)
    if args.no_actuator_limits:
        limits = ActuatorLimits()
    params = PlantParams(stribeck=args.stribeck, end_stop=None if args.no_end_stops else EndStop())
    road = road_from_args(args)
    initial = PlantState(args.initial_angle, 0.0)
    plant = SbwPlant(params, initial) if road is None else RoadPlant(road, params, initial)
    if travel is not None and travel.angle_limit_rad >= plant.end_stop_rad:
        raise ValueError(
            f"--angle-limit {travel.angle_limit_rad} rad must be short of the end stop at {plant.end_stop_rad:.3f} rad"
        )
    encoder = EncoderParams(seed=args.seed) if counts_per_rev is None else EncoderParams(counts_per_rev, seed=args.seed)
    return SimulatedActuation(plant, Actuator(limits), Encoder(encoder))


def road_from_args(args: argparse.Namespace) -> RoadModel | None:
    """The road model of ``--rack-force single-track`` at ``--speed`` km/h (None: the thesis's rack force, and
    for a command without the flags); ValueError on a speed the model refuses."""
    rack_force = getattr(args, "rack_force", "thesis")
    if rack_force not in RACK_FORCES:
        raise ValueError(f"--rack-force must be one of {', '.join(RACK_FORCES)}, got {rack_force!r}")
    if rack_force == "thesis":
        return None
    speed = getattr(args, "speed", None)
    return RoadModel(RoadParams() if speed is None else RoadParams(speed_kmh=speed))


class SimulatedLink:
    """The plant in this process: a sample at every tick, nothing to send or receive."""

    def __init__(self, actuation: SimulatedActuation) -> None:
        self.actuation = actuation
        self._due: int | None = None

    def prepare(self) -> None:
        warm_kernels()  # compiled (or loaded from the disk cache) before the loop: never inside it

    def start(self, wake: threading.Event, timeout_s: float) -> None:
        return None

    def tick(self, now_ns: int) -> None:
        self._due = now_ns

    def poll(self, now_ns: int) -> int | None:
        due, self._due = self._due, None
        return due

    def transmit(self, now_ns: int) -> None:
        return None

    def deadline_ns(self) -> None:
        return None

    def metrics(self) -> dict[str, float]:
        return self.actuation.road_metrics()

    def all_counters(self) -> dict[str, float]:
        return {}

    def detail(self) -> str:
        return ""

    def close(self) -> None:
        return None
