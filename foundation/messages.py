"""The one message module: typed schemas, JSON codec, validation, JSON Schema per message.

Every message carries ``schema`` (its name), ``version``, ``seq`` (per-publisher
counter) and ``stamp_ns`` (the publisher's ``time.monotonic_ns()``). A torque
command also carries the ``sample_seq``/``sample_stamp_ns`` of the wheel-state
sample it was computed from, so the wheel node measures the loop delay on its
own clock, with no clock synchronisation between machines.

Wire format: a JSON object, published with Zenoh encoding ``application/json``
(any Zenoh client can read it). ``decode`` validates everything: a malformed
payload raises ``MessageError`` (the nodes count and drop it), it never reaches
a control law or the actuator. The control messages (``E2E = True``: hand-wheel
command, wheel state, torque command, and a bilateral hand-wheel's port and road
feedback) go on the wire end-to-end protected, their JSON object extended by a
data ID and a CRC (``foundation.e2e``); ``encode`` and ``decode`` here are the
plain body, which a receiver of a control key never
accepts (the E2E check classifies it as corrupt).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import MISSING, dataclass, field, fields
from typing import Any, ClassVar, Literal, NoReturn, TypeVar, get_args, get_origin, get_type_hints

M = TypeVar("M", bound="Message")

MAX_PAYLOAD_BYTES = 16_384
_ANGLE = 1.0e4  # rad: far beyond any steering angle, rejects garbage
_TORQUE = 1.0e4  # Nm
_RATE = 1.0e6  # rad/s, rad/s^2
_ENERGY = 1.0e9  # J
_GAIN = 100.0  # a feel gain


class MessageError(ValueError):
    """A payload that is not a valid message of the expected schema."""


def bounded(low: float, high: float, default: Any = MISSING) -> Any:
    """A dataclass field whose numeric value must lie in [low, high] when decoded."""
    if default is MISSING:
        return field(metadata={"bounds": (low, high)})
    return field(default=default, metadata={"bounds": (low, high)})


@dataclass(frozen=True, slots=True)
class Message:
    SCHEMA: ClassVar[str] = ""
    VERSION: ClassVar[int] = 2  # 2: the control messages carry E2E protection (foundation.e2e)
    E2E: ClassVar[bool] = False  # a control message: on the wire only with a data ID and CRC

    seq: int = bounded(0, 2**63 - 1)
    stamp_ns: int = bounded(0, 2**63 - 1)

    def to_body(self) -> dict[str, Any]:
        """The JSON object of the message (schema, version, every field)."""
        body: dict[str, Any] = {"schema": self.SCHEMA, "version": self.VERSION}
        for name in _field_specs(type(self)):
            body[name] = getattr(self, name)  # shallow: asdict() would deep-copy every value on every encode
        return body

    def encode(self) -> bytes:
        return dump_json(self.to_body())

    @classmethod
    def decode(cls: type[M], payload: bytes | bytearray | str) -> M:
        return cls.from_body(cls.parse(payload))

    @classmethod
    def parse(cls, payload: bytes | bytearray | str) -> dict[str, Any]:
        """The JSON object of a payload (size, syntax and type checked), not yet validated."""
        if len(payload) > MAX_PAYLOAD_BYTES:
            raise MessageError(f"{cls.SCHEMA}: payload of {len(payload)} bytes exceeds {MAX_PAYLOAD_BYTES}")
        try:
            body = json.loads(payload, parse_constant=_reject_constant)
        except (ValueError, UnicodeDecodeError, RecursionError) as exc:
            raise MessageError(f"{cls.SCHEMA}: not JSON ({type(exc).__name__})") from None
        if not isinstance(body, dict):
            raise MessageError(f"{cls.SCHEMA}: expected a JSON object, got {type(body).__name__}")
        return body

    @classmethod
    def from_body(cls: type[M], body: dict[str, Any]) -> M:
        """Validate a parsed JSON object (consumed) into a message; MessageError if it is not one."""
        if body.pop("schema", None) != cls.SCHEMA:
            raise MessageError(f"expected schema {cls.SCHEMA!r}")
        version = body.pop("version", None)
        if isinstance(version, bool) or version != cls.VERSION:  # true == 1 in Python; 1.0 == 1 as in JSON Schema
            raise MessageError(f"{cls.SCHEMA}: unsupported version (this build reads {cls.VERSION})")
        names, checkers = _decoder(cls)
        if body.keys() != names:  # the encoder always writes every field: only a foreign sender differs
            spec = _field_specs(cls)
            missing = [name for name, (_, required, _) in spec.items() if required and name not in body]
            unknown = sorted(set(body) - names)
            if missing or unknown:
                raise MessageError(f"{cls.SCHEMA}: missing {missing or '-'}, unknown {unknown or '-'}")
        return cls(**{name: check(body[name]) for name, check in checkers if name in body})

    @classmethod
    def json_schema(cls) -> dict[str, Any]:
        """JSON Schema (draft 2020-12) of the wire form, for recordings (Foxglove, PlotJuggler)."""
        props: dict[str, Any] = {
            "schema": {"const": cls.SCHEMA},
            "version": {"const": cls.VERSION},
        }
        for name, (kind, _, bounds) in _field_specs(cls).items():
            props[name] = _schema_of(kind, bounds)
        if cls.E2E:  # on the wire a control message also carries its data ID and CRC (foundation.e2e)
            for name in E2E_FIELDS:
                props[name] = {"type": "integer", "minimum": 0, "maximum": 2**32 - 1}
        return {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": cls.SCHEMA,
            "type": "object",
            "properties": props,
            "required": ["schema", "version", *[n for n, (_, req, _) in _field_specs(cls).items() if req]],
            "additionalProperties": False,
        }


# -- the messages ------------------------------------------------------------------------------------------

# waiting: frozen until the first valid command; engaged; fault: the watchdog's safe state (no valid command
# for the timeout), left by the next valid command; tripped: the safe state latched by loss-of-control
# detection, left only after an operator's ArmCommand (wheel_node.core).
WatchdogState = Literal["waiting", "engaged", "fault", "tripped"]
SAFE_STATES: tuple[WatchdogState, ...] = ("fault", "tripped")  # the actuator shorted: no command applied
# a bilateral hand-wheel's passivity layer (foundation.port_energy; docs/bilateral.md)
PassivityMode = Literal["none", "tdpa", "wave"]


@dataclass(frozen=True, slots=True)
class HandwheelCommand(Message):
    """The driver's command: desired pinion angle th^d with smooth derivatives (key .../handwheel/command)."""

    SCHEMA: ClassVar[str] = "sbw.HandwheelCommand"
    E2E: ClassVar[bool] = True
    angle_rad: float = bounded(-_ANGLE, _ANGLE, 0.0)
    velocity_rad_s: float = bounded(-_RATE, _RATE, 0.0)
    acceleration_rad_s2: float = bounded(-_RATE, _RATE, 0.0)
    profile: str = "hold"


@dataclass(frozen=True, slots=True)
class WheelState(Message):
    """One wheel sample (key .../wheel/state): the encoder reading for control, truth for evaluation."""

    SCHEMA: ClassVar[str] = "sbw.WheelState"
    E2E: ClassVar[bool] = True
    plant_time_s: float = bounded(0.0, 1e9, 0.0)
    measured_angle_rad: float = bounded(-_ANGLE, _ANGLE, 0.0)
    true_angle_rad: float = bounded(-_ANGLE, _ANGLE, 0.0)
    true_velocity_rad_s: float = bounded(-_RATE, _RATE, 0.0)
    applied_torque_nm: float = bounded(-_TORQUE, _TORQUE, 0.0)
    applied_sample_seq: int = bounded(0, 2**63 - 1, 0)  # sample answered by the applied command (0: none)
    loop_delay_s: float = bounded(0.0, 1e6, 0.0)  # sample -> actuation of that command, wheel clock
    # th^d the wheel holds: the hand-wheel's command as it received it, aligned at engagement (wheel_node.reference);
    # without one of its own, the applied command's th^d
    reference_angle_rad: float = bounded(-_ANGLE, _ANGLE, 0.0)
    tracking_error_rad: float = bounded(-_ANGLE, _ANGLE, 0.0)  # true th minus that th^d (of the answered sample)
    watchdog: WatchdogState = "waiting"


@dataclass(frozen=True, slots=True)
class TorqueCommand(Message):
    """The controller's torque (key .../controller/torque), answering one wheel-state sample."""

    SCHEMA: ClassVar[str] = "sbw.TorqueCommand"
    E2E: ClassVar[bool] = True
    torque_nm: float = bounded(-_TORQUE, _TORQUE, 0.0)
    sample_seq: int = bounded(0, 2**63 - 1, 0)
    sample_stamp_ns: int = bounded(0, 2**63 - 1, 0)
    reference_angle_rad: float = bounded(-_ANGLE, _ANGLE, 0.0)
    reference_velocity_rad_s: float = bounded(-_RATE, _RATE, 0.0)
    reference_acceleration_rad_s2: float = bounded(-_RATE, _RATE, 0.0)
    estimated_velocity_rad_s: float = bounded(-_RATE, _RATE, 0.0)
    controller: str = ""
    surface: float = bounded(-1e12, 1e12, 0.0)
    saturated: bool = False
    gains: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class WheelTelemetry(Message):
    """The wheel's loop for observers (key .../wheel/telemetry, about 50 Hz): its newest sample and its window.

    The console, the demo's evaluation and the status panel read this instead of the 1 kHz wheel state:
    the newest sample's fields carry the names (and meaning) of ``WheelState``'s, and the window, the
    samples since the previous telemetry, keeps every figure they compute: each command applied in it
    with its loop delay and tracking error (so RMS and maximum error and the loop delay's percentiles
    over any run are those of the full-rate stream), and the applied torque's sum of squares over the
    engaged samples. A lossless recording still takes every 1 kHz message.
    """

    SCHEMA: ClassVar[str] = "sbw.WheelTelemetry"
    sample_seq: int = bounded(0, 2**63 - 1, 0)  # the newest sample of the window
    plant_time_s: float = bounded(0.0, 1e9, 0.0)
    measured_angle_rad: float = bounded(-_ANGLE, _ANGLE, 0.0)
    true_angle_rad: float = bounded(-_ANGLE, _ANGLE, 0.0)
    true_velocity_rad_s: float = bounded(-_RATE, _RATE, 0.0)
    applied_torque_nm: float = bounded(-_TORQUE, _TORQUE, 0.0)
    loop_delay_s: float = bounded(0.0, 1e6, 0.0)
    reference_angle_rad: float = bounded(-_ANGLE, _ANGLE, 0.0)
    tracking_error_rad: float = bounded(-_ANGLE, _ANGLE, 0.0)
    watchdog: WatchdogState = "waiting"
    window_samples: int = bounded(0, 2**31, 0)  # samples taken in the window
    engaged_samples: int = bounded(0, 2**31, 0)  # of those, the ones taken engaged
    engaged_torque_sq_sum: float = bounded(0.0, 1e12, 0.0)  # sum of applied torque^2 over the engaged ones, Nm^2
    loop_delays_s: tuple[float, ...] = bounded(0.0, 1e6, ())  # each command applied in the window, in order
    # each engaged sample's own tracking error in the window, once the loop has closed (WheelState's)
    tracking_errors_rad: tuple[float, ...] = bounded(-_ANGLE, _ANGLE, ())


@dataclass(frozen=True, slots=True)
class NodeStatus(Message):
    """About 10 Hz per node (key .../status/<node>): state, rates and counters."""

    SCHEMA: ClassVar[str] = "sbw.NodeStatus"
    node: str = ""
    state: str = ""
    uptime_s: float = bounded(0.0, 1e9, 0.0)
    metrics: dict[str, float] = field(default_factory=dict)
    counters: dict[str, float] = field(default_factory=dict)
    detail: str = ""


@dataclass(frozen=True, slots=True)
class ControllerSelection(Message):
    """Runtime choice of law and gains (key .../controller/select), sent by the console or the CLI."""

    SCHEMA: ClassVar[str] = "sbw.ControllerSelection"
    controller: str = ""
    preset: str = ""  # a named gain set of the law ("" = the thesis's), see controller_node.registry.PRESETS
    gains: dict[str, float] = field(default_factory=dict)  # on top of the preset


@dataclass(frozen=True, slots=True)
class HandwheelSetting(Message):
    """Runtime choice of reference (key .../handwheel/set): a profile spec or a manual target angle."""

    SCHEMA: ClassVar[str] = "sbw.HandwheelSetting"
    profile: str = "manual"  # a profile spec (see handwheel_node.profiles.parse_profile) or "manual"
    target_angle_rad: float = bounded(-_ANGLE, _ANGLE, 0.0)


@dataclass(frozen=True, slots=True)
class NetDelaySetting(Message):
    """New delay profiles for a running relay (key .../netdelay/<name>/set), from the console or the CLI.

    Each field is a profile spec (``foundation.delay_grammar``: "const:0.05", "jitter:0.01:0.03", ...)
    for one direction of the relay, named from the side that connects to it: ``up`` towards its
    target, ``down`` back; "" leaves that direction as it is. A spec the relay cannot parse is
    rejected and counted, and that setting changes nothing.
    """

    SCHEMA: ClassVar[str] = "sbw.NetDelaySetting"
    up: str = ""
    down: str = ""


LogLevel = Literal["debug", "info", "warning", "error"]


@dataclass(frozen=True, slots=True)
class NodeLog(Message):
    """One line of a node's log (key .../log/<node>): what it prints on stderr, for recordings and Foxglove."""

    SCHEMA: ClassVar[str] = "sbw.NodeLog"
    node: str = ""
    level: LogLevel = "info"
    text: str = ""


@dataclass(frozen=True, slots=True)
class ConsoleView(Message):
    """The console's view settings (key .../console/view): the car's speed on its path, the steering ratio."""

    SCHEMA: ClassVar[str] = "sbw.ConsoleView"
    speed_kmh: float = bounded(0.0, 1000.0, 30.0)
    steering_ratio: float = bounded(0.1, 100.0, 12.0)


@dataclass(frozen=True, slots=True)
class ArmCommand(Message):
    """An operator's re-arm (key .../wheel/arm, from the console or ``sbw arm``): clears latched safety trips
    on the wheel and the controller; the loop then re-engages on the next valid command."""

    SCHEMA: ClassVar[str] = "sbw.ArmCommand"
    operator: str = ""  # who asked: "console", "cli", ...


@dataclass(frozen=True, slots=True)
class ClockRequest(Message):
    """A node asks another for its time (key .../clock/<server>/request); its ``stamp_ns`` is t1 of
    ``foundation.clock``. Low rate (``foundation.clock.ClockClient``), plain JSON: it steers no actuator."""

    SCHEMA: ClassVar[str] = "sbw.ClockRequest"
    client: str = ""  # who asks: the reply names it, so a client takes only the answers to its own requests


@dataclass(frozen=True, slots=True)
class ClockReply(Message):
    """The answer (key .../clock/<server>/reply): t1 echoed, t2 when the request arrived, t3 its own ``stamp_ns``
    (the server's clock), for ``foundation.clock.ClockEstimator``."""

    SCHEMA: ClassVar[str] = "sbw.ClockReply"
    client: str = ""
    request_seq: int = bounded(0, 2**63 - 1, 0)
    origin_ns: int = bounded(0, 2**63 - 1, 0)  # t1, the request's stamp on the client's clock
    receive_ns: int = bounded(0, 2**63 - 1, 0)  # t2, on the server's clock


@dataclass(frozen=True, slots=True)
class RoadFeedback(Message):
    """The vehicle side's feedback to a bilateral hand-wheel (key .../controller/feedback), one a wheel sample.

    The road port's variables (``controller_node.road_port``): the rack torque estimate d_hat, the rack
    stiffness k_hat and the sample's road-wheel angle and velocity (the feel law's eq. F5-F6), the credit S of
    the vehicle port (eq. T4 of ``foundation.tdpa``) and that port's observed energy, and the backward wave's
    integral and energy (eq. W3-W5 of ``foundation.wave_variables``; zero unless the layer is ``wave``);
    ``stamp_ns`` is the vehicle's clock, which the hand-wheel echoes (eq. A1 of
    ``controller_node.reference_preview``).
    """

    SCHEMA: ClassVar[str] = "sbw.RoadFeedback"
    VERSION: ClassVar[int] = 3  # 3: the backward wave's energy
    E2E: ClassVar[bool] = True
    rack_torque_nm: float = bounded(-_TORQUE, _TORQUE, 0.0)  # d_hat
    rack_stiffness_nm_rad: float = bounded(-_RATE, _RATE, 0.0)  # k_hat
    wheel_angle_rad: float = bounded(-_ANGLE, _ANGLE, 0.0)  # th_w of the sample
    wheel_velocity_rad_s: float = bounded(-_RATE, _RATE, 0.0)
    credit_j: float = bounded(-_ENERGY, _ENERGY, 0.0)  # S
    vehicle_energy_j: float = bounded(-_ENERGY, _ENERGY, 0.0)  # W of the vehicle port
    wave_energy_j: float = bounded(0.0, _ENERGY, 0.0)  # int w_v^2 / 2 dt (passivity wave; eq. W6 bounds by it)


@dataclass(frozen=True, slots=True)
class HandwheelPort(Message):
    """A bilateral hand-wheel's port beside its reference (key .../handwheel/port), about 100 Hz.

    The echo of the newest feedback: its ``stamp_ns`` (0: none yet) and how long the hand-wheel has held it by
    its own clock (eq. A1 of ``controller_node.reference_preview``); the feel gain g, the vehicle port's
    power scaling (its effort F = g d_hat); the passivity layer, which tells the vehicle side what reference to
    track (``controller_node.road_port``), and the forward wave's integral and energy (eq. W2, W5 of
    ``foundation.wave_variables``; zero unless the layer is ``wave``).
    """

    SCHEMA: ClassVar[str] = "sbw.HandwheelPort"
    VERSION: ClassVar[int] = 3  # 3: the passivity layer, the forward wave's integral and energy
    E2E: ClassVar[bool] = True
    echo_stamp_ns: int = bounded(0, 2**63 - 1, 0)
    held_s: float = bounded(0.0, 1e6, 0.0)
    feel_gain: float = bounded(0.0, _GAIN, 0.0)  # g
    passivity: PassivityMode = "none"
    wave_integral: float = bounded(-_ENERGY, _ENERGY, 0.0)  # int u_h dt (passivity wave)
    wave_energy_j: float = bounded(0.0, _ENERGY, 0.0)  # int u_h^2 / 2 dt


@dataclass(frozen=True, slots=True)
class FeelSetting(Message):
    """Runtime choice of a bilateral hand-wheel's feel (key .../handwheel/feel), from the console: the driver's
    grip (a name of ``handwheel_node.driver.GRIPS``: hands-off is no hand on the wheel), the passivity layer
    and the feel gain g. The hand-wheel node refuses and counts a name it does not know."""

    SCHEMA: ClassVar[str] = "sbw.FeelSetting"
    grip: str = "firm"
    passivity: str = "tdpa"
    feel_gain: float = bounded(0.0, _GAIN, 0.3)


@dataclass(frozen=True, slots=True)
class BilateralTelemetry(Message):
    """A bilateral hand-wheel's loop for observers (key .../handwheel/telemetry): every period since the last one.

    One entry per loop period, in order, from the first feedback on: the node's time t (s since
    ``start_ns`` on its monotonic clock), the hand-wheel's state, the driver's intention and torque, the
    motor's torque, the road part it rendered and the estimate that came with the feedback (g d_hat), the
    ports' energies and what their controllers dissipated (``handwheel_node.bilateral``; the vehicle port's
    as the feedback carried it). ``sim.bilateral_live`` turns a run of these into the offline loop's record.
    """

    SCHEMA: ClassVar[str] = "sbw.BilateralTelemetry"
    start_ns: int = bounded(0, 2**63 - 1, 0)
    grip: str = ""
    passivity: str = ""
    feel_gain: float = bounded(0.0, _GAIN, 0.0)
    time_s: tuple[float, ...] = bounded(0.0, 1e9, ())
    handwheel_angle_rad: tuple[float, ...] = bounded(-_RATE, _RATE, ())
    handwheel_velocity_rad_s: tuple[float, ...] = bounded(-_RATE, _RATE, ())
    intended_angle_rad: tuple[float, ...] = bounded(-_RATE, _RATE, ())
    intended_velocity_rad_s: tuple[float, ...] = bounded(-_RATE, _RATE, ())
    driver_torque_nm: tuple[float, ...] = bounded(-_RATE, _RATE, ())
    motor_torque_nm: tuple[float, ...] = bounded(-_RATE, _RATE, ())
    felt_road_nm: tuple[float, ...] = bounded(-_RATE, _RATE, ())
    sent_estimate_nm: tuple[float, ...] = bounded(-_RATE, _RATE, ())
    road_energy_j: tuple[float, ...] = bounded(-_RATE, _RATE, ())
    road_dissipated_j: tuple[float, ...] = bounded(-_RATE, _RATE, ())
    stop_energy_j: tuple[float, ...] = bounded(-_RATE, _RATE, ())
    stop_dissipated_j: tuple[float, ...] = bounded(-_RATE, _RATE, ())
    vehicle_energy_j: tuple[float, ...] = bounded(-_RATE, _RATE, ())


ALL_MESSAGES: tuple[type[Message], ...] = (
    HandwheelCommand,
    WheelState,
    TorqueCommand,
    WheelTelemetry,
    NodeStatus,
    ControllerSelection,
    HandwheelSetting,
    NetDelaySetting,
    NodeLog,
    ConsoleView,
    ArmCommand,
    ClockRequest,
    ClockReply,
    RoadFeedback,
    HandwheelPort,
    FeelSetting,
    BilateralTelemetry,
)


# -- validation machinery ------------------------------------------------------------------------------------

E2E_FIELDS = ("e2e_id", "crc")  # appended to a control message's JSON object by foundation.e2e


def dump_json(body: dict[str, Any]) -> bytes:
    """Compact JSON, NaN and Infinity refused (the one serialiser of every message)."""
    return json.dumps(body, allow_nan=False, separators=(",", ":")).encode()


_MAX_MAP_ENTRIES = 128  # a CAN wheel's status counters: its own, two streams' E2E classes, the clock's, the bus's
_MAX_STRING = 256
_MAX_ARRAY = 256  # numbers of an array field: two of them, at 20 characters each, stay within MAX_PAYLOAD_BYTES
MAX_MAP_ENTRIES = _MAX_MAP_ENTRIES
MAX_STRING = _MAX_STRING  # characters of a string field (a longer log line is cut to it)
MAX_ARRAY = _MAX_ARRAY


def field_kinds(cls: type[Message]) -> tuple[tuple[str, Any], ...]:
    """(name, type) of every field of a message, in declaration order (the order of its wire forms)."""
    return tuple((name, kind) for name, (kind, _, _) in _field_specs(cls).items())


def field_bounds(cls: type[Message]) -> tuple[tuple[float, float], ...]:
    """(low, high) of every field in declaration order, as its check applies them ((-inf, inf): unbounded)."""
    return tuple(bounds or (-math.inf, math.inf) for _, _, bounds in _field_specs(cls).values())


def field_checks(cls: type[Message]) -> tuple[Checker, ...]:
    """The check ``decode`` applies to every field, in declaration order (the validated value, or MessageError)."""
    return tuple(check for _, check in _decoder(cls)[1])


def from_field_values(cls: type[M], values: Sequence[Any]) -> M:
    """A message from every field's value in declaration order, each through the check ``decode`` applies:
    a binary wire form (``foundation.wire``) is validated exactly as strictly as the JSON one."""
    _, checkers = _decoder(cls)
    if len(values) != len(checkers):
        raise MessageError(f"{cls.SCHEMA}: {len(values)} field values for {len(checkers)} fields")
    return cls(*[check(value) for (_, check), value in zip(checkers, values, strict=True)])


def _reject_constant(token: str) -> None:
    raise ValueError(f"{token} is not allowed")


def _field_specs(cls: type[Message]) -> dict[str, tuple[Any, bool, tuple[float, float] | None]]:
    cached = _SPEC_CACHE.get(cls)
    if cached is None:
        hints = get_type_hints(cls)
        cached = {
            f.name: (
                hints[f.name],
                f.default is MISSING and f.default_factory is MISSING,
                f.metadata.get("bounds"),
            )
            for f in fields(cls)
        }
        _SPEC_CACHE[cls] = cached
    return cached


_SPEC_CACHE: dict[type, dict[str, tuple[Any, bool, tuple[float, float] | None]]] = {}


Checker = Callable[[Any], Any]
_DECODERS: dict[type, tuple[frozenset[str], tuple[tuple[str, Checker], ...]]] = {}


def _decoder(cls: type[Message]) -> tuple[frozenset[str], tuple[tuple[str, Checker], ...]]:
    """Field names and one compiled checker per field (built once per message class)."""
    decoder = _DECODERS.get(cls)
    if decoder is None:
        spec = _field_specs(cls)
        checkers = tuple((name, _checker(cls.SCHEMA, name, kind, bounds)) for name, (kind, _, bounds) in spec.items())
        decoder = _DECODERS[cls] = (frozenset(spec), checkers)
    return decoder


def _checker(schema: str, name: str, kind: Any, bounds: tuple[float, float] | None) -> Checker:
    """A function that returns the validated value of one field or raises MessageError."""
    where = f"{schema}.{name}"
    low, high = bounds if bounds is not None else (-math.inf, math.inf)

    def fail(reason: str) -> NoReturn:
        raise MessageError(f"{where}: {reason}")

    if kind is bool:
        return lambda v: v if v is True or v is False else fail("expected true/false")
    if kind is int:

        def check_int(v: Any) -> int:
            if type(v) is not int:  # bool is not an int here
                fail("expected an integer")
            if not low <= v <= high:
                fail(f"{v} outside [{low}, {high}]")
            return v

        return check_int
    if kind is float:

        def check_float(v: Any) -> float:
            t = type(v)
            if t is not float and t is not int:
                fail("expected a number")
            try:
                v = float(v)
            except OverflowError:  # a JSON integer of hundreds of digits
                fail("out of range")
            if not low <= v <= high:  # also rejects inf (JSON 1e999) and NaN
                fail(f"{v} outside [{low}, {high}]" if math.isfinite(v) else "not finite")
            return v

        return check_float
    if kind is str:
        return lambda v: (
            v
            if type(v) is str and len(v) <= _MAX_STRING
            else fail(f"expected a string of at most {_MAX_STRING} characters")
        )
    if get_origin(kind) is Literal:
        allowed = get_args(kind)
        return lambda v: v if type(v) is str and v in allowed else fail(f"expected one of {list(allowed)}")
    if get_origin(kind) is dict:
        check_item = _checker(schema, f"{name}[]", float, None)

        def check_map(v: Any) -> dict[str, float]:
            if type(v) is not dict or len(v) > _MAX_MAP_ENTRIES:
                fail(f"expected an object of at most {_MAX_MAP_ENTRIES} numbers")
            out = {}
            for key, item in v.items():
                if len(key) > _MAX_STRING:
                    fail("key too long")
                out[key] = check_item(item)
            return out

        return check_map
    if get_origin(kind) is tuple:
        check_number = _checker(schema, f"{name}[]", float, bounds)

        def check_array(v: Any) -> tuple[float, ...]:
            if (type(v) is not list and type(v) is not tuple) or len(v) > _MAX_ARRAY:
                fail(f"expected an array of at most {_MAX_ARRAY} numbers")
            return tuple([check_number(item) for item in v])

        return check_array
    raise TypeError(f"{where}: unsupported field type {kind!r}")  # a programming error, not bad input


def _schema_of(kind: Any, bounds: tuple[float, float] | None) -> dict[str, Any]:
    if kind is bool:
        return {"type": "boolean"}
    if kind in (int, float):
        out: dict[str, Any] = {"type": "integer" if kind is int else "number"}
        if bounds is not None:
            out.update(minimum=bounds[0], maximum=bounds[1])
        return out
    if kind is str:
        return {"type": "string", "maxLength": _MAX_STRING}
    if get_origin(kind) is Literal:
        return {"enum": list(get_args(kind))}
    if get_origin(kind) is dict:
        return {"type": "object", "additionalProperties": {"type": "number"}, "maxProperties": _MAX_MAP_ENTRIES}
    if get_origin(kind) is tuple:
        return {"type": "array", "items": _schema_of(float, bounds), "maxItems": _MAX_ARRAY}
    raise TypeError(f"unsupported field type {kind!r}")


__all__ = [
    "ALL_MESSAGES",
    "ArmCommand",
    "BilateralTelemetry",
    "ClockReply",
    "ClockRequest",
    "ConsoleView",
    "ControllerSelection",
    "FeelSetting",
    "HandwheelCommand",
    "HandwheelPort",
    "HandwheelSetting",
    "Message",
    "MessageError",
    "NetDelaySetting",
    "NodeLog",
    "NodeStatus",
    "RoadFeedback",
    "TorqueCommand",
    "WheelState",
    "WheelTelemetry",
]
