"""The wire messages (``foundation.messages``): round trip, strict decoding, JSON Schema, fuzzing.

Every message of ``ALL_MESSAGES`` survives encode -> decode unchanged. Decoding
is strict: anything that is not exactly a valid message of the expected schema
raises ``MessageError``, never another exception (a node only catches
``MessageError``: any other exception escaping ``decode`` kills the node). Each
message's ``json_schema()`` accepts its own encoded output and rejects mutated
ones, checked with a tiny validator written here (no new dependency). A seeded
fuzz loop throws random bytes and random JSON mutations of valid messages at
every decoder.
"""

from __future__ import annotations

import json
import math
import random
from typing import Any

import pytest

from foundation.messages import (
    ALL_MESSAGES,
    E2E_FIELDS,
    MAX_MAP_ENTRIES,
    MAX_PAYLOAD_BYTES,
    ArmCommand,
    BilateralTelemetry,
    ClockReply,
    ClockRequest,
    ConsoleView,
    ControllerSelection,
    FeelSetting,
    HandwheelCommand,
    HandwheelPort,
    HandwheelSetting,
    Message,
    MessageError,
    NetDelaySetting,
    NodeLog,
    NodeStatus,
    RoadFeedback,
    TorqueCommand,
    WheelState,
    WheelTelemetry,
)
from tests.support.message_vocabulary import SCHEMA_VOCABULARY, VOCABULARY, schema_errors

# One instance per message with a non-default value in every field.
EXAMPLES: dict[type[Message], Message] = {
    HandwheelCommand: HandwheelCommand(
        seq=7,
        stamp_ns=123_456_789,
        angle_rad=0.25,
        velocity_rad_s=-1.5,
        acceleration_rad_s2=3.0e2,
        profile="sine:1:1",
    ),
    WheelState: WheelState(
        seq=2**40,
        stamp_ns=2**62,
        plant_time_s=12.5,
        measured_angle_rad=0.1,
        true_angle_rad=0.1001,
        true_velocity_rad_s=-0.7,
        applied_torque_nm=-39.5,
        applied_sample_seq=2**40 - 1,
        loop_delay_s=0.0012,
        reference_angle_rad=0.0999,
        tracking_error_rad=2e-4,
        watchdog="engaged",
    ),
    TorqueCommand: TorqueCommand(
        seq=3,
        stamp_ns=99,
        torque_nm=12.25,
        sample_seq=41,
        sample_stamp_ns=98,
        reference_angle_rad=-0.3,
        reference_velocity_rad_s=0.2,
        reference_acceleration_rad_s2=-0.1,
        estimated_velocity_rad_s=0.19,
        controller="adaptive",
        surface=-1.0e3,
        saturated=True,
        gains={"K0": 0.5, "K1": 1.25e-3},
    ),
    WheelTelemetry: WheelTelemetry(
        seq=6,
        stamp_ns=2**50,
        sample_seq=2**40,
        plant_time_s=12.5,
        measured_angle_rad=0.1,
        true_angle_rad=0.1001,
        true_velocity_rad_s=-0.7,
        applied_torque_nm=-39.5,
        loop_delay_s=0.0012,
        reference_angle_rad=0.0999,
        tracking_error_rad=2e-4,
        watchdog="fault",
        window_samples=20,
        engaged_samples=19,
        engaged_torque_sq_sum=1.5e3,
        loop_delays_s=(4.1e-4, 3.9e-4),
        tracking_errors_rad=(2e-4, -1e-4),
    ),
    NodeStatus: NodeStatus(
        seq=1,
        stamp_ns=5,
        node="wheel",
        state="fault",
        uptime_s=3.5,
        metrics={"rate_hz": 999.5, "loop_delay_p99_ms": 2.0},
        counters={"samples": 1000.0, "rejected.sbw.TorqueCommand": 3.0},
        detail="watchdog: no command for 0.05 s",
    ),
    ControllerSelection: ControllerSelection(seq=4, stamp_ns=8, controller="pid", gains={"kp": 120.0}),
    HandwheelSetting: HandwheelSetting(seq=9, stamp_ns=10, profile="step:0.5:4", target_angle_rad=-0.4),
    NetDelaySetting: NetDelaySetting(seq=11, stamp_ns=12, up="jitter:0.01:0.03", down=""),
    NodeLog: NodeLog(seq=2, stamp_ns=11, node="wheel", level="warning", text="CPU wake-up latency not held"),
    ConsoleView: ConsoleView(seq=5, stamp_ns=12, speed_kmh=55.0, steering_ratio=14.5),
    ArmCommand: ArmCommand(seq=11, stamp_ns=12, operator="console"),
    ClockRequest: ClockRequest(seq=13, stamp_ns=1_000_000_000_000, client="controller"),
    ClockReply: ClockReply(
        seq=14,
        stamp_ns=2_000_150_000_100,
        client="controller",
        request_seq=13,
        origin_ns=1_000_000_000_000,
        receive_ns=2_000_150_000_000,
    ),
    RoadFeedback: RoadFeedback(
        seq=8,
        stamp_ns=2**45,
        rack_torque_nm=-12.5,
        rack_stiffness_nm_rad=3.25,
        wheel_angle_rad=0.4,
        wheel_velocity_rad_s=-0.9,
        credit_j=1.5,
        vehicle_energy_j=-0.25,
        wave_energy_j=12.25,
    ),
    HandwheelPort: HandwheelPort(
        seq=9,
        stamp_ns=2**46,
        echo_stamp_ns=2**45,
        held_s=0.003,
        feel_gain=0.3,
        passivity="wave",
        wave_integral=4.75,
        wave_energy_j=20.5,
    ),
    FeelSetting: FeelSetting(seq=3, stamp_ns=4, grip="hands-off", passivity="none", feel_gain=0.5),
    BilateralTelemetry: BilateralTelemetry(
        seq=4,
        stamp_ns=2**47,
        start_ns=2**40,
        grip="light",
        passivity="tdpa",
        feel_gain=0.3,
        time_s=(1.0, 1.001),
        handwheel_angle_rad=(0.5, 0.501),
        handwheel_velocity_rad_s=(1.0, 0.99),
        intended_angle_rad=(0.51, 0.511),
        intended_velocity_rad_s=(0.98, 0.97),
        driver_torque_nm=(0.3, 0.31),
        motor_torque_nm=(-1.2, -1.25),
        felt_road_nm=(1.1, 1.15),
        sent_estimate_nm=(1.1, 1.2),
        road_energy_j=(0.5, 0.51),
        road_dissipated_j=(0.0, 0.01),
        stop_energy_j=(0.0, 0.0),
        stop_dissipated_j=(0.0, 0.0),
        vehicle_energy_j=(0.4, 0.41),
    ),
}


def body_of(message: Message) -> dict[str, Any]:
    return json.loads(message.encode())


def raw(body: Any) -> bytes:
    """JSON text of ``body``, NaN and Infinity literals allowed (as a hostile publisher could send)."""
    return json.dumps(body, allow_nan=True).encode()


def with_field(message: Message, name: str, value: Any) -> bytes:
    body = body_of(message)
    body[name] = value
    return raw(body)


def without_field(message: Message, name: str) -> bytes:
    body = body_of(message)
    del body[name]
    return raw(body)


def test_every_message_has_an_example():
    assert set(EXAMPLES) == set(ALL_MESSAGES)


@pytest.mark.parametrize("cls", ALL_MESSAGES, ids=lambda c: c.__name__)
def test_round_trip(cls):
    message = EXAMPLES[cls]
    payload = message.encode()
    assert isinstance(payload, bytes)
    assert cls.decode(payload) == message
    assert cls.decode(bytearray(payload)) == message
    assert cls.decode(payload.decode()) == message
    body = json.loads(payload)
    assert body["schema"] == cls.SCHEMA and body["version"] == cls.VERSION


@pytest.mark.parametrize("cls", ALL_MESSAGES, ids=lambda c: c.__name__)
def test_round_trip_of_defaults(cls):
    message = cls(seq=0, stamp_ns=0)
    assert cls.decode(message.encode()) == message


@pytest.mark.parametrize("cls", ALL_MESSAGES, ids=lambda c: c.__name__)
def test_optional_fields_take_their_defaults(cls):
    body = {"schema": cls.SCHEMA, "version": cls.VERSION, "seq": 1, "stamp_ns": 2}
    assert cls.decode(raw(body)) == cls(seq=1, stamp_ns=2)


def test_integer_is_accepted_for_a_float_field():
    decoded = TorqueCommand.decode(with_field(EXAMPLES[TorqueCommand], "torque_nm", 3))
    assert decoded.torque_nm == 3.0 and isinstance(decoded.torque_nm, float)


# --- rejection --------------------------------------------------------------------------------------------

TC = EXAMPLES[TorqueCommand]
WS = EXAMPLES[WheelState]

BAD_PAYLOADS: dict[str, tuple[type[Message], bytes | str]] = {
    "empty": (TorqueCommand, b""),
    "not json": (TorqueCommand, b"hello"),
    "truncated json": (TorqueCommand, TC.encode()[:-1]),
    "invalid utf-8": (TorqueCommand, b'{"schema": "\xff\xfe"}'),
    "json array": (TorqueCommand, b"[1, 2, 3]"),
    "json string": (TorqueCommand, b'"sbw.TorqueCommand"'),
    "json number": (TorqueCommand, b"42"),
    "json null": (TorqueCommand, b"null"),
    "wrong schema": (TorqueCommand, WS.encode()),
    "schema missing": (TorqueCommand, without_field(TC, "schema")),
    "schema not a string": (TorqueCommand, with_field(TC, "schema", 1)),
    "wrong version": (TorqueCommand, with_field(TC, "version", Message.VERSION + 1)),
    "previous version": (TorqueCommand, with_field(TC, "version", Message.VERSION - 1)),
    "version missing": (TorqueCommand, without_field(TC, "version")),
    "version as string": (TorqueCommand, with_field(TC, "version", str(Message.VERSION))),
    "missing seq": (TorqueCommand, without_field(TC, "seq")),
    "missing stamp_ns": (WheelState, without_field(WS, "stamp_ns")),
    "unknown field": (TorqueCommand, with_field(TC, "brake", 1.0)),
    "bool for int": (TorqueCommand, with_field(TC, "sample_seq", True)),
    "float for int": (TorqueCommand, with_field(TC, "seq", 3.0)),
    "string for int": (TorqueCommand, with_field(TC, "stamp_ns", "99")),
    "string for float": (TorqueCommand, with_field(TC, "torque_nm", "1.0")),
    "bool for float": (TorqueCommand, with_field(TC, "torque_nm", False)),
    "null for float": (TorqueCommand, with_field(TC, "torque_nm", None)),
    "list for float": (TorqueCommand, with_field(TC, "torque_nm", [1.0])),
    "int for bool": (TorqueCommand, with_field(TC, "saturated", 1)),
    "number for string": (TorqueCommand, with_field(TC, "controller", 5)),
    "NaN literal": (TorqueCommand, with_field(TC, "torque_nm", math.nan)),
    "Infinity literal": (TorqueCommand, with_field(TC, "torque_nm", math.inf)),
    "-Infinity literal": (WheelState, with_field(WS, "true_angle_rad", -math.inf)),
    "NaN in a map": (TorqueCommand, with_field(TC, "gains", {"K0": math.nan})),
    "float overflowing to inf": (TorqueCommand, TC.encode().replace(b'"torque_nm":12.25', b'"torque_nm":1e400')),
    "torque above bound": (TorqueCommand, with_field(TC, "torque_nm", 1.0e5)),
    "torque below bound": (TorqueCommand, with_field(TC, "torque_nm", -1.0e5)),
    "angle above bound": (WheelState, with_field(WS, "true_angle_rad", 1.0e4 + 1.0)),
    "negative seq": (TorqueCommand, with_field(TC, "seq", -1)),
    "seq of 2**63": (TorqueCommand, with_field(TC, "sample_seq", 2**63)),
    "negative loop delay": (WheelState, with_field(WS, "loop_delay_s", -1e-3)),
    "negative plant time": (WheelState, with_field(WS, "plant_time_s", -1.0)),
    "oversized payload": (NodeStatus, with_field(EXAMPLES[NodeStatus], "detail", "x" * MAX_PAYLOAD_BYTES)),
    "oversized str payload": (TorqueCommand, " " * (MAX_PAYLOAD_BYTES + 1)),
    "string too long": (NodeStatus, with_field(EXAMPLES[NodeStatus], "detail", "x" * 257)),
    "bad watchdog literal": (WheelState, with_field(WS, "watchdog", "armed")),
    "watchdog literal wrong case": (WheelState, with_field(WS, "watchdog", "Engaged")),
    "watchdog not a string": (WheelState, with_field(WS, "watchdog", 1)),
    "too many map entries": (
        TorqueCommand,
        with_field(TC, "gains", {f"g{i}": float(i) for i in range(MAX_MAP_ENTRIES + 1)}),
    ),
    "map not an object": (TorqueCommand, with_field(TC, "gains", [1.0, 2.0])),
    "string in a map": (NodeStatus, with_field(EXAMPLES[NodeStatus], "counters", {"samples": "1"})),
    "bool in a map": (ControllerSelection, with_field(EXAMPLES[ControllerSelection], "gains", {"kp": True})),
    "map key too long": (ControllerSelection, with_field(EXAMPLES[ControllerSelection], "gains", {"k" * 257: 1.0})),
}


@pytest.mark.parametrize("case", sorted(BAD_PAYLOADS))
def test_decode_rejects(case):
    cls, payload = BAD_PAYLOADS[case]
    with pytest.raises(MessageError):
        cls.decode(payload)


def test_exactly_64_map_entries_are_accepted():
    gains = {f"g{i}": float(i) for i in range(64)}
    assert TorqueCommand.decode(with_field(TC, "gains", gains)).gains == gains


def test_bounds_are_inclusive():
    assert TorqueCommand.decode(with_field(TC, "torque_nm", 1.0e4)).torque_nm == 1.0e4
    assert TorqueCommand.decode(with_field(TC, "sample_seq", 2**63 - 1)).sample_seq == 2**63 - 1


# Payloads on which the obvious decoding raises something other than MessageError; each is one a hostile or
# broken publisher can send. The node adapters catch only MessageError (foundation/node.py NodeIO.decode), so
# any other exception escaping decode() terminates the receiving node.
HOSTILE_PAYLOADS: dict[str, tuple[type[Message], bytes]] = {
    # 400-digit integer in a float field: float() of it raises OverflowError (foundation/messages.py, _check)
    "huge integer in a float field": (
        TorqueCommand,
        TC.encode().replace(b'"torque_nm":12.25', b'"torque_nm":1' + b"0" * 400),
    ),
    "huge integer in a map": (
        NodeStatus,
        with_field(EXAMPLES[NodeStatus], "metrics", {"x": 10**400}),
    ),
    # 5000 nested arrays (10 kB, under MAX_PAYLOAD_BYTES): json.loads raises RecursionError
    "deeply nested json": (TorqueCommand, b"[" * 5000 + b"]" * 5000),
    "deeply nested field": (
        TorqueCommand,
        b'{"schema":"sbw.TorqueCommand","version":2,"seq":1,"stamp_ns":1,"gains":{"a":'
        + b"[" * 5000
        + b"]" * 5000
        + b"}}",
    ),
    # version true == 1 in Python: an equality check takes it for version 1, although json_schema() says const 1
    "version true": (TorqueCommand, with_field(TC, "version", True)),
}


@pytest.mark.parametrize("case", sorted(HOSTILE_PAYLOADS))
def test_decode_rejects_hostile_payloads_with_message_error(case):
    cls, payload = HOSTILE_PAYLOADS[case]
    assert len(payload) <= MAX_PAYLOAD_BYTES
    try:
        cls.decode(payload)
        outcome = "decode accepted it"
    except MessageError:
        return
    except Exception as exc:
        outcome = f"decode raised {type(exc).__name__} ({str(exc)[:80]}), not MessageError"
    pytest.fail(outcome)


# --- JSON Schema ------------------------------------------------------------------------------------------


def test_schema_checker_itself():
    schema = {
        "type": "object",
        "properties": {"n": {"type": "integer", "minimum": 0, "maximum": 3}, "s": {"enum": ["a"]}},
        "required": ["n"],
        "additionalProperties": False,
    }
    assert schema_errors(schema, {"n": 2, "s": "a"}) == []
    assert schema_errors(schema, {"n": 4})
    assert schema_errors(schema, {"n": True})
    assert schema_errors(schema, {"n": 1, "s": "b"})
    assert schema_errors(schema, {"s": "a"})
    assert schema_errors(schema, {"n": 1, "x": 0})
    assert schema_errors(schema, [])


@pytest.mark.parametrize("cls", ALL_MESSAGES, ids=lambda c: c.__name__)
def test_json_schema_describes_the_message(cls):
    schema = cls.json_schema()
    assert schema["title"] == cls.SCHEMA
    assert schema["type"] == "object" and schema["additionalProperties"] is False
    assert {"schema", "version", "seq", "stamp_ns"} <= set(schema["required"])
    wire_only = set(E2E_FIELDS) if cls.E2E else set()  # the E2E data ID and CRC (foundation.e2e)
    assert set(schema["properties"]) == set(body_of(EXAMPLES[cls])) | wire_only
    json.dumps(schema)  # serialisable as is


@pytest.mark.parametrize("cls", ALL_MESSAGES, ids=lambda c: c.__name__)
def test_json_schema_validates_own_output(cls):
    schema = cls.json_schema()
    for message in (EXAMPLES[cls], cls(seq=0, stamp_ns=0)):
        assert schema_errors(schema, body_of(message)) == []


def mutations(cls: type[Message]) -> dict[str, dict[str, Any]]:
    """Mutated bodies of the example, each invalid for the schema (and for decode)."""
    body = body_of(EXAMPLES[cls])
    out = {
        "unknown property": {**body, "extra": 1},
        "missing seq": {k: v for k, v in body.items() if k != "seq"},
        "wrong schema": {**body, "schema": "sbw.Other"},
        "wrong version": {**body, "version": cls.VERSION + 1},
        "bool seq": {**body, "seq": True},
        "negative seq": {**body, "seq": -1},
        "string stamp": {**body, "stamp_ns": "5"},
    }
    for name, value in body.items():
        if name in ("schema", "version", "seq", "stamp_ns"):
            continue
        if isinstance(value, bool):
            out[f"{name} as int"] = {**body, name: 1}
        elif isinstance(value, int | float):
            out[f"{name} as string"] = {**body, name: str(value)}
            out[f"{name} far out of bounds"] = {**body, name: 1e13}
        elif isinstance(value, str):
            out[f"{name} as number"] = {**body, name: 1}
        elif isinstance(value, dict):
            out[f"{name} with a string value"] = {**body, name: {"k": "v"}}
            out[f"{name} too big"] = {**body, name: {f"k{i}": 1.0 for i in range(MAX_MAP_ENTRIES + 1)}}
        elif isinstance(value, list):
            out[f"{name} with a string item"] = {**body, name: [*value, "1"]}
            out[f"{name} with an item far out of bounds"] = {**body, name: [*value, 1e13]}
            out[f"{name} too long"] = {**body, name: [0.0] * 257}
    if cls is WheelState:
        out["bad watchdog"] = {**body, "watchdog": "armed"}
    return out


@pytest.mark.parametrize("cls", ALL_MESSAGES, ids=lambda c: c.__name__)
def test_json_schema_rejects_mutations_that_decode_rejects(cls):
    schema = cls.json_schema()
    for name, mutated in mutations(cls).items():
        assert schema_errors(schema, mutated), f"schema accepted mutation {name!r}"
        with pytest.raises(MessageError):
            cls.decode(raw(mutated))


# --- fuzzing -------------------------------------------------------------------------------------------------

# for comparing decode with the schema: values whose decoding is otherwise tested (huge integers)


def _mutate_body(rng: random.Random, body: dict[str, Any], vocabulary: list[Any] = VOCABULARY) -> dict[str, Any]:
    body = dict(body)
    for _ in range(rng.randint(1, 3)):
        action = rng.random()
        keys = list(body)
        if action < 0.35 and keys:
            body[rng.choice(keys)] = rng.choice(vocabulary)
        elif action < 0.5 and keys:
            del body[rng.choice(keys)]
        elif action < 0.6:
            body[rng.choice(["extra", "Seq", "", "gains", "watchdog", "schema"])] = rng.choice(vocabulary)
        elif action < 0.7:
            body["schema"] = rng.choice(ALL_MESSAGES).SCHEMA
        elif action < 0.8 and keys:  # numeric nudge, possibly across a bound
            name = rng.choice(keys)
            value = body[name]
            if isinstance(value, int | float) and not isinstance(value, bool) and abs(value) < 1e300:
                body[name] = value * rng.choice([-1, 10, 1e4, 1e10]) + rng.choice([0, 1, -1, 0.5])
        else:
            body["version"] = rng.choice([0, 1, 2, 1.0, "1", None])
    return body


def _mutate_bytes(rng: random.Random, payload: bytes) -> bytes:
    data = bytearray(payload)
    for _ in range(rng.randint(1, 4)):
        action = rng.random()
        if not data:
            break
        i = rng.randrange(len(data))
        if action < 0.4:
            data[i] = rng.randrange(256)
        elif action < 0.6:
            del data[i : i + rng.randint(1, 8)]
        elif action < 0.8:
            data[i:i] = rng.choice([b"{", b"}", b"[", b'"', b",", b":", b"\\", b"NaN", b"-", b"e9", b"\x00"])
        else:
            data = data[:i]
    return bytes(data)


def _check_outcome(cls: type[Message], payload: bytes) -> bool:
    """Decode must return a valid message of ``cls`` or raise MessageError; True if it decoded."""
    try:
        message = cls.decode(payload)
    except MessageError:
        return False
    except Exception as exc:  # the property under test
        raise AssertionError(
            f"{cls.__name__}.decode raised {type(exc).__name__}: {str(exc)[:100]} for {payload[:120]!r}"
        ) from None
    assert type(message) is cls
    assert cls.decode(message.encode()) == message
    assert schema_errors(cls.json_schema(), body_of(message)) == []
    return True


def test_fuzz_random_bytes():
    rng = random.Random(20240611)
    for _ in range(1500):
        size = rng.choice([0, 1, 2, 8, 64, 512])
        payload = bytes(rng.randrange(256) for _ in range(rng.randint(0, size)))
        for cls in ALL_MESSAGES:
            _check_outcome(cls, payload)


def test_fuzz_json_mutations_of_valid_messages():
    rng = random.Random(7)
    decoded = 0
    cases = 0
    for _ in range(3000):
        source = rng.choice(list(EXAMPLES.values()))
        body = _mutate_body(rng, body_of(source))
        payload = json.dumps(body, allow_nan=True).encode()
        if rng.random() < 0.3:
            payload = _mutate_bytes(rng, payload)
        for cls in ALL_MESSAGES:
            cases += 1
            decoded += _check_outcome(cls, payload)
    # the mutations are not all fatal: some still decode (so the accepting path is exercised too)
    assert 0 < decoded < cases


def test_fuzz_json_mutations_agree_with_the_schema():
    """Where the schema can judge (no NaN, no over-long map keys or payloads), decode agrees with it."""
    rng = random.Random(11)
    for _ in range(2000):
        cls = rng.choice(ALL_MESSAGES)
        body = _mutate_body(rng, body_of(EXAMPLES[cls]), SCHEMA_VOCABULARY)
        payload = json.dumps(body, allow_nan=True)
        if "NaN" in payload or "Infinity" in payload:
            continue
        try:
            cls.decode(payload)
            accepted = True
        except MessageError:
            accepted = False
        errors = schema_errors(cls.json_schema(), body)
        assert accepted == (not errors), f"decode {'accepted' if accepted else 'rejected'} {body}: {errors}"
