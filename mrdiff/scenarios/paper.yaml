# The paper's scenario: 4 robots from the lower-left room to the upper-right room.
# Robot i keeps the same offset from the group centroid at its start and at its goal:
# the 1.5 m cross of the four orthogonal directions.
name: paper
maze: paper
start: [-11.0, -11.0]   # group centroid (m)
goal: [11.0, 11.0]
offsets:
  - [1.5, 0.0]
  - [0.0, 1.5]
  - [-1.5, 0.0]
  - [0.0, -1.5]
