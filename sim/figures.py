"""PNG figures of the thesis experiments and the delay sweep (matplotlib, Agg backend; files only, no windows)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from sim.closed_loop import SimConfig
from sim.scenarios import RunOutcome
from sim.sweep import TOLERANCE_DEG, SweepRow


def save_figure(fig: plt.Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _tracking(outcomes: Sequence[RunOutcome], title: str, path: Path) -> Path:
    """Desired vs actual angle (top) and tracking error (bottom), cf. thesis Figs. 2.3, 2.5, 3.1."""
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    first = outcomes[0].result
    top.plot(first.time, np.degrees(first.reference_angle), "k--", lw=1.2, label="desired")
    for o in outcomes:
        r = o.result
        top.plot(r.time, np.degrees(r.angle), lw=1.0, label=o.spec.label)
        bottom.plot(r.time, np.degrees(r.angle - r.reference_angle), lw=1.0, label=o.spec.label)
    top.set_ylabel("pinion angle (deg)")
    top.set_title(title)
    top.legend(loc="upper right", fontsize=8)
    bottom.set_ylabel("error (deg)")
    bottom.set_xlabel("time (s)")
    bottom.grid(alpha=0.3)
    return save_figure(fig, path)


def _gains(outcomes: Sequence[RunOutcome], names: Sequence[str], title: str, path: Path) -> Path:
    """Adaptive gains over time, one panel per run."""
    fig, axes = plt.subplots(len(outcomes), 1, figsize=(8, 2.4 * len(outcomes)), sharex=True, squeeze=False)
    for ax, o in zip(axes[:, 0], outcomes, strict=True):
        for name in names:
            if name in o.result.gains and np.any(o.result.gains[name]):
                ax.plot(o.result.time, o.result.gains[name], lw=1.0, label=name)
        ax.set_title(o.spec.label, fontsize=9)
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0, 0].figure.suptitle(title)
    axes[-1, 0].set_xlabel("time (s)")
    return save_figure(fig, path)


def _state(outcome: RunOutcome, path: Path) -> Path:
    """th vs th^d and th' vs th^d', cf. thesis Fig. 3.4."""
    r = outcome.result
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    top.plot(r.time, r.reference_angle, "k--", lw=1.2, label="th^d")
    top.plot(r.time, r.angle, lw=1.0, label="th")
    top.set_ylabel("angle (rad)")
    top.legend(loc="upper right", fontsize=8)
    top.set_title(f"State response, {outcome.spec.label}")
    bottom.plot(r.time, r.reference_velocity, "k--", lw=1.2, label="th^d'")
    bottom.plot(r.time, r.velocity, lw=1.0, label="th'")
    bottom.set_ylabel("velocity (rad/s)")
    bottom.set_xlabel("time (s)")
    bottom.legend(loc="upper right", fontsize=8)
    return save_figure(fig, path)


def chapter_2_figures(asmc: RunOutcome, lambda_100: RunOutcome, lambda_50: RunOutcome, out: Path) -> list[Path]:
    return [
        _tracking(
            [asmc, lambda_100], "Tracking: ASMC vs proposed (lambda=100), cf. Fig. 2.1", out / "ch2_tracking.png"
        ),
        _gains([asmc, lambda_100, lambda_50], ["K", "K0", "K1"], "Adaptive gains, cf. Fig. 2.2", out / "ch2_gains.png"),
        _tracking([lambda_100, lambda_50], "Proposed: lambda=100 vs lambda=50, cf. Fig. 2.3", out / "ch2_lambda.png"),
    ]


def chapter_3_figures(outcomes: Sequence[RunOutcome], out: Path) -> list[Path]:
    paths: list[Path] = []
    for variant in dict.fromkeys(o.spec.variant for o in outcomes):
        runs = [o for o in outcomes if o.spec.variant == variant]
        artdc = next(o for o in runs if o.spec.controller == "artdc")
        paths += [
            _tracking(runs, f"Scenario 1 vs 2 ({variant}), cf. Fig. 3.1", out / f"ch3_{variant}_tracking.png"),
            _gains(
                [artdc], ["gamma0", "gamma1", "gamma2"], "gamma-hat, cf. Fig. 3.2", out / f"ch3_{variant}_gammas.png"
            ),
            _gains([artdc], ["beta", "rho"], "beta and rho, cf. Fig. 3.3", out / f"ch3_{variant}_beta_rho.png"),
            _state(artdc, out / f"ch3_{variant}_state.png"),
        ]
    return paths


def sweep_figure(
    rows: Sequence[SweepRow],
    bounds: Mapping[str, float],
    path: Path,
    title: str = "",
    live: Sequence[SweepRow] | None = None,
) -> Path:
    """RMS error vs command-path delay, one curve per law (log y); the thesis's bounds as vertical lines.

    A lost run's RMS covers only the time up to the loss, so it is not drawn on the curve: the strip
    above marks, per law, every delay at which the wheel was lost. ``live`` rows (``sbw sweep --live``)
    are drawn dashed, with open circles, in their law's colour beside the offline ``rows`` (solid),
    their losses as open circles in the strip.
    """
    laws = list(dict.fromkeys([*(r.label for r in rows), *(r.label for r in live or ())]))
    fig, (strip, ax) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True, height_ratios=[1, 4], layout="constrained")
    for i, label in enumerate(laws):
        color = f"C{i % 10}"
        for source, line, marker in ((rows, "-", "."), (live or (), "--", "o")):
            law = sorted((r for r in source if r.label == label), key=lambda r: r.delay_s)
            if not law:
                continue
            delay_ms = np.array([1e3 * r.delay_s for r in law])
            lost = np.array([r.lost for r in law])
            rms = np.array([np.nan if r.lost else max(r.rms_error_deg, 1e-3) for r in law])
            live_law = source is live
            ax.plot(
                delay_ms,
                rms,
                line,
                color=color,
                lw=1.3,
                marker=marker,
                ms=5,
                mfc="none" if live_law else color,
                label=f"{label} (live)" if live_law else label,
            )
            lost_marker = dict(marker="o", mfc="none", ms=7) if live_law else dict(marker="x", ms=5)
            strip.plot(delay_ms[lost], np.full(lost.sum(), i), ls="none", color=color, mew=1.2, **lost_marker)
    ax.axhline(TOLERANCE_DEG, color="0.4", ls=":", lw=1.0, label=f"{TOLERANCE_DEG:g} deg (the tolerance rule)")
    for key, name, style in (
        ("artdc_max_delay_s", "Lemma 3.3 (ARTDC)", "--"),
        ("arolc_max_delay_s", "Lemma 3.4, eq. max2 (AROLC)", "-."),
    ):
        for axis in (strip, ax):
            axis.axvline(1e3 * bounds[key], color="k", ls=style, lw=1.0)
        ax.plot([], [], color="k", ls=style, lw=1.0, label=f"{name}: {1e3 * bounds[key]:.0f} ms")
    everything = [*rows, *(live or ())]
    ax.set_yscale("log")
    ax.set_xscale("symlog", linthresh=10.0, linscale=1.0)
    ticks = [0, 2, 4, 6, 8, 10, 20, 30, 50, 100, 200, 300]
    ax.set_xticks(ticks, [str(t) for t in ticks])
    ax.set_xlim(-0.5, max(1e3 * max(r.delay_s for r in everything), 1e3 * max(bounds.values())) * 1.05 + 1.0)
    ax.set_xlabel("command-path delay (ms; linear to 10 ms, log beyond)")
    ax.set_ylabel("RMS tracking error (deg)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="upper left", fontsize=7, ncol=2)
    strip.set_yticks(range(len(laws)), laws, fontsize=6)
    strip.set_ylim(-0.7, len(laws) - 0.3)
    strip.invert_yaxis()
    where = "x offline, o live" if live else ""
    strip.set_ylabel(f"lost\n(|e| > {SimConfig().loss_error_deg:g} deg)\n{where}", fontsize=7)
    strip.grid(alpha=0.3, axis="x")
    strip.set_title(title or "Delay tolerance of every law (offline, sin(t), thesis plant)", fontsize=9)
    return save_figure(fig, path)
