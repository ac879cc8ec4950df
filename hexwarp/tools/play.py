"""Replay a trained policy (or the plain CPG) and report how it walks.

    hexwarp play --task hexapod_flat      # newest run, newest checkpoint (in a checkout: python play.py)
    hexwarp play --task hexapod_flat --load_run 2026-12-13_14-00-00 --checkpoint 500
    hexwarp play --task hexapod_flat_cpg  # plain CPG, no checkpoint needed
    hexwarp play --task hexapod_flat --video --camera follow --video_length 10
    hexwarp play --task hexapod_flat --export  # + exported/controller.onnx for a robot
    hexwarp play --task hexapod_flat_cpg --env cpg.gait=ripple    # the plain CPG in another gait
    hexwarp play --task hexapod_flat --experiment_name tetrapod --print_config

Where a display exists it opens an interactive viewer (Newton's ViewerGL, hexwarp/tools/viewer.py) and plays
in real time until the window closes (or --seconds), with keyboard velocity commands for every robot:
I/K forward, J/L lateral, U/O yaw rate (within the task's command ranges, shown in the window and
printed), P back to the middle of the ranges, C follow / free camera, R reset, G the CPG's next gait
(tripod, tetrapod, ripple, wave; printed); W/A/S/D, arrows and Q/E move the camera, space pauses. It stays
headless with --headless or --video, without a display, when stdin is not a terminal (a script or a job) or
without pyglet, and says why in one line.

The checkpoint is found (the newest run that holds one, unless named) and checked before the env is
built, and the env config it was trained with is restored: its --env overrides need no retyping
(an --env value that contradicts it is an error unless --allow_config_change).

Prints commanded vs measured forward speed, tracking errors, distance walked and falls, and a warning line
for what must not pass unseen (non-finite actions, forced resets, dropped contacts, a path from the base's
positions that disagrees with the one from its velocities; the summary's "warnings"), exports the
policy into the run folder (exported/policy.pt, .onnx) and writes play_summary.json into a folder of
this play's own, <run>/play_<stamp>/ (a second play never replaces the first one's; --out DIR writes
into DIR itself). It also records one robot (--record_env) and writes gait_diagram.png,
velocity_tracking.png, oscillator_phases.png, joint_torques.png and rollout_report.json (duty factors,
cost of transport, tracking errors) next to it (--no_plots skips them). Every file is written under a
temp name and renamed when complete. --video films the rollout headless into an MP4
(needs the [video] extra); --export writes the whole controller (policy + CPG + mapping + IK) as
exported/controller.onnx + controller.json (see docs/deploy.md).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
from typing import TYPE_CHECKING

from hexwarp.cli import (CliError, add_verbose_flag, check_folder_name, check_writable_folder, choose_device,
                         configure_cpu_threads, configure_warp, nonnegative_int, parse_agent_overrides, parse_overrides,
                         positive_float, positive_int, print_config, resolve_task, run_main, signals_as_interrupts)
from hexwarp.files import atomic_write, claim_run_folders, run_stamp
from hexwarp.tools.trained import add_checkpoint_arguments, checkpoint_and_config, load_runner, output_folder

if TYPE_CHECKING:
    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.tools.viewer import InteractiveViewer

PROG = "hexwarp play"


def parse_args(argv: list[str] | None = None, prog: str = PROG) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog=prog, description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_checkpoint_arguments(p)
    p.add_argument("--headless", action="store_true",
                   help="no interactive viewer even where a display exists (as in legged_gym)")
    p.add_argument("--num_envs", type=positive_int, default=None, help="default: 16 on a CPU, 1024 on a GPU")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--device", default=None)
    p.add_argument("--seconds", type=positive_float, default=None,
                   help="how long to play (default: one episode headless, until the window closes in the viewer)")
    p.add_argument("--out", default=None, help="folder for the summary, figures and video (default: "
                                                 "<run>/play_<stamp>; for a kept policy logs/<task>/play/<run>/play_<stamp>)")
    p.add_argument("--no_export", action="store_true")
    p.add_argument("--env", action="append", default=[], metavar="KEY=VALUE",
                   help="env config override; a checkpoint's own env config is restored without them")
    p.add_argument("--allow_config_change", action="store_true",
                   help="replay with --env values (or a task) other than the checkpoint was trained with")
    p.add_argument("--video", action="store_true", help="film the rollout (headless) into an MP4 in the output folder")
    p.add_argument("--video_length", type=positive_float, default=10.0, help="seconds of video (capped at the rollout)")
    p.add_argument("--camera", choices=("follow", "fixed"), default="follow")
    p.add_argument("--video_robots", type=positive_int, default=9,
                   help="robots drawn in the video or the viewer (nearest to the filmed one)")
    p.add_argument("--export", action="store_true",
                   help="also write exported/controller.onnx (+ .json): obs -> joint targets, CPG state in/out")
    p.add_argument("--record_env", type=nonnegative_int, default=0,
                   help="env whose time series is plotted (and filmed)")
    p.add_argument("--no_plots", action="store_true", help="skip the figures and rollout_report.json")
    p.add_argument("--agent", action="append", default=[], metavar="KEY=VALUE",
                   help="PPO/network setting (TrainCfg field); a run's own params/train.json is restored without them")
    p.add_argument("--print_config", action="store_true",
                   help="print the resolved env and agent config as JSON and exit, building nothing")
    add_verbose_flag(p)
    return p.parse_args(argv)


def open_viewer(args: argparse.Namespace, env: HexapodEnv) -> InteractiveViewer | None:
    """The interactive viewer where one can open (hexwarp.tools.viewer), else None after a one-line reason
    (none for --headless). Nothing of the viewer's GL is imported on the headless path."""
    from hexwarp.tools.viewer import viewer_unavailable_reason

    reason = viewer_unavailable_reason(headless=args.headless, video=args.video)
    if reason is None:
        try:
            from hexwarp.tools.viewer import InteractiveViewer

            return InteractiveViewer(env, follow_env=args.record_env, max_robots=args.video_robots)
        except Exception as error:  # a display that refuses a GL context: play on, headless
            first_line = (str(error).splitlines() or [""])[0]
            reason = f"the window did not open ({type(error).__name__}: {first_line})"
    if not args.headless:
        print(f"[hexwarp] no interactive viewer: {reason}; playing headless")
    return None


def main(argv: list[str] | None = None, prog: str = PROG) -> dict:
    """Replay as the command line says; returns the summary written to play_summary.json."""
    args = parse_args(argv, prog=prog)
    resolve_task(args.task)  # an unknown task is answered before torch is imported (choose_device)
    device = choose_device(args.device)
    if device == "cpu":
        configure_cpu_threads()
    num_envs = args.num_envs or (16 if device == "cpu" else 1024)
    if args.record_env >= num_envs:
        raise CliError(f"--record_env {args.record_env}: there are {num_envs} envs (0..{num_envs - 1})")
    overrides = parse_overrides(args.env)
    agent = parse_agent_overrides(args.agent)
    if args.experiment_name is not None:
        check_folder_name("--experiment_name", args.experiment_name)
        agent["experiment_name"] = args.experiment_name
    task, ckpt, slim = checkpoint_and_config(args, num_envs, args.seed, overrides, agent)
    policy, runner = None, None
    if args.export:  # refused here, not after the env and rollout are built
        from hexwarp.tools.export import unexportable_reason

        reason = unexportable_reason(task.env)
        if reason:
            raise CliError(f"--export: {reason}")
    if args.print_config:
        print_config(task, device=device, checkpoint=ckpt)
        return {}
    out_dir = output_folder(args, task.train.experiment_name or task.name, ckpt, slim)
    check_writable_folder("--out" if args.out else "the output folder", out_dir)

    configure_warp(args.verbose)
    from hexwarp.envs.hexapod_env import HexapodEnv

    env = HexapodEnv(task.env, device=device)
    if ckpt is not None:
        runner = load_runner(task, env, ckpt, device)
        if not args.no_export:
            runner.export_policy_to_jit(os.path.join(out_dir, "exported"))
            runner.export_policy_to_onnx(os.path.join(out_dir, "exported"))
        policy = runner.get_inference_policy(device=device)
    files: dict[str, str] = {}
    if args.export:
        from hexwarp.tools.export import export_whole_controller  # deferred: ONNX tooling, only when asked

        files.update(export_whole_controller(task, runner, os.path.join(out_dir, "exported"), ckpt))
    steps = int(round((args.seconds or task.env.sim.episode_length_s) / env.policy_dt))
    play_dir = play_folder(args, out_dir)
    try:
        return _play(args, task, env, policy, ckpt, device, steps, play_dir, files)
    finally:
        if not args.out:
            with contextlib.suppress(OSError):  # its own folder, if the play wrote nothing (the viewer closed at once)
                os.rmdir(play_dir)


def play_folder(args: argparse.Namespace, out_dir: str) -> str:
    """Where this play's summary, report, figures and video go: --out itself, else a folder of its own,
    ``<out_dir>/play_<stamp>`` (created exclusively: a second play of the run, even in the same
    second, never replaces the first one's files)."""
    if args.out:
        os.makedirs(args.out, exist_ok=True)
        return args.out
    return claim_run_folders(out_dir, f"play_{run_stamp()}", [""])[0]


def _play(args: argparse.Namespace, task, env: HexapodEnv, policy, ckpt: str | None, device: str, steps: int,
          out_dir: str, files: dict[str, str]) -> dict:
    """Roll the policy out (headless or in the viewer) and write the summary and the figures into ``out_dir``."""
    from hexwarp.tools.rollout import PlaySummary, rollout  # torch: imported once the flags are checked
    recorder = video = None
    if not args.no_plots:
        from hexwarp.tools.rollout_plots import RolloutRecorder

        recorder = RolloutRecorder(env, args.record_env, task=task.name)
    if args.video:
        from hexwarp.tools.video import VideoRecorder

        video = VideoRecorder(env, os.path.join(out_dir, f"play_{task.name}_{args.camera}.mp4"),
                              seconds=min(args.video_length, steps * env.policy_dt), title=task.name,
                              follow_env=args.record_env, camera=args.camera, max_robots=args.video_robots)
    play_summary = PlaySummary()
    observers = [o for o in (play_summary, recorder, video) if o is not None]
    viewer = open_viewer(args, env)
    if viewer is None:
        try:
            with signals_as_interrupts():
                rollout(env, policy, steps, observers)
        except KeyboardInterrupt as stop:
            if play_summary.steps == 0:
                raise
            print(f"[hexwarp] play stopped by {stop or 'SIGINT'} after {play_summary.steps} of {steps} steps: "
                  f"the summary and plots cover those")
    else:
        try:
            ran = viewer.run(policy, steps if args.seconds else None, observers)
        finally:
            viewer.close()
        if ran == 0 or play_summary.steps == 0:
            print("[hexwarp] the viewer closed before a step was played: no summary")
            return {}
    summary = {"task": task.name, "checkpoint": ckpt, "device": device, **play_summary.summary()}
    if video is not None:
        files["video"] = str(video.close(speed_in_name=True))
        print(f"[hexwarp] video: {files['video']} ({video.frames} frames at {video.fps:g} fps)")
    if recorder is not None:
        from hexwarp.tools.rollout_plots import summarize, write_plots, write_report

        series = recorder.series()
        report = summarize(series)
        files["report"] = str(write_report(report, os.path.join(out_dir, "rollout_report.json")))
        files.update(write_plots(series, out_dir, report))
        summary["recorded_env"] = {k: report[k] for k in (
            "env_index", "tracking_error", "duty_factor", "duty_factor_mean", "cost_of_transport", "falls")}
    summary["files"] = files
    summary["folder"] = out_dir
    with atomic_write(os.path.join(out_dir, "play_summary.json")) as f:
        json.dump(summary, f, indent=2)
    print(json.dumps(summary, indent=2))
    for warning in summary["warnings"]:
        print(f"[hexwarp] warning: {warning}")
    return summary


def cli(argv: list[str] | None = None, prog: str = PROG) -> None:
    """The command line (`hexwarp play` and the checkout's play.py): a user error is one
    ``PROG: error: ...`` line and exit status 2."""
    run_main(lambda: main(argv, prog=prog), prog=prog)


if __name__ == "__main__":
    cli()
