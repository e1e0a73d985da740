"""Wave variables: a channel that stays passive whatever its delay, by sending power waves, not forces.

Niemeyer and Slotine (1991, "Stable adaptive teleoperation", IEEE J. Oceanic Engineering 16(1)) encode the
effort f and flow v of a port into waves with a wave impedance b (Nm s/rad):

    u = (f + b v) / sqrt(2b),   w = (f - b v) / sqrt(2b),   f v = (u^2 - w^2) / 2          eq. (W1)

u travels forward, w back; a delay only postpones each wave's energy, so the channel stores what is in flight
and generates none. At the hand-wheel (given its velocity v_h and the backward wave w_h it received):

    f_h = b v_h + sqrt(2b) w_h,    u_h = (f_h + b v_h) / sqrt(2b)                          eq. (W2)

At the vehicle (given the forward wave u_v it received and the rack torque's effort F = g d_hat), with the
impedance-matching damper b in series with F that Niemeyer and Slotine prescribe against wave reflections
(the vehicle side returns F' = F + b v_v: an effort source alone would reflect every forward wave back, and the
waves would ring between the two ends):

    v_v = (sqrt(2b) u_v - F) / (2b),   w_v = (F' - b v_v) / sqrt(2b) = F / sqrt(2b)          eq. (W3)

v_v is the velocity the vehicle side tracks; the backward wave carries the rack torque alone. Its position comes
from the wave integrals (Niemeyer and Slotine 2004, "Telemanipulation with time delays", Int. J. Robotics
Research 23(9)): the integral U = int u dt is sent, not u, so a lost packet loses no motion, and

    x_v = x_0 + (sqrt(2b) U_v - int F dt) / (2b)                                            eq. (W4)

At the hand-wheel the driver then feels f_h = b v_h + F delayed: the wave impedance is felt as a damping, and
the road wheel lags the hand-wheel by the delay plus a compliance, int F dt over the round trip / (2b): the
price of a channel that is passive for any delay (``benchmarks/bilateral.py`` measures both).

Under a varying delay, reordering or loss, a wave rebuilt from the integrals could carry more energy than was
sent (Niemeyer and Slotine 1998, "Towards force-reflecting teleoperation over the Internet", ICRA). Each
sender sends its wave's energy E = int u^2 / 2 dt with the integral, and each receiver rebuilds its wave from
the integral it received, bounded by the energy it received (``wave_receive``):

    u_r = (U_received - U_r) / max(dt, tau_r),   |u_r| <= sqrt(2 (E_received - E_r) / dt)      eq. (W5)

(U_r, E_r the receiver's own running integral and energy): what comes out never exceeds what went in, so the
channel is passive for any delay; a delay that shrinks only postpones the rest. The integral is caught up over
tau_r rather than in one period: when jitter drops packets (the newest value wins), the integral received
jumps by several periods' worth, and a wave that moved it in one period would need several times the energy
sent for it (its square), be cut by the bound and leave the motion behind for good; spread over tau_r it
costs what was sent (a lag of tau_r on the channel, ``BilateralSetup.wave_smoothing_s``).

At the hand-wheel the backward wave carries only the rack torque's effort (eq. W3: w_v = F / sqrt(2b)), which
needs no integral to keep motion, and a wave rebuilt from the integral under jitter (eq. W5) would render the
rack torque late by tau_r and by the periods it spreads each jump over. The hand-wheel side renders instead the
newest backward wave received, within the energy received (``wave_render``):

    w_h = clip(w_newest, -sqrt(2 (E_received - E_r) / dt), +sqrt(2 (E_received - E_r) / dt))     eq. (W6)

The bound keeps the channel's output energy within what was sent, as in eq. (W5), so the channel stays passive
for any delay, reordering or loss; what the bound withholds, (w_newest^2 - w_h^2) dt / 2, is never rendered
later (the next period renders the next newest wave): it is the energy the layer dissipates on the road port.
This receiver goes beyond Niemeyer and Slotine, who rebuild both ends' waves from their integrals;
``benchmarks/bilateral.py`` measures both ends' fidelity and tracking.

Arrays: a sender's state ``[U, E]`` (``wave_send``), a receiver's ``[U_r, E_r]`` (``wave_receive``).
"""

from __future__ import annotations

import math

import numpy as np

from foundation.jit import njit

INTEGRAL, ENERGY, WAVE_SLOTS = range(3)  # slots of a sender's or a receiver's state
# eq. (W6)'s allowance, relative to the energy received: a wave the vehicle side sent at a constant delay needs
# exactly the energy that arrived with it, which sums of squares reproduce only to round-off
ROUND_OFF = 1e-12
WAVE_IMPEDANCE_NMS = 0.8  # b, Nm s/rad: the channel's, on both ends (its choice: docs/bilateral.md)
WAVE_SMOOTHING_S = 0.06  # tau_r of eq. (W5), each receiver's (its choice: docs/bilateral.md)


def new_wave() -> np.ndarray:
    return np.zeros(WAVE_SLOTS)


@njit
def operator_effort(impedance: float, velocity: float, backward_wave: float) -> float:
    """f_h of eq. (W2)."""
    return impedance * velocity + math.sqrt(2.0 * impedance) * backward_wave


@njit
def forward_wave(impedance: float, effort: float, velocity: float) -> float:
    """u of eq. (W1)."""
    return (effort + impedance * velocity) / math.sqrt(2.0 * impedance)


@njit
def vehicle_velocity(impedance: float, forward: float, effort: float) -> float:
    """v_v of eq. (W3)."""
    return (math.sqrt(2.0 * impedance) * forward - effort) / (2.0 * impedance)


@njit
def backward_wave(impedance: float, effort: float) -> float:
    """w_v of eq. (W3): the matched vehicle side returns the rack torque's wave alone."""
    return effort / math.sqrt(2.0 * impedance)


@njit
def wave_position(impedance: float, origin: float, received_integral: float, effort_integral: float) -> float:
    """x_v of eq. (W4)."""
    return origin + (math.sqrt(2.0 * impedance) * received_integral - effort_integral) / (2.0 * impedance)


@njit
def wave_send(sender: np.ndarray, wave: float, dt: float) -> None:
    """Add one period of ``wave`` to the sender's integral and energy."""
    sender[INTEGRAL] += wave * dt
    sender[ENERGY] += 0.5 * wave * wave * dt


@njit
def wave_receive(receiver: np.ndarray, integral: float, energy: float, smoothing_s: float, dt: float) -> float:
    """The wave of eq. (W5) for this period, from the newest (``integral``, ``energy``) received."""
    wave = (integral - receiver[INTEGRAL]) / max(dt, smoothing_s)
    room = energy - receiver[ENERGY]
    cap = math.sqrt(2.0 * room / dt) if room > 0.0 else 0.0
    wave = min(max(wave, -cap), cap)
    receiver[INTEGRAL] += wave * dt
    receiver[ENERGY] += 0.5 * wave * wave * dt
    return wave


@njit
def wave_render(receiver: np.ndarray, wave: float, energy: float, dt: float) -> tuple[float, float]:
    """Eq. (W6): the newest ``wave`` received, bounded by the ``energy`` received; (the wave rendered this period,
    the energy the bound withheld)."""
    room = energy - receiver[ENERGY]
    rendered = wave
    if 0.5 * wave * wave * dt > room + ROUND_OFF * energy:  # beyond round-off: the bound acts
        cap = math.sqrt(2.0 * room / dt) if room > 0.0 else 0.0
        rendered = min(max(wave, -cap), cap)
    receiver[INTEGRAL] += rendered * dt
    receiver[ENERGY] += 0.5 * rendered * rendered * dt
    return rendered, 0.5 * (wave * wave - rendered * rendered) * dt
