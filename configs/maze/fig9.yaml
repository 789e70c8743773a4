# maze sweep: Fig 9, the distance weights varied one at a time (5 observed games, 3 methods).
experiment: practice
base: configs/maze/practice.yaml
figure: fig9
set: {n_observed: [5], curves: {n_trials: 0}, variants: []}  # applied to every point
grids:  # each grid a cartesian product; the sweep is their union (defaults 100 / 10 / 1)
  - {learn.weights.position: [1.0, 10.0, 100.0, 1000.0, 10000.0]}
  - {learn.weights.velocity: [0.1, 1.0, 10.0, 100.0, 1000.0]}
  - {learn.weights.angle: [0.01, 0.1, 1.0, 10.0, 100.0]}
scales:
  smoke:  # the smoke database has 3 games
    set: {n_observed: [1]}
    grids: [{learn.weights.position: [10.0, 1000.0]}, {learn.weights.velocity: [1.0]}]
  quick:
    set: {n_observed: [5], curves: {n_trials: 0}, n_trials: 2, practice: {n_games: 30}}
    grids:
      - {learn.weights.position: [1.0, 100.0, 10000.0]}
      - {learn.weights.velocity: [0.1, 10.0, 1000.0]}
      - {learn.weights.angle: [0.01, 1.0, 100.0]}
  paper: {}  # the grids above
