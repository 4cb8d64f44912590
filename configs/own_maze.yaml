# Your own maze and scenario (docs/tutorial_own_maze.md): the paper profile (the Config
# defaults) with the maze of the stages that see one and the scenario replaced. Paths are
# read from the directory the command runs in, the repository root.
ops:
  single_agent_policy:
    config:
      env:
        maze: my_maze.yaml
  trajectories:
    config:
      corner_share: 0.0   # corner episodes are drawn round the paper maze's corner rooms
  diffusion_checkpoint:
    config:
      maze: my_maze.yaml
  guided_plans:
    config:
      scenarios: [my_scenario.yaml]
