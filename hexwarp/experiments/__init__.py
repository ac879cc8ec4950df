"""The experiments: the paper's protocol and the evaluations that run policies on many robots.

The protocol: :mod:`paper` (its trainings and figure commands, as data), :mod:`groups` (seeds trained
together), :mod:`plan` (measured rates and the expected wall time), :mod:`records` (what a finished training
leaves in the repository) and :mod:`protocol` (the command that runs it all). The evaluations, by job:
:mod:`maps` (which block each robot walks, maps that hold an episode), :mod:`methods` (methods named on the
command line and their checkpoints), :mod:`success_eval` (Fig. 7), :mod:`gait_eval` (Fig. 8),
:mod:`gait_switch` (gait changes at run time), :mod:`reports` (their CSVs and messages) and :mod:`eval_cli`
(their commands); ``hexwarp eval`` runs them. What they compute from the data lives in hexwarp.analysis.

May import: every layer (hexwarp.train, hexwarp.tools, hexwarp.cli and below); nothing imports it but the
front door.
"""
