"""The import rules of docs/architecture.md §4, read from the source with ``ast``.

- the simulator (``lidar_pitch_env``) imports neither policies, training nor experiments;
- the device model (``lidar_pitch_device``) imports neither PyBullet, the simulator, policies,
  training nor experiments;
- a policy (``policies/``, runtime perception included) imports neither PyBullet, the simulator,
  training nor experiments, and reads ground truth (the string ``"ground_truth"``) only inside a
  class or function whose name says ``oracle``;
- and at run time, importing the policies leaves PyBullet and the simulator unloaded.

Every ``.py`` file of each package is read: module-level imports, imports inside functions,
relative imports (resolved against the file's package) and ``importlib.import_module("...")`` /
``__import__("...")`` with a literal name.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent

# package folder -> the top-level modules it must never import
FORBIDDEN: dict[str, tuple[str, ...]] = {
    "lidar_pitch_env": ("policies", "training", "experiments"),
    "lidar_pitch_device": ("pybullet", "pybullet_data", "pybullet_utils", "pybullet_envs", "lidar_pitch_env",
                           "policies", "training", "experiments"),
    "policies": ("pybullet", "pybullet_data", "pybullet_utils", "pybullet_envs", "lidar_pitch_env", "training",
                 "experiments"),
}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported_modules(path: Path) -> list[tuple[int, str]]:
    """``(line, absolute module name)`` of every import in the file, at any depth."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    module = _module_name(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from the file's package, up level - 1
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            found.append((node.lineno, name))
            # ``from . import x`` may import a submodule x
            found += [(node.lineno, f"{name}.{alias.name}") for alias in node.names if not node.module]
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant):
            func = node.func
            called = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if called in ("import_module", "__import__") and isinstance(node.args[0].value, str):
                found.append((node.lineno, node.args[0].value))
    return found


def import_violations(path: Path, forbidden: tuple[str, ...]) -> list[str]:
    rel = path.relative_to(REPO)
    return [f"{rel}:{line} imports {name}" for line, name in imported_modules(path)
            if name.split(".")[0] in forbidden]


def ground_truth_reads(path: Path) -> list[str]:
    """Places where the string ``"ground_truth"`` appears outside a class or function named ``*oracle*``
    (docstrings aside: they describe, they do not read)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    docstrings = {
        id(body[0].value)
        for node in ast.walk(tree)
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
        and (body := node.body) and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)
    }
    out: list[str] = []

    def visit(node: ast.AST, scopes: tuple[str, ...]) -> None:
        if isinstance(node, (ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            scopes = (*scopes, node.name)
        if (isinstance(node, ast.Constant) and isinstance(node.value, str) and "ground_truth" in node.value
                and id(node) not in docstrings and not any("oracle" in s.lower() for s in scopes)):
            where = ".".join(scopes) or "<module>"
            out.append(f"{path.relative_to(REPO)}:{node.lineno} reads {node.value!r} in {where}")
        for child in ast.iter_child_nodes(node):
            visit(child, scopes)

    visit(tree, ())
    return out


def _files(package: str) -> list[Path]:
    files = sorted((REPO / package).rglob("*.py"))
    assert files, f"no .py files under {package}/"
    return files


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_package_imports_nothing_it_must_not(package: str) -> None:
    bad = [v for f in _files(package) for v in import_violations(f, FORBIDDEN[package])]
    assert not bad, f"{package}/ breaks the import rules of docs/architecture.md §4:\n" + "\n".join(bad)


def test_runtime_perception_imports_no_training_code() -> None:
    bad = [v for f in _files("policies/perception") for v in import_violations(f, ("training",))]
    assert not bad, "runtime perception imports training code:\n" + "\n".join(bad)


def test_policies_read_ground_truth_only_in_oracles() -> None:
    bad = [v for f in _files("policies") for v in ground_truth_reads(f)]
    assert not bad, "a policy reads ground truth outside an oracle:\n" + "\n".join(bad)


def test_importing_the_policies_loads_no_pybullet_and_no_simulator() -> None:
    code = ("import sys, policies, policies.cascade, policies.perception; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('pybullet', 'lidar_pitch_env')))")
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip() == "[]", f"loaded by importing the policies: {proc.stdout.strip()}"


# --- the checker itself finds what it is meant to find -----------------------------------------


def test_the_checker_sees_every_kind_of_import(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pkg = tmp_path / "policies" / "sub"
    pkg.mkdir(parents=True)
    (tmp_path / "policies" / "__init__.py").write_text("")
    src = pkg / "mod.py"
    src.write_text(
        "import numpy\n"
        "import pybullet as pb\n"
        "def f():\n"
        "    from lidar_pitch_env.world import World\n"
        "    import importlib\n"
        "    return importlib.import_module('training.datasets')\n"
        "from ..sub import helper\n"
        "class CascadeOracle:\n"
        "    def observe_info(self, info):\n"
        "        return info['ground_truth']\n"
        "def peek(info):\n"
        "    '''Mentions info[\"ground_truth\"] in a docstring only.'''\n"
        "    return info.get('ground_truth')\n"
    )
    monkeypatch.setattr(sys.modules[__name__], "REPO", tmp_path)
    names = sorted(name for _, name in imported_modules(src))
    assert names == ["importlib", "lidar_pitch_env.world", "numpy", "policies.sub", "pybullet", "training.datasets"]
    bad = sorted(b.split(" imports ")[1] for b in import_violations(src, FORBIDDEN["policies"]))
    assert bad == ["lidar_pitch_env.world", "pybullet", "training.datasets"]
    reads = ground_truth_reads(src)
    assert len(reads) == 1 and "in peek" in reads[0] and ":13 " in reads[0]
