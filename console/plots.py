"""The console's time plots: uPlot charts of the last ``window_s`` seconds, one colour per series."""

from __future__ import annotations

import numpy as np
import viser


def relative_time() -> dict[str, dict[str, bool]]:
    """uPlot's scales for seconds before now (not dates); a dict of its own for each plot."""
    return {"x": {"time": False, "auto": True}, "y": {"auto": True}}


def add_time_plot(
    gui: viser.GuiApi, title: str, window_s: float, series: tuple[tuple[str, str], ...], aspect: float
) -> viser.GuiUplotHandle:
    """A plot of ``series`` ((label, colour) each) against seconds before now, empty until its first data."""
    x = np.linspace(-window_s, 0.0, 2)
    return gui.add_uplot(
        data=(x, *(np.zeros_like(x) for _ in series)),
        scales=relative_time(),  # type: ignore[arg-type]
        aspect=aspect,
        title=title,
        series=(
            viser.uplot.Series(label="t (s)"),
            *(viser.uplot.Series(label=label, stroke=colour, width=2) for label, colour in series),
        ),
    )
