"""Headless MP4 video of hexapod rollouts (Newton's ViewerGL on software or hardware OpenGL).

* :class:`SceneRenderer` draws up to ``max_robots`` robots of an env with terrain, from a camera
  that follows one robot (or stays fixed). It renders a **separate CPU copy** of the model (same
  builder path as the sim, a few worlds) and copies those robots' ``body_q`` from the sim each frame,
  so it works the same whether the simulation runs on the CPU or on CUDA (no CUDA-OpenGL interop,
  no NVIDIA EGL driver needed).
* :class:`VideoRecorder` turns the frames of one rollout into an MP4 (imageio-ffmpeg, H.264) at a
  real-time frame rate, with an overlay of the followed robot's commanded and measured speed.
* :class:`TrainingVideo` records a short clip of the current policy every N training iterations into
  ``<run>/videos/iter_<it>.mp4`` on its own small CPU env; :func:`attach_training_video` hooks it
  into an rsl_rl runner (``train.py --video``).

Needs the ``video`` extra (``pip install -e .[video]``: pyglet, imageio, imageio-ffmpeg) and an
OpenGL driver reachable through EGL: on a display-less Debian/Ubuntu machine, Mesa's
(``apt-get install libegl1 libgl1 libgl1-mesa-dri``). ``PYGLET_HEADLESS=true`` is set here before
pyglet is first imported; import this module (or call :func:`ensure_headless`) before anything else
imports ``pyglet.window``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
from pathlib import Path

import numpy as np
import torch

from hexwarp.files import commit_temp_file, new_temp_file
from hexwarp.tools.rollout import Observer, Step, rollout

__all__ = [
    "DEFAULT_FPS",
    "SceneRenderer",
    "TrainingVideo",
    "VideoRecorder",
    "attach_training_video",
    "build_render_model",
    "ensure_headless",
    "record_rollout_video",
]

DEFAULT_FPS = 25.0
DEFAULT_SIZE = (640, 480)


def ensure_headless() -> None:
    """Make pyglet open no window (EGL pbuffer context). Must run before ``pyglet.window`` is imported."""
    os.environ.setdefault("PYGLET_HEADLESS", "true")
    if "pyglet" in sys.modules:
        import pyglet

        pyglet.options["headless"] = True


ensure_headless()


def _require_video_packages(mods: tuple[str, ...] = ("pyglet", "imageio", "imageio_ffmpeg")) -> None:
    missing = []
    for mod in mods:
        try:
            __import__(mod)
        except ImportError:
            missing.append(mod)
    if missing:
        raise ImportError(f"video needs {', '.join(missing)}: pip install -e '.[video]' "
                          "(and an EGL OpenGL driver, e.g. apt-get install libegl1 libgl1 libgl1-mesa-dri)")


# ----------------------------------------------------------------------------- the render model
def build_render_model(env_cfg, num_worlds: int, terrain=None, device: str = "cpu"):
    """A ``newton.Model`` of ``num_worlds`` hexapods on the env's ground, built by the sim's own builder.

    Uses the sim's own ``build_world_model``, so robot, terrain and shapes are exactly the
    simulation's. ``terrain``: the sim's ``TerrainMap`` (regenerated from ``env_cfg`` if None).
    """
    from hexwarp.envs.sim import build_world_model
    from hexwarp.robot.spec import DEFAULT_URDF, load_robot_spec
    from hexwarp.terrain import generate_terrain

    cfg = dataclasses.replace(env_cfg, num_envs=num_worlds)
    if terrain is None and cfg.terrain is not None:
        terrain = generate_terrain(cfg.terrain)
    return build_world_model(cfg, load_robot_spec(cfg.robot.urdf or DEFAULT_URDF), terrain, num_worlds, device)


def crop_terrain(tmap, center_xy, half_size: float):
    """The part of a TerrainMap within ``half_size`` m of ``center_xy`` (same heights, same world place).

    The full curriculum map has millions of vertices; a software-rasterised frame of it takes seconds.
    """
    if tmap is None:
        return None
    hs = tmap.horizontal_scale
    rows, cols = tmap.heights.shape
    c = int(round((center_xy[0] - tmap.origin_xy[0]) / hs))
    r = int(round((center_xy[1] - tmap.origin_xy[1]) / hs))
    n = max(2, int(math.ceil(half_size / hs)))
    c0, c1 = max(0, c - n), min(cols, c + n + 1)
    r0, r1 = max(0, r - n), min(rows, r + n + 1)
    if c1 - c0 < 2 or r1 - r0 < 2:  # robot off the map: keep a small patch at the nearest corner
        c0, r0 = min(max(0, c - n), cols - 2), min(max(0, r - n), rows - 2)
        c1, r1 = min(cols, c0 + 2 * n + 1), min(rows, r0 + 2 * n + 1)
    return dataclasses.replace(tmap, heights=np.ascontiguousarray(tmap.heights[r0:r1, c0:c1]),
                               origin_xy=(tmap.origin_xy[0] + c0 * hs, tmap.origin_xy[1] + r0 * hs))


def _nearest_envs(env, center: int, k: int) -> list[int]:
    xy = env.v.joint_q[:, :2].detach().to("cpu")
    d = torch.linalg.vector_norm(xy - xy[center], dim=1)
    d[center] = -1.0
    return [int(i) for i in torch.argsort(d)[:k]]


# ----------------------------------------------------------------------------- rendering
class SceneRenderer:
    """Draw up to ``max_robots`` robots of ``env`` (the followed one and its nearest neighbours).

    ``camera``: "follow" (behind and to the side of the followed robot, turning with its heading,
    smoothed) or "fixed" (where "follow" starts, then still).
    """

    def __init__(self, env, *, follow_env: int = 0, max_robots: int = 9, camera: str = "follow",
                 size: tuple[int, int] = DEFAULT_SIZE, distance: float = 3.2, height: float = 1.5,
                 azimuth_deg: float = 35.0, shadows: bool = True, terrain_half_size: float = 12.0,
                 terrain_color: tuple[float, float, float] = (0.42, 0.44, 0.40)) -> None:
        if camera not in ("follow", "fixed"):
            raise ValueError(f"camera must be 'follow' or 'fixed', got {camera!r}")
        _require_video_packages(("pyglet",))
        ensure_headless()
        import newton.viewer
        import warp as wp

        self.env, self.camera_mode = env, camera
        self.distance, self.height, self.azimuth = distance, height, math.radians(azimuth_deg)
        self.env_ids = _nearest_envs(env, follow_env, min(max_robots, env.num_envs))
        self.follow_env = follow_env
        terrain = env.sim.terrain
        if terrain is not None:
            center = env.v.joint_q[follow_env, :2].detach().to("cpu").tolist()
            terrain = crop_terrain(terrain, center, terrain_half_size)
        self.model = build_render_model(env.cfg, len(self.env_ids), terrain=terrain, device="cpu")
        if terrain is not None:  # a stone-grey ground, so slopes and steps show by their shading
            colors = self.model.shape_color.numpy()
            colors[np.asarray(self.model.shape_body.numpy()) < 0] = terrain_color
            self.model.shape_color.assign(colors)
        self.state = self.model.state()
        self._sim_body_q = env.body_poses()
        self._render_body_q = wp.to_torch(self.state.body_q).view(len(self.env_ids), self._sim_body_q.shape[1], 7)
        self._ids = torch.as_tensor(self.env_ids, device=self._sim_body_q.device)
        with wp.ScopedDevice("cpu"):
            self.viewer = newton.viewer.ViewerGL(width=size[0], height=size[1], headless=True)
            self.viewer.set_model(self.model)
            self.viewer.set_world_offsets((0.0, 0.0, 0.0))  # robots where the sim has them
            if hasattr(self.viewer, "renderer") and hasattr(self.viewer.renderer, "draw_shadows"):
                self.viewer.renderer.draw_shadows = shadows
        self._frame_buf = None
        self._target = None
        self._heading = None

    def _sync(self) -> np.ndarray:
        q = self._sim_body_q.index_select(0, self._ids).to("cpu")
        self._render_body_q.copy_(q)
        return q[0, 0].numpy()  # the followed robot's base pose (pos, quat xyzw)

    def _update_camera(self, base: np.ndarray) -> None:
        from hexwarp.kernels.signals import attitude

        pos = base[:3].astype(np.float64)
        yaw = float(attitude(torch.from_numpy(base[3:7]))[2])
        if self._target is None:
            self._target, self._heading = pos.copy(), yaw
        elif self.camera_mode == "follow":
            self._target = 0.6 * self._target + 0.4 * pos
            self._heading += 0.1 * math.atan2(math.sin(yaw - self._heading), math.cos(yaw - self._heading))
        else:
            return  # fixed: keep the first view
        look = self._target + np.array([0.0, 0.0, -0.05])
        a = self._heading + math.pi + self.azimuth  # behind the robot, rotated to the side
        eye = look + np.array([self.distance * math.cos(a), self.distance * math.sin(a), self.height])
        d = look - eye
        yaw_deg = math.degrees(math.atan2(d[1], d[0]))
        pitch_deg = math.degrees(math.asin(d[2] / np.linalg.norm(d)))
        import warp as wp

        self.viewer.set_camera(wp.vec3(*map(float, eye)), pitch=pitch_deg, yaw=yaw_deg)

    def render(self, sim_time: float = 0.0) -> np.ndarray:
        """The current scene as an (H, W, 3) uint8 RGB image (a copy)."""
        import warp as wp

        base = self._sync()
        self._update_camera(base)
        with wp.ScopedDevice("cpu"):
            self.viewer.begin_frame(sim_time)
            self.viewer.log_state(self.state)
            self.viewer.end_frame()
            self._frame_buf = self.viewer.get_frame(output=self._frame_buf)
        return self._frame_buf.numpy().copy()

    def close(self) -> None:
        if getattr(self, "viewer", None) is not None:
            self.viewer.close()
            self.viewer = None


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1
        return ImageFont.load_default()


def draw_overlay(frame: np.ndarray, lines: list[str]) -> np.ndarray:
    """Text lines in a dark box in the top-left corner."""
    from PIL import Image, ImageDraw

    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img, "RGBA")
    font = _font(max(12, frame.shape[0] // 34))
    pad, y = 6, 6
    boxes = [draw.textbbox((0, 0), line, font=font) for line in lines]
    w = max(b[2] - b[0] for b in boxes) + 2 * pad
    h = sum(b[3] - b[1] + 4 for b in boxes) + 2 * pad
    draw.rectangle([4, 4, 4 + w, 4 + h], fill=(0, 0, 0, 150))
    for line, b in zip(lines, boxes, strict=True):
        draw.text((4 + pad, y + pad - b[1]), line, font=font, fill=(255, 255, 255, 255))
        y += b[3] - b[1] + 4
    return np.asarray(img)


# ----------------------------------------------------------------------------- one clip
class VideoRecorder(Observer):
    """Write an MP4 of a rollout: a :func:`hexwarp.tools.rollout.rollout` observer, then :meth:`close`.

    Frames are taken every ``round(1 / (fps * policy_dt))`` policy steps, so the video plays in real
    time (25 fps at the default 200 Hz policy). ``seconds`` caps the clip length.
    """

    def __init__(self, env, path: str | os.PathLike, *, seconds: float | None = None, fps: float = DEFAULT_FPS,
                 renderer: SceneRenderer | None = None, title: str = "", overlay: bool = True,
                 **renderer_kwargs) -> None:
        _require_video_packages(("imageio", "imageio_ffmpeg"))
        import imageio.v2 as imageio

        self.env, self.title, self.overlay = env, title, overlay
        self.renderer = renderer or SceneRenderer(env, **renderer_kwargs)
        self._own_renderer = renderer is None
        self.every = max(1, int(round(1.0 / (fps * env.policy_dt))))
        self.fps = 1.0 / (self.every * env.policy_dt)
        self.max_frames = None if seconds is None else max(1, int(round(seconds * self.fps)))
        self.path = Path(path)
        self._partial = new_temp_file(self.path)  # renamed to self.path by close(): never a truncated MP4 there
        w, h = self.renderer.viewer.renderer._screen_width, self.renderer.viewer.renderer._screen_height
        self.size = (w, h)
        self._writer = imageio.get_writer(self._partial, format="FFMPEG", fps=self.fps, codec="libx264",
                                          pixelformat="yuv420p", quality=7, macro_block_size=8,
                                          ffmpeg_log_level="error")
        self.frames = 0
        self._steps = 0
        self._i = self.renderer.follow_env
        self._window: list[tuple[float, float]] = []
        self._sum = np.zeros(4)  # cmd vx, measured vx, cmd yaw rate, measured yaw rate
        self._n = 0

    @property
    def done(self) -> bool:
        return self.max_frames is not None and self.frames >= self.max_frames

    def observe(self, step: Step) -> None:
        """After each env.step: keep the overlay's speeds, and render a frame every ``every`` steps."""
        if self.done:
            return
        self._steps += 1
        env, i, s = self.env, self._i, step.signals
        vals = torch.stack([env.commands[i, 0], s.base_lin_vel[i, 0], env.commands[i, 2], s.base_ang_vel[i, 2]])
        self._window.append(vals)
        if self._steps % self.every:
            return
        window = torch.stack(self._window).to("cpu").numpy()  # one host copy per frame
        self._window.clear()
        self._sum += window.sum(axis=0)
        self._n += window.shape[0]
        frame = self.renderer.render(self._steps * env.policy_dt)
        if self.overlay:
            c_vx, m_vx, c_w, m_w = window.mean(axis=0)
            lines = [f"{self.title}  t = {self._steps * env.policy_dt:5.2f} s".strip(),
                     f"robot {i}: command   vx {c_vx:+.2f} m/s  yaw rate {c_w:+.2f} rad/s",
                     f"         measured  vx {m_vx:+.2f} m/s  yaw rate {m_w:+.2f} rad/s"]
            frame = draw_overlay(frame, lines)
        self._writer.append_data(frame)
        self.frames += 1

    @property
    def mean_speeds(self) -> tuple[float, float]:
        """(commanded, measured) forward speed of the followed robot over the recorded frames [m/s]."""
        if self._n == 0:
            return float("nan"), float("nan")
        return float(self._sum[0] / self._n), float(self._sum[1] / self._n)

    def close(self, speed_in_name: bool = False) -> Path:
        """Finish the file; with ``speed_in_name`` rename it to ``<stem>_cmd<v>_meas<v>.mp4``. Returns its path."""
        if self._writer is not None:
            if self.frames == 0:  # ffmpeg needs at least one frame
                self._writer.append_data(self.renderer.render(0.0))
                self.frames = 1
            self._writer.close()
            self._writer = None
        if self._own_renderer:
            self.renderer.close()
        if speed_in_name:
            cmd, meas = self.mean_speeds
            self.path = self.path.with_name(f"{self.path.stem}_cmd{cmd:.2f}ms_meas{meas:.2f}ms{self.path.suffix}")
        if self._partial is not None:
            commit_temp_file(self._partial, self.path)
            self._partial = None
        return self.path


def record_rollout_video(env, policy, path: str | os.PathLike, seconds: float, **kwargs) -> Path:
    """Roll ``policy`` (TensorDict obs → actions, or None for zeros) out on ``env`` and film it."""
    rec = VideoRecorder(env, path, seconds=seconds, **kwargs)
    rollout(env, policy, rec.max_frames * rec.every, [rec])
    return rec.close()


# ----------------------------------------------------------------------------- during training
class TrainingVideo:
    """Every ``interval`` iterations, film the current policy for ``seconds`` on a small CPU env.

    The env (``num_envs`` robots of the training task, same config) and the viewer are built at the
    first clip and reused; each clip starts from a fresh reset. Clips go to ``<log_dir>/videos/iter_<it>.mp4``.
    """

    def __init__(self, env_cfg, log_dir: str | os.PathLike, interval: int, *, seconds: float = 4.0,
                 num_envs: int = 4, camera: str = "follow", title: str = "") -> None:
        if interval < 1:
            raise ValueError("video interval must be >= 1 iteration")
        self.env_cfg = dataclasses.replace(env_cfg, num_envs=num_envs)
        self.folder = Path(log_dir) / "videos"
        self.interval, self.seconds, self.camera, self.title = int(interval), float(seconds), camera, title
        self.env = None
        self.renderer = None
        self.written: list[Path] = []

    def _setup(self) -> None:
        from hexwarp.envs.hexapod_env import HexapodEnv

        self.env = HexapodEnv(self.env_cfg, device="cpu")
        self.renderer = SceneRenderer(self.env, camera=self.camera, max_robots=self.env_cfg.num_envs, shadows=False)

    def maybe_record(self, runner, it: int) -> Path | None:
        if it % self.interval:
            return None
        return self.record(runner, it)

    @torch.inference_mode()
    def record(self, runner, it: int) -> Path:
        if self.env is None:
            self._setup()
        env = self.env
        env.reset()  # each clip from a fresh start
        actor, dev = runner.alg.get_policy(), runner.device
        policy = lambda obs: actor(obs.to(dev))  # noqa: E731 - deterministic (mean) actions
        path = record_rollout_video(env, policy, self.folder / f"iter_{it:05d}.mp4", self.seconds,
                                    renderer=self.renderer, title=f"{self.title} iteration {it}".strip())
        self.written.append(path)
        return path

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None


def attach_training_video(runner, env_cfg, log_dir: str | os.PathLike, interval: int, *, seconds: float = 4.0,
                          num_envs: int = 4, camera: str = "follow", title: str = "") -> TrainingVideo:
    """Record a clip after every ``interval``-th iteration of ``runner.learn`` (iteration 0 included).

    rsl_rl's ``learn`` loop has no callback, so this wraps the runner's ``logger.log``, which the loop
    calls once per iteration after the policy update. A failing clip is reported and training goes on.
    """
    video = TrainingVideo(env_cfg, log_dir, interval, seconds=seconds, num_envs=num_envs, camera=camera, title=title)
    log = runner.logger.log

    def log_and_film(*args, **kwargs):
        out = log(*args, **kwargs)
        it = kwargs.get("it", args[0] if args else None)
        if runner.logger.log_dir:  # the folder the run got (train.py claims it at the first log)
            video.folder = Path(runner.logger.log_dir) / "videos"
        if it is not None and it % video.interval == 0:
            try:
                path = video.record(runner, int(it))
                print(f"[hexwarp] video of iteration {it}: {path}")
            except Exception as e:  # a video must never stop a training run
                print(f"[hexwarp] video of iteration {it} failed: {type(e).__name__}: {e}")
        return out

    runner.logger.log = log_and_film
    runner.training_video = video
    return video
