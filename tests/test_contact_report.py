"""hexwarp.contact_report: the contact recorder sees every step of the rollout, and the CLI checks its input."""

from __future__ import annotations

import json

import pytest
import torch

from hexwarp.contact_report import ContactRecorder, contact_statistics, main
from hexwarp.rollout import rollout
from hexwarp.tasks import make_env

torch.set_num_threads(1)


def test_standing_on_a_plane_sinks_little_and_nothing_is_thrown() -> None:
    env = make_env("hexapod_flat_foot_rl", device="cpu", num_envs=2)
    out = contact_statistics(env, lambda obs: torch.zeros(env.num_envs, env.num_actions), 15)
    assert out["world_steps"] == 2 * 15, "one speed per robot and step"
    assert out["foot_contacts"] > 0 and out["penetrating"] <= out["foot_contacts"]
    assert 0.0 <= out["penetration_max_mm"] < 10.0  # the nominal stance on the plane: millimetres at most
    assert out["tilted_share"] == 0.0 and out["downward_share"] == 0.0  # a plane's normals point up
    assert out["thrown_worlds"] == 0 and out["max_base_speed"] < 1.0
    with pytest.raises(RuntimeError, match="saw no step"):
        recorder = ContactRecorder()
        rollout(env, None, 0, [recorder])
        recorder.summary()


def test_cli_writes_its_json_and_rejects_bad_input(tmp_path, capsys) -> None:
    path = tmp_path / "contacts.json"
    result = main(["--task", "hexapod_flat_foot_rl", "--ground", "plane", "--num_envs", "2", "--steps", "5",
                   "--out", str(path)])
    assert json.loads(path.read_text()) == json.loads(json.dumps(result)) and result["world_steps"] == 10
    with pytest.raises(SystemExit):
        main(["--task", "hexapod_flat_foot_rl", "--ground", "flat_hfield", "--steps", "1"])  # no map to flatten
    assert "needs a task with a terrain map" in capsys.readouterr().err
