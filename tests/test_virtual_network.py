"""Virtual network: the delay models and ``--delay`` parser (``sim.delay``) and the delay line (``sim.network``).

Every spec form parses to the right model and every malformed spec is a
ValueError with a one-line message naming the spec; the thesis delay follows
its formula; jitter is bounded and seeded. The delay line delivers at
send time + delay, hands out the newest arrival and drops (and counts) a packet
overtaken by a newer one, as a depth-1 latest-value-wins channel does.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from sim.delay import (
    ConstantDelay,
    JitterDelay,
    NoDelay,
    ThesisDelay,
    TraceDelay,
    parse_delay,
)
from sim.network import DelayLine

# --- parse_delay ------------------------------------------------------------------------------------


def test_parse_none():
    model = parse_delay("none")
    assert isinstance(model, NoDelay)
    assert model.delay_at(123.0) == 0.0 and model.max_delay_s == 0.0


def test_parse_const():
    model = parse_delay("const:0.005")
    assert model == ConstantDelay(0.005)
    assert model.delay_at(0.0) == model.delay_at(50.0) == model.max_delay_s == 0.005


def test_parse_thesis():
    model = parse_delay("thesis")
    assert model == ThesisDelay(0.02, 0.01)
    assert model.max_delay_s == 0.02


def test_parse_jitter_passes_the_seed():
    model = parse_delay("jitter:0.001:0.003", seed=4)
    assert isinstance(model, JitterDelay)
    assert (model.low_s, model.high_s, model.seed, model.max_delay_s) == (0.001, 0.003, 4, 0.003)
    again = parse_delay("jitter:0.001:0.003", seed=4)
    assert [model.delay_at(0.0) for _ in range(5)] == [again.delay_at(0.0) for _ in range(5)]


def test_parse_trace(tmp_path):
    path = tmp_path / "delay.csv"
    path.write_text("# t, delay\n0.0, 0.001\n1.0, 0.003\n3.0, 0.002\n")
    model = parse_delay(f"trace:{path}")
    assert isinstance(model, TraceDelay)
    assert model.delay_at(-1.0) == pytest.approx(0.001)  # held at the ends
    assert model.delay_at(0.5) == pytest.approx(0.002)  # linear interpolation
    assert model.delay_at(2.0) == pytest.approx(0.0025)
    assert model.delay_at(10.0) == pytest.approx(0.002)
    assert model.max_delay_s == pytest.approx(0.003)


@pytest.mark.parametrize(
    "spec",
    [
        "bogus",
        "",
        "none:1",
        "thesis:2",
        "const",
        "const:",
        "const:abc",
        "const:-0.01",
        "const:nan",
        "jitter",
        "jitter:0.01",
        "jitter:0.01:0.02:0.03",
        "jitter:0.02:0.01",
        "jitter:-0.01:0.02",
        "jitter:a:b",
        "trace:",
        "trace:/nonexistent/delay.csv",
    ],
)
def test_bad_specs_are_one_line_value_errors(spec):
    with pytest.raises(ValueError) as info:
        parse_delay(spec)
    message = str(info.value)
    assert message.startswith(f"bad delay {spec!r}")
    assert "\n" not in message


@pytest.mark.parametrize(
    ("content", "reason"),
    [
        ("0.0, 0.001\n", "one row"),
        ("0.0, 0.001\n0.0, 0.002\n", "repeated time"),
        ("0.0\n1.0\n", "one column"),
        ("0.0, 0.001\n1.0, -0.002\n", "negative delay"),
        ("0.0, x\n1.0, 0.002\n", "not a number"),
    ],
)
def test_bad_trace_files(tmp_path, content, reason):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    with pytest.raises(ValueError) as info:
        parse_delay(f"trace:{path}")
    assert str(info.value).startswith("bad delay 'trace:"), reason
    assert "\n" not in str(info.value)


def test_parse_none_gives_a_generic_hint():
    with pytest.raises(ValueError, match="none, const:S, thesis, jitter:LO:HI or trace:FILE"):
        parse_delay("bogus")


# --- models ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("t", [0.0, 1.0, 20.0, 157.0, 400.0, 1000.0])
def test_thesis_delay_formula(t):
    assert ThesisDelay().delay_at(t) == pytest.approx(0.02 * abs(math.sin(0.01 * t)), abs=1e-18)
    assert ThesisDelay().delay_at(t) >= 0.0  # also where sin(0.01 t) < 0 (t = 400)


def test_thesis_delay_custom():
    assert ThesisDelay(0.1, 2.0).delay_at(0.25) == pytest.approx(0.1 * math.sin(0.5))


def test_jitter_is_bounded_and_seeded():
    model = JitterDelay(0.002, 0.008, seed=9)
    first = np.array([model.delay_at(k * 1e-3) for k in range(5000)])
    assert first.min() >= 0.002 and first.max() <= 0.008
    assert first.min() < 0.0022 and first.max() > 0.0078  # it does spread over the interval
    model.reset()
    assert np.array_equal(first, [model.delay_at(k * 1e-3) for k in range(5000)])
    same = JitterDelay(0.002, 0.008, seed=9)
    assert np.array_equal(first, [same.delay_at(0.0) for _ in range(5000)])
    other = JitterDelay(0.002, 0.008, seed=10)
    assert not np.array_equal(first, [other.delay_at(0.0) for _ in range(5000)])


def test_jitter_with_equal_bounds_is_constant():
    model = JitterDelay(0.004, 0.004)
    assert {model.delay_at(0.0) for _ in range(10)} == {0.004}


@pytest.mark.parametrize(("low", "high"), [(0.02, 0.01), (-0.001, 0.01)])
def test_jitter_bounds_validation(low, high):
    with pytest.raises(ValueError, match="LO <= HI"):
        JitterDelay(low, high)


def test_constant_delay_validation():
    with pytest.raises(ValueError, match=">= 0"):
        ConstantDelay(-1e-3)


# --- DelayLine --------------------------------------------------------------------------------------


@dataclass
class Scripted:
    """A delay model answering from a list: makes reordering explicit."""

    delays: list[float]
    _k: int = field(default=0)

    def delay_at(self, t: float) -> float:
        d = self.delays[self._k]
        self._k += 1
        return d

    def reset(self) -> None:
        self._k = 0

    @property
    def max_delay_s(self) -> float:
        return max(self.delays)


def test_zero_delay_delivers_at_once():
    line: DelayLine[str] = DelayLine(NoDelay())
    assert line.receive(0.0) is None
    line.send(0.5, "a")
    got = line.receive(0.5)
    assert got is not None
    assert (got.value, got.sent_at, got.delay_s, got.sequence) == ("a", 0.5, 0.0, 1)


def test_constant_delay_delivers_after_it():
    line: DelayLine[int] = DelayLine(ConstantDelay(0.005))
    line.send(0.0, 1)
    assert line.receive(0.0) is None
    assert line.receive(0.0049) is None
    got = line.receive(0.005)
    assert got is not None and got.value == 1 and got.delay_s == pytest.approx(0.005)


def test_receive_keeps_the_last_delivery_until_a_newer_arrives():
    line: DelayLine[int] = DelayLine(ConstantDelay(0.002))
    line.send(0.0, 1)
    line.send(0.001, 2)
    assert line.receive(0.0025).value == 1
    assert line.receive(0.0029).value == 1
    assert line.receive(0.003).value == 2
    assert line.receive(1.0).value == 2


def test_receive_returns_the_newest_of_several_arrivals():
    line: DelayLine[int] = DelayLine(ConstantDelay(0.01))
    for k in range(5):
        line.send(k * 1e-3, k)
    got = line.receive(1.0)
    assert got.value == 4 and got.sequence == 5
    assert line.dropped == 0  # superseded in order, not overtaken


def test_overtaken_packet_is_dropped_and_counted():
    line: DelayLine[str] = DelayLine(Scripted([0.010, 0.002]))
    line.send(0.0, "old")  # arrives at 0.010
    line.send(0.001, "new")  # arrives at 0.003: overtakes "old"
    assert line.receive(0.005).value == "new"
    assert line.receive(0.02).value == "new"  # "old" arrives, but it is older than what we hold
    assert line.dropped == 1


def test_overtaken_packet_is_dropped_when_both_arrive_in_one_receive():
    line: DelayLine[str] = DelayLine(Scripted([0.010, 0.002]))
    line.send(0.0, "old")
    line.send(0.001, "new")
    assert line.receive(0.05).value == "new"
    assert line.dropped == 1


def test_jitter_drops_exactly_the_overtaken_packets():
    seed, lo, hi, ts = 3, 0.0, 0.005, 1e-3
    line: DelayLine[int] = DelayLine(JitterDelay(lo, hi, seed))
    received = []
    n = 2000
    for k in range(n):
        t = k * ts
        line.send(t, k)
        got = line.receive(t)
        received.append(-1 if got is None else got.value)
    line.receive(n * ts + 1.0)
    regen = JitterDelay(lo, hi, seed)  # the same seed replays the line's delays
    arrivals = np.array([k * ts + regen.delay_at(k * ts) for k in range(n)])
    later_min = np.minimum.accumulate(arrivals[::-1])[::-1]  # min arrival of packets k..n-1
    overtaken = int(np.sum(arrivals[:-1] > later_min[1:]))
    assert overtaken > 0
    assert line.dropped == overtaken
    assert all(b >= a for a, b in itertools.pairwise(received))  # never goes back


def test_reset_clears_the_line_and_the_model():
    line: DelayLine[int] = DelayLine(JitterDelay(0.0, 0.01, seed=1))
    for k in range(50):
        line.send(k * 1e-3, k)
        line.receive(k * 1e-3)
    line.reset()
    assert line.receive(10.0) is None and line.dropped == 0 and line.current is None
    line.send(0.0, 7)
    assert line.receive(1.0).sequence == 1
