"""The vehicle side's port of the bilateral steering loop: the reference it tracks, the feedback it sends.

Two ports join the hand-wheel to the road (docs/bilateral.md has the diagram): the hand-wheel's motor port
(``handwheel_node.bilateral``) and this one, where the rack torque the vehicle side estimated meets the road
wheel's motion. Its effort is the rack torque scaled by the feel gain g the hand-wheel sends with its
reference, F = g d_hat (the channel's power scaling: the road-wheel side and the hand-wheel side then exchange
energy in the same units), its flow the road wheel's velocity th_w'. Each mode (``--passivity``):

none, tdpa  the reference is the hand-wheel's, previewed over its measured age (``controller_node.reference_preview``).
            The port's observer counts the energy exchanged with the road (``foundation.port_energy``,
            P = -F th_w' into the channel), and its controller is the credit it sends (eq. T4 of
            ``foundation.tdpa``): the energy the road gave beyond what it took.
wave        the reference is the wave channel's (eq. W3-W5 of ``foundation.wave_variables``): the forward wave
            rebuilt from the integral and energy received, the velocity v_v and the position x_v it commands,
            the backward wave from F (its matching damper in series); x_0 is the hand-wheel's angle in the
            first reference received. A live vehicle side may join a channel already running: it starts its
            end at the first forward wave it receives (``join_wave``: the receiver caught up with the
            integral and energy sent so far, x_0 such that x_v is the hand-wheel's angle then), so what the
            hand-wheel moved before it joined does not move the road wheel.

The feedback message carries d_hat, the sample's road-wheel angle and velocity, the rack stiffness k_hat
(``controller_node.estimation.rack_stiffness``, for the predictive feel), the vehicle's stamp (for the echo of
eq. A1), the credit and the backward wave's integral and energy.
"""

from __future__ import annotations

import math

import numpy as np

from controller_node.reference_preview import preview
from foundation.jit import njit
from foundation.port_energy import PASSIVITY_WAVE, PORT_SLOTS, port_energy, port_work
from foundation.tdpa import road_credit
from foundation.wave_variables import (
    ENERGY,
    INTEGRAL,
    WAVE_SLOTS,
    backward_wave,
    vehicle_velocity,
    wave_position,
    wave_receive,
    wave_send,
)

# the vehicle port's state: its observer's counters, the credit sent, the wave's receiver and sender, int F dt, x_0
CREDIT = PORT_SLOTS
WAVE_RX = CREDIT + 1
WAVE_TX = WAVE_RX + WAVE_SLOTS
EFFORT_INTEGRAL = WAVE_TX + WAVE_SLOTS
ORIGIN = EFFORT_INTEGRAL + 1
VEHICLE_PORT_SLOTS = ORIGIN + 1


def new_vehicle_port() -> np.ndarray:
    state = np.zeros(VEHICLE_PORT_SLOTS)
    state[ORIGIN] = math.nan
    return state


@njit
def vehicle_reference(
    state: np.ndarray,
    mode: int,
    impedance: float,
    smoothing_s: float,
    horizon_cap_s: float,
    angle: float,
    velocity: float,
    acceleration: float,
    age_s: float,
    wave_integral: float,
    wave_energy: float,
    effort: float,
    dt: float,
) -> tuple[float, float, float]:
    """(th_ref, th_ref', th_ref'') the law tracks this period, from the newest reference received (the hand-wheel's
    angle, velocity, acceleration, its age, the forward wave's integral and energy) and the port's effort F."""
    if math.isnan(state[ORIGIN]):
        state[ORIGIN] = angle
    if mode != PASSIVITY_WAVE:
        return preview(angle, velocity, age_s, horizon_cap_s), velocity, acceleration
    rx, tx = state[WAVE_RX : WAVE_RX + WAVE_SLOTS], state[WAVE_TX : WAVE_TX + WAVE_SLOTS]
    forward = wave_receive(rx, wave_integral, wave_energy, smoothing_s, dt)
    commanded = vehicle_velocity(impedance, forward, effort)
    wave_send(tx, backward_wave(impedance, effort), dt)
    state[EFFORT_INTEGRAL] += effort * dt
    return wave_position(impedance, state[ORIGIN], rx[0], state[EFFORT_INTEGRAL]), commanded, 0.0


@njit
def join_wave(state: np.ndarray, impedance: float, angle: float, wave_integral: float, wave_energy: float) -> None:
    """Start the vehicle's end of a running wave channel (module docstring): the receiver caught up,
    [U_r, E_r] = [U, E], and x_0 such that eq. (W4) puts x_v at the hand-wheel's angle th_h now."""
    state[WAVE_RX + INTEGRAL], state[WAVE_RX + ENERGY] = wave_integral, wave_energy
    state[ORIGIN] = angle - wave_position(impedance, 0.0, wave_integral, state[EFFORT_INTEGRAL])


@njit
def observe_road(state: np.ndarray, effort: float, wheel_velocity: float, dt: float) -> float:
    """Count the period's energy with the road (P = -F th_w' into the channel); the credit to send (eq. T4)."""
    port_work(state[:PORT_SLOTS], -effort * wheel_velocity * dt)
    state[CREDIT] = road_credit(state[CREDIT], port_energy(state[:PORT_SLOTS]))
    return state[CREDIT]
