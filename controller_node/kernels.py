"""Every law's kernel by ``law_id``: the one entry the compiled offline loop calls, and the warm-up.

``law_step(law_id, ...)`` branches to the kernel a law class names (its
``kernel`` and ``law_id``); a new law adds its kernel here under a new id.
``warm()`` compiles or loads every kernel (and the registry's laws, the
predictor's prediction and observer among them) before a node engages, so
nothing compiles inside the 1 kHz loop.
"""

from __future__ import annotations

import math

import numpy as np

from controller_node.adaptive import adaptive_step
from controller_node.artdc import artdc_step
from controller_node.asmc import asmc_step
from controller_node.base import limit_torque
from controller_node.pid import pid_step
from controller_node.registry import CONTROLLERS, make_controller
from foundation.jit import njit
from foundation.signals import Measurement, Reference, WheelSample


@njit
def law_step(
    law_id: int,
    params: np.ndarray,
    state: np.ndarray,
    angle: float,
    velocity: float,
    ref_angle: float,
    ref_velocity: float,
    ref_acceleration: float,
    dt: float,
) -> tuple[float, float]:
    """(torque, surface) of the law ``law_id``; advances ``state`` in place."""
    if law_id == 0:
        return adaptive_step(params, state, angle, velocity, ref_angle, ref_velocity, ref_acceleration, dt)
    if law_id == 1:
        return asmc_step(params, state, angle, velocity, ref_angle, ref_velocity, ref_acceleration, dt)
    if law_id == 2:
        return pid_step(params, state, angle, velocity, ref_angle, ref_velocity, ref_acceleration, dt)
    if law_id == 3:
        return artdc_step(params, state, angle, velocity, ref_angle, ref_velocity, ref_acceleration, dt)
    raise ValueError("unknown law_id")


KERNELS = {0: adaptive_step, 1: asmc_step, 2: pid_step, 3: artdc_step}


def warm() -> None:
    """Compile or load every registered law's kernel with the types the classes pass (before a node engages)."""
    for name in CONTROLLERS:
        make_controller(name).step(Measurement(0.1, 0.0), Reference(0.0, 0.0, 0.0), 1e-3)
    limit_torque(1.0, 2.0)
    for velocity in (math.nan, 0.0):  # the predictor's observer and prediction: encoder angle, or exact state
        law = make_controller("predictor")
        for k in range(1, 5):  # each sample reports the previous command applied 2 ms after its sample
            sample = WheelSample(k, k * 1e-3, 0.01 * k, velocity, k - 1, 2e-3)
            law.step(Measurement(0.01 * k, 0.0, sample), Reference(0.1, 0.0, 0.0), 1e-3)
        law.observer.disturbance(0.0)  # its conservative mode's feedforward
