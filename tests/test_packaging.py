"""A built wheel is the whole product: installed (not editable) away from the checkout, it holds every
module and the robot files, loads every task and its robot, and runs ``hexwarp train`` /
``hexwarp.tools.play`` from any directory."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "README.md", "hexwarp", "robots")  # what the build reads
ROBOT_SUFFIXES = (".urdf", ".json")


def _pip(*args: str, cwd: Path) -> None:
    env = dict(os.environ, PIP_DISABLE_PIP_VERSION_CHECK="1", PIP_NO_INPUT="1")
    done = subprocess.run([sys.executable, "-m", "pip", *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel, built offline from a copy of the sources (a build writes build/ and *.egg-info into
    the tree it builds, and the copy shows that nothing else of the checkout is needed)."""
    root = tmp_path_factory.mktemp("build")
    src = root / "src"
    src.mkdir()
    for name in SOURCES:
        if (REPO / name).is_dir():
            shutil.copytree(REPO / name, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(REPO / name, src / name)
    _pip("wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q", ".", "-w", str(root / "dist"), cwd=src)
    (path,) = (root / "dist").glob("hexwarp-*.whl")
    return path


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> Path:
    target = tmp_path_factory.mktemp("site")
    _pip("install", "--no-deps", "--no-index", "-q", "--target", str(target), str(wheel), cwd=target)
    return target


def _outside(installed: Path, tmp_path: Path, *argv: str) -> subprocess.CompletedProcess:
    """Run python with only the installed wheel on the path, in a folder outside the checkout."""
    cwd = tmp_path / "elsewhere"
    cwd.mkdir(exist_ok=True)
    env = dict(os.environ, PYTHONPATH=str(installed), OMP_NUM_THREADS="1")
    return subprocess.run([sys.executable, *argv], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def test_the_wheel_holds_every_module_and_robot_file(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    modules = {p.relative_to(REPO).as_posix() for p in (REPO / "hexwarp").rglob("*.py") if "__pycache__" not in p.parts}
    assert modules and not modules - names, f"modules missing from the wheel: {sorted(modules - names)}"
    robots = {f"hexwarp_robots/{p.name}" for p in (REPO / "robots").iterdir() if p.suffix in ROBOT_SUFFIXES}
    assert "hexwarp_robots/hexapod.urdf" in robots and not robots - names, sorted(robots - names)


LOAD_EVERYTHING = """
import json
import hexwarp, hexwarp_robots
from hexwarp.robot.spec import DEFAULT_URDF, load_robot_spec, spec_for
from hexwarp.tasks import TASKS, get_task

robots = {}
for name in sorted(TASKS):
    task = get_task(name)
    robots[name] = len(spec_for(task.env.robot).joint_names)
shipped = {p.name: len(load_robot_spec(p).joint_names) for p in sorted(DEFAULT_URDF.parent.glob("*.urdf"))}
print(json.dumps({"hexwarp": hexwarp.__file__, "robots_package": hexwarp_robots.__file__,
                  "default_urdf": str(DEFAULT_URDF), "tasks": robots, "shipped": shipped}))
"""


def test_the_installed_wheel_loads_every_task_and_robot_outside_the_checkout(installed, tmp_path):
    done = _outside(installed, tmp_path, "-c", LOAD_EVERYTHING)
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    for key in ("hexwarp", "robots_package", "default_urdf"):  # from the wheel, not the checkout
        assert Path(out[key]).is_relative_to(installed), (key, out[key])
    assert out["tasks"] and set(out["tasks"].values()) == {18}, out["tasks"]
    shipped = {p.name for p in (REPO / "robots").glob("*.urdf")}
    assert set(out["shipped"]) == shipped and set(out["shipped"].values()) == {18}, out["shipped"]


def test_the_installed_commands_run_from_any_directory(installed, tmp_path):
    """``hexwarp train`` / ``hexwarp.tools.play`` start from the wheel and answer a user error in one
    line; the default log root is ``logs`` under the current directory."""
    train = _outside(installed, tmp_path, "-m", "hexwarp.train", "--task", "hexapod_nope")
    assert train.returncode == 2, train.stderr[-3000:]
    last = train.stderr.strip().splitlines()[-1]
    assert last.startswith("hexwarp train: error: unknown task 'hexapod_nope'"), train.stderr[-2000:]
    play = _outside(installed, tmp_path, "-m", "hexwarp.tools.play", "--task", "hexapod_flat", "--device", "cpu")
    assert play.returncode == 2, play.stderr[-3000:]
    expected = f"no run with a checkpoint under {Path('logs') / 'hexapod_flat'}"
    assert play.stderr.strip().splitlines()[-1] == f"hexwarp play: error: {expected}", play.stderr[-2000:]
    assert not list((tmp_path / "elsewhere").iterdir())  # a failed start writes nothing
