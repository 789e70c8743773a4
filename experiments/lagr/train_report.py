"""``lagr train``'s report.md and Table I's markdown, beside the paper's and the old trainer's."""

from __future__ import annotations

import numpy as np
import pandas as pd

from experiments.claims import Claim, claims_table
from experiments.lagr.train_config import TrainConfig

# Trainer consistency of the earlier planner trainer (quick scale, seed 0) measured with
# train.consistency(): leave-one-out normalised error of (v, w) at 6 components.
OLD_LOO = {"slalom": (0.58, 0.44), "stealth": (0.44, 0.85), "path": (0.72, 0.56),
           "obstacles": (0.50, 1.12), "general": (0.58, 0.82)}

# Paper Table I: instances, record Hz, minutes in training mode, operator h, processing ms.
PAPER_TABLE1 = {"path": (661, 3, 3.7, 1, 40), "slalom": (682, 3, 3.8, 1, 42),
                "stealth": (1240, 10, 2.1, 1, 104), "obstacles": (1281, 3, 7.1, 3, 92),
                "general": (2560, 3, 14.2, 4, 227)}


def consistency_markdown(table: pd.DataFrame) -> str:
    """The consistency table: LOO error of v and w beside the old trainer's, bin counts."""
    bins = [c for c in table.columns if c.startswith("bin")]
    lines = ["| behaviour | LOO error v: ours / old trainer | LOO error w: ours / old trainer | "
             "v, w within the trainer's own sessions | "
             "instances per heading bin (0 = goal ahead) |", "|---|---|---|---|---|"]
    for r in table.itertuples():
        own = "-" if np.isnan(r.own_loo_nmse_w) else \
            f"{r.own_loo_nmse_v:.2f}, {r.own_loo_nmse_w:.2f}"
        lines.append(f"| {r.behaviour} | {r.loo_nmse_v:.2f} / {r.old_loo_nmse_v:.2f} | "
                     f"{r.loo_nmse_w:.2f} / {r.old_loo_nmse_w:.2f} | {own} | "
                     f"{' / '.join(str(getattr(r, b)) for b in bins)} |")
    return "\n".join(lines) + "\n"


def table1_markdown(table1: pd.DataFrame) -> str:
    """Table I, ours beside the paper's."""
    lines = ["| behaviour | instances (rate) | training mode (min) | operator time | "
             "processing (ms) | recall (ms) |", "|---|---|---|---|---|---|"]
    for r in table1.itertuples():
        p = PAPER_TABLE1[r.behaviour]
        lines.append(f"| {r.behaviour} | {r.instances:,} ({r.record_hz:g} Hz) / paper "
                     f"{p[0]:,} ({p[1]} Hz) | {r.training_mode_min:.1f} / {p[2]} | "
                     f"{r.operator_min / 60:.1f} h / {p[3]} h | {r.processing_ms:.2f} / {p[4]} | "
                     f"{r.recall_ms:.3f} / <1 |")
    return "\n".join(lines) + "\n"


# The paper's 6 components "chosen by leave-one-out": ours agrees where 6 is within this share
# of the best component count's LOO error (the curve is flat near its minimum).
LOO_WITHIN = 0.05
PAPER_COMPONENTS = 6


def train_claims(table1: pd.DataFrame, loo: pd.DataFrame) -> list[Claim]:
    """Table I's claims this run can test: the component count leave-one-out picks, recall
    under a millisecond."""
    best, near = [], 0
    for b, sub in loo.groupby("behaviour", sort=False):
        best.append(f"{b} {int(sub.n_components[sub.nmse.idxmin()])}")
        at = sub.nmse[sub.n_components == PAPER_COMPONENTS]
        near += bool(len(at)) and float(at.iloc[0]) <= (1 + LOO_WITHIN) * float(sub.nmse.min())
    n = loo.behaviour.nunique()
    claims = [Claim("leave-one-out picks 6 components", "6 for every behaviour",
                    f"best {', '.join(best)}; 6 within {LOO_WITHIN:.0%} of the best on "
                    f"{near} of {n}",
                    "n/a" if n == 0 else ("agrees" if near == n else
                                          "unclear" if near > n / 2 else "disagrees"),
                    n, "behaviours")]
    slowest = float(table1.recall_ms.max()) if len(table1) else float("nan")
    claims.append(Claim("online recall under a millisecond", "<1 ms for every behaviour",
                        f"at most {slowest:.3f} ms",
                        "n/a" if not len(table1) else ("agrees" if slowest < 1 else "disagrees"),
                        len(table1), "behaviours"))
    return claims


def train_report(cfg: TrainConfig, table1: pd.DataFrame, loo: pd.DataFrame, scale: str,
                 consist: pd.DataFrame | None = None) -> str:
    """Markdown report: Table I beside the paper, the LOO curve, the demo runs."""
    lines = ["# LAGR training (`lagr train`)", "",
             f"Scale `{scale}`, seed {cfg.seed}. Each cell: ours / paper.", "",
             "## The paper's claims and ours", "",
             *claims_table(train_claims(table1, loo), scale), "",
             "## Table I", "", table1_markdown(table1), ""]
    lines.append("Instances and minutes in training mode are an outcome of the paper's corrective "
                 "protocol (its courses, attempts and demonstrations), as for the paper's "
                 "obstacle fields. Operator "
                 f"time is simulated: driving + {cfg.run_reset_s:g} s per reset + "
                 f"{cfg.course_setup_s:g} s per course set-up (our assumptions) + corrective "
                 "runs. Processing and recall are measured on this machine (median of "
                 f"{cfg.timing_repeats} builds; mean of 500 single queries).")
    lines.append("")
    if consist is not None and len(consist):
        lines += ["## The trainer's consistency (`consistency.csv`)", "",
                  f"Leave-one-out error of each command at {cfg.learner.n_components} components "
                  "(MSE of the nearest other instance's command in the same heading bin / the "
                  "command's variance; 1.0 = no better than the mean command); the old "
                  "trainer's figures (an earlier planner trainer) were measured the same way "
                  "at quick scale, seed 0.", "",
                  consistency_markdown(consist), ""]
    lines.append("## Leave-one-out cross-validation over the number of components")
    lines.append("")
    lines.append("Mean normalised MSE (MSE / variance, averaged over v and w) of predicting each "
                 "training instance from its nearest other instance in its heading bin. The "
                 "paper chose 6 components this way.")
    lines.append("")
    for b, sub in loo.groupby("behaviour", sort=False):
        best = int(sub.n_components[sub.nmse.idxmin()])
        curve = ", ".join(f"{int(r.n_components)}: {r.nmse:.3f}" for r in sub.itertuples())
        lines.append(f"- {b}: best {best} components ({curve})")
    lines.append("")
    lines.append(f"## Autonomous runs on {cfg.demo_courses} fresh courses")
    lines.append("")
    lines.append("After training, the final model drives from every start of fresh courses (8 Hz "
                 "queries; after a collision it backs off "
                 f"{cfg.protocol.back_s * cfg.protocol.back_m_s:g} m and is shifted "
                 f"{cfg.protocol.shift_m:g} m sideways, as in `lagr eval`'s measured runs, at "
                 f"most {cfg.protocol.max_collisions} collisions; {cfg.demo_run_s:g} s cap). Not "
                 "the paper's evaluation protocol (that is "
                 "`lagr eval`), a check of what was learned. The figure shows the first course.")
    lines.append("")
    for r in table1.itertuples():
        lines.append(f"- {r.behaviour}: {r.demo_finished}/{r.demo_runs} runs reached the finish, "
                     f"{r.demo_collisions} collisions in all (the trainer: "
                     f"{r.trainer_finished}/{r.demo_runs} finished)")
    lines += ["", "![trajectories](trajectories.png)", "", "![fig11](fig11.png)", "",
              "![loo](loo.png)", ""]
    return "\n".join(lines)
