"""The time-series session: reader, writer, stations from the data, and the refusals."""
import numpy as np
import pytest

from manipcal.errors import CalibrationError
from manipcal.mobile_arm import load_mobile
from manipcal.mobile_arm.session import find_stations, is_session, read_session_csv, write_session_csv
from manipcal.mobile_arm.simulate import MobileTruth, simulate_session


@pytest.fixture(scope="module")
def sim():
    return simulate_session(load_mobile("tiago"), MobileTruth(), stations=3, poses_per_station=4, seed=2)


def _write(tmp_path, sim):
    f = tmp_path / "s.csv"
    write_session_csv(f, sim.t, sim.w, sim.q, sim.p_meas)
    return f


def test_round_trip_and_stations(tmp_path, sim):
    f = _write(tmp_path, sim)
    assert is_session(f)
    log = read_session_csv(f, 2, 8)
    m = np.isfinite(sim.p_meas[:, 0])
    np.testing.assert_array_equal(log.measured, m)
    # the file prints mm to 5 decimals: 5e-9 m
    np.testing.assert_allclose(log.p[m, 0], sim.p_meas[m], atol=6e-9)
    st = find_stations(log)
    assert st.n == 3 and st.moving.size == 0
    np.testing.assert_array_equal(st.station, sim.station[st.sample])


def _lines(f):
    return f.read_text().splitlines()


def _edit(tmp_path, sim, fn):
    f = _write(tmp_path, sim)
    lines = _lines(f)
    fn(lines)
    f.write_text("\n".join(lines) + "\n")
    return f


def test_non_monotonic_t_is_refused_with_the_row(tmp_path, sim):
    def swap(lines):
        cells = lines[11].split(",")
        cells[0] = "0.0"
        lines[11] = ",".join(cells)
    f = _edit(tmp_path, sim, swap)
    with pytest.raises(CalibrationError, match=r"row 11, column 't'.*expected t increasing"):
        read_session_csv(f, 2, 8)


def test_gap_in_the_wheel_log_is_refused(tmp_path, sim):
    def blank(lines):
        cells = lines[30].split(",")
        cells[2] = ""
        lines[30] = ",".join(cells)
    with pytest.raises(CalibrationError, match=r"row 30, column 'w2'.*gap in the wheel log"):
        read_session_csv(_edit(tmp_path, sim, blank), 2, 8)

    def drop(lines):
        del lines[40:80]
    with pytest.raises(CalibrationError, match=r"row 40, column 't'.*gap in the wheel log"):
        read_session_csv(_edit(tmp_path, sim, drop), 2, 8)


def test_nan_is_refused(tmp_path, sim):
    def nan(lines):
        cells = lines[5].split(",")
        cells[4] = "nan"
        lines[5] = ",".join(cells)
    with pytest.raises(CalibrationError, match=r"row 5, column 'q2'.*not a finite number"):
        read_session_csv(_edit(tmp_path, sim, nan), 2, 8)


def test_partial_measurement_is_refused(tmp_path, sim):
    k = int(np.flatnonzero(np.isfinite(sim.p_meas[:, 0]))[0]) + 1

    def part(lines):
        cells = lines[k].split(",")
        cells[-1] = ""
        lines[k] = ",".join(cells)
    with pytest.raises(CalibrationError, match=rf"row {k}, column 'z'.*all three coordinates"):
        read_session_csv(_edit(tmp_path, sim, part), 2, 8)


def test_missing_column_is_named(tmp_path, sim):
    def drop_q8(lines):
        for i, line in enumerate(lines):
            cells = line.split(",")
            del cells[10]
            lines[i] = ",".join(cells)
    with pytest.raises(CalibrationError, match="q8"):
        read_session_csv(_edit(tmp_path, sim, drop_q8), 2, 8)


def test_measurement_while_moving_is_flagged_not_used(tmp_path, sim):
    moving = int(np.flatnonzero(sim.station == -1)[10])

    def add(lines):
        cells = lines[moving + 1].split(",")
        cells[-3:] = ["1.0", "2.0", "3.0"]
        lines[moving + 1] = ",".join(cells)
    log = read_session_csv(_edit(tmp_path, sim, add), 2, 8)
    st = find_stations(log)
    assert st.moving.tolist() == [moving] and moving not in st.sample.tolist()
