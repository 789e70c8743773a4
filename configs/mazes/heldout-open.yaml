# Held-out board: never used to choose a setting; reported only. One open field with
# a single divider and 12 holes scattered between start and goal, so most of the way is Guide.
# No teacher route: the teacher follows waypoints taken from the path line.
name: heldout-open
size_cm: [28.0, 23.5]
walls:
  - [9.0, 11.75, 28.0, 11.75]
holes:
  - [7.0, 19.0]
  - [12.0, 21.5]
  - [14.0, 16.5]
  - [19.5, 19.5]
  - [24.0, 15.0]
  - [26.0, 21.0]
  - [5.0, 14.0]
  - [4.0, 7.0]
  - [10.0, 8.5]
  - [15.0, 5.0]
  - [20.0, 8.5]
  - [22.0, 2.5]
start: [2.0, 21.5]
goal: {center: [25.5, 5.0], radius: 1.5}
