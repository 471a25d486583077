"""Files manipcal ships: the project's robot descriptions and base specs.

The checkout's top-level ``urdf/`` and ``mobile/robots/`` are the only copies. A built wheel
carries them as ``manipcal/data/urdf/`` and ``manipcal/data/robots/`` (``pyproject.toml`` maps
those two packages onto the checkout folders, so the build copies the files and nothing in the
repository duplicates them). At run time the installed copy is used when present (a wheel
install), else the checkout's folder (running from the repository or an editable install).
"""
from __future__ import annotations

from pathlib import Path

from ..errors import CalibrationError

_PACKAGE = Path(__file__).resolve().parent.parent  # manipcal/ (this file is manipcal/io/resources.py)
_CHECKOUT = _PACKAGE.parent

#: Shipped folder -> (folder inside the installed package, folder of the checkout).
_FOLDERS = {
    "urdf": (_PACKAGE / "data" / "urdf", _CHECKOUT / "urdf"),
    "robots": (_PACKAGE / "data" / "robots", _CHECKOUT / "mobile" / "robots"),
}


def data_dir(kind: str) -> Path:
    """The folder of one kind of shipped file.

    Parameters
    ----------
    kind : {"urdf", "robots"}
        ``urdf``: the project's URDFs (``iiwa7.urdf``, ``sweeper.urdf``); ``robots``: the
        wheeled-base specs (``*.toml``, read by :func:`manipcal.mobile.model.load_spec`).

    Returns
    -------
    Path
        ``manipcal/data/KIND`` of an installed wheel, else the checkout's folder.

    Raises
    ------
    CalibrationError
        Unknown kind, or neither folder exists (a broken install).
    """
    if kind not in _FOLDERS:
        raise CalibrationError(f"unknown data kind {kind!r}; expected one of {sorted(_FOLDERS)}")
    for folder in _FOLDERS[kind]:
        if folder.is_dir():
            return folder
    installed, checkout = _FOLDERS[kind]
    raise CalibrationError(f"manipcal's {kind} files are missing: neither {installed} (installed "
                           f"package) nor {checkout} (checkout) exists; reinstall manipcal")


def spec_names() -> list[str]:
    """Names of the shipped base specs (``optiodom_diff``, ``sweeper``, ...), sorted."""
    return sorted(p.stem for p in data_dir("robots").glob("*.toml"))
