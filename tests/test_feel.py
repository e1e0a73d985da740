"""The feel law (eq. F1-F6) and what the hand-wheel's motor renders of it (``handwheel_node.bilateral``)."""

from __future__ import annotations

import math

import pytest

from foundation.port_energy import PASSIVITY_NONE, PASSIVITY_TDPA, PASSIVITY_WAVE, PORT_SLOTS, port_energy
from handwheel_node.bilateral import ROAD_PORT, STOP_PORT, new_operator_port, operator_feel
from handwheel_node.feel import FeelParams, end_stop_feel, feel_coefficients, road_feel, shaping_feel

FEEL = feel_coefficients(FeelParams())


def test_the_plain_feel_is_the_scaled_estimate_and_the_predictive_one_extrapolates_by_the_stiffness():
    assert road_feel(FEEL, 5.0, 7.0, 0.2, 0.5) == pytest.approx(0.3 * 5.0)  # eq. (F1), (F5)
    predictive = feel_coefficients(FeelParams(kind="predictive"))
    assert road_feel(predictive, 5.0, 7.0, 0.2, 0.5) == pytest.approx(0.3 * (5.0 + 7.0 * (0.5 - 0.2)))  # eq. (F6)


def test_the_shaping_is_a_saturating_centring_a_damping_and_a_friction():
    p = FeelParams()
    w = 0.3
    friction = p.friction_nm * math.tanh(w / p.friction_velocity_rad_s)
    assert shaping_feel(FEEL, 0.4, w) == pytest.approx(p.centring_nm_rad * 0.4 + p.damping_nms_rad * w + friction)
    far = shaping_feel(FEEL, 5.0, 0.0)
    assert far == pytest.approx(p.centring_max_nm)  # eq. (F3): the centring saturates at C


def test_the_end_stop_feel_pushes_back_beyond_its_angle_only():
    p = FeelParams()
    assert end_stop_feel(FEEL, p.end_stop_rad - 0.1, 0.0) == 0.0
    assert end_stop_feel(FEEL, p.end_stop_rad + 0.01, 0.0) == pytest.approx(p.end_stop_stiffness_nm_rad * 0.01)
    assert end_stop_feel(FEEL, -p.end_stop_rad - 0.01, 0.0) == pytest.approx(-p.end_stop_stiffness_nm_rad * 0.01)


def render(
    mode: int, estimate: float, angle: float = 0.0, velocity: float = 0.0, limit: float = 8.0, wave_energy: float = 0.0
):
    state = new_operator_port()
    feel = operator_feel(state, mode, 0.8, FEEL, limit, angle, velocity, estimate, 0.0, 0.0, 0.0, wave_energy, 1e-3)
    return feel, state


def test_the_motor_renders_the_feel_and_the_road_gets_what_the_limit_leaves():
    (motor, felt), _ = render(PASSIVITY_NONE, 10.0, angle=0.1)
    shape = shaping_feel(FEEL, 0.1, 0.0)
    assert felt == pytest.approx(0.3 * 10.0) and motor == pytest.approx(-(felt + shape))  # eq. (F4)
    (motor, felt), _ = render(PASSIVITY_NONE, 100.0, angle=8.55, limit=8.0)  # together they exceed the limit
    stop = end_stop_feel(FEEL, 8.55, 0.0)
    assert motor == pytest.approx(-8.0)
    assert felt == pytest.approx(8.0 - stop - FeelParams().centring_max_nm)  # the end stop first, the road last
    (_, felt), _ = render(PASSIVITY_NONE, 100.0, angle=8.6, limit=8.0)  # the end stop alone takes all of it
    assert felt == 0.0


def test_the_road_port_counts_the_rendered_road_torque_and_tdpa_cuts_an_output():
    (_, felt), state = render(PASSIVITY_NONE, 10.0, velocity=-1.0)  # pushing the wheel along its motion
    assert state[ROAD_PORT + 1] == pytest.approx(felt * 1.0 * 1e-3)  # E_out, eq. (E0')
    (_, cut), state = render(PASSIVITY_TDPA, 10.0, velocity=-1.0)  # the port holds nothing: no output at all
    assert cut == pytest.approx(0.0, abs=1e-12) and state[ROAD_PORT + 2] == pytest.approx(felt * 1e-3)
    assert state[STOP_PORT] == state[STOP_PORT + 1] == 0.0


def test_the_wave_mode_renders_the_backward_wave_and_counts_its_damping_as_the_feels():
    (motor, felt), _ = render(PASSIVITY_WAVE, 10.0, velocity=0.5)
    b, damping = 0.8, FeelParams().damping_nms_rad
    assert felt == pytest.approx(0.0)  # no backward wave received yet: no road torque
    shape = shaping_feel(FEEL, 0.0, 0.5) - damping * 0.5 + b * 0.5  # b stands in for b_f
    assert motor == pytest.approx(-shape)


def test_the_wave_mode_renders_the_newest_wave_within_the_energy_received_and_the_port_stays_passive():
    b, dt, estimate = 0.8, 1e-3, 10.0
    wave = 0.3 * estimate / math.sqrt(2.0 * b)  # eq. W3's w_v of g d_hat, g = 0.3
    (_, felt), state = render(PASSIVITY_WAVE, estimate, velocity=1.0, wave_energy=0.5 * wave**2 * dt)
    assert felt == pytest.approx(0.3 * estimate)  # eq. (W6): whole, at once; it resists the motion (W > 0)
    assert state[ROAD_PORT + 2] == 0.0
    (_, felt), state = render(PASSIVITY_WAVE, estimate, velocity=1.0, wave_energy=0.125 * wave**2 * dt)
    assert felt == pytest.approx(0.5 * 0.3 * estimate)  # a quarter of the energy: half the wave
    assert state[ROAD_PORT + 2] == pytest.approx(0.5 * (wave**2 - (wave / 2) ** 2) * dt)  # withheld: dissipated
    (_, felt), state = render(PASSIVITY_WAVE, estimate, velocity=-1.0, wave_energy=0.5 * wave**2 * dt)
    # along the motion with an empty port, TDPA's controller (T1-T3) cuts the channel's whole effort
    # f_h = b th_h' + sqrt(2b) w_h to nothing: the rack part felt is what is left of it, -b th_h'
    assert felt == pytest.approx(-b * -1.0)
    assert port_energy(state[ROAD_PORT : ROAD_PORT + PORT_SLOTS]) == pytest.approx(0.0, abs=1e-15)
