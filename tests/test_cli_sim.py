"""The ``sbw sim`` and ``sbw bound`` command line, run as a real subprocess.

``--json`` must print exactly one JSON object on stdout; a bad argument must
be exactly one line on stderr with exit status 2 and no traceback. The thesis
commands carry the thesis values beside the measured ones and write their PNG
figures where ``--figures`` says. All commands of this module are started
once, in parallel, by a module-scoped fixture (they are deterministic).

The entry point is ``python -m sbw`` (``sbw/__main__.py``, the same as the
``sbw`` console script).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from controller_node.laws.delay_bound import delay_bounds

REPO = Path(__file__).resolve().parents[1]
RUN = ["sim", "run", "--json", "--duration", "2"]
JITTERED = [*RUN, "--sensor", "encoder", "--delay", "jitter:0.001:0.004", "--sensor-delay", "jitter:0:0.002"]
BILATERAL = ["--initial-angle", "0.8", "--rack-force", "single-track", "--reference-delay", "const:0.05",
             "--feedback-delay", "const:0.05"]  # fmt: skip

COMMANDS: dict[str, list[str]] = {
    "run": RUN,
    "encoder": [*RUN, "--sensor", "encoder"],
    "delay_thesis": [*RUN, "--delay", "thesis"],
    "delay_const": [*RUN, "--delay", "const:0.005"],
    "torque_limit": [*RUN, "--torque-limit", "20"],
    "gain": [*RUN, "--gain", "lambda_=50"],
    "lost": [*RUN, "--controller", "pid", "--delay", "const:0.05"],
    "through_loss": [*RUN, "--controller", "pid", "--delay", "const:0.05", "--through-loss"],
    "predictor": [*RUN, "--controller", "predictor", "--delay", "const:0.1", "--plant-inertia", "0.168"],
    "playout": [*RUN, "--controller", "pid", "--delay", "jitter:0.001:0.004", "--playout-delay", "0.005"],
    "profile": [*RUN, "--profile", "chirp:0.5:0.1:1"],
    "vehicle": [*RUN, "--friction-scale", "1.3", "--rack-force-amplitude", "1500"],
    "seed": [*JITTERED, "--seed", "5"],
    "seeds": [*JITTERED, "--delay-seed", "5", "--sensor-delay-seed", "6", "--encoder-seed", "5"],
    "other_seeds": [*JITTERED, "--delay-seed", "5", "--sensor-delay-seed", "6", "--encoder-seed", "7"],
    "bad_profile": [*RUN, "--profile", "sine", "--amplitude", "2"],
    "bad_delay": [*RUN, "--delay", "bogus"],
    "bad_controller": [*RUN, "--controller", "nope"],
    "bad_amplitude": [*RUN, "--amplitude", "x"],
    "bad_gain_form": [*RUN, "--gain", "lambda_"],
    "bad_gain_name": [*RUN, "--gain", "nope=1"],
    "bad_plant": [*RUN, "--plant-damping", "-0.8"],
    "bad_base": [*RUN, "--controller", "predictor", "--gain", "base=nope"],
    "bilateral": [*RUN, "--duration", "4", "--handwheel", "bilateral", "--driver", "hands-off", *BILATERAL],
    "bilateral_bad_grip": [*RUN, "--handwheel", "bilateral", "--grip-change", "soon:firm"],
    "bilateral_predictor": [*RUN, "--handwheel", "bilateral", "--controller", "predictor"],
    "bound": ["bound", "--json"],
    "bad_q": ["bound", "--Q", "1,2"],
    "ch2": ["sim", "thesis-ch2", "--json", "--no-figures", "--duration", "3"],
    "ch3": ["sim", "thesis-ch3", "--json", "--no-figures", "--duration", "3"],
    "ch2_figures": ["sim", "thesis-ch2", "--json", "--duration", "1", "--figures", "{tmp}/ch2"],
    "ch3_figures": ["sim", "thesis-ch3", "--json", "--duration", "1", "--figures", "{tmp}/ch3"],
}
BAD = [
    "bad_profile",
    "bilateral_bad_grip",
    "bilateral_predictor",
    "bad_delay",
    "bad_controller",
    "bad_amplitude",
    "bad_gain_form",
    "bad_gain_name",
    "bad_q",
    "bad_plant",
    "bad_base",
]


def sbw(args: list[str]) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run(
        [sys.executable, "-m", "sbw", *args], cwd=REPO, env=env, capture_output=True, text=True, timeout=300
    )


@pytest.fixture(scope="module")
def cli(tmp_path_factory) -> dict[str, subprocess.CompletedProcess[str]]:
    tmp = tmp_path_factory.mktemp("figures")
    commands = {key: [a.replace("{tmp}", str(tmp)) for a in args] for key, args in COMMANDS.items()}
    with ThreadPoolExecutor(max_workers=max(2, os.cpu_count() or 2)) as pool:
        futures = {key: pool.submit(sbw, args) for key, args in commands.items()}
        return {key: future.result() for key, future in futures.items()}


def payload(proc: subprocess.CompletedProcess[str]) -> dict:
    """The one JSON object on stdout of a successful --json command."""
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == 1, proc.stdout
    value = json.loads(lines[0])
    assert isinstance(value, dict)
    return value


# --- sim run ---------------------------------------------------------------------------------------


def test_run_json_has_the_metrics(cli):
    p = payload(cli["run"])
    assert p["controller"] == "adaptive"
    for key in ("rms_error_deg", "rms_torque_nm", "max_error_deg"):
        assert isinstance(p[key], float) and p[key] >= 0.0
    assert p["rms_error_deg"] < 1.0  # the lambda = 100 law tracks sin(t)
    assert p["diverged_at_s"] is None
    assert p["conditions"]["duration_s"] == 2.0
    assert set(p["final_gains"]) == {"K0", "K1"}


def test_the_bilateral_choices_are_those_of_the_modules_that_define_them():
    from foundation import port_energy
    from handwheel_node import driver, feel, wheel_model
    from sbw.cli import bilateral
    from wheel_node.road import RACK_FORCES

    assert bilateral.PASSIVITY_MODES == port_energy.PASSIVITY_MODES
    assert bilateral.GRIP_NAMES == driver.GRIP_NAMES
    assert bilateral.FEEL_KINDS == feel.FEEL_KINDS
    assert tuple(wheel_model.DEVICES) == bilateral.DEVICES
    assert bilateral.RACK_FORCES == RACK_FORCES


def test_bilateral_run_json_has_the_keys_a_script_reads(cli):
    p = payload(cli["bilateral"])
    assert p["handwheel"] == "bilateral" and p["passivity"] == "tdpa" and p["driver"] == "hands-off"
    for key in ("fidelity_rms_pct", "feel_rms_pct", "energy_min_j", "rms_error_deg", "return_overshoot_deg"):
        assert isinstance(p[key], float), key
    assert p["stable"] is True
    assert p["energy_min_j"] >= -1e-9
    assert isinstance(p["return_settle_s"], float) and 0.0 < p["return_settle_s"] < 4.0  # released at t = 0
    assert p["conditions"]["reference_delay"] == "const:0.05" and p["conditions"]["rack_force"] == "single-track"


def test_run_stops_where_the_wheel_is_lost_unless_told_to_run_through(cli):
    lost, through = payload(cli["lost"]), payload(cli["through_loss"])
    assert lost["lost_at_s"] is not None and 0.0 < lost["lost_at_s"] < 1.0 and "45 deg" in lost["lost_reason"]
    assert lost["max_error_deg"] < 90.0  # stopped there: no thousands of degrees
    assert through["lost_at_s"] == lost["lost_at_s"] and through["max_error_deg"] > 10 * lost["max_error_deg"]
    assert payload(cli["run"])["lost_at_s"] is None


@pytest.mark.parametrize(
    ("key", "field", "value"),
    [
        ("encoder", "sensor", "encoder"),
        ("delay_thesis", "delay", "thesis"),
        ("delay_const", "delay", "const:0.005"),
        ("torque_limit", "torque_limit_nm", 20.0),
        ("gain", "gains", {"lambda_": "50"}),
        ("predictor", "plant_inertia_kgm2", 0.168),
        ("playout", "playout_delay_s", 0.005),
    ],
)
def test_run_options_work(cli, key, field, value):
    p = payload(cli[key])
    assert p["conditions"][field] == value
    assert p["diverged_at_s"] is None
    assert p["rms_error_deg"] < 5.0


def test_run_takes_a_profile_friction_rack_force_and_a_seed_per_stream(cli):
    assert payload(cli["profile"])["conditions"]["profile"] == "chirp:0.5:0.1:1"
    vehicle = payload(cli["vehicle"])["conditions"]
    assert (vehicle["friction_scale"], vehicle["rack_force_n"]) == (1.3, 1500.0)
    base = payload(cli["run"])["rms_error_deg"]
    assert payload(cli["profile"])["rms_error_deg"] != base and payload(cli["vehicle"])["rms_error_deg"] != base
    by_seed, by_streams = payload(cli["seed"]), payload(cli["seeds"])
    assert [by_seed["conditions"][k] for k in ("delay_seed", "sensor_delay_seed", "encoder_seed")] == [5, 6, 5]
    assert by_seed["rms_error_deg"] == by_streams["rms_error_deg"]  # --seed S: the streams S, S + 1 and S
    assert payload(cli["other_seeds"])["rms_error_deg"] != by_streams["rms_error_deg"]
    assert "--profile replaces A sin(w t)" in cli["bad_profile"].stderr


def test_run_options_change_the_result(cli):
    base = payload(cli["run"])["rms_error_deg"]
    for key in ("encoder", "delay_const", "torque_limit", "gain"):
        assert payload(cli[key])["rms_error_deg"] != base, key
    assert payload(cli["gain"])["rms_error_deg"] > base  # lambda = 50 tracks worse than 100 (Table 2)


def test_torque_limit_bounds_the_rms_torque(cli):
    assert payload(cli["torque_limit"])["rms_torque_nm"] <= 20.0


@pytest.mark.parametrize("key", BAD)
def test_bad_arguments_are_one_line_exit_2(cli, key):
    proc = cli[key]
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.splitlines()) == 1, proc.stderr
    assert "error" in proc.stderr
    assert proc.stdout == ""


def test_bad_argument_messages_name_the_problem(cli):
    assert "bogus" in cli["bad_delay"].stderr
    assert "nope" in cli["bad_controller"].stderr
    assert "--amplitude" in cli["bad_amplitude"].stderr
    assert "NAME=VALUE" in cli["bad_gain_form"].stderr
    assert "unknown parameter" in cli["bad_gain_name"].stderr
    assert "--Q" in cli["bad_q"].stderr
    assert "damping" in cli["bad_plant"].stderr
    assert "unknown base law 'nope'" in cli["bad_base"].stderr


def test_predictor_run_reports_its_horizon_and_mode(cli):
    p = payload(cli["predictor"])
    assert p["controller"] == "predictor" and p["conditions"]["plant_damping_nms"] == 0.8
    assert abs(p["final_gains"]["horizon_ms"] - 100.0) < 1e-6 and p["final_gains"]["mode"] == 0.0


# --- bound -----------------------------------------------------------------------------------------


def test_bound_json(cli):
    p = payload(cli["bound"])
    report = delay_bounds()
    assert p["artdc_max_delay_s"] == pytest.approx(report.artdc_max_delay_s, rel=1e-12)
    assert p["arolc_max_delay_s"] == pytest.approx(report.arolc_max_delay_s, rel=1e-12)
    assert p["artdc_max_delay_s"] == pytest.approx(0.1791, abs=1e-4)
    assert p["arolc_max_delay_s"] == pytest.approx(0.1267, abs=1e-4)
    assert p["lemma_3_4_conditions_hold"] is True
    assert p["omega_condition_holds"] is True
    assert p["params"] == {"K": 1.0, "omega": 0.5, "eta": 0.7, "r": 1.01, "Q": [1.0, 0.0, 0.0, 1.0]}


# --- thesis experiments ------------------------------------------------------------------------------


def test_thesis_ch2_rows(cli):
    p = payload(cli["ch2"])
    rows = p["rows"]
    assert [(r["controller"], r["lambda"]) for r in rows] == [("asmc", 100.0), ("adaptive", 100.0), ("adaptive", 50.0)]
    thesis = [(r["thesis_rms_error_deg"], r["thesis_rms_torque_nm"]) for r in rows]
    assert thesis == [(0.785, 11.067), (0.517, 6.957), (0.697, 6.196)]
    # the improvements Table 2 prints in brackets: 34.14 %, 37.13 %, 11.21 %, 44.01 %
    assert rows[1]["thesis_error_improvement_pct"] == pytest.approx(34.14, abs=0.01)
    assert rows[1]["thesis_torque_improvement_pct"] == pytest.approx(37.13, abs=0.01)
    assert rows[2]["thesis_error_improvement_pct"] == pytest.approx(11.21, abs=0.01)
    assert rows[2]["thesis_torque_improvement_pct"] == pytest.approx(44.01, abs=0.01)
    assert "error_improvement_pct" not in rows[0]
    for r in rows:
        assert r["diverged_at_s"] is None and r["rms_error_deg"] > 0.0
    assert rows[1]["rms_error_deg"] < rows[2]["rms_error_deg"] < rows[0]["rms_error_deg"]
    assert p["ordering"]["lambda100_beats_asmc_on_error"] is True
    assert p["ordering"]["lambda50_more_error_than_lambda100"] is True
    assert p["assumptions"]["duration_s"] == 3.0
    assert "figures" not in p


def test_thesis_ch3_rows(cli):
    p = payload(cli["ch3"])
    rows = p["rows"]
    assert [(r["controller"], r["variant"]) for r in rows] == [
        ("arolc", "as_written"),
        ("artdc", "as_written"),
        ("arolc", "tuned"),
        ("artdc", "tuned"),
    ]
    for r in rows:
        assert r["rms_error_deg"] > 0.0 and r["diverged_at_s"] is None
        assert ("error_improvement_pct" in r) == (r["controller"] == "artdc")  # over AROLC of the same variant
    assert set(p["delay_bounds"]) == {"as_written", "tuned"}
    assert p["delay_bounds"]["as_written"]["artdc_max_delay_s"] == pytest.approx(0.1791, abs=1e-4)
    assert p["delay_bounds"]["tuned"]["omega"] == 20.0
    assert p["assumptions"]["delay"] == "thesis"
    assert "figures" not in p


@pytest.mark.parametrize("key", ["ch2", "ch3"])
def test_assumption_notes_state_the_duration_that_was_run(cli, key):
    """The notes state the duration that was run (``--duration 3``: 3 s), never a fixed "20 s".

    sim.scenarios promises "the assumptions printed beside the results are
    exactly the ones used", so a duration note must come from the conditions
    (``duration_s``), not from the fixed CH2_NOTES/CH3_NOTES strings.
    """
    assumptions = payload(cli[key])["assumptions"]
    stated = [float(x) for x in re.findall(r"(\d+(?:\.\d+)?) s\b", assumptions["duration"])]
    assert all(d == assumptions["duration_s"] for d in stated), assumptions["duration"]


@pytest.mark.parametrize(
    ("key", "names"),
    [
        ("ch2_figures", ["ch2_tracking.png", "ch2_gains.png", "ch2_lambda.png"]),
        (
            "ch3_figures",
            [
                f"ch3_{v}_{kind}.png"
                for v in ("as_written", "tuned")
                for kind in ("tracking", "gammas", "beta_rho", "state")
            ],
        ),
    ],
)
def test_figures_are_written(cli, key, names):
    p = payload(cli[key])
    paths = [Path(f) for f in p["figures"]]
    assert sorted(path.name for path in paths) == sorted(names)
    for path in paths:
        assert path.is_file() and path.stat().st_size > 1000
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert path.parent.name == key.split("_")[0]  # inside the --figures folder
