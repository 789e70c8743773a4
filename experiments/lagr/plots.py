"""LAGR figures: courses with driven paths (paper Figs 4-7) and principal components (Fig 11)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402

from experiments.figures import save_figure  # noqa: E402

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


def plot_runs(panels: list[dict], path: Path, title: str, marker: str = "bumped") -> None:
    """One panel per behaviour: the course and the runs on it (trainer dashed, learner solid).

    Each panel dict: behaviour, obstacles (DataFrame), finish_x_m, runs (list of
    (label, DataFrame with x_m, y_m, collision markers in column *marker*: ``bumped`` or
    ``touched``)).
    """
    n = len(panels)
    fig, axes = plt.subplots(n, 1, figsize=(9, 3.2 * n), squeeze=False)
    for ax, panel in zip(axes[:, 0], panels, strict=True):
        draw_course(ax, panel["obstacles"], panel.get("finish_x_m"))
        for k, (label, run) in enumerate(panel["runs"]):
            style = "--" if label.startswith("trainer") else "-"
            line, = ax.plot(run.x_m, run.y_m, style, lw=1.2, label=label, color=f"C{k % 10}")
            hits = run[run[marker] == 1] if marker in run else run.iloc[:0]
            ax.plot(hits.x_m, hits.y_m, "x", color="red", ms=7)
        ax.set_title(panel["behaviour"])
        ax.autoscale_view()
        # Beside the panel: inside it the box hid the starts and collisions there.
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.suptitle(title)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.08 / n))  # leave room for the suptitle
    save_figure(fig, path)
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
                ax.tick_params(axis="x", labelsize=7)
    lim = float(np.abs(components.ray_angle_deg).max()) if len(components) else 90.0
    for ax in axes[-1]:  # shared x: three ticks per panel, clear of the neighbours'
        ax.set_xticks([-round(lim / 2), 0, round(lim / 2)])
    fig.suptitle("First principal components of the range rays (cf. paper Fig 11)")
    rows_in = 1.6 * len(behaviours)  # margins in inches: the title and the axis label fit
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.55 / rows_in, top=1 - 0.6 / rows_in,
                        wspace=0.08, hspace=0.15)
    save_figure(fig, path)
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
    save_figure(fig, path)
    plt.close(fig)


def plot_fig8(per_start: pd.DataFrame, path: Path) -> None:
    """Paper Fig 8: hand-coded minus learned time per start location, in course order.

    *per_start*: subset ('all' / 'collision_free'), course, start, mean_diff_s.
    """
    fig, axes = plt.subplots(2, 1, figsize=(9, 6.5))
    for ax, subset, title in ((axes[0], "all", "all runs"),
                              (axes[1], "collision_free",
                               "runs where neither collided (both finished)")):
        sub = per_start[per_start.subset == subset] if len(per_start) else per_start
        labels = [f"{int(c)}.{int(s) + 1}" for c, s in zip(sub.course, sub.start, strict=True)]
        colours = [f"C{int(c) % 10}" for c in sub.course]
        ax.bar(range(len(sub)), sub.mean_diff_s, color=colours)
        ax.axhline(0, color="k", lw=0.6)
        ax.set_ylabel("hand-coded - learned (s)")
        ax.set_title(title)
        ax.set_xticks(range(len(sub)), labels, rotation=90, fontsize=7)
        ax.set_xlabel("course.start (start 1-5)")
    fig.suptitle("Time differences per start location (cf. paper Fig 8; > 0: learned faster)")
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


def plot_fig9(per_course: pd.DataFrame, path: Path, confidence: float) -> None:
    """Paper Fig 9: per-course mean time difference with bootstrap confidence intervals."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for k, (subset, label) in enumerate((("all", "all runs"),
                                         ("collision_free", "neither collided"))):
        sub = per_course[per_course.subset == subset] if len(per_course) else per_course
        x = sub.course.to_numpy(float) + (k - 0.5) * 0.2
        m = sub.mean_diff_s.to_numpy()
        # No bar where the interval cannot be computed (one run), rather than one of length 0.
        lo, hi = m - sub.ci_low_s.to_numpy(), sub.ci_high_s.to_numpy() - m
        ax.errorbar(x, m, yerr=[lo, hi], fmt="o", capsize=4, label=label)
    ax.axhline(0, color="k", lw=0.6)
    courses = sorted({int(c) for c in per_course.course}) if len(per_course) else []
    ax.set_xticks(courses)  # whole courses, not the dodged markers' positions
    ax.set_xlabel("course")
    ax.set_ylabel("hand-coded - learned (s)")
    ax.set_title(f"Mean time difference per course, {confidence:.0%} bootstrap CI (cf. Fig 9)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


def plot_fixes(fixes: pd.DataFrame, path: Path, confidence: float) -> None:
    """Collisions per run and mean time per behaviour with confidence intervals."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    x = np.arange(len(fixes))
    for ax, col, lo, hi, label in (
            (axes[0], "collisions_per_run", "collisions_ci_low", "collisions_ci_high",
             "collisions per run"),
            (axes[1], "mean_time_s", "time_ci_low_s", "time_ci_high_s", "mean time (s)")):
        m = fixes[col].to_numpy()
        err = [m - fixes[lo].to_numpy(), fixes[hi].to_numpy() - m]  # NaN: no bar drawn
        ax.bar(x, m, yerr=err, capsize=4, color=[f"C{i}" for i in x])
        ax.set_xticks(x, fixes.behaviour, rotation=30, fontsize=8)
        ax.set_ylabel(label)
    fig.suptitle("Learner variants on the same courses: the paper's proposed fixes and beyond "
                 f"({confidence:.0%} CI)")
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
