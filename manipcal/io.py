"""Atomic output files: a reader never sees half a file, a failed run leaves none."""
from __future__ import annotations

import contextlib
import csv
import errno
import os
import shutil
import tempfile
from pathlib import Path

__all__ = ["atomic_path", "atomic_outputs", "check_output_folder", "save_png", "write_text_atomic",
           "write_csv_atomic"]


def check_output_folder(folder) -> None:
    """Fail now, not after a long fit, when ``folder`` cannot be made or written to.

    Parameters
    ----------
    folder : path-like
        An output folder, existing or to be created (with its parents).

    Raises
    ------
    NotADirectoryError
        ``folder`` or one of its parents is a file (``filename`` names it).
    PermissionError
        The nearest existing one is not writable.
    """
    for p in (Path(folder), *Path(folder).parents):
        if os.path.lexists(p):
            if not p.is_dir():
                raise NotADirectoryError(errno.ENOTDIR, "is a file, not a folder: the output cannot go in it", str(p))
            if not os.access(p, os.W_OK | os.X_OK):
                raise PermissionError(errno.EACCES, "folder not writable", str(p))
            return


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; move it into place only if the block succeeds.

    Use it for writers that want a file name (matplotlib's ``savefig``, yourdfpy)::

        with atomic_path(out / "plot.png") as tmp:
            fig.savefig(tmp, format="png")
    """
    path = Path(path)
    check_output_folder(path.parent)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


#: zlib level of the PNGs :func:`save_png` writes: on the report's plots level 3 takes 60 % of the
#: time of matplotlib's default 6 (measured on three of them), for files 1-4 % larger.
PNG_COMPRESS_LEVEL = 3


def save_png(fig, path, dpi: int = 110, **savefig_kw) -> None:
    """Save a matplotlib figure as a PNG atomically, then close it.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : path-like
    dpi : int
        Pixels per inch (the PNG records it).
    **savefig_kw
        Passed to ``fig.savefig`` (e.g. ``bbox_inches="tight"``, which draws the figure twice);
        ``pil_kwargs`` defaults to zlib level :data:`PNG_COMPRESS_LEVEL`.
    """
    import matplotlib.pyplot as plt

    savefig_kw.setdefault("pil_kwargs", {"compress_level": PNG_COMPRESS_LEVEL})
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi, **savefig_kw)
    plt.close(fig)


def write_text_atomic(path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())


def write_csv_atomic(path, header, rows) -> None:
    """Write a comma-separated file atomically: ``header`` then ``rows`` of formatted cells."""
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh, lineterminator="\n")
            writer.writerow(header)
            writer.writerows(rows)
            fh.flush()
            os.fsync(fh.fileno())


@contextlib.contextmanager
def atomic_outputs(out):
    """Yield a temporary folder inside ``out``; move what the block wrote into ``out`` as one set.

    A run that writes several files (``calibration.json``, ``report.json``, ``report.md``, plots...)
    writes them into the yielded folder; only when the block succeeds are they moved into ``out``,
    each replacing the file (or folder) of the same name, other files in ``out`` left as they are::

        with atomic_outputs(out) as tmp:
            cal.save(tmp / "calibration.json")
            write_text_atomic(tmp / "report.md", markdown)

    A failure in the block leaves ``out`` as it was (and removes ``out`` if this created it and
    it is empty). A failure while moving (a permission, a file system that refuses a rename) puts
    back what was moved: the earlier set stays whole, not half old and half new. The moves are
    renames within ``out`` (no data copied), so the window in which a reader can see some files
    new and others old is a few renames long; every file it opens is whole, old or new.

    Parameters
    ----------
    out : path-like
        The output folder; created (with its parents) when missing.

    Yields
    ------
    Path
        The temporary folder (``out/.manipcal-*``), removed on exit.
    """
    out = Path(out)
    created = not out.exists()
    check_output_folder(out)
    out.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".manipcal-", dir=out))
    try:
        yield tmp
        _move_set(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if created:
            with contextlib.suppress(OSError):
                out.rmdir()             # only when empty: nothing of anyone else is removed
        raise
    shutil.rmtree(tmp, ignore_errors=True)


def _move_set(tmp: Path, out: Path) -> None:
    """Move every entry of ``tmp`` into ``out``; on a failure, undo the moves made (old entries back)."""
    names = sorted(f.name for f in tmp.iterdir())
    backup = Path(tempfile.mkdtemp(prefix=".old-", dir=tmp))
    steps = []          # [name, old kept in backup, new moved in]
    try:
        for name in names:
            new, dest, old = tmp / name, out / name, backup / name
            step = [name, False, False]
            steps.append(step)
            if os.path.lexists(dest):
                if new.is_dir() or (dest.is_dir() and not dest.is_symlink()):
                    os.replace(dest, old)           # a folder is not replaced in one step: moved aside
                else:
                    _keep_copy(dest, old)           # a file stays in place until replaced
                step[1] = True
            os.replace(new, dest)
            step[2] = True
    except BaseException:
        for name, kept, moved in reversed(steps):
            if moved:
                _remove(out / name)
            if kept:
                os.replace(backup / name, out / name)
        raise


def _keep_copy(src: Path, dst: Path) -> None:
    """A second name for ``src`` (a hard link; a copy where the file system has none)."""
    try:
        os.link(src, dst, follow_symlinks=False)
    except OSError:
        shutil.copy2(src, dst, follow_symlinks=False)


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink()
