"""The passivity layer against its equations: the observer's energy, the controller, the credit, the waves."""

from __future__ import annotations

import math

import numpy as np
import pytest

from foundation.port_energy import DISSIPATED, E_IN, E_OUT, new_port, passivity_code, port_energy, port_work
from foundation.tdpa import passivity_control, road_credit
from foundation.wave_variables import (
    ENERGY,
    INTEGRAL,
    backward_wave,
    forward_wave,
    new_wave,
    operator_effort,
    vehicle_velocity,
    wave_position,
    wave_receive,
    wave_render,
    wave_send,
)


def test_the_observer_counts_the_energy_of_a_known_port_signal():
    """f = F sin(w t), v = V sin(w t + phi): P = (F V / 2)(cos phi - cos(2 w t + phi)), integrated by hand."""
    force, speed, omega, phi, periods, dt = 2.0, 1.5, 3.0, 0.7, 4, 1e-5
    port = new_port()
    for k in range(round(periods * 2.0 * math.pi / omega / dt)):
        t = k * dt
        port_work(port, force * math.sin(omega * t) * speed * math.sin(omega * t + phi) * dt)  # eq. (E0')
    c = math.cos(phi)
    a = math.acos(c)
    energy_in = periods * force * speed / (2.0 * omega) * (c * (2.0 * math.pi - 2.0 * a) + 2.0 * math.sin(a))
    net = periods * force * speed * c * math.pi / omega
    assert port_energy(port) == pytest.approx(net, rel=1e-4)
    assert port[E_IN] == pytest.approx(energy_in, rel=1e-4)
    assert port[E_OUT] == pytest.approx(energy_in - net, rel=1e-4)


def test_the_exact_observer_counts_a_held_effort_times_the_motion():
    """Eq. (E0): a zero-order-held spring f(n) = k x(n) over x(n) sums to k x(N)^2 / 2 - k sum (x(n) - x(n-1))^2 / 2,
    short of the k x(N)^2 / 2 a spring holds: the held spring gives back more than it took (it is active)."""
    k, dt = 50.0, 1e-3
    x = 0.2 * np.sin(np.arange(3001) * dt * 2.0)
    port = new_port()
    for n in range(1, len(x)):
        port_work(port, k * x[n - 1] * (x[n] - x[n - 1]))
    by_hand = 0.5 * k * (x[-1] ** 2 - x[0] ** 2) - 0.5 * k * float(np.sum(np.diff(x) ** 2))
    assert port_energy(port) == pytest.approx(by_hand, rel=1e-9)
    assert port_energy(port) < 0.5 * k * x[-1] ** 2


def test_the_controller_keeps_a_negative_damper_passive():
    """f = -c v generates c v^2: the controller takes it all back, W stays at 0, and counts it dissipated."""
    c, dt = 3.0, 1e-3
    raw, controlled = new_port(), new_port()
    generated = 0.0
    for k in range(5000):
        v = math.sin(k * dt)
        port_work(raw, -c * v * v * dt)
        f = passivity_control(controlled, 0.0, -c * v, v, dt)
        port_work(controlled, f * v * dt)
        generated += c * v * v * dt
        assert port_energy(controlled) >= -1e-12
    assert port_energy(raw) == pytest.approx(-generated, rel=1e-12)
    assert controlled[DISSIPATED] == pytest.approx(generated, rel=1e-9)


def delayed_spring(controlled: bool, delay_s: float = 0.1, seconds: float = 8.0) -> tuple[float, float, float]:
    """A free wheel (J) on a spring rendered a delay late, f = K th(t - T): (max kinetic energy, least W, start)."""
    inertia, stiffness, dt = 0.05, 4.0, 1e-3
    history = [0.0] * round(delay_s / dt)
    th, w = 0.0, 2.0
    start = 0.5 * inertia * w * w
    port = new_port()
    kinetic, least = start, 0.0
    for _ in range(round(seconds / dt)):
        history.append(th)
        f = stiffness * history.pop(0)
        if controlled:
            f = passivity_control(port, 0.0, f, w, dt)
        port_work(port, f * w * dt)
        least = min(least, port_energy(port))
        w -= dt * f / inertia
        th += dt * w
        kinetic = max(kinetic, 0.5 * inertia * w * w)
    return kinetic, least, start


def test_the_controller_keeps_a_deliberately_active_port_passive():
    grown, _, start = delayed_spring(controlled=False)
    assert grown > 10.0 * start  # the delayed spring pumps energy into the wheel
    kept, least, start = delayed_spring(controlled=True)
    assert least >= -1e-12  # the far side never gives back more than it took, as its observer counts
    assert kept < 1.5 * start  # the wheel's energy stays that of its start (the sampled count misses f^2 dt^2 / 2J)


def test_the_controller_only_cuts_an_output_to_at_most_none():
    port = new_port()
    port[E_IN] = 0.0
    assert passivity_control(port, 0.0, 2.0, 1.0, 1e-3) == 2.0  # an input passes
    cut = passivity_control(port, 0.0, -2.0, 1.0, 1e-3)  # an output with nothing held: cut to none
    assert cut == pytest.approx(0.0, abs=1e-12)
    port[E_IN] = 1e-3
    partly = passivity_control(new_port() + np.array([1e-3, 0.0, 0.0]), 0.0, -2.0, 1.0, 1e-3)
    assert partly == pytest.approx(-1.0, rel=1e-9)  # what is held (1 mJ) is let out: 1 Nm x 1 rad/s x 1 ms
    assert passivity_control(new_port(), 5e-3, -2.0, 1.0, 1e-3) == -2.0  # a credit lets it all out


def test_the_credit_never_decreases():
    sent = 0.0
    for net in (-1.0, 0.5, 0.2, 0.8, -3.0):
        new = road_credit(sent, net)
        assert new >= sent and new >= net
        sent = new
    assert sent == 0.8


def test_the_modes_have_codes():
    assert [passivity_code(m) for m in ("none", "tdpa", "wave")] == [0, 1, 2]
    with pytest.raises(ValueError):
        passivity_code("magic")


# --- wave variables ---------------------------------------------------------------------------------------


def test_the_wave_transform_carries_power():
    b, f, v = 0.8, 1.3, -0.4
    u, w = forward_wave(b, f, v), (f - b * v) / math.sqrt(2.0 * b)
    assert f * v == pytest.approx(0.5 * (u * u - w * w), rel=1e-12)  # eq. (W1)
    assert operator_effort(b, v, w) == pytest.approx(f, rel=1e-12)  # eq. (W2)


def test_the_matched_vehicle_side_returns_the_rack_torque_alone_and_holds_still_under_it():
    b, force = 0.8, 2.5
    assert backward_wave(b, force) == pytest.approx(force / math.sqrt(2.0 * b))
    # at rest the hand-wheel's forward wave is the returned one (eq. W2): u = w, and the vehicle stays still
    u = forward_wave(b, operator_effort(b, 0.0, backward_wave(b, force)), 0.0)
    assert vehicle_velocity(b, u, force) == pytest.approx(0.0, abs=1e-12)
    assert operator_effort(b, 0.0, backward_wave(b, force)) == pytest.approx(force)  # the driver feels F
    assert wave_position(b, 0.3, 0.0, 0.0) == 0.3


def test_a_wave_through_a_constant_delay_comes_out_delayed_and_whole():
    dt, lag = 1e-3, 37
    sender, receiver = new_wave(), new_wave()
    sent: list[tuple[float, float]] = []
    out = []
    for k in range(3000):
        wave_send(sender, math.sin(0.01 * k) + 0.3 * math.cos(0.05 * k), dt)
        sent.append((sender[INTEGRAL], sender[ENERGY]))
        integral, energy = sent[k - lag] if k >= lag else (0.0, 0.0)
        out.append(wave_receive(receiver, integral, energy, 0.0, dt))
    expected = [math.sin(0.01 * (k - lag)) + 0.3 * math.cos(0.05 * (k - lag)) for k in range(lag, 3000)]
    assert np.allclose(out[lag:], expected, atol=1e-6)


def test_a_wave_under_jitter_and_loss_never_carries_more_energy_than_was_sent():
    rng = np.random.default_rng(3)
    dt = 1e-3
    sender, receiver = new_wave(), new_wave()
    arrivals: list[tuple[float, int, float, float]] = []
    newest = (-1, 0.0, 0.0)
    for k in range(4000):
        wave_send(sender, math.sin(0.02 * k) * 2.0, dt)
        if rng.random() > 0.2:  # a fifth of the packets lost
            arrivals.append((k + rng.uniform(20, 120), k, sender[INTEGRAL], sender[ENERGY]))
        for a in [a for a in arrivals if a[0] <= k]:
            arrivals.remove(a)
            if a[1] > newest[0]:  # the newest value wins
                newest = (a[1], a[2], a[3])
        wave_receive(receiver, newest[1], newest[2], 0.03, dt)
        assert receiver[ENERGY] <= newest[2] + 1e-12
    assert receiver[INTEGRAL] == pytest.approx(newest[1], abs=0.05)  # and the motion catches up


def sent_waves(steps: int, dt: float) -> tuple[list[float], list[float]]:
    """A backward wave and the sender's energy after each period (eq. W1's u^2 / 2 summed)."""
    sender, waves, energies = new_wave(), [], []
    for k in range(steps):
        waves.append(2.0 * math.sin(0.02 * k) + 0.5 * math.cos(0.11 * k))
        wave_send(sender, waves[-1], dt)
        energies.append(sender[ENERGY])
    return waves, energies


def test_the_newest_wave_through_a_constant_delay_is_rendered_whole_and_at_once():
    dt, lag = 1e-3, 37
    waves, energies = sent_waves(3000, dt)
    receiver = new_wave()
    for k in range(lag, 3000):
        rendered, withheld = wave_render(receiver, waves[k - lag], energies[k - lag], dt)
        assert rendered == waves[k - lag] and withheld == 0.0  # eq. (W6): no lag, nothing withheld


def test_the_rendered_wave_under_jitter_and_loss_never_carries_more_energy_than_was_sent():
    rng = np.random.default_rng(5)
    dt = 1e-3
    waves, energies = sent_waves(4000, dt)
    receiver = new_wave()
    arrivals: list[tuple[float, int]] = []
    newest, withheld_sum, cut_periods = -1, 0.0, 0
    for k in range(4000):
        if rng.random() > 0.2:  # a fifth of the packets lost, the rest 20-120 periods late, reordered
            arrivals.append((k + rng.uniform(20, 120), k))
        for a in [a for a in arrivals if a[0] <= k]:
            arrivals.remove(a)
            newest = max(newest, a[1])  # the newest value wins
        if newest < 0:
            continue
        before = receiver[ENERGY]
        rendered, withheld = wave_render(receiver, waves[newest], energies[newest], dt)
        assert receiver[ENERGY] <= energies[newest] * (1.0 + 1e-12)  # passive: out <= in
        assert receiver[ENERGY] - before == pytest.approx(0.5 * rendered**2 * dt)
        assert withheld == pytest.approx(0.5 * (waves[newest] ** 2 - rendered**2) * dt) and withheld >= 0.0
        assert abs(rendered) <= abs(waves[newest]) and rendered * waves[newest] >= 0.0  # cut, never turned
        withheld_sum += withheld
        cut_periods += withheld > 0.0
    assert 0 < cut_periods < 4000 // 4  # the bound acts, in a minority of periods
