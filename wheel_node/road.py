"""The rack force from the road: a single-track vehicle at a constant speed on brush-model tyres.

Beside eq. ``dyn``'s time-varying disturbance (the thesis's, the default, ``wheel_node.plant``), this option
makes the load on the pinion follow the vehicle's state, so that a road feel can be about it: it stiffens with
speed and lightens at the limit of grip. With it the plant is

    J th'' + B th' + F(th') + d_road(v_y, r, th) = tau (+ tau_stop)                     eq. dyn, road option

State     th, th'  pinion angle and velocity (the plant's)                rad, rad/s
          v_y      lateral velocity of the centre of gravity               m/s
          r        yaw rate                                                rad/s
Input     tau      actuator torque at the pinion                           Nm
Params    v the speed (constant), delta = th / N_s the front road-wheel angle (N_s the steering ratio,
          ``console.bicycle``'s), the car and tyre values below

Single-track model (Riekert and Schunck 1940; Pacejka 2012, "Tyre and Vehicle Dynamics", 3rd ed., ch. 1), one
axle per track, constant speed:

    m (v_y' + v r) = F_yf cos(delta) + F_yr
    I_z r'         = a F_yf cos(delta) - b F_yr
    alpha_f = delta - atan((v_y + a r) / v),    alpha_r = -atan((v_y - b r) / v)
    a_y = v_y' + v r                                             (lateral acceleration, the weave test's)

Brush tyre with a parabolic pressure distribution (Fiala 1954; Pacejka 2012 sec. 3.2.2), per axle, with
theta = C_alpha / (3 mu F_z), sigma = tan(alpha) and s = theta |sigma| (s = 1: the whole contact slides):

    F_y = mu F_z (3 s - 3 s^2 + s^3) sgn(sigma),    M_z = -mu F_z a_c s (1 - s)^3 sgn(sigma)     (s < 1)
    F_y = mu F_z sgn(sigma),                        M_z = 0                                      (s >= 1)

so F_y = C_alpha sigma at small slip and saturates at mu F_z; the pneumatic trail t_p = -M_z / F_y =
(a_c / 3) (1 - s)^3 / (1 - s + s^2 / 3) falls from t_p0 = a_c / 3 to 0 as the contact slides: the aligning
torque rises with slip angle, peaks and vanishes at the limit of grip. The steering axis adds the caster's
mechanical trail t_m. The moment about the kingpins, -(t_p + t_m) F_yf = M_z - t_m F_yf, reaches the pinion
through the linkage by virtual work (tau_p dth = M d delta, delta = th / N_s):

    d_road = (t_m F_yf - M_z) / N_s                                                     Nm at the pinion

Values (``RoadParams``, chosen for a mid-size passenger car, not measured): m = 1500 kg, a = 1.2 m, b = 1.5 m
(the console's 2.7 m wheelbase), I_z = m a b (dynamic index 1), C_alpha = 100 kN/rad front and 120 kN/rad rear
per axle, mu = 1 (dry asphalt), a_c = 0.09 m (so t_p0 = 30 mm), t_m = 20 mm, N_s = 12 (the console's), the
static axle loads F_zf = m g b / L, F_zr = m g a / L. The speed defaults to the console's 30 km/h. Below
``MIN_SPEED_M_S`` the slip angles lose their meaning (no relaxation length here): the standstill rack force
(the tyre's scrub torque when parking) is not modelled.

Integration: classical RK4 of (th, th', v_y, r) under a held torque, at the plant's sub-step, with the plant's
own damping, friction and end-stop kernels (``wheel_node.plant``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from foundation.jit import named_tuple_view, njit
from wheel_node.plant import CoefficientsLike, PlantParams, PlantState, SbwPlant, as_coefficients, friction, stop_torque

GRAVITY_M_S2 = 9.81
MIN_SPEED_M_S = 1.0
RACK_FORCES = ("thesis", "single-track")  # the plant's load: eq. dyn's disturbance, or this road's


@dataclass(frozen=True, slots=True)
class RoadParams:
    """The car, its tyres and its speed (SI units but the speed, in km/h as the console shows it)."""

    speed_kmh: float = 30.0  # v: the console's default speed
    mass_kg: float = 1500.0  # m
    front_axle_m: float = 1.2  # a: centre of gravity to the front axle
    rear_axle_m: float = 1.5  # b: to the rear axle (a + b = the console's 2.7 m wheelbase)
    yaw_inertia_kgm2: float | None = None  # I_z; None: m a b (a dynamic index of 1)
    front_cornering_n_rad: float = 100e3  # C_alpha,f per axle
    rear_cornering_n_rad: float = 120e3  # C_alpha,r per axle
    friction_coefficient: float = 1.0  # mu: dry asphalt
    contact_half_length_m: float = 0.09  # a_c: t_p0 = a_c / 3
    mechanical_trail_m: float = 0.02  # t_m: the caster's trail
    steering_ratio: float = 12.0  # N_s: pinion (hand-wheel) angle : road-wheel angle, console.bicycle's

    def __post_init__(self) -> None:
        if not self.speed_kmh / 3.6 >= MIN_SPEED_M_S:
            raise ValueError(f"road: the speed must be at least {MIN_SPEED_M_S * 3.6:g} km/h, got {self.speed_kmh}")
        for name in (
            "mass_kg", "front_axle_m", "rear_axle_m", "front_cornering_n_rad", "rear_cornering_n_rad",
            "friction_coefficient", "contact_half_length_m", "steering_ratio",
        ):  # fmt: skip
            if not getattr(self, name) > 0.0:
                raise ValueError(f"road: {name} must be positive, got {getattr(self, name)}")
        if self.mechanical_trail_m < 0.0:
            raise ValueError(f"road: mechanical_trail_m must be >= 0, got {self.mechanical_trail_m}")
        if self.yaw_inertia_kgm2 is not None and not self.yaw_inertia_kgm2 > 0.0:
            raise ValueError(f"road: yaw_inertia_kgm2 must be positive, got {self.yaw_inertia_kgm2}")

    @property
    def speed_m_s(self) -> float:
        return self.speed_kmh / 3.6


class RoadCoefficients(NamedTuple):
    """The road model as its kernels read it (``road_coefficients(RoadParams)``)."""

    speed_m_s: float  # v
    inverse_mass: float  # 1/m
    inverse_yaw_inertia: float  # 1/I_z
    front_axle_m: float  # a
    rear_axle_m: float  # b
    front_cornering_n_rad: float  # C_alpha,f
    rear_cornering_n_rad: float  # C_alpha,r
    front_grip_n: float  # mu F_zf
    rear_grip_n: float  # mu F_zr
    contact_half_length_m: float  # a_c
    mechanical_trail_m: float  # t_m
    steering_ratio: float  # N_s


RoadLike = RoadCoefficients | np.ndarray
as_road = named_tuple_view(RoadCoefficients)


def road_coefficients(p: RoadParams) -> RoadCoefficients:
    wheelbase = p.front_axle_m + p.rear_axle_m
    weight = p.mass_kg * GRAVITY_M_S2
    yaw_inertia = p.yaw_inertia_kgm2 if p.yaw_inertia_kgm2 is not None else p.mass_kg * p.front_axle_m * p.rear_axle_m
    return RoadCoefficients(
        speed_m_s=p.speed_m_s,
        inverse_mass=1.0 / p.mass_kg,
        inverse_yaw_inertia=1.0 / yaw_inertia,
        front_axle_m=p.front_axle_m,
        rear_axle_m=p.rear_axle_m,
        front_cornering_n_rad=p.front_cornering_n_rad,
        rear_cornering_n_rad=p.rear_cornering_n_rad,
        front_grip_n=p.friction_coefficient * weight * p.rear_axle_m / wheelbase,
        rear_grip_n=p.friction_coefficient * weight * p.front_axle_m / wheelbase,
        contact_half_length_m=p.contact_half_length_m,
        mechanical_trail_m=p.mechanical_trail_m,
        steering_ratio=p.steering_ratio,
    )


@njit
def brush_tyre(slip_angle: float, cornering_n_rad: float, grip_n: float, half_length_m: float) -> tuple[float, float]:
    """(F_y in N, M_z in Nm) of the brush tyre at ``slip_angle`` (rad), grip = mu F_z."""
    sigma = math.tan(slip_angle)
    s = cornering_n_rad / (3.0 * grip_n) * abs(sigma)
    sign = 1.0 if sigma >= 0.0 else -1.0
    if s >= 1.0:
        return grip_n * sign, 0.0
    lateral = grip_n * (3.0 * s - 3.0 * s * s + s * s * s) * sign
    aligning = -grip_n * half_length_m * s * (1.0 - s) ** 3 * sign
    return lateral, aligning


@njit
def single_track(road: RoadLike, angle: float, lateral_velocity: float, yaw_rate: float) -> tuple[float, float, float]:
    """(v_y', r', d_road) at pinion angle ``angle``: the single-track model and the road torque at the pinion."""
    c = as_road(road)
    delta = angle / c.steering_ratio
    v = c.speed_m_s
    front_slip = delta - math.atan((lateral_velocity + c.front_axle_m * yaw_rate) / v)
    rear_slip = -math.atan((lateral_velocity - c.rear_axle_m * yaw_rate) / v)
    front, aligning = brush_tyre(front_slip, c.front_cornering_n_rad, c.front_grip_n, c.contact_half_length_m)
    rear, _ = brush_tyre(rear_slip, c.rear_cornering_n_rad, c.rear_grip_n, c.contact_half_length_m)
    front_x = front * math.cos(delta)
    lateral_velocity_dot = (front_x + rear) * c.inverse_mass - v * yaw_rate
    yaw_rate_dot = (c.front_axle_m * front_x - c.rear_axle_m * rear) * c.inverse_yaw_inertia
    road_torque = (c.mechanical_trail_m * front - aligning) / c.steering_ratio
    return lateral_velocity_dot, yaw_rate_dot, road_torque


@njit
def lateral_acceleration(road: RoadLike, angle: float, lateral_velocity: float, yaw_rate: float) -> float:
    """a_y = v_y' + v r in m/s^2."""
    lateral_velocity_dot, _, _ = single_track(road, angle, lateral_velocity, yaw_rate)
    return lateral_velocity_dot + as_road(road).speed_m_s * yaw_rate


@njit
def road_derivatives(
    plant: CoefficientsLike, road: RoadLike, th: float, w: float, vy: float, r: float, torque: float
) -> tuple[float, float, float, float]:
    """(th', th'', v_y', r') of eq. ``dyn`` with the road's torque in place of the thesis's disturbance."""
    c = as_coefficients(plant)
    vy_dot, r_dot, road_torque = single_track(road, th, vy, r)
    load = c.damping_nms * w + friction(c, w) + road_torque
    return w, (torque + stop_torque(c, th, w) - load) * c.inverse_inertia, vy_dot, r_dot


@njit
def road_rk4_step(
    plant: CoefficientsLike, road: RoadLike, th: float, w: float, vy: float, r: float, torque: float, dt: float
) -> tuple[float, float, float, float]:
    """(th, th', v_y, r) at t + dt under a held torque (classical RK4)."""
    h2 = 0.5 * dt
    k1 = road_derivatives(plant, road, th, w, vy, r, torque)
    k2 = road_derivatives(plant, road, th + h2 * k1[0], w + h2 * k1[1], vy + h2 * k1[2], r + h2 * k1[3], torque)
    k3 = road_derivatives(plant, road, th + h2 * k2[0], w + h2 * k2[1], vy + h2 * k2[2], r + h2 * k2[3], torque)
    k4 = road_derivatives(plant, road, th + dt * k3[0], w + dt * k3[1], vy + dt * k3[2], r + dt * k3[3], torque)
    sixth = dt / 6.0
    return (
        th + sixth * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
        w + sixth * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        vy + sixth * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
        r + sixth * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
    )


class RoadModel:
    """The single-track vehicle's state (v_y, r) beside the plant's, and the road torque it puts on the pinion."""

    def __init__(self, params: RoadParams | None = None) -> None:
        self.params = params or RoadParams()
        self.coefficients = road_coefficients(self.params)
        self.packed = np.array(self.coefficients)
        self.reset()

    def set_speed(self, speed_kmh: float) -> float:
        """A new speed v from now on (the state v_y, r kept), at least ``MIN_SPEED_M_S``: the speed it runs at."""
        speed = max(float(speed_kmh), MIN_SPEED_M_S * 3.6)
        self.params = replace(self.params, speed_kmh=speed)
        self.coefficients = road_coefficients(self.params)
        self.packed[:] = self.coefficients
        return speed

    def reset(self) -> None:
        self.lateral_velocity = 0.0
        self.yaw_rate = 0.0

    def road_torque(self, angle: float) -> float:
        """d_road in Nm at pinion angle ``angle`` and the current (v_y, r)."""
        return float(single_track(self.packed, float(angle), self.lateral_velocity, self.yaw_rate)[2])

    def lateral_acceleration(self, angle: float) -> float:
        return float(lateral_acceleration(self.packed, float(angle), self.lateral_velocity, self.yaw_rate))

    def step(self, plant: np.ndarray, angle: float, velocity: float, torque: float, dt: float) -> tuple[float, float]:
        """Advance the plant (``SbwPlant.packed``) and the vehicle by dt; the plant's new (th, th')."""
        th, w, self.lateral_velocity, self.yaw_rate = road_rk4_step(
            plant, self.packed, float(angle), float(velocity), self.lateral_velocity, self.yaw_rate, float(torque), dt
        )
        return th, w


class RoadPlant(SbwPlant):
    """Eq. ``dyn`` with the road's torque in place of the thesis's disturbance: ``SbwPlant``'s interface, each
    ``step`` the RK4 of (th, th', v_y, r) (``RoadModel.step``), so an integrator of the plant runs either."""

    def __init__(self, road: RoadModel, params: PlantParams | None = None, initial: PlantState | None = None) -> None:
        self.road = road
        super().__init__(params, initial)

    def reset(self) -> None:
        super().reset()
        self.road.reset()

    def disturbance(self, t: float) -> float:
        """d_road in Nm at the current state (the road's load is the state's, not the time's)."""
        return self.road.road_torque(self.angle)

    def step(self, t: float, torque: float, dt: float) -> None:
        self.angle, self.velocity = self.road.step(self.packed, self.angle, self.velocity, torque, dt)


def steady_lateral_gain(p: RoadParams) -> float:
    """a_y per rad of pinion (hand-wheel) angle in a steady turn, small angles: the linear single-track's
    v^2 / ((L + K_us v^2) N_s), with the understeer gradient K_us = m (b / C_f - a / C_r) / L (m/s^2 per rad)."""
    wheelbase = p.front_axle_m + p.rear_axle_m
    understeer = (
        p.mass_kg / wheelbase * (p.rear_axle_m / p.front_cornering_n_rad - p.front_axle_m / p.rear_cornering_n_rad)
    )
    v2 = p.speed_m_s**2
    return v2 / ((wheelbase + understeer * v2) * p.steering_ratio)
