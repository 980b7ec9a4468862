"""Build the HTML API reference of acgym, surrogate, baselines and acil from their docstrings.

    python docs/api/build.py                      # all four packages into site/api/
    python docs/api/build.py --out DIR surrogate  # one package

Needs the ``docs`` extra (``pip install -e ".[docs]"``: pdoc). Open ``site/api/index.html``.

The generator is pdoc: one small pure-Python package, no configuration file, Google-style
docstrings and Sphinx roles (``:class:`DTWIL```, ``:func:`~acgym.dtw.d_dtw```) understood as
they are written; a role's target becomes a link when it is documented. pdoc has no strict
mode and leaves a reference it cannot resolve as plain text, so this script makes the checks
itself and exits with status 1 when any of them fails:

* every Python warning pdoc raises (a module that fails to import, an ``__all__`` entry that
  does not resolve, an annotation it cannot parse) and every Python warning raised from our own
  modules while they are imported;
* every Sphinx-role reference (``:class:``, ``:func:``, ``:meth:``, ``:mod:``, ``:attr:``,
  ``:data:``, ``:exc:``, ``:obj:``) in a documented docstring resolves to an object: in the
  enclosing class, in the object's module, or as an importable dotted name;
* every name in an ``Args:`` section is a parameter of the documented signature, and every
  entry there reads ``name (type): description`` (or ``name, name: description``).

Every public module is documented (a module or package whose name starts with ``_`` is left
out). A package's ``__all__`` decides which of its names its page shows; the names that
``surrogate`` and ``baselines`` import lazily (module ``__getattr__``) are resolved here before
rendering, so their pages show them. Importing the modules starts no work beyond imports;
robosuite's and other libraries' log messages are silenced for the build, and Python warnings
raised inside third-party packages are counted but do not fail it.
"""

from __future__ import annotations

import argparse
import builtins
import importlib
import importlib.util
import inspect
import logging
import os
import pkgutil
import re
import shutil
import sys
import time
import warnings
from pathlib import Path

PACKAGES = ("acgym", "surrogate", "baselines", "acil")
ROOT = Path(__file__).resolve().parents[2]

_ROLE = re.compile(r"(?::py)?:(mod|func|data|const|class|meth|attr|exc|obj):`([^`]+)`")
_ARGS_HEADER = re.compile(r"^(Args|Arguments|Parameters|Params):\s*$")
_NAME = r"\*{0,2}[A-Za-z_][A-Za-z0-9_]*"
# "name (type): text", or several parameters described together: "lower, upper: text"
_ARGS_ITEM = re.compile(rf"^({_NAME}(?:\s*,\s*{_NAME})*)\s*(\([^)]*\))?\s*:(\s|$)")


def public_modules(package: str) -> list[str]:
    """``package`` and all its submodules whose dotted names have no ``_``-prefixed part."""
    spec = importlib.util.find_spec(package)
    if spec is None:
        raise SystemExit(f"build.py: cannot find package {package!r}; install ACIL first")
    names = [package]
    for info in pkgutil.iter_modules(spec.submodule_search_locations or [], package + "."):
        if info.name.rpartition(".")[2].startswith("_"):
            continue
        names += public_modules(info.name) if info.ispkg else [info.name]
    return names


def _lookup(scope, parts: list[str]) -> bool:
    """Whether ``scope.parts[0].parts[1]...`` exists (the last part may be an instance
    attribute of a class)."""
    obj = scope
    for i, part in enumerate(parts):
        try:
            obj = getattr(obj, part)
        except Exception:
            last = i == len(parts) - 1
            return last and inspect.isclass(obj) and part in _instance_attributes(obj)
    return True


def _resolves(target: str, module, cls) -> bool:
    """Whether a role's target names an object: in ``cls``, in ``module``, or importable."""
    target = target.strip().lstrip("~").removesuffix("()")
    if "<" in target:  # "text <target>"
        target = target.rpartition("<")[2].rstrip(">").strip()
    if target.startswith("."):
        target = target.lstrip(".")
        if cls is None and module is not None and _lookup(module, target.split(".")):
            return True
    parts = target.split(".")
    if not all(p.isidentifier() for p in parts):
        return False
    if cls is not None and _lookup(cls, parts):
        return True
    if module is not None and _lookup(module, parts):
        return True
    if _lookup(builtins, parts):
        return True
    for i in range(len(parts), 0, -1):
        name = ".".join(parts[:i])
        try:
            mod = importlib.import_module(name)
        except Exception:
            continue
        return _lookup(mod, parts[i:])
    return False


def _instance_attributes(cls) -> set[str]:
    """Names a class or its bases declare (annotations) or set on ``self`` in their source."""
    names: set[str] = set()
    for base in inspect.getmro(cls):
        names.update(getattr(base, "__annotations__", {}))
        try:
            source = inspect.getsource(base)
        except (OSError, TypeError):
            continue
        names.update(re.findall(r"self\.([A-Za-z_][A-Za-z0-9_]*)\s*(?::[^=\n]*)?=[^=]", source))
    return names


def _args_problems(docstring: str, signature: inspect.Signature | None) -> list[str]:
    """Entries of the ``Args:`` sections that are malformed or name no parameter."""
    if signature is None:
        return []
    params = signature.parameters
    takes_kwargs = any(p.kind is p.VAR_KEYWORD for p in params.values())
    problems = []
    lines = docstring.splitlines()
    i = 0
    while i < len(lines):
        if not _ARGS_HEADER.match(lines[i]):
            i += 1
            continue
        i += 1
        indent = None
        while i < len(lines):
            line = lines[i]
            i += 1
            if not line.strip():
                continue
            depth = len(line) - len(line.lstrip())
            if depth == 0:
                i -= 1
                break
            indent = depth if indent is None else indent
            if depth != indent:
                continue  # an entry's continuation line
            match = _ARGS_ITEM.match(line.strip())
            if match is None:
                problems.append(f"malformed Args entry {line.strip()[:60]!r}")
            elif not takes_kwargs:
                for name in re.split(r"\s*,\s*", match.group(1)):
                    if name.lstrip("*") not in params:
                        problems.append(f"Args names {name!r}, not a parameter of {signature}")
    return problems


def _signature(obj) -> inspect.Signature | None:
    try:
        return inspect.signature(obj)
    except (TypeError, ValueError):
        return None


def check_docstrings(all_modules: dict) -> list[str]:
    """Broken role references and Args entries in the documented objects' own docstrings."""
    import pdoc.doc

    problems: list[str] = []
    seen: set[tuple[str, str]] = set()

    def visit(doc, module, cls) -> None:
        key = doc.taken_from
        name = key[1].rpartition(".")[2]
        if key in seen or (name.startswith("_") and not name.startswith("__")):
            return  # done, or private: pdoc does not render it
        seen.add(key)
        # the module that holds the object (a variable's taken_from can name e.g. ``types``)
        home = sys.modules.get(key[0]) if key[0].split(".")[0] in PACKAGES else None
        home = home or module
        where = f"{key[0]}.{key[1]}" if key[1] else key[0]
        if isinstance(doc, (pdoc.doc.Function, pdoc.doc.Class)):
            text = inspect.cleandoc(getattr(doc.obj, "__doc__", None) or "")  # not inherited
        else:
            text = doc.docstring or ""
        scope = doc.obj if isinstance(doc, pdoc.doc.Class) else cls
        for role, target in _ROLE.findall(text):
            if not _resolves(target, home, scope):
                problems.append(f"{where}: :{role}:`{target}` does not resolve")
        if isinstance(doc, pdoc.doc.Function):
            problems.extend(f"{where}: {p}" for p in _args_problems(text, _signature(doc.obj)))
        elif isinstance(doc, pdoc.doc.Class):
            problems.extend(f"{where}: {p}" for p in _args_problems(text, _signature(doc.obj)))
            for member in doc.own_members:
                visit(member, module, doc.obj)

    for mod_doc in all_modules.values():
        visit(mod_doc, mod_doc.obj, None)
        for member in mod_doc.own_members:
            if not isinstance(member, pdoc.doc.Module):
                visit(member, mod_doc.obj, None)
    return problems


def _resolve_lazy_exports(module) -> None:
    """Put names that a module's ``__getattr__`` provides for its ``__all__`` into its namespace,
    so that pdoc, which reads the module's ``__dict__``, documents them."""
    if not callable(module.__dict__.get("__getattr__")):
        return
    for name in getattr(module, "__all__", ()):
        if name not in module.__dict__:
            setattr(module, name, getattr(module, name))


def _support_sphinx_tilde() -> None:
    """``:class:`~a.b.C``` (Sphinx: show ``C``) is rendered as a link to ``a.b.C``."""
    import pdoc.docstrings

    convert_rst = pdoc.docstrings.rst
    tilde = re.compile(r"((?::py)?:(?:mod|func|data|const|class|meth|attr|exc|obj):`)~")

    def rst(contents: str, source_file):
        return convert_rst(tilde.sub(r"\1", contents), source_file)

    pdoc.docstrings.rst = rst


def _clear(out: Path) -> None:
    """Empty ``out`` if it holds an earlier build; refuse any other non-empty folder."""
    if out.is_dir() and any(out.iterdir()):
        if not (out / "index.html").is_file() or not (out / "search.js").is_file():
            raise SystemExit(f"build.py: {out} is not empty and holds no earlier API reference; "
                             "pass another --out")
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)


def build(packages: list[str], out: Path) -> tuple[list[str], int]:
    """Render the reference into ``out`` (emptied first); return the problems found and the
    number of third-party warnings ignored."""
    import pdoc
    import pdoc.doc
    import pdoc.render

    pdoc_dir = str(Path(pdoc.__file__).parent) + os.sep
    ours = tuple(str(Path(loc)) + os.sep for p in PACKAGES
                 for loc in importlib.util.find_spec(p).submodule_search_locations)
    problems: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        names = [m for p in packages for m in public_modules(p)]
        all_modules = {}
        for name in names:
            try:
                all_modules[name] = pdoc.doc.Module.from_name(name)
            except RuntimeError as e:
                problems.append(f"{name}: {e}: {e.__cause__!r}")
        for mod_doc in all_modules.values():
            _resolve_lazy_exports(mod_doc.obj)
            # a package's page lists all its public submodules, not only those in its __all__
            if mod_doc.is_package:
                mod_doc.submodules = [d for n, d in all_modules.items()
                                      if n.rpartition(".")[0] == mod_doc.modulename]
        _support_sphinx_tilde()
        pdoc.render.configure(docformat="google", footer_text="ACIL API reference",
                              show_source=True)
        for mod_doc in all_modules.values():
            page = out / f"{mod_doc.fullname.replace('.', '/')}.html"
            page.parent.mkdir(parents=True, exist_ok=True)
            page.write_text(pdoc.render.html_module(mod_doc, all_modules), encoding="utf-8")
        (out / "index.html").write_text(pdoc.render.html_index(all_modules), encoding="utf-8")
        (out / "search.js").write_text(pdoc.render.search_index(all_modules), encoding="utf-8")
        problems += check_docstrings(all_modules)
    ignored = 0
    for w in caught:
        if w.filename.startswith(pdoc_dir) or w.filename.startswith(ours):
            problems.append(f"warning: {w.category.__name__}: {w.message} "
                            f"({w.filename}:{w.lineno})")
        else:
            ignored += 1
    return problems, ignored


def main(argv: list[str] | None = None) -> int:
    """The command line; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("packages", nargs="*", metavar="PACKAGE",
                        help=f"packages to document: any of {', '.join(PACKAGES)} (default: all)")
    parser.add_argument("--out", type=Path, default=ROOT / "site" / "api",
                        help="output folder (default: site/api)")
    args = parser.parse_args(argv)
    unknown = sorted(set(args.packages) - set(PACKAGES))
    if unknown:
        parser.error(f"unknown package(s) {', '.join(unknown)}; choose from {', '.join(PACKAGES)}")
    try:
        import pdoc  # noqa: F401
    except ImportError:
        print('build.py: pdoc is not installed; pip install -e ".[docs]"', file=sys.stderr)
        return 2
    # glfw, imported by mujoco, runs Python in a subprocess to check its library's version,
    # which pdoc would replace by ``echo`` (and the import would fail); our modules run none
    os.environ.setdefault("PDOC_ALLOW_EXEC", "1")
    logging.disable(logging.WARNING)  # robosuite logs warnings on import; not docs problems
    start = time.perf_counter()
    _clear(args.out)
    problems, ignored = build(args.packages or list(PACKAGES), args.out)
    seconds = time.perf_counter() - start
    for problem in problems:
        print(problem, file=sys.stderr)
    pages = sum(1 for _ in args.out.rglob("*.html"))
    print(f"API reference: {pages} pages in {args.out} ({seconds:.0f} s); warnings: "
          f"{len(problems)}; third-party warnings ignored: {ignored}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
