# maze direct-q: paper A's DIRECT baseline (Fig 10). Learner constants are the paper's
# (learn.maze.direct_q.DirectQParams); override with e.g. --set learner.temperature=5.
# Engine: physics.engine compiled (default; a whole trial in one numba loop, ~1.3 us per control
# step) or pymunk (trials in lockstep lanes of one pymunk Space, ~20x slower; use
# trials_per_unit: 15 there so lanes share the per-step Python cost).
seed: 0
board: configs/mazes/labyrinth.yaml
variants: [direct, direct_demo]
n_trials: 30
n_games: 20000
trials_per_unit: 1  # one trial per unit: balances the workers and resumes trial by trial
demo_games: 5
demo_passes: 20
demos_dir: results/maze-demos
running_window: 100
stall: bootstrap  # docs/deviations.md
fall: terminal  # or bootstrap: the fall's target adds the put-down state's value
# Beyond the paper: direct's trials again with one measured mechanism changed, beside Fig 10
# (fig10_fixes.*; [] for none). q_scale_temperature: the softmax's t at the Q scale DIRECT's
# rows hold (measured on tuning seeds; experiments/maze/direct_q_fix_config.py).
fixes: [q_scale_temperature]
fix: {q_scale_temperature: {temperature: 0.73}}
rules: {max_game_s: 3600.0}  # early DIRECT games are long; the paper sets no cap
scales:
  smoke: {n_trials: 2, n_games: 2, demo_games: 3, demo_passes: 1, running_window: 1}  # 3 smoke games
  quick: {n_trials: 10, n_games: 2000, running_window: 50}
  paper: {n_trials: 30, n_games: 20000}
