# The validation scenario (guidance settings are chosen here, never on `paper`): 4 robots
# from the U-shaped central corridors' lower-right corner up the right corridor and left
# along the top corridor, through 4 m wide corridors. Like `paper`, its robots share one
# route; unlike `paper`, it turns round the core's upper-right corner and never enters the
# corner rooms.
name: ring
maze: paper
start: [5.5, -5.5]
goal: [-4.0, 5.5]
offsets:
  - [1.5, 0.0]
  - [0.0, 1.5]
  - [-1.5, 0.0]
  - [0.0, -1.5]
