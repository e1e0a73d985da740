"""The hand-wheel side of the bilateral steering loop: the feel the motor renders through the passivity layer.

Each loop period, from the newest feedback the vehicle side sent (its rack-torque estimate d_hat, the road
wheel's angle th_w of that sample, the rack stiffness k_hat, the credit S of its port and the backward wave):

1. the road's effort f_road: eq. (F5) or (F6) of ``handwheel_node.feel`` (none, tdpa); or (wave) the wave
   channel's effort f_h = b th_h' + sqrt(2b) w_h (eq. W2 of ``foundation.wave_variables``; w_h is the newest
   backward wave, w_newest = g d_hat / sqrt(2b) of eq. W3, within the energy received, eq. W6, and what that
   bound withholds counts as the road port's dissipated energy; the forward wave goes out at once), of which
   sqrt(2b) w_h is the rack torque's part and
   b th_h' a damping: it stands in for the feel's own damping b_f (eq. F3) as far as b_f goes, so the driver
   feels max(b, b_f) of damping (the road port observes the whole effort f_h, the channel's);
2. tdpa and wave: the road port's passivity controller (eq. T1-T3 of ``foundation.tdpa``, credit S); under
   wave it guards what the wave channel cannot: a vehicle side that injects energy the road never put out (an
   estimator settling at the start) reaches the driver through a passive channel whole; tdpa only: the end-stop
   port's (a one-port, no credit): the rendered end stop is a sampled stiff spring, active beyond the loop
   rate's z-width (Colgate and Schenkel 1997, "Passivity of a class of sampled-data systems: application to
   haptic interfaces", J. Robotic Systems 14(1)), which the one-port keeps passive as in Hannaford and Ryu 2002;
3. the motor's torque (eq. F4, H2): it renders the end stop first, the shaping with what its limit leaves, and
   the road part with what is left after both, before and after the road port's controller, so every port's
   controller acts on what the motor will render (and what it cannot render stays in the observer's count);
4. both ports' observers (eq. E0-E2 of ``foundation.port_energy``) count what was rendered, in every mode: the
   road port sampled (its effort is a signal from afar, whose energy the sample counts, and its controller then
   keeps W >= 0 exactly), the end-stop port exactly, its held effort times the way the wheel turned, counted at
   the next period (a stiff sampled spring makes its energy in what the sample misses).

The hand-wheel's own ports are its motor's: the flow is th_h', the efforts the parts of the motor's resisting
torque. The centring, damping and friction feel (eq. F3) are passive continuous elements rendered far inside
the loop rate's z-width, and stay outside the observed ports.

State ``OPERATOR_SLOTS`` floats: the road port's counters, the end-stop port's, the wave's receiver and sender,
the last period's angle and end-stop effort.
"""

from __future__ import annotations

import numpy as np

from foundation.jit import njit
from foundation.port_energy import DISSIPATED, PASSIVITY_NONE, PASSIVITY_TDPA, PASSIVITY_WAVE, PORT_SLOTS, port_work
from foundation.tdpa import passivity_control
from foundation.wave_variables import WAVE_SLOTS, backward_wave, forward_wave, operator_effort, wave_render, wave_send
from handwheel_node.feel import FeelLike, as_feel, end_stop_feel, road_feel, shaping_feel

ROAD_PORT = 0
STOP_PORT = ROAD_PORT + PORT_SLOTS
WAVE_RX = STOP_PORT + PORT_SLOTS
WAVE_TX = WAVE_RX + WAVE_SLOTS
HELD_ANGLE = WAVE_TX + WAVE_SLOTS  # the previous period's angle and rendered end-stop effort (eq. E0)
HELD_STOP, STARTED = HELD_ANGLE + 1, HELD_ANGLE + 2
OPERATOR_SLOTS = STARTED + 1


def new_operator_port() -> np.ndarray:
    return np.zeros(OPERATOR_SLOTS)


@njit
def clip(torque: float, limit: float) -> float:
    return min(max(torque, -limit), limit)


@njit
def operator_feel(
    state: np.ndarray,
    mode: int,
    impedance: float,
    feel: FeelLike,
    motor_limit_nm: float,
    angle: float,
    velocity: float,
    estimate: float,
    stiffness: float,
    wheel_angle: float,
    credit: float,
    wave_energy: float,
    dt: float,
) -> tuple[float, float]:
    """Steps 1-4 for one period: (motor torque tau_m, the rack torque's part of what it rendered)."""
    road_port = state[ROAD_PORT : ROAD_PORT + PORT_SLOTS]
    stop_port = state[STOP_PORT : STOP_PORT + PORT_SLOTS]
    if state[STARTED] != 0.0:  # the end stop's energy of the last period, exactly (eq. E0)
        port_work(stop_port, state[HELD_STOP] * (angle - state[HELD_ANGLE]))
    shape = shaping_feel(feel, angle, velocity)
    if mode == PASSIVITY_WAVE:
        newest = backward_wave(impedance, as_feel(feel).gain * estimate)  # eq. W3's w_v of the newest feedback
        backward, withheld = wave_render(state[WAVE_RX : WAVE_RX + WAVE_SLOTS], newest, wave_energy, dt)
        road_port[DISSIPATED] += withheld  # eq. W6: what the bound withholds is never rendered
        road = operator_effort(impedance, velocity, backward)
        wave_send(state[WAVE_TX : WAVE_TX + WAVE_SLOTS], forward_wave(impedance, road, velocity), dt)
        wave_damping = impedance * velocity  # stands in for the feel's own damping as far as it goes
        shape -= min(impedance, as_feel(feel).damping_nms_rad) * velocity
    else:
        road = road_feel(feel, estimate, stiffness, wheel_angle, angle)
        wave_damping = 0.0
    stop = end_stop_feel(feel, angle, velocity)
    if mode == PASSIVITY_TDPA:
        stop = passivity_control(stop_port, 0.0, clip(stop, motor_limit_nm), velocity, dt)
    stop = clip(stop, motor_limit_nm)
    rest = motor_limit_nm - abs(stop)
    shape = clip(shape, rest)
    low, high = -motor_limit_nm - stop - shape, motor_limit_nm - stop - shape  # what the motor has left
    road = min(max(road, low), high)
    if mode != PASSIVITY_NONE:  # tdpa or wave
        road = min(max(passivity_control(road_port, credit, road, velocity, dt), low), high)
    port_work(road_port, road * velocity * dt)  # the road's energy of this period, sampled (eq. E0')
    state[HELD_ANGLE], state[HELD_STOP], state[STARTED] = angle, stop, 1.0
    motor = -(stop + shape + road)
    road_rendered = road
    return motor, road_rendered - wave_damping
