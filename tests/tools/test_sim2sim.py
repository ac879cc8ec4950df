"""sim.backend = "mujoco_c" and `hexwarp sim2sim` (CPU, 1-4 robots, 1 s at most).

Tolerance of the agreement tests, measured (CPU, plain CPG, 8 robots x 2 s, 1 kHz, default contacts):
the largest per-robot difference of the mean forward speed between MuJoCo C and MuJoCo-Warp was
2e-5 m/s on the ground plane and, on the rough heightfield map (whose collider is a separate
implementation in each engine), 2.8e-3 m/s with MuJoCo's prisms in both and 3.0e-3 m/s with MuJoCo-Warp on
its default direct contacts, at a speed of 0.92-0.98 m/s. The tests allow 0.02 m/s: 2 % of the gait's speed,
several times the heightfield's measured gap, and below the 0.05 m/s spread between robots, so a layout or
contact mismatch (robots colliding, a wrong spawn, a lost foot contact) still fails.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from hexwarp.envs.config import SimCfg
from hexwarp.envs.hexapod_env import HexapodEnv
from hexwarp.tasks import resolve_task
from hexwarp.tools.sim2sim import METRICS, PROG, engine_overrides, main, rollout

SPEED_TOLERANCE = 0.02  # m/s, see the module docstring
SMALL_MAP = {"terrain.num_levels": 2, "terrain.num_cols": 3, "terrain.border_size": 1.0}
ROUGH_POLICY = str(Path(__file__).resolve().parents[2] / "policies/hexapod_rough/2026-12-16_05-39-57_seed1/model_1499.pt")


def _env(task: str, backend: str, num_envs: int, **overrides) -> HexapodEnv:
    """One engine as sim2sim runs it by default: MuJoCo-Warp on the task's own heightfield contacts (direct),
    MuJoCo C on its prisms, the only ones it has."""
    cfg = resolve_task(task, num_envs=num_envs, env_overrides=engine_overrides(overrides, prism=False)[backend]).env
    return HexapodEnv(cfg, device="cpu")


def test_backend_is_validated():
    with pytest.raises(ValueError, match=r"sim.backend = 'mujoco_cc': must be one of \('mujoco_warp', 'mujoco_c'\)"):
        SimCfg(backend="mujoco_cc")
    cfg = resolve_task("hexapod_flat_cpg", num_envs=1, env_overrides={"sim.backend": "mujoco_c"}).env
    with pytest.raises(ValueError, match="runs MuJoCo's C library on the CPU, got device 'cuda:0'"):
        HexapodEnv(cfg, device="cuda:0")


@pytest.mark.parametrize("argv, message", [
    (["--task", "hexapod_rough"], "runs a trained policy: pass --checkpoint"),
    (["--task", "hexapod_flat_cpg", "--checkpoint", ROUGH_POLICY], "takes no --checkpoint"),
    (["--task", "hexapod_flat_cpg", "--env", "sim.backend=mujoco_c"], "sets sim.backend itself"),
    (["--task", "hexapod_flat", "--checkpoint", "no/such/model_1.pt"], "no such file"),
    (["--task", "hexapod_flat_cpg", "--steps", "0"], "argument --steps: expected an integer >= 1, got 0"),
    (["--task", "hexapod_rough_cpg", "--prism", "--env", "sim.contact.heightfield_contacts=direct"],
     "--prism runs MuJoCo-Warp on prism contacts, but --env sim.contact.heightfield_contacts='direct'"),
    (["--task", "hexapod_flatt"], "unknown task 'hexapod_flatt'"),
    (["--task", "hexapod_flat_cpg", "--out", str(Path(__file__)) + "/x.json"], "is a file, not a folder"),
])
def test_cli_errors_are_early_one_line_and_exit_2(argv, message, monkeypatch, capsys):
    """As every hexwarp command: ``PROG: error: ...`` and exit status 2 (argparse's), before an env is built."""
    from hexwarp.cli import run_main

    monkeypatch.setattr(HexapodEnv, "__init__", lambda *a, **k: pytest.fail("an env was built"))
    with pytest.raises(SystemExit) as stop:
        run_main(lambda: main(argv), prog=PROG)
    lines = capsys.readouterr().err.strip().splitlines()
    assert stop.value.code == 2 and lines[-1].startswith(f"{PROG}: error: ") and message in lines[-1], lines
    assert len(lines) == 1 or lines[0].startswith("usage: ")  # argparse's own errors come with the usage


def test_one_world_layout_and_robots_pass_through_each_other():
    """N robots are N articulations of one MuJoCo world, laid out as the env's per-world views assume,
    and in separate collision groups: two robots spawned 1 cm apart walk exactly as if alone."""
    same = {"env_spacing": 0.01, "commands.random_heading": False, "cpg.random_initial_phase": False,
            "commands.lin_vel_x": (0.9, 0.9), "commands.ang_vel_yaw": (0.0, 0.0)}
    env = _env("hexapod_flat_cpg", "mujoco_c", 2, **same)
    model, mj = env.sim.model, env.sim.solver.mj_model
    assert (model.world_count, model.articulation_count, model.body_count) == (1, 2, 38)
    assert (mj.nq, mj.nv) == (50, 48)
    start = env.read_state()["base_pos"].clone()
    assert torch.allclose(start[1, :2] - start[0, :2], torch.tensor([0.0, 0.01]), atol=1e-6)
    for _ in range(100):
        env.step(torch.zeros(2, env.num_actions))
    # MuJoCo's own state and the env's views agree robot by robot (joint angles and rates)
    qpos = torch.as_tensor(env.sim.solver.mj_data.qpos.reshape(2, 25)[:, 7:], dtype=torch.float32)
    qvel = torch.as_tensor(env.sim.solver.mj_data.qvel.reshape(2, 24)[:, 6:], dtype=torch.float32)
    assert torch.allclose(qpos, env.sim.views.joint_q[:, 7:], atol=1e-5)
    assert torch.allclose(qvel, env.sim.views.joint_qd[:, 6:], atol=1e-4)
    moved = env.read_state()["base_pos"] - start
    assert moved[0, 0] > 0.3  # walked forward
    assert torch.allclose(moved[0], moved[1], atol=1e-5)  # and the overlapping twin did not touch it


def test_plain_cpg_upright_and_same_speed_on_the_plane():
    results = {b: rollout(_env("hexapod_flat_cpg", b, 4), None, 200) for b in ("mujoco_warp", "mujoco_c")}
    for r in results.values():
        assert r["falls"].sum() == 0 and r["thrown_steps"].sum() == 0
        assert r["energy_thrown_steps"].sum() == 0  # the energy audit reads either backend's bodies
        assert (r["forward_speed"] > 0.7).all()
    gap = np.abs(results["mujoco_c"]["forward_speed"] - results["mujoco_warp"]["forward_speed"])
    assert gap.max() < SPEED_TOLERANCE


def test_rough_map_spawns_each_robot_at_its_origin_once_and_agrees():
    """The default comparison on a heightfield: MuJoCo-Warp's direct contacts against MuJoCo C's prisms."""
    envs = {b: _env("hexapod_rough_cpg", b, 4, **SMALL_MAP) for b in ("mujoco_warp", "mujoco_c")}
    assert {b: e.sim.heightfield_contacts for b, e in envs.items()} == {"mujoco_warp": "direct", "mujoco_c": "prism"}
    spawn = {b: e.read_state()["base_pos"].clone() for b, e in envs.items()}
    assert torch.equal(spawn["mujoco_c"], spawn["mujoco_warp"])
    body_base = envs["mujoco_c"].body_poses()[:, 0, :3]
    assert torch.allclose(body_base, spawn["mujoco_c"], atol=1e-6)  # the world pose is not offset again
    assert torch.cdist(spawn["mujoco_c"][:, :2], spawn["mujoco_c"][:, :2]).fill_diagonal_(1.0).min() > 0.05
    results = {b: rollout(e, None, 200) for b, e in envs.items()}
    for r in results.values():
        assert r["falls"].sum() == 0 and r["thrown_steps"].sum() == 0
    gap = np.abs(results["mujoco_c"]["forward_speed"] - results["mujoco_warp"]["forward_speed"])
    assert gap.max() < SPEED_TOLERANCE


def _check_report(report: dict, printed: str, num_envs: int) -> None:
    rows = {r["metric"]: r for r in report["rows"]}
    assert list(rows) == [m.key for m in METRICS]
    for m in METRICS:
        assert m.label in printed
        r = rows[m.key]
        assert np.isfinite([r["mujoco_warp"], r["mujoco_c"], r["difference"]]).all()
        assert r["difference"] == pytest.approx(r["mujoco_c"] - r["mujoco_warp"], abs=1e-9)
    for backend in ("mujoco_warp", "mujoco_c"):
        assert len(report["per_robot"][backend]["forward_speed"]) == num_envs
    assert len(report["end_gap_m"]) == num_envs and "the paired robots" in printed


def test_cli_flat_cpg(tmp_path, capsys):
    out = tmp_path / "s2s.json"
    report = main(["--task", "hexapod_flat_cpg", "--num_envs", "2", "--steps", "20", "--out", str(out)])
    _check_report(report, capsys.readouterr().out, 2)
    assert json.loads(out.read_text())["rows"] == report["rows"]


def test_cli_rough_task_with_a_kept_policy(capsys):
    argv = ["--task", "hexapod_rough", "--checkpoint", ROUGH_POLICY, "--num_envs", "2", "--steps", "10"]
    for key, value in SMALL_MAP.items():
        argv += ["--env", f"{key}={value}"]
    report = main(argv)
    printed = capsys.readouterr().out
    _check_report(report, printed, 2)
    assert report["setup"]["checkpoint"] == ROUGH_POLICY
    assert report["setup"]["heightfield_contacts"] == {"mujoco_warp": "direct", "mujoco_c": "prism"}
    assert "heightfield contacts mujoco_warp direct, mujoco_c prism" in printed


def test_cli_prism_option_gives_both_engines_prisms(tmp_path, capsys):
    argv = ["--task", "hexapod_rough_cpg", "--num_envs", "1", "--steps", "5", "--prism",
            "--out", str(tmp_path / "s.json")]
    for key, value in SMALL_MAP.items():
        argv += ["--env", f"{key}={value}"]
    report = main(argv)
    _check_report(report, capsys.readouterr().out, 1)
    recorded = json.loads((tmp_path / "s.json").read_text())["setup"]
    assert recorded["heightfield_contacts"] == {"mujoco_warp": "prism", "mujoco_c": "prism"}
    assert recorded["env_overrides"] == SMALL_MAP  # the command's own, not the engines' settings
