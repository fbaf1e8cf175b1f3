"""The only module that imports matplotlib: figures are built and returned, never shown."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from PIL import Image

from cosim_opt.files import atomic_path


def time_responses(times: np.ndarray, series: dict[str, dict[str, np.ndarray]],
                   units: dict[str, str], title: str, descriptions: dict[str, str] | None = None,
                   bands: dict[str, tuple[str, dict[str, tuple[np.ndarray, np.ndarray]]]] | None = None) -> Figure:
    """One panel per variable; series maps a design label to {variable: samples}; bands a series'
    label to (the band's label, {variable: (lower, upper)}), shaded in the series' colour."""
    names = list(next(iter(series.values())))
    fig = Figure(figsize=(9, 2.6 * len(names)))
    axes = fig.subplots(len(names), 1, sharex=True, squeeze=False)
    styles = ["-", "--", ":", "-."]
    for ax, name in zip(axes[:, 0], names):
        for i, (label, values) in enumerate(series.items()):
            line, = ax.plot(times, values[name], styles[i % len(styles)], lw=1.4, label=label)
            if bands and label in bands:
                band_label, band = bands[label]
                ax.fill_between(times, band[name][0], band[name][1], color=line.get_color(), alpha=0.2, lw=0,
                                label=band_label)
        unit = units.get(name) or "-"
        ax.set_ylabel(f"{name} [{unit}]")
        if descriptions and descriptions.get(name):
            ax.text(0.01, 0.95, descriptions[name], transform=ax.transAxes, va="top", fontsize=9, color="0.3",
                    bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": "none"})
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(title)
    fig.subplots_adjust(left=0.1, right=0.97, top=1 - 0.5 / fig.get_figheight(), bottom=0.5 / fig.get_figheight(),
                        hspace=0.15)  # fixed margins: tight_layout costs more than drawing
    return fig


def save(fig: Figure, path: Path, dpi: float = 110) -> None:
    """The figure as a PNG file, drawn by Agg (never a screen), written whole or not at all."""
    fig.set_dpi(dpi)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()  # type: ignore[no-untyped-call]  # matplotlib's Agg canvas has no type hints
    pixels = np.asarray(canvas.buffer_rgba())  # type: ignore[no-untyped-call]
    if np.all(pixels[..., 3] == 255):
        pixels = pixels[..., :3]  # opaque: the alpha channel says nothing and costs a quarter of the encoding
    with atomic_path(path) as partial:
        # zlib's fastest level: the encoding in about half the time, the file a few per cent larger
        Image.fromarray(pixels).save(partial, format="png", compress_level=1)


PICK_STYLE: dict[str, Any] = {"marker": "*", "s": 180, "edgecolor": "black", "linewidth": 0.8, "zorder": 5}
PICK_COLOURS = ["tab:red", "tab:orange", "tab:green", "tab:purple", "gold", "tab:brown", "tab:pink"]


def _mark_picks(ax: Axes, xs: np.ndarray, ys: np.ndarray, labels: dict[str, int]) -> None:
    for i, (letter, j) in enumerate(labels.items()):
        ax.scatter([xs[j]], [ys[j]], color=PICK_COLOURS[i % len(PICK_COLOURS)], label=letter, **PICK_STYLE)
        ax.annotate(letter, (xs[j], ys[j]), textcoords="offset points", xytext=(6, 6), fontsize=9,
                    fontweight="bold")


def level_diagrams(columns: list[tuple[str, np.ndarray]], norm: np.ndarray, labels: dict[str, int],
                   title: str) -> Figure:
    """One panel per (axis label, values) column, ||Jbar||_2 on y, the picks marked everywhere."""
    n = len(columns)
    ncols = min(4, n)
    nrows = (n + ncols - 1) // ncols
    fig = Figure(figsize=(4.2 * ncols, 3.4 * nrows))
    axes = fig.subplots(nrows, ncols, squeeze=False, sharey=True)
    for ax, (label, values) in zip(axes.flat, columns):
        ax.scatter(values, norm, s=14, color="tab:blue", alpha=0.7, label="Pareto designs")
        _mark_picks(ax, values, norm, labels)
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
    for ax in axes[:, 0]:
        ax.set_ylabel(r"$\|\bar{J}\|_2$")
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    handles, names = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, names, loc="upper right", ncol=len(names), fontsize=8)
    fig.suptitle(title)
    fig.subplots_adjust(left=0.06, right=0.98, top=1 - 0.75 / fig.get_figheight(),
                        bottom=0.6 / fig.get_figheight(), wspace=0.08, hspace=0.45)
    return fig


def scatter_matrix(F: np.ndarray, names: list[str], labels: dict[str, int], title: str) -> Figure:
    """Every pair of objectives of the front (lower triangle), the picks marked;
    histograms on the diagonal."""
    k = F.shape[1]
    fig = Figure(figsize=(2.6 * k, 2.6 * k))
    grid = fig.add_gridspec(k, k)
    for i in range(k):
        for j in range(i + 1):  # the lower triangle only: an axes costs as much to make as to draw
            ax = fig.add_subplot(grid[i, j])
            if i == j:
                ax.hist(F[:, i], bins=20, color="tab:blue", alpha=0.7)
            else:
                ax.scatter(F[:, j], F[:, i], s=8, color="tab:blue", alpha=0.6)
                for n, (letter, idx) in enumerate(labels.items()):
                    ax.scatter([F[idx, j]], [F[idx, i]], color=PICK_COLOURS[n % len(PICK_COLOURS)],
                               marker="*", s=90, edgecolor="black", linewidth=0.5, zorder=5,
                               label=letter if (i, j) == (1, 0) else None)
            if i == k - 1:
                ax.set_xlabel(names[j])
            if j == 0:
                ax.set_ylabel(names[i])
            ax.tick_params(labelsize=7)
    if k > 1:  # the picks of the first off-diagonal panel, the only ones labelled
        fig.legend(loc="upper right", ncol=len(labels), fontsize=9)
    fig.suptitle(title)
    fig.subplots_adjust(left=0.09, right=0.98, top=0.93, bottom=0.08, wspace=0.3, hspace=0.3)
    return fig


def parallel_coordinates(columns: list[tuple[str, np.ndarray]], labels: dict[str, int], title: str) -> Figure:
    """Design variables and objectives of the front, each scaled to its own range."""
    names = [c[0] for c in columns]
    data = np.column_stack([c[1] for c in columns])
    lo, hi = data.min(axis=0), data.max(axis=0)
    scaled = np.where(hi > lo, (data - lo) / np.where(hi > lo, hi - lo, 1.0), 0.5)
    fig = Figure(figsize=(1.3 * len(names) + 3, 5))
    ax = fig.subplots()
    x = np.arange(len(names))
    # one collection, not a line per design: the same strokes, drawn in one call
    ax.add_collection(LineCollection([np.column_stack([x, row]) for row in scaled], colors="tab:blue",
                                     alpha=0.15, linewidths=0.8, capstyle="projecting"))
    for n, (letter, idx) in enumerate(labels.items()):
        ax.plot(x, scaled[idx], color=PICK_COLOURS[n % len(PICK_COLOURS)], lw=2.2, label=letter)
    ax.set_xticks(x)
    ax.set_xticklabels([f"{name}\n[{a:.4g}, {b:.4g}]" for name, a, b in zip(names, lo, hi)], fontsize=8)
    ax.set_ylabel("position within the front's range")
    ax.set_ylim(-0.05, 1.05)
    ax.grid(alpha=0.3, axis="x")
    ax.legend(loc="upper right", fontsize=8, ncol=len(labels))
    ax.set_title(title)
    fig.subplots_adjust(left=0.06, right=0.98, top=0.92, bottom=0.16)
    return fig


def convergence(generations: np.ndarray, hypervolume: np.ndarray, n_front: np.ndarray, title: str) -> Figure:
    """Hypervolume and size of the non-dominated set per generation."""
    fig = Figure(figsize=(8, 4))
    ax = fig.subplots()
    ax.plot(generations, hypervolume, color="tab:blue", label="hypervolume")
    ax.set_xlabel("generation")
    ax.set_ylabel("hypervolume of the normalised front", color="tab:blue")
    ax.grid(alpha=0.3)
    twin = ax.twinx()
    twin.plot(generations, n_front, color="tab:orange", label="non-dominated designs")
    twin.set_ylabel("non-dominated designs", color="tab:orange")
    ax.set_title(title)
    fig.subplots_adjust(left=0.1, right=0.9, top=0.9, bottom=0.13)
    return fig


def main_effects(X: np.ndarray, Y: np.ndarray, variables: list[str], outputs: list[str], title: str) -> Figure:
    """Each output (rows) against each variable (columns) over the samples."""
    rows, cols = len(outputs), len(variables)
    fig = Figure(figsize=(2.2 * cols + 1, 1.8 * rows + 1))
    axes = fig.subplots(rows, cols, squeeze=False, sharex="col", sharey="row")
    ok = np.all(np.isfinite(Y), axis=1)
    for i in range(rows):
        for j in range(cols):
            ax = axes[i, j]
            ax.scatter(X[ok, j], Y[ok, i], s=3, alpha=0.35, color="tab:blue", linewidths=0)
            ax.grid(alpha=0.3)
            if i == rows - 1:
                ax.set_xlabel(variables[j], fontsize=8)
            if j == 0:
                ax.set_ylabel(outputs[i], fontsize=8)
            ax.tick_params(labelsize=7)
    fig.suptitle(title)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.1, top=0.92, wspace=0.08, hspace=0.1)
    return fig


def sensitivity_bars(variables: list[str], total: list[float], total_conf: list[float],
                     first: list[float] | None, first_conf: list[float] | None, key: str, title: str) -> Figure:
    """The variables of one output sorted by their total index (or mu*), with 95 % confidence bars."""
    order = np.argsort(np.nan_to_num(np.asarray(total, dtype=float), nan=-np.inf))[::-1]
    fig = Figure(figsize=(1.0 * len(variables) + 3, 3.6))
    ax = fig.subplots()
    x = np.arange(len(variables))
    width = 0.4 if first is not None else 0.6
    ax.bar(x - (width / 2 if first is not None else 0), np.asarray(total)[order], width,
           yerr=np.asarray(total_conf)[order], capsize=3, label=key, color="tab:blue")
    if first is not None and first_conf is not None:
        ax.bar(x + width / 2, np.asarray(first)[order], width, yerr=np.asarray(first_conf)[order], capsize=3,
               label="S1", color="tab:orange")
    ax.set_xticks(x, [variables[k] for k in order])
    ax.set_ylabel("index" if first is not None else key)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return fig
