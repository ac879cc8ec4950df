"""`hexwarp COMMAND`: the front door lists every command, sends the arguments on, and refuses what it does not know."""

from __future__ import annotations

import importlib
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from hexwarp.__main__ import COMMANDS, main

REPO = Path(__file__).resolve().parents[1]


def test_every_command_has_a_cli_entry_and_is_listed(capsys) -> None:
    main(["--help"])
    listed = capsys.readouterr().out
    for name, (module, _) in COMMANDS.items():
        assert f"  {name} " in listed, name
        assert callable(importlib.import_module(module).cli), module


@pytest.mark.parametrize("argv, said", [([], "no command given"), (["trian"], "unknown command 'trian'")])
def test_no_or_an_unknown_command_is_one_error_line_and_status_2(argv, said, capsys) -> None:
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last.startswith(f"hexwarp: error: {said}; one of: train, play,"), last


def test_the_arguments_reach_the_command() -> None:
    """A subprocess, as a user runs it: `python -m hexwarp train` with a bad task answers as `hexwarp train`."""
    done = subprocess.run([sys.executable, "-m", "hexwarp", "train", "--task", "hexapod_nope"], cwd=REPO,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 2, done.stderr[-2000:]
    assert done.stderr.strip().splitlines()[-1].startswith("hexwarp train: error: unknown task 'hexapod_nope'")


def test_the_installed_script_is_the_front_door() -> None:
    scripts = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts == {"hexwarp": "hexwarp.__main__:main"}
