"""Replay a trained policy (or the plain CPG) and report how it walks.

    python -m hexwarp.play --task hexapod_flat      # newest run, newest checkpoint (in a checkout: python play.py)
    python -m hexwarp.play --task hexapod_flat --load_run 2026-12-13_14-00-00 --checkpoint 500
    python -m hexwarp.play --task hexapod_flat_cpg  # plain CPG, no checkpoint needed
    python -m hexwarp.play --task hexapod_flat --video --camera follow --video_length 10
    python -m hexwarp.play --task hexapod_flat --export  # + exported/controller.onnx for a robot
    python -m hexwarp.play --task hexapod_flat_cpg --env cpg.gait=ripple    # the plain CPG in another gait
    python -m hexwarp.play --task hexapod_flat --experiment_name tetrapod --print_config

Where a display exists it opens an interactive viewer (Newton's ViewerGL, hexwarp/viewer.py) and plays
in real time until the window closes (or --seconds), with keyboard velocity commands for every robot:
I/K forward, J/L lateral, U/O yaw rate (within the task's command ranges, shown in the window and
printed), P back to the middle of the ranges, C follow / free camera, R reset, G the CPG's next gait
(tripod, tetrapod, ripple, wave; printed); W/A/S/D, arrows and Q/E move the camera, space pauses. It stays
headless with --headless or --video, without a display, when stdin is not a terminal (a script or a job) or
without pyglet, and says why in one line.

The checkpoint is found (the newest run that holds one, unless named) and checked before the env is
built, and the env config it was trained with is restored: its --env overrides need no retyping
(an --env value that contradicts it is an error unless --allow_config_change).

Prints commanded vs measured forward speed, tracking errors, distance walked and falls, exports the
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
import dataclasses
import json
import os
from typing import TYPE_CHECKING

from hexwarp.checkpoints import atomic_write, claim_run_folders, find_checkpoint, run_stamp
from hexwarp.cli import (CliError, check_folder_name, check_writable_folder, checkpoint_number, choose_device,
                         configure_cpu_threads, experiment_dir, holds_tracked_files, nonnegative_int,
                         parse_agent_overrides, parse_overrides, play_config, positive_float, positive_int,
                         print_config, resolve_task, restore_config, run_main)
from hexwarp.rollout import PlaySummary, rollout
from hexwarp.tasks import TASKS

if TYPE_CHECKING:
    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.viewer import InteractiveViewer

DEFAULT_LOG_ROOT = "logs"  # relative to the current directory, as train's
PROG = "python -m hexwarp.play"


def add_checkpoint_arguments(p: argparse.ArgumentParser) -> None:
    """The arguments that name a task and one of its checkpoints (read by checkpoint_and_config)."""
    p.add_argument("--task", default="hexapod_flat", help=f"one of: {', '.join(sorted(TASKS))}")
    p.add_argument("--load_run", default="-1",
                   help="run folder under <log_root>/<experiment_name>/, -1: the newest with a checkpoint")
    p.add_argument("--checkpoint", type=checkpoint_number, default=-1, help="iteration to load, -1 for the newest")
    p.add_argument("--experiment_name", default=None,
                   help="folder under --log_root that holds the runs (default: the task's name), as train's")
    p.add_argument("--log_root", default=DEFAULT_LOG_ROOT)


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
    return p.parse_args(argv)


def load_runner(task, env, checkpoint_path: str, device: str):
    """A runner holding the checkpoint's actor (task, sizes and weights checked; strict)."""
    from hexwarp.runner import HexwarpRunner

    runner = HexwarpRunner(env, task.train.rsl_rl_dict(), log_dir=None, device=device)
    runner.describe(task.name, env.cfg)
    runner.load(checkpoint_path, load_cfg={"actor": True}, strict=True, map_location=device)
    return runner


def output_folder(args: argparse.Namespace, task_name: str, checkpoint_path: str | None, slim: bool) -> str:
    """Where play writes: --out, else the checkpoint's run folder; a kept policy's folder (slim, or
    tracked in git) is never written to, its outputs go to logs/<task>/play/<run>. `task_name` is
    the experiment's folder name (the task's unless --experiment_name)."""
    if args.out:
        return args.out
    if checkpoint_path is None:
        return os.path.join(args.log_root, task_name, "play")
    run_dir = os.path.dirname(checkpoint_path)
    if slim or holds_tracked_files(run_dir):
        return os.path.join(DEFAULT_LOG_ROOT, task_name, "play", os.path.basename(run_dir))
    return run_dir


def export_whole_controller(task, runner, export_dir: str, checkpoint: str | None,
                            substeps: int | None = None) -> dict:
    """exported/controller.onnx + controller.json: observation -> joint targets (docs/deploy.md)."""
    from hexwarp.export import export_controller, policy_from_runner

    policy = policy_from_runner(runner) if runner is not None else None
    onnx_path, json_path = export_controller(task.env, policy, export_dir, substeps=substeps,
                                             extra_metadata={"task": task.name, "checkpoint": checkpoint})
    print(f"[hexwarp] exported the whole controller: {onnx_path} (+ {os.path.basename(json_path)})")
    return {"controller_onnx": str(onnx_path), "controller_json": str(json_path)}


def _run_agent_config(task, checkpoint_path: str, agent: dict):
    """The PPO/network config the run was trained with (its params/train.json, when there is one:
    a network of other sizes would not load), with this command's --agent values on top."""
    stored_path = os.path.join(os.path.dirname(checkpoint_path), "params", "train.json")
    try:
        with open(stored_path) as f:
            stored = json.load(f).get("agent")
    except (OSError, ValueError):
        stored = None
    if not stored:
        return task.train
    try:
        train = restore_config(task.train, {**stored, **agent})
    except (ValueError, TypeError, KeyError) as error:
        raise CliError(f"{stored_path}: its agent config is not valid here: {error}") from None
    return dataclasses.replace(train, experiment_name=task.train.experiment_name)


def checkpoint_and_config(args: argparse.Namespace, num_envs: int, seed: int | None, overrides: dict, agent: dict):
    """(task, checkpoint path or None, slim) for add_checkpoint_arguments' arguments and
    --allow_config_change: the checkpoint is found and checked before any env is built, and the task
    carries the env and agent config it was trained with (this command's --env on top, as play_config allows)."""
    task = resolve_task(args.task, num_envs=num_envs, seed=seed, agent_overrides=agent)
    ckpt, slim = None, False
    env_cfg = resolve_task(args.task, num_envs=num_envs, seed=seed, env_overrides=overrides).env
    if task.trainable:
        from hexwarp.runner import checkpoint_meta, is_slim, read_checkpoint

        ckpt = find_checkpoint(experiment_dir(args.log_root, task), args.load_run, args.checkpoint)
        task = dataclasses.replace(task, train=_run_agent_config(task, ckpt, agent))
        print(f"[hexwarp] run {os.path.basename(os.path.dirname(ckpt))}, checkpoint {os.path.basename(ckpt)}")
        stored = read_checkpoint(ckpt)
        slim = is_slim(stored)
        env_cfg = play_config(stored, ckpt, task, overrides, args.allow_config_change)
        trained_on = checkpoint_meta(stored)["task"]
        if trained_on not in (None, task.name):  # --allow_config_change: the stored task's config is what plays
            print(f"[hexwarp] playing task {trained_on}, which {os.path.basename(ckpt)} was trained on and whose "
                  f"config it stores (--task {task.name} with --allow_config_change)")
            task = dataclasses.replace(task, name=trained_on)
        del stored
    return dataclasses.replace(task, env=env_cfg), ckpt, slim


def open_viewer(args: argparse.Namespace, env: HexapodEnv) -> InteractiveViewer | None:
    """The interactive viewer where one can open (hexwarp.viewer), else None after a one-line reason
    (none for --headless). Nothing of the viewer's GL is imported on the headless path."""
    from hexwarp.viewer import viewer_unavailable_reason

    reason = viewer_unavailable_reason(headless=args.headless, video=args.video)
    if reason is None:
        try:
            from hexwarp.viewer import InteractiveViewer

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
        from hexwarp.export import unexportable_reason

        reason = unexportable_reason(task.env)
        if reason:
            raise CliError(f"--export: {reason}")
    if args.print_config:
        print_config(task, device=device, checkpoint=ckpt)
        return {}
    out_dir = output_folder(args, task.train.experiment_name or task.name, ckpt, slim)
    check_writable_folder("--out" if args.out else "the output folder", out_dir)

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
    recorder = video = None
    if not args.no_plots:
        from hexwarp.rollout_plots import RolloutRecorder

        recorder = RolloutRecorder(env, args.record_env, task=task.name)
    if args.video:
        from hexwarp.video import VideoRecorder

        video = VideoRecorder(env, os.path.join(out_dir, f"play_{task.name}_{args.camera}.mp4"),
                              seconds=min(args.video_length, steps * env.policy_dt), title=task.name,
                              follow_env=args.record_env, camera=args.camera, max_robots=args.video_robots)
    play_summary = PlaySummary()
    observers = [o for o in (play_summary, recorder, video) if o is not None]
    viewer = open_viewer(args, env)
    if viewer is None:
        rollout(env, policy, steps, observers)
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
        from hexwarp.rollout_plots import summarize, write_plots, write_report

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
    return summary


def cli(prog: str = PROG) -> None:
    """The command line (this module's and the checkout's play.py): a user error is one
    ``PROG: error: ...`` line and exit status 2."""
    run_main(lambda: main(prog=prog), prog=prog)


if __name__ == "__main__":
    cli()
