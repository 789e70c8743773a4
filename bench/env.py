"""`make bench`: MarbleMaze-v0's speed through the Gymnasium API, per engine.

Steps per second of ``gym.make("MarbleMaze-v0")`` (its wrappers included) on the pymunk and
the compiled engine, and lane-steps per second of ``gym.make_vec("MarbleMaze-v0", num_envs=N)``,
under random actions with resets. The engines are timed in alternating rounds and each keeps
its best round, so a busy machine slows both alike. Goals: a single compiled env at least 5x
the pymunk env, a vector env at least 50x per lane-step. Also LagrNav-v0's steps per second.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import sim  # noqa: F401  (registers the environments)


def single_rate(env: gym.Env, steps: int, rng: np.random.Generator) -> float:
    """Steps per second of *env* under uniform random actions, resetting at episode ends."""
    actions = rng.uniform(env.action_space.low, env.action_space.high, (steps, 2))
    env.reset(seed=int(rng.integers(1 << 31)))
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def vector_rate(env: gym.vector.VectorEnv, steps: int, rng: np.random.Generator) -> float:
    """Lane-steps per second of a vector env (it resets its own lanes)."""
    space = env.single_action_space
    actions = rng.uniform(space.low, space.high, (steps, env.num_envs, 2))
    env.reset(seed=int(rng.integers(1 << 31)))
    start = time.perf_counter()
    for a in actions:
        env.step(a)
    return steps * env.num_envs / (time.perf_counter() - start)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=2000, help="single-env steps per round")
    ap.add_argument("--lanes", type=int, default=512)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    envs = {e: gym.make("MarbleMaze-v0", engine=e) for e in ("pymunk", "compiled")}
    vec = gym.make_vec("MarbleMaze-v0", num_envs=args.lanes)
    vec_steps = max(args.steps * 4 // args.lanes, 20)
    for env in envs.values():  # compile (or load) and warm up before timing
        single_rate(env, 50, rng)
    vector_rate(vec, 5, rng)
    best = {"pymunk": 0.0, "compiled": 0.0, "vector": 0.0}
    for _ in range(args.rounds):
        for name, env in envs.items():
            best[name] = max(best[name], single_rate(env, args.steps, rng))
        best["vector"] = max(best["vector"], vector_rate(vec, vec_steps, rng))
    base = best["pymunk"]
    print(f"MarbleMaze-v0 through the Gymnasium API (best of {args.rounds} alternating rounds, "
          "random actions)")
    print(f"  single env, pymunk engine:    {base:>10,.0f} steps/s")
    print(f"  single env, compiled engine:  {best['compiled']:>10,.0f} steps/s  "
          f"{best['compiled'] / base:5.1f}x  (goal >= 5x)")
    print(f"  vector env, {args.lanes} lanes:       {best['vector']:>10,.0f} lane-steps/s  "
          f"{best['vector'] / base:5.0f}x  (goal >= 50x per lane-step)")
    lagr = gym.make("LagrNav-v0")
    rate = single_rate(lagr, 200, rng)
    print(f"LagrNav-v0 (obstacles, 8 Hz control): {rate:,.0f} steps/s "
          f"({rate / 8:.0f}x real time)\n")


if __name__ == "__main__":
    main()
