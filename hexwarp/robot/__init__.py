"""The robot model: what hexwarp knows of a robot (model), read and checked from a URDF and its description
(spec), the rules that derive its gait sizes, gains and commands (rules), the Newton builder (builder), the
stand check (check) and the leg and joint order every layer shares (layout).

May import: hexwarp.kernels, hexwarp.config_check; never the env, which is built on it.
"""
