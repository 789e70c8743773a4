# maze demos: the simulated teacher's database of games (stands in for the paper's 50 human games).
seed: 0
board: configs/mazes/labyrinth.yaml
n_games: 50
max_attempts: 10
# Playing times (s) a game needs: the board's teacher_window_s (the labyrinth: the paper's
# 20-26 s), else relative x the teacher's median over pilot games there; or set
# accept.min_time_s and accept.max_time_s for every board.
accept: {max_falls: 0, relative: [0.9, 1.2], pilot_games: 9}
gif_game: 0
learnability_rows: 8000  # per primitive, for the report's held-out fits (0: none)
scales:
  smoke: {n_games: 3, learnability_rows: 0}  # tests: one asks for the report itself
  quick: {n_games: 50}
  paper: {n_games: 50}
