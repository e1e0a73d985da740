"""The console's road-feel panel for a bilateral hand-wheel (``sbw console --handwheel bilateral``).

Reads the hand-wheel's ``BilateralTelemetry`` (about 50 Hz) through a depth-1 ring polled at the console's
rate, and shows: a plot of the felt torque (the road part the motor rendered), the driver's torque and the
rack torque the vehicle side estimated (g d_hat, as it reached the hand-wheel), a text gauge of the felt
torque against the motor's limit, hands on or off, and each port's energy and dissipation. The grip, the
passivity layer and the feel gain are set from the panel: GUI callbacks only mark the choice, the console's
loop sends it as a ``FeelSetting`` on .../handwheel/feel on change and once a second (the hand-wheel
applies it idempotently), like the console's other settings. The controls start from the hand-wheel's own
settings, those of its first telemetry, and nothing is sent before: the console never overrides the grip,
layer or gain a run was started with. A run switches between ``none`` and ``tdpa`` at runtime, never into or
out of ``wave`` (``handwheel_node.operator_loop``): a wave run's layer offers ``wave`` alone.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import viser
import zenoh

from console.plots import add_time_plot
from foundation.keys import Keys
from foundation.messages import BilateralTelemetry, FeelSetting, MessageError

GRIP_CHOICES = ("firm", "light", "hands-off")  # handwheel_node.driver.GRIPS
PASSIVITY_CHOICES = ("tdpa", "none")  # what a run switches between (handwheel_node.operator_loop.runtime_passivity)
WAVE_CHOICES = ("wave",)  # a wave run's only layer
SERIES = ("felt_road_nm", "driver_torque_nm", "sent_estimate_nm")
PLOT_SERIES = (("felt", "red"), ("driver", "blue"), ("rack (g d_hat)", "green"))  # SERIES' labels and colours
GAUGE_CELLS = 20
GAUGE_FULL_NM = 8.0  # the production hand-wheel's motor limit (handwheel_node.wheel_model.DEVICES)


def gauge(torque_nm: float, full_nm: float = GAUGE_FULL_NM, cells: int = GAUGE_CELLS) -> str:
    """A centred text bar: left of the middle for a negative torque, right for a positive one."""
    half = cells // 2
    filled = min(half, round(abs(torque_nm) / full_nm * half))
    left = "-" * (half - filled) + "#" * filled if torque_nm < 0 else "-" * half
    right = "#" * filled + "-" * (half - filled) if torque_nm >= 0 else "-" * half
    return f"`{left}|{right}` {torque_nm:+.2f} Nm"


def feel_markdown(message: BilateralTelemetry) -> str:
    """The newest period of a window: hands, layer, gain, the gauge and the ports' energies."""

    def last(name: str) -> float:
        return getattr(message, name)[-1]

    hands = "hands off" if message.grip == "hands-off" else f"hands on ({message.grip} grip)"
    return (
        f"**{hands}**, passivity {message.passivity}, feel gain {message.feel_gain:g}  \n"
        f"felt {gauge(last('felt_road_nm'))}  \n"
        f"road port W {last('road_energy_j'):.3f} J (dissipated {last('road_dissipated_j'):.3f}), "
        f"end stop W {last('stop_energy_j'):.3f} J (dissipated {last('stop_dissipated_j'):.3f}), "
        f"vehicle port W {last('vehicle_energy_j'):.3f} J"
    )


class FeelPanel:
    def __init__(self, server: viser.ViserServer, session: zenoh.Session, keys: Keys, window_s: float = 10.0) -> None:
        gui = server.gui
        with gui.add_folder("Road feel"):
            self.grip = gui.add_dropdown("Grip", options=GRIP_CHOICES, initial_value=GRIP_CHOICES[0])
            self.passivity = gui.add_dropdown("Passivity", options=PASSIVITY_CHOICES, initial_value="tdpa")
            self.gain = gui.add_slider("Feel gain", min=0.0, max=1.0, step=0.05, initial_value=0.3)
            self.text = gui.add_markdown("waiting for the hand-wheel's telemetry")
            self.plot = add_time_plot(gui, "torque at the hand-wheel (Nm)", window_s, PLOT_SERIES, 2.2)
        self._changed = False
        self._adopted = False  # the controls hold the hand-wheel's settings (its first telemetry)
        for handle in (self.grip, self.passivity, self.gain):
            handle.on_update(lambda _: self._mark())
        self._ring = session.declare_subscriber(keys.handwheel_telemetry, zenoh.handlers.RingChannel(1))
        self._pub = session.declare_publisher(keys.handwheel_feel, encoding=zenoh.Encoding.APPLICATION_JSON)
        size = max(2, int(window_s * 50))
        self._t: deque[float] = deque(maxlen=size)
        self._values = {name: deque(maxlen=size) for name in SERIES}
        self._seq = 0

    def _mark(self) -> None:
        self._changed = True

    def _adopt(self, message: BilateralTelemetry) -> None:
        """The controls take the hand-wheel's grip, layer and gain."""
        if message.passivity == "wave":
            self.passivity.options = WAVE_CHOICES
        if message.grip in GRIP_CHOICES:
            self.grip.value = message.grip
        if message.passivity in self.passivity.options:
            self.passivity.value = message.passivity
        self.gain.value = message.feel_gain
        self._changed, self._adopted = False, True

    def tick(self, stamp_ns: int, resend: bool) -> None:
        """Send the settings if changed (or ``resend``) once adopted, take the newest window into the plot's data."""
        message = self._newest()
        if message is not None and not self._adopted:
            self._adopt(message)
        if self._adopted and (self._changed or resend):
            self._changed = False
            self._seq += 1
            setting = FeelSetting(
                seq=self._seq,
                stamp_ns=stamp_ns,
                grip=str(self.grip.value),
                passivity=str(self.passivity.value),
                feel_gain=float(self.gain.value),
            )
            self._pub.put(setting.encode())
        if message is None:
            return
        self._t.append(message.time_s[-1])
        for name in SERIES:
            self._values[name].append(getattr(message, name)[-1])
        self.text.content = feel_markdown(message)

    def _newest(self) -> BilateralTelemetry | None:
        """The newest telemetry window with a period in it, if one came."""
        sample = self._ring.try_recv()
        if sample is None:
            return None
        try:
            message = BilateralTelemetry.decode(sample.payload.to_bytes())
        except MessageError:
            return None
        return message if message.time_s else None

    def draw(self) -> None:
        if len(self._t) < 2:
            return
        t = np.fromiter(self._t, float)
        self.plot.data = (t - t[-1], *(np.fromiter(self._values[name], float) for name in SERIES))

    def close(self) -> None:
        self._ring.undeclare()
        self._pub.undeclare()
