# The first `paper` maze, kept as `twin` for the ablation of the shared route
# (docs/decisions.md, "The paper's experiment as the paper ran it").
# 30 m x 30 m, coordinates [-15, 15] on x and y.
#
# An outer ring of 3.5 m corridors runs round the arena; inside it a central ring of 4 m
# corridors runs round a solid core. The lower-left and upper-right corners are open rooms
# that join both rings, so those corners are linked by two short routes (either side of the
# core, 35.8 m) and two long ones (the outer ring, 46.7 m). The layout is symmetric under
# x <-> y, so the short routes are mirror images.
#
# Format: `arena` is [xmin, ymin, xmax, ymax]; the outer boundary walls are implied by it.
# Each wall is an axis-aligned box [xmin, ymin, xmax, ymax] inside the arena, in metres.
name: twin
arena: [-15.0, -15.0, 15.0, 15.0]
wall_height: 0.5
walls:
  - [-11.5, -4.0, -7.5, 7.5]    # left inner block: outer-left corridor x in [-15, -11.5]
  - [-4.0, -11.5, 7.5, -7.5]    # bottom inner block: outer-bottom corridor y in [-15, -11.5]
  - [7.5, -7.5, 11.5, 4.0]      # right inner block: outer-right corridor x in [11.5, 15]
  - [-7.5, 7.5, 4.0, 11.5]      # top inner block: outer-top corridor y in [11.5, 15]
  - [-3.5, -3.5, 3.5, 3.5]      # the core: central ring corridors 4 m wide
  - [7.5, -11.5, 11.5, -7.5]    # lower-right pillar: the outer ring just turns there
  - [-11.5, 7.5, -7.5, 11.5]    # upper-left pillar
