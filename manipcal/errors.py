"""The exception and the warning category of manipcal."""


class CalibrationError(ValueError):
    """Bad input or an impossible request.

    The message names what is wrong and where: file, row (1-based, as a spreadsheet counts
    data rows after the header), column and what was expected.
    """


class CalibrationWarning(UserWarning):
    """Input that manipcal accepts but the user should know about (``warnings.warn``).

    E.g. joint readings just past a URDF limit, or approach directions taken from the pose order.
    The library never prints; ``python -m manipcal`` prints these as ``warning: ...`` lines.
    """


class MissingDependency(ImportError):
    """A package manipcal needs for this request is not installed or does not import.

    The message says what to install; ``manipcal`` prints it as one line and exits 2.
    """


class SelfCheckError(RuntimeError):
    """Two figures of one quantity in a report differ (:mod:`manipcal.diagnosis.selfcheck`): a bug in
    manipcal, not in the input. No report is written; ``manipcal`` exits 3 asking for a bug
    report."""
