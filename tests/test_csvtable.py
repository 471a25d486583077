"""The CSV reader core every manipcal table goes through: one-line errors naming file, row, column."""
import numpy as np
import pytest

from manipcal.io.csvtable import read_table
from manipcal.errors import CalibrationError


def write(tmp_path, text, name="t.csv", raw=None):
    p = tmp_path / name
    p.write_bytes(raw if raw is not None else text.encode())
    return p


def test_rows_count_as_a_spreadsheet_does(tmp_path):
    # blank and comment lines after the header keep their row numbers
    t = read_table(write(tmp_path, "# note\na,b\n1,2\n\n# c\n3,x\n"), comment="#")
    assert t.header == ["a", "b"] and t.rows == [1, 4]
    np.testing.assert_array_equal(t.numbers("a", "a number"), [1.0, 3.0])
    with pytest.raises(CalibrationError, match=r"t.csv: row 4, column 'b': 'x' is not a number, expected a count"):
        t.numbers("b", "a count")


def test_file_level_errors(tmp_path):
    with pytest.raises(CalibrationError, match=r"nope.csv: no such file"):
        read_table(tmp_path / "nope.csv")
    with pytest.raises(CalibrationError, match=r"bin.csv: not UTF-8 text \(byte 2\)"):
        read_table(write(tmp_path, "", "bin.csv", raw=b"a,\xff\n"))
    with pytest.raises(CalibrationError, match=r"e.csv: the file is empty; expected q1, x"):
        read_table(write(tmp_path, "\n \n", "e.csv"), expected="q1, x")
    with pytest.raises(CalibrationError, match=r"h.csv: header row: no data rows after the header"):
        read_table(write(tmp_path, "a,b\n", "h.csv"))


def test_header_and_cell_count_errors(tmp_path):
    with pytest.raises(CalibrationError, match=r"header row, column 'a': column 'a' appears twice \(columns 1 and 3\)"):
        read_table(write(tmp_path, "a,b,a\n1,2,3\n"))
    with pytest.raises(CalibrationError, match=r"row 2: 1 cells, the header has 2 \(separator ','\)"):
        read_table(write(tmp_path, "a,b\n1,2\n3\n"))
    t = read_table(write(tmp_path, "a,b\n1,2\n"))
    with pytest.raises(CalibrationError, match=r"header row, column 'c': missing column\(s\) 'c'"):
        t.require(["a", "c"], "a, b, c")


def test_decimal_comma_and_sniffed_separator(tmp_path):
    t = read_table(write(tmp_path, "a;b\n1,5;2\n"))          # ';' sniffed: ',' decimals
    assert t.delimiter == ";" and t.numbers("a", "x")[0] == 1.5
    assert read_table(write(tmp_path, "a;b\n1.5;2\n")).numbers("a", "x")[0] == 1.5   # tolerated
    strict = read_table(write(tmp_path, "a;b\n1.5;2\n"), strict_decimal=True)
    with pytest.raises(CalibrationError, match=r"row 1, column 'a': '1.5' is not a number with ',' as decimal mark"):
        strict.numbers("a", "x")
    with pytest.raises(CalibrationError, match=r"row 1, column 'b': 'inf' is not a finite number"):
        read_table(write(tmp_path, "a,b\n1,inf\n")).numbers("b", "x")


def test_headerless_files_number_their_columns(tmp_path):
    t = read_table(write(tmp_path, "0,1,,\n2,y\n"), header=False, delimiter=",", ragged=True)
    assert t.cells == [["0", "1"], ["2", "y"]] and t.rows == [1, 2]   # trailing empty cells dropped
    with pytest.raises(CalibrationError, match=r"row 2, column 2: 'y' is not a number, expected a tick count"):
        t.numbers(2, "a tick count")
