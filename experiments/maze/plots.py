"""Drawing boards and games (matplotlib, headless)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402

from experiments.engine import atomic_path  # noqa: E402
from experiments.figures import save_figure  # noqa: E402
from sim.maze.board import Board  # noqa: E402


def draw_board(ax: plt.Axes, board: Board, path: np.ndarray | None = None) -> None:
    """Walls, holes, goal and (optionally) the path line, in board cm."""
    for x0, y0, x1, y1, r in board.capsules:
        ax.plot([x0, x1], [y0, y1], color="0.2", lw=2 * r * 72 / 2.54 * _cm_scale(ax),
                solid_capstyle="round", zorder=2)
    for x0, y0, x1, y1 in board.rects:
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="0.2", zorder=2))
    for h in board.holes:
        ax.add_patch(Circle(h, board.spec.hole_radius_cm, color="black", alpha=0.85, zorder=1))
    ax.add_patch(Circle(board.goal_center, board.spec.goal.radius, color="tab:green", alpha=0.35))
    ax.plot(*board.start, marker="o", color="tab:green", ms=6)
    if path is not None:
        ax.plot(path[:, 0], path[:, 1], ":", color="tab:olive", lw=1)
    w, h = board.spec.size_cm
    ax.set_xlim(-0.6, w + 0.6)
    ax.set_ylim(-0.6, h + 0.6)
    ax.set_aspect("equal")
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("y (cm)")


def _cm_scale(ax: plt.Axes) -> float:
    """Inches per cm of data on this axes (so wall thickness is drawn to scale)."""
    fig = ax.figure
    width_in = fig.get_figwidth() * ax.get_position().width
    return width_in / 29.2 * 2.54 / 2.54


def plot_games(board: Board, games: dict[int, np.ndarray], path: np.ndarray | None,
               out_png, title: str) -> None:
    """All games' marble paths on the board; wall contact drawn thick (like the paper's Fig 6)."""
    fig, ax = plt.subplots(figsize=(9, 7.8))
    draw_board(ax, board, path)
    for xy_contact in games.values():
        xy, contact = xy_contact[:, :2], xy_contact[:, 2] > 0
        ax.plot(xy[:, 0], xy[:, 1], lw=0.6, alpha=0.6)
        ax.plot(np.where(contact, xy[:, 0], np.nan), np.where(contact, xy[:, 1], np.nan),
                lw=2.2, color="tab:red", alpha=0.5)
    ax.set_title(title)
    fig.tight_layout()
    save_figure(fig, out_png)
    plt.close(fig)


def animate_game(board: Board, steps: np.ndarray, out_gif, fps: int = 12,
                 control_hz: float = 60.0) -> None:
    """Animated GIF of one game: marble and trail over the board, the tilt as a line.

    The board is rendered once by matplotlib; frames are drawn with PIL (matplotlib's own
    animation writer takes half a minute for one game).
    """
    from PIL import Image, ImageDraw

    fig, ax = plt.subplots(figsize=(5.6, 4.9), dpi=80)
    draw_board(ax, board)
    fig.canvas.draw()
    base = Image.fromarray(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    to_px = ax.transData.transform  # data (cm) -> display pixels, origin bottom-left
    height = base.height
    plt.close(fig)

    def px(xy: np.ndarray) -> np.ndarray:
        p = to_px(np.atleast_2d(xy))
        return np.stack([p[:, 0], height - p[:, 1]], axis=1)

    stride = max(1, int(round(control_hz / fps)))
    trail = px(steps[:, 0:2])
    r_px = float(px([[board.spec.marble_radius_cm, 0]])[0, 0] - px([[0, 0]])[0, 0])
    anchor = np.array([26.0, 21.8])
    # One palette for all frames (quantising each frame is the slow part); the drawing colours
    # are planted in a corner pixel each so the palette holds them.
    blue, red, black = (31, 119, 180), (200, 0, 0), (0, 0, 0)
    for k, c in enumerate((blue, red, black)):
        base.putpixel((k, 0), c)
    pal = base.quantize(colors=48)
    ink = {c: pal.getpixel((k, 0)) for k, c in enumerate((blue, red, black))}
    trail_im = pal.copy()
    trail_draw = ImageDraw.Draw(trail_im)
    frames = []
    for i in range(0, len(steps), stride):
        if i > 0:
            trail_draw.line([tuple(p) for p in trail[max(0, i - stride): i + 1]],
                            fill=ink[blue], width=1)
        im = trail_im.copy()
        d = ImageDraw.Draw(im)
        cx, cy = trail[i]
        d.ellipse([cx - r_px, cy - r_px, cx + r_px, cy + r_px], fill=ink[blue])
        a0, a1 = px(anchor)[0], px(anchor + steps[i, 4:6] * 20)[0]
        d.line([tuple(a0), tuple(a1)], fill=ink[red], width=2)
        d.text((8, 6), f"t = {i / control_hz:5.1f} s   tilt (red) x20", fill=ink[black])
        frames.append(im)
    with atomic_path(out_gif) as tmp:
        frames[0].save(tmp, format="GIF", save_all=True, append_images=frames[1:],
                       duration=int(1000 / fps), loop=0)


# Paper Fig 3 symbols, as near as matplotlib markers get.
KIND_STYLE = {"roll_to_corner": ("o", "tab:blue"), "corner": ("s", "tab:red"),
              "roll_off_wall": ("^", "tab:orange"), "roll_from_wall": ("v", "tab:purple"),
              "guide": ("D", "tab:green")}


def plot_segmented_game(board: Board, states: np.ndarray, contact: np.ndarray, instances: list,
                        out_png, title: str) -> None:
    """One game on the board like the paper's Fig 3: inferred wall contact drawn thick and a
    symbol per primitive kind at each instance start."""
    fig, ax = plt.subplots(figsize=(9, 7.8))
    draw_board(ax, board)
    xy = states[:, :2]
    ax.plot(xy[:, 0], xy[:, 1], lw=0.8, color="0.4", zorder=3)
    ax.plot(np.where(contact, xy[:, 0], np.nan), np.where(contact, xy[:, 1], np.nan), lw=3.5,
            color="black", solid_capstyle="butt", zorder=4, label="inferred wall contact")
    for kind, (marker, color) in KIND_STYLE.items():
        pts = np.array([i.start_state[:2] for i in instances if i.kind == kind]).reshape(-1, 2)
        ax.plot(pts[:, 0], pts[:, 1], marker, color=color, ms=8, mfc="none", mew=2, ls="none",
                zorder=5, label=f"{kind.replace('_', ' ')} ({len(pts)})")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.07), ncol=3, fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    save_figure(fig, out_png)
    plt.close(fig)


def plot_variants(df, teacher_mean_s: float, out_png, title: str) -> None:
    """Fig 7's companion: falls per game, fall-free share and time against the observed
    games, the paper's learner beside each variant of the Guide's learning, 90% bootstrap
    intervals over the trials; with a ``method`` column one row of panels per method."""
    from experiments.maze.variants_report import LABELS, order, summary

    methods = list(dict.fromkeys(df.method)) if "method" in df else [None]
    by = ["n_games", "variant"] + (["method"] if methods[0] is not None else [])
    s = summary(df, by)
    panels = (("falls", "falls per game", 1.0), ("fall_free", "fall-free test games (%)", 100.0),
              ("time_s", "time to goal (s)", 1.0))
    fig, axes = plt.subplots(len(methods), 3, figsize=(12, 3.4 * len(methods)), squeeze=False)
    for row, method in enumerate(methods):
        sel = s if method is None else s[s.method == method]
        for ax, (m, label, k) in zip(axes[row], panels, strict=True):
            variants = order(sel.variant)
            for j, v in enumerate(variants):
                g = sel[sel.variant == v].sort_values("n_games")
                # side by side around each n, centred whatever the number of variants
                x = g.n_games.to_numpy() + (j - (len(variants) - 1) / 2) * 0.06
                y = g[m].to_numpy() * k
                err = np.abs(np.vstack([y - g[f"{m}_lo"].to_numpy() * k,
                                        g[f"{m}_hi"].to_numpy() * k - y]))
                ax.errorbar(x, y, yerr=np.nan_to_num(err), marker="o", capsize=3,
                            color=f"C{j}", ls="-" if v == "paper" else "--",
                            label=LABELS.get(v, v))
            if m == "time_s":
                ax.axhline(teacher_mean_s, color="k", ls=":", lw=1,
                           label=f"teacher {teacher_mean_s:.1f} s")
            ax.set_xlabel("observed games")
            ax.set_ylabel(label)
            ns = sorted(sel.n_games.unique())
            ax.set_xticks(ns)
            ax.set_xlim(ns[0] - 0.5, ns[-1] + 0.5)  # one n alone is not squeezed to an edge
            if method is not None:
                ax.set_title(method, fontsize=9)
    # one legend below the panels: inside one it covers the points at the smallest n
    handles, labels = axes[0, 2].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 6), fontsize=8)
    fig.suptitle(f"{title} (90% bootstrap intervals over trials)", fontsize=10)
    fig.tight_layout(rect=(0, 0.45 / fig.get_figheight(), 1, 1))
    save_figure(fig, out_png)
    plt.close(fig)
