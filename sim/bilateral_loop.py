"""The bilateral steering loop, compiled: the hand-wheel and its driver, the vehicle side, four delay lines.

    driver (D1) -> hand-wheel (H1) <- motor (H2) <- feel (F1-F6) through the operator port (T1-T3 / W2)
        | reference line: th_h, th_h', th_h'', stamp, echo, hold, g, forward wave           ^ feedback line
        v                                                                                  |
    vehicle port (A1-A2 / W3-W5) -> law -> command line -> wheel: eq. dyn (thesis or road) |
        <- estimator <- sensor line <- wheel: th (or the encoder's), th', applied tau      |
        -> rack observer (R1-R2), stiffness (K1-K2), road port (E1, T4) -------------------+

Tick k, t = t0 + k Ts (zero-order hold, as ``sim.closed_loop``):
  1. hand-wheel side: the newest feedback; ``handwheel_node.bilateral.operator_feel`` gives the motor's torque;
     the reference (the hand-wheel's measured state, the echo of the newest feedback's stamp and how long it
     was held) goes on the reference line;
  2. vehicle side: the newest wheel sample (exact state, or the encoder through the Kalman estimator) updates
     the rack observer and the stiffness with the torque the wheel reports; the newest reference, through
     ``controller_node.road_port.vehicle_reference``, is what the law tracks; its torque goes on the command
     line; the road port counts its energy; the feedback goes on the feedback line;
  3. physics over the period, in ``substeps``: the wheel (``rk4_step``, or ``road_rk4_step`` with the road's
     rack force) under the newest command through the actuator, and the hand-wheel under the motor's torque
     with the driver's arms (``handwheel_rk4_step``).
A line carries one packet a tick; a packet's values wait in its line's payload table, row = its sequence - 1
(the lines are ``sim.network``'s, which carry two values: the payload's row is what they deliver).
Every input of either side is what its own messages carry: the vehicle's reference age is a difference of its
own stamps (eq. A1), never the simulator's clock.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from controller_node.estimation.kalman import estimator_step
from controller_node.estimation.rack_stiffness import stiffness_update
from controller_node.estimation.rack_torque import rack_observer_update
from controller_node.laws.base import limit_torque
from controller_node.laws.dispatch import law_step
from controller_node.reference_preview import echo_age
from controller_node.road_port import WAVE_TX as VEHICLE_WAVE_TX
from controller_node.road_port import observe_road, vehicle_reference
from foundation.jit import njit
from foundation.port_energy import PORT_SLOTS, port_energy
from foundation.wave_variables import ENERGY as WAVE_ENERGY
from handwheel_node.bilateral import ROAD_PORT, STOP_PORT, operator_feel
from handwheel_node.bilateral import WAVE_TX as HANDWHEEL_WAVE_TX
from handwheel_node.driver import Arms, arm_torque
from handwheel_node.feel import FeelCoefficients
from handwheel_node.wheel_model import HandwheelCoefficients, handwheel_acceleration, handwheel_rk4_step
from sim.compiled_loop import EstimatorArrays, actuate
from sim.network import CUR_SEQ, LineArrays, line_receive, line_send
from wheel_node.plant import PlantCoefficients, disturbance, rk4_step
from wheel_node.road import RoadCoefficients, lateral_acceleration, road_rk4_step, single_track
from wheel_node.sensor import encoder_reading

# payload columns of the reference, feedback and sensor lines
(
    REF_ANGLE,
    REF_VELOCITY,
    REF_ACCELERATION,
    REF_STAMP,
    REF_ECHO,
    REF_HELD,
    REF_GAIN,
    REF_WAVE,
    REF_WAVE_E,
    REF_COLUMNS,
) = range(10)
FB_ESTIMATE, FB_ANGLE, FB_VELOCITY, FB_STIFFNESS, FB_STAMP, FB_CREDIT, FB_WAVE_E, FB_COLUMNS = range(8)
SENSE_ANGLE, SENSE_VELOCITY, SENSE_TORQUE, SENSE_COLUMNS = range(4)


class LoopSettings(NamedTuple):
    ticks: int
    start_s: float  # t0
    period_s: float  # Ts
    substeps: int
    divergence_rad_s: float  # |th'| or |th_h'| beyond this ends the run
    passivity: int  # foundation.port_energy's code
    wave_impedance: float  # b
    wave_smoothing_s: float  # tau_r of foundation.wave_variables' eq. (W5)
    preview_cap_s: float  # a_max (0: no preview)


class HandwheelArrays(NamedTuple):
    """The operator's side: the hand-wheel, the driver's intention and grip per tick, the feel and its ports."""

    model: HandwheelCoefficients
    feel: FeelCoefficients
    intention: np.ndarray  # (2, n): th_i, th_i'
    grips: np.ndarray  # (3, n): K_a, D_a, J_a
    state: np.ndarray  # [th_h, th_h', th_h'']: in and out
    port: np.ndarray  # handwheel_node.bilateral's state


class VehicleArrays(NamedTuple):
    """The vehicle's side: the wheel (plant, road, actuator, encoder), the law, the estimator, the observers."""

    plant: PlantCoefficients
    road: RoadCoefficients
    road_enabled: bool  # False: eq. dyn's thesis disturbance
    state: np.ndarray  # [th, th', v_y, r, applied torque]: in and out
    torque_limit_nm: float  # the actuator's
    rate_limit_nm_s: float
    encoder: bool
    noise: np.ndarray  # the encoder's standard normal draws, one a tick
    noise_std_rad: float
    resolution_rad: float
    law_id: int
    law_params: np.ndarray
    law_state: np.ndarray
    law_torque_limit_nm: float
    observer_params: np.ndarray
    observer_state: np.ndarray
    stiffness_params: np.ndarray
    stiffness_state: np.ndarray
    port: np.ndarray  # controller_node.road_port's state


class Lines(NamedTuple):
    """The four delay lines, the delays of every tick, and the payload tables."""

    ordered: bool
    reference: LineArrays
    feedback: LineArrays
    command: LineArrays
    sensor: LineArrays
    reference_delays: np.ndarray
    feedback_delays: np.ndarray
    command_delays: np.ndarray
    sensor_delays: np.ndarray
    reference_payload: np.ndarray  # (n, REF_COLUMNS)
    feedback_payload: np.ndarray  # (n, FB_COLUMNS)
    sensor_payload: np.ndarray  # (n, SENSE_COLUMNS)


class Recorded(NamedTuple):
    """What the loop records at each tick t_k (before the period's physics)."""

    time: np.ndarray
    handwheel_angle: np.ndarray
    handwheel_velocity: np.ndarray
    intended_angle: np.ndarray
    intended_velocity: np.ndarray
    driver_torque: np.ndarray
    motor_torque: np.ndarray
    felt_road: np.ndarray  # the road part the motor rendered (resisting)
    sent_estimate: np.ndarray  # g d_hat of the feedback sample in use at the hand-wheel
    road_energy: np.ndarray  # the road port's W (+ the credit received)
    road_dissipated: np.ndarray
    stop_energy: np.ndarray  # the end-stop port's W
    stop_dissipated: np.ndarray
    vehicle_energy: np.ndarray  # the vehicle port's W
    wheel_angle: np.ndarray
    wheel_velocity: np.ndarray
    reference_angle: np.ndarray  # what the law tracked
    rack_torque: np.ndarray  # the true load: d_road, or the thesis's i_rc F_rack + tau_a
    rack_estimate: np.ndarray  # the vehicle's d_hat now
    lateral_acceleration: np.ndarray  # a_y (NaN without the road)
    applied_torque: np.ndarray


@njit
def _newest(line: LineArrays, t: float) -> int:
    """The payload row of the newest packet the line delivered by t (-1 before any)."""
    buf, hdr = line
    if not line_receive(buf, hdr, t):
        return -1
    return int(hdr[CUR_SEQ]) - 1


@njit
def run_bilateral(
    settings: LoopSettings,
    hand: HandwheelArrays,
    vehicle: VehicleArrays,
    estimator: EstimatorArrays,
    lines: Lines,
    rec: Recorded,
) -> tuple[int, bool]:
    """Run up to n ticks; (ticks done, diverged)."""
    n, ts, substeps = settings.ticks, settings.period_s, settings.substeps
    h = ts / substeps
    mode, impedance = settings.passivity, settings.wave_impedance
    hw, feel, intention, grips, hw_port = hand.model, hand.feel, hand.intention, hand.grips, hand.port
    plant, road, wheel_port = vehicle.plant, vehicle.road, vehicle.port
    law_params, law_state = vehicle.law_params, vehicle.law_state
    obs_params, obs_state = vehicle.observer_params, vehicle.observer_state
    k_params, k_state = vehicle.stiffness_params, vehicle.stiffness_state
    kf_state, kf_model = estimator.state, estimator.model
    ref_pay, fb_pay, sense_pay = lines.reference_payload, lines.feedback_payload, lines.sensor_payload
    cmd_buf, cmd_hdr = lines.command
    th_h, w_h, a_h = hand.state[0], hand.state[1], hand.state[2]
    th, w, vy, r, applied = vehicle.state[0], vehicle.state[1], vehicle.state[2], vehicle.state[3], vehicle.state[4]
    fb_row_seen, fb_arrival = -1, 0.0
    sample_row_seen, last_sample_stamp = -1, math.nan
    d_hat, k_hat = 0.0, 0.0
    done, diverged = n, False
    for k in range(n):
        t = settings.start_s + k * ts
        arms_k = Arms(grips[0, k], grips[1, k], grips[2, k], intention[0, k], intention[1, k])
        # 1. the hand-wheel side
        fb = _newest(lines.feedback, t)
        if fb >= 0 and fb != fb_row_seen:
            fb_row_seen, fb_arrival = fb, t
        if fb >= 0:
            estimate, stiffness, wheel_seen = fb_pay[fb, FB_ESTIMATE], fb_pay[fb, FB_STIFFNESS], fb_pay[fb, FB_ANGLE]
            credit, wave_e = fb_pay[fb, FB_CREDIT], fb_pay[fb, FB_WAVE_E]
            echo, held = fb_pay[fb, FB_STAMP], t - fb_arrival
        else:
            estimate, stiffness, wheel_seen, credit, wave_e = 0.0, 0.0, th_h, 0.0, 0.0
            echo, held = math.nan, 0.0
        motor, felt = operator_feel(
            hw_port, mode, impedance, feel, hw.motor_torque_limit_nm, th_h, w_h, estimate, stiffness, wheel_seen,
            credit, wave_e, ts,
        )  # fmt: skip
        ref_pay[k, REF_ANGLE], ref_pay[k, REF_VELOCITY], ref_pay[k, REF_ACCELERATION] = th_h, w_h, a_h
        ref_pay[k, REF_STAMP], ref_pay[k, REF_ECHO], ref_pay[k, REF_HELD] = t, echo, held
        ref_pay[k, REF_GAIN] = feel.gain
        ref_pay[k, REF_WAVE], ref_pay[k, REF_WAVE_E] = hw_port[HANDWHEEL_WAVE_TX], hw_port[HANDWHEEL_WAVE_TX + 1]
        line_send(lines.reference[0], lines.reference[1], t, lines.reference_delays[k], lines.ordered, 0.0, 0.0,
                  -math.inf)  # fmt: skip
        rec.time[k], rec.handwheel_angle[k], rec.handwheel_velocity[k] = t, th_h, w_h
        rec.intended_angle[k], rec.intended_velocity[k] = intention[0, k], intention[1, k]
        rec.driver_torque[k] = arm_torque(arms_k, th_h, w_h)
        rec.motor_torque[k], rec.felt_road[k] = motor, felt
        rec.sent_estimate[k] = feel.gain * estimate if fb >= 0 else math.nan
        rec.road_energy[k] = port_energy(hw_port[ROAD_PORT : ROAD_PORT + PORT_SLOTS]) + credit
        rec.road_dissipated[k] = hw_port[ROAD_PORT + 2]
        rec.stop_energy[k] = port_energy(hw_port[STOP_PORT : STOP_PORT + PORT_SLOTS])
        rec.stop_dissipated[k] = hw_port[STOP_PORT + 2]
        # 2. the vehicle side: the wheel's sample
        if vehicle.encoder:
            sense_pay[k, SENSE_ANGLE] = encoder_reading(th, vehicle.noise[k], vehicle.noise_std_rad,
                                                        vehicle.resolution_rad)  # fmt: skip
            sense_pay[k, SENSE_VELOCITY] = math.nan
        else:
            sense_pay[k, SENSE_ANGLE], sense_pay[k, SENSE_VELOCITY] = th, w
        sense_pay[k, SENSE_TORQUE] = applied
        line_send(lines.sensor[0], lines.sensor[1], t, lines.sensor_delays[k], lines.ordered, 0.0, 0.0, -math.inf)
        sample = _newest(lines.sensor, t)
        m_angle, m_velocity = math.nan, math.nan
        if sample >= 0:
            fresh = sample != sample_row_seen
            reading, reported_torque = sense_pay[sample, SENSE_ANGLE], sense_pay[sample, SENSE_TORQUE]
            if vehicle.encoder:
                m_angle, m_velocity = estimator_step(kf_state, kf_model, reading, fresh, reported_torque, ts)
            else:
                m_angle, m_velocity = reading, sense_pay[sample, SENSE_VELOCITY]
            if fresh:
                stamp = float(sample) * ts + settings.start_s  # the sample's stamp (sent at its tick)
                interval = ts if math.isnan(last_sample_stamp) else stamp - last_sample_stamp
                sample_row_seen, last_sample_stamp = sample, stamp
                d_hat = rack_observer_update(obs_state, obs_params, m_velocity, reported_torque, interval)
                k_hat = stiffness_update(k_state, k_params, m_angle, d_hat, interval)
        # the reference, the law
        ref = _newest(lines.reference, t)
        ref_angle = math.nan
        if ref >= 0 and sample >= 0:
            gain = ref_pay[ref, REF_GAIN]
            effort = gain * d_hat
            age = echo_age(t, ref_pay[ref, REF_ECHO], ref_pay[ref, REF_HELD])
            ref_angle, ref_velocity, ref_acceleration = vehicle_reference(
                wheel_port, mode, impedance, settings.wave_smoothing_s, settings.preview_cap_s, ref_pay[ref, REF_ANGLE],
                ref_pay[ref, REF_VELOCITY], ref_pay[ref, REF_ACCELERATION], age, ref_pay[ref, REF_WAVE],
                ref_pay[ref, REF_WAVE_E], effort, ts,
            )  # fmt: skip
            torque, _ = law_step(vehicle.law_id, law_params, law_state, m_angle, m_velocity, ref_angle,
                                 ref_velocity, ref_acceleration, ts)  # fmt: skip
            torque, _ = limit_torque(torque, vehicle.law_torque_limit_nm)
            line_send(cmd_buf, cmd_hdr, t, lines.command_delays[k], lines.ordered, torque, 0.0, -math.inf)
            credit_out = observe_road(wheel_port, effort, m_velocity, ts)
        else:
            credit_out = wheel_port[PORT_SLOTS]
        fb_pay[k, FB_ESTIMATE], fb_pay[k, FB_STIFFNESS], fb_pay[k, FB_STAMP] = d_hat, k_hat, t
        fb_pay[k, FB_ANGLE] = m_angle if sample >= 0 else 0.0
        fb_pay[k, FB_VELOCITY] = m_velocity
        fb_pay[k, FB_CREDIT] = credit_out
        fb_pay[k, FB_WAVE_E] = wheel_port[VEHICLE_WAVE_TX + WAVE_ENERGY]  # eq. W6 needs the energy alone
        line_send(lines.feedback[0], lines.feedback[1], t, lines.feedback_delays[k], lines.ordered, 0.0, 0.0,
                  -math.inf)  # fmt: skip
        rec.vehicle_energy[k] = port_energy(wheel_port[:PORT_SLOTS])
        rec.wheel_angle[k], rec.wheel_velocity[k], rec.reference_angle[k] = th, w, ref_angle
        rec.rack_estimate[k] = d_hat
        if vehicle.road_enabled:
            rec.rack_torque[k] = single_track(road, th, vy, r)[2]
            rec.lateral_acceleration[k] = lateral_acceleration(road, th, vy, r)
        else:
            rec.rack_torque[k] = disturbance(plant, t)
            rec.lateral_acceleration[k] = math.nan
        # 3. physics over the period
        for j in range(substeps):
            t_sub = t + j * h
            _, applied = actuate(cmd_buf, cmd_hdr, t_sub, applied, vehicle.torque_limit_nm, vehicle.rate_limit_nm_s, h)
            if j == 0:
                rec.applied_torque[k] = applied
            if vehicle.road_enabled:
                th, w, vy, r = road_rk4_step(plant, road, th, w, vy, r, applied, h)
            else:
                th, w = rk4_step(plant, th, w, t_sub, applied, h)
            th_h, w_h = handwheel_rk4_step(hw, arms_k, th_h, w_h, motor, h)
        a_h = handwheel_acceleration(hw, arms_k, th_h, w_h, motor)
        if not (abs(w) < settings.divergence_rad_s and abs(w_h) < settings.divergence_rad_s):  # also catches NaN
            done, diverged = k + 1, True
            break
    hand.state[0], hand.state[1], hand.state[2] = th_h, w_h, a_h
    vehicle.state[0], vehicle.state[1], vehicle.state[2], vehicle.state[3], vehicle.state[4] = th, w, vy, r, applied
    return done, diverged
