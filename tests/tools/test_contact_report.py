"""hexwarp.tools.contact_report: the contact recorder sees every step of the rollout, the foot is the robot
description's (sphere or capsule cap), and the CLI checks its input."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from hexwarp.envs.foot_contacts import quat_rotate_wxyz, select_foot_contacts
from hexwarp.tasks import make_env
from hexwarp.tools.contact_report import ContactRecorder, contact_statistics, main
from hexwarp.tools.rollout import rollout

torch.set_num_threads(1)


def test_standing_on_a_plane_sinks_little_and_nothing_is_thrown() -> None:
    env = make_env("hexapod_flat_foot_rl", device="cpu", num_envs=2)
    out = contact_statistics(env, lambda obs: torch.zeros(env.num_envs, env.num_actions), 15)
    assert out["world_steps"] == 2 * 15, "one speed per robot and step"
    assert out["foot_contacts"] > 0 and out["penetrating"] <= out["foot_contacts"]
    assert 0.0 <= out["penetration_max_mm"] < 10.0  # the nominal stance on the plane: millimetres at most
    assert out["tilted_share"] == 0.0 and out["downward_share"] == 0.0  # a plane's normals point up
    assert out["thrown_worlds"] == 0 and out["max_base_speed"] < 1.0
    assert out["energy_thrown_worlds"] == 0 and out["energy_gain_max_j_per_kg"] < 0.1  # settling gains nothing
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
    for argv, words in ((["--actions", "policy"], "--actions policy needs --checkpoint PATH"),
                        (["--checkpoint", str(path)], "read only with --actions policy"),
                        (["--actions", "policy", "--checkpoint", str(tmp_path / "nope.pt")], "nope.pt: no such file")):
        with pytest.raises(SystemExit):  # refused before any env is built
            main(["--task", "hexapod_flat_foot_rl", "--ground", "plane", "--steps", "1", *argv])
        assert words in capsys.readouterr().err


def test_foot_contacts_are_the_foot_links_contacts_at_the_foot_centre() -> None:
    """Synthetic contacts: geom 0 the ground, geom 1 a capsule on a foot link (body 3), geom 2 a femur (body 2)."""
    geom_type, geom_body = np.array([0, 3, 3]), np.array([-1, 3, 2])
    feet = np.array([3, 6, 9, 12, 15, 18])
    centre = np.zeros((2, 6, 3))
    centre[1, 0] = (1.0, 2.0, 0.012)  # robot 1, leg 0: foot centre one radius above the ground
    r = 0.012
    pair = np.array([[0, 1], [0, 1], [1, 0], [0, 2], [0, 1], [1, 2]])
    pos = np.array([[1.0, 2.0, -0.0005],     # the cap, 1 mm deep: the foot
                    [1.0, 2.098, 0.0],       # the same capsule's other end on the ground: the shank, not the foot
                    [1.005, 2.0, 0.0],       # the foot again, geoms in the other order
                    [1.0, 2.0, 0.0],         # a femur at the foot's place: not a foot link
                    [1.0, 2.0, 0.0],         # a foot link of robot 0, whose foot is elsewhere
                    [1.0, 2.0, 0.0]])        # no ground in the pair
    normal = np.array([[0, 0, 1.0], [0, 0, 1.0], [0, 0, -0.9], [0, 0, 1.0], [0, 0, 1.0], [0, 0, 1.0]])
    dist = np.array([-0.001, -0.002, 0.0005, -0.001, -0.001, -0.001])
    world = np.array([1, 1, 1, 1, 0, 1])
    out = select_foot_contacts(pair, pos, normal, dist, world, geom_type, geom_body, feet, centre, r)
    np.testing.assert_allclose(out["distance"], [-0.001, 0.0005], rtol=1e-6)
    np.testing.assert_allclose(out["normal_z"], [1.0, 0.9], rtol=1e-6)  # ground -> foot, whichever geom is first
    assert out["world"].tolist() == [1, 1] and out["leg"].tolist() == [0, 0]
    assert out["other_foot_link_contacts"] == 2  # the shank's far end and robot 0's off-foot contact


def test_quat_rotate_matches_the_rotation_matrix() -> None:
    rng = np.random.default_rng(0)
    q = rng.normal(size=(5, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    v = rng.normal(size=(5, 3))
    w, x, y, z = q.T
    rot = np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                    np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                    np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], 1)
    np.testing.assert_allclose(quat_rotate_wxyz(q, v), np.einsum("nij,nj->ni", rot, v), atol=1e-12)


@pytest.mark.parametrize("backend", ["mujoco_warp", "mujoco_c"])
def test_the_small_robots_capsule_feet_are_seen(backend: str) -> None:
    """robots/small_hexapod has no foot sphere: its feet are the shank capsules' lower caps (its description)."""
    env = make_env("hexapod_flat_foot_rl", device="cpu", num_envs=2,
                   env_overrides={"robot.urdf": "robots/small_hexapod.urdf", "sim.backend": backend})
    out = contact_statistics(env, lambda obs: torch.zeros(env.num_envs, env.num_actions), 10)
    assert out["foot_contacts"] == 6 * out["world_steps"], "standing: one contact at each of the six caps"
    assert out["other_foot_link_contacts"] == 0  # the shanks stand upright: nothing else of them touches
    assert out["penetrating"] > 0 and 0.0 < out["penetration_max_mm"] < 5.0
    assert out["tilted_share"] == 0.0 and out["downward_share"] == 0.0
