# The validation variant of `team16` (guidance settings are chosen here, never on
# `team16`): the same trip along the one shared route, from another start to another goal,
# in another formation: four lines of 4 robots abreast across the direction of travel (the
# 4 x 4 grid turned by 45 degrees), 1.5 m between neighbouring places.
name: convoy16
maze: paper
start: [-10.5, -10.5]   # group centroid (m)
goal: [10.5, 10.5]
offsets:
  - [0.0, -3.18]
  - [-1.06, -2.12]
  - [-2.12, -1.06]
  - [-3.18, 0.0]
  - [1.06, -2.12]
  - [0.0, -1.06]
  - [-1.06, 0.0]
  - [-2.12, 1.06]
  - [2.12, -1.06]
  - [1.06, 0.0]
  - [0.0, 1.06]
  - [-1.06, 2.12]
  - [3.18, 0.0]
  - [2.12, 1.06]
  - [1.06, 2.12]
  - [0.0, 3.18]
