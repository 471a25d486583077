"""Atomic outputs: a reader never sees half a file, a failed run leaves none, an output folder
holds one run's set (:func:`output_folder`), files that belong together are replaced together
(:func:`output_files`)."""
from __future__ import annotations

import contextlib
import csv
import ctypes
import errno
import json
import logging
import os
import secrets
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

from ..errors import CalibrationError

__all__ = ["atomic_path", "default_mode", "check_output_folder", "save_png", "write_text_atomic",
           "write_csv_atomic", "json_default", "OUTPUT_MARKER", "output_folder", "check_output_set",
           "output_set_files", "output_files", "recover_output_files"]

log = logging.getLogger(__name__)

#: The file in an output folder that names the run that wrote it and the entries of its set.
OUTPUT_MARKER = ".manipcal-output.json"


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


def default_mode(folder: bool = False) -> int:
    """The permissions ``open(path, "w")`` gives a new file (``0o666``), or ``mkdir`` a new folder
    (``0o777``), less the process's umask; temporary files and folders get ``0o600`` / ``0o700``."""
    full = 0o777 if folder else 0o666
    try:    # Linux: read it; os.umask would set it for a moment, under the other threads' feet
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return full & ~int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return full & ~mask


@contextlib.contextmanager
def atomic_path(path, suffix: str = ".tmp"):
    """Yield a temporary path beside ``path``; move it into place only if the block succeeds.

    Use it for writers that want a file name (matplotlib's ``savefig``, yourdfpy)::

        with atomic_path(out / "plot.png") as tmp:
            fig.savefig(tmp, format="png")

    The file gets the permissions of a file made by ``open`` (:func:`default_mode`: under umask
    022, ``-rw-r--r--``), not the temporary file's ``-rw-------``.

    Parameters
    ----------
    path : path-like
        The file to write; an existing folder there is an error (``IsADirectoryError`` naming it).
    suffix : str
        Of the temporary name (a writer that picks its format from the extension wants ``.png``).
    """
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(errno.EISDIR, "is a folder, expected a file name", str(path))
    check_output_folder(path.parent)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, default_mode())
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

    from ..core.large_n import current_plot_note

    note = current_plot_note()   # a plot of a subset of the poses says so (manipcal.core.large_n.plot_note)
    if note:
        fig.text(0.003, 0.003, note, fontsize=6, color="0.35", ha="left", va="bottom")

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


def json_default(o):
    """``json.dumps``'s ``default`` for NumPy values: a scalar as its Python number, an array as
    nested lists; anything else raises ``TypeError`` (as ``json`` does).

    Examples
    --------
    >>> json.dumps({"x": np.float64(1.5), "q": np.zeros(2)}, default=json_default)
    '{"x": 1.5, "q": [0.0, 0.0]}'
    """
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def write_csv_atomic(path, header, rows) -> None:
    """Write a comma-separated file atomically: ``header`` then ``rows`` of formatted cells."""
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh, lineterminator="\n")
            writer.writerow(header)
            writer.writerows(rows)
            fh.flush()
            os.fsync(fh.fileno())


# --------------------------------------------------------------------------- output folders: one run each

def output_set_files(folder) -> list[str] | None:
    """The entries of ``folder`` that the manipcal run which wrote it made (its :data:`OUTPUT_MARKER`).

    Returns
    -------
    list of str or None
        Entry names (files and folders at the top level); None when ``folder`` has no readable
        marker: it is not a manipcal output folder.
    """
    try:
        doc = json.loads((Path(folder) / OUTPUT_MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    files = doc.get("files") if isinstance(doc, dict) else None
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        return None
    return files


def _listing(names, limit: int = 6) -> str:
    return ", ".join(names[:limit]) + (f" and {len(names) - limit} more" if len(names) > limit else "")


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def check_output_set(out, *, force: bool = False, inputs=None, option: str = "--out") -> None:
    """Refuse an output folder that a run cannot replace as a whole without losing something.

    A run's outputs replace the folder's content as one set (:func:`output_folder`), so that no
    file of an earlier run sits beside the new ones. That is refused when

    - the folder holds one of the run's inputs (never overwritten, even with ``force``), or is
      the current folder or one above it;
    - without ``force``: the folder is not empty and is not a manipcal output folder (no
      :data:`OUTPUT_MARKER`), or holds entries that the earlier run did not write.

    Parameters
    ----------
    out : path-like
        The output folder (existing or not).
    force : bool
        Replace a folder of other content too (the user's ``--force``).
    inputs : dict of str to (path-like or None), optional
        The run's input files by what the help calls them, e.g. ``{"DATA": "poses.csv"}``.
    option : str
        The option named in the messages.

    Raises
    ------
    CalibrationError
        Naming the option, the folder and what is in the way.
    """
    out = Path(out)
    if os.path.lexists(out) and not out.is_dir():
        raise CalibrationError(f"{option} {out}: expected an output folder, this is a file")
    target = out.resolve()
    for what, path in (inputs or {}).items():
        if path is not None and str(path) != "" and _inside(Path(path).resolve(), target):
            verb = "is" if Path(path).resolve() == target else "holds"
            raise CalibrationError(f"{option} {out}: {verb} the input {what} {path}; the run replaces its output "
                                   "folder as a whole and manipcal never overwrites an input: choose another "
                                   "output folder")
    if _inside(Path.cwd().resolve(), target):
        raise CalibrationError(f"{option} {out}: this is the current folder or holds it; the run replaces its "
                               "output folder as a whole: name a folder of its own, e.g. out")
    try:
        check_output_folder(out.parent)
    except OSError as exc:   # the set is written beside the folder, then swapped in
        raise CalibrationError(f"{option} {out}: {exc.filename}: {exc.strerror} (the new set is written beside "
                               f"{out.name or out} and renamed in place)") from None
    if force or not out.is_dir():
        return
    entries = sorted(e.name for e in out.iterdir())
    if not entries:
        return
    written = output_set_files(out)
    if written is None:
        raise CalibrationError(f"{option} {out}: not empty and not a manipcal output folder (it holds "
                               f"{_listing(entries)}); the run replaces its output folder as a whole: give a new "
                               "or empty folder, or add --force to replace this one with everything in it")
    foreign = [e for e in entries if e not in written and e != OUTPUT_MARKER]
    if foreign:
        raise CalibrationError(f"{option} {out}: holds {_listing(foreign)}, which the earlier manipcal run there "
                               "did not write; the run replaces its output folder as a whole: move them, or add "
                               "--force to replace the folder, them included")


def _folder_mode(out: Path) -> int:
    """The mode of the folder the set replaces, else a new folder's (0o777 less the umask)."""
    try:
        return out.stat().st_mode & 0o7777
    except OSError:
        mask = os.umask(0)
        os.umask(mask)
        return 0o777 & ~mask


def _pid_of(name: str, prefix: str) -> int | None:
    try:
        return int(name[len(prefix):].split("-", 1)[0])
    except ValueError:
        return None


def _alive(pid: int) -> bool:
    if os.name != "posix":         # os.kill(pid, 0) would end the process on Windows: keep its folders
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:        # someone else's process
        return True
    return True


def _clear_stale(out: Path) -> None:
    """Folders a killed run left beside ``out`` (its process gone): the earlier set, moved aside
    by a swap that did not finish, goes back in place when ``out`` is missing; the rest is removed."""
    if not out.parent.is_dir():
        return
    for kind in ("old", "new"):             # the earlier set first: it may have to go back
        prefix = f".{out.name}.manipcal-{kind}-"
        for d in sorted(out.parent.iterdir()):
            pid = _pid_of(d.name, prefix) if d.name.startswith(prefix) else None
            if pid is None or _alive(pid) or not d.is_dir() or d.is_symlink():
                continue
            if kind == "old" and not os.path.lexists(out):
                os.rename(d, out)
                log.warning("%s: put back the earlier run's outputs from %s (a run was killed while "
                            "replacing them)", out, d.name)
            else:
                shutil.rmtree(d, ignore_errors=True)


_AT_FDCWD, _RENAME_EXCHANGE = -100, 2


def _exchange(a: Path, b: Path) -> bool:
    """Swap the folders ``a`` and ``b`` in one step (Linux ``renameat2(RENAME_EXCHANGE)``).

    Returns False where the system or the file system has no such call (then nothing moved)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):       # a C library without it (glibc < 2.28, musl)
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    if fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _swap_in(new: Path, out: Path) -> Path | None:
    """Put the folder ``new`` at ``out``; return where the earlier set went (to remove), if any.

    One atomic exchange where the system has it; else two renames, the earlier set moved aside
    first (a run killed between them leaves it at ``.NAME.manipcal-old-PID-*``, and the next run
    into ``out`` puts it back: :func:`_clear_stale`)."""
    if not os.path.lexists(out):
        os.rename(new, out)
        return None
    if _exchange(new, out):
        return new                                   # ``new`` now holds the earlier set
    old = out.parent / f".{out.name}.manipcal-old-{os.getpid()}-{secrets.token_hex(4)}"
    os.rename(out, old)
    try:
        os.rename(new, out)
    except BaseException:
        os.rename(old, out)
        raise
    return old


@contextlib.contextmanager
def output_folder(out, *, command: str, force: bool = False, inputs=None, option: str = "--out"):
    """Yield an empty temporary folder beside ``out``; when the block succeeds, it becomes ``out``.

    The run's outputs replace the whole of ``out``: no file of an earlier run is left beside the
    new ones. Everything is written into the yielded folder (``.NAME.manipcal-new-PID-*``, in
    ``out``'s parent, so the last step is a rename), with :data:`OUTPUT_MARKER` listing the set;
    then that folder and ``out`` are exchanged in one step (Linux ``renameat2``; elsewhere two
    renames, see :func:`_swap_in`) and the earlier set is removed. A failure in the block leaves
    ``out`` as it was (or absent); a run killed at any point leaves at ``out`` the earlier set or
    the new one, whole, and what it left beside is cleared by the next run into ``out``::

        with output_folder(out, command="calibrate", inputs={"DATA": path}) as tmp:
            cal.save(tmp / "calibration.json")
            write_text_atomic(tmp / "report.md", markdown)

    Parameters
    ----------
    out : path-like
        The output folder, created with its parents when missing; a symbolic link to a folder
        stays, the folder it points to is replaced.
    command : str
        The command named in the marker, e.g. ``"calibrate"``.
    force, inputs, option
        As :func:`check_output_set`, which runs before the block and again before the exchange
        (a file put there during a long run is not lost).

    Yields
    ------
    Path
        The temporary folder.
    """
    from .. import __version__

    out = Path(out)
    if out.is_symlink() and out.is_dir():
        out = out.resolve()
    _clear_stale(out)
    check_output_set(out, force=force, inputs=inputs, option=option)
    made = [p for p in (out.parent, *out.parent.parents) if not p.exists()]
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.manipcal-new-{os.getpid()}-", dir=out.parent))
    try:
        os.chmod(tmp, _folder_mode(out))
        yield tmp
        entries = sorted(e.name for e in tmp.iterdir() if e.name != OUTPUT_MARKER)
        write_text_atomic(tmp / OUTPUT_MARKER, json.dumps(
            {"written_by": f"manipcal {command}", "manipcal_version": __version__, "files": entries}, indent=1) + "\n")
        check_output_set(out, force=force, inputs=inputs, option=option)
        earlier = _swap_in(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        for p in made:                              # the parents this made, innermost first, if empty
            with contextlib.suppress(OSError):
                p.rmdir()
        raise
    if earlier is not None:
        shutil.rmtree(earlier, ignore_errors=True)



# --------------------------------------------------------------------------- sets of files: all or none

#: In the names of the temporaries, backups and journal of a set being written (:func:`output_files`):
#: ``.NAME.manipcal-set-PID-TOKEN.new`` / ``.old``, ``.manipcal-set-PID-TOKEN.json``.
_SET_TAG = ".manipcal-set-"


def _fsync_folder(folder: Path) -> None:
    """Make the renames in ``folder`` durable (a no-op where folders cannot be opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _set_pid(name: str) -> int | None:
    """The process id in the name of a set's temporary, backup or journal, else None."""
    if _SET_TAG not in name:
        return None
    return _pid_of(name.split(_SET_TAG, 1)[1], "")


def _redo(folder: Path, items) -> list[str]:
    """Put in place every new file of a committed set not yet renamed; drop the backups."""
    done = []
    for final, new, _ in items:
        if os.path.lexists(folder / new):
            os.replace(folder / new, folder / final)
            done.append(final)
    _fsync_folder(folder)
    for _, _, old in items:
        if old:
            with contextlib.suppress(OSError):
                os.unlink(folder / old)
    return done


def _undo(folder: Path, items) -> None:
    """Put the earlier files of a set back (those a new one replaced) and remove the new ones."""
    for final, new, old in items:
        if os.path.lexists(folder / new):          # not renamed yet: the earlier file is in place
            os.unlink(folder / new)
        elif old and os.path.lexists(folder / old):
            os.replace(folder / old, folder / final)
        elif not old and os.path.lexists(folder / final):   # a new file where there was none
            os.unlink(folder / final)
    _fsync_folder(folder)
    for _, _, old in items:
        if old:
            with contextlib.suppress(OSError):
                os.unlink(folder / old)


def _journal(path: Path, command: str, items, undo: bool = False) -> None:
    write_text_atomic(path, json.dumps(
        {"written_by": f"manipcal {command}", "pid": os.getpid(), "undo": undo,
         "files": [{"final": f, "new": n, "old": o} for f, n, o in items]}, indent=1) + "\n")
    _fsync_folder(path.parent)


def recover_output_files(folder) -> list[str]:
    """Finish or undo what a killed :func:`output_files` left in ``folder``.

    A journal of a process that is gone means its new set was complete and committed: the files
    it had not yet renamed into place are, now (or, for a journal marked ``undo``, written by a
    run that failed during its renames and was putting the earlier files back, those are put
    back). A temporary or a backup of a process that is gone, with no journal, is removed (a run
    killed before its commit: the earlier set is in place).

    Parameters
    ----------
    folder : path-like

    Returns
    -------
    list of str
        The files put in place (logged as a warning).
    """
    folder = Path(folder)
    if not folder.is_dir():
        return []
    entries = sorted(folder.iterdir())
    done = []
    for j in entries:
        pid = _set_pid(j.name)
        if pid is None or _alive(pid) or not (j.name.startswith(_SET_TAG) and j.name.endswith(".json")):
            continue
        try:
            doc = json.loads(j.read_text(encoding="utf-8"))
            items = [(str(e["final"]), str(e["new"]), e.get("old")) for e in doc["files"]]
        except (OSError, ValueError, KeyError, TypeError):
            continue                                   # not a journal of ours: left alone
        if doc.get("undo"):
            _undo(folder, items)
            log.warning("%s: put back the earlier %s (a run failed, then was killed, while replacing them)",
                        folder, ", ".join(f for f, _, _ in items))
        else:
            done += _redo(folder, items)
            log.warning("%s: completed the set %s (a run was killed while putting it in place)",
                        folder, ", ".join(f for f, _, _ in items))
        os.unlink(j)
    for e in entries:                                 # temporaries and backups of killed runs
        pid = _set_pid(e.name)
        if pid is not None and not _alive(pid) and os.path.lexists(e) and not e.is_dir():
            with contextlib.suppress(OSError):
                os.unlink(e)
    return done


@contextlib.contextmanager
def output_files(*paths, command: str = "manipcal"):
    """Yield one temporary path per file of ``paths``; when the block succeeds, they replace the
    files as one set.

    For outputs that belong together (``plan``'s poses CSV and its ``.json`` summary,
    ``predict``'s CSV and its ``.outside.csv``), which a reader must never find from two runs.

    **Guarantee.** Whatever happens, the files hold the earlier set or the new one, whole:

    - a failure in the block, or a process killed in it, leaves the earlier set (the
      temporaries of a killed run are removed by the next call on the folder);
    - after the block every new file is flushed to disk and a journal naming the set
      (``.manipcal-set-PID-TOKEN.json``) is written atomically: that is the commit. The new
      files then replace the old ones, one rename each, in the order of ``paths``. A failure
      during those renames puts the earlier files back (each was kept under a hard link, or a
      copy, as ``.NAME.manipcal-set-PID-TOKEN.old``; the journal is marked ``undo`` first) and
      raises;
    - a process killed during those renames, or while putting the earlier files back (the
      only moments a mix is on disk), leaves the journal: the next :func:`output_files` on
      that folder (or :func:`recover_output_files`) first completes what it says, the new set
      or the earlier one, before anything else. Until then the journal beside the files says
      that they are not one set.

    Each file gets the permissions of a file made by ``open`` (:func:`default_mode`).

    Parameters
    ----------
    *paths : path-like
        The files of the set, all in one folder (created with its parents when missing); none may
        be an existing folder.
    command : str
        The command named in the journal.

    Yields
    ------
    list of Path
        The temporaries, in the order of ``paths`` (empty files: write them whole, by name).

    Raises
    ------
    IsADirectoryError
        A path is a folder (``filename`` names it).
    ValueError
        Paths in more than one folder, or one given twice.
    """
    paths = [Path(p) for p in paths]
    folder = _set_folder(paths)
    tag = f"{_SET_TAG}{os.getpid()}-{secrets.token_hex(4)}"
    new = [folder / f".{p.name}{tag}.new" for p in paths]
    old = [folder / f".{p.name}{tag}.old" for p in paths]
    journal = folder / f"{tag}.json"
    try:
        for t in new:
            t.touch(mode=0o600)
        yield list(new)
        _flush_new_files(new)
        kept = _keep_earlier_files(paths, old)
        items = [(p.name, t.name, k) for p, t, k in zip(paths, new, kept)]
        _journal(journal, command, items)             # the commit
    except BaseException:
        for t in (*new, *old, journal):
            with contextlib.suppress(OSError):
                os.unlink(t)
        raise
    _replace_set(folder, journal, command, items, paths)
    _fsync_folder(folder)
    os.unlink(journal)
    for o in old:
        with contextlib.suppress(OSError):
            os.unlink(o)


def _set_folder(paths: list[Path]) -> Path:
    """The one folder of an :func:`output_files` set, made ready: checked, created, and any
    earlier set left half-replaced there completed first (:func:`recover_output_files`).

    Raises
    ------
    IsADirectoryError
        A path is a folder.
    ValueError
        Paths in more than one folder, or one given twice.
    """
    folders = {p.parent.resolve() if p.parent.exists() else p.parent.absolute() for p in paths}
    if len(folders) != 1 or len({p.name for p in paths}) != len(paths):
        raise ValueError(f"output_files: expected distinct files in one folder, got {[str(p) for p in paths]}")
    for p in paths:
        if p.is_dir():
            raise IsADirectoryError(errno.EISDIR, "is a folder, expected a file name", str(p))
    folder = paths[0].parent
    check_output_folder(folder)
    folder.mkdir(parents=True, exist_ok=True)
    recover_output_files(folder)
    return folder


def _flush_new_files(new: list[Path]) -> None:
    """Give each new file of a set the permissions of a file made by ``open`` and flush it to disk."""
    for t in new:
        os.chmod(t, default_mode())
        with open(t, "rb") as fh:
            os.fsync(fh.fileno())


def _keep_earlier_files(paths: list[Path], old: list[Path]) -> list[str | None]:
    """Keep each existing file of ``paths`` as its ``old`` name (a hard link, else a copy).

    Returns
    -------
    list of str or None
        The kept name of each path (None: there was no such file).
    """
    kept = []
    for p, o in zip(paths, old):
        if os.path.lexists(p):
            try:
                os.link(p, o)
            except OSError:                       # a file system without hard links
                shutil.copy2(p, o)
            kept.append(o.name)
        else:
            kept.append(None)
    return kept


def _replace_set(folder: Path, journal: Path, command: str, items: list, paths: list[Path]) -> None:
    """Move the new files of a committed set over the earlier ones, one rename each, in order.

    A failure puts the earlier set back (the journal marked ``undo`` first) and is raised; when
    even that fails the journal stays, and the next call on the folder ends it.

    Parameters
    ----------
    folder : Path
    journal : Path
        The set's journal (written: the commit).
    command : str
        The command named in the journal.
    items : list of (str, str, str or None)
        Per file: its name, its new file's name, its kept earlier file's name.
    paths : list of Path
        The files of the set.
    """
    try:
        for p, (_, t, _) in zip(paths, items):
            os.replace(folder / t, p)
    except BaseException:
        try:                                          # the earlier set back, then no trace
            _journal(journal, command, items, undo=True)
            _undo(folder, items)
            os.unlink(journal)
        except OSError:                               # the journal stays: the next call on the folder ends it
            log.warning("%s: could not put back the earlier %s", folder, ", ".join(p.name for p in paths))
        raise
