"""Tools that replay, measure or export a robot: play, the viewer, videos, ONNX export, the benchmark, the
contact report, sim2sim, long runs and the robot report, each through the env's public API.

May import: every layer below the command line (hexwarp.cli, hexwarp.tasks, hexwarp.rl, hexwarp.analysis,
hexwarp.envs, hexwarp.robot, hexwarp.terrain, hexwarp.kernels, hexwarp.files); never hexwarp.experiments or
hexwarp.train.
"""
