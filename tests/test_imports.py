"""The package's import graph: no circle between modules, and flying a pilot needs
neither stable-baselines3 nor torch.

The graph is read from the source (every ``import`` and ``from ... import``, at module
level or inside a function), with the installed layout: ``backends/``, ``policies/`` and
``curriculum/`` are ``icarus.backends``, ``icarus.policies`` and ``icarus.curriculum``.
A module depends on every module it names, and ``from package import name`` depends on
the package's ``__init__`` (and on ``package.name`` where that is a module).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"icarus": ROOT / "icarus", "icarus.backends": ROOT / "backends",
            "icarus.policies": ROOT / "policies", "icarus.curriculum": ROOT / "curriculum"}


def modules() -> dict[str, Path]:
    found = {}
    for prefix, folder in PACKAGES.items():
        for path in folder.rglob("*.py"):
            parts = list(path.relative_to(folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            name = ".".join([prefix, *parts])
            if prefix == "icarus" and name.split(".")[1:2] and \
                    f"icarus.{name.split('.')[1]}" in PACKAGES:
                continue
            found[name] = path
    return found


def imports_of(name: str, path: Path, known: dict[str, Path]) -> set[str]:
    is_package = path.name == "__init__.py"
    package = name if is_package else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            targets = [module] + [f"{module}.{a.name}" for a in node.names]
        for target in targets:
            # the deepest known module the name lies in
            parts = target.split(".")
            while parts and ".".join(parts) not in known:
                parts.pop()
            if parts and ".".join(parts) != name:
                out.add(".".join(parts))
    return out


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_the_walk_finds_a_circle_when_there_is_one():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_the_walk_reads_relative_and_function_level_imports(tmp_path):
    known = {"icarus.race": tmp_path / "race.py", "icarus.tracks": tmp_path / "t/__init__.py",
             "icarus.tracks.batch": tmp_path / "t/batch.py"}
    source = tmp_path / "race.py"
    source.write_text("def f():\n    from .tracks import batch\n")
    assert imports_of("icarus.race", source, known) == {"icarus.tracks", "icarus.tracks.batch"}


def test_no_import_circle_in_the_package():
    known = modules()
    graph = {name: imports_of(name, path, known) for name, path in known.items()}
    cycle = find_cycle(graph)
    assert cycle is None, "import circle: " + " -> ".join(cycle)


def test_flying_a_shipped_pilot_imports_neither_sb3_nor_torch():
    code = ("import sys, icarus\n"
            "from icarus.evaluation import plan_eval, run_eval\n"
            "report, _ = run_eval(plan_eval('pretrained', episodes=1))\n"
            "assert report['episodes'] == 1\n"
            "print(sorted(m for m in ('stable_baselines3', 'torch') if m in sys.modules))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]", proc.stdout
