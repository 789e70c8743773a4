"""The LAGR robot of paper B in pymunk: worlds, robot, perception, the synthetic trainer, env."""
