"""play.py's interactive viewer, without a window: the teleop mapping (keys -> command, inside the task's
ranges), the choice of the headless path (which imports no GL), and env.set_commands reaching the policy."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from hexwarp.envs.config import GAIT_PHASES
from hexwarp.tasks import TASKS, make_env
from hexwarp.tools.viewer import Teleop, TeleopCfg, teleop_rollout, viewer_unavailable_reason

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[2]
CFG = TeleopCfg(low=(0.8, 0.0, -0.1), high=(1.0, 0.0, 0.1), ramp_s=1.0)  # the paper's command ranges


def test_held_keys_ramp_the_command_and_it_stays_inside_the_ranges() -> None:
    t = Teleop(CFG)
    assert t.value == pytest.approx((0.9, 0.0, 0.0))  # starts in the middle of each range
    assert t.update({"i"}, 0.25) == pytest.approx((0.95, 0.0, 0.0))  # 0.2 m/s of range per second
    assert t.update(set(), 0.5) == pytest.approx((0.95, 0.0, 0.0))  # let go: the command stays
    assert t.update({"i"}, 10.0)[0] == pytest.approx(1.0)  # clamped at the top of the range
    assert t.update({"k"}, 10.0)[0] == pytest.approx(0.8)  # and at the bottom
    assert t.update({"u"}, 0.5)[2] == pytest.approx(0.0 + 0.1)  # yaw: 0.2 rad/s of range per second, clamped
    assert t.update({"o"}, 0.25)[2] == pytest.approx(0.05)
    assert t.update({"j", "l"}, 1.0)[1] == 0.0  # a range of one value: the lateral keys cannot move it
    assert t.update({"i", "k", "w", "up", "q"}, 1.0) == pytest.approx((0.8, 0.0, 0.05))  # opposite keys cancel;
    # W/arrows/Q are the camera's
    assert t.centre() == pytest.approx((0.9, 0.0, 0.0))
    wide = Teleop(TeleopCfg(low=(-1.0, -0.5, -1.0), high=(1.0, 0.5, 1.0), ramp_s=2.0))
    assert wide.update({"i", "j", "o"}, 0.5) == pytest.approx((0.5, 0.25, -0.5))
    assert "vx +0.50 m/s [-1, 1]" in wide.describe()
    with pytest.raises(ValueError, match="dt = -1"):
        wide.update({"i"}, -1.0)


def test_the_ranges_come_from_the_task_and_bad_ones_are_refused() -> None:
    env_cfg = TASKS["hexapod_flat"].env  # the task's config, no env built
    cfg = TeleopCfg.from_commands(env_cfg.commands)
    assert (cfg.low[0], cfg.high[0]) == env_cfg.commands.lin_vel_x
    assert (cfg.low[2], cfg.high[2]) == env_cfg.commands.ang_vel_yaw
    with pytest.raises(ValueError, match=r"lin_vel_y = \(0.5, 0.1\)"):
        TeleopCfg(low=(0.0, 0.5, 0.0), high=(1.0, 0.1, 0.0))
    with pytest.raises(ValueError, match="ramp_s = 0"):
        TeleopCfg(low=(0.0, 0.0, 0.0), high=(1.0, 0.0, 0.0), ramp_s=0)


def test_headless_is_chosen_for_each_reason_and_the_viewer_only_with_a_display() -> None:
    display = {"DISPLAY": ":0"}
    assert viewer_unavailable_reason(headless=True, environ=display, stdin_isatty=True) == "--headless"
    assert "--video" in viewer_unavailable_reason(video=True, environ=display, stdin_isatty=True)
    assert "no display" in viewer_unavailable_reason(environ={}, platform="linux", stdin_isatty=True)
    assert "PYGLET_HEADLESS" in viewer_unavailable_reason(environ={**display, "PYGLET_HEADLESS": "true"},
                                                          platform="linux", stdin_isatty=True)
    assert "not a terminal" in viewer_unavailable_reason(environ=display, platform="linux", stdin_isatty=False)
    pytest.importorskip("pyglet")
    assert viewer_unavailable_reason(environ=display, platform="linux", stdin_isatty=True) is None
    wayland = {"WAYLAND_DISPLAY": "wayland-0"}
    assert viewer_unavailable_reason(environ=wayland, platform="linux", stdin_isatty=True) is None
    assert viewer_unavailable_reason(environ={}, platform="darwin", stdin_isatty=True) is None  # no DISPLAY needed


def test_play_without_a_display_stays_headless_says_why_and_imports_no_gl(tmp_path) -> None:
    code = ("import sys; from hexwarp.tools import play; "
            f"s = play.main(['--task', 'hexapod_flat_cpg', '--num_envs', '1', '--seconds', '0.05', '--device', 'cpu', "
            f"'--no_plots', '--out', {str(tmp_path)!r}]); "
            "assert s['steps'] > 0, s; print('pyglet imported:', 'pyglet' in sys.modules)")
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = [line for line in out.stdout.splitlines() if "no interactive viewer" in line]
    assert lines == ["[hexwarp] no interactive viewer: no display (DISPLAY and WAYLAND_DISPLAY are not set); "
                     "playing headless"] or sys.platform != "linux", out.stdout[-2000:]
    assert "pyglet imported: False" in out.stdout
    assert (tmp_path / "play_summary.json").exists()


def test_set_commands_is_what_the_policy_observes_until_a_reset() -> None:
    env = make_env("hexapod_flat", device="cpu", num_envs=3)
    before = env.get_observations()["policy"].clone()
    cmd = torch.tensor([0.55, -0.2, 0.3])
    obs = env.set_commands(cmd)["policy"]
    c = env.num_obs - 3  # the command is the last block of the observation
    assert torch.equal(obs[:, c:], cmd.expand(3, 3)) and torch.equal(env.get_observations()["policy"], obs)
    assert torch.equal(obs[:, :c], before[:, :c]), "nothing but the command changed"
    obs, *_ = env.step(torch.zeros(3, env.num_actions))
    assert torch.equal(obs["policy"][:, c:], cmd.expand(3, 3)), "it stays for the next steps"
    mask = torch.tensor([True, False, True])
    env.set_commands(torch.tensor([[0.1, 0.0, 0.0], [9.0, 9.0, 9.0], [0.2, 0.0, 0.0]]), mask=mask)
    assert env.commands[:, 0].tolist() == pytest.approx([0.1, 0.55, 0.2])  # the unmasked world keeps its own
    for bad, match in ((torch.zeros(2), r"shape \(3,\) or \(3, 3\)"), (torch.tensor([float("nan"), 0, 0]), "finite")):
        with pytest.raises(ValueError, match=match):
            env.set_commands(bad)
    with pytest.raises(ValueError, match=r"mask must have shape \(3,\)"):
        env.set_commands(cmd, mask=torch.ones(2, dtype=torch.bool))


class ScriptedWindow:
    """A stand-in for ViewerGL: the keys held in each frame, then closed; paused frames do not step."""

    def __init__(self, frames: list[set[str]], paused: set[int] = frozenset()) -> None:
        self.frames, self.paused, self.frame = frames, paused, -1

    def is_running(self) -> bool:
        self.frame += 1
        return self.frame < len(self.frames)

    def is_key_down(self, key: str) -> bool:
        return key in self.frames[self.frame]

    def should_step(self) -> bool:
        return self.frame not in self.paused


def test_the_teleop_loop_drives_the_command_the_policy_sees() -> None:
    env = make_env("hexapod_flat", device="cpu", num_envs=2)
    c = env.num_obs - 3
    seen: list[torch.Tensor] = []

    def policy(obs):
        seen.append(obs["policy"][:, c:].clone())
        return torch.zeros(env.num_actions).expand(env.num_envs, -1)

    teleop = Teleop(TeleopCfg.from_commands(env.cfg.commands))
    lo, hi = env.cfg.commands.lin_vel_x
    frames = [set(), {"i", "g"}, {"i", "g"}, {"i"}, {"u", "g"}, set(), {"p"}, set()]  # G held twice: one change
    drawn: list[int] = []
    printed: list[str] = []
    ran = teleop_rollout(env, policy, ScriptedWindow(frames, paused={5}), teleop, every=2, real_time=False,
                         draw=lambda steps, pressed: drawn.append(steps), print_fn=printed.append)
    assert ran == 2 * (len(frames) - 1) and len(seen) == ran and drawn == [2, 4, 6, 8, 10, 10, 12, 14]
    per_frame = (hi - lo) * 2 * env.policy_dt  # a held key moves the range once per second of frames
    vx = [float(s[0, 0]) for s in seen[::2]]  # the command each frame's first step saw, every world the same
    assert vx[0] == pytest.approx(0.5 * (lo + hi)) and all(torch.equal(s[0], s[1]) for s in seen)
    assert vx[1:4] == pytest.approx([min(hi, 0.5 * (lo + hi) + k * per_frame) for k in (1, 2, 3)], abs=1e-6)
    assert float(seen[8][0, 2]) > 0.0  # U: the yaw rate went up
    assert vx[-1] == pytest.approx(0.5 * (lo + hi)) and float(seen[-1][0, 2]) == pytest.approx(0.0)  # P centred
    assert env.commands[0].tolist() == pytest.approx(list(teleop.value))
    # G: every robot to the next named gait, printed; the env's table is moving to the last one chosen
    assert [line for line in printed if "gait" in line] == [
        "[hexwarp] gait: tetrapod (blended over 0.5 s)", "[hexwarp] gait: ripple (blended over 0.5 s)"]
    pattern = env.v.phase_to - torch.tensor(GAIT_PHASES["ripple"])
    assert torch.allclose(torch.cos(pattern - pattern[:, :1]), torch.ones(2, 6), atol=1e-6)
