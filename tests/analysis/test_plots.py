"""Figures are written as palette PNGs that keep every pixel of a line plot."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from PIL import Image

from hexwarp.analysis.plots import save_png


def _line_plot() -> Figure:
    figure = Figure(figsize=(4, 3))
    FigureCanvasAgg(figure)
    axes = figure.add_subplot()
    x = np.linspace(0, 10, 200)
    for k, colour in enumerate(("tab:red", "tab:purple", "tab:blue")):
        axes.plot(x, np.sin(x + k), color=colour, label=colour)
        axes.fill_between(x, np.sin(x + k) - 0.1, np.sin(x + k) + 0.1, color=colour, alpha=0.2)
    axes.legend()
    return figure


def test_save_png_is_a_smaller_palette_image_of_the_same_plot(tmp_path: Path) -> None:
    figure = _line_plot()
    full = io.BytesIO()
    figure.savefig(full, format="png", dpi=100)
    path = save_png(figure, tmp_path / "sub" / "plot.png", dpi=100)
    with Image.open(path) as saved, Image.open(io.BytesIO(full.getvalue())) as reference:
        assert saved.mode == "P" and saved.size == reference.size
        ours = np.asarray(saved.convert("RGB"), dtype=np.int16)
        truth = np.asarray(reference.convert("RGB"), dtype=np.int16)
    assert path.stat().st_size < 0.8 * len(full.getvalue())
    error = np.abs(ours - truth)
    assert np.mean(error) < 1.0 and np.percentile(error, 99.9) <= 24  # antialiased edges may move a shade
