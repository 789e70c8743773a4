"""Simulated worlds and simulated humans. Importing this registers the Gymnasium environments."""

from gymnasium.envs.registration import register, registry

# Episode limits: the envs' own time caps in control steps (the maze rules' 600 s at 60 Hz,
# LagrNav's 120 s at 8 Hz); written out so that importing sim stays light, and checked against
# the envs' defaults by the tests (sim.maze.env.default_max_steps, sim.lagr.env).
if "MarbleMaze-v0" not in registry:
    register(id="MarbleMaze-v0", entry_point="sim.maze.env:MarbleMazeEnv",
             vector_entry_point="sim.maze.vector_env:MarbleMazeVectorEnv",
             max_episode_steps=36_000)

if "LagrNav-v0" not in registry:
    register(id="LagrNav-v0", entry_point="sim.lagr.env:LagrNavEnv", max_episode_steps=960)
