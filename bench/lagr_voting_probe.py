"""Why the hand-coded baseline does not collide: per-run clearance, speed and flaw measurements.

Runs ``lagr eval``'s obstacle-field measurement (quick scale: courses 3-8, every start, the same
paired seeds) for the hand-coded robot and, with ``--learner``, the paper's learner, through an
instrumented simulator that records, at every physics tick, the true clearance of the robot's
body to the course obstacles, whether any part of the body touches one (the evaluation counts
only the front bumper), and, at every sensor frame, each false gap / false obstacle with its
place relative to the robot, and the moment each bin first enters the perceived map. At the
hand-coded robot's control ticks it also records the free travel of the chosen direction as its
perceived map gives it and as the true obstacles give it. Nothing here changes the runs (the
extra checks draw no random numbers). ``--delay-ticks N`` (diagnostic, not a model of ours)
makes the hand-coded robot execute the command it decided N control ticks earlier. Logs go to
``--out``/``--tag`` (default /tmp/voting_probe/base); the summary is printed (docs/lagr.md).

    PYTHONPATH=. python -m bench.lagr_voting_probe [--learner] [--set KEY=VALUE ...] [--tag T]
    PYTHONPATH=. python -m bench.lagr_voting_probe --summary --tag T   # figures again
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from experiments.config import load_config
from experiments.engine.seeds import seed_sequence
from experiments.lagr import evaluate as ev
from experiments.lagr.eval_config import EvalConfig
from experiments.lagr.train_config import load_worlds
from sim.lagr import voting
from sim.lagr.sim import LagrSim
from sim.lagr.world import rasterise

LOG: dict[str, list] = {"tick": [], "frame": [], "ctl": [], "seen": [], "contact": []}
RUN = {"id": 0}


def box(pose, hl, hw):
    """Corners of the robot's rectangle (half length *hl*, half width *hw*) at *pose*."""
    x, y, th = pose
    c, s = np.cos(th), np.sin(th)
    pts = np.array([(-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw)])
    return np.column_stack([x + c * pts[:, 0] - s * pts[:, 1], y + s * pts[:, 0] + c * pts[:, 1]])


def _pt_seg(p, a, b):
    """Distances from points p (n, 2) to segments a-b (m, 2 each): (n, m)."""
    ab = b - a
    t = ((p[:, None, :] - a[None]) * ab[None]).sum(-1) / (ab * ab).sum(-1)[None]
    t = np.clip(t, 0, 1)
    q = a[None] + t[..., None] * ab[None]
    return np.hypot(*(p[:, None, :] - q).transpose(2, 0, 1))


def poly_dist(pa, pb):
    """Distance between two disjoint convex polygons (0 if they touch or overlap, roughly)."""
    ea, eb = np.roll(pa, -1, 0), np.roll(pb, -1, 0)
    return float(min(_pt_seg(pa, pb, eb).min(), _pt_seg(pb, pa, ea).min()))


class ProbeSim(LagrSim):
    behaviour = "?"

    def __init__(self, course, params, rng):
        super().__init__(course, params, rng)
        self.run_id = RUN["id"]
        RUN["id"] += 1
        self.polys = [ob.vertices for ob in course.obstacles]
        self.centres = np.array([ob.vertices.mean(axis=0) for ob in course.obstacles])
        orig = self.map._frame

        def frame(pose, _orig=orig):
            flat_all, value_all = _orig(pose)
            # A cell sampled by several rays keeps the last write: count each cell once.
            _, last = np.unique(flat_all[::-1], return_index=True)
            flat, value = flat_all[::-1][last], value_all[::-1][last]
            truth = self.truth.ravel()[flat]
            g = self.grid
            ny = g.shape[1]
            cx = g.x0 + (flat // ny + 0.5) * g.cell - pose[0]
            cy = g.y0 + (flat % ny + 0.5) * g.cell - pose[1]
            d = np.hypot(cx, cy)
            c, s = np.cos(pose[2]), np.sin(pose[2])
            along, across = c * cx + s * cy, -s * cx + c * cy
            for kind, mask in (("gap", truth & ~value), ("obst", ~truth & value)):
                for i in np.flatnonzero(mask):
                    LOG["frame"].append((self.behaviour, self.run_id, self.time_s, kind,
                                         float(d[i]), float(along[i]), float(across[i]),
                                         self.robot.speed_m_s))
            LOG["frame"].append((self.behaviour, self.run_id, self.time_s, "obs_cells",
                                 float(truth.sum()), 0.0, 0.0, 0.0))
            return flat_all, value_all
        self.map._frame = frame
        self.bin_cells = [np.flatnonzero(rasterise([ob], self.grid)) for ob in course.obstacles]
        self.unseen = set(range(len(self.bin_cells)))

    def first_seen(self):
        """Bins whose cells entered the perceived map this tick: where they were."""
        occ = self.map.occ.ravel()
        p, pose = self.robot.p, self.robot.pose
        for i in [i for i in self.unseen if occ[self.bin_cells[i]].any()]:
            self.unseen.discard(i)
            b = box(pose, p.length_m / 2, p.width_m / 2)
            x, y, th = pose
            v = self.polys[i] - (x, y)
            along = np.cos(th) * v[:, 0] + np.sin(th) * v[:, 1]
            across = -np.sin(th) * v[:, 0] + np.cos(th) * v[:, 1]
            band = (np.abs(across) < p.width_m / 2) & (along > 0)
            ahead = float(along[band].min() - p.length_m / 2) if band.any() else np.inf
            LOG["seen"].append((self.behaviour, self.run_id, self.time_s, i,
                                poly_dist(b, self.polys[i]), ahead, self.robot.speed_m_s))

    def clearance(self):
        p = self.robot.p
        pose = self.robot.pose
        near = np.hypot(*(self.centres - pose[:2]).T) < 3.0
        if not near.any():
            return 3.0
        b = box(pose, p.length_m / 2, p.width_m / 2)
        return min(poly_dist(b, self.polys[i]) for i in np.nonzero(near)[0])

    def contact_point(self):
        """The obstacle point nearest the body, in the robot frame (x forward, y left)."""
        p = self.robot.p
        x, y, th = self.robot.pose
        c, s = np.cos(th), np.sin(th)
        best, where = np.inf, (np.nan, np.nan)
        for v in self.polys:
            t = np.linspace(0, 1, 50)[:, None, None]
            pts = (v[None] + t * (np.roll(v, -1, 0) - v)[None]).reshape(-1, 2) - (x, y)
            lx, ly = c * pts[:, 0] + s * pts[:, 1], -s * pts[:, 0] + c * pts[:, 1]
            d = np.hypot(np.maximum(np.abs(lx) - p.length_m / 2, 0),
                         np.maximum(np.abs(ly) - p.width_m / 2, 0))
            i = int(np.argmin(d))
            if d[i] < best:
                best, where = d[i], (float(lx[i]), float(ly[i]))
        return where

    def advance(self, v, w, ticks):
        bumped = touched = False
        for _ in range(ticks):  # one physics tick at a time (re-commanding is a no-op)
            b = super().advance(v, w, 1)
            self.first_seen()
            bumped, touched = bumped or b, touched or self.touched
            touching = self.robot.touching()
            LOG["tick"].append((self.behaviour, self.run_id, self.time_s, *self.robot.pose,
                                self.robot.speed_m_s, self.robot.w, self.clearance(),
                                int(b), int(touching)))
            if b or touching:
                LOG["contact"].append((self.behaviour, self.run_id, self.time_s,
                                       *self.contact_point()))
        self.touched = touched  # over all the ticks, as LagrSim.advance
        return bumped


def true_local(sim, radius):
    """True obstacle cells within *radius* in the robot frame (as local_obstacles on truth)."""
    occ = sim.map.occ
    sim.map.occ = sim.truth
    try:
        return voting.local_obstacles(sim, radius)
    finally:
        sim.map.occ = occ


class ProbeVoting(voting.VotingController):
    delay_ticks = 0  # diagnostic: execute the command decided this many control ticks earlier

    def reset(self):
        super().reset()
        self.queue = []

    def command(self, sim):
        v, w = self.decide(sim)
        if not self.delay_ticks:
            return v, w
        queue = self.__dict__.setdefault("queue", [])
        queue.append((v, w))
        return queue.pop(0) if len(queue) > self.delay_ticks else (0.0, 0.0)

    def decide(self, sim):
        v, w = super().command(sim)
        p, rp = self.p, sim.robot.p
        hw, front = rp.width_m / 2, rp.length_m / 2
        if self.last_veto is not None and not self.last_veto.all():
            k = int(np.argmax(np.where(~self.last_veto, self.last_votes, -np.inf)))
            d = self.directions[k:k + 1]
            tl = true_local(sim, p.lookahead_m + rp.length_m)
            true_m = voting.free_travel(tl, d, hw + p.margin_m, front, p.lookahead_m)[0]
            true_bare = voting.free_travel(tl, d, hw, front, p.lookahead_m)[0]
            LOG["ctl"].append((sim.run_id, sim.time_s, float(d[0]), float(self.free_m[k]),
                               float(true_m), float(true_bare), v, w, self.turning))
        return v, w


def contact_episodes(tick: pd.DataFrame) -> tuple[int, int]:
    """(episodes of any body or bumper contact, those in which the bumper was pressed).

    An episode is a run of contact ticks without a gap over 0.05 s (so a contact that goes on
    while the robot backs off after a bump is part of that bump's episode)."""
    n = bumper = 0
    for _, g in tick[(tick.touching == 1) | (tick.bumped == 1)].groupby("run"):
        episode = (g.t.diff().fillna(1.0) > 0.05).cumsum()
        n += int(episode.max())
        bumper += int(g.groupby(episode).bumped.max().sum())
    return n, bumper


def summarise(out: Path, robot_hw: float = 0.375, nose: float = 0.65) -> str:
    """The figures of docs/lagr.md's section, from one probe directory."""
    runs = pd.read_csv(out / "runs.csv")
    tick, frame = pd.read_pickle(out / "tick.pkl"), pd.read_pickle(out / "frame.pkl")
    seen, ctl = pd.read_pickle(out / "seen.pkl"), pd.read_pickle(out / "ctl.pkl")
    lines = []
    for b, r in runs.groupby("behaviour", sort=False):
        t = tick[tick.behaviour == b]
        n = r.run.count()
        eps, bump = contact_episodes(t)
        mins = t.groupby("run").clear.min()
        near = t[t.clear < 0.2]
        sb = seen[seen.behaviour == b]
        ahead = sb.ahead[np.isfinite(sb.ahead)]
        f = frame[frame.behaviour == b]
        frames = int((f.kind == "obs_cells").sum())
        gap = f[f.kind == "gap"]
        reach = nose + gap.speed.clip(lower=0) * 0.725 + gap.speed.clip(lower=0) ** 2 / 2
        close_gaps = ((gap.across.abs() < robot_hw) & (gap.along > 0) & (gap.along < reach)).sum()
        lines += [
            f"{b}: {n} runs, bumper collisions {r.collisions.mean():.2f}/run, finished "
            f"{r.finished.mean():.0%}, mean time {r.time_s.mean():.1f} s",
            f"  contact episodes (any part of the body) {eps} ({eps / n:.2f}/run), "
            f"{bump} with the bumper",
            f"  per-run minimum true clearance (m) p10/p50/p90 "
            f"{np.percentile(mins, [10, 50, 90]).round(2).tolist()}",
            f"  time within 0.2 m of an obstacle {len(near) / len(t):.1%}, speed there "
            f"{near.speed.mean():.2f} m/s",
            f"  bins entering the map: {len(sb)}, body clearance min / p5 "
            f"{sb.clear.min():.2f} / {np.percentile(sb.clear, 5):.2f} m; in the straight path: "
            f"{len(ahead)}, ahead of the nose min "
            f"{ahead.min() if len(ahead) else np.nan:.2f} m",
            f"  false gaps per frame {len(gap) / frames:.2f}, of which in the bare footprint's "
            f"path within lag + braking reach of the nose: {close_gaps} in {frames} frames",
        ]
        ob = f[f.kind == "obst"]
        under = ((ob.along.abs() < 0.6) & (ob.across.abs() < robot_hw)).groupby(
            [ob.run, ob.t]).any().sum()
        lines.append(f"  frames with a false obstacle inside the robot's footprint: "
                     f"{under / frames:.1%}")
        if b == "handcoded" and len(ctl):
            con = pd.read_pickle(out / "contact.pkl")
            con = con[con.behaviour == b]
            for run, g in con.groupby("run"):
                first = g[g.t.diff().fillna(1.0) > 0.05]  # the first tick of each episode
                for _, e in first.iterrows():
                    k = ctl[(ctl.run == run) & (ctl.t <= e.t)].tail(1)
                    state = "turning in place" if len(k) and k.turning.iloc[0] else \
                        f"driving, w {k.w.iloc[0]:+.1f}" if len(k) else "?"
                    lines.append(f"  contact run {run} t {e.t:.1f} s at ({e.x:+.2f}, {e.y:+.2f})"
                                 f" m in the robot frame, {state}")
            over = ctl.free_perc - ctl.free_true
            lines += [
                f"  chosen direction, true free travel of the bare footprint: min "
                f"{ctl.free_true_bare.min():.2f} m, p1 {np.percentile(ctl.free_true_bare, 1):.2f}"
                f" m ({len(ctl)} control ticks); perceived > true (margin band) by > 0.2 m in "
                f"{(over > 0.2).mean():.1%}; turning in place {(ctl.turning != 0).mean():.1%}",
            ]
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--learner", action="store_true")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--out", default="/tmp/voting_probe")
    ap.add_argument("--tag", default="base")
    ap.add_argument("--delay-ticks", type=int, default=0,
                    help="diagnostic control lag of the hand-coded robot (8 Hz ticks)")
    ap.add_argument("--summary", action="store_true", help="only summarise --out/--tag")
    a = ap.parse_args()
    if a.summary:
        print(summarise(Path(a.out) / a.tag))
        return
    cfg_file = Path("configs/lagr/eval.yaml")
    cfg, resolved = load_config(cfg_file, EvalConfig, scale="quick", overrides=a.set)
    worlds = load_worlds(cfg.worlds, cfg_file)
    w = worlds.model_dump(mode="json")
    ev.LagrSim = ProbeSim
    ev.VotingController = ProbeVoting
    ProbeVoting.delay_ticks = a.delay_ticks
    rows = []
    ProbeSim.behaviour = "handcoded"
    for k in cfg.course_numbers():
        r = ev.handcoded_unit({"config": resolved, "course": k, "worlds": w}, None)
        rows.append(r["runs"])
    if a.learner:
        ProbeSim.behaviour = "paper"
        r = ev.variant_unit({"config": resolved, "variant": "paper", "worlds": w},
                            seed_sequence(cfg.seed, ("variant", "paper")))
        rows.append(r["runs"])
    out = Path(a.out) / a.tag
    out.mkdir(parents=True, exist_ok=True)
    pd.concat(rows).to_csv(out / "runs.csv", index=False)
    pd.DataFrame(LOG["tick"], columns=["behaviour", "run", "t", "x", "y", "th", "speed", "w",
                                       "clear", "bumped", "touching"]).to_pickle(
        out / "tick.pkl")
    pd.DataFrame(LOG["frame"], columns=["behaviour", "run", "t", "kind", "dist", "along",
                                        "across", "speed"]
                 ).to_pickle(out / "frame.pkl")
    pd.DataFrame(LOG["ctl"], columns=["run", "t", "dir", "free_perc", "free_true",
                                      "free_true_bare", "v", "w", "turning"]).to_pickle(
        out / "ctl.pkl")
    pd.DataFrame(LOG["contact"], columns=["behaviour", "run", "t", "x", "y"]).to_pickle(
        out / "contact.pkl")
    pd.DataFrame(LOG["seen"], columns=["behaviour", "run", "t", "bin", "clear", "ahead",
                                       "speed"]).to_pickle(out / "seen.pkl")
    print(summarise(out))


if __name__ == "__main__":
    main()
