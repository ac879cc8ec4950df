"""Learning: the PPO update (rsl_rl's numbers, without host syncs and CUDA-graphed), the runner that trains
one seed or several in one process, checkpoints by name, inference policies and a run's provenance.

May import: hexwarp.envs (the VecEnv it trains on), hexwarp.files, hexwarp.config_check; never the tools,
the experiments or the command line.
"""
