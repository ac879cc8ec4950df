"""`hexwarp COMMAND [OPTIONS]`: the one front door (``python -m hexwarp COMMAND`` without the installed script).

The command's module is imported only once the command is known, so ``hexwarp``, ``hexwarp --help`` and a
misspelt command answer at once; every command's own ``--help`` lists its options.
"""

from __future__ import annotations

import importlib
import sys

COMMANDS: dict[str, tuple[str, str]] = {  # command -> (module with a cli(argv) entry, what it does)
    "train": ("hexwarp.train", "train a policy with PPO on a task (legged_gym's train.py)"),
    "play": ("hexwarp.tools.play", "replay a trained run or the plain CPG: viewer, video, plots, summary"),
    "export": ("hexwarp.tools.export", "write a run's whole controller (policy + CPG + IK) as ONNX + JSON"),
    "bench": ("hexwarp.tools.bench", "time the physics, env.step and training; a JSON report"),
    "sim2sim": ("hexwarp.tools.sim2sim", "replay a controller in hexwarp's contacts and in MuJoCo C's, side by side"),
    "contacts": ("hexwarp.tools.contact_report", "the foot-ground contacts of a rollout: penetration, normals"),
    "longrun": ("hexwarp.tools.longrun", "a long rollout: throws, non-finite states, resets, drift"),
    "robot": ("hexwarp.tools.robot_report", "check a robot file: legs, sizes, gains, stride margins, a 1 s stand"),
    "eval": ("hexwarp.experiments.__main__", "evaluations and figures: curves, success-eval, gait-eval, stress, ..."),
    "protocol": ("hexwarp.experiments.protocol", "the paper's protocol: plan (--dry_run), train, record, figures"),
}


def usage() -> str:
    width = max(map(len, COMMANDS))
    lines = ["usage: hexwarp COMMAND [OPTIONS]   (hexwarp COMMAND --help: its options)", "", "commands:"]
    lines += [f"  {name:<{width}}  {what}" for name, (_, what) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Run COMMAND with the rest of the arguments; no command or an unknown one exits with status 2."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("-h", "--help"):
        print(usage())
        return
    if argv and argv[0] == "--version":
        from hexwarp import __version__

        print(f"hexwarp {__version__}")
        return
    if not argv or argv[0] not in COMMANDS:
        what = f"unknown command {argv[0]!r}" if argv else "no command given"
        print(f"{usage()}\n\nhexwarp: error: {what}; one of: {', '.join(COMMANDS)}", file=sys.stderr)
        raise SystemExit(2)
    module, _ = COMMANDS[argv[0]]
    importlib.import_module(module).cli(argv[1:])


if __name__ == "__main__":
    main()
