"""play.py's interactive viewer: Newton's ViewerGL in a window, with keyboard velocity commands (teleop).

Keys (I to O as in Newton's own robot examples, since W/A/S/D, the arrows and Q/E move ViewerGL's
camera; space pauses and "." steps once while paused, H hides the panel, ESC closes):

    I / K   forward speed up / down          J / L   lateral speed left / right
    U / O   yaw rate left / right            P       back to the middle of the command ranges
    C       camera: follow the robot / free  R       reset every robot (the summary starts over)
    G       next gait of the CPG (tripod, tetrapod, ripple, wave, then tripod again), every robot

A held key moves its command across the task's whole range (``cfg.commands``) in ``ramp_s`` seconds;
the command stays when the key is let go and never leaves the range. Every robot gets it (through
``env.set_commands``, so the policy sees it in its observation on the next step). The panel shows the
commands, their ranges and the followed robot's measured speeds (with imgui-bundle installed, which
ViewerGL's panels need); every change is also printed.

The window draws up to ``max_robots`` robots (the followed one and its nearest neighbours) from a CPU
copy of the model whose body poses are copied from ``env.body_poses()`` each frame, so it works the
same whether the simulation runs on the CPU or on CUDA. Nothing here imports pyglet or opens a
window until :class:`InteractiveViewer` is built; :func:`viewer_unavailable_reason` only looks.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import torch

from hexwarp.tools.rollout import Policy, policy_step, start_observers

if TYPE_CHECKING:
    from hexwarp.envs.config import CommandCfg
    from hexwarp.envs.hexapod_env import HexapodEnv

AXES = ("lin_vel_x", "lin_vel_y", "ang_vel_yaw")  # the command's components, in env.commands' order
TELEOP_KEYS: dict[str, tuple[int, float]] = {  # key -> (command axis, direction)
    "i": (0, +1.0), "k": (0, -1.0), "j": (1, +1.0), "l": (1, -1.0), "u": (2, +1.0), "o": (2, -1.0)}
CENTRE_KEY, CAMERA_KEY, RESET_KEY, GAIT_KEY = "p", "c", "r", "g"
KEY_HELP = ("I/K forward, J/L lateral, U/O yaw rate, P centre, C camera, R reset, G next gait; "
            "WASD/arrows/QE move the free camera, space pauses, ESC closes")


@dataclasses.dataclass(frozen=True)
class TeleopCfg:
    """The command ranges the keys move in (the task's ``cfg.commands``) and how fast a held key moves."""

    low: tuple[float, float, float]
    high: tuple[float, float, float]
    ramp_s: float = 1.0  # seconds a held key takes to cross its whole range

    def __post_init__(self) -> None:
        for name in ("low", "high"):
            value = getattr(self, name)
            if len(value) != 3 or not all(math.isfinite(v) for v in value):
                raise ValueError(f"teleop.{name} = {value!r}: must be 3 finite numbers ({', '.join(AXES)})")
        for axis, lo, hi in zip(AXES, self.low, self.high, strict=True):
            if lo > hi:
                raise ValueError(f"teleop range {axis} = ({lo}, {hi}): the low end must not exceed the high end")
        if not (math.isfinite(self.ramp_s) and self.ramp_s > 0):
            raise ValueError(f"teleop.ramp_s = {self.ramp_s!r}: must be a number of seconds > 0")

    @classmethod
    def from_commands(cls, commands: CommandCfg, ramp_s: float = 1.0) -> TeleopCfg:
        ranges = [getattr(commands, axis) for axis in AXES]
        return cls(low=tuple(float(r[0]) for r in ranges), high=tuple(float(r[1]) for r in ranges), ramp_s=ramp_s)

    @property
    def centre(self) -> tuple[float, float, float]:
        return tuple(0.5 * (lo + hi) for lo, hi in zip(self.low, self.high, strict=True))


class Teleop:
    """Keys held -> velocity command, inside the ranges. Pure Python: no window, no GL (testable headless)."""

    def __init__(self, cfg: TeleopCfg) -> None:
        self.cfg = cfg
        self.command = list(cfg.centre)  # starts in the middle of each range

    def update(self, keys_down: Iterable[str], dt: float) -> tuple[float, float, float]:
        """Move the command by the held teleop keys over ``dt`` seconds (other keys are ignored); returns it."""
        if dt < 0:
            raise ValueError(f"teleop update dt = {dt}: must be >= 0 s")
        direction = [0.0, 0.0, 0.0]
        for key in keys_down:
            if key in TELEOP_KEYS:
                axis, sign = TELEOP_KEYS[key]
                direction[axis] += sign
        for axis, (lo, hi) in enumerate(zip(self.cfg.low, self.cfg.high, strict=True)):
            rate = (hi - lo) / self.cfg.ramp_s
            self.command[axis] = min(hi, max(lo, self.command[axis] + direction[axis] * rate * dt))
        return self.value

    def centre(self) -> tuple[float, float, float]:
        self.command = list(self.cfg.centre)
        return self.value

    @property
    def value(self) -> tuple[float, float, float]:
        return tuple(self.command)

    def describe(self) -> str:
        vx, vy, wz = self.command
        (lx, ly, lw), (hx, hy, hw) = self.cfg.low, self.cfg.high
        return (f"command vx {vx:+.2f} m/s [{lx:g}, {hx:g}]  vy {vy:+.2f} m/s [{ly:g}, {hy:g}]  "
                f"yaw rate {wz:+.2f} rad/s [{lw:g}, {hw:g}]")


class GaitCycle:
    """The G key's gaits: every named gait of ``GAIT_PHASES`` in its order, from the one the env starts in."""

    def __init__(self, env: HexapodEnv) -> None:
        from hexwarp.envs.config import GAIT_PHASES

        self.env, self.names = env, tuple(GAIT_PHASES)
        self.name = env.cfg.cpg.gait if env.cfg.cpg.phases == GAIT_PHASES[env.cfg.cpg.gait] else "own table"

    def next(self) -> str:
        """Switch every robot to the next gait; returns the line to print."""
        if not self.env.action_term.uses_cpg:
            return f"[hexwarp] gait: action.mode {self.env.cfg.action.mode!r} runs no CPG, G changes nothing"
        k = self.names.index(self.name) + 1 if self.name in self.names else 0
        self.name = self.names[k % len(self.names)]
        self.env.set_gait(self.name)
        t = self.env.cfg.cpg.gait_transition_s
        return f"[hexwarp] gait: {self.name} (" + (f"blended over {t:g} s)" if t > 0 else "switched at once)")


def viewer_unavailable_reason(headless: bool = False, video: bool = False,
                              environ: dict[str, str] | None = None, platform: str | None = None,
                              stdin_isatty: bool | None = None) -> str | None:
    """Why play must stay headless, or None when a window can open. Only looks (imports nothing).

    A run with no one at the keyboard (stdin not a terminal: a script, a job, a test) stays headless
    too, so that it never blocks on a window.
    """
    environ = os.environ if environ is None else environ
    platform = sys.platform if platform is None else platform
    if headless:
        return "--headless"
    if video:
        return "--video films the rollout headless"
    if platform.startswith("linux") and not (environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY")):
        return "no display (DISPLAY and WAYLAND_DISPLAY are not set)"
    if environ.get("PYGLET_HEADLESS", "").lower() in ("1", "true", "yes"):
        return "PYGLET_HEADLESS is set"
    if not (sys.stdin.isatty() if stdin_isatty is None else stdin_isatty):
        return "stdin is not a terminal (no one at the keyboard)"
    if importlib.util.find_spec("pyglet") is None:
        return "pyglet is not installed (pip install -e '.[video]')"
    return None


def _nearest_envs(env: HexapodEnv, center: int, k: int) -> list[int]:
    xy = env.signals().base_pos[:, :2].detach().to("cpu")
    d = torch.linalg.vector_norm(xy - xy[center], dim=1)
    d[center] = -1.0
    return [int(i) for i in torch.argsort(d)[:k]]


class InteractiveViewer:
    """A ViewerGL window on ``env`` with teleop; :meth:`run` plays until the window closes."""

    def __init__(self, env: HexapodEnv, *, follow_env: int = 0, max_robots: int = 9,
                 size: tuple[int, int] = (1280, 720), ramp_s: float = 1.0, fps: float = 60.0,
                 print_fn: Callable[[str], None] = print) -> None:
        if not 0 <= follow_env < env.num_envs:
            raise ValueError(f"follow_env {follow_env}: there are {env.num_envs} envs (0..{env.num_envs - 1})")
        import newton.viewer
        import warp as wp

        from hexwarp.envs.sim import build_world_model

        self.env, self.print = env, print_fn
        self.teleop = Teleop(TeleopCfg.from_commands(env.cfg.commands, ramp_s=ramp_s))
        self.gaits = GaitCycle(env)
        self.env_ids = _nearest_envs(env, follow_env, min(max_robots, env.num_envs))
        self.every = max(1, int(round(1.0 / (fps * env.policy_dt))))  # policy steps per drawn frame
        cfg = dataclasses.replace(env.cfg, num_envs=len(self.env_ids))
        self.model = build_world_model(cfg, env.sim.spec, env.sim.terrain, len(self.env_ids), "cpu")
        self.state = self.model.state()
        self._sim_body_q = env.body_poses()
        self._render_body_q = wp.to_torch(self.state.body_q).view(len(self.env_ids), self._sim_body_q.shape[1], 7)
        self._ids = torch.as_tensor(self.env_ids, device=self._sim_body_q.device)
        with wp.ScopedDevice("cpu"):
            self.viewer = newton.viewer.ViewerGL(width=size[0], height=size[1])
            self.viewer.set_model(self.model)
            self.viewer.set_world_offsets((0.0, 0.0, 0.0))  # robots where the sim has them
        self.viewer.register_ui_callback(self._panel, position="side")
        self.follow = True
        self._target: np.ndarray | None = None
        self._heading = 0.0
        self._measured = (0.0, 0.0, 0.0)
        self.print(f"[hexwarp] viewer: {KEY_HELP}")
        self.print(f"[hexwarp] {self.teleop.describe()}")

    # ------------------------------------------------------------------ display
    def _panel(self, ui: Any) -> None:
        vx, vy, wz = self._measured
        ui.text(self.teleop.describe().replace("  ", "\n"))
        ui.text(f"gait {self.gaits.name}")
        ui.text(f"robot {self.env_ids[0]} measured: vx {vx:+.2f} m/s  vy {vy:+.2f} m/s  yaw rate {wz:+.2f} rad/s")
        ui.text(KEY_HELP.replace("; ", "\n"))

    def _update_camera(self, base: np.ndarray) -> None:
        from hexwarp.kernels.signals import attitude

        pos, yaw = base[:3].astype(np.float64), float(attitude(torch.from_numpy(base[3:7]))[2])
        if self._target is None:
            self._target, self._heading = pos.copy(), yaw
        self._target = 0.8 * self._target + 0.2 * pos
        self._heading += 0.05 * math.atan2(math.sin(yaw - self._heading), math.cos(yaw - self._heading))
        a = self._heading + math.pi + math.radians(35.0)  # behind the robot, to one side
        look = self._target + np.array([0.0, 0.0, -0.05])
        eye = look + np.array([3.2 * math.cos(a), 3.2 * math.sin(a), 1.5])
        d = look - eye
        import warp as wp

        self.viewer.set_camera(wp.vec3(*map(float, eye)), pitch=math.degrees(math.asin(d[2] / np.linalg.norm(d))),
                               yaw=math.degrees(math.atan2(d[1], d[0])))

    def _draw(self, sim_time: float) -> None:
        import warp as wp

        q = self._sim_body_q.index_select(0, self._ids).to("cpu")
        self._render_body_q.copy_(q)
        if self.follow:
            self._update_camera(q[0, 0].numpy())
        with wp.ScopedDevice("cpu"):
            self.viewer.begin_frame(sim_time)
            self.viewer.log_state(self.state)
            self.viewer.end_frame()

    # ------------------------------------------------------------------ the loop
    def run(self, policy: Policy | None, steps: int | None = None, observers: Sequence[Any] = ()) -> int:
        """Play in real time until the window closes (or ``steps`` steps): :func:`teleop_rollout`."""
        return teleop_rollout(self.env, policy, self.viewer, self.teleop, steps=steps, observers=observers,
                              every=self.every, draw=self._frame, print_fn=self.print, gaits=self.gaits)

    def _frame(self, steps_done: int, pressed: set[str]) -> None:
        if CAMERA_KEY in pressed:
            self.follow = not self.follow
            self.print(f"[hexwarp] camera: {'follows the robot' if self.follow else 'free (WASD/arrows/QE)'}")
        s, i = self.env.signals(), self.env_ids[0]
        self._measured = tuple(float(v) for v in (s.base_lin_vel[i, 0], s.base_lin_vel[i, 1], s.base_ang_vel[i, 2]))
        self._draw(steps_done * self.env.policy_dt)

    def close(self) -> None:
        if getattr(self, "viewer", None) is not None:
            self.viewer.close()
            self.viewer = None


class Window(Protocol):
    """What the teleop loop needs of a window (ViewerGL has these; a test passes a scripted one)."""

    def is_running(self) -> bool: ...

    def is_key_down(self, key: str) -> bool: ...

    def should_step(self) -> bool: ...


def teleop_rollout(env: HexapodEnv, policy: Policy | None, window: Window, teleop: Teleop, *,
                   steps: int | None = None, observers: Sequence[Any] = (), every: int = 1,
                   draw: Callable[[int, set[str]], None] | None = None, real_time: bool = True,
                   print_fn: Callable[[str], None] = print, gaits: GaitCycle | None = None) -> int:
    """The viewer's loop, one frame per pass while ``window.is_running()``: read the keys, move the
    teleop command (P centres it, R resets every robot and restarts the observers, G switches every
    robot to the next gait of ``gaits``, by default a :class:`GaitCycle` of the env), and unless paused
    run ``every`` policy steps, each with the command set on every robot first (``env.set_commands``,
    so the policy's observation carries it even right after a reset drew another), then
    ``draw(steps_done, keys_pressed)``. The observers see each step as :func:`hexwarp.tools.rollout.rollout`'s
    do. ``real_time`` sleeps so a frame lasts ``every`` policy steps of simulated time (else each frame
    moves the command by that much time). Returns the number of steps run."""
    if every < 1:
        raise ValueError(f"every = {every}: must be >= 1 policy step per frame")
    done_steps, frame_s = 0, every * env.policy_dt
    keys = (*TELEOP_KEYS, CENTRE_KEY, CAMERA_KEY, RESET_KEY, GAIT_KEY)
    gaits = GaitCycle(env) if gaits is None else gaits
    prev_down: set[str] = set()
    printed, last_print = teleop.value, 0.0
    with torch.inference_mode():
        start_observers(env, observers)
        last = time.perf_counter()
        while window.is_running() and (steps is None or done_steps < steps):
            now = time.perf_counter()
            down = {k for k in keys if window.is_key_down(k)}
            pressed, prev_down = down - prev_down, down
            teleop.update(down, min(now - last, 0.1) if real_time else frame_s)
            last = now
            if CENTRE_KEY in pressed:
                teleop.centre()
            if RESET_KEY in pressed:  # the observers start over with the new episodes (no jump in their sums)
                env.reset()
                start_observers(env, observers)
                print_fn("[hexwarp] reset every robot; the summary starts over")
            if GAIT_KEY in pressed:
                print_fn(gaits.next())
            if teleop.value != printed and now - last_print > 0.25:
                printed, last_print = teleop.value, now
                print_fn(f"[hexwarp] {teleop.describe()}")
            if window.should_step():
                for _ in range(every if steps is None else min(every, steps - done_steps)):
                    obs = env.set_commands(torch.tensor(teleop.value))
                    policy_step(env, policy, obs, done_steps, observers)
                    done_steps += 1
            if draw is not None:
                draw(done_steps, pressed)
            spare = frame_s - (time.perf_counter() - now)
            if real_time and spare > 0:
                time.sleep(spare)  # the robots walk as fast as they would
    return done_steps
