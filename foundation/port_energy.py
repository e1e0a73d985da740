"""The energy through a port of the bilateral loop, as its passivity observer counts it.

A port carries an effort f, the torque with which the far side resists the motion, and a flow v, the motion:
P = f v is the power into the far side. The loop renders f held over each period (a zero-order hold), so the
energy of period n is the held effort times the way the port moved, exactly:

    dE(n) = f(n-1) (x(n) - x(n-1))                                                          eq. (E0)

(x the port's position; Ryu, Kim and Hannaford 2004, "Sampled- and continuous-time passivity and stability of
virtual environments", IEEE Trans. Robotics 20(4), on why the sampled product, the observer of Hannaford and
Ryu 2002, eq. 13, misses the energy a sampled stiff spring makes in the hold), or sampled:

    dE(n) = f(n) v(n) dt                                                                    eq. (E0')

which is what a passivity controller acting on the period to come can hold W to exactly (``foundation.tdpa``).
The energy is split into what
flows in and what flows out, as the time-delay power network counts it (Ryu, Artigas and Preusche 2010,
"A passive bilateral control scheme for a teleoperator with time-varying communication delay", Mechatronics
20(7); Artigas, Ryu, Preusche and Hirzinger 2011, "Network representation and passivity of delayed
teleoperation systems", IROS):

    E_in(n)  = E_in(n-1)  + max(0,  dE(n))                                                   eq. (E1)
    E_out(n) = E_out(n-1) + max(0, -dE(n))
    W(n)     = E_in(n) - E_out(n)                                                           eq. (E2)

W is the energy the far side absorbed: it is passive (it returns no more than it was given) while W >= 0,
when it held none at the start. The passivity controller's dissipation is counted beside (``DISSIPATED``): the
energy it took out of the port's flow to keep W >= 0 (``foundation.tdpa``). Every port's counters are
cumulative and only grow, so a counter sent over a lossy, reordering link stays meaningful: the receiver
keeps the largest it got.

A port's state is a float array of ``PORT_SLOTS`` (its layout below), what the kernels update in place.
"""

from __future__ import annotations

from typing import get_args

import numpy as np

from foundation.jit import njit
from foundation.messages import PassivityMode

PASSIVITY_MODES: tuple[PassivityMode, ...] = get_args(PassivityMode)
PASSIVITY_NONE, PASSIVITY_TDPA, PASSIVITY_WAVE = range(3)  # the kernels' codes, in the order of PASSIVITY_MODES

E_IN, E_OUT, DISSIPATED, PORT_SLOTS = range(4)  # slots of a port's state


def passivity_code(mode: str) -> int:
    """The kernels' code of ``mode``; ValueError naming the modes otherwise."""
    if mode not in PASSIVITY_MODES:
        raise ValueError(f"passivity must be one of {', '.join(PASSIVITY_MODES)}, got {mode!r}")
    return PASSIVITY_MODES.index(mode)  # type: ignore[arg-type]


def new_port() -> np.ndarray:
    """A port's counters at zero."""
    return np.zeros(PORT_SLOTS)


@njit
def port_work(port: np.ndarray, energy: float) -> None:
    """Eq. (E1): add one period's energy dE (J) to E_in or E_out."""
    if energy > 0.0:
        port[E_IN] += energy
    else:
        port[E_OUT] -= energy


@njit
def port_energy(port: np.ndarray) -> float:
    """W of eq. (E2) in J."""
    return port[E_IN] - port[E_OUT]
