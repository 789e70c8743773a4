# Default board, modelled on the paper's Labyrinth: 28 x 23.5 cm, three serpentine lanes,
# wall stubs forming corners, 17 holes. Coordinates in cm, origin at the lower-left inner corner.
name: labyrinth
size_cm: [28.0, 23.5]
wall_thickness_cm: 0.5
marble_radius_cm: 0.6
hole_radius_cm: 0.75
walls:            # capsule centre lines x0, y0, x1, y1
  - [0.0, 16.0, 22.5, 16.0]    # lane 1 / lane 2 divider, gap on the right
  - [5.5, 8.0, 28.0, 8.0]      # lane 2 / lane 3 divider, gap on the left
  - [9.0, 23.5, 9.0, 19.5]     # lane 1 stub from the top
  - [16.0, 16.0, 16.0, 19.8]   # lane 1 stub from the divider
  - [18.0, 16.0, 18.0, 12.0]   # lane 2 stub hanging from the divider
  - [11.0, 8.0, 11.0, 12.0]    # lane 2 stub standing on the divider
  - [12.0, 0.0, 12.0, 4.0]     # lane 3 stub from the bottom
  - [19.0, 8.0, 19.0, 4.0]     # lane 3 stub hanging from the divider
holes:
  - [4.5, 17.6]
  - [12.6, 22.3]
  - [12.6, 17.3]
  - [19.8, 18.0]
  - [24.3, 22.6]
  - [26.7, 9.3]
  - [22.3, 11.2]
  - [14.6, 9.2]
  - [14.6, 15.0]
  - [7.9, 9.3]
  - [7.6, 15.0]
  - [2.9, 2.0]
  - [8.0, 1.6]
  - [15.6, 7.0]
  - [15.6, 1.1]
  - [22.5, 5.8]
  - [27.0, 6.7]
start: [2.0, 21.5]
teacher_window_s: [20.0, 26.0]  # maze demos accepts teacher games of 20-26 s (the paper's)
goal: {center: [25.5, 1.6], radius: 1.2}
teacher_route:
  - {at: [7.8, 22.9], mode: wall}      # up to the top wall, roll right along it
  - {at: [8.15, 22.9], mode: corner}   # into the corner against the stub
  - {at: [8.15, 18.7], mode: wall}     # down the stub's face and off its end
  - {at: [12.6, 19.8], mode: guide}    # between two holes
  - {at: [16.0, 21.8], mode: guide}    # over the second stub
  - {at: [22.0, 21.4], mode: guide}
  - {at: [25.2, 18.5], mode: guide}    # to the gap on the right
  - {at: [24.6, 13.8], mode: guide}    # down into lane 2, under the divider
  - {at: [18.85, 15.15], mode: wall}   # roll left along the divider into the stub corner
  - {at: [18.85, 15.15], mode: corner}
  - {at: [18.85, 11.2], mode: wall}    # down the hanging stub and off its end
  - {at: [16.5, 11.0], mode: guide}
  - {at: [14.6, 12.1], mode: guide}    # between two holes
  - {at: [11.0, 13.9], mode: guide}    # over the standing stub
  - {at: [7.0, 12.2], mode: guide}
  - {at: [2.8, 11.5], mode: guide}     # to the gap on the left
  - {at: [2.8, 5.5], mode: guide}      # down into lane 3
  - {at: [8.5, 5.6], mode: guide}
  - {at: [12.0, 6.0], mode: guide}     # over the bottom stub
  - {at: [15.6, 4.0], mode: guide}     # between two holes
  - {at: [19.0, 2.0], mode: guide}     # under the hanging stub
  - {at: [21.5, 0.9], mode: guide}     # down to the bottom wall ...
  - {at: [25.5, 0.6], mode: wall}     # ... and roll right along it to the goal
