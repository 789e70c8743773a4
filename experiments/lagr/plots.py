"""LAGR figures: courses with driven paths (paper Figs 4-7) and principal components (Fig 11)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402

from experiments.engine import atomic_path  # noqa: E402

_COLOURS = {"barrel": "tab:orange", "brush": "tab:green", "bin": "tab:blue",
            "container": "dimgray", "shed": "saddlebrown", "scrap": "gray", "bush": "olive",
            "wall": "black"}


def draw_course(ax, obstacles: pd.DataFrame, finish_x_m: float | None = None) -> None:
    """Obstacles from a long table (obstacle, kind, vertex, x_m, y_m) on *ax*."""
    polys, colours = [], []
    for _, ob in obstacles.groupby("obstacle", sort=True):
        polys.append(ob[["x_m", "y_m"]].to_numpy())
        colours.append(_COLOURS.get(ob.kind.iloc[0], "k"))
    # One collection, not a patch per obstacle: courses have hundreds of brush clumps.
    ax.add_collection(PolyCollection(polys, facecolors=colours, alpha=0.8, linewidths=0))
    if finish_x_m is not None:
        ax.axvline(finish_x_m, color="k", ls=":", lw=0.8)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def plot_runs(panels: list[dict], path: Path, title: str) -> None:
    """One panel per behaviour: the course and the runs on it (trainer dashed, learner solid).

    Each panel dict: behaviour, obstacles (DataFrame), finish_x_m, runs (list of
    (label, DataFrame with x_m, y_m, collision markers in column bumped)).
    """
    n = len(panels)
    fig, axes = plt.subplots(n, 1, figsize=(9, 3.2 * n), squeeze=False)
    for ax, panel in zip(axes[:, 0], panels, strict=True):
        draw_course(ax, panel["obstacles"], panel.get("finish_x_m"))
        for k, (label, run) in enumerate(panel["runs"]):
            style = "--" if label.startswith("trainer") else "-"
            line, = ax.plot(run.x_m, run.y_m, style, lw=1.2, label=label, color=f"C{k % 10}")
            hits = run[run.bumped == 1] if "bumped" in run else run.iloc[:0]
            ax.plot(hits.x_m, hits.y_m, "x", color="red", ms=7)
        ax.set_title(panel["behaviour"])
        ax.autoscale_view()
        ax.legend(fontsize=7, loc="upper left")
    fig.suptitle(title)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.08 / n))  # leave room for the suptitle
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def plot_components(components: pd.DataFrame, path: Path) -> None:
    """Paper Fig 11: first principal components per behaviour over ray angle.

    *components*: long table behaviour, component, ray_angle_deg, loading.
    """
    behaviours = list(dict.fromkeys(components.behaviour))
    n_comp = int(components.component.max()) + 1
    fig, axes = plt.subplots(len(behaviours), n_comp, figsize=(2.0 * n_comp,
                                                               1.6 * len(behaviours)),
                             squeeze=False, sharex=True)
    for r, b in enumerate(behaviours):
        sub = components[components.behaviour == b]
        for c in range(n_comp):
            ax = axes[r, c]
            pc = sub[sub.component == c]
            vals = pc.loading.to_numpy()
            ax.vlines(pc.ray_angle_deg, 0, vals, lw=2.0,
                      colors=np.where(vals >= 0, "tab:red", "tab:blue"))
            ax.axhline(0, color="k", lw=0.5)
            ax.set_yticks([])
            if r == 0:
                ax.set_title(f"PC {c + 1}", fontsize=9)
            if c == 0:
                ax.set_ylabel(b, fontsize=9)
            if r == len(behaviours) - 1:
                ax.set_xlabel("ray (deg, + left)", fontsize=8)
    fig.suptitle("First principal components of the range rays (cf. paper Fig 11)")
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.08, top=0.9, wspace=0.05, hspace=0.15)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def plot_loo(loo: pd.DataFrame, path: Path) -> None:
    """Leave-one-out normalised error over the number of components, one line per behaviour."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for b, sub in loo.groupby("behaviour", sort=False):
        ax.plot(sub.n_components, sub.nmse, "o-", label=b)
    ax.axvline(6, color="k", ls=":", lw=0.8)
    ax.set_xlabel("PCA components")
    ax.set_ylabel("LOO normalised MSE of (v, w)")
    ax.set_title("Leave-one-out CV over the number of components (paper chose 6)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
