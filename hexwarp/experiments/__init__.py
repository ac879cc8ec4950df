"""Experiment tooling: learning curves, success statistics, gait metrics, figures, and the evaluations.

What this package exports imports no simulator, so it runs on any machine that has the logs or
recorded CSVs. Plotting lives in :mod:`hexwarp.experiments.plots` (imported on demand, it pulls
in matplotlib); the CLI is ``python -m hexwarp.experiments``. The simulating evaluations, by job:
:mod:`maps` (which block each robot walks, maps that hold an episode), :mod:`methods` (method
specs, checkpoints, policies), :mod:`success_eval` (Fig. 7), :mod:`gait_eval` (Fig. 8), :mod:`gait_switch`
(gait changes at run time), :mod:`reports` (their CSVs and messages) and :mod:`eval_cli` (their commands).
The paper's protocol: :mod:`paper` (its trainings and figure commands, as data), :mod:`groups` (seeds trained
together), :mod:`plan` (measured rates and the expected wall time) and :mod:`protocol` (the command that runs it).
"""

from hexwarp.experiments.curves import (
    DEFAULT_TAGS,
    AggregatedCurve,
    MissingTagError,
    aggregate,
    aggregate_runs,
    episode_tag,
    load_scalars,
    read_curves_csv,
    write_curves_csv,
)
from hexwarp.experiments.gait import (
    LEG_NAMES,
    Segment,
    cost_of_transport,
    duty_factor,
    foot_clearance,
    gait_quality,
    rms_roll_pitch,
    stance_swing_segments,
)
from hexwarp.experiments.stats import (
    SuccessCell,
    SuccessRecord,
    read_success_records_csv,
    success_table,
    wilson_interval,
    write_success_csv,
    write_success_records_csv,
)

__all__ = [
    "DEFAULT_TAGS",
    "LEG_NAMES",
    "AggregatedCurve",
    "MissingTagError",
    "Segment",
    "SuccessCell",
    "SuccessRecord",
    "aggregate",
    "aggregate_runs",
    "cost_of_transport",
    "duty_factor",
    "episode_tag",
    "foot_clearance",
    "gait_quality",
    "load_scalars",
    "read_curves_csv",
    "read_success_records_csv",
    "rms_roll_pitch",
    "stance_swing_segments",
    "success_table",
    "wilson_interval",
    "write_curves_csv",
    "write_success_csv",
    "write_success_records_csv",
]
