# The validation scenario (guidance settings are chosen here, never on `paper`): 4 robots
# cross the U-shaped central corridors from the top corridor's closed left end, round the
# core's upper-right corner and down the right corridor, through 4 m wide corridors. Like
# `paper`, its robots share one route; unlike `paper`, it never enters the corner rooms.
name: ring
maze: paper
start: [-5.0, 5.5]
goal: [5.5, -3.0]
offsets:
  - [1.5, 0.0]
  - [0.0, 1.5]
  - [-1.5, 0.0]
  - [0.0, -1.5]
