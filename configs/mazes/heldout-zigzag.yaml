# Held-out board: never used to choose a setting; reported only. Three lanes joined
# alternately left and right, two wall stubs, 10 holes off the racing line. No teacher route:
# the teacher follows waypoints taken from the path line.
name: heldout-zigzag
size_cm: [28.0, 23.5]
walls:
  - [6.0, 15.7, 28.0, 15.7]
  - [0.0, 7.8, 22.0, 7.8]
  - [14.0, 23.5, 14.0, 20.5]
  - [12.0, 0.0, 12.0, 3.0]
holes:
  - [6.0, 21.0]
  - [20.0, 18.0]
  - [25.5, 21.5]
  - [2.2, 18.0]
  - [10.0, 12.5]
  - [18.0, 10.0]
  - [3.0, 10.5]
  - [24.5, 4.0]
  - [8.0, 3.5]
  - [17.0, 1.5]
start: [2.0, 21.5]
goal: {center: [3.0, 3.0], radius: 1.5}
