# A second validation variant of `team16` (settings are chosen here, never on `team16`):
# the axis-aligned 4 x 4 grid of `team16`, 1.5 m between neighbouring places, on the
# reverse trip, from the upper-right room to the lower-left one along the one shared route.
# Unlike `convoy16`'s turned grid, robots in the middle of the grid have neighbours' places
# on their way out and in, the crossing that re-timing alone cannot resolve.
name: block16
maze: paper
start: [10.5, 10.5]   # group centroid (m)
goal: [-10.5, -10.5]
offsets:
  - [-2.25, -2.25]
  - [-0.75, -2.25]
  - [0.75, -2.25]
  - [2.25, -2.25]
  - [-2.25, -0.75]
  - [-0.75, -0.75]
  - [0.75, -0.75]
  - [2.25, -0.75]
  - [-2.25, 0.75]
  - [-0.75, 0.75]
  - [0.75, 0.75]
  - [2.25, 0.75]
  - [-2.25, 2.25]
  - [-0.75, 2.25]
  - [0.75, 2.25]
  - [2.25, 2.25]
