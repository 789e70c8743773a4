# maze practice: learning from observation, then from practice (Fig 7; Fig 10's primitive curves).
seed: 0
board: configs/mazes/labyrinth.yaml
demos_dir: results/maze-demos
n_observed: [1, 2, 3, 4, 5]
n_trials: 30
n_test_games: 5
methods: [observe, practice_table, practice_lwpr]
learn:  # selection and subgoal memory (Fig 9 sweeps the weights)
  weights: {position: 100.0, velocity: 10.0, angle: 1.0}
  n_neighbours: 4
  kernel_width: 1.0
  shorter_stride: 15
policy:
  regressor: lwpr
  wall_frame: along  # the paper's wall frame for the wall primitives ("none": relative state)
  lwpr: {init_D: 2.0, w_gen: 0.2, norm_in: [2.0, 2.0, 5.0, 5.0, 0.01, 0.01]}
execution: {min_activation: 0.1, stuck_s: 0.5}
rules: {max_game_s: 600.0}
# Beyond the paper: variants of the Guide's learning beside the paper's learner (the same observed
# games, test starts and seeds; docs/maze.md); dagger and dart need the database's teacher.
variants: [dagger, dart, servo, servo_dagger]
variant: {dagger: {rounds: 3, games: 3, max_game_s: 120.0}, dart: {scale: 1.0},
          servo: {lag_s: 0.05, relative_velocity: true}}
variant_methods: [observe, practice_table]  # the variants' practice: tables, as the paper's hardware
# compiled: test games and practice (Q tables or LWPR-encoded Q) run in one numba loop per
# trial (LWPR policies only); pymunk: the same agent, stepped from Python, on pymunk physics.
physics: {engine: compiled}
practice:
  n_games: 300       # paper: results after 300 practice games
  lanes: 10          # ours: practice games played at once, sharing one learner
  q: {version: 2, C: 10000.0, b: 20000.0, discount: 0.8}
curves: {n_trials: 30, n_observed: 5, n_games: 300, methods: [primitives, primitives2]}
scales:
  smoke: {n_observed: [1], n_trials: 1, n_test_games: 2,
          practice: {n_games: 2, lanes: 2}, curves: {n_trials: 1, n_games: 2, n_observed: 2},
          rules: {max_game_s: 120.0},
          variant: {dagger: {rounds: 1, games: 1, max_game_s: 10.0}}}
  # quick: practice on the best variant only (servo_dagger, chosen on the labyrinth): the four
  # cost three times the paper's learner's practice; paper scale runs them all
  quick: {n_observed: [1, 3, 5], n_trials: 5, n_test_games: 5, practice: {n_games: 300},
          curves: {n_trials: 5, n_games: 300}, variants: [servo_dagger]}
  paper: {n_trials: 30, n_test_games: 5}
