"""Ordinary Python habits, read from the repository's sources with ``ast`` (issue 27):

- no module edits ``sys.path`` (benchmarks and research run as ``python -m benchmarks.NAME`` /
  ``python -m research.NAME`` from the checkout root, scripts need the installed package, a test
  loads a script by its path with importlib);
- no module imports a test module (shared test helpers live in ``tests/helpers.py`` and
  ``tests/conftest.py``);
- no module of ``manipcal/`` uses a private name (leading underscore) of another of its modules;
- no function of ``manipcal/`` is longer than :data:`MAX_FUNCTION_LINES` lines, except those of
  :data:`LONG_FUNCTIONS`, which may not grow.
"""
from __future__ import annotations

import ast
import functools
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PKG = REPO / "manipcal"
#: Folders never read: version control, caches, virtual environments a run may leave behind.
SKIP_DIRS = {".git", "__pycache__", ".venv", "venv", "build", "dist", ".pytest_cache", ".hypothesis"}


def _sources(root: Path = REPO) -> list[Path]:
    """Every ``.py`` file under ``root`` (skipped folders aside), sorted."""
    return sorted(p for p in root.rglob("*.py")
                  if not SKIP_DIRS.intersection(p.relative_to(REPO).parts) and ".egg-info" not in str(p))


@functools.lru_cache(maxsize=None)
def _parse(path: Path) -> ast.Module:
    """The syntax tree of ``path`` (parsed once for all the checks; the checks only read it)."""
    return ast.parse(path.read_text(encoding="utf-8"), str(path))


def _where(path: Path, node: ast.AST) -> str:
    return f"{path.relative_to(REPO) if path.is_relative_to(REPO) else path}:{node.lineno}"


# -- sys.path -------------------------------------------------------------------------------------

def _is_sys_path(node: ast.AST, sys_names: set[str], path_names: set[str]) -> bool:
    """``node`` is ``sys.path`` (``sys`` under any alias) or a name bound to it by ``from sys import path``."""
    if isinstance(node, ast.Attribute) and node.attr == "path":
        return isinstance(node.value, ast.Name) and node.value.id in sys_names
    return isinstance(node, ast.Name) and node.id in path_names


def sys_path_edits(path: Path) -> list[str]:
    """Where ``path`` changes the interpreter's import path: a mutating method of ``sys.path``,
    an assignment to it or to one of its items, or ``site.addsitedir``."""
    tree = _parse(path)
    sys_names, path_names, site_names, addsitedir_names = set(), set(), set(), set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name == "sys":
                    sys_names.add(a.asname or "sys")
                elif a.name == "site":
                    site_names.add(a.asname or "site")
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module in ("sys", "site"):
            for a in node.names:
                if node.module == "sys" and a.name == "path":
                    path_names.add(a.asname or "path")
                elif node.module == "site" and a.name == "addsitedir":
                    addsitedir_names.add(a.asname or "addsitedir")
    found = []
    mutators = {"insert", "append", "extend", "remove", "pop", "clear", "reverse", "sort", "__setitem__",
                "__delitem__", "__iadd__"}
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            if isinstance(f, ast.Attribute) and f.attr in mutators and _is_sys_path(f.value, sys_names, path_names):
                found.append(f"{_where(path, node)}: sys.path.{f.attr}(...)")
            elif ((isinstance(f, ast.Attribute) and f.attr == "addsitedir" and isinstance(f.value, ast.Name)
                   and f.value.id in site_names) or (isinstance(f, ast.Name) and f.id in addsitedir_names)):
                found.append(f"{_where(path, node)}: site.addsitedir(...)")
        elif isinstance(node, (ast.Assign, ast.AugAssign, ast.AnnAssign, ast.Delete)):
            targets = node.targets if isinstance(node, (ast.Assign, ast.Delete)) else [node.target]
            for t in targets:
                inner = t.value if isinstance(t, ast.Subscript) else t
                if _is_sys_path(inner, sys_names, path_names) and not (isinstance(t, ast.Name)
                                                                       and isinstance(node, ast.Assign)
                                                                       and t.id in path_names):
                    found.append(f"{_where(path, node)}: assignment to sys.path")
    return found


def test_sys_path_edits_are_found(tmp_path):
    """The check itself: each way of editing the import path is caught, reading it is not."""
    cases = {
        "import sys\nsys.path.insert(0, 'x')\n": 1,
        "import sys as s\ns.path.append('x')\n": 1,
        "from sys import path\npath.insert(0, 'x')\n": 1,
        "import sys\nsys.path[:0] = ['x']\n": 1,
        "import sys\nsys.path += ['x']\n": 1,
        "import site\nsite.addsitedir('x')\n": 1,
        "import sys\nprint(sys.path, 'x' in sys.path)\np = list(sys.path)\np.insert(0, 'x')\n": 0,
        "s = 'sys.path.insert(0, x)'\n": 0,
    }
    for k, (text, n) in enumerate(cases.items()):
        src = tmp_path / f"m{k}.py"   # one file per case: the trees are cached by path
        src.write_text(text)
        assert len(sys_path_edits(src)) == n, text


def test_no_sys_path_edits():
    found = [hit for p in _sources() for hit in sys_path_edits(p)]
    assert not found, ("sys.path edited (run benchmarks/research as `python -m benchmarks.NAME` from the "
                       "checkout root, load a script with importlib from its path):\n" + "\n".join(found))


# -- test modules ---------------------------------------------------------------------------------

TEST_MODULES = {p.stem for p in (REPO / "tests").glob("test_*.py")}


def imports_of_test_modules(path: Path) -> list[str]:
    """Where ``path`` imports one of tests/test_*.py (by name or by its file)."""
    found = []
    for node in ast.walk(_parse(path)):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant):
            # importlib.import_module("test_x"), spec_from_file_location(..., "tests/test_x.py")
            names = [str(a.value) for a in node.args if isinstance(a, ast.Constant) and isinstance(a.value, str)]
            names = [Path(n).stem for n in names if n.endswith(".py")] + [
                n for n in names if n in TEST_MODULES and getattr(node.func, "attr", "") == "import_module"]
        for name in names:
            if name.split(".")[0] in TEST_MODULES:
                found.append(f"{_where(path, node)}: imports {name}")
    return found


def test_no_module_imports_a_test_module():
    found = [hit for p in _sources() for hit in imports_of_test_modules(p)]
    assert not found, ("a test module imported (move the shared piece to tests/helpers.py, or to the "
                       "library when it is a simulation scenario):\n" + "\n".join(found))


# -- private names across manipcal/ -------------------------------------------------------------

def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _absolute(module: str | None, level: int, here: str, is_package: bool) -> str:
    if level == 0:
        return module or ""
    base = here.split(".") if is_package else here.split(".")[:-1]
    base = base[: len(base) - level + 1]
    return ".".join(base + ([module] if module else []))


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_imports(path: Path, root: Path = REPO) -> list[str]:
    """Where a module of manipcal/ (under ``root``) imports a private name of another one, or
    reads ``mod._name`` of a manipcal module it imported."""
    here = _module_name(path, root)
    is_package = path.name == "__init__.py"
    tree = _parse(path)
    found, module_aliases = [], {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            src = _absolute(node.module, node.level, here, is_package)
            if not src.startswith("manipcal"):
                continue
            for a in node.names:
                sub = f"{src}.{a.name}"
                if _private(a.name):
                    found.append(f"{_where(path, node)}: from {src} import {a.name}")
                elif (root / Path(*sub.split("."))).with_suffix(".py").is_file() or \
                        (root / Path(*sub.split(".")) / "__init__.py").is_file():
                    module_aliases[a.asname or a.name] = sub
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("manipcal") and a.asname:
                    module_aliases[a.asname] = a.name
                    if any(_private(part) for part in a.name.split(".")[1:]):
                        found.append(f"{_where(path, node)}: import {a.name}")
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and _private(node.attr) and isinstance(node.value, ast.Name)
                and node.value.id in module_aliases and module_aliases[node.value.id] != here):
            found.append(f"{_where(path, node)}: {module_aliases[node.value.id]}.{node.attr}")
    return found


def test_private_imports_are_found(tmp_path):
    """The check itself, on a throw-away package laid out like manipcal/."""
    pkg = tmp_path / "manipcal"
    (pkg / "sub").mkdir(parents=True)
    for f in ("__init__.py", "a.py", "sub/__init__.py", "sub/b.py"):
        (pkg / f).write_text("")
    cases = {
        "from .a import _x\n": 1,
        "from manipcal.a import _x, y\n": 1,
        "from . import a\na._x()\n": 1,
        "from .a import __version__, y\n": 0,
        "import numpy as np\nnp._x\n": 0,
    }
    for k, (text, n) in enumerate(cases.items()):
        src = pkg / f"b{k}.py"   # one file per case: the trees are cached by path
        src.write_text(text)
        assert len(private_imports(src, tmp_path)) == n, text
    (pkg / "sub" / "b.py").write_text("from ..a import _y\nfrom .. import a\na._z\n")
    assert len(private_imports(pkg / "sub" / "b.py", tmp_path)) == 2


def test_no_private_name_imported_across_manipcal_modules():
    found = [hit for p in _sources(PKG) for hit in private_imports(p)]
    assert not found, ("a private name used across modules of manipcal/ (make it public, with a docstring, "
                       "or move it where it belongs):\n" + "\n".join(found))


# -- function lengths ---------------------------------------------------------------------------

#: Longest function of manipcal/ [lines, ``def`` to last line, decorators aside] (issue 27: "No
#: function in manipcal/ is longer than 80 lines, except the argument parser's declarations").
MAX_FUNCTION_LINES = 80

#: The functions still longer, ``path::qualified name`` -> their length [lines] when listed. Each
#: may shrink, never grow. ``build_parser`` is the argument parser's declarations, allowed by the
#: issue whatever their length (it grows with every option); the others are being split on other branches of issue 27 (the pipelines, the search,
#: the arm fit and simulation, the mobile base's diagnosis and session, the mobile manipulator,
#: the fleet prior): remove an entry once its function is within the limit.
LONG_FUNCTIONS = {
    "manipcal/__main__.py::build_parser": float("inf"),
}


def function_lengths(path: Path, root: Path = REPO) -> dict[str, int]:
    """Every function and method of ``path``: ``path::qualified name`` (``Class.method``,
    ``outer.inner``) -> its length [lines], ``end_lineno - lineno + 1`` (a name defined twice:
    the longer)."""
    rel = path.relative_to(root).as_posix() if path.is_relative_to(root) else str(path)
    out: dict[str, int] = {}

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                key = f"{rel}::{prefix}{child.name}"
                out[key] = max(out.get(key, 0), child.end_lineno - child.lineno + 1)
                visit(child, f"{prefix}{child.name}.")
            elif isinstance(child, ast.ClassDef):
                visit(child, f"{prefix}{child.name}.")
            else:                       # the bodies of if / try / with: same scope
                visit(child, prefix)

    visit(_parse(path), "")
    return out


def long_functions(lengths: dict[str, int], allowed: dict[str, int],
                   limit: int = MAX_FUNCTION_LINES) -> list[str]:
    """What breaks the length rule: a function over ``limit`` lines not in ``allowed``, or one of
    ``allowed`` longer than its entry says."""
    found = []
    for key, n in sorted(lengths.items()):
        if n > limit and key not in allowed:
            found.append(f"{key}: {n} lines (at most {limit}: split it into helpers of one purpose each)")
        elif key in allowed and n > allowed[key]:
            found.append(f"{key}: {n} lines, grew from {allowed[key]} (allowed to shrink, never to grow)")
    return found


def test_function_lengths_are_measured(tmp_path):
    """The check itself: lengths from ``def`` to the last line, methods and nested functions by
    their qualified names, the allowance of a listed function and its growth."""
    src = tmp_path / "m.py"
    src.write_text("@decorated\n"
                   "def f():\n"
                   "    def inner():\n"
                   "        return 1\n"
                   "    return inner\n"
                   "\n"
                   "class C:\n"
                   "    if True:\n"
                   "        async def m(self):\n"
                   "            pass\n")
    lengths = function_lengths(src, tmp_path)
    assert lengths == {"m.py::f": 4, "m.py::f.inner": 2, "m.py::C.m": 2}
    assert long_functions(lengths, {}, limit=4) == []
    assert long_functions(lengths, {}, limit=3) == [
        "m.py::f: 4 lines (at most 3: split it into helpers of one purpose each)"]
    assert long_functions(lengths, {"m.py::f": 4}, limit=3) == []
    assert long_functions(lengths, {"m.py::f": 3}, limit=1) == [
        "m.py::C.m: 2 lines (at most 1: split it into helpers of one purpose each)",
        "m.py::f: 4 lines, grew from 3 (allowed to shrink, never to grow)",
        "m.py::f.inner: 2 lines (at most 1: split it into helpers of one purpose each)"]


def test_no_function_of_manipcal_is_longer_than_80_lines():
    lengths = {k: n for p in _sources(PKG) for k, n in function_lengths(p).items()}
    found = long_functions(lengths, LONG_FUNCTIONS)
    assert not found, "functions too long (issue 27):\n" + "\n".join(found)


def test_the_long_function_list_is_current():
    """Every entry of :data:`LONG_FUNCTIONS` names a function that is still over the limit."""
    lengths = {k: n for p in _sources(PKG) for k, n in function_lengths(p).items()}
    stale = [f"{k}: {'gone' if k not in lengths else f'{lengths[k]} lines'}" for k in LONG_FUNCTIONS
             if lengths.get(k, 0) <= MAX_FUNCTION_LINES]
    assert not stale, "remove from LONG_FUNCTIONS (renamed, removed, or now within the limit):\n" + "\n".join(stale)
