"""Where a run came from: the project's git commit and uncommitted changes, the package versions
and the device, written next to a run's config so that a result can be traced to its code.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any

from hexwarp.files import atomic_write

PACKAGES = ("hexwarp", "warp-lang", "newton", "mujoco", "mujoco-warp", "rsl-rl-lib", "torch")
PROJECT_ROOT = Path(__file__).resolve().parents[2]


def package_versions(names: tuple[str, ...] = PACKAGES) -> dict[str, str | None]:
    """Installed distribution versions (None: not installed)."""
    out: dict[str, str | None] = {}
    for name in names:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def _git(*args: str, root: Path) -> str | None:
    try:
        done = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return done.stdout if done.returncode == 0 else None


def git_state(root: Path = PROJECT_ROOT) -> dict[str, Any] | None:
    """Commit, dirty flag, diff against it (tracked files) and untracked files of the checkout the
    package runs from; None when git is missing or the package is not in a git checkout (a wheel)."""
    top = _git("rev-parse", "--show-toplevel", root=root)
    if top is None or Path(top.strip()).resolve() != root:
        return None
    commit = _git("rev-parse", "HEAD", root=root)
    diff = _git("diff", "HEAD", "--no-color", root=root) or ""
    untracked = (_git("ls-files", "--others", "--exclude-standard", root=root) or "").split()
    return {"commit": commit.strip() if commit else None, "dirty": bool(diff or untracked), "diff": diff,
            "untracked": untracked}


def device_name(device: str) -> str:
    """The CUDA card's name, or the CPU's."""
    if device.startswith("cuda"):
        import torch

        if torch.cuda.is_available():
            return torch.cuda.get_device_name(torch.device(device))
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return f"CPU: {line.split(':', 1)[1].strip()}"
    except OSError:
        pass
    return f"CPU: {platform.processor() or platform.machine()}"


def write_provenance(folder: str | os.PathLike, device: str) -> dict[str, Any]:
    """params/provenance.json (+ git.diff when the checkout has uncommitted changes); returns the record."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    git = git_state()
    record: dict[str, Any] = {"packages": package_versions(), "python": sys.version.split()[0],
                              "platform": platform.platform(), "device": device, "device_name": device_name(device)}
    if git is None:
        record["git"] = None
    else:
        diff = git.pop("diff")
        if diff:
            with atomic_write(folder / "git.diff") as f:
                f.write(diff)
            git["diff_file"] = "git.diff"
        record["git"] = git
    with atomic_write(folder / "provenance.json") as f:
        json.dump(record, f, indent=2)
    return record
