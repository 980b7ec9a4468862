"""The package layering: ``acgym`` at the bottom, ``surrogate`` and ``baselines`` as peers over
it, ``acil`` on top; no library module or test imports a script."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OURS = ("acgym", "surrogate", "baselines", "acil")
#: package -> the packages of ours it may import (besides itself)
ALLOWED = {"acgym": set(), "surrogate": {"acgym"}, "baselines": {"acgym"},
           "acil": {"acgym", "surrogate", "baselines"}}


def _imports(path: Path) -> list[tuple[int, str]]:
    """``(line, top-level module)`` of every import in ``path``, lazy ones included."""
    return _imports_of(ast.parse(path.read_text(), filename=str(path)))


def _imports_of(tree: ast.AST) -> list[tuple[int, str]]:
    """``(line, top-level module)`` of every import below ``tree``."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name.split(".")[0]) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.lineno, node.module.split(".")[0]))
    return out


def _modules(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("package", OURS)
def test_no_import_goes_up_or_sideways(package):
    bad = [f"{path.relative_to(ROOT)}:{line} imports {top}"
           for path in _modules(package) for line, top in _imports(path)
           if top in OURS and top != package and top not in ALLOWED[package]]
    assert not bad, "layering broken:\n" + "\n".join(bad)


@pytest.mark.parametrize("folder", [*OURS, "tests"])
def test_nothing_imports_a_script(folder):
    bad = [f"{path.relative_to(ROOT)}:{line}" for path in sorted((ROOT / folder).rglob("*.py"))
           for line, top in _imports(path) if top == "scripts"]
    bad += [str(path.relative_to(ROOT)) for path in sorted((ROOT / folder).rglob("*.py"))
            if path.name != "test_layering.py"
            and ("load_script(" in path.read_text() or "/ \"scripts\"" in path.read_text())]
    assert not bad, "library code or tests reach into scripts/:\n" + "\n".join(bad)


@pytest.mark.parametrize("package", OURS)
def test_no_import_of_ours_is_silenced(package):
    """A broken import of our own modules is an error, never ``except ImportError: pass``."""
    bad = []
    for path in _modules(package):
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.Try):
                continue
            ours = [top for stmt in node.body for _, top in _imports_of(stmt) if top in OURS]
            catches = any(isinstance(h.type, ast.Name) and h.type.id in (
                "ImportError", "ModuleNotFoundError") for h in node.handlers)
            if ours and catches:
                bad.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not bad, "imports of our modules inside try/except ImportError:\n" + "\n".join(bad)


def test_the_checker_sees_a_back_edge(tmp_path):
    """The walker finds a lazy import inside a function (what a back-edge usually is)."""
    path = tmp_path / "m.py"
    path.write_text("def f():\n    from baselines.bc import BC\n    return BC\n")
    assert _imports(path) == [(2, "baselines")]
