"""Train a hexwarp task with rsl_rl PPO: the checkout's entry point to hexwarp.train (same options).

    python train.py --task hexapod_rough
    python train.py --task hexapod_flat --num_envs 4096 --max_iterations 1000 --seed 1
    python train.py --task hexapod_flat --resume --load_run -1 --checkpoint -1
    python train.py --task hexapod_rough --max_wall_time 3000 [--resume]   # a time-limited job, repeated

`hexwarp train ...` does the same from any directory; `python train.py --help` lists the options.
"""

import time

_STARTED = time.monotonic()  # --max_wall_time counts from here, before the slow imports

from hexwarp.train import cli  # noqa: E402

if __name__ == "__main__":
    cli(started=_STARTED, prog="train.py")
