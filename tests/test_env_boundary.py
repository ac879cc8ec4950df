"""The package's tools use the env's public API only: nothing outside hexwarp/envs reads the env's or
the sim's private attributes or the solver's buffers (hexwarp.envs may change those freely)."""

from __future__ import annotations

import re
from pathlib import Path

import hexwarp

PACKAGE = Path(hexwarp.__file__).resolve().parent
PRIVATE = re.compile(r"\benv\._[a-z]|\.sim\._[a-z]|\.sim\.state\b|\.sim\.solver\b|mjw_data|_step_graph")


def test_no_tool_reads_the_env_internals() -> None:
    files = [p for p in PACKAGE.rglob("*.py") if PACKAGE / "envs" not in p.parents]
    assert len(files) > 10, f"found only {len(files)} package files under {PACKAGE}"
    hits = [f"{p.relative_to(PACKAGE.parent)}:{i}: {line.strip()}"
            for p in files for i, line in enumerate(p.read_text().splitlines(), 1) if PRIVATE.search(line)]
    assert not hits, "use the env's public API (signals, body_poses, read_state, ...):\n" + "\n".join(hits)


def test_the_pattern_catches_what_it_should() -> None:
    for line in ("s = env._read_state()", "q = self.env.sim.state.body_q", "d = env.sim.solver.mjw_data",
                 "if env._step_graph is None:", "self.env._reset(mask)", "env.sim._graph"):
        assert PRIVATE.search(line), line
    for line in ("s = env.read_state()", "env.signals().foot_height", "env.sim.contact_counts()", "env_._x"):
        assert not PRIVATE.search(line), line
