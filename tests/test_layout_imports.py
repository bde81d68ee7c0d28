"""Imports run one way: the project's packages never import the layers above them.

Layers, bottom up: the core modules of ``wildbench`` (formats, geometry, alignment, config parsing, errors,
progress, timing) import nothing of the project but each other; ``reconstructors`` and ``metrics`` import
only ``wildbench`` below the command line and runner, never each other; ``reports`` adds ``metrics``; only
``wildbench.cli``, ``wildbench.runner`` and ``wildbench.execute`` import everything.  Read from the source
(``ast``), so an import inside a function counts too.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CORE = ("wildbench.alignment", "wildbench.config", "wildbench.errors", "wildbench.geometry", "wildbench.trajectory",
        "wildbench.sequence", "wildbench.fsutil", "wildbench.progress", "wildbench.timing", "wildbench.labels",
        "wildbench.gps")
APP = ("wildbench.cli", "wildbench.runner", "wildbench.execute")
#: package (prefix) -> the project modules (prefixes) it must not import
FORBIDDEN = {
    **{core: ("wildbench", "reconstructors", "metrics", "reports") for core in CORE},
    "reconstructors": ("metrics", "reports", *APP),
    "metrics": ("reconstructors", "reports", *APP),
    "reports": ("reconstructors", *APP),
}
ALLOWED_IN_CORE = CORE + ("wildbench",)  # core modules may import each other and the package itself


def _within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def _imports(path: Path) -> list[tuple[int, str]]:
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.lineno, node.module))
    return out


def back_edges(root: Path) -> list[str]:
    """Every import under ``root`` that a rule of :data:`FORBIDDEN` refuses, as ``file:line module -> name``."""
    found = []
    for top in ("wildbench", "reconstructors", "metrics", "reports"):
        for path in sorted((root / top).rglob("*.py")):
            module = ".".join(path.relative_to(root).with_suffix("").parts).removesuffix(".__init__")
            rules = [(p, banned) for p, banned in FORBIDDEN.items() if _within(module, p)]
            for line, name in _imports(path):
                for prefix, banned in rules:
                    if prefix in CORE and any(_within(name, ok) and (ok != "wildbench" or name == "wildbench")
                                              for ok in ALLOWED_IN_CORE):
                        continue
                    if any(_within(name, b) for b in banned):
                        found.append(f"{path.relative_to(root)}:{line} {module} -> {name}")
    return found


def test_the_project_imports_one_way():
    assert back_edges(ROOT) == []


def test_a_planted_back_edge_is_found(tmp_path):
    for top in ("wildbench", "reconstructors", "metrics", "reports"):
        (tmp_path / top).mkdir()
        (tmp_path / top / "__init__.py").write_text("")
    (tmp_path / "wildbench" / "geometry.py").write_text("from wildbench.errors import InputError\n"
                                                        "from wildbench.cli import main\n")
    (tmp_path / "reconstructors" / "solver.py").write_text("def f():\n    from metrics.align import umeyama\n")
    (tmp_path / "metrics" / "score.py").write_text("from reconstructors.base import Reconstructor\n")
    found = back_edges(tmp_path)
    assert found == ["wildbench/geometry.py:2 wildbench.geometry -> wildbench.cli",
                     "reconstructors/solver.py:2 reconstructors.solver -> metrics.align",
                     "metrics/score.py:1 metrics.score -> reconstructors.base"], found
