"""The vehicle side of a bilateral hand-wheel, live: the reference previewed, the road's feedback per sample.

No clock, no I/O: the controller node (``controller_node.node`` with ``--handwheel bilateral``) passes the
hand-wheel's port messages, its references, each wheel sample with the command the core answered it with,
and monotonic times. The same kernels as the offline loop's step 2 (``sim.bilateral_loop``):

- the reference: the hand-wheel's angle previewed over its age, th_ref = th_h + min(a, a_max) th_h' (eq. A2
  of ``controller_node.reference_preview``), a = (t_now - t_v - t_hold) / 2 from the echo of the newest
  ``HandwheelPort`` (eq. A1: t_v the stamp of the feedback it echoes, this node's clock; t_hold how long the
  hand-wheel held it, its clock), t_now the port message's arrival: the port comes less often than the
  reference (``handwheel_node.bilateral_node.PORT_PERIODS``), and the round trip it measures is the one it
  closes, held until the next; a = 0 before an echo. The horizon the preview uses moves towards the
  measured a at most ``AGE_SLEW`` seconds per second, so the previewed reference never jumps (at the first
  echo a steps from 0 to the round trip's half, and the controller's stream supervision refuses a reference
  that jumps: ``controller_node.supervision``); the offline loop steps it. With the passivity layer ``wave``
  (the newest port's) the reference is the wave channel's instead (``controller_node.road_port.vehicle_reference``,
  eq. W3-W5, the offline loop's kernel over the interval between references, the port's forward wave and
  F = g d_hat), joined at the first wave port (``join_wave``);
- per wheel sample, over the interval h between sample stamps (the wheel's clock): the rack observer
  (``controller_node.estimation.rack_torque``, eq. R1-R2) from the estimated velocity and the torque the
  wheel reports applying, the rack stiffness (eq. K1-K2), and the road port (``controller_node.road_port``:
  effort F = g d_hat with the feel gain g of the newest port message, eq. E1 and T4's credit);
- the feedback (``RoadFeedback``): d_hat, k_hat, the sample's angle and velocity, the credit, the port's W,
  the backward wave's integral and energy, stamped with this node's clock.

A sample the core answered with no command (no reference, a stream withheld) leaves the estimates as they are;
the feedback still goes out, so the hand-wheel keeps its echo.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from controller_node.estimation.rack_stiffness import STIFFNESS_SLOTS, StiffnessParams, stiffness_update
from controller_node.estimation.rack_torque import OBSERVER_SLOTS, RackObserverParams, rack_observer_update
from controller_node.reference_preview import PreviewParams, echo_age
from controller_node.road_port import CREDIT, WAVE_TX, join_wave, new_vehicle_port, observe_road, vehicle_reference
from foundation.messages import HandwheelCommand, HandwheelPort, RoadFeedback, TorqueCommand, WheelState
from foundation.port_energy import PORT_SLOTS, PassivityMode, passivity_code, port_energy
from foundation.wave_variables import ENERGY, WAVE_IMPEDANCE_NMS, WAVE_SMOOTHING_S

NS = 1_000_000_000
AGE_SLEW = 1.0  # s/s: the previewed angle moves at most (1 + AGE_SLEW) times the hand-wheel's rate


@dataclass(frozen=True, slots=True)
class RoadPortParams:
    observer: RackObserverParams = field(default_factory=RackObserverParams)
    stiffness: StiffnessParams = field(default_factory=StiffnessParams)
    preview: PreviewParams = field(default_factory=PreviewParams)
    wave_impedance_nms: float = WAVE_IMPEDANCE_NMS  # b: the hand-wheel's (handwheel_node.operator_loop)
    wave_smoothing_s: float = WAVE_SMOOTHING_S  # tau_r
    max_dt_s: float = 0.05  # a longer interval between samples or references (a gap) counts as this long


class VehicleRoadPort:
    """The road port of the live controller (module docstring)."""

    def __init__(self, params: RoadPortParams | None = None) -> None:
        self.params = params or RoadPortParams()
        self._observer_params = self.params.observer.vector()
        self._stiffness_params = self.params.stiffness.vector()
        self._observer = np.zeros(OBSERVER_SLOTS)
        self._stiffness = np.zeros(STIFFNESS_SLOTS)
        self._port = new_vehicle_port()
        self._echo: HandwheelPort | None = None
        self._last_stamp_ns: int | None = None
        self._seq = 0
        self.estimate_nm = 0.0  # d_hat
        self.stiffness_nm_rad = 0.0  # k_hat
        self.measured_age_s = 0.0  # a of eq. (A1), from the newest echo
        self.age_s = 0.0  # the horizon the preview uses, slewing towards it
        self._previewed_ns: int | None = None
        self._wave: tuple[float, float, float] | None = None  # the wave channel's reference, once joined

    @property
    def passivity(self) -> PassivityMode:
        """The layer of the newest port message (none before one)."""
        return "none" if self._echo is None else self._echo.passivity

    def on_port(self, port: HandwheelPort, now_ns: int) -> None:
        """A port message arrived at ``now_ns``: its echo gives the age a (eq. A1), held until the next."""
        self._echo = port
        stamp = math.nan if port.echo_stamp_ns == 0 else port.echo_stamp_ns / NS
        self.measured_age_s = float(echo_age(now_ns / NS, stamp, port.held_s))

    def previewed(self, command: HandwheelCommand, now_ns: int) -> HandwheelCommand:
        """The reference the law tracks: ``command``'s angle previewed over the age (eq. A2), its horizon slewed;
        or the wave channel's over the interval since the last reference (eq. W3-W5)."""
        last, self._previewed_ns = self._previewed_ns, now_ns
        interval = 0.0 if last is None else max(now_ns - last, 0) / NS
        step = AGE_SLEW * interval
        self.age_s += min(max(self.measured_age_s - self.age_s, -step), step)
        p, port, mode = self.params, self._echo, self.passivity
        if port is None or mode != "wave":
            self._wave = None
        elif self._wave is None:
            join_wave(self._port, p.wave_impedance_nms, command.angle_rad, port.wave_integral, port.wave_energy_j)
            self._wave = (command.angle_rad, 0.0, 0.0)
        elif interval > 0.0:
            self._wave = vehicle_reference(
                self._port, passivity_code(mode), p.wave_impedance_nms, p.wave_smoothing_s,
                p.preview.horizon_cap_s, command.angle_rad, command.velocity_rad_s, command.acceleration_rad_s2,
                self.age_s, port.wave_integral, port.wave_energy_j, self.feel_gain * self.estimate_nm,
                min(interval, p.max_dt_s),
            )  # fmt: skip
        if self._wave is not None:
            angle, velocity, acceleration = self._wave
            return replace(
                command, angle_rad=float(angle), velocity_rad_s=float(velocity), acceleration_rad_s2=float(acceleration)
            )
        angle, _, _ = vehicle_reference(
            self._port, passivity_code(mode), p.wave_impedance_nms, p.wave_smoothing_s, p.preview.horizon_cap_s,
            command.angle_rad, command.velocity_rad_s, command.acceleration_rad_s2, self.age_s, 0.0, 0.0, 0.0, 0.0,
        )  # fmt: skip
        return replace(command, angle_rad=float(angle))

    def on_sample(self, state: WheelState, command: TorqueCommand | None, now_ns: int) -> RoadFeedback:
        """The estimates and the port over the interval up to ``state`` (answered by ``command``); the feedback."""
        last, self._last_stamp_ns = self._last_stamp_ns, state.stamp_ns
        h = 0.0 if last is None else min(max((state.stamp_ns - last) / NS, 0.0), self.params.max_dt_s)
        velocity = math.nan if command is None else command.estimated_velocity_rad_s
        if command is not None and h > 0.0:
            self.estimate_nm = float(
                rack_observer_update(self._observer, self._observer_params, velocity, state.applied_torque_nm, h)
            )
            self.stiffness_nm_rad = float(
                stiffness_update(self._stiffness, self._stiffness_params, state.measured_angle_rad, self.estimate_nm, h)
            )
            observe_road(self._port, self.feel_gain * self.estimate_nm, velocity, h)
        self._seq += 1
        return RoadFeedback(
            seq=self._seq,
            stamp_ns=now_ns,
            rack_torque_nm=self.estimate_nm,
            rack_stiffness_nm_rad=self.stiffness_nm_rad,
            wheel_angle_rad=state.measured_angle_rad,
            wheel_velocity_rad_s=0.0 if command is None else velocity,
            credit_j=self.credit_j,
            vehicle_energy_j=self.energy_j,
            wave_energy_j=float(self._port[WAVE_TX + ENERGY]),
        )

    @property
    def feel_gain(self) -> float:
        """g of the newest port message (0 before one: no effort, no energy)."""
        return 0.0 if self._echo is None else self._echo.feel_gain

    @property
    def credit_j(self) -> float:
        return float(self._port[CREDIT])

    @property
    def energy_j(self) -> float:
        """W of the vehicle port (eq. E2)."""
        return float(port_energy(self._port[:PORT_SLOTS]))

    def metrics(self) -> dict[str, float]:
        """For the node's status."""
        return {
            "rack_estimate_nm": self.estimate_nm,
            "rack_stiffness_nm_rad": self.stiffness_nm_rad,
            "reference_age_s": self.measured_age_s,
            "preview_horizon_s": self.age_s,
            "vehicle_energy_j": self.energy_j,
            "credit_j": self.credit_j,
        }


def warm_road_port() -> None:
    """Compile (or load) the kernels ``VehicleRoadPort`` calls, on a port thrown away: before the loop."""
    port = VehicleRoadPort()
    port.on_port(HandwheelPort(seq=1, stamp_ns=1, echo_stamp_ns=1, feel_gain=1.0), NS)
    port.previewed(HandwheelCommand(seq=1, stamp_ns=1), NS)
    port.on_port(HandwheelPort(seq=2, stamp_ns=2, echo_stamp_ns=1, feel_gain=1.0, passivity="wave"), NS)
    for k in range(3):
        port.previewed(HandwheelCommand(seq=2 + k, stamp_ns=2 + k), NS + k * 1_000_000)
    command = TorqueCommand(seq=1, stamp_ns=1)
    for seq in (1, 2):
        port.on_sample(WheelState(seq=seq, stamp_ns=seq * 1_000_000), command, NS)
