# The validation scenario (guidance settings are chosen here, never on `paper`): 4 robots
# cross the central ring from its left corridor to its right one, round either side of the
# core, through 4 m wide corridors.
name: ring
maze: paper
start: [-5.5, 0.0]
goal: [5.5, 0.0]
offsets:
  - [1.5, 0.0]
  - [0.0, 1.5]
  - [-1.5, 0.0]
  - [0.0, -1.5]
