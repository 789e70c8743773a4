"""Behaviour cloning on MarbleMaze-v0 with the simulated teacher as the expert.

The teacher (``sim.maze.teacher.Teacher``, the stand-in for the paper's human) plays games in
the env; a k-nearest-neighbour regressor learns its tilt rates from the observations it saw;
the cloned policy then plays held-out games (other seeds, so other starts) and is scored as the
paper scores a player: games finished, falls, playing time. Run from the repository:

    .venv/bin/python docs/examples/bc_teacher.py --games 20 --test-games 10

It takes a few seconds per game on the compiled engine. Nothing here is tuned: the features are
the observation scaled by the space's bounds, k is scikit-learn's default.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
from sklearn.neighbors import KNeighborsRegressor

import sim  # noqa: F401  (registers MarbleMaze-v0)
from sim.maze.teacher import Teacher, TeacherParams


def teacher_games(env: gym.Env, seeds: list[int], max_steps: int
                  ) -> tuple[np.ndarray, np.ndarray, list[dict]]:
    """The teacher's observations and actions over games of *seeds*, and each game's score."""
    base = env.unwrapped
    obs_rows, act_rows, scores = [], [], []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        teacher = Teacher(base.games, TeacherParams(), np.random.default_rng(seed))
        for _ in range(max_steps):
            action = np.clip(teacher.act(base.state()), env.action_space.low,
                             env.action_space.high)
            obs_rows.append(obs)
            act_rows.append(action)
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
        scores.append(info)
    return np.asarray(obs_rows), np.asarray(act_rows), scores


def play(env: gym.Env, policy, seeds: list[int], max_steps: int) -> list[dict]:
    """Each game's last info, *policy* (observation -> action) playing."""
    scores = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        for _ in range(max_steps):
            obs, _, terminated, truncated, info = env.step(policy(obs))
            if terminated or truncated:
                break
        scores.append(info)
    return scores


def summary(name: str, scores: list[dict]) -> str:
    done = [s for s in scores if s["is_success"]]
    time = np.mean([s["game_time_s"] for s in done]) if done else float("nan")
    falls = np.mean([s["falls"] for s in scores])
    return (f"{name}: {len(done)}/{len(scores)} games finished, {falls:.1f} falls per game, "
            f"{time:.1f} s per finished game")


def main(argv: list[str] | None = None) -> dict[str, list[dict]]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--games", type=int, default=20, help="teacher games to learn from")
    ap.add_argument("--test-games", type=int, default=10, help="held-out games to score")
    ap.add_argument("--max-steps", type=int, default=None,
                    help="cap per game [default: the env's registered limit]")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    env = gym.make("MarbleMaze-v0")
    cap = args.max_steps or env.spec.max_episode_steps
    train = [args.seed + k for k in range(args.games)]
    test = [args.seed + 10_000 + k for k in range(args.test_games)]  # starts not trained on
    obs, actions, teacher_scores = teacher_games(env, train, cap)
    scale = env.observation_space.high  # every feature in [-1, 1]
    model = KNeighborsRegressor().fit(obs / scale, actions)

    def policy(o: np.ndarray) -> np.ndarray:
        return model.predict((o / scale)[None])[0].astype(np.float32)

    cloned = play(env, policy, test, cap)
    teacher_test = teacher_games(env, test, cap)[2]
    print(f"learned from {len(obs)} steps of {args.games} teacher games")
    for name, scores in (("teacher (training games)", teacher_scores),
                         ("teacher (held-out starts)", teacher_test),
                         ("behaviour cloning (held-out starts)", cloned)):
        print(summary(name, scores))
    return {"teacher": teacher_scores, "teacher_test": teacher_test, "cloned": cloned}


if __name__ == "__main__":
    main()
