"""Velocity estimation from the encoder: Kalman estimator against a plain finite difference.

What it measures: the RMS error (rad/s) of the pinion-velocity estimate against
the true plant velocity, for ``controller_node.estimator.VelocityEstimator``
and for the backward finite difference ``finite_difference_velocity`` of the
same quantised, noisy encoder samples (``wheel_node.sensor.Encoder``, 12 bit,
seeded) at 1 kHz. The chapter-2 adaptive law (lambda = 100) tracks
th^d = sin(t) over the thesis plant for ``--duration`` s (default 20).

  (i)  in the loop: ``ClosedLoop(sensor=Encoder(), estimator=VelocityEstimator())``;
       KF = ``measured_velocity`` (the estimate the controller used),
       FD = finite difference of that run's ``sensor_angle``;
  (ii) offline: the exact-feedback run's true angle is sampled by a fresh
       Encoder and filtered by a fresh VelocityEstimator (``step(z, dt, tau)``
       with the torque held over the previous period) and by finite difference.
The first ``--skip`` samples (default 100, 0.1 s) are left out of every RMS
(filter start-up). Every row is compared with FD on the same samples. Rows:
the default ``EstimatorParams()`` (model "cv", torque_input False, q = 30
(rad/s^2)^2/Hz), marked, and the other models each at its own tuned process
noise PSD q (``MODELS``): "ca" at q = 1e6 (rad/s^3)^2/Hz (the value that keeps
the lambda = 100 law stable in the loop), "cv" + torque_input at q = 30
(rad/s^2)^2/Hz; the other fields stay at their defaults. q is printed per row.

Target: the default KF's velocity RMS error at least 3x lower than FD's in the
loop measurement (i). Exit status 0 when met, 1 otherwise. Deterministic
(seeded encoder noise): no timing, so no repeats.

Run: ``cd /work/main && PYTHONPATH=. python benchmarks/kf_velocity.py [--json]``
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from typing import Any

import numpy as np

from controller_node.adaptive import AdaptiveController, AdaptiveParams
from controller_node.estimator import EstimatorParams, VelocityEstimator, finite_difference_velocity
from handwheel_node.profiles import Sine
from sbw.cli import emit
from sim.closed_loop import ClosedLoop, SimConfig, SimResult, simulate
from wheel_node.plant import SbwPlant
from wheel_node.sensor import Encoder, EncoderParams

CONTROLLER_PERIOD_S = 1e-3
LAMBDA = 100.0
MIN_RATIO = 3.0
# (label, EstimatorParams fields); rows without process_noise_psd use the default's q (the default row itself)
MODELS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("ca", {"model": "ca", "torque_input": False, "process_noise_psd": 1.0e6}),  # (rad/s^3)^2/Hz
    ("cv", {"model": "cv", "torque_input": False}),
    ("cv+torque_input", {"model": "cv", "torque_input": True, "process_noise_psd": 30.0}),  # (rad/s^2)^2/Hz
)


def log(message: str) -> None:
    sys.stderr.write(message + "\n")
    sys.stderr.flush()


def model_label(p: EstimatorParams) -> str:
    return p.model + ("+torque_input" if p.torque_input else "")


def run_loop(duration_s: float, encoder: Encoder | None, estimator: VelocityEstimator | None) -> SimResult:
    loop = ClosedLoop(
        SbwPlant(),
        AdaptiveController(AdaptiveParams(lambda_=LAMBDA)),
        Sine(1.0, 1.0),
        sensor=encoder,
        estimator=estimator,
    )
    return simulate(loop, SimConfig(duration_s, CONTROLLER_PERIOD_S))


def rms_error(estimate: np.ndarray, truth: np.ndarray, skip: int) -> float:
    err = np.asarray(estimate)[skip:] - np.asarray(truth)[skip:]
    err = err[np.isfinite(err)]
    return float(np.sqrt(np.mean(np.square(err)))) if err.size else float("nan")


def row(
    label: str, params: EstimatorParams, default: bool, kf: np.ndarray, fd: np.ndarray, truth: np.ndarray, skip: int
) -> dict[str, Any]:
    kf_rms, fd_rms = rms_error(kf, truth, skip), rms_error(fd, truth, skip)
    return {
        "model": label,
        "default": default,
        "process_noise_psd": params.q,
        "kf_rms_rad_s": kf_rms,
        "fd_rms_rad_s": fd_rms,
        "fd_over_kf": fd_rms / kf_rms if kf_rms > 0.0 else float("inf"),
        "samples": max(0, len(truth) - skip),
    }


def measure(args: argparse.Namespace) -> dict[str, Any]:
    default = EstimatorParams()
    encoder_params = EncoderParams(seed=args.seed)
    dt = CONTROLLER_PERIOD_S
    # default first, then the other models
    models = sorted(MODELS, key=lambda m: model_label(replace(default, **m[1])) != model_label(default))

    in_loop = []
    for label, fields in models:
        params = replace(default, **fields)
        log(f"in the loop: encoder + KF {label}, {args.duration:g} s")
        result = run_loop(args.duration, Encoder(encoder_params), VelocityEstimator(params))
        fd = finite_difference_velocity(result.sensor_angle, dt)
        r = row(label, params, params == default, result.measured_velocity, fd, result.velocity, args.skip)
        metrics = result.metrics()
        r.update(
            diverged_at_s=result.diverged_at_s,
            loop_rms_error_deg=metrics.rms_error_deg,
            loop_rms_torque_nm=metrics.rms_torque_nm,
        )
        in_loop.append(r)

    log(f"offline: exact-feedback run, {args.duration:g} s")
    exact = run_loop(args.duration, None, None)
    encoder = Encoder(encoder_params)
    samples = np.array([encoder.read(float(angle)) for angle in exact.angle])
    fd = finite_difference_velocity(samples, dt)
    held = np.concatenate(([0.0], exact.torque_applied[:-1]))  # torque held over [t_{k-1}, t_k]
    offline = []
    for label, fields in models:
        params = replace(default, **fields)
        log(f"offline: KF {label}")
        kf = VelocityEstimator(params)
        estimate = np.array([kf.step(float(z), dt, float(tau))[1] for z, tau in zip(samples, held, strict=True)])
        offline.append(row(label, params, params == default, estimate, fd, exact.velocity, args.skip))
    exact_metrics = exact.metrics()

    target_row = in_loop[0]
    met = bool(target_row["default"] and target_row["diverged_at_s"] is None and target_row["fd_over_kf"] >= MIN_RATIO)
    return {
        "duration_s": args.duration,
        "controller_period_s": dt,
        "skipped_samples": args.skip,
        "encoder": {
            "counts_per_rev": encoder_params.counts_per_rev,
            "resolution_rad": encoder_params.resolution_rad,
            "noise_std_rad": encoder_params.noise_std_rad,
            "seed": encoder_params.seed,
        },
        "default_estimator": {
            "model": model_label(default),
            "process_noise_psd": default.q,
            "measurement_variance": default.measurement_variance,
        },
        "in_loop": in_loop,
        "offline": offline,
        "offline_exact_run": {"diverged_at_s": exact.diverged_at_s, "rms_error_deg": exact_metrics.rms_error_deg},
        "target": f"default KF >= {MIN_RATIO:g}x lower than FD, in the loop",
        "ratio": target_row["fd_over_kf"],
        "passed": met,
    }


def text(r: dict[str, Any]) -> str:
    enc, d = r["encoder"], r["default_estimator"]
    lines = [
        f"velocity RMS error vs the true plant velocity, adaptive law (lambda={LAMBDA:g}), sin(t), "
        f"{r['duration_s']:g} s at {1.0 / r['controller_period_s']:g} Hz",
        f"encoder: {enc['counts_per_rev']} counts/rev (LSB {enc['resolution_rad']:.3e} rad), "
        f"noise std {enc['noise_std_rad']:g} rad, seed {enc['seed']}; "
        f"first {r['skipped_samples']} samples skipped (filter start-up)",
        f"default estimator: {d['model']}, q = {d['process_noise_psd']:g}; other rows: each model at its own tuned q",
        "  (q is a PSD: (rad/s^2)^2/Hz, white acceleration, for cv; (rad/s^3)^2/Hz, white jerk, for ca)",
        "",
        f"{'measurement':<13}{'KF model':<22}{'q':>9}{'KF rad/s':>10}{'FD rad/s':>10}{'FD/KF':>8}   loop",
    ]
    for name, rows in (("(i) in loop", r["in_loop"]), ("(ii) offline", r["offline"])):
        for x in rows:
            label = x["model"] + (" (default)" if x["default"] else "")
            if name.startswith("(i)"):
                loop = f"RMS err {x['loop_rms_error_deg']:.3f} deg, RMS tau {x['loop_rms_torque_nm']:.2f} Nm"
                if x["diverged_at_s"] is not None:
                    loop += f", DIVERGED at {x['diverged_at_s']:.3f} s"
            else:
                loop = "exact-feedback run, encoder only observes"
            lines.append(
                f"{name:<13}{label:<22}{x['process_noise_psd']:>9g}{x['kf_rms_rad_s']:>10.4f}{x['fd_rms_rad_s']:>10.4f}"
                f"{x['fd_over_kf']:>7.2f}x   {loop}"
            )
    lines += [
        "",
        f"target: {r['target']}: {r['ratio']:.2f}x -> " + ("PASS" if r["passed"] else "FAIL"),
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds (default 20)")
    parser.add_argument("--skip", type=int, default=100, help="start-up samples left out of the RMS (default 100)")
    parser.add_argument("--seed", type=int, default=0, help="encoder noise seed (default 0)")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    args = parser.parse_args(argv)
    if args.duration <= 0.0:
        parser.error("--duration must be positive")
    if args.skip < 0 or args.skip >= round(args.duration / CONTROLLER_PERIOD_S):
        parser.error("--skip must be >= 0 and shorter than the run")
    result = measure(args)
    emit(result, args.json, text)
    return 0 if result["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
