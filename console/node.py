"""Operator console: a viser page with the car in 3D, steering and tuning controls, live plots.

A thin adapter. The wheel's telemetry (``WheelTelemetry``, 50 Hz: its newest
sample, with the reference the applied command tracks as the command drawn) is
read through a depth-1 ring channel polled at the console's rate, so the
console takes none of the 1 kHz streams (``--observe full``: the 1 kHz wheel
state and hand-wheel command instead, through such rings); node status and liveliness
arrive through small callbacks; GUI callbacks only record a request. One loop
at ``rate_hz`` (30 Hz) drains the requests, publishes them over Zenoh to the
node that owns them (HandwheelSetting on .../handwheel/set, ControllerSelection
on .../controller/select, NetDelaySetting on .../netdelay/<relay>/set), and
updates the scene, the status panel and, at a third of the rate, the plots. A
choice of law or reference the operator made is re-sent once a second; the
nodes apply it idempotently, so a node that restarts picks it up. A delay
setting restarts its profile's clock, so it is sent once per change, and again
only to a relay that restarted (its uptime dropped); a profile the relay
reports that the console did not send (set elsewhere) is shown in the control.
The view settings (the car's speed, the steering ratio) go out as ConsoleView
on .../console/view at start, on change and once a second, so a recording can
draw the car on the path the console showed, and a wheel running the
single-track road model (``sbw wheel --rack-force single-track``) takes the
speed from it. The console may run on another machine than the nodes.

Network delay (``--net-delay-path PATH=RELAY:DIRECTION``, one per path a relay
carries; ``console.delay_control``): a profile and a magnitude per path, shown
disabled with the reason when no relay is given or none reports yet.

Road feel (``--handwheel bilateral``, ``console.feel_panel``): the torques at a bilateral hand-wheel, its
grip, passivity layer and feel gain.

Scene (+Z up, the car's frame: x forward, y left): the car body and wheels,
the front wheels and the rack following the measured pinion angle through the
steering ratio, a translucent ghost of the front wheels at the commanded
angle, the hand-wheel turning with the command, and the ground with the path
the car has driven at the chosen speed (kinematic bicycle). The view stays
centred on the car: the world moves underneath it.
"""

from __future__ import annotations

import argparse
import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import viser
import viser.transforms as vtf
import zenoh

from console.bicycle import Bicycle, BicycleParams
from console.car_geometry import CarGeometry
from console.delay_control import (
    DEFAULT_MAX_DELAY_MS,
    DELAY_CONTROL_PROFILES,
    DelayPath,
    control_disabled_reason,
    delay_choice,
    delay_spec,
    injected_text,
    parse_delay_paths,
    relay_profiles,
)
from console.feel_panel import FeelPanel
from console.model import (
    GAIN_SLIDERS,
    LAW_CHOICES,
    PROFILE_CHOICES,
    RollingPlots,
    artdc_bound_ms,
    status_markdown,
)
from console.plots import add_time_plot
from controller_node.registry import default_params, make_params, resolve_gains
from foundation.e2e import decode_on_key
from foundation.keys import Keys
from foundation.messages import (
    ArmCommand,
    ConsoleView,
    ControllerSelection,
    HandwheelCommand,
    HandwheelSetting,
    MessageError,
    NetDelaySetting,
    NodeStatus,
    WheelState,
    WheelTelemetry,
)

RACK_VISUAL_SCALE = 20.0  # the rack moves i_rc * th = 8 mm per rad: drawn 20x larger
TRAIL_POINTS = 600
SETTING_APPLIED_S = 2.0  # a relay reports a new profile within 0.1 s; until this long after a send, wait for it
INPUTS = {"wheel/telemetry": WheelTelemetry, "wheel/state": WheelState, "handwheel/command": HandwheelCommand}
MAX_SPEED_KMH = 120.0  # the speed slider's end


@dataclass
class Requests:
    """What the operator asked for since the loop last looked (written by GUI callbacks)."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    target_deg: float | None = None
    profile: str | None = None
    law: str | None = None
    gains: dict[str, float] = field(default_factory=dict)
    speed_kmh: float = 30.0
    delays: set[str] = field(default_factory=set)  # paths whose delay control moved
    arm: bool = False  # the operator pressed "Re-arm"

    def take_arm(self) -> bool:
        with self.lock:
            arm, self.arm = self.arm, False
        return arm

    def take(self) -> tuple[float | None, str | None, str | None, dict[str, float], set[str]]:
        with self.lock:
            taken = (self.target_deg, self.profile, self.law, self.gains, self.delays)
            self.target_deg, self.profile, self.law, self.gains, self.delays = None, None, None, {}, set()
        return taken


@dataclass
class Selection:
    """The operator's current choices (re-sent each second once made)."""

    law_label: str
    gains: dict[str, float]  # slider values on top of the law's preset
    profile: str
    target_deg: float = 0.0
    law_chosen: bool = False
    reference_chosen: bool = False
    delays: dict[str, str] = field(default_factory=dict)  # path -> the profile spec the operator chose


@dataclass
class DelayControl:
    """One path's widgets and the console's record of what it sent."""

    path: DelayPath
    profile: viser.GuiDropdownHandle
    magnitude: viser.GuiSliderHandle
    sent_at: float = -1e9  # monotonic s of the last setting sent
    relay_uptime_s: float = 0.0  # the relay's uptime in its last status (a drop: it restarted)


def torus(major: float, minor: float, n_major: int = 48, n_minor: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of a torus in the x-y plane (the hand-wheel rim)."""
    u, v = np.meshgrid(
        np.linspace(0, 2 * np.pi, n_major, endpoint=False), np.linspace(0, 2 * np.pi, n_minor, endpoint=False)
    )
    ring = major + minor * np.cos(v)
    verts = np.stack([ring * np.cos(u), ring * np.sin(u), minor * np.sin(v)], axis=-1).reshape(-1, 3)
    faces = []
    for i in range(n_minor):
        for j in range(n_major):
            a, b = i * n_major + j, i * n_major + (j + 1) % n_major
            c, d = ((i + 1) % n_minor) * n_major + j, ((i + 1) % n_minor) * n_major + (j + 1) % n_major
            faces += [(a, b, d), (a, d, c)]
    return verts.astype(np.float32), np.array(faces, dtype=np.uint32)


def yaw(angle: float) -> np.ndarray:
    return np.array([math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2)])


class Scene:
    """The 3D view: car, wheels (measured and ghost), rack, hand-wheel, moving ground and path."""

    def __init__(self, server: viser.ViserServer, bicycle: Bicycle) -> None:
        sc = server.scene
        self.bicycle = bicycle
        wheelbase = bicycle.params.wheelbase_m
        self.geometry = geometry = CarGeometry(wheelbase_m=wheelbase)
        radius = geometry.wheel_radius_m
        sc.configure_default_lights(cast_shadow=False)  # software WebGL: shadows cost most of the frame rate
        server.initial_camera.position = (-6.5, -5.5, 4.5)
        server.initial_camera.look_at = (wheelbase / 2, 0.0, 0.6)
        self.world = sc.add_frame("/world", show_axes=False)
        self.grid = sc.add_grid("/world/ground", width=80.0, height=80.0, cell_size=2.0, plane_opacity=0.0)
        self._scene = sc
        self.trail_points: list[tuple[float, float]] = []
        sc.add_box("/car/body", color=(45, 95, 200), dimensions=(4.2, 1.8, 0.6), position=(wheelbase / 2, 0.0, 0.75))
        sc.add_box(
            "/car/cabin", color=(170, 200, 235), dimensions=(2.0, 1.6, 0.55), position=(wheelbase / 2 - 0.3, 0.0, 1.32)
        )
        tire = vtf.SO3.from_x_radians(np.pi / 2).wxyz
        for name, position in zip(("rl", "rr"), geometry.rear_wheels().values(), strict=True):
            sc.add_cylinder(
                f"/car/{name}/tire", radius=radius, height=0.26, color=(25, 25, 25), wxyz=tire, position=position
            )
        self.front = []
        self.ghost = []
        for name, position in zip(("fl", "fr"), geometry.front_wheels().values(), strict=True):
            frame = sc.add_frame(f"/car/{name}", show_axes=False, position=position)
            sc.add_cylinder(f"/car/{name}/tire", radius=radius, height=0.26, color=(25, 25, 25), wxyz=tire)
            self.front.append(frame)
            ghost = sc.add_frame(f"/car/{name}_ghost", show_axes=False, position=position)
            sc.add_cylinder(
                f"/car/{name}_ghost/tire", radius=0.37, height=0.27, color=(230, 60, 60), opacity=0.35, wxyz=tire
            )
            self.ghost.append(ghost)
        self.rack = sc.add_box(
            "/car/rack", color=(200, 200, 60), dimensions=(0.08, 1.4, 0.08), position=geometry.rack_centre
        )
        self.handwheel = sc.add_frame("/handwheel", show_axes=False, position=geometry.handwheel_centre)
        verts, faces = torus(0.38, 0.035)
        sc.add_mesh_simple("/handwheel/rim", verts, faces, color=(30, 30, 30))
        for k in range(3):
            spoke = vtf.SO3.from_z_radians(k * 2 * np.pi / 3).wxyz
            sc.add_box(
                f"/handwheel/spoke{k}",
                color=(60, 60, 60),
                dimensions=(0.38, 0.05, 0.03),
                wxyz=spoke,
                position=(0.19 * math.cos(k * 2 * np.pi / 3), 0.19 * math.sin(k * 2 * np.pi / 3), 0.0),
            )
        sc.add_box("/handwheel/marker", color=(230, 60, 60), dimensions=(0.06, 0.1, 0.05), position=(0.0, 0.38, 0.02))
        self._tilt = vtf.SO3.from_y_radians(-np.pi / 2 + geometry.column_tilt_rad)

    def update(self, measured_rad: float, command_rad: float) -> None:
        b = self.bicycle
        delta, delta_cmd = b.road_wheel_angle(measured_rad), b.road_wheel_angle(command_rad)
        for frame in self.front:
            frame.wxyz = yaw(delta)
        for frame in self.ghost:
            frame.wxyz = yaw(delta_cmd)
        x, _, z = self.geometry.rack_centre
        self.rack.position = (x, 8e-3 * measured_rad * RACK_VISUAL_SCALE, z)
        self.handwheel.wxyz = (self._tilt @ vtf.SO3.from_z_radians(command_rad)).wxyz
        # the world under a car fixed at the origin: p_car = R(-psi) (p_world - p)
        c, s = math.cos(b.heading), math.sin(b.heading)
        self.world.wxyz = yaw(-b.heading)
        self.world.position = (-(c * b.x + s * b.y), -(-s * b.x + c * b.y), 0.0)
        self.grid.position = (round(b.x / 2.0) * 2.0, round(b.y / 2.0) * 2.0, 0.0)

    def add_path_point(self) -> None:
        points = self.trail_points
        points.append((self.bicycle.x, self.bicycle.y))
        if len(points) > TRAIL_POINTS:
            del points[: len(points) - TRAIL_POINTS]
        if len(points) >= 2:  # re-added under the same name: viser replaces the node
            positions = np.array([(x, y, 0.03) for x, y in points])
            self._scene.add_line_segments(
                "/world/path",
                points=np.stack([positions[:-1], positions[1:]], axis=1),
                colors=(230, 120, 20),
                thickness=0.15,
            )


class Console:
    def __init__(
        self,
        server: viser.ViserServer,
        session: zenoh.Session,
        keys: Keys,
        selection: Selection,
        bicycle: BicycleParams | None = None,
        rate_hz: float = 30.0,
        delay_paths: tuple[DelayPath, ...] = (),
        max_delay_ms: float = DEFAULT_MAX_DELAY_MS,
        full_rate: bool = False,
        bilateral: bool = False,
        speed_kmh: float = 30.0,
    ) -> None:
        self.server, self.session, self.keys, self.selection = server, session, keys, selection
        self.rate_hz = rate_hz
        self.delay_paths, self.max_delay_ms = delay_paths, max_delay_ms
        self.requests = Requests(speed_kmh=speed_kmh)
        self.bicycle = Bicycle(bicycle)
        self.plots_data = RollingPlots(rate_hz=rate_hz)
        self.scene = Scene(server, self.bicycle)
        self._syncing = False
        self._build_gui()
        self._subscriptions: list[object] = []
        # read at the console's rate: Rust-side depth-1 rings, no Python work per sample
        streams = (keys.wheel_state, keys.handwheel_command) if full_rate else (keys.wheel_telemetry,)
        self._inputs = [session.declare_subscriber(key, zenoh.handlers.RingChannel(1)) for key in streams]
        self._status: dict[str, NodeStatus] = {}
        self._alive: set[str] = set()
        self._lock = threading.Lock()
        self._status_sub = session.declare_subscriber(keys.all_status, self._on_status)
        self._alive_sub = session.liveliness().declare_subscriber(keys.all_alive, self._on_alive, history=True)
        self._select_pub = session.declare_publisher(keys.controller_select, encoding=zenoh.Encoding.APPLICATION_JSON)
        self._setting_pub = session.declare_publisher(keys.handwheel_set, encoding=zenoh.Encoding.APPLICATION_JSON)
        self._view_pub = session.declare_publisher(keys.console_view, encoding=zenoh.Encoding.APPLICATION_JSON)
        self._view_speed_kmh: float | None = None  # the speed last published
        self._delay_pubs = {  # settings, not control traffic: reliable, never dropped for a newer one
            relay: session.declare_publisher(keys.netdelay_set(relay), encoding=zenoh.Encoding.APPLICATION_JSON)
            for relay in sorted({p.relay for p in delay_paths})
        }
        self._arm_pub = session.declare_publisher(keys.arm, encoding=zenoh.Encoding.APPLICATION_JSON)
        self._seq = 0
        self._state: WheelState | WheelTelemetry | None = None
        self._command_rad = 0.0
        self.feel = FeelPanel(server, session, keys) if bilateral else None

    # -- GUI (callbacks only record requests) ----------------------------------------------------------------

    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.configure_theme(control_width="large", show_share_button=False)
        gui.main_panel.dock_right()  # what control_layout="fixed" did before viser deprecated it
        req = self.requests
        with gui.add_folder("Steering"):
            self.steer = gui.add_slider(
                "Hand-wheel (deg)", min=-180.0, max=180.0, step=1.0, initial_value=self.selection.target_deg
            )
            self.profile = gui.add_dropdown(
                "Profile", options=PROFILE_CHOICES, initial_value=_profile_choice(self.selection.profile)
            )
            self.speed = gui.add_slider(
                "Speed (km/h)", min=0.0, max=MAX_SPEED_KMH, step=1.0, initial_value=req.speed_kmh
            )
        self.steer.on_update(lambda _: self._request(target_deg=self.steer.value))
        self.profile.on_update(lambda _: self._request(profile=self.profile.value))
        self.speed.on_update(lambda _: self._request(speed_kmh=self.speed.value))
        with gui.add_folder("Controller"):
            self.law = gui.add_dropdown("Law", options=tuple(LAW_CHOICES), initial_value=self.selection.law_label)
            self.gain_sliders: dict[tuple[str, str], viser.GuiSliderHandle] = {}
            for controller, sliders in GAIN_SLIDERS.items():
                defaults = default_params(controller)
                for g in sliders:
                    handle = gui.add_slider(
                        g.label,
                        min=g.low,
                        max=g.high,
                        step=g.step,
                        initial_value=float(getattr(defaults, g.name)),
                        visible=False,
                    )
                    handle.on_update(lambda _, name=g.name, h=handle: self._request(gain=(name, h.value)))
                    self.gain_sliders[(controller, g.name)] = handle
        self.law.on_update(lambda _: self._request(law=self.law.value))
        self._build_delay_gui()
        with gui.add_folder("Status"):
            self.status = gui.add_markdown("waiting for the nodes")
            self.arm_button = gui.add_button("Re-arm", hint="clear a latched safety trip (wheel and controller)")
        self.arm_button.on_click(lambda _: self._request(arm=True))
        with gui.add_folder("Plots"):
            window = self.plots_data.window_s
            self.plot_angle = add_time_plot(gui, "angle (deg)", window, (("command", "red"), ("measured", "blue")), 2.2)
            self.plot_error = self._single_plot("tracking error (deg)", "error", "purple")
            self.plot_torque = self._single_plot("torque (Nm)", "torque", "green")
            self.plot_delay = self._single_plot("loop delay (ms)", "delay", "orange")
        self._show_gains(*LAW_CHOICES[self.selection.law_label], self.selection.gains)

    def _build_delay_gui(self) -> None:
        """Per delay path a profile and a magnitude; disabled, with the reason, until its relay reports."""
        gui = self.server.gui
        self.delay_controls: dict[str, DelayControl] = {}
        with gui.add_folder("Network delay"):
            self.delay_note = gui.add_markdown(control_disabled_reason(self.delay_paths, set()))
            shown = self.delay_paths or (DelayPath("command", "", "up"),)  # no relay: a disabled control
            for path in shown:
                name = path.path.capitalize()
                profile = gui.add_dropdown(f"{name} delay", options=DELAY_CONTROL_PROFILES, disabled=True)
                magnitude = gui.add_slider(
                    f"{name} delay (ms)",
                    min=0.0,
                    max=self.max_delay_ms,
                    step=1.0,
                    initial_value=0.0,
                    disabled=True,
                    hint="the largest delay the profile injects (const: the delay; jitter: uniform in [M/2, M])",
                )
                if not self.delay_paths:
                    continue
                self.delay_controls[path.path] = DelayControl(path, profile, magnitude)
                profile.on_update(lambda _, p=path.path: self._request(delay=(p, "profile")))
                magnitude.on_update(lambda _, p=path.path: self._request(delay=(p, "magnitude")))

    def _single_plot(self, title: str, label: str, color: str) -> viser.GuiUplotHandle:
        return add_time_plot(self.server.gui, title, self.plots_data.window_s, ((label, color),), 3.0)

    def _request(
        self,
        target_deg: float | None = None,
        profile: str | None = None,
        law: str | None = None,
        gain: tuple[str, float] | None = None,
        speed_kmh: float | None = None,
        delay: tuple[str, str] | None = None,
        arm: bool = False,
    ) -> None:
        if self._syncing:
            return
        with self.requests.lock:
            self.requests.arm = self.requests.arm or arm
            if target_deg is not None:
                self.requests.target_deg = target_deg
            if profile is not None:
                self.requests.profile = profile
            if law is not None:
                self.requests.law = law
            if gain is not None:
                self.requests.gains[gain[0]] = gain[1]
            if speed_kmh is not None:
                self.requests.speed_kmh = speed_kmh
            if delay is not None:
                path, what = delay
                control = self.delay_controls[path]
                if what == "magnitude" and control.profile.value == "none":  # dragging the delay up: constant
                    self._set_quietly(control.profile, "const")
                self.requests.delays.add(path)

    def _set_quietly(self, handle: viser.GuiInputHandle, value: object) -> None:
        """Set a widget from the console's side without taking it for an operator's request."""
        self._syncing = True
        try:
            handle.value = value
        finally:
            self._syncing = False

    def _show_gains(self, controller: str, preset: str, gains: dict[str, float]) -> None:
        """Show the active law's sliders at its gains (the loop thread; suppresses the echo)."""
        values = make_params(controller, resolve_gains(controller, preset, gains))
        self._syncing = True
        try:
            for (owner, name), handle in self.gain_sliders.items():
                handle.visible = owner == controller
                if owner == controller:
                    handle.value = float(getattr(values, name))
        finally:
            self._syncing = False

    # -- Zenoh inputs (callbacks store, never block) --------------------------------------------------------

    def _on_status(self, sample: zenoh.Sample) -> None:
        try:
            status = NodeStatus.decode(sample.payload.to_bytes())
        except MessageError:
            return
        with self._lock:
            self._status[status.node] = status

    def _on_alive(self, sample: zenoh.Sample) -> None:
        node = str(sample.key_expr).rsplit("/", 1)[-1]
        with self._lock:
            (self._alive.add if sample.kind == zenoh.SampleKind.PUT else self._alive.discard)(node)

    # -- the loop ----------------------------------------------------------------------------------------------

    def run(self, stop: threading.Event) -> None:
        period = 1.0 / self.rate_hz
        next_tick = time.monotonic()
        last_resend = 0.0
        tick = 0
        while not stop.is_set():
            next_tick += period
            stop.wait(max(0.0, next_tick - time.monotonic()))
            now = time.monotonic()
            self._apply_requests()
            if self.requests.speed_kmh != self._view_speed_kmh:
                self._publish_view()
            resend = now - last_resend >= 1.0
            if resend:
                self._resend()
                last_resend = now
            if self.feel is not None:
                self.feel.tick(time.monotonic_ns(), resend)
            self._read_inputs()
            self.bicycle.step(self.requests.speed_kmh / 3.6, self._state.true_angle_rad if self._state else 0.0, period)
            with self.server.atomic():
                self.scene.update(self._state.true_angle_rad if self._state else 0.0, self._command_rad)
            if self._state is not None:
                self.plots_data.add(now, self._state, self._command_rad)
            tick += 1
            if tick % 3 == 0:
                self._update_plots()
                if self.feel is not None:
                    self.feel.draw()
            if tick % 6 == 0:
                self._update_status()
                self.scene.add_path_point()

    def _read_inputs(self) -> None:
        for ring in self._inputs:
            sample = ring.try_recv()
            if sample is None:
                continue
            key = str(sample.key_expr)
            kind = INPUTS[key.removeprefix(f"{self.keys.prefix}/")]
            try:
                message = decode_on_key(kind, sample.payload.to_bytes(), key)
            except MessageError:
                continue
            if isinstance(message, HandwheelCommand):
                self._command_rad = message.angle_rad
            else:
                self._state = message
                if isinstance(message, WheelTelemetry):
                    self._command_rad = message.reference_angle_rad

    def _apply_requests(self) -> None:
        if self.requests.take_arm():
            seq, stamp = self._stamp()
            self._arm_pub.put(ArmCommand(seq=seq, stamp_ns=stamp, operator="console").encode())
        target, profile, law, gains, delays = self.requests.take()
        for path in sorted(delays):
            control = self.delay_controls[path]
            spec = delay_spec(control.profile.value, control.magnitude.value)
            if spec != self.selection.delays.get(path, self._reported_delay(control)):  # a setting restarts a profile
                self.selection.delays[path] = spec
                self._publish_delay(control)
        sel = self.selection
        if law is not None:
            sel.law_label, sel.gains, sel.law_chosen = law, {}, True
            self._show_gains(*LAW_CHOICES[law], sel.gains)
            self._publish_selection()
        if gains:
            sel.gains.update(gains)
            sel.law_chosen = True
            self._publish_selection()
        if profile is not None:
            sel.profile, sel.reference_chosen = profile, True
            if profile == "manual":
                sel.target_deg = self.steer.value
            self._publish_setting()
        if target is not None:
            sel.target_deg, sel.profile, sel.reference_chosen = target, "manual", True
            if self.profile.value != "manual":
                self._set_quietly(self.profile, "manual")
            self._publish_setting()

    def _resend(self) -> None:
        self._publish_view()
        if self.selection.law_chosen:
            self._publish_selection()
        if self.selection.reference_chosen:
            self._publish_setting()

    def _reported_delay(self, control: DelayControl) -> str | None:
        """The profile the path's relay last reported, or None."""
        with self._lock:
            relay = self._status.get(control.path.node)
        return relay_profiles(relay).get(control.path.direction) if relay else None

    def _publish_delay(self, control: DelayControl) -> None:
        seq, stamp = self._stamp()
        fields = control.path.setting_fields(self.selection.delays[control.path.path])
        self._delay_pubs[control.path.relay].put(NetDelaySetting(seq=seq, stamp_ns=stamp, **fields).encode())
        control.sent_at = time.monotonic()

    def _stamp(self) -> tuple[int, int]:
        self._seq += 1
        return self._seq, time.monotonic_ns()

    def _publish_selection(self) -> None:
        seq, stamp = self._stamp()
        controller, preset = LAW_CHOICES[self.selection.law_label]
        message = ControllerSelection(
            seq=seq, stamp_ns=stamp, controller=controller, preset=preset, gains=dict(self.selection.gains)
        )
        self._select_pub.put(message.encode())

    def _publish_view(self) -> None:
        seq, stamp = self._stamp()
        self._view_speed_kmh = self.requests.speed_kmh
        view = ConsoleView(
            seq=seq, stamp_ns=stamp, speed_kmh=self._view_speed_kmh, steering_ratio=self.bicycle.params.steering_ratio
        )
        self._view_pub.put(view.encode())

    def _publish_setting(self) -> None:
        seq, stamp = self._stamp()
        sel = self.selection
        message = HandwheelSetting(
            seq=seq, stamp_ns=stamp, profile=sel.profile, target_angle_rad=math.radians(sel.target_deg)
        )
        self._setting_pub.put(message.encode())

    def _update_plots(self) -> None:
        t, series = self.plots_data.window()
        if len(t) < 2:
            return
        self.plot_angle.data = (t, series["command_deg"], series["measured_deg"])
        self.plot_error.data = (t, series["error_deg"])
        self.plot_torque.data = (t, series["torque_nm"])
        self.plot_delay.data = (t, series["delay_ms"])

    def _update_status(self) -> None:
        with self._lock:
            status, alive = dict(self._status), set(self._alive)
        controller, preset = LAW_CHOICES[self.selection.law_label]
        gains = resolve_gains(controller, preset, self.selection.gains) if controller in ("artdc", "arolc") else {}
        injected = injected_text(self.delay_paths, status, alive)
        self.status.content = status_markdown(alive, status, self._state, artdc_bound_ms(gains), injected)
        self._update_delay_controls(status, alive, time.monotonic())

    def _update_delay_controls(self, status: dict[str, NodeStatus], alive: set[str], now: float) -> None:
        """Enable a path's control once its relay reports, and show the profile it reports (the operator's,
        once applied, or one set elsewhere); re-send the operator's to a relay that restarted."""
        self.delay_note.content = control_disabled_reason(self.delay_paths, alive)
        for path, control in self.delay_controls.items():
            relay = status.get(control.path.node) if control.path.node in alive else None
            control.profile.disabled = control.magnitude.disabled = relay is None
            if relay is None:
                continue
            restarted, control.relay_uptime_s = relay.uptime_s < control.relay_uptime_s, relay.uptime_s
            reported = relay_profiles(relay).get(control.path.direction)
            chosen = self.selection.delays.get(path)
            if restarted and chosen is not None:  # a relay back from a restart: give it the operator's choice
                self._publish_delay(control)
            elif reported and reported != chosen and now - control.sent_at >= SETTING_APPLIED_S:
                self.selection.delays[path] = reported  # set elsewhere (its command line, sbw netdelay): show it
                choice = delay_choice(reported)
                if choice is not None:
                    self._set_quietly(control.profile, choice[0])
                    self._set_quietly(control.magnitude, min(choice[1], self.max_delay_ms))

    def close(self) -> None:
        entities = (*self._inputs, self._status_sub, self._alive_sub, self._view_pub, self._arm_pub)
        for entity in (*entities, *self._delay_pubs.values()):
            entity.undeclare()  # type: ignore[attr-defined]
        if self.feel is not None:
            self.feel.close()


def _profile_choice(spec: str) -> str:
    kind = spec.partition(":")[0]
    return kind if kind in PROFILE_CHOICES else "manual"


def run(args: argparse.Namespace, stop: threading.Event) -> int:
    """``sbw console``: serve the page and run the console loop until stopped."""
    from console.model import law_label
    from foundation.node import node_io
    from foundation.zenoh_settings import ZenohSettings

    selection = Selection(law_label(args.controller, args.preset), {}, args.profile)  # ValueError: usage error
    delay_paths = parse_delay_paths(args.net_delay_path)
    if not 0.0 < args.max_net_delay_ms < float("inf"):
        raise ValueError(f"--max-net-delay-ms must be positive, got {args.max_net_delay_ms}")
    if not 0.0 <= args.speed <= MAX_SPEED_KMH:
        raise ValueError(f"--speed must be within 0 and {MAX_SPEED_KMH:g} km/h, got {args.speed}")
    server = viser.ViserServer(host=args.host, port=args.port, verbose=False)
    try:
        if server.get_port() != args.port:
            raise ValueError(f"port {args.port} is busy (viser offered {server.get_port()}): choose another --port")
        keys = Keys(args.vehicle)
        with node_io("console", ZenohSettings.from_args(args), keys) as io:
            console = Console(
                server,
                io.session,
                keys,
                selection,
                BicycleParams(steering_ratio=args.steering_ratio),
                rate_hz=args.rate,
                delay_paths=delay_paths,
                max_delay_ms=args.max_net_delay_ms,
                full_rate=args.observe == "full",
                bilateral=getattr(args, "handwheel", "reference") == "bilateral",
                speed_kmh=args.speed,
            )
            io.log(f"open http://{args.host}:{server.get_port()}/")
            try:
                console.run(stop)
            finally:
                console.close()
    finally:
        server.stop()
    return 0
