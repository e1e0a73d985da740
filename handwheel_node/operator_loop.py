"""The bilateral hand-wheel in real time: the offline loop's hand-wheel side, one loop period at a time.

No clock, no I/O: the adapter (``handwheel_node.bilateral_node``) passes the node's time t, the period's
length dt and the newest feedback. Each period, in the order of ``sim.bilateral_loop``'s step 1 and 3:

1. the feel from the newest feedback (``handwheel_node.bilateral.operator_feel``: eq. F1-F6 through the
   passivity layer, T1-T3, the ports' energies E0-E2), or before any feedback the shaping alone (d_hat = 0,
   k_hat = 0, the road wheel taken where the hand-wheel is, no credit);
2. what goes out: the hand-wheel's measured state (th_h, th_h', th_h''), the reference the vehicle side
   tracks, and the port (the echo of the feedback's stamp and how long it was held, eq. A1; the feel gain);
3. the hand-wheel model over the period (eq. H1-H2 of ``handwheel_node.wheel_model``, RK4 in ``substeps``)
   with the driver's arms (eq. D1 of ``handwheel_node.driver``) about the intention, the node's profile
   (``handwheel_node.core.HandwheelCore``) sampled at t.

The grip follows ``DriverParams`` (its scheduled changes) and, at runtime, each ``set_feel``: a change of
grip at t is eq. (D2) from the grip held then. The passivity layer is ``none``, ``tdpa`` or ``wave``; with
``wave`` the feel is the wave channel's effort (eq. W2 of ``foundation.wave_variables``, its impedance b and
smoothing tau_r those of the offline loop), the backward wave rebuilt from the feedback's integral and energy,
and the forward wave's integral and energy go out in the port (``forward_wave``). A run switches between
``none`` and ``tdpa`` at runtime, never into or out of ``wave``: the wave channel's integrals and the vehicle's
origin of eq. (W4) hold from the start of the run, and a channel joined midway would move the road wheel by
what the integrals left out.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field, replace
from typing import NamedTuple

from foundation.jit import njit
from foundation.port_energy import DISSIPATED, PORT_SLOTS, PassivityMode, passivity_code, port_energy
from foundation.wave_variables import ENERGY, INTEGRAL, WAVE_IMPEDANCE_NMS
from handwheel_node.bilateral import ROAD_PORT, STOP_PORT, WAVE_TX, new_operator_port, operator_feel
from handwheel_node.core import HandwheelCore
from handwheel_node.driver import Arms, DriverParams, GripChange, arm_torque, arms, grip, grip_at, parse_grip_changes
from handwheel_node.feel import FeelParams, feel_coefficients
from handwheel_node.wheel_model import (
    DEVICES,
    HandwheelLike,
    HandwheelParams,
    handwheel_acceleration,
    handwheel_coefficients,
    handwheel_rk4_step,
)


def runtime_passivity(current: PassivityMode, mode: str) -> PassivityMode:
    """``mode`` if a run with ``current`` may switch to it now (module docstring); ValueError otherwise."""
    passivity_code(mode)
    if (mode == "wave") != (current == "wave"):
        raise ValueError(f"passivity {current} cannot become {mode} at runtime: the wave channel runs from the start")
    return mode  # type: ignore[return-value]


class Feedback(NamedTuple):
    """The newest feedback as the feel law reads it (``foundation.messages.RoadFeedback``'s values)."""

    estimate_nm: float  # d_hat
    stiffness_nm_rad: float  # k_hat
    wheel_angle_rad: float  # th_w of its sample
    credit_j: float  # S
    vehicle_energy_j: float
    wave_energy_j: float = 0.0  # int w_v^2 / 2 dt of the backward wave (passivity wave: eq. W6)


class OperatorSample(NamedTuple):
    """One period at t: what goes out, and what the period's record holds (``BilateralTelemetry``)."""

    t: float
    angle: float  # th_h: the reference
    velocity: float
    acceleration: float
    intended_angle: float
    intended_velocity: float
    driver_torque_nm: float
    motor_torque_nm: float
    felt_road_nm: float  # the road part the motor rendered
    sent_estimate_nm: float  # g d_hat of the feedback in use (NaN before any)
    road_energy_j: float  # the road port's W plus the credit received
    road_dissipated_j: float
    stop_energy_j: float
    stop_dissipated_j: float
    vehicle_energy_j: float


@dataclass(frozen=True, slots=True)
class OperatorParams:
    handwheel: HandwheelParams = field(default_factory=HandwheelParams)
    feel: FeelParams = field(default_factory=FeelParams)
    driver: DriverParams = field(default_factory=DriverParams)
    passivity: PassivityMode = "tdpa"
    wave_impedance_nms: float = WAVE_IMPEDANCE_NMS  # b
    substeps: int = 4
    max_dt_s: float = 0.01  # a longer period (a stalled node) is integrated as this long
    initial_angle_rad: float = 0.0

    def __post_init__(self) -> None:
        passivity_code(self.passivity)
        if self.substeps < 1 or not self.max_dt_s > 0.0:
            raise ValueError("operator loop: substeps >= 1 and max_dt_s > 0")
        if not self.wave_impedance_nms > 0.0:
            raise ValueError("operator loop: the wave impedance must be positive")


def operator_params(args: argparse.Namespace) -> OperatorParams:
    """The loop of a command line (``sbw handwheel --handwheel bilateral``'s flags); ValueError on a bad value."""
    feel = FeelParams(kind=args.feel) if args.feel_gain is None else FeelParams(kind=args.feel, gain=args.feel_gain)
    return OperatorParams(
        handwheel=DEVICES[args.device],
        feel=feel,
        driver=DriverParams(args.driver, parse_grip_changes(args.grip_change)),
        passivity=args.passivity,
        initial_angle_rad=args.initial_angle,
    )


class OperatorLoop:
    """The hand-wheel model held by the driver model, its motor rendering the feel (module docstring)."""

    def __init__(self, intention: HandwheelCore, params: OperatorParams | None = None) -> None:
        self.intention = intention
        self.params = params or OperatorParams()
        self.driver = self.params.driver
        self.passivity: PassivityMode = self.params.passivity
        self.feel = self.params.feel
        self._feel = feel_coefficients(self.feel)
        self._hw = handwheel_coefficients(self.params.handwheel)
        self._port = new_operator_port()
        self._forward_wave = (0.0, 0.0)
        self.angle, self.velocity, self.acceleration = self.params.initial_angle_rad, 0.0, 0.0

    @property
    def grip_name(self) -> str:
        """The grip the driver holds or moves to now."""
        return self.driver.changes[-1].grip if self.driver.changes else self.driver.initial

    @property
    def forward_wave(self) -> tuple[float, float]:
        """(int u_h dt, int u_h^2 / 2 dt) up to the last period's start, the instant of the angle it went out with:
        what the port message carries (zero unless ``wave``), so the vehicle joins the channel at that angle."""
        return self._forward_wave

    def set_feel(self, grip_name: str, passivity: str, feel_gain: float, t: float) -> None:
        """A runtime setting at t; ValueError (nothing changes) for an unknown grip or layer or a bad gain."""
        grip(grip_name)
        mode = runtime_passivity(self.passivity, passivity)
        feel = replace(self.feel, gain=feel_gain)
        if grip_name != self.grip_name:
            kept = tuple(c for c in self.driver.changes if c.at_s <= t)
            self.driver = replace(self.driver, changes=(*kept, GripChange(t, grip_name)))
        self.passivity, self.feel, self._feel = mode, feel, feel_coefficients(feel)

    def step(self, t: float, dt: float, feedback: Feedback | None) -> OperatorSample:
        """Steps 1-3 for the period from t, dt long (clamped to ``max_dt_s``)."""
        dt = min(max(dt, 0.0), self.params.max_dt_s)
        target = self.intention.sample(t)
        held = arms(grip_at(self.driver, t), target.angle, target.velocity)
        th, w = self.angle, self.velocity
        fb = Feedback(0.0, 0.0, th, 0.0, math.nan) if feedback is None else feedback  # before any: no road
        port, hw, params = self._port, self._hw, self.params
        self._forward_wave = float(port[WAVE_TX + INTEGRAL]), float(port[WAVE_TX + ENERGY])
        motor, felt = operator_feel(
            port, passivity_code(self.passivity), params.wave_impedance_nms, self._feel, hw.motor_torque_limit_nm,
            th, w, fb.estimate_nm, fb.stiffness_nm_rad, fb.wheel_angle_rad, fb.credit_j, fb.wave_energy_j, dt,
        )  # fmt: skip
        road, stop = port[ROAD_PORT : ROAD_PORT + PORT_SLOTS], port[STOP_PORT : STOP_PORT + PORT_SLOTS]
        sample = OperatorSample(
            t=t,
            angle=th,
            velocity=w,
            acceleration=self.acceleration,
            intended_angle=target.angle,
            intended_velocity=target.velocity,
            driver_torque_nm=float(arm_torque(held, th, w)),
            motor_torque_nm=float(motor),
            felt_road_nm=float(felt),
            sent_estimate_nm=math.nan if feedback is None else self.feel.gain * fb.estimate_nm,
            road_energy_j=float(port_energy(road)) + fb.credit_j,
            road_dissipated_j=float(road[DISSIPATED]),
            stop_energy_j=float(port_energy(stop)),
            stop_dissipated_j=float(stop[DISSIPATED]),
            vehicle_energy_j=fb.vehicle_energy_j,
        )
        self.angle, self.velocity, self.acceleration = handwheel_period(
            hw, held, th, w, motor, dt, self.params.substeps
        )
        return sample


@njit
def handwheel_period(
    hw: HandwheelLike, held: Arms, angle: float, velocity: float, motor_nm: float, dt: float, substeps: int
) -> tuple[float, float, float]:
    """(th_h, th_h', th_h'') after dt: eq. (H1) in ``substeps`` RK4 steps, the motor's torque and the arms held."""
    h = dt / substeps
    for _ in range(substeps if dt > 0.0 else 0):
        angle, velocity = handwheel_rk4_step(hw, held, angle, velocity, motor_nm, h)
    return angle, velocity, handwheel_acceleration(hw, held, angle, velocity, motor_nm)


def warm_operator(params: OperatorParams) -> None:
    """Compile (or load) the kernels ``OperatorLoop.step`` calls, on a loop thrown away: before the real one."""
    loop = OperatorLoop(HandwheelCore("hold"), params)
    loop.step(0.0, 1e-3, None)
    loop.step(1e-3, 1e-3, Feedback(0.0, 0.0, 0.0, 0.0, 0.0))
