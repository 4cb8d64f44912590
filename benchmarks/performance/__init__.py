"""Speed and memory: how long training, planning, simulation and the pipeline's stages take
on this machine, where the time goes, and the levers tried on it."""
