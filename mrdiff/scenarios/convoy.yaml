# A validation scenario (guidance settings are chosen here and on `ring`, never on `paper`):
# the same kind of trip as `paper`, from the lower-left room to the upper-right room along
# the one shared route, but from other starts to other goals and in another formation: four
# robots abreast, 1.2 m apart on a line across the direction of travel. `ring`'s baseline
# interferes too little to rank the settings that remove all of it (docs/decisions.md,
# "The guided drop"); this one's shortest-route oracle interferes at 68.9 %.
name: convoy
maze: paper
start: [-11.5, -10.5]   # group centroid (m)
goal: [10.5, 11.5]
offsets:
  - [-1.3, 1.3]
  - [-0.43, 0.43]
  - [0.43, -0.43]
  - [1.3, -1.3]
