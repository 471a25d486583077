"""Progress bars for the few long steps, drawn on a terminal only.

The library wraps the loops it knows can take long in :func:`bar`: the plan's search over its
candidates (:func:`manipcal.arm.plan.greedy_exchange`), the diagnosis's fits
(:mod:`manipcal.diagnosis.search`), the learning curve (:func:`manipcal.pipeline.evaluation.learning_curve_data`)
and the base's setup tuning (:func:`manipcal.mobile.tuning.select_setup`). A bar is drawn on
stderr once its step has run :data:`DELAY_S`, and only when stderr is a terminal: nothing when it
is a file or a pipe (a log, a test, ``2>&1 | tee``), and nothing under ``manipcal -q``
(:func:`session`). A library caller gets the same: silence unless stderr is a terminal.

Messages are ``logging`` records of module loggers (``manipcal.*``); this module draws the bars
and, for the command line, prints the records (:func:`session`) and the timed step lines
(:func:`write`) so that they do not break a bar being drawn. tqdm draws the bars (a dependency
for this alone: it handles the terminal's width, the redraw rate and the start delay).

A loop whose length is not known where it runs (the final fit's Jacobian passes,
:func:`manipcal.arm.fitting.jacobian_triangle`, over a very large run) reports to one line
instead (:func:`scope`, :func:`tick`): rewritten in place on a terminal, an INFO record of this
module's logger otherwise, at most one per :attr:`ProgressLine.every` seconds.
"""
from __future__ import annotations

import contextlib
import logging
import sys
import time

__all__ = ["DELAY_S", "ProgressLine", "bar", "scope", "session", "shown", "tick", "write"]

log = logging.getLogger(__name__)

#: A bar appears once its step has run this long [s]: shorter steps show nothing (the issue's
#: "longer than about 2 s").
DELAY_S = 2.0

# quiet: -q (no bars, no step lines)
_STATE = {"quiet": False}


def shown(file=None) -> bool:
    """Whether :func:`bar` draws on ``file`` (stderr by default): a terminal, unless quiet."""
    if _STATE["quiet"]:
        return False
    file = sys.stderr if file is None else file
    try:
        return bool(file.isatty())
    except (AttributeError, ValueError):     # no isatty, or a closed stream
        return False


class _Count:
    """What :func:`bar` yields when nothing is drawn: the same calls, counting only."""

    def __init__(self):
        self.n = 0

    def update(self, n: int = 1) -> None:
        self.n += n

    def close(self) -> None:
        pass


@contextlib.contextmanager
def bar(total: int | None, desc: str, unit: str = "it"):
    """A progress bar around a long loop: ``with bar(n, "plan") as b: ... b.update()``.

    Parameters
    ----------
    total : int or None
        Steps expected (None: a count without a bar, for a loop of unknown length).
    desc : str
        What runs, e.g. ``"plan: exchanging candidates"``.
    unit : str
        What one step is, e.g. ``"fit"``.

    Yields
    ------
    object
        With ``update(n=1)``: the bar, or a stand-in that draws
        nothing (:func:`shown` false). The bar is removed when the block ends, and a debug record
        of ``manipcal.core.progress`` says how many steps took how long (``manipcal -v``).
    """
    t0 = time.perf_counter()
    if shown():
        from tqdm import tqdm

        b = tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, delay=DELAY_S, leave=False,
                 dynamic_ncols=True)
    else:
        b = _Count()
    try:
        yield b
    finally:
        b.close()
        log.debug("%s: %d %s in %.1f s", desc, b.n, unit, time.perf_counter() - t0)


class ProgressLine:
    """One line of progress for a long loop: rewritten in place on ``stream`` where :func:`shown`
    (a terminal, not quiet), an INFO record of this module's logger otherwise (at most one per
    ``every`` seconds, and one at the end).

    Parameters
    ----------
    what : str
        What is being done (``"final fit on 200000 poses"``).
    stream : file, optional
        sys.stderr by default.
    every : float [s]
        Least time between two log records (the terminal line is rewritten at most 10 times a second).
    """

    def __init__(self, what: str, stream=None, every: float = 10.0):
        self.what, self.every = what, every
        self.stream = sys.stderr if stream is None else stream
        self.tty = shown(self.stream)
        self.t0 = time.perf_counter()
        self._last = -float("inf")
        self._shown = False

    def update(self, text: str) -> None:
        """Show ``text`` (e.g. ``"LM step 2: 120000 / 200000 poses"``) as the line's state."""
        now = time.perf_counter()
        if now - self._last < (0.1 if self.tty else self.every):
            return
        self._last = now
        line = f"{self.what}: {text} ({now - self.t0:.0f} s)"
        if self.tty:
            self.stream.write("\r" + line[:200].ljust(79) + "\x1b[K")
            self.stream.flush()
            self._shown = True
        else:
            log.info(line)

    def close(self) -> None:
        """End the line (a newline on a terminal, a last log record otherwise)."""
        line = f"{self.what}: done ({time.perf_counter() - self.t0:.0f} s)"
        if self.tty:
            if self._shown:
                self.stream.write("\r" + line.ljust(79) + "\x1b[K\n")
                self.stream.flush()
        else:
            log.info(line)


#: The lines the long loops report to (:func:`scope`), innermost last.
_LINES: list[ProgressLine] = []


@contextlib.contextmanager
def scope(what: str, stream=None):
    """``with scope("final fit on 200000 poses"):`` the loops inside report to one
    :class:`ProgressLine` through :func:`tick`; the line ends with the block.

    Yields
    ------
    ProgressLine
    """
    line = ProgressLine(what, stream)
    _LINES.append(line)
    try:
        yield line
    finally:
        _LINES.remove(line)
        line.close()


def tick(text: str) -> None:
    """Report ``text`` to the innermost :func:`scope` (nothing outside one)."""
    if _LINES:
        _LINES[-1].update(text)


def write(message: str) -> None:
    """One line on stderr, above any bar being drawn (the command line's timed step lines);
    nothing when quiet."""
    if not _STATE["quiet"]:
        _line(message)


def _line(message: str) -> None:
    """``message`` on stderr; through tqdm where a bar may be drawn (it clears and redraws it)."""
    if shown():
        from tqdm import tqdm

        tqdm.write(message, file=sys.stderr)
    else:
        print(message, file=sys.stderr, flush=True)


class _Handler(logging.Handler):
    """Log records of ``manipcal.*`` on stderr, above a bar: the steps of a run (INFO) as timed
    lines ``[  12.3 s] message`` (the seconds since the command started), the others as
    ``warning: ...`` like the command line's other warning lines (``debug manipcal.arm.plan: ...``,
    with the logger's name, when verbose)."""

    def __init__(self, verbose: bool, t0: float):
        super().__init__()
        self.verbose, self.t0 = verbose, t0

    def emit(self, record: logging.LogRecord) -> None:
        try:
            if record.levelno == logging.INFO:
                _line(f"[{record.created - self.t0:6.1f} s] {record.getMessage()}")
            else:
                _line(f"{record.levelname.lower()}{' ' + record.name if self.verbose else ''}: "
                      f"{record.getMessage()}")
        except Exception:   # noqa: BLE001 - logging's contract: a handler never raises
            self.handleError(record)


@contextlib.contextmanager
def session(quiet: bool = False, verbose: bool = False):
    """The command line's settings for one command (``-q``, ``-v``), undone at the end.

    Parameters
    ----------
    quiet : bool
        No bars and no step lines (the loggers' INFO records, :func:`write`); their warnings are
        still printed.
    verbose : bool
        The ``manipcal`` loggers' debug records on stderr too.
    """
    old = dict(_STATE)
    logger = logging.getLogger("manipcal")
    handler = _Handler(verbose, time.time())
    level = logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.DEBUG if verbose else logging.WARNING if quiet else logging.INFO)
    _STATE.update(quiet=quiet)
    try:
        yield
    finally:
        _STATE.update(old)
        logger.removeHandler(handler)
        logger.setLevel(level)

