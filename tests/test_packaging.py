"""The built wheel works anywhere: installed into a fresh venv, run from a folder outside the checkout.

The venv sees the already installed dependencies (this interpreter's site folders) and the wheel
is installed with ``--no-deps --no-index``, so the test needs no network beyond what building the
wheel takes (setuptools, from the registry or pip's cache, when the environment lacks a
``bdist_wheel``).
"""
from __future__ import annotations

import json
import os
import shutil
import site
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

REPO = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())


def test_package_list_holds_every_code_package():
    """pyproject's explicit package list (needed for the data mapping) misses no subpackage."""
    listed = set(PYPROJECT["tool"]["setuptools"]["packages"])
    code = {".".join(p.parent.relative_to(REPO).parts) for p in (REPO / "manipcal").rglob("__init__.py")}
    data = set(PYPROJECT["tool"]["setuptools"]["package-dir"])
    assert listed == code | data
    for pkg, folder in PYPROJECT["tool"]["setuptools"]["package-dir"].items():
        assert (REPO / folder).is_dir(), (pkg, folder)
        assert not (REPO / Path(*pkg.split("."))).exists(), f"{pkg}: a second copy inside manipcal/"


def _dist_names(requirements) -> set[str]:
    import re

    return {re.split(r"[<>=!~;\[ ]", r, maxsplit=1)[0].strip().lower() for r in requirements}


def test_declared_dependencies_cover_every_import():
    """Every third-party module manipcal imports is a declared dependency; one of an optional
    extra (``ros``) only inside a function, so that importing manipcal never needs it."""
    import ast

    # import name -> distribution name where they differ
    dist_of = {"pinocchio": "pin", "sklearn": "scikit-learn", "umsgpack": "u-msgpack-python", "yaml": "pyyaml"}
    required = _dist_names(PYPROJECT["project"]["dependencies"])
    optional = _dist_names(r for extra, reqs in PYPROJECT["project"]["optional-dependencies"].items()
                           if extra != "test" for r in reqs)
    stdlib = set(sys.stdlib_module_names) | {"tomllib"}       # tomllib: stdlib from 3.11 (tomli before)
    missing = set()
    for path in (REPO / "manipcal").rglob("*.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        top_level = {id(n) for n in tree.body} | {id(n) for stmt in tree.body if isinstance(stmt, (ast.If, ast.Try))
                                                  for n in ast.walk(stmt)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                mods = [node.module]
            else:
                continue
            for m in mods:
                top = m.split(".")[0]
                if top in stdlib or top == "manipcal":
                    continue
                dist = dist_of.get(top, top).lower()
                if dist not in required and not (dist in optional and id(node) not in top_level):
                    missing.add(f"{top} ({path.relative_to(REPO)}:{node.lineno})")
    assert not missing, sorted(missing)


def test_every_module_parses_as_python_3_10():
    """requires-python says 3.10: no newer syntax (the venvs of 3.10 / 3.12 / 3.13 import all of it,
    see the test below when run there; this guard runs on any interpreter)."""
    import ast

    assert PYPROJECT["project"]["requires-python"] == ">=3.10"
    for path in list((REPO / "manipcal").rglob("*.py")) + list((REPO / "scripts").glob("*.py")):
        ast.parse(path.read_text(encoding="utf-8"), str(path), feature_version=(3, 10))
        text = path.read_text(encoding="utf-8")
        if "import tomllib" in text:               # tomllib is 3.11+: only behind the version check
            assert "import tomli as tomllib" in text, path


def _build_wheel(tmp: Path) -> Path:
    """A wheel built from a copy of the sources (the checkout gets no build/ or egg-info)."""
    src = tmp / "src"
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, src / name)
    shutil.copytree(REPO / "manipcal", src / "manipcal", ignore=ignore)
    for folder in PYPROJECT["tool"]["setuptools"]["package-dir"].values():
        shutil.copytree(REPO / folder, src / folder, ignore=ignore)
    cmd = [sys.executable, "-m", "pip", "wheel", str(src), "-w", str(tmp / "dist"), "--no-deps", "-q"]
    try:   # the installed setuptools, when it can make wheels: no download at all
        import setuptools
        has_bdist = int(setuptools.__version__.split(".")[0]) >= 71
        if not has_bdist:
            import wheel  # noqa: F401
        cmd.append("--no-build-isolation")
    except ImportError:
        pass
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    (whl,) = (tmp / "dist").glob("manipcal-*.whl")
    return whl


@pytest.mark.slow
def test_wheel_installs_and_runs_outside_the_checkout(tmp_path):
    """The issue's done-when, on a wheel in a fresh venv, from a folder outside the checkout."""
    import manipcal
    from helpers import true_diff_spec, write_square_session

    whl = _build_wheel(tmp_path)
    names = zipfile.ZipFile(whl).namelist()
    # the shipped data are byte copies of the checkout's (one source of truth)
    for pkg, folder in PYPROJECT["tool"]["setuptools"]["package-dir"].items():
        for pattern in PYPROJECT["tool"]["setuptools"]["package-data"][pkg]:
            for f in (REPO / folder).glob(pattern):
                arc = "/".join(pkg.split(".")) + "/" + f.name
                assert zipfile.ZipFile(whl).read(arc) == f.read_bytes(), arc
    code = {p.relative_to(REPO).as_posix() for p in (REPO / "manipcal").rglob("*.py")}
    assert code <= set(names)

    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=300)
    py = venv / ("Scripts" if os.name == "nt" else "bin") / "python"
    exe = py.with_name("manipcal")
    # the dependencies: this interpreter's site folders, appended after the venv's own (so the
    # wheel's manipcal comes first) and processed as site folders (their .pth files: cmeel's
    # prefix of Pinocchio). --system-site-packages would miss them when this is itself a venv.
    purelib = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             capture_output=True, text=True, check=True).stdout.strip()
    dirs = [d for d in site.getsitepackages() + [site.getusersitepackages()] if Path(d).is_dir()]
    (Path(purelib) / "zz_test_dependencies.pth").write_text(
        "import site; " + "; ".join(f"site.addsitedir({d!r})" for d in dirs) + "\n")
    # --ignore-installed: the dependency folders may hold a manipcal (an editable one) of the same version
    # this interpreter's pip installs into the venv (pip >= 22.3: --python), which needs no pip of its own
    r = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps",
                        "--no-index", "--ignore-installed", str(whl)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr

    work = tmp_path / "elsewhere"
    work.mkdir()
    shutil.copy(REPO / "examples" / "iiwa7_tracker.csv", work)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}

    def run(*args, code=0):
        r = subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True, cwd=work, env=env,
                           timeout=600)
        assert r.returncode == code and "Traceback" not in r.stderr, (args, r.returncode, r.stderr)
        return r

    where = subprocess.run([str(py), "-c", "import manipcal; print(manipcal.__file__)"], capture_output=True,
                           text=True, cwd=work, env=env, check=True).stdout.strip()
    assert Path(where).resolve().is_relative_to(venv.resolve()), where   # the wheel, not the checkout

    assert run("--version").stdout.strip() == f"manipcal {manipcal.__version__}"
    assert json.loads(run("identifiability", "--urdf", "iiwa7", "--model", "rotxyz", "--json").stdout)[
        "identifiable"] == 12                                  # the reduced error model's eq. 15 count
    run("calibrate", "iiwa7_tracker.csv", "--out", "out")     # the default robot iiwa7, from the wheel
    report = json.loads((work / "out" / "report.json").read_text())
    assert any(f["effect"] == "compliance" and f["joint"] == 2 for f in report["findings"])  # examples/README.md
    assert "usage: manipcal base" in run("base", "--help").stdout
    session = write_square_session(work / "sessions", true_diff_spec())
    run("base", session, "--spec", "optiodom_diff", "--method", "umbmark", "--json", "base.json")  # shipped spec
    assert json.loads((work / "base.json").read_text())["wheel_names"] == ["right", "left"]
    bad = run("simulate", "--effect", "compliance=2e-5", "--out", "x.csv", code=2)
    assert len(bad.stderr.strip().splitlines()) == 1 and "--effect" in bad.stderr
