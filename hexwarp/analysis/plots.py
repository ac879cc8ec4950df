"""Figures for the paper's comparisons, drawn headless.

Uses matplotlib's object API (``Figure`` + the Agg canvas) instead of pyplot, so no
GUI backend is ever selected and no global figure state is kept between calls.
"""

from __future__ import annotations

import io
import textwrap
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from hexwarp.analysis.curves import AggregatedCurve
from hexwarp.analysis.gait import (BASE_SPEED, DUTY_FACTOR, FOOT_CLEARANCE, LEG_NAMES, PATH_PROGRESS, PITCH_RMS,
                                   ROLL_RMS, YAW_RATE_ERROR, stance_swing_segments)
from hexwarp.analysis.stats import METHODS, TERRAIN_TYPES, SuccessCell, report_level_summary, write_success_csv
from hexwarp.files import atomic_write

# Same colour for a method in every figure.
METHOD_COLORS: Mapping[str, str] = {"cpg": "tab:blue", "cpg_rl": "tab:orange", "foot_rl": "tab:green"}
_FALLBACK_COLORS = ("tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:gray", "tab:olive", "tab:cyan")
NOTE_FONT_SIZE = 8
NOTE_HEIGHT = 0.06  # fraction of the figure kept free at the bottom for the scale note


def method_color(method: str, index: int) -> str:
    """Fixed colour for the paper's methods, a stable fallback for others."""
    return METHOD_COLORS.get(method, _FALLBACK_COLORS[index % len(_FALLBACK_COLORS)])


def _new_figure(n_panels: int, panel_size: tuple[float, float], ncols: int) -> tuple[Figure, list[Axes]]:
    ncols = max(1, min(ncols, n_panels))
    nrows = int(np.ceil(n_panels / ncols))
    figure = Figure(figsize=(panel_size[0] * ncols, panel_size[1] * nrows + 0.6), layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(nrows, ncols, squeeze=False).ravel().tolist()
    for unused in axes[n_panels:]:
        unused.set_visible(False)
    return figure, axes[:n_panels]


def _add_note(figure: Figure, note: str | None) -> None:
    """Write the run-scale note under the panels, reserving room for all its lines so nothing overlaps."""
    if not note:
        return
    width_in, height_in = figure.get_size_inches()
    chars_per_line = max(40, int(width_in * 72 / (NOTE_FONT_SIZE * 0.55)))  # ~0.55 em per character
    text = textwrap.fill(note, width=chars_per_line)
    line_in = NOTE_FONT_SIZE * 1.35 / 72
    reserved = max(NOTE_HEIGHT, min(0.35, (text.count("\n") + 1) * line_in / height_in + 0.03))
    figure.get_layout_engine().set(rect=(0.0, reserved, 1.0, 1.0 - reserved))
    figure.text(0.01, 0.01, text, fontsize=NOTE_FONT_SIZE, ha="left", va="bottom")


def save_png(figure: Figure, path: str | Path, dpi: int = 120) -> Path:
    """Write ``figure`` as a 256-colour palette PNG.

    Figures are kept in git, where every byte stays in the history for good;
    line plots use a few dozen colours, so a palette keeps them pixel-faithful at ~1/3 of the bytes.
    """
    from PIL import Image  # matplotlib's own dependency

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=dpi)
    buffer.seek(0)
    with Image.open(buffer) as image:
        palette = image.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    with atomic_write(path, "wb") as handle:  # never a truncated figure under its name
        palette.save(handle, format="PNG", optimize=True)
    return path


def _ordered_methods(present: Iterable[str]) -> list[str]:
    """The paper's methods in their usual order first, then any others alphabetically."""
    present = set(present)
    return [m for m in METHODS if m in present] + sorted(present - set(METHODS))


def plot_curves(
    series: Mapping[str, Mapping[str, AggregatedCurve]],
    tags: Sequence[str],
    path: str | Path,
    title: str = "",
    scale_note: str = "",
) -> Path:
    """One panel per tag: mean over seeds as a line, ±1 std as a band, per method."""
    if not tags:
        raise ValueError("plot_curves needs at least one tag")
    figure, axes = _new_figure(len(tags), panel_size=(5.0, 3.2), ncols=2)
    methods = list(series)
    for axis, tag in zip(axes, tags, strict=True):
        for index, method in enumerate(methods):
            curve = series[method].get(tag)
            if curve is None:
                continue
            color = method_color(method, index)
            iterations, mean, std, n = curve
            axis.plot(iterations, mean, color=color, linewidth=1.5, label=f"{method} (n={n})")
            axis.fill_between(iterations, mean - std, mean + std, color=color, alpha=0.25, linewidth=0)
        axis.set_title(tag, fontsize=10)
        axis.set_xlabel("iteration")
        axis.xaxis.set_major_locator(MaxNLocator(integer=True))
        axis.grid(True, alpha=0.3)
        _legend_or_no_data(axis)
    return _finish(figure, title, scale_note, path)


def _legend_or_no_data(axis) -> None:
    """A legend where something was drawn, else say so: an empty panel must not look like zeros."""
    if axis.has_data():
        axis.legend(fontsize=8)
    else:
        axis.text(0.5, 0.5, "no data", transform=axis.transAxes, ha="center", va="center")


def _finish(figure, title: str, scale_note: str, path: str | Path) -> Path:
    if title:
        figure.suptitle(title)
    _add_note(figure, scale_note)
    return save_png(figure, path)


def plot_success(
    table: Iterable[SuccessCell],
    path: str | Path,
    scale_note: str = "",
    *,
    terrain_types: Sequence[str] = TERRAIN_TYPES,
    title: str = "Success rate by terrain difficulty",
    level_labels: Mapping[int, str] | None = None,
    xlabel: str = "difficulty level",
) -> Path:
    """One panel per terrain type: success rate vs level with Wilson error bars, per method.

    Methods are nudged sideways a little so that overlapping error bars stay readable.
    ``level_labels`` names the levels on the x axis (the stress test's "x1.5", ...).
    """
    cells = list(table)
    figure, axes = _new_figure(len(terrain_types), panel_size=(4.2, 3.4), ncols=len(terrain_types))
    methods = _ordered_methods(cell.method for cell in cells)
    offsets = (np.arange(len(methods)) - (len(methods) - 1) / 2) * 0.08
    for axis, terrain_type in zip(axes, terrain_types, strict=True):
        for index, method in enumerate(methods):
            rows = sorted((c for c in cells if c.method == method and c.terrain_type == terrain_type),
                          key=lambda c: c.level)
            if not rows:
                continue
            levels = np.array([c.level for c in rows], dtype=np.float64) + offsets[index]
            rates = np.array([c.rate for c in rows])
            errors = np.array([[c.rate - c.ci_lo for c in rows], [c.ci_hi - c.rate for c in rows]])
            axis.errorbar(levels, rates, yerr=np.clip(errors, 0.0, None), color=method_color(method, index),
                          marker="o", markersize=4, capsize=3, linewidth=1.3, label=method)
        axis.set_title(terrain_type, fontsize=10)
        axis.set_xlabel(xlabel)
        if level_labels:
            axis.set_xticks(sorted(level_labels), [level_labels[level] for level in sorted(level_labels)])
        else:
            axis.xaxis.set_major_locator(MaxNLocator(integer=True))
        axis.set_ylabel("success rate")
        axis.set_ylim(-0.05, 1.05)
        axis.grid(True, alpha=0.3)
        _legend_or_no_data(axis)
    return _finish(figure, title, scale_note, path)


def plot_gait_diagram(
    contact: np.ndarray,
    dt: float,
    path: str | Path,
    *,
    leg_names: Sequence[str] = LEG_NAMES,
    title: str = "Gait diagram (bars = stance)",
) -> Path:
    """Classic gait diagram: one row per leg (first leg on top), black bars while in stance."""
    flags = np.asarray(contact).astype(bool)
    if flags.ndim != 2 or flags.shape[1] != len(leg_names):
        raise ValueError(f"contact must be [T, {len(leg_names)}], got shape {flags.shape}")
    if dt <= 0:
        raise ValueError("dt must be positive")
    figure, (axis,) = _new_figure(1, panel_size=(8.0, 2.8), ncols=1)
    for row, leg in enumerate(range(flags.shape[1])):
        y = len(leg_names) - 1 - row  # first leg drawn on top
        stances = [(s.start * dt, s.length * dt) for s in stance_swing_segments(flags[:, leg]) if s.stance]
        axis.broken_barh(stances, (y - 0.35, 0.7), facecolors="black")
    axis.set_yticks(range(len(leg_names)), labels=list(reversed(leg_names)))
    axis.set_ylim(-0.6, len(leg_names) - 0.4)
    axis.set_xlim(0.0, flags.shape[0] * dt)
    axis.set_xlabel("time [s]")
    axis.set_title(title, fontsize=10)
    return save_png(figure, path)


def _grouped_bars(axis: Axes, groups: Sequence[str], values_by_method: Mapping[str, Sequence[float]]) -> None:
    width = 0.8 / max(1, len(values_by_method))
    x = np.arange(len(groups))
    for index, (method, values) in enumerate(values_by_method.items()):
        shift = (index - (len(values_by_method) - 1) / 2) * width
        axis.bar(x + shift, np.asarray(values, dtype=np.float64), width, label=method,
                 color=method_color(method, index))
    axis.set_xticks(x, labels=list(groups))
    axis.grid(True, axis="y", alpha=0.3)


def plot_gait_quality(
    metrics_by_method: Mapping[str, Mapping[str, Any]],
    path: str | Path,
    *,
    leg_names: Sequence[str] = LEG_NAMES,
    scale_note: str = "",
) -> Path:
    """Bar charts comparing methods: duty factor and clearance per leg, roll/pitch RMS, and a
    command-following panel (yaw-rate error, path progress, and the mean base speed where every
    method has it) when every method has the first two.

    Each method's metrics use the keys of :func:`hexwarp.analysis.gait.gait_quality`.
    """
    if not metrics_by_method:
        raise ValueError("plot_gait_quality needs at least one method")
    methods = _ordered_methods(metrics_by_method)
    following = all(YAW_RATE_ERROR in metrics_by_method[m] and PATH_PROGRESS in metrics_by_method[m] for m in methods)
    figure, axes = _new_figure(4 if following else 3, panel_size=(4.5, 3.2), ncols=4 if following else 3)
    duty_axis, clearance_axis, tilt_axis = axes[:3]
    if following:
        keys = [YAW_RATE_ERROR, PATH_PROGRESS] + ([BASE_SPEED] if all(BASE_SPEED in metrics_by_method[m] for m in methods)
                                                  else [])
        labels = {YAW_RATE_ERROR: "yaw-rate error [rad/s]", PATH_PROGRESS: "path progress", BASE_SPEED: "speed [m/s]"}
        _grouped_bars(axes[3], [labels[k] for k in keys], {m: [metrics_by_method[m][k] for k in keys] for m in methods})
        axes[3].set_title("command following", fontsize=10)
    _grouped_bars(duty_axis, leg_names, {m: metrics_by_method[m][DUTY_FACTOR] for m in methods})
    duty_axis.set_title("duty factor", fontsize=10)
    duty_axis.set_ylim(0.0, 1.15)
    _grouped_bars(clearance_axis, leg_names, {m: metrics_by_method[m][FOOT_CLEARANCE] for m in methods})
    clearance_axis.set_title("foot clearance [m]", fontsize=10)
    tilt = {m: (metrics_by_method[m][ROLL_RMS], metrics_by_method[m][PITCH_RMS]) for m in methods}
    _grouped_bars(tilt_axis, ("roll", "pitch"), tilt)
    tilt_axis.set_title("base RMS [rad]", fontsize=10)
    # one legend for the three panels, above them: per-panel legends collide once there are 4+ methods
    handles, labels = duty_axis.get_legend_handles_labels()
    figure.legend(handles, labels, loc="outside upper center", ncols=len(methods), fontsize=8)
    _add_note(figure, scale_note)
    return save_png(figure, path)


def save_success_outputs(prefix: str | Path, table: Sequence[SuccessCell], scale_note: str, min_rate: float,
                         **plot_kwargs: Any) -> tuple[Path, Path, Path]:
    """What both success commands write from a table: PREFIX.csv (per cell), PREFIX.png (3 panels)
    and PREFIX_levels.csv (highest level walked, also printed). Returns the three paths."""
    prefix = Path(prefix)
    csv_path = prefix.with_name(prefix.name + ".csv")
    write_success_csv(csv_path, table)
    png = plot_success(table, prefix.with_name(prefix.name + ".png"), scale_note, **plot_kwargs)
    return png, csv_path, report_level_summary(prefix, table, min_rate)
