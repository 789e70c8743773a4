"""Simulated worlds and simulated humans. Importing this registers the Gymnasium environments."""

from gymnasium.envs.registration import register, registry

if "MarbleMaze-v0" not in registry:
    register(id="MarbleMaze-v0", entry_point="sim.maze.env:MarbleMazeEnv")

if "LagrNav-v0" not in registry:
    register(id="LagrNav-v0", entry_point="sim.lagr.env:LagrNavEnv")
