"""Keep a train.py checkpoint's actor only, for policies/ (git) or for sharing a policy.

The file keeps the run's layout, so `--log_root policies` finds it exactly as `--log_root logs` finds the
full checkpoint (play.py, success-eval, gait-eval); it cannot resume training.

    python scripts/slim_checkpoint.py logs/khz2/hexapod_rough/2026-12-16_05-39-57_seed1/model_1499.pt \
        policies/hexapod_rough/2026-12-16_05-39-57_seed1/model_1499.pt
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from hexwarp.rl.runner import slim_checkpoint  # noqa: E402


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", help="a full checkpoint (model_<it>.pt)")
    parser.add_argument("target", help="where the actor-only file goes (keep the model_<it>.pt name)")
    args = parser.parse_args(argv)
    if os.path.basename(args.target) != os.path.basename(args.source):
        parser.error("keep the checkpoint's name (model_<it>.pt): it tells the iteration to find_checkpoint")
    written = slim_checkpoint(args.source, args.target)
    digest = hashlib.sha256(Path(args.target).read_bytes()).hexdigest()
    print(f"wrote {args.target}: {os.path.getsize(args.target):,} of {os.path.getsize(args.source):,} bytes, "
          f"iteration {written['iter']}, sha256 {digest}")


if __name__ == "__main__":
    main()
