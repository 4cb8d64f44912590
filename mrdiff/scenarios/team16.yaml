# 16 robots on `paper`'s trip: from the lower-left room to the upper-right room
# along the one shared route. A 4 x 4 grid, 1.5 m between neighbouring places; robot i
# keeps its offset from the group centroid at its start and at its goal, as in `paper`.
name: team16
maze: paper
start: [-11.0, -11.0]   # group centroid (m)
goal: [11.0, 11.0]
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
