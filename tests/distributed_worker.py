"""torchrun worker for tests/test_distributed.py: train, then dump this rank's policy weights."""

import os
import sys

import torch

from hexwarp import train

if __name__ == "__main__":
    out = sys.argv[1]
    torch.set_num_threads(1)
    runner, _ = train.run(train.parse_args(sys.argv[2:]))
    rank = int(os.environ["RANK"])
    torch.save({"actor": runner.alg.get_policy().state_dict(), "num_envs": runner.env.num_envs,
                "cols": runner.env.commands.clone()}, os.path.join(out, f"rank{rank}.pt"))
