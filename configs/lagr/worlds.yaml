# LAGR course generators (sim/lagr/world.py); every course runs along +x from x = 0.
slalom:
  n_barrels: 7
  barrel_radius_m: 0.3
  spacing_m: [3.0, 4.5]   # x gap between barrels: the next barrel within the 5 m rays
  lateral_jitter_m: 0.6
  goal_ahead_m: 100.0
stealth:
  length_m: 40.0
  half_width_m: 10.0
  n_obstacles: 8
  min_gap_m: 2.5
  goal_ahead_m: 100.0
path:                  # a detour off a straight line, the straight shortcut across it, a dead end
  leg_length_m: [7.0, 11.0]
  detour_m: [5.0, 8.0]
  turn_deg: [45.0, 100.0]
  width_m: [2.6, 3.4]
  shortcut_width_m: [1.1, 3.0]
  brush_missing: 0.1
obstacles:             # the paper's random obstacle field
  n_bins: 20
  bin_size_m: [1.0, 0.7]
  arena_m: [15.0, 10.0]
  n_starts: 5
  goal_past_m: 15.0
general:
  path_length_m: [10.0, 16.0]
  n_group: 6
  n_culdesacs: 2
  culdesac_m: [3.0, 2.0]
