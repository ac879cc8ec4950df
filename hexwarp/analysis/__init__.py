"""Analysis of recorded data: learning curves from logs and tables, success statistics with Wilson
intervals, gait metrics and the figures. NumPy and matplotlib only (no simulator), so it runs wherever
the logs or the committed CSVs are.

May import: hexwarp.envs' constants (the thresholds the scores share with the env), hexwarp.files.
"""
