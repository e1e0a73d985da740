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

End stops (not in the thesis; off by default, so every thesis result is unchanged;
the live wheel node turns them on): a real rack travels only so far. With
``PlantParams(end_stop=EndStop())`` a stiff, damped contact acts beyond
+/- th_s = x_s / i_rc:

    tau_stop = -max(0,  k i_rc^2 (th - th_s) + d i_rc^2 th')    for th >  th_s
    tau_stop = +max(0,  k i_rc^2 (-th_s - th) - d i_rc^2 th')   for th < -th_s

added to the left side's balance (it only pushes, never pulls the rack into the
stop). x_s = 71.9 mm is half the 143.8 mm rack stroke of a production
rack-and-pinion EPS gear (Toyota repair-manual specification: rack stroke
143.8 mm, 3.34 turns lock to lock); with the thesis's i_rc = 8 mm/rad that is
th_s = 8.99 rad = 1.43 turns per side (real cars: about 1.5). k = 2e7 N/m and
d = 2e5 N s/m at the rack (a steel rack on an elastomer stop ring: 0.25 mm of
compression at 5 kN, the rack force of 40 Nm at the pinion) give 1280 Nm/rad
and 12.8 Nm s/rad at the pinion: a 15 Hz contact mode, damping ratio 0.48 on
J = 0.14 kg m^2, resolved by the 0.25 ms RK4 sub-steps.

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

StribeckForm = Literal["as_written", "signed"]


def end_stop_torque(angle: float, velocity: float, limit_rad: float, stiffness: float, damping: float) -> float:
    """tau_stop in Nm at the pinion: the contact beyond +/- ``limit_rad`` (stiffness Nm/rad, damping Nm s/rad), which
    only pushes. A pure function of floats (the plant's hot path: a JIT can compile it as it stands)."""
    if angle > limit_rad:
        return -max(0.0, stiffness * (angle - limit_rad) + damping * velocity)
    if angle < -limit_rad:
        return max(0.0, stiffness * (-limit_rad - angle) - damping * velocity)
    return 0.0


@dataclass(frozen=True, slots=True)
class EndStop:
    """Rack end stops at +/- ``rack_travel_m``: a Kelvin-Voigt contact that only pushes (SI units, at the rack)."""

    rack_travel_m: float = 0.0719  # x_s: half of a 143.8 mm rack stroke
    stiffness_n_m: float = 2.0e7  # k
    damping_ns_m: float = 2.0e5  # d

    def __post_init__(self) -> None:
        for name in ("rack_travel_m", "stiffness_n_m"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"end stop: {name} must be positive")
        if not self.damping_ns_m >= 0.0:
            raise ValueError("end stop: damping_ns_m must be >= 0")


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
    end_stop: EndStop | None = None  # None: the thesis's plant, no travel limit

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


class SbwPlant:
    """Eq. ``dyn`` integrated with classical RK4 under a zero-order-held torque."""

    def __init__(self, params: PlantParams | None = None, initial: PlantState | None = None) -> None:
        self.params = params or PlantParams()
        self.initial = initial or PlantState()
        p = self.params
        self._inv_j = 1.0 / p.inertia_kgm2
        self._signed = p.stribeck == "signed"
        self._damping = p.damping_nms
        stop = p.end_stop
        if stop is not None:  # the contact at the pinion: th_s = x_s / i_rc, k i_rc^2, d i_rc^2
            self.end_stop_rad = stop.rack_travel_m / p.rack_ratio_m
            self._stop_k = stop.stiffness_n_m * p.rack_ratio_m**2
            self._stop_d = stop.damping_ns_m * p.rack_ratio_m**2
            self.step = self._step_with_end_stop  # type: ignore[method-assign]
        else:
            self.end_stop_rad, self._stop_k, self._stop_d = math.inf, 0.0, 0.0
        self.reset()

    def reset(self) -> None:
        self.angle = self.initial.angle_rad
        self.velocity = self.initial.velocity_rad_s

    @property
    def state(self) -> PlantState:
        return PlantState(self.angle, self.velocity)

    def friction(self, velocity: float) -> float:
        """F(th') in Nm."""
        p = self.params
        x = velocity / p.stribeck_velocity_rad_s
        stribeck = p.stribeck_nm * math.exp(-x * x)
        if self._signed:
            stribeck *= math.tanh(x)
        return p.coulomb_nm * math.tanh(velocity) + stribeck

    def disturbance(self, t: float) -> float:
        """i_rc F_rack(t) + tau_a(t) in Nm."""
        p = self.params
        return p.rack_ratio_m * p.rack_force_n * math.sin(p.rack_force_omega_rad_s * t) + (
            p.aligning_torque_nm * math.sin(p.aligning_torque_omega_rad_s * t)
        )

    def end_stop_torque(self, angle: float, velocity: float) -> float:
        """tau_stop in Nm (0 inside the travel, or without end stops)."""
        return end_stop_torque(angle, velocity, self.end_stop_rad, self._stop_k, self._stop_d)

    def acceleration(self, t: float, velocity: float, torque: float, angle: float = 0.0) -> float:
        """th'' from eq. ``dyn`` (plus the end stop's torque at ``angle``, if the plant has end stops)."""
        load = self.params.damping_nms * velocity + self.friction(velocity) + self.disturbance(t)
        return (torque + self.end_stop_torque(angle, velocity) - load) * self._inv_j

    def step(self, t: float, torque: float, dt: float) -> None:
        """Advance the state from t to t + dt with tau held constant (classical RK4).

        The disturbance is evaluated once per distinct stage time (t, t + dt/2,
        t + dt); the result equals four calls of ``acceleration``.
        """
        th, w = self.angle, self.velocity
        net = self._net_acceleration
        h2 = 0.5 * dt
        inv_j = self._inv_j
        u1 = (torque - self.disturbance(t)) * inv_j
        u2 = (torque - self.disturbance(t + h2)) * inv_j
        u3 = (torque - self.disturbance(t + dt)) * inv_j
        a1 = net(w, u1)
        w2 = w + h2 * a1
        a2 = net(w2, u2)
        w3 = w + h2 * a2
        a3 = net(w3, u2)
        w4 = w + dt * a3
        a4 = net(w4, u3)
        self.angle = th + dt / 6.0 * (w + 2.0 * w2 + 2.0 * w3 + w4)
        self.velocity = w + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)

    def _step_with_end_stop(self, t: float, torque: float, dt: float) -> None:
        """``step`` with the end stops: the same RK4, the stop's torque evaluated at each stage's angle."""
        th, w = self.angle, self.velocity
        net = self._net_acceleration
        limit, k, d = self.end_stop_rad, self._stop_k, self._stop_d
        h2 = 0.5 * dt
        inv_j = self._inv_j
        u1 = (torque - self.disturbance(t)) * inv_j
        u2 = (torque - self.disturbance(t + h2)) * inv_j
        u3 = (torque - self.disturbance(t + dt)) * inv_j
        a1 = net(w, u1) + end_stop_torque(th, w, limit, k, d) * inv_j
        th2, w2 = th + h2 * w, w + h2 * a1
        a2 = net(w2, u2) + end_stop_torque(th2, w2, limit, k, d) * inv_j
        th3, w3 = th + h2 * w2, w + h2 * a2
        a3 = net(w3, u2) + end_stop_torque(th3, w3, limit, k, d) * inv_j
        th4, w4 = th + dt * w3, w + dt * a3
        a4 = net(w4, u3) + end_stop_torque(th4, w4, limit, k, d) * inv_j
        self.angle = th + dt / 6.0 * (w + 2.0 * w2 + 2.0 * w3 + w4)
        self.velocity = w + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)

    def _net_acceleration(self, velocity: float, drive: float) -> float:
        """drive - (B th' + F(th')) / J, with drive = (tau - disturbance) / J."""
        return drive - (self._damping * velocity + self.friction(velocity)) * self._inv_j
