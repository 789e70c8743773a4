# maze observe: learning from observation with primitives (Fig 7, LfO bars).
seed: 0
board: configs/mazes/labyrinth.yaml
demos_dir: results/maze-demos
n_observed: [1, 2, 3, 4, 5]
n_trials: 30
n_test_games: 5
learn:  # selection and subgoal memory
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
scales:
  smoke: {n_observed: [1, 2], n_trials: 1, n_test_games: 2, policy: {regressor: knn}, fit_rows: 300,
          fig5: {n_trials: 1, n_test: 3, n_train: [0, 2]},
          tracking: {n_trials: 1, n_test: 3, n_train: [0, 10]},
          variant: {dagger: {rounds: 1, games: 1, max_game_s: 10.0}},
          rules: {max_game_s: 120.0}}  # a tour checks the pipeline: a lost learner's games are cut short
  # quick: 1, 3 and 5 observed games and the best variant only (servo_dagger, chosen on the
  # labyrinth), as quick practice: the other three cost more than half of quick observe's CPU
  # time (DAgger's learner plays long games); paper scale runs all four
  quick: {n_observed: [1, 3, 5], n_trials: 2, n_test_games: 2, fig5: {n_trials: 3}, tracking: {n_trials: 3},
          variants: [servo_dagger]}
  paper: {n_trials: 30, n_test_games: 5, fig5: {n_trials: 10}, tracking: {n_trials: 10}}
