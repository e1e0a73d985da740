"""Signals exchanged between the cores: reference, measurement, control output.

Pure data, no I/O. Every core (plant, controllers, reference sources, simulator)
speaks these types, so ``sim`` and the Zenoh nodes wire the same objects.
Angles in rad, velocities in rad/s, accelerations in rad/s^2, torques in Nm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

ACTUATOR_TORQUE_LIMIT_NM = 40.0  # the wheel actuator's limit (wheel_node.actuator), which the law must know too


@dataclass(frozen=True, slots=True)
class Reference:
    """Desired pinion angle theta^d and its first two time derivatives."""

    angle: float
    velocity: float = 0.0
    acceleration: float = 0.0


@dataclass(frozen=True, slots=True)
class WheelSample:
    """The wheel sample a measurement comes from, and what the wheel reported with it (its clock, its readings).

    The wheel stamps each sample and reports, with it, the sample answered by
    the command in force and that command's measured loop delay (sample ->
    actuation). A law that compensates the delay (``predictor``) reads these;
    the others ignore them. ``sensor_angle`` is the raw reading (the encoder's,
    or the exact angle), ``sensor_velocity`` the exact velocity where the state
    is measured (the thesis's feedback), else NaN. ``age_s`` is the sample's age
    when the controller answered it, known only where the controller's clock is
    the wheel's (offline, or nodes on one host); NaN when unknown.
    """

    seq: int
    stamp_s: float
    sensor_angle: float
    sensor_velocity: float = math.nan
    applied_sample_seq: int = 0  # 0: no command applied yet
    applied_loop_delay_s: float = 0.0
    engaged: bool = True  # False while the wheel waits or is in its safe state: the torque is not ours
    age_s: float = math.nan


@dataclass(frozen=True, slots=True)
class Measurement:
    """What the controller knows of the plant: angle and (estimated) velocity, and the sample (optional)."""

    angle: float
    velocity: float
    sample: WheelSample | None = None


@dataclass(frozen=True, slots=True)
class Diagnostics:
    """One controller step's internals, returned instead of logged.

    ``surface`` is the law's sliding variable (r for chapter 2, s for chapter 3,
    the error for PID); ``gains`` the adaptive gains after the step;
    ``saturated`` is True when the torque limit clipped the command.
    """

    surface: float
    gains: dict[str, float] = field(default_factory=dict)
    saturated: bool = False


@dataclass(frozen=True, slots=True)
class ControlOutput:
    """Torque command tau (Nm) and the diagnostics of the step that made it."""

    torque: float
    diagnostics: Diagnostics
