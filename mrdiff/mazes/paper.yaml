# The paper's maze: 30 m x 30 m, coordinates [-15, 15] on x and y.
#
# An outer ring of 3.5 m corridors runs round the arena. Inside it, 4 m corridors run round
# a solid core on three sides only: the core is walled through to the left inner block, so
# the central ring is a U open to the lower-left room (bottom corridor), the upper-right
# room (top and right corridors) and nothing else. From the lower-left room to the
# upper-right room one route is clearly shortest, along the bottom corridor and up the
# right one (35.8 m): the paper scenario's four robots share it. The outer ring is the
# second route (46.7 m, 30 % longer). `twin` is the first layout, with two mirror-image
# shortest routes either side of the core, which split the robots (measured in
# docs/decisions.md, "The paper's experiment as the paper ran it").
#
# Format: `arena` is [xmin, ymin, xmax, ymax]; the outer boundary walls are implied by it.
# Each wall is an axis-aligned box [xmin, ymin, xmax, ymax] inside the arena, in metres.
name: paper
arena: [-15.0, -15.0, 15.0, 15.0]
wall_height: 0.5
walls:
  - [-11.5, -4.0, -7.5, 7.5]    # left inner block: outer-left corridor x in [-15, -11.5]
  - [-4.0, -11.5, 7.5, -7.5]    # bottom inner block: outer-bottom corridor y in [-15, -11.5]
  - [7.5, -7.5, 11.5, 4.0]      # right inner block: outer-right corridor x in [11.5, 15]
  - [-7.5, 7.5, 4.0, 11.5]      # top inner block: outer-top corridor y in [11.5, 15]
  - [-3.5, -3.5, 3.5, 3.5]      # the core: the U-shaped central corridors are 4 m wide
  - [-7.5, -3.5, -3.5, 3.5]     # the core walled through to the left block: no left corridor
  - [7.5, -11.5, 11.5, -7.5]    # lower-right pillar: the outer ring just turns there
  - [-11.5, 7.5, -7.5, 11.5]    # upper-left pillar
