"""The one CSV reader core of manipcal: cells with their row numbers, errors that point into the file.

Every table manipcal reads (tracker CSVs, IPA measurement files, OptiOdom metadata and runs, the
Sweeper trial tables, ``predictions.csv``) goes through :func:`read_table`. A problem is a
:class:`~manipcal.errors.CalibrationError` of one line, ``FILE: row R, column 'C': what was
found, what was expected`` (:meth:`Table.error`):

* rows are counted as a spreadsheet counts data rows: 1 is the first line after the header (the
  first line of a file without a header); blank and comment lines are skipped but counted;
* columns are named by their header, or numbered from 1 in a file without a header;
* a missing file, undecodable bytes and an empty file are errors of the file.
"""
from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from ..errors import CalibrationError

__all__ = ["Table", "read_table", "sniff_delimiter"]


def sniff_delimiter(header_line: str) -> str:
    """The most frequent of ``,``, ``;`` and tab in a header line (``,`` when none occurs)."""
    counts = {d: header_line.count(d) for d in (",", ";", "\t")}
    best = max(counts, key=counts.get)
    return best if counts[best] > 0 else ","


class Table:
    """Header and text cells of one CSV file, with error messages that point into the file.

    Attributes
    ----------
    source : str
        The file, as named in messages.
    header : list of str or None
        Stripped column names (None for a file read with ``header=False``).
    cells : list of list of str
        The data records, unstripped.
    rows : list of int
        Row number of each record (see the module docstring).
    delimiter : str
    decimal_comma : bool
        Numbers may be written with ``,`` as decimal mark.
    strict_decimal : bool
        With ``decimal_comma``: a ``.`` in a number is an error (a file of the other convention,
        or a thousands separator), not a decimal mark.
    unnamed : list of tuple
        ``(column, row, cell)`` for each column without a name in the header row that holds a
        value (its 1-based number, the first row with a value and that value): not read, so a
        reader names it (a header cell erased by mistake drops its column).
    """

    def __init__(self, source: str, header, cells, rows, delimiter: str, decimal_comma: bool,
                 strict_decimal: bool = False):
        self.source = source
        self.header = header
        self.col = {} if header is None else {name: i for i, name in enumerate(header) if name}
        self.cells = cells
        self.rows = rows
        self.delimiter = delimiter
        self.decimal_comma = decimal_comma
        self.strict_decimal = strict_decimal
        self.unnamed: list[tuple[int, int, str]] = []

    def __len__(self) -> int:
        return len(self.cells)

    # -- errors --------------------------------------------------------------------------------
    def error(self, row: int | None, column, what: str) -> CalibrationError:
        """``SOURCE: row R, column 'C': what`` (``header row`` for ``row=None``; columns of a
        file without a header are numbers)."""
        where = "header row" if row is None else f"row {row}"
        if column is not None:
            where += f", column {column}" if isinstance(column, int) else f", column '{column}'"
        return CalibrationError(f"{self.source}: {where}: {what}")

    def require(self, columns, expected: str) -> None:
        """Raise naming the first missing column of ``columns`` and what a file should hold."""
        missing = [c for c in columns if c not in self.col]
        if missing:
            raise self.error(None, missing[0], f"missing column(s) {', '.join(repr(c) for c in missing)}; "
                                               f"the file has {self.header}; expected {expected}")

    # -- cells ---------------------------------------------------------------------------------
    def _index(self, column) -> int:
        return column - 1 if isinstance(column, int) else self.col[column]

    def _cells(self, column):
        j = self._index(column)
        for r, cells in zip(self.rows, self.cells):
            if j >= len(cells):
                raise self.error(r, column, f"no such cell ({len(cells)} cells in the row)")
            yield r, cells[j].strip()

    def text(self, column, what: str) -> np.ndarray:
        """Non-empty stripped text of a column, shape (N,)."""
        out = []
        for r, cell in self._cells(column):
            if not cell:
                raise self.error(r, column, f"empty cell, expected {what}")
            out.append(cell)
        return np.array(out, dtype=str)

    def number(self, row: int, column, cell: str, what: str) -> float:
        """One cell as a finite float (``,`` decimals when the table has them)."""
        cell = cell.strip()
        if not cell:
            raise self.error(row, column, f"empty cell, expected {what}")
        text = cell
        if self.decimal_comma:
            if self.strict_decimal and "." in text:   # another convention: refuse to guess
                raise self.error(row, column, f"{cell!r} is not a number with ',' as decimal mark, "
                                              f"expected {what}")
            text = text.replace(",", ".")
        try:
            v = float(text)
        except ValueError:
            raise self.error(row, column, f"{cell!r} is not a number, expected {what}") from None
        if not math.isfinite(v):
            raise self.error(row, column, f"{cell!r} is not a finite number, expected {what}")
        return v

    def numbers(self, column, what: str) -> np.ndarray:
        """A column as finite floats, shape (N,); the first bad cell is named with its row."""
        if not self.decimal_comma:
            # every cell at once (float() strips the blanks as the cell-by-cell path does, so it takes
            # exactly the cells that path takes: 200,000-row files read 5x faster); any doubt (a short
            # row, a cell float() refuses, a non-finite value) goes the cell-by-cell way, which names it
            j = self._index(column)
            try:
                v = np.fromiter((float(cells[j]) for cells in self.cells), dtype=float, count=len(self.cells))
            except (ValueError, IndexError, TypeError):
                v = None
            if v is not None and np.isfinite(v).all():
                return v
        return np.array([self.number(r, column, cell, what) for r, cell in self._cells(column)], dtype=float)


def read_table(path, *, header: bool = True, delimiter: str | None = None, decimal_comma: bool | None = None,
               strict_decimal: bool = False, comment: str | None = None, ragged: bool = False,
               expected: str = "a header row", min_rows: int = 1) -> Table:
    """Read a CSV file into a :class:`Table`.

    Parameters
    ----------
    path : path-like
    header : bool
        The first non-blank line holds the column names (duplicates are an error, unnamed
        columns are ignored).
    delimiter : str, optional
        The cell separator; sniffed from the first line when omitted (:func:`sniff_delimiter`).
    decimal_comma : bool, optional
        Numbers with ``,`` as decimal mark; by default when the separator is not ``,``.
    strict_decimal : bool
        See :class:`Table`.
    comment : str, optional
        Lines starting with it (after blanks) are skipped, like blank lines.
    ragged : bool
        Records may have any number of cells (no check against the header). A file without a
        header is always ragged: its caller checks the cells (trailing empty cells are dropped).
    expected : str
        What the file should hold, for the message of an empty file.
    min_rows : int
        Fewest data records accepted.

    Returns
    -------
    Table
    """
    source = str(path)
    text = _read_text(path)
    lines = text.splitlines()
    first = next((k for k, line in enumerate(lines) if not _skipped_line(line, comment)), None)
    if first is None:
        raise CalibrationError(f"{source}: the file is empty; expected {expected}")
    if delimiter is None:
        delimiter = sniff_delimiter(lines[first])
    if decimal_comma is None:
        decimal_comma = delimiter != ","
    body = lines[first:] if header else lines
    try:
        records = list(csv.reader(io.StringIO("\n".join(body)), delimiter=delimiter))
    except csv.Error as exc:
        raise CalibrationError(f"{source}: not a readable {delimiter!r}-separated file ({exc})") from None
    names = None
    if header:
        names = [h.strip() for h in records[0]]
        records = records[1:]
    table = Table(source, names, [], [], delimiter, decimal_comma, strict_decimal)
    if names is not None:
        _check_unique_names(table)
    _add_records(table, records, comment, ragged)
    if names is not None:
        _note_unnamed_cells(table)
    if len(table.cells) < min_rows:
        if names is not None and not table.cells:
            raise table.error(None, None, "no data rows after the header")
        raise CalibrationError(f"{source}: {len(table.cells)} data rows, expected at least {min_rows}")
    return table


def _read_text(path) -> str:
    """The text of the file ``path`` (UTF-8, a byte-order mark dropped), or a :class:`CalibrationError`
    naming it and why it cannot be read."""
    source = str(path)
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        raise CalibrationError(f"{source}: no such file") from None
    except IsADirectoryError:
        raise CalibrationError(f"{source}: is a folder, expected a CSV file") from None
    except OSError as exc:
        raise CalibrationError(f"{source}: cannot read the file ({exc.strerror})") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise CalibrationError(f"{source}: not UTF-8 text (byte {exc.start})") from None


def _skipped_line(line: str, comment: str | None) -> bool:
    """A blank line, or one starting (after blanks) with ``comment``."""
    s = line.strip()
    return not s or (comment is not None and s.startswith(comment))


def _check_unique_names(table: Table) -> None:
    """Refuse a header that names a column twice (unnamed columns aside: they are ignored)."""
    seen: dict[str, int] = {}
    for k, name in enumerate(table.header, start=1):
        if not name:
            continue  # e.g. a trailing separator: an unnamed column is ignored like any extra
        if name in seen:
            raise table.error(None, name, f"column {name!r} appears twice (columns {seen[name]} "
                                          f"and {k}); keep one")
        seen[name] = k


def _add_records(table: Table, records: list[list[str]], comment: str | None, ragged: bool) -> None:
    """Append the data records to ``table`` with their row numbers (counted from 1 after the header).

    Blank and comment lines are skipped but counted, so row numbers match a spreadsheet. Without
    a header, trailing empty cells are dropped; with one (and not ``ragged``) a record of another
    length than the header is refused.
    """
    names = table.header
    for r, record in enumerate(records, start=1):
        if not any(c.strip() for c in record) or (comment is not None and record[0].strip().startswith(comment)):
            continue
        if names is None:
            while record and not record[-1].strip():
                record = record[:-1]
        if not ragged and names is not None and len(record) != len(names):
            raise table.error(r, None, f"{len(record)} cells, the header has {len(names)} "
                                       f"(separator {table.delimiter!r})")
        table.cells.append(record)
        table.rows.append(r)


def _note_unnamed_cells(table: Table) -> None:
    """Record in ``table.unnamed`` each unnamed column that holds a value: (column from 1, first
    row holding one, that value)."""
    for k, name in enumerate(table.header):
        if not name:
            held = next(((r, c[k].strip()) for r, c in zip(table.rows, table.cells)
                         if k < len(c) and c[k].strip()), None)
            if held:
                table.unnamed.append((k + 1, *held))
