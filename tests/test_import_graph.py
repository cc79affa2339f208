"""The dependency points one way: the toolchain (d2d_deploy) never imports the task (d2d_drone).

Two checks, both able to fail: every d2d_deploy module imported in a fresh interpreter leaves
no d2d_drone module in sys.modules, and no d2d_deploy source file names d2d_drone in an import
statement (a static scan, which also sees imports inside functions that never ran).
"""
from __future__ import annotations

import ast
import pkgutil
import subprocess
import sys
from pathlib import Path

import d2d_deploy

TOOLCHAIN = Path(d2d_deploy.__file__).resolve().parent
TASK = "d2d_drone"


def toolchain_modules() -> list[str]:
    """Every module of the package except __main__ (importing it runs the CLI)."""
    return sorted(m.name for m in pkgutil.walk_packages([str(TOOLCHAIN)], prefix="d2d_deploy.")
                  if not m.name.endswith(".__main__"))


def imported_names(tree: ast.AST) -> list[str]:
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.append(node.module)
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) == "import_module":
            names += [a.value for a in node.args if isinstance(a, ast.Constant) and isinstance(a.value, str)]
    return names


def test_toolchain_modules_are_found():
    modules = toolchain_modules()
    assert {"d2d_deploy.sim", "d2d_deploy.quant.api", "d2d_deploy.verify.ladder", "d2d_deploy.commands.quantize"} <= set(modules)


def test_importing_the_toolchain_loads_no_task_module():
    code = ("import importlib, sys\n"
            f"for name in {toolchain_modules()!r}:\n"
            "    importlib.import_module(name)\n"
            f"print(sorted(m for m in sys.modules if m == {TASK!r} or m.startswith({TASK + '.'!r})))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", f"importing d2d_deploy loaded {out.stdout.strip()}"


def test_no_toolchain_source_imports_the_task():
    offenders = []
    for path in sorted(TOOLCHAIN.rglob("*.py")):
        for name in imported_names(ast.parse(path.read_text(), str(path))):
            if name == TASK or name.startswith(TASK + "."):
                offenders.append(f"{path.relative_to(TOOLCHAIN.parent)}: {name}")
    assert offenders == []


def test_the_static_scan_sees_an_import_inside_a_function():
    tree = ast.parse("def f():\n    from d2d_drone.data import load_dataset\n    import d2d_drone.train\n"
                     "    importlib.import_module('d2d_drone.models')\n")
    assert imported_names(tree) == ["d2d_drone.data", "d2d_drone.train", "d2d_drone.models"]
