"""Steer-by-wire wheel section: pinion dynamics, thesis eq. ``dyn``.

    J th'' + B th' + F(th') + i_rc F_rack(t) + tau_a(t) = tau

State     th   pinion (steering-column) angle       rad
          th'  pinion angular velocity              rad/s
Input     tau  actuator torque at the pinion        Nm
Time      t    seconds since the start of the run (the disturbances depend on it)
Parameters (thesis chapter 2, simulation section; defaults reproduce it)
          J = 0.14 kg m^2, B = 0.8 Nm s/rad, i_rc = 8e-3 m (rack force -> torque)
          F(th') = 0.5 tanh(th') + exp(-(th'/0.1)^2)            Nm   (friction)
          F_rack = 1000 sin(0.03 t)                               N    (rack force)
          tau_a  = 5 sin(0.05 t)                                  Nm   (tire torque)
Initial   th(0) = 0.1 rad, th'(0) = 0

The Stribeck term as written, exp(-(th'/0.1)^2), is even in velocity: it pushes
the same way whichever way the pinion turns (+1 Nm at standstill), so it acts
as a bias torque, not as friction. ``stribeck="signed"`` multiplies it by
tanh(th'/v_s) so it opposes motion like real Stribeck friction; the default
"as_written" is what reproduces the thesis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from foundation.jit import njit

StribeckForm = Literal["as_written", "signed"]


@dataclass(frozen=True, slots=True)
class PlantParams:
    """Physical parameters and disturbances of eq. ``dyn`` (SI units)."""

    inertia_kgm2: float = 0.14  # J
    damping_nms: float = 0.8  # B
    rack_ratio_m: float = 8e-3  # i_rc
    coulomb_nm: float = 0.5  # 0.5 tanh(th')
    stribeck_nm: float = 1.0  # exp(-(th'/v_s)^2)
    stribeck_velocity_rad_s: float = 0.1  # v_s
    stribeck: StribeckForm = "as_written"
    rack_force_n: float = 1000.0  # F_rack amplitude
    rack_force_omega_rad_s: float = 0.03
    aligning_torque_nm: float = 5.0  # tau_a amplitude
    aligning_torque_omega_rad_s: float = 0.05

    def __post_init__(self) -> None:
        if self.inertia_kgm2 <= 0.0:
            raise ValueError(f"inertia must be positive, got {self.inertia_kgm2}")
        if self.stribeck_velocity_rad_s <= 0.0:
            raise ValueError(f"Stribeck velocity must be positive, got {self.stribeck_velocity_rad_s}")
        if self.damping_nms < 0.0:
            raise ValueError(f"damping must be >= 0, got {self.damping_nms}")
        if self.stribeck not in ("as_written", "signed"):
            raise ValueError(f"stribeck must be 'as_written' or 'signed', got {self.stribeck!r}")


@dataclass(frozen=True, slots=True)
class PlantState:
    angle_rad: float = 0.1
    velocity_rad_s: float = 0.0


# Layout of the parameter vector the kernels take (``SbwPlant.vector``): one place, beside the kernels.
INV_J, DAMPING, COULOMB, STRIBECK, STRIBECK_V, SIGNED, RACK_RATIO, RACK_FORCE, RACK_OMEGA, ALIGNING, ALIGNING_OMEGA = (
    range(11)
)


@njit
def friction(pp: np.ndarray, velocity: float) -> float:
    """F(th') in Nm."""
    x = velocity / pp[STRIBECK_V]
    stribeck = pp[STRIBECK] * math.exp(-x * x)
    if pp[SIGNED] != 0.0:
        stribeck *= math.tanh(x)
    return pp[COULOMB] * math.tanh(velocity) + stribeck


@njit
def disturbance(pp: np.ndarray, t: float) -> float:
    """i_rc F_rack(t) + tau_a(t) in Nm."""
    return pp[RACK_RATIO] * pp[RACK_FORCE] * math.sin(pp[RACK_OMEGA] * t) + (
        pp[ALIGNING] * math.sin(pp[ALIGNING_OMEGA] * t)
    )


@njit
def acceleration(pp: np.ndarray, t: float, velocity: float, torque: float) -> float:
    """th'' from eq. ``dyn``."""
    load = pp[DAMPING] * velocity + friction(pp, velocity) + disturbance(pp, t)
    return (torque - load) * pp[INV_J]


@njit
def net_acceleration(pp: np.ndarray, velocity: float, drive: float) -> float:
    """drive - (B th' + F(th')) / J, with drive = (tau - disturbance) / J."""
    return drive - (pp[DAMPING] * velocity + friction(pp, velocity)) * pp[INV_J]


@njit
def rk4_step(pp: np.ndarray, th: float, w: float, t: float, torque: float, dt: float) -> tuple[float, float]:
    """(th, th') at t + dt from (th, th') at t, tau held constant (classical RK4).

    The disturbance is evaluated once per distinct stage time (t, t + dt/2,
    t + dt); the result equals four calls of ``acceleration``.
    """
    h2 = 0.5 * dt
    inv_j = pp[INV_J]
    u1 = (torque - disturbance(pp, t)) * inv_j
    u2 = (torque - disturbance(pp, t + h2)) * inv_j
    u3 = (torque - disturbance(pp, t + dt)) * inv_j
    a1 = net_acceleration(pp, w, u1)
    w2 = w + h2 * a1
    a2 = net_acceleration(pp, w2, u2)
    w3 = w + h2 * a2
    a3 = net_acceleration(pp, w3, u2)
    w4 = w + dt * a3
    a4 = net_acceleration(pp, w4, u3)
    return th + dt / 6.0 * (w + 2.0 * w2 + 2.0 * w3 + w4), w + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)


def plant_vector(p: PlantParams) -> np.ndarray:
    """The parameters as the kernels' vector (layout: the index names above)."""
    return np.array(
        [
            1.0 / p.inertia_kgm2,
            p.damping_nms,
            p.coulomb_nm,
            p.stribeck_nm,
            p.stribeck_velocity_rad_s,
            1.0 if p.stribeck == "signed" else 0.0,
            p.rack_ratio_m,
            p.rack_force_n,
            p.rack_force_omega_rad_s,
            p.aligning_torque_nm,
            p.aligning_torque_omega_rad_s,
        ]
    )


class SbwPlant:
    """Eq. ``dyn`` integrated with classical RK4 under a zero-order-held torque (the kernels above)."""

    def __init__(self, params: PlantParams | None = None, initial: PlantState | None = None) -> None:
        self.params = params or PlantParams()
        self.initial = initial or PlantState()
        self.vector = plant_vector(self.params)
        self.reset()

    def reset(self) -> None:
        self.angle = self.initial.angle_rad
        self.velocity = self.initial.velocity_rad_s

    @property
    def state(self) -> PlantState:
        return PlantState(self.angle, self.velocity)

    def friction(self, velocity: float) -> float:
        """F(th') in Nm."""
        return friction(self.vector, float(velocity))

    def disturbance(self, t: float) -> float:
        """i_rc F_rack(t) + tau_a(t) in Nm."""
        return disturbance(self.vector, float(t))

    def acceleration(self, t: float, velocity: float, torque: float) -> float:
        """th'' from eq. ``dyn``."""
        return acceleration(self.vector, float(t), float(velocity), float(torque))

    def step(self, t: float, torque: float, dt: float) -> None:
        """Advance the state from t to t + dt with tau held constant (``rk4_step``)."""
        self.angle, self.velocity = rk4_step(
            self.vector, float(self.angle), float(self.velocity), float(t), float(torque), float(dt)
        )


def warm() -> None:
    """Compile (or load from the cache) the plant's kernels before a node engages."""
    SbwPlant().step(0.0, 0.0, 1e-3)
    SbwPlant().acceleration(0.0, 0.0, 0.0)
