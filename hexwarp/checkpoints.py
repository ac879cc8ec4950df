"""Checkpoint file names: rsl_rl's ``model_<it>.pt`` and the runner's ``model_<it>_interrupted.pt``.

Kept free of torch and rsl_rl imports, so light tools (the experiment protocol) can read run folders.
"""

from __future__ import annotations

from pathlib import Path


def checkpoint_iteration(path: str | Path) -> int:
    """The iteration ``it`` of ``model_<it>.pt`` or ``model_<it>_interrupted.pt``: it holds iterations 0..it."""
    name = Path(path).name
    if not (name.startswith("model_") and name.endswith(".pt")):
        raise ValueError(f"{name!r} is not a checkpoint name (model_<it>.pt or model_<it>_interrupted.pt)")
    return int(name[len("model_"):-len(".pt")].split("_")[0])
