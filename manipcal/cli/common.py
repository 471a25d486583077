"""What every ``manipcal`` command shares: the parser, argument types and the exit convention.

Convention: a user error (a bad argument, a bad input file, refusing to overwrite an input)
prints one line ``manipcal CMD: error: ...`` naming the argument or file and what was expected,
and exits :data:`EXIT_USAGE` (2); never a traceback. Argument types raise
:class:`argparse.ArgumentTypeError` (the parser adds ``argument --NAME:``); checks that need
more than the argument's text (a joint number against the robot) call :func:`usage_error`, which
raises a :class:`~manipcal.errors.CalibrationError` that ``main`` prints the same way.
"""
from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from pathlib import Path
from typing import NamedTuple

from ..errors import CalibrationError

#: Exit status of every user error.
EXIT_USAGE = 2
#: Exit status of an internal error that manipcal detects itself (its report's self-check).
EXIT_BUG = 3


class Parser(argparse.ArgumentParser):
    """An :class:`argparse.ArgumentParser` whose errors are one line (no usage block).

    The subcommand parsers made by ``add_subparsers`` are of the same class.
    """

    def error(self, message: str):  # noqa: D401 - argparse's hook
        message = " ".join(message.split())           # argparse's own messages may wrap
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)

    def parse_known_args(self, args=None, namespace=None):
        """As argparse's, except that arguments no parser knows are an error of the subcommand
        they were given to: ``manipcal calibrate: error: unrecognized arguments: ...``
        (argparse leaves them to the top-level parser, which named only ``manipcal``).

        Those given before the subcommand's name stay the top-level parser's. A subcommand's own
        parser has no subcommands: there this is argparse's.
        """
        ns, extras = super().parse_known_args(args, namespace)
        name, sub = self._subcommand_of(ns) if extras else (None, None)
        if sub is not None:
            argv = [str(a) for a in (sys.argv[1:] if args is None else args)]
            before = argv[:argv.index(name)] if name in argv else []
            (self if any(e in before for e in extras) else sub).error(f"unrecognized arguments: {' '.join(extras)}")
        return ns, extras

    def _subcommand_of(self, ns):
        """The name and parser of the subcommand ``ns`` was parsed by, or (None, None)."""
        for action in self._actions:
            if isinstance(action, argparse._SubParsersAction):
                name = getattr(ns, action.dest, None)
                return name, action.choices.get(name or "")
        return None, None


def check_output(what: str, folder) -> None:
    """Fail now, not after a long fit, when the output ``folder`` cannot be made or written to
    (:func:`manipcal.io.files.check_output_folder`).

    Parameters
    ----------
    what : str
        The option as the message names it, e.g. ``"--out out/cal"``.
    folder : path-like

    Raises
    ------
    CalibrationError
        ``"WHAT: PATH: REASON"``, PATH the file in the way or the folder not writable.
    """
    from ..io.files import check_output_folder

    try:
        check_output_folder(folder)
    except OSError as exc:
        raise CalibrationError(f"{what}: {exc.filename}: {exc.strerror}") from None


def usage_error(argument: str, expected: str, got=None) -> CalibrationError:
    """A :class:`CalibrationError` for an argument that parsed but is wrong in context.

    Parameters
    ----------
    argument : str
        The option as the user typed it, e.g. ``"--effect compliance@9=1e-5"``.
    expected : str
        What is expected, e.g. ``"a joint of iiwa7 (1..7)"``.
    got : optional
        The offending value, quoted in the message when given.

    Returns
    -------
    CalibrationError
        To ``raise``; ``main`` prints it as one line and exits 2.
    """
    tail = "" if got is None else f", got {got!r}"
    return CalibrationError(f"argument {argument}: expected {expected}{tail}")


def check_overwrite(option: str, outputs, inputs=None, *, force: bool = False) -> None:
    """Refuse output files that would write over an input, or over an existing file without ``force``.

    Parameters
    ----------
    option : str
        The option the messages name, e.g. ``"--out"``.
    outputs : sequence of path-like
        Every file the command writes (``pred.csv`` and ``pred.outside.csv``...).
    inputs : dict of str to (path-like or None), or sequence of (str, path-like), optional
        The input files by what the help calls them, e.g. ``{"POSES": args.poses}``; never
        overwritten, even with ``force``.
    force : bool
        Write over existing files that are not inputs (the user's ``--force``).

    Raises
    ------
    CalibrationError
        Naming the option and the file.
    """
    for out in map(Path, outputs):
        if not (out.exists() or out.is_symlink()):
            continue
        if out.is_dir():
            raise CalibrationError(f"argument {option}: {out} is a folder; expected a file name")
        for what, path in (inputs.items() if isinstance(inputs, dict) else inputs or ()):
            if path is not None and str(path) != "" and Path(path).exists() and out.resolve() == Path(path).resolve():
                raise CalibrationError(f"argument {option}: expected a file other than the input {what} file "
                                       f"(manipcal never overwrites an input), got {str(out)!r}")
        if not force:
            raise CalibrationError(f"argument {option}: {out} exists; manipcal writes over a file only with "
                                   "--force (or choose another name)")


def _number(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return v


def number(text: str) -> float:
    """A finite float."""
    return _number(text, "a finite number")


def positive_number(text: str) -> float:
    """A finite float > 0."""
    v = _number(text, "a positive number")
    if not v > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v


def non_negative_number(text: str) -> float:
    """A finite float >= 0."""
    v = _number(text, "a number >= 0")
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}")
    return v


def fraction(text: str) -> float:
    """A share in [0, 1)."""
    v = _number(text, "a fraction in [0, 1)")
    if not 0.0 <= v < 1.0:
        raise argparse.ArgumentTypeError(f"expected a fraction in [0, 1), got {text!r}")
    return v


def _integer(text: str, minimum: int, what: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if v < minimum:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return v


def positive_int(text: str) -> int:
    """An integer >= 1."""
    return _integer(text, 1, "a positive integer")


def seed(text: str) -> int:
    """A random seed: an integer >= 0 (what ``numpy.random.default_rng`` takes)."""
    return _integer(text, 0, "an integer >= 0")


def positive_ints(text: str) -> tuple[int, ...]:
    """Comma-separated integers >= 1, e.g. ``12,16,20``."""
    try:
        out = tuple(int(t) for t in text.split(","))
    except ValueError:
        out = ()
    if not out or min(out) < 1:
        raise argparse.ArgumentTypeError(f"expected comma-separated positive integers, e.g. 1,2,3, "
                                         f"got {text!r}")
    return out


def names(text: str) -> tuple[str, ...]:
    """Comma-separated distinct non-empty names, e.g. ``0,1``."""
    out = tuple(t.strip() for t in text.split(","))
    if not all(out) or len(set(out)) != len(out):   # a repeated name: two things the file cannot tell apart
        raise argparse.ArgumentTypeError(f"expected comma-separated distinct names, e.g. 0,1, got {text!r}")
    return out


def number_pair(text: str) -> tuple[float, float]:
    """Two comma-separated finite numbers, e.g. ``20,35``."""
    parts = text.split(",")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"expected two comma-separated numbers FROM,TO, got {text!r}")
    return tuple(_number(p, "two comma-separated numbers FROM,TO") for p in parts)


def number_triple(text: str) -> tuple[float, float, float]:
    """Three comma-separated finite numbers, e.g. ``0,0,45.5`` (a point X,Y,Z)."""
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected three comma-separated numbers X,Y,Z, got {text!r}")
    return tuple(_number(p, f"three comma-separated finite numbers X,Y,Z (in {text!r})") for p in parts)


class Assignment(NamedTuple):
    """A parsed ``[NAME@]JOINT=VALUE`` argument; ``text`` as typed, for messages."""

    name: str
    joint: int
    value: float
    text: str


def joint_value(text: str) -> Assignment:
    """``JOINT=VALUE``, e.g. ``3=0`` -> ``Assignment("", 3, 0.0, "3=0")``; the joint 1-based
    (checked against the robot by the command, :func:`check_joint`)."""
    j, eq, v = text.partition("=")
    try:
        joint = int(j)
    except ValueError:
        joint = 0
    if not eq or joint < 1:
        raise argparse.ArgumentTypeError(f"expected JOINT=VALUE with JOINT a joint number from 1, e.g. "
                                         f"3=0, got {text!r}")
    return Assignment("", joint, _number(v, f"JOINT=VALUE with a finite VALUE, e.g. 3=0 (in {text!r})"), text)


def effect_assignment(names_allowed) -> callable:
    """A type for ``NAME@JOINT=VALUE`` -> :class:`Assignment`, NAME one of ``names_allowed``."""
    allowed = tuple(names_allowed)

    def parse(text: str) -> Assignment:
        name, at, rest = text.partition("@")
        if not at or "=" not in rest:
            raise argparse.ArgumentTypeError(f"expected NAME@JOINT=VALUE, e.g. compliance@2=2e-5, "
                                             f"got {text!r}")
        if name not in allowed:
            raise argparse.ArgumentTypeError(f"unknown effect {name!r} in {text!r}; expected one of "
                                             f"{', '.join(allowed)}")
        return joint_value(rest)._replace(name=name, text=text)

    parse.__name__ = "NAME@JOINT=VALUE"
    return parse


def check_joint(option: str, item: Assignment, n_joints: int, robot_name: str) -> None:
    """Raise :func:`usage_error` unless ``1 <= item.joint <= n_joints``.

    Parameters
    ----------
    option : str
        The option, e.g. ``"--effect"``.
    item : Assignment
    n_joints : int
    robot_name : str
        Named in the message.
    """
    if not 1 <= item.joint <= n_joints:
        raise usage_error(f"{option} {item.text}", f"a joint of {robot_name} (1..{n_joints})", item.joint)


def version() -> str:
    """manipcal's version (``manipcal.__version__``, which ``pyproject.toml`` reads too)."""
    from .. import __version__

    return __version__


#: ``--fix``'s help, the same on every command that holds joints.
FIX_HELP = ("hold joints at a value: JOINT=VALUE [rad; m for a prismatic joint], JOINT from 1; several pairs "
            "after one --fix or one per --fix, e.g. --fix 3=0 5=0.1 (put positional arguments before it)")


def add_fix_option(parser: argparse.ArgumentParser) -> None:
    """``--fix JOINT=VALUE [JOINT=VALUE ...]`` (repeatable): the held joints, one option with one
    meaning on every command that takes it (compensate, plan, simulate).

    The values stay text here (a list of lists in ``args.fix``); the command checks them against
    its robot, JOINT in 1..n and VALUE within the joint's limits, naming the pair.
    """
    parser.add_argument("--fix", action="append", nargs="+", metavar="JOINT=VALUE", help=FIX_HELP)


def add_verbosity(parser: argparse.ArgumentParser, command: bool = True) -> None:
    """``-q/--quiet`` and ``-v/--verbose`` (:mod:`manipcal.core.progress`), on the top-level parser
    (``command=False``: ``manipcal -q plan ...``) and on each command (``manipcal plan ... -q``).

    A command's options have no default of their own (argparse would let it overwrite the one
    given before the command's name); the top-level parser's is False.
    """
    default = argparse.SUPPRESS if command else False
    group = parser.add_mutually_exclusive_group()
    group.add_argument("-q", "--quiet", action="store_true", default=default,
                       help="print no progress: neither the timed step lines nor the progress bars (the "
                            "results, warnings and errors are printed)")
    group.add_argument("-v", "--verbose", action="store_true", default=default,
                       help="also print the library's debug messages (its loggers, on stderr)")
