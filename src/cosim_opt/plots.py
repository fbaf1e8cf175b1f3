"""The only module that imports matplotlib: figures are built and returned, never shown."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # files only: no screen is assumed

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402


def time_responses(times: np.ndarray, series: dict[str, dict[str, np.ndarray]],
                   units: dict[str, str], title: str) -> Figure:
    """One panel per variable; series maps a design label to {variable: samples}."""
    names = list(next(iter(series.values())))
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 2.6 * len(names)), sharex=True, squeeze=False)
    styles = ["-", "--", ":", "-."]
    for ax, name in zip(axes[:, 0], names):
        for i, (label, values) in enumerate(series.items()):
            ax.plot(times, values[name], styles[i % len(styles)], lw=1.4, label=label)
        unit = units.get(name) or "-"
        ax.set_ylabel(f"{name} [{unit}]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def save(fig: Figure, path) -> None:
    fig.savefig(path, dpi=110)
    plt.close(fig)
