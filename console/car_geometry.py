"""Where the car's moving parts sit: the console draws them there, recordings give Foxglove the same frames.

The car's frame: origin at the rear axle on the ground, x forward, y left, z up;
lengths in metres. The hand-wheel turns about the steering column, which leans
back ``column_tilt_rad`` from the horizontal; the pinion sits at the rack's
centre and turns about the vertical; the front wheels steer about the vertical
through their centres.
"""

from __future__ import annotations

from dataclasses import dataclass

from console.bicycle import BicycleParams

Point = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class CarGeometry:
    wheelbase_m: float = BicycleParams().wheelbase_m
    half_track_m: float = 0.85
    wheel_radius_m: float = 0.36
    rack_setback_m: float = 0.25  # rack (with the pinion at its centre) behind the front axle
    rack_height_m: float = 0.5
    handwheel_lateral_m: float = 0.45  # driver's side (left)
    handwheel_height_m: float = 2.4
    column_tilt_rad: float = 0.45  # the hand-wheel's plane leans back this much from the vertical

    def front_wheels(self) -> dict[str, Point]:
        return {
            "front_left": (self.wheelbase_m, self.half_track_m, self.wheel_radius_m),
            "front_right": (self.wheelbase_m, -self.half_track_m, self.wheel_radius_m),
        }

    def rear_wheels(self) -> dict[str, Point]:
        return {
            "rear_left": (0.0, self.half_track_m, self.wheel_radius_m),
            "rear_right": (0.0, -self.half_track_m, self.wheel_radius_m),
        }

    @property
    def rack_centre(self) -> Point:
        return (self.wheelbase_m - self.rack_setback_m, 0.0, self.rack_height_m)

    @property
    def handwheel_centre(self) -> Point:
        return (self.wheelbase_m / 2, self.handwheel_lateral_m, self.handwheel_height_m)
