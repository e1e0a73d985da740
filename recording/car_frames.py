"""The car's moving parts as Foxglove frames, from the wheel state, the hand-wheel command and the console's view.

Frames (parent -> child): ``world -> car`` (the kinematic bicycle driven at the
console's speed by the measured pinion angle: the path the console draws),
``car -> front_left_wheel`` and ``car -> front_right_wheel`` (steered by the
road-wheel angle, the measured pinion angle over the steering ratio),
``car -> pinion`` (the measured pinion angle about the vertical at the rack's
centre), ``car -> handwheel`` (the commanded angle about the tilted column).
Positions come from ``console.car_geometry``, the ones the console draws.
Emitted at ``rate_hz`` of plant time (a 3D view needs no 1 kHz), each set
stamped with the wheel sample's receive time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from console.bicycle import Bicycle, BicycleParams
from console.car_geometry import CarGeometry
from foundation.messages import ConsoleView, HandwheelCommand, WheelState
from recording.foxglove_schemas import about_y, about_z, compose, frame_transform

PARTS = ("car", "front_left_wheel", "front_right_wheel", "pinion", "handwheel")


@dataclass(frozen=True, slots=True)
class FrameSettings:
    rate_hz: float = 50.0  # frame sets per second of plant time
    speed_kmh: float = 30.0  # the console's default speed, until a ConsoleView says otherwise
    steering_ratio: float = BicycleParams().steering_ratio

    def __post_init__(self) -> None:
        if not 0.0 < self.rate_hz <= 1000.0:
            raise ValueError(f"frame rate must be in (0, 1000] Hz, got {self.rate_hz}")


class CarFrames:
    def __init__(self, settings: FrameSettings | None = None, geometry: CarGeometry | None = None) -> None:
        self.settings = settings or FrameSettings()
        self.geometry = geometry or CarGeometry()
        self.speed_kmh = self.settings.speed_kmh
        self.bicycle = Bicycle(BicycleParams(self.geometry.wheelbase_m, self.settings.steering_ratio))
        self._command_rad = 0.0
        self._last_plant_s: float | None = None
        self._next_s = 0.0  # plant time the next frame set is due
        self._column = about_y(-math.pi / 2 + self.geometry.column_tilt_rad)

    def on_view(self, view: ConsoleView) -> None:
        self.speed_kmh = view.speed_kmh
        if view.steering_ratio != self.bicycle.params.steering_ratio:
            self.bicycle.params = BicycleParams(self.geometry.wheelbase_m, view.steering_ratio)

    def on_command(self, command: HandwheelCommand) -> None:
        self._command_rad = command.angle_rad

    def on_state(self, state: WheelState, time_ns: int) -> list[tuple[str, dict[str, Any]]]:
        """(part, FrameTransform) for every part if a frame set is due, else nothing."""
        t, last, period = state.plant_time_s, self._last_plant_s, 1.0 / self.settings.rate_hz
        fresh = last is None or t < last  # the first sample, or a restarted wheel
        if not fresh and t < self._next_s - 1e-9:
            return []
        dt = 0.0 if fresh else t - last  # type: ignore[operator]
        self._next_s = (t if fresh or t - self._next_s >= period else self._next_s) + period  # a grid, no drift
        self._last_plant_s = t
        angle = state.true_angle_rad
        b = self.bicycle
        b.step(self.speed_kmh / 3.6, angle, dt)
        steer = about_z(b.road_wheel_angle(angle))
        g = self.geometry
        wheels = g.front_wheels()
        return [
            ("car", frame_transform(time_ns, "world", "car", (b.x, b.y, 0.0), about_z(b.heading))),
            ("front_left_wheel", frame_transform(time_ns, "car", "front_left_wheel", wheels["front_left"], steer)),
            ("front_right_wheel", frame_transform(time_ns, "car", "front_right_wheel", wheels["front_right"], steer)),
            ("pinion", frame_transform(time_ns, "car", "pinion", g.rack_centre, about_z(angle))),
            (
                "handwheel",
                frame_transform(
                    time_ns, "car", "handwheel", g.handwheel_centre, compose(self._column, about_z(self._command_rad))
                ),
            ),
        ]
