"""Headless video: ~10 frames of a tiny flat scene to MP4 through Newton's ViewerGL (EGL, Mesa on CI).

No skip: CI must have pyglet, imageio, imageio-ffmpeg (the [video] extra) and an EGL OpenGL driver
(Debian: libegl1 libgl1 libgl1-mesa-dri).
"""

from __future__ import annotations

import dataclasses

import imageio.v2 as imageio
import numpy as np
import pytest
import warp as wp

from hexwarp.tools.rollout import rollout
from hexwarp.tools.video import VideoRecorder, attach_training_video, build_render_model, record_rollout_video

SIZE = (320, 240)


@pytest.fixture(scope="module")
def env():
    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.tasks import resolve_task

    return HexapodEnv(resolve_task("hexapod_flat_cpg", num_envs=2).env, device="cpu")


def _frames(path):
    reader = imageio.get_reader(str(path))
    try:
        return [np.asarray(f) for f in reader]
    finally:
        reader.close()


def test_render_model_matches_the_sim(env):
    """The CPU render copy is the sim's scene: same bodies and shapes per world, same ground."""
    model = build_render_model(env.cfg, 1, terrain=env.sim.terrain, device="cpu")
    sim = env.sim.model
    assert model.device == wp.get_device("cpu")
    assert model.body_count == sim.body_count // env.num_envs
    robot_shapes = int((sim.shape_body.numpy() >= 0).sum()) // env.num_envs
    assert int((model.shape_body.numpy() >= 0).sum()) == robot_shapes
    assert int((model.shape_body.numpy() < 0).sum()) == int((sim.shape_body.numpy() < 0).sum())  # ground


def test_ten_frames_to_mp4(env, tmp_path):
    rec = VideoRecorder(env, tmp_path / "clip.mp4", seconds=10 / 25, fps=25, size=SIZE, shadows=False,
                        title="test")
    assert rec.every == 8 and rec.max_frames == 10  # 200 Hz policy, 25 fps
    assert rollout(env, None, 1000, [rec]) == 80  # ends when the only observer, the video, is done
    # the render copy shows exactly the sim's bodies (copied from body_q each frame)
    sim_q = env.body_poses()[rec.renderer.env_ids]
    np.testing.assert_array_equal(rec.renderer._render_body_q.numpy(), sim_q.numpy())
    assert [p.name for p in tmp_path.iterdir() if not p.name.startswith(".tmp_")] == []  # nothing half-written
    path = rec.close(speed_in_name=True)
    assert path.exists() and path.name.startswith("clip_cmd") and path.stat().st_size > 2000
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # the finished clip, renamed into place
    frames = _frames(path)
    assert len(frames) == 10
    assert frames[0].shape == (SIZE[1], SIZE[0], 3)
    for f in (frames[0], frames[-1]):
        assert f.std() > 10.0, "frame looks blank"
    # the robots (blue-ish bodies, coloured legs) are in view, not just floor and sky
    assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).mean() > 1.0


def test_video_during_training(tmp_path):
    """attach_training_video films the current policy every N iterations into videos/iter_<it>.mp4."""
    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.rl.runner import HexwarpRunner
    from hexwarp.tasks import resolve_task

    task = resolve_task("hexapod_flat", num_envs=2)
    env = HexapodEnv(task.env, device="cpu")
    cfg = task.train.rsl_rl_dict()
    cfg.update(num_steps_per_env=4, save_interval=100)
    cfg["actor"]["hidden_dims"] = cfg["critic"]["hidden_dims"] = [16]
    runner = HexwarpRunner(env, cfg, log_dir=str(tmp_path), device="cpu")
    video = attach_training_video(runner, task.env, tmp_path, interval=2, seconds=0.2, num_envs=2)
    video_env_cfg = video.env_cfg
    assert video_env_cfg.num_envs == 2
    runner.learn(num_learning_iterations=3)
    written = sorted(p.name for p in (tmp_path / "videos").glob("*.mp4"))
    assert written == ["iter_00000.mp4", "iter_00002.mp4"]
    assert len(_frames(tmp_path / "videos" / "iter_00002.mp4")) == 5
    video.close()


def test_record_rollout_video_plain_cpg(tmp_path):
    """The convenience wrapper on a fresh env with the fixed camera."""
    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.tasks import resolve_task

    task = resolve_task("hexapod_flat_cpg", num_envs=2)
    env = HexapodEnv(dataclasses.replace(task.env, seed=3), device="cpu")
    path = record_rollout_video(env, None, tmp_path / "fixed.mp4", seconds=0.12, camera="fixed", size=SIZE,
                                shadows=False)
    assert len(_frames(path)) == 3
