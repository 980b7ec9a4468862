"""The API reference (``docs/api/build.py``): it builds without warnings and its checks bite."""

from __future__ import annotations

import importlib.util
import inspect
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("pdoc", reason="pdoc is not installed (the docs extra: pip install -e .[docs])")

ROOT = Path(__file__).resolve().parents[1]
BUILD = ROOT / "docs" / "api" / "build.py"


def _builder():
    spec = importlib.util.spec_from_file_location("acil_api_docs_build", BUILD)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_reference_builds_without_warnings(tmp_path):
    out = tmp_path / "api"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, str(BUILD), "--out", str(out), "acgym", "surrogate"],
                          capture_output=True, text=True, cwd=ROOT, env=env, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "; warnings: 0;" in proc.stdout, proc.stdout
    assert proc.stderr == "", proc.stderr
    # the lazily exported names are on the package's page, the classes on their modules' pages
    surrogate_page = (out / "surrogate.html").read_text()
    for name in ("DTWIL", "DTWILConfig", "DTWILResult"):
        assert f'id="{name}"' in surrogate_page
    assert 'id="ActionConstraintWrapper"' in (out / "acgym" / "wrappers.html").read_text()
    assert 'id="Polyhedral"' in (out / "acgym" / "constraints.html").read_text()
    assert (out / "surrogate" / "export.html").is_file() and (out / "index.html").is_file()
    # a package's page lists its submodules although its __all__ names none of them
    assert 'href="acgym/dtw.html"' in (out / "acgym.html").read_text()


def test_broken_references_and_stale_args_are_caught():
    build = _builder()
    import acgym.constraints

    assert build._resolves("~acgym.wrappers.ActionConstraintWrapper", acgym.constraints, None)
    assert build._resolves("Polyhedral.project", acgym.constraints, None)
    assert build._resolves("surrogate.DTWIL", None, None)  # a lazy export
    assert not build._resolves("acgym.wrappers.NoSuchWrapper", acgym.constraints, None)
    assert not build._resolves("NoSuchName", acgym.constraints, None)

    def f(a, b, *, c=1):
        pass

    doc = "Do it.\n\nArgs:\n    a: one.\n    b, c: two,\n        wrapped.\n    d: gone.\n"
    assert build._args_problems(doc, inspect.signature(f)) == [
        "Args names 'd', not a parameter of (a, b, *, c=1)"]
    assert build._args_problems("Args:\n    no colon here\n", inspect.signature(f)) == [
        "malformed Args entry 'no colon here'"]
