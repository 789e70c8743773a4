# Held-out board: never used to choose a setting; reported only. Made after the servo variants'
# wall and corner policies were chosen, so that a held-out board has walls to roll along: two
# lane dividers, a stub from the top and one standing on the lower divider, 10 holes off the
# racing line. The teacher's route rolls along the top wall into the first stub's corner and
# off its end, then along the lower divider into the second stub's corner and up off its end.
name: heldout-walls
size_cm: [28.0, 23.5]
walls:
  - [6.0, 15.5, 28.0, 15.5]    # lane 1 / lane 2 divider, gap on the left
  - [0.0, 7.5, 22.0, 7.5]      # lane 2 / lane 3 divider, gap on the right
  - [15.0, 23.5, 15.0, 19.5]   # lane 1 stub from the top
  - [14.0, 7.5, 14.0, 11.5]    # lane 2 stub standing on the divider
holes:
  - [20.0, 19.5]
  - [11.5, 21.6]
  - [7.0, 21.8]
  - [8.0, 12.6]
  - [17.6, 9.0]
  - [21.0, 13.9]
  - [18.0, 2.0]
  - [12.0, 5.4]
  - [7.0, 1.8]
  - [25.8, 18.0]
start: [25.5, 21.0]
goal: {center: [3.0, 3.5], radius: 1.5}
teacher_route:
  - {at: [23.5, 22.9], mode: wall}     # up to the top wall, roll left along it
  - {at: [15.85, 22.9], mode: corner}  # into the corner against the stub
  - {at: [15.85, 18.7], mode: wall}    # down the stub's face and off its end
  - {at: [12.0, 18.4], mode: guide}    # under the stub
  - {at: [7.0, 18.6], mode: guide}
  - {at: [3.0, 17.0], mode: guide}     # to the gap on the left
  - {at: [3.0, 11.0], mode: guide}     # down into lane 2
  - {at: [4.5, 8.35], mode: wall}      # down to the divider, roll right along it
  - {at: [13.15, 8.35], mode: corner}  # into the corner against the standing stub
  - {at: [13.15, 12.3], mode: wall}    # up the stub's face and off its end
  - {at: [16.5, 12.6], mode: guide}    # over the stub
  - {at: [20.5, 11.0], mode: guide}
  - {at: [24.8, 10.5], mode: guide}    # to the gap on the right
  - {at: [24.8, 5.0], mode: guide}     # down into lane 3
  - {at: [15.0, 3.0], mode: guide}
  - {at: [9.5, 3.6], mode: guide}
