"""The house's layout (docs/architecture.md): imports point down, sit at the top, and a command line
loads its own command only.

The layers, bottom first: ``twin.core``; ``twin.plants`` and ``controllers`` (which imports ``twin.core``
only); ``twin.sim``; ``twin.io``; ``twin.analysis``; ``twin.present``; ``twin.envs`` and ``twin.bench``;
``twin.commands`` and ``twin.cli``. A module may import from its own layer and those below.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ROOT

from twin import cli

#: Package prefix -> layer (higher imports lower); the longest matching prefix decides.
LAYERS = {
    "twin.core": 0, "twin": 0,               # twin/__init__.py (the version) sits with the core
    "twin.plants": 1, "controllers": 1,
    "twin.sim": 2,
    "twin.io": 3,
    "twin.analysis": 4,
    "twin.present": 5,
    "twin.envs": 6, "twin.bench": 6,
    "twin.commands": 7, "twin.cli": 7, "twin.__main__": 7,
}
#: In-project imports inside functions the package may have: each for an optional dependency or a
#: heavy one most commands never need, with its reason in a comment on the line.
MAX_INNER_IMPORTS = 30
#: The extras' top-level modules (pyproject.toml's optional dependencies, and the Quanser HIL library).
OPTIONAL = ("scipy", "ray", "foxglove", "gymnasium", "control", "websockets", "serial", "MAVProxy",
            "stable_baselines3", "torch", "jsonschema", "quanser")
#: Modules that exist for an extra and need it to import: the Gym front end and Foxglove's listeners.
NEED_THEIR_EXTRA = ("twin.envs", "twin.io.live.tuning", "twin.io.live.vehicle_link")


def modules() -> dict[str, Path]:
    """Every module of the two packages, by dotted name."""
    out = {}
    for top in ("twin", "controllers"):
        for f in sorted((ROOT / top).rglob("*.py")):
            parts = list(f.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


def layer(name: str) -> int:
    best = max((p for p in LAYERS if name == p or name.startswith(p + ".")), key=len)
    return LAYERS[best]


def in_project_imports(path: Path, package: str):
    """``(node, imported module, inside a function)`` for every import of ``twin`` or ``controllers``."""
    tree = ast.parse(path.read_text())
    inner = {id(sub) for node in ast.walk(tree) if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
             for sub in ast.walk(node)}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                names = [f"{base}.{node.module}" if node.module else base]
            else:
                names = [node.module or ""]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        for name in names:
            if name.split(".")[0] in ("twin", "controllers"):
                yield node, name, id(node) in inner


def test_imports_point_down():
    upward = []
    for name, path in modules().items():
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        for node, target, _ in in_project_imports(path, package):
            if layer(target) > layer(name):
                upward.append(f"{path.relative_to(ROOT)}:{node.lineno}: {name} (layer {layer(name)}) imports "
                              f"{target} (layer {layer(target)})")
            if name.startswith("controllers") and not target.startswith(("controllers", "twin.core")):
                upward.append(f"{path.relative_to(ROOT)}:{node.lineno}: a controller imports {target}")
    assert not upward, "\n".join(upward)


def test_the_layer_table_catches_an_upward_import():
    assert layer("twin.analysis.sweep") > layer("twin.core.variation")
    assert layer("twin.present.plots") > layer("twin.analysis.validate")
    assert layer("twin.commands.run_cmd") > layer("twin.envs.options") > layer("twin.io.log")


def test_imports_inside_functions_are_few_and_each_says_why():
    inner = []
    for name, path in modules().items():
        lines = path.read_text().splitlines()
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        for node, target, in_function in in_project_imports(path, package):
            if in_function:
                inner.append((f"{path.relative_to(ROOT)}:{node.lineno}", "#" in lines[node.lineno - 1]))
    assert len(inner) <= MAX_INNER_IMPORTS, [where for where, _ in inner]
    assert all(why for _, why in inner), [where for where, why in inner if not why]


def test_every_module_imports_without_the_extras_but_those_made_for_one():
    """The base install (no extras) can load every command and module it can use; an extra's absence
    is then one sentence where the extra is needed (tests/test_live_extra.py), never an ImportError at start."""
    names = [n for n in modules() if not n.startswith(NEED_THEIR_EXTRA) and not n.endswith("__main__")]
    code = (f"import importlib, sys\nfor m in {OPTIONAL!r}:\n    sys.modules[m] = None\n"
            f"for m in {names!r}:\n    importlib.import_module(m)\n"
            "from twin import cli\ncli.build_parser()\nprint('ok')\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert p.returncode == 0 and p.stdout.strip() == "ok", p.stderr[-2000:]


@pytest.mark.parametrize("module", cli.COMMAND_MODULES)
def test_each_command_module_registers_the_command_its_name_says(module):
    command = module.removesuffix("_cmd").replace("_", "-")
    assert cli.command_of([command, "--help"]) == command
    sub = next(a for a in cli.build_parser(only=command)._actions if a.dest == "command")
    assert list(sub.choices) == [command]


def test_a_command_line_loads_only_its_command():
    code = ("import sys\nfrom twin import cli\ncli.main(['params', 'show', 'paper'])\n"
            "print(sorted(m for m in sys.modules if m.startswith('twin.commands.')))\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip().splitlines()[-1] == "['twin.commands.common', 'twin.commands.params_cmd']"
    assert cli.command_of(["--help", "run"]) is None and cli.command_of(["nosuch"]) is None
