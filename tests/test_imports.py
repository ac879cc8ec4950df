"""The package's layers import one way: no import cycle between modules, and no folder importing one above it.

Read from the source (an ``ast`` walk of every module), so a deferred import inside a function counts as much
as one at the top, and so does one under ``if TYPE_CHECKING:``: a module that names a type of the module that
builds it belongs below it, with the type in a module of its own.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import hexwarp

PACKAGE = Path(hexwarp.__file__).resolve().parent

# What each layer (a folder, or a module beside them) may import besides itself; docs/architecture.md draws it.
ALLOWED: dict[str, set[str]] = {
    "config_check": set(),
    "files": set(),
    "kernels": set(),
    "terrain": {"config_check", "kernels"},
    "robot": {"config_check", "kernels"},
    "envs": {"config_check", "files", "kernels", "terrain", "robot"},
    "rl": {"config_check", "files", "envs", "tasks"},
    "analysis": {"files", "envs"},
    "tasks": {"config_check", "files", "envs", "terrain"},
    "cli": {"config_check", "files", "envs", "robot", "rl", "tasks"},
    "tools": {"config_check", "files", "kernels", "terrain", "robot", "envs", "rl", "analysis", "tasks", "cli"},
    "train": {"config_check", "files", "envs", "rl", "tasks", "cli", "tools"},
    "experiments": {"config_check", "files", "kernels", "terrain", "robot", "envs", "rl", "analysis", "tasks", "cli",
                    "tools", "train"},
    "bench": {"tools"},
    "__main__": {"__init__"},
    "__init__": set(),
}


def module_names(package: Path = PACKAGE) -> dict[str, Path]:
    """Dotted name -> file of every module of the package (a folder's ``__init__`` under the folder's name)."""
    names = {}
    for path in package.rglob("*.py"):
        parts = list(path.relative_to(package.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        names[".".join(parts)] = path
    return names


def _type_only_nodes(tree: ast.AST) -> set[int]:
    found = set()
    for node in ast.walk(tree):
        test = getattr(node, "test", None)
        if isinstance(node, ast.If) and getattr(test, "id", getattr(test, "attr", None)) == "TYPE_CHECKING":
            found |= {id(inner) for statement in node.body for inner in ast.walk(statement)}
    return found


def imports_of(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The modules of the package that one module imports, anywhere in it."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([node.module] if node.module else []))
            # `from a.b import c` imports the module a.b.c where there is one, else names of a.b
            targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base for alias in node.names]
        else:
            continue
        found |= {target for target in targets if target in modules and target != name}
    return found


def import_graph(modules: dict[str, Path] | None = None) -> dict[str, set[str]]:
    modules = module_names() if modules is None else modules
    return {name: imports_of(name, path, modules) for name, path in modules.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The graph's strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        for other in sorted(graph[node]):
            if other not in index:
                visit(other)
                low[node] = min(low[node], low[other])
            elif other in stack:
                low[node] = min(low[node], index[other])
        if low[node] == index[node]:
            component = []
            while True:
                other = stack.pop()
                component.append(other)
                if other == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


def layer(module: str) -> str:
    """hexwarp.envs.sim -> envs; hexwarp.cli -> cli; hexwarp -> __init__."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def test_no_import_cycle_inside_the_package() -> None:
    found = cycles(import_graph())
    assert not found, "import cycles (deferred and type-only imports count too):\n" + "\n".join(" <-> ".join(c) for c in found)


def test_every_layer_imports_only_the_layers_below_it() -> None:
    graph = import_graph()
    assert {layer(m) for m in graph} <= set(ALLOWED), sorted({layer(m) for m in graph} - set(ALLOWED))
    wrong = sorted(f"{module} imports {target}" for module, targets in graph.items() for target in targets
                   if layer(target) != layer(module) and layer(target) not in ALLOWED[layer(module)])
    assert not wrong, "imports against the layers (tests/test_imports.py ALLOWED):\n" + "\n".join(wrong)


def test_the_layers_themselves_form_no_cycle() -> None:
    assert not cycles({name: allowed - {name} for name, allowed in ALLOWED.items()})


def made_up_package(root: Path, sources: dict[str, str]) -> dict[str, Path]:
    """Write a package ``pkg`` of these module sources (relative paths) under ``root``; its module names."""
    for relative, source in {"__init__.py": "", **sources}.items():
        path = root / "pkg" / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(source)
    return module_names(root / "pkg")


def test_the_checks_catch_a_deferred_cycle_and_a_type_only_one(tmp_path: Path) -> None:
    """On a made-up package: a cycle closed by an import inside a function is found, and one closed by an
    import under TYPE_CHECKING."""
    modules = made_up_package(tmp_path, {
        "low/__init__.py": "", "low/a.py": "def f():\n    from pkg.low import b\n",
        "low/b.py": "from pkg.low.a import f\n",
        "low/c.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg.low import d\n",
        "low/d.py": "from pkg.low import c\n"})
    assert sorted(cycles(import_graph(modules))) == [["pkg.low.a", "pkg.low.b"], ["pkg.low.c", "pkg.low.d"]]


# What a command must not import before it has checked its flags: the simulators and torch (seconds each).
HEAVY = {"torch", "warp", "newton", "mujoco", "mujoco_warp", "tensordict", "rsl_rl"}  # the last two import torch
LIGHT_ENTRY_POINTS = ("hexwarp.envs.config", "hexwarp.tasks", "hexwarp.cli", "hexwarp.__main__")


def module_level_imports(tree: ast.Module) -> list[str]:
    """Every module an import statement names that runs when the module is imported: not inside a function
    (deferred) and not under ``if TYPE_CHECKING:`` (annotations); class bodies and top-level ``if``/``try`` count."""
    type_only = _type_only_nodes(tree)
    found: list[str] = []

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)) or id(child) in type_only:
                continue
            if isinstance(child, ast.Import):
                found.extend(alias.name for alias in child.names)
            elif isinstance(child, ast.ImportFrom) and child.level == 0 and child.module:
                found.extend([child.module] + [f"{child.module}.{alias.name}" for alias in child.names])
            visit(child)

    visit(tree)
    return found


def import_time_reach(start: str, modules: dict[str, Path]) -> dict[str, str]:
    """Outside module -> the package module that imports it, over every module that importing ``start``
    runs (its parent packages included: ``import a.b.c`` runs a/__init__ and a/b/__init__ first)."""
    outside: dict[str, str] = {}
    seen: set[str] = set()
    todo, root = [start], start.split(".")[0]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        parts = name.split(".")
        todo += [".".join(parts[:i]) for i in range(1, len(parts))]
        for target in module_level_imports(ast.parse(modules[name].read_text())):
            if target in modules:
                todo.append(target)
            elif target.split(".")[0] != root:  # `from pkg.x import name`: pkg.x itself is in modules
                outside.setdefault(target.split(".")[0], name)
    return outside


@pytest.mark.parametrize("start", LIGHT_ENTRY_POINTS)
def test_configs_tasks_and_command_line_checks_import_no_simulator_and_no_torch(start: str) -> None:
    reached = import_time_reach(start, module_names())
    heavy = sorted(f"{package} (imported by {by})" for package, by in reached.items() if package in HEAVY)
    assert not heavy, f"importing {start} imports: {', '.join(heavy)}"


def test_the_import_walk_sees_a_heavy_import_behind_a_package_init(tmp_path: Path) -> None:
    """A module that imports a light submodule still runs its package's __init__, and what that imports counts;
    an import inside a function or under TYPE_CHECKING does not."""
    modules = made_up_package(tmp_path, {
        "sub/__init__.py": "from pkg.sub.heavy import x\n", "sub/heavy.py": "import torch\nx = 1\n",
        "sub/light.py": "import json\n", "top.py": "from pkg.sub.light import json\n",
        "lazy.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import warp\n"
                   "def f():\n    import torch\n"})
    assert import_time_reach("pkg.top", modules) == {"json": "pkg.sub.light", "torch": "pkg.sub.heavy"}
    assert import_time_reach("pkg.lazy", modules) == {"typing": "pkg.lazy"}


def _run_command(module: str, argv: list[str]) -> tuple[str, str]:
    """Run ``module.cli(argv)`` in a fresh interpreter: (its stderr, the heavy packages it had imported when it
    exited)."""
    code = (f"import sys\nfrom {module} import cli\ntry:\n    cli({argv!r})\nexcept SystemExit as e:\n"
            f"    print('exit', e.code, *sorted(m for m in {sorted(HEAVY)!r} if m in sys.modules))\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    return done.stderr, done.stdout.strip()


def test_a_bad_task_name_is_answered_before_torch_and_warp_are_imported() -> None:
    stderr, exited = _run_command("hexwarp.train", ["--task", "hexapod_nope"])
    assert exited == "exit 2", (exited, stderr[-2000:])
    assert stderr.startswith("hexwarp train: error: unknown task 'hexapod_nope'; valid tasks: ") and \
        stderr.count("\n") == 1, stderr


def test_a_bad_play_flag_is_answered_before_torch_and_warp_are_imported() -> None:
    stderr, exited = _run_command("hexwarp.tools.play", ["--bogus"])
    assert exited == "exit 2", (exited, stderr[-2000:])
    assert stderr.splitlines()[-1] == "hexwarp play: error: unrecognized arguments: --bogus"
