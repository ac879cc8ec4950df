"""Methods of an evaluation: NAME=TASK[:RUN[:CKPT]] specs, checkpoint resolution, the policy to step with."""

from __future__ import annotations

from pathlib import Path

import pytest

from hexwarp.experiments.methods import EvalCliError, MethodSpec, parse_method_spec, resolve_checkpoint
from hexwarp.rl.policies import build_policy
from hexwarp.tasks import get_task


def test_parse_method_spec() -> None:
    assert parse_method_spec("cpg=hexapod_rough_cpg") == MethodSpec("cpg", "hexapod_rough_cpg", "-1", -1)
    spec = parse_method_spec("cpg_rl=hexapod_rough:*_seed2:300")
    assert spec == MethodSpec("cpg_rl", "hexapod_rough", "*_seed2", 300)
    for bad, message in (("hexapod_rough", "NAME=TASK"), ("x=nope", "unknown task 'nope'"),
                         ("x=hexapod_rough:run:last", "CKPT must be"), ("=hexapod_rough", "NAME=TASK"),
                         ("x=hexapod_rough:a:1:2", "NAME=TASK")):
        with pytest.raises(EvalCliError, match=message):
            parse_method_spec(bad)


def test_resolve_checkpoint_globs_and_newest(tmp_path: Path) -> None:
    for run, models in (("2026-01-01_00-00-00_seed1", (50, 100)), ("2026-01-02_00-00-00_seed1", (50,)),
                        ("2026-01-01_00-00-00_seed2", (100,))):
        folder = tmp_path / "hexapod_rough" / run
        folder.mkdir(parents=True)
        for it in models:
            (folder / f"model_{it}.pt").touch()
    newest_seed1 = resolve_checkpoint(parse_method_spec("a=hexapod_rough:*_seed1:-1"), tmp_path)
    assert newest_seed1.endswith("2026-01-02_00-00-00_seed1/model_50.pt")
    named = resolve_checkpoint(parse_method_spec("a=hexapod_rough:2026-01-01_00-00-00_seed1:-1"), tmp_path)
    assert named.endswith("model_100.pt")
    assert resolve_checkpoint(parse_method_spec("a=hexapod_rough:*_seed1:50"), tmp_path).endswith("seed1/model_50.pt")
    assert resolve_checkpoint(parse_method_spec("cpg=hexapod_rough_cpg"), tmp_path) is None
    with pytest.raises(EvalCliError, match="matches"):
        resolve_checkpoint(parse_method_spec("a=hexapod_rough:*_seed9"), tmp_path)
    with pytest.raises(EvalCliError, match="a: no run with a checkpoint under"):
        resolve_checkpoint(parse_method_spec("a=hexapod_rough_foot_rl"), tmp_path)
    with pytest.raises(EvalCliError, match="plain CPG; it takes no RUN/CKPT"):
        resolve_checkpoint(parse_method_spec("cpg=hexapod_rough_cpg:x:3"), tmp_path)


def test_a_trained_task_needs_exactly_one_policy_source() -> None:
    def policy(obs):  # never called here
        raise AssertionError

    trained, plain = get_task("hexapod_rough"), get_task("hexapod_rough_cpg")
    assert build_policy(plain, None, None, None) is None  # the plain CPG steps zeros
    assert build_policy(trained, None, policy, None) is policy
    assert build_policy(trained, "env", None, lambda task, env: (task.name, env)) == ("hexapod_rough", "env")
    with pytest.raises(ValueError, match="pass policy= or make_policy="):
        build_policy(trained, None, None, None)
    with pytest.raises(ValueError, match="not both"):
        build_policy(trained, None, policy, lambda task, env: policy)


def test_resolve_checkpoint_takes_a_path_to_a_run_folder(tmp_path: Path) -> None:
    """A run that train.py's --experiment_name put in another folder than its task's."""
    folder = tmp_path / "small_hexapod_flat" / "2026-01-01_00-00-00_seed1"
    folder.mkdir(parents=True)
    (folder / "model_20.pt").touch()
    found = resolve_checkpoint(parse_method_spec(f"a=hexapod_flat:{folder}:-1"), "elsewhere")
    assert found.endswith("small_hexapod_flat/2026-01-01_00-00-00_seed1/model_20.pt")
    by_glob = resolve_checkpoint(parse_method_spec(f"a=hexapod_flat:{tmp_path}/small_hexapod_flat/*_seed1"), "x")
    assert by_glob == found
