# maze record: a person plays the simulated board with the mouse; the games kept become a
# teacher database (the files maze demos writes). The paper: "the simulated board is
# controlled with a mouse"; the mapping below is ours.
board: configs/mazes/labyrinth.yaml
physics: {control_hz: 60.0, max_tilt_rad: 0.14, max_tilt_rate_rad_s: 2.0}  # as maze demos
rules: {no_progress_s: 15.0, penalty_s: 10.0}  # the paper's: a fall or 15 s stuck, +10 s
# The mouse this far (board cm) from the board's centre asks for the full tilt on that axis.
mouse: {full_tilt_cm: 10.0}
window: {px_per_cm: 30.0}
