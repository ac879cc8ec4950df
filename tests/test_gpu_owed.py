"""scripts/gpu_owed.sh batch on a CPU in miniature: the GPU sessions depend on it and have no time to debug it.

A wrong job parse costs a whole device command (~9 minutes), so the parts it must get right are checked here:
per-job `--env` overrides reach a fresh run and a resumed one, a job without them keeps the task's defaults,
and every job's run comes back packed under its own name.
"""
from __future__ import annotations

import csv
import io
import json
import os
import subprocess
import tarfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TASK = "hexapod_flat_foot_rl"
CLIP = "rewards.only_positive_rewards=true,max_base_speed=10"


def _batch(jobs: str, out: Path) -> str:
    env = dict(os.environ, OUT=str(out), NUM_ENVS="4", BATCH_TIMEOUT_S="300", JOBS=jobs)
    result = subprocess.run(["bash", str(REPO / "scripts" / "gpu_owed.sh"), "batch"], cwd=REPO, env=env,
                            capture_output=True, text=True, timeout=400)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    return result.stdout


def _rewards_and_guard(run: Path) -> tuple[bool, float]:
    env_cfg = json.loads((run / "params" / "env.json").read_text())
    return env_cfg["rewards"]["only_positive_rewards"], env_cfg["max_base_speed"]


def test_batch_job_overrides_reach_fresh_and_resumed_runs(tmp_path: Path) -> None:
    clipped, plain = tmp_path / "clip" / TASK, tmp_path / "plain" / TASK
    _batch(f"{clipped}:1:3:{CLIP} {plain}:1:3", tmp_path / "out1")
    (first,) = sorted(clipped.iterdir())
    (plain_run,) = sorted(plain.iterdir())
    assert first.name.endswith("seed3") and (first / "model_0.pt").is_file()
    assert _rewards_and_guard(first) == (True, 10.0)
    assert _rewards_and_guard(plain_run) == (False, 0.0)
    assert {p.name for p in (tmp_path / "out1").glob("runs_*.tar.gz")} == {
        f"runs_clip_{TASK}.tar.gz", f"runs_plain_{TASK}.tar.gz"}

    stdout = _batch(f"{clipped}:2:3:{CLIP}", tmp_path / "out2")
    assert "resuming" in stdout and "1 of 2 iterations left" in stdout
    resumed = sorted(clipped.iterdir())[-1]
    assert resumed != first and (resumed / "model_1.pt").is_file()
    assert _rewards_and_guard(resumed) == (True, 10.0)


def test_stress_packs_each_scale_as_it_ends(tmp_path: Path) -> None:
    """Each scale comes back in its own archive, so a command cut short keeps the scales it finished."""
    out = tmp_path / "out"
    env = dict(os.environ, OUT=str(out), STRESS_SCALES="2", STRESS_ROBOTS="1", STRESS_METHODS="cpg=hexapod_rough_cpg",
               STRESS_ARGS="--device cpu --env sim.episode_length_s=0.2")
    result = subprocess.run(["bash", str(REPO / "scripts" / "gpu_owed.sh"), "stress"], cwd=REPO, env=env,
                            capture_output=True, text=True, timeout=400)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    assert not (out / "stress").exists(), "loose files were left next to the archives"
    with tarfile.open(out / "stress_x2.tar.gz") as archive:
        names = set(archive.getnames())
        assert {"stress/x2.csv", "stress/x2.log", "stress/x2_episodes.csv"} <= names
        episodes = archive.extractfile("stress/x2_episodes.csv").read().decode()
    rows = list(csv.DictReader(io.StringIO(episodes)))
    assert {row["terrain_type"] for row in rows} == {"random_uniform", "slopes", "waves"}
    assert {row["method"] for row in rows} == {"cpg"}
