"""Imports run one way: the project's packages never import the layers above them, and never an old path.

Layers, bottom up, by package folder: ``wildbench/core`` (formats, geometry, alignment, config parsing, errors,
progress, timing) imports nothing of the project outside itself; ``wildbench/data`` (ingest, synth, datasets,
export) adds only the core; ``reconstructors`` and ``metrics`` import only ``wildbench.core`` of wildbench,
never each other; ``reports`` adds ``metrics``; only ``wildbench/app`` (cli, runner, execute, registry) imports
everything.  The package root ``wildbench`` (its ``__init__``) may be imported by all and imports nothing.

The modules' old paths (``wildbench.sequence``, ``wildbench.cli``, ...) are thin shims for code outside the
project: each still imports and gives the moved module's objects, and no project module (tests and tools
included) imports one.  Read from the source (``ast``), so an import inside a function counts too.
"""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TOPS = ("wildbench", "reconstructors", "metrics", "reports")
#: package (prefix) -> the project packages (prefixes) it may import; the longest matching prefix rules
ALLOWED = {
    "wildbench": (),
    "wildbench.__main__": ("wildbench.app",),
    "wildbench.core": ("wildbench.core",),
    "wildbench.data": ("wildbench.core", "wildbench.data"),
    "wildbench.app": TOPS,
    "reconstructors": ("wildbench.core", "reconstructors"),
    "metrics": ("wildbench.core", "metrics"),
    "reports": ("wildbench.core", "metrics", "reports"),
}
#: old module path (prefix) -> where its code lives now; the old path is a shim
MOVED = {
    **{f"wildbench.{m}": f"wildbench.core.{m}" for m in (
        "alignment", "colmap_model", "config", "errors", "fsutil", "geometry", "gps", "labels", "logs", "progress",
        "run", "sequence", "timing", "trajectory")},
    **{f"wildbench.{m}": f"wildbench.data.{m}" for m in ("datasets", "tiny", "ingest", "synth", "export", "suites")},
    **{f"wildbench.{m}": f"wildbench.app.{m}" for m in ("cli", "runner", "execute", "registry")},
    "metrics.psnr.protocol": "wildbench.core.psnr_protocol",
}
#: folders whose Python files are the project's own code, beside the packages
OTHER_CODE = ("tests", "tools")


def _within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def _moved(name: str) -> str | None:
    """The old prefix ``name`` lies under, or None."""
    return next((old for old in MOVED if _within(name, old)), None)


def _module(path: Path, root: Path) -> str:
    return ".".join(path.relative_to(root).with_suffix("").parts).removesuffix(".__init__")


def _imports(path: Path) -> list[tuple[int, str]]:
    """``(line, name)`` of every absolute import; ``from a import b`` gives ``a.b`` (``b`` may be a module:
    ``from wildbench import registry``)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out += [(node.lineno, node.module if alias.name == "*" else f"{node.module}.{alias.name}")
                    for alias in node.names]
    return out


def _files(root: Path, tops=TOPS) -> list[Path]:
    return [path for top in tops for path in sorted((root / top).rglob("*.py"))]


def back_edges(root: Path) -> list[str]:
    """Every import of a project module under ``root`` that its layer (:data:`ALLOWED`) refuses, as
    ``file:line module -> name``; the shims (old paths) are checked apart."""
    found = []
    for path in _files(root):
        module = _module(path, root)
        if _moved(module):
            continue
        rule = max((p for p in ALLOWED if _within(module, p)), key=len)
        for line, name in _imports(path):
            if name.split(".")[0] not in TOPS or name == "wildbench":
                continue
            if not any(_within(name, ok) for ok in ALLOWED[rule]):
                found.append(f"{path.relative_to(root)}:{line} {module} -> {name}")
    return found


def shim_imports(root: Path) -> list[str]:
    """Every import of an old module path (a shim) by the project's own code under ``root``."""
    found = []
    for path in _files(root, TOPS + OTHER_CODE):
        module = _module(path, root)
        if _moved(module):
            continue
        found += [f"{path.relative_to(root)}:{line} {module} -> {name}" for line, name in _imports(path)
                  if _moved(name)]
    return found


def _shims(root: Path) -> dict[str, tuple[Path, str]]:
    """Old module name -> (its shim file, the new module name), of every shim under ``root``."""
    out = {}
    for path in _files(root):
        module = _module(path, root)
        old = _moved(module)
        if old:
            out[module] = (path, MOVED[old] + module[len(old):])
    return out


def test_the_project_imports_one_way():
    assert back_edges(ROOT) == []


def test_no_project_module_imports_an_old_path():
    assert shim_imports(ROOT) == []


def test_a_planted_back_edge_is_found(tmp_path):
    for folder in ("wildbench", "wildbench/core", "wildbench/data", "wildbench/app", "wildbench/cli",
                   "reconstructors", "metrics", "reports", "tests"):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "__init__.py").write_text("")
    (tmp_path / "wildbench" / "core" / "geometry.py").write_text("from wildbench.core.errors import InputError\n"
                                                                 "from wildbench.app.cli import main\n")
    (tmp_path / "wildbench" / "data" / "tiny.py").write_text("import wildbench\nfrom metrics.psnr import psnr\n")
    (tmp_path / "wildbench" / "app" / "run.py").write_text("from reports.build import collect\n"
                                                           "from wildbench import registry\n")
    (tmp_path / "reconstructors" / "solver.py").write_text("def f():\n    from metrics.align import umeyama\n")
    (tmp_path / "metrics" / "score.py").write_text("from reconstructors.base import Reconstructor\n")
    (tmp_path / "reports" / "plots.py").write_text("from metrics.align import align\n"
                                                   "from wildbench.data import datasets\n")
    (tmp_path / "tests" / "test_x.py").write_text("from wildbench.sequence import Sequence\n")
    (tmp_path / "wildbench" / "cli" / "run_cmd.py").write_text("from reports.build import collect\n")  # a shim
    found = back_edges(tmp_path)
    assert found == ["wildbench/core/geometry.py:2 wildbench.core.geometry -> wildbench.app.cli.main",
                     "wildbench/data/tiny.py:2 wildbench.data.tiny -> metrics.psnr.psnr",
                     "reconstructors/solver.py:2 reconstructors.solver -> metrics.align.umeyama",
                     "metrics/score.py:1 metrics.score -> reconstructors.base.Reconstructor",
                     "reports/plots.py:2 reports.plots -> wildbench.data.datasets"], found
    assert shim_imports(tmp_path) == ["wildbench/app/run.py:2 wildbench.app.run -> wildbench.registry",
                                      "tests/test_x.py:1 tests.test_x -> wildbench.sequence.Sequence"]


def test_every_old_path_gives_the_moved_module():
    shims = _shims(ROOT)
    assert set(MOVED) <= set(shims), sorted(set(MOVED) - set(shims))
    for old, (path, new) in shims.items():
        assert ast.get_docstring(ast.parse(path.read_text())).startswith("Kept for old imports"), path
        assert {name for _, name in _imports(path)} <= {"sys", new}, path  # thin: the moved module, nothing else
        moved, kept = importlib.import_module(new), importlib.import_module(old)
        if path.name == "__init__.py" and kept is not moved:  # a package keeps its folder for its submodules
            assert all(getattr(kept, n) is getattr(moved, n) for n in vars(moved) if not n.startswith("__")), old
        else:
            assert kept is moved, old


def test_old_paths_imported_first_load_no_module_twice():
    """In a fresh interpreter, old names first, then the new ones: the same objects, no file loaded twice."""
    code = ("import sys, wildbench.ingest.core as a, wildbench.sequence as s\n"
            "from wildbench.ingest import readers\n"
            "from wildbench.cli import main\n"
            "import wildbench.data.ingest.core as b, wildbench.core.sequence as t, wildbench.app.cli as c\n"
            "from wildbench.data.ingest.readers import READERS\n"
            "assert a is b and s is t and main is c.main and readers.READERS is READERS\n"
            "files = [m.__file__ for m in {id(m): m for m in sys.modules.values()}.values()\n"
            "         if (getattr(m, '__file__', None) or '').startswith(sys.argv[1])]\n"
            "assert len(files) == len(set(files)), sorted(f for f in files if files.count(f) > 1)\n"
            "print('ok')")
    out = subprocess.run([sys.executable, "-c", code, str(ROOT)], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


@pytest.mark.parametrize("module", ["wildbench.app.runner.worker", "wildbench.runner.worker"])
def test_the_worker_runs_under_its_old_name_too(module, tmp_path):
    out = subprocess.run([sys.executable, "-m", module, str(tmp_path / "task.json")], capture_output=True,
                         text=True, cwd=ROOT, timeout=120)
    assert out.returncode == 1 and "FileNotFoundError" in out.stderr and "task.json" in out.stderr, out.stderr
