# The validation variant of `team8` (guidance settings are chosen here, never on `team8`):
# the same trip along the one shared route, from another start to another goal, in another
# formation: two lines of 4 robots abreast across the direction of travel (the 4 x 2 grid
# turned by 45 degrees), 1.5 m between neighbouring places.
name: convoy8
maze: paper
start: [-11.5, -10.5]   # group centroid (m)
goal: [10.5, 11.5]
offsets:
  - [1.06, -2.12]
  - [0.0, -1.06]
  - [-1.06, 0.0]
  - [-2.12, 1.06]
  - [2.12, -1.06]
  - [1.06, 0.0]
  - [0.0, 1.06]
  - [-1.06, 2.12]
