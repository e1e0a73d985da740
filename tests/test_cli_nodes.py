"""The node commands' flags and the console's choices stay in step with the registry; the CLI stays light."""

from __future__ import annotations

import subprocess
import sys

import pytest

from console.model import GAIN_SLIDERS, LAW_CHOICES, law_label
from controller_node.estimation.estimator import DEFAULT_MODEL, MODELS
from controller_node.registry import controller_names, make_params, resolve_gains
from sbw.cli.main import build_parser
from sbw.cli.nodes import CLOCKS, CONTROLLERS, DEFAULT_ESTIMATOR, ESTIMATOR_MODELS

REPO = __import__("pathlib").Path(__file__).resolve().parents[1]


def test_the_cli_offers_exactly_the_registered_controllers() -> None:
    assert tuple(controller_names()) == CONTROLLERS


def test_the_cli_offers_exactly_the_clock_sources() -> None:
    from controller_node.core import CLOCK_SOURCES
    from sim.clocks import CLOCK_MODES

    assert CLOCKS == CLOCK_SOURCES and (*CLOCKS, "oracle") == CLOCK_MODES
    parser = build_parser()
    assert parser.parse_args(["controller"]).clock == "exchange"
    assert parser.parse_args(["sim", "run", "--clock", "oracle"]).clock == "oracle"
    from sbw.demo.cluster import node_commands

    command = node_commands(parser.parse_args(["demo", "--clock", "system"]), (0.2, 512))["controller"]
    assert command[command.index("--clock") + 1] == "system"


def test_the_cli_offers_exactly_the_estimator_models() -> None:
    assert (ESTIMATOR_MODELS, DEFAULT_ESTIMATOR) == (MODELS, DEFAULT_MODEL)
    parser = build_parser()
    assert parser.parse_args(["controller"]).estimator == DEFAULT_MODEL
    assert parser.parse_args(["controller", "--estimator", "disturbance"]).estimator == "disturbance"
    demo = parser.parse_args(["demo", "--estimator", "disturbance"])
    from sbw.demo.cluster import node_commands

    command = node_commands(demo, (0.2, 512))["controller"]
    assert command[command.index("--estimator") + 1] == "disturbance"


def test_the_demo_passes_the_rack_force_to_the_wheel_and_its_speed_to_the_console() -> None:
    from sbw.demo.cluster import node_commands

    parser = build_parser()
    thesis = node_commands(parser.parse_args(["demo"]), (0.2, 512))
    assert "--rack-force" not in thesis["wheel"] and "--speed" not in thesis["console"]  # a thesis run: neither flag
    road = node_commands(parser.parse_args(["demo", "--rack-force", "single-track", "--speed", "50"]), (0.2, 512))
    wheel, console = road["wheel"], road["console"]
    assert wheel[wheel.index("--rack-force") + 1] == "single-track" and wheel[wheel.index("--speed") + 1] == "50.0"
    assert console[console.index("--speed") + 1] == "50.0"  # the console starts at the wheel's speed
    assert parser.parse_args(["wheel"]).rack_force == "thesis"


def test_the_demos_recorder_runs_real_time_below_every_node(tmp_path) -> None:
    from sbw.demo.cluster import recorder_command, recorder_priority

    parser = build_parser()
    for nodes, recorder in ((50, 40), (5, 1), (2, 1), (1, 0), (0, 0)):
        assert recorder_priority(nodes) == recorder
        demo = parser.parse_args(["demo", "--rt-priority", str(nodes), "--record", str(tmp_path / "run.mcap")])
        command = recorder_command(demo)
        assert command[command.index("--rt-priority") + 1] == str(recorder)
        assert recorder < nodes or nodes == 0


@pytest.mark.parametrize("label", list(LAW_CHOICES))
def test_every_console_law_choice_resolves_to_valid_params(label: str) -> None:
    controller, preset = LAW_CHOICES[label]
    params = make_params(controller, resolve_gains(controller, preset))
    for slider in GAIN_SLIDERS[controller]:
        value = getattr(params, slider.name)
        assert slider.low <= value <= slider.high, f"{label}: {slider.name}={value} outside its slider"
    assert law_label(controller, preset) == label


def test_every_law_has_gain_sliders_naming_real_parameters() -> None:
    for controller in CONTROLLERS:
        fields = vars(type(make_params(controller)))["__dataclass_fields__"]
        for slider in GAIN_SLIDERS[controller]:
            assert slider.name in fields, (controller, slider.name)


def test_unknown_preset_is_a_value_error() -> None:
    with pytest.raises(ValueError, match="unknown preset"):
        resolve_gains("adaptive", "tuned")


OFFLINE = [
    ["--help"],
    ["sim", "run", "--duration", "0.05", "--json"],
    ["bound", "--json"],
    ["sweep", "--controllers", "pid", "--delays", "0", "--duration", "0.05", "--workers", "1", "--json"],
]


@pytest.mark.parametrize("argv", OFFLINE)
def test_offline_commands_never_load_zenoh_or_viser(argv: list[str]) -> None:
    code = (
        "import runpy, sys; sys.argv = ['sbw', *sys.argv[1:]]\n"
        "try:\n    runpy.run_module('sbw', run_name='__main__')\n"
        "except SystemExit:\n    pass\n"
        "print('LOADED', sorted(m for m in ('zenoh', 'viser') if m in sys.modules), file=sys.stderr)\n"
    )
    result = subprocess.run([sys.executable, "-c", code, *argv], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert "LOADED []" in result.stderr, result.stderr[-2000:]


def test_help_texts_are_plain_text_without_docstring_markup() -> None:
    from sbw.cli.main import build_parser

    parser = build_parser()
    subcommands = parser._subparsers._group_actions[0].choices  # type: ignore[union-attr]
    texts = {"sbw": parser.format_help(), **{name: p.format_help() for name, p in subcommands.items()}}
    marked = {name: text for name, text in texts.items() if "``" in text}
    assert not marked, f"reStructuredText markup in --help: {sorted(marked)}"
    description = texts["sbw"].split("\n\n")[1]  # the paragraph after the (wrapped) usage lines
    from sbw.cli import main

    assert " ".join(description.split()) == main.__doc__.splitlines()[0]  # the module's first line, as it reads


@pytest.mark.parametrize(
    ("command", "flag"), [(["sim", "run"], "--delay"), (["demo"], "--net-delay"), (["netdelay"], "--up")]
)
def test_every_delay_flag_states_the_one_profile_grammar(command: list[str], flag: str) -> None:
    from foundation.delay_grammar import DELAY_FORMS
    from sbw.cli.main import build_parser

    parser = build_parser()
    for name in command:
        parser = next(a for a in parser._actions if a.dest in ("command", "sim_command")).choices[name]  # type: ignore
    help_text = next(a.help for a in parser._actions if flag in a.option_strings)
    assert DELAY_FORMS in help_text


@pytest.mark.parametrize(
    "argv",
    [
        ["--target", "127.0.0.1:1"],
        ["--listen", "127.0.0.1:1"],
        ["--listen", "nohost", "--target", "127.0.0.1:1"],
        ["--listen", "127.0.0.1:70000", "--target", "127.0.0.1:1"],
        ["--listen", "127.0.0.1:0", "--target", "127.0.0.1:1", "--up", "const:-1"],
        ["--listen", "127.0.0.1:0", "--target", "127.0.0.1:1", "--down", "jitter:2:1"],
        ["--listen", "127.0.0.1:0", "--target", "127.0.0.1:1", "--name", "bad/name"],
    ],
    ids=" ".join,
)
def test_netdelay_bad_arguments_are_one_line_and_status_2(argv: list[str]) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "sbw", "netdelay", *argv], cwd=REPO, capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 2, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and "error" in result.stderr, result.stderr


def test_the_law_is_limited_to_the_wheel_actuators_torque_unless_both_are_unlimited() -> None:
    from controller_node.node import build_core
    from foundation.signals import ACTUATOR_TORQUE_LIMIT_NM
    from wheel_node.actuator import ActuatorLimits

    def law_limit(*flags: str) -> float | None:
        return build_core(build_parser().parse_args(["controller", *flags])).params.torque_limit_nm

    assert law_limit() == ACTUATOR_TORQUE_LIMIT_NM == ActuatorLimits.realistic().torque_limit_nm
    assert law_limit("--torque-limit", "25") == 25.0
    assert law_limit("--no-actuator-limits") is None
    result = subprocess.run(
        [sys.executable, "-m", "sbw", "controller", "--torque-limit", "-1"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert "--torque-limit must be positive" in result.stderr
