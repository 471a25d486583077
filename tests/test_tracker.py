"""The canonical tracker CSV: reading, writing, and one test per malformed input."""
import math
import re

import numpy as np
import pytest

from manipcal.errors import CalibrationError, CalibrationWarning
from manipcal.io.tracker import (
    TrackerData,
    check_enough_poses,
    euler_xyz_deg_from_rotation,
    read_tracker_csv,
    rotation_from_euler_xyz_deg,
    write_tracker_csv,
)

N_JOINTS = 3
LIMIT = np.deg2rad([170.0, 120.0, 170.0])
HEADER = "q1,q2,q3,x,y,z"
GOOD_ROWS = ["0.1,0.2,0.3,812.5,-13.25,440.0",
             "-0.4,1.0,-2.5,640.0,220.0,300.5",
             "1.5,-1.9,2.9,300.0,-510.0,700.0"]


def write(tmp_path, lines, name="poses.csv"):
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def read(path, **kw):
    return read_tracker_csv(path, N_JOINTS, -LIMIT, LIMIT, **kw)


# --- good files ---------------------------------------------------------------------------

def test_reads_minimal_file(tmp_path):
    data = read(write(tmp_path, [HEADER] + GOOD_ROWS))
    assert data.n == 3
    np.testing.assert_array_equal(data.q[1], [-0.4, 1.0, -2.5])
    # mm -> m: one multiplication by 1e-3, exact to a rounding of the last bit
    np.testing.assert_allclose(data.p[0], [0.8125, -0.01325, 0.44], rtol=1e-15)
    assert list(data.station) == ["0", "0", "0"]
    assert data.temp_c is None and data.rot is None and data.direction is None
    np.testing.assert_array_equal(data.rows, [1, 2, 3])
    assert data.source == str(tmp_path / "poses.csv")


def test_degree_columns_are_converted(tmp_path):
    path = write(tmp_path, ["q1_deg,q2,q3_deg,x,y,z", "90,0.5,-45,800,0,400"])
    data = read(path)
    np.testing.assert_allclose(data.q[0], [math.pi / 2, 0.5, -math.pi / 4], rtol=1e-15)


def test_semicolon_with_decimal_comma(tmp_path):
    path = write(tmp_path, ["q1;q2;q3;x;y;z;station", "0,1;0,2;0,3;812,5;-13,25;440;B"])
    data = read(path)
    np.testing.assert_array_equal(data.q[0], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(data.p[0] * 1e3, [812.5, -13.25, 440.0], rtol=1e-15)
    assert data.station[0] == "B"


def test_extra_columns_ignored_and_blank_lines_keep_row_numbers(tmp_path):
    path = write(tmp_path, [HEADER + ",comment", GOOD_ROWS[0] + ",first", "",
                            GOOD_ROWS[1] + ",third line"])
    with pytest.warns(CalibrationWarning, match=r"column 'comment' not read"):   # not read, and said so
        data = read(path)
    assert data.n == 2
    # the blank line is data row 2, as a spreadsheet shows it
    np.testing.assert_array_equal(data.rows, [1, 3])


def test_optional_columns(tmp_path):
    path = write(tmp_path, [HEADER + ",station,temp_c,rx,ry,rz,dir1,dir2,dir3",
                            GOOD_ROWS[0] + ",S1,21.5,90,0,0,1,-1,0",
                            GOOD_ROWS[1] + ",S2,22.0,0,30,0,+1,1,-1"])
    data = read(path)
    assert list(data.station) == ["S1", "S2"]
    np.testing.assert_array_equal(data.temp_c, [21.5, 22.0])
    np.testing.assert_allclose(data.rot[0], [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-15)
    np.testing.assert_array_equal(data.direction, [[1, -1, 0], [1, 1, -1]])


def test_noise_free_points_read_when_all_three_columns_are_there(tmp_path):
    # x_true, y_true, z_true (mm, as `manipcal simulate` writes them): the report's noise floor
    path = write(tmp_path, [HEADER + ",x_true,y_true,z_true", GOOD_ROWS[0] + ",812.4,-13.2,440.1"])
    np.testing.assert_allclose(read(path).p_true, [[0.8124, -0.0132, 0.4401]], rtol=1e-15)
    assert read(path).subset([0]).p_true.shape == (1, 3)
    # one or two of them are other columns, ignored
    assert read(write(tmp_path, [HEADER + ",x_true", GOOD_ROWS[0] + ",1"], "b.csv")).p_true is None
    assert read(write(tmp_path, [HEADER] + GOOD_ROWS, "c.csv")).p_true is None


def test_round_trip(tmp_path):
    rng = np.random.default_rng(11)
    n = 25
    euler = rng.uniform([-180, -90, -180], [180, 90, 180], size=(n, 3))
    original = TrackerData(
        q=rng.uniform(-LIMIT, LIMIT, size=(n, N_JOINTS)),
        p=rng.uniform(-2.0, 2.0, size=(n, 3)),
        station=np.array(["A", "B, left"] * 12 + ["A"]),  # a comma inside a name gets quoted
        temp_c=rng.uniform(18, 26, size=n),
        rot=rotation_from_euler_xyz_deg(*euler.T),
        direction=rng.integers(-1, 2, size=(n, N_JOINTS)).astype(float),
        source="memory",
        rows=np.arange(1, n + 1),
    )
    path = tmp_path / "out.csv"
    write_tracker_csv(path, original, extra={"residual_mm": rng.normal(size=n),
                                             "note": np.array(["x"] * n)})
    with pytest.warns(CalibrationWarning, match=r"column 'note' not read"):
        back = read(path)
    np.testing.assert_array_equal(back.q, original.q)  # written with repr: bit-exact
    # m -> mm -> m: two roundings of the unit conversion on values below 2 m
    np.testing.assert_allclose(back.p, original.p, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(back.station, original.station)
    np.testing.assert_array_equal(back.temp_c, original.temp_c)
    # through Euler angles and back: a few ulps of trigonometry per element
    np.testing.assert_allclose(back.rot, original.rot, atol=1e-13)
    np.testing.assert_array_equal(back.direction, original.direction)
    np.testing.assert_array_equal(back.rows, original.rows)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]  # no temporary left


def test_never_modifies_input(tmp_path):
    path = write(tmp_path, [HEADER] + GOOD_ROWS)
    before = path.read_bytes()
    data = read(path)
    with pytest.raises(CalibrationError, match="poses.csv: this is the file the data was read"):
        write_tracker_csv(path, data)
    assert path.read_bytes() == before


def test_subset(tmp_path):
    lines = [HEADER + ",station"] + [r + f",S{k}" for k, r in enumerate(GOOD_ROWS)]
    data = read(write(tmp_path, lines))
    sub = data.subset(np.array([False, True, True]))
    assert sub.n == 2
    np.testing.assert_array_equal(sub.rows, [2, 3])
    assert list(sub.station) == ["S1", "S2"]
    np.testing.assert_array_equal(data.subset([2, 0]).q, data.q[[2, 0]])
    assert data.subset(1).n == 1


def test_check_enough_poses(tmp_path):
    rows = [f"0.1,0.2,{0.01 * k},{800 + k},{k * 3},400" for k in range(20)]   # 20 distinct poses
    data = read(write(tmp_path, [HEADER] + rows))
    with pytest.raises(CalibrationError, match=r"poses.csv: 20 poses give 60 position equations, "
                                               r"fewer than the 74 parameters .*at least 25 poses"):
        check_enough_poses(data, 74)
    check_enough_poses(data, 60)  # exactly determined is allowed


# --- rotations ----------------------------------------------------------------------------

def _elementary(axis, deg):
    c, s_ = np.cos(np.deg2rad(deg)), np.sin(np.deg2rad(deg))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s_, s_, c
    return R


def test_euler_is_the_product_of_elementary_rotations():
    """Intrinsic XYZ: R = Rx(rx) Ry(ry) Rz(rz), each written out here (not through scipy)."""
    rng = np.random.default_rng(3)
    euler = rng.uniform([-180, -90, -180], [180, 90, 180], size=(200, 3))
    expected = [_elementary(0, a) @ _elementary(1, b) @ _elementary(2, c) for a, b, c in euler]
    # scipy goes through quaternions: a few ulps on unit entries
    np.testing.assert_allclose(rotation_from_euler_xyz_deg(*euler.T), expected, atol=1e-14)
    assert rotation_from_euler_xyz_deg(10.0, 20.0, 30.0).shape == (1, 3, 3)   # scalars: one rotation


def test_euler_round_trip_including_gimbal_lock():
    rng = np.random.default_rng(5)
    euler = rng.uniform([-180, -90, -180], [180, 90, 180], size=(200, 3))
    euler[:3, 1], euler[3:6, 1] = 90.0, -90.0
    R = rotation_from_euler_xyz_deg(*euler.T)
    back = euler_xyz_deg_from_rotation(R)
    # the angles are not unique at the lock; the rotation is: compare matrices, ulp level
    np.testing.assert_allclose(rotation_from_euler_xyz_deg(*back.T), R, atol=1e-12)
    # away from the lock the angles themselves come back (1e-9 deg: arctan2 near +-180 deg)
    np.testing.assert_allclose(back[6:], euler[6:], atol=1e-9)
    assert np.all(back[:6, 2] == 0.0)


# --- malformed input: one test each ---------------------------------------------------------

def test_empty_file(tmp_path):
    path = write(tmp_path, [""], name="empty.csv")
    with pytest.raises(CalibrationError, match=r"empty.csv: the file is empty; expected a header "
                                               r"row with q1..q3"):
        read(path)


def test_header_without_rows(tmp_path):
    with pytest.raises(CalibrationError, match=r"poses.csv: header row: no data rows"):
        read(write(tmp_path, [HEADER]))


def test_missing_position_column(tmp_path):
    path = write(tmp_path, ["q1,q2,q3,x,z", "0,0,0,800,400"])
    with pytest.raises(CalibrationError,
                       match=r"poses.csv: header row, column 'y': missing column\(s\) y; the file "
                             r"has \['q1', 'q2', 'q3', 'x', 'z'\]; expected q1..q3 .*x, y, z"):
        read(path)


def test_missing_joint_column(tmp_path):
    path = write(tmp_path, ["q1,q3,x,y,z", "0,0,800,0,400"])
    with pytest.raises(CalibrationError, match=r"poses.csv: header row, column 'q2': missing "
                                               r"column\(s\) q2; the file has"):
        read(path)


def test_too_many_joint_columns(tmp_path):
    path = write(tmp_path, ["q1,q2,q3,q4,x,y,z", "0,0,0,0,800,0,400"])
    with pytest.raises(CalibrationError, match=r"poses.csv: header row, column 'q4': the robot "
                                               r"has 3 joints, the file has q1..q4"):
        read(path)


def test_duplicate_column(tmp_path):
    path = write(tmp_path, ["q1,q2,q3,x,y,z,x", "0,0,0,800,0,400,801"])
    with pytest.raises(CalibrationError, match=r"poses.csv: header row, column 'x': column 'x' "
                                               r"appears twice \(columns 4 and 7\)"):
        read(path)


def test_joint_given_in_rad_and_deg(tmp_path):
    path = write(tmp_path, ["q1,q2,q3,q2_deg,x,y,z", "0,0,0,0,800,0,400"])
    with pytest.raises(CalibrationError, match=r"poses.csv: header row, column 'q2': joint 2 is "
                                               r"given twice \(q2 and q2_deg\)"):
        read(path)


def test_empty_cell(tmp_path):
    path = write(tmp_path, [HEADER, GOOD_ROWS[0], "0.1,,0.3,800,0,400"])
    with pytest.raises(CalibrationError, match=r"poses.csv: row 2, column 'q2': empty cell, "
                                               r"expected an angle in rad"):
        read(path)


def test_nan_cell(tmp_path):
    path = write(tmp_path, [HEADER, GOOD_ROWS[0], GOOD_ROWS[1], "0.1,0.2,0.3,800,nan,400"])
    with pytest.raises(CalibrationError, match=r"poses.csv: row 3, column 'y': 'nan' is not a "
                                               r"finite number, expected a position in mm"):
        read(path)


def test_text_in_number(tmp_path):
    path = write(tmp_path, [HEADER, "0.1,0.2,abc,800,0,400"])
    with pytest.raises(CalibrationError, match=r"poses.csv: row 1, column 'q3': 'abc' is not a "
                                               r"number"):
        read(path)


def test_wrong_cell_count(tmp_path):
    path = write(tmp_path, [HEADER, GOOD_ROWS[0], "0.1,0.2,0.3,800,0"])
    with pytest.raises(CalibrationError, match=r"poses.csv: row 2: 5 cells, the header has 6"):
        read(path)


def test_beyond_joint_limit(tmp_path):
    path = write(tmp_path, [HEADER, GOOD_ROWS[0], "0.1,2.2,0.3,800,0,400"])
    with pytest.raises(CalibrationError, match=r"poses.csv: row 2, column 'q2': 2.2 rad "
                                               r"\(126.1 deg\) is beyond the limit of joint 2, "
                                               r"\[-120, 120\] deg"):
        read(path)


def test_beyond_joint_limit_in_degree_column(tmp_path):
    path = write(tmp_path, ["q1,q2_deg,q3,x,y,z", "0.1,-125,0.3,800,0,400"])
    with pytest.raises(CalibrationError, match=r"poses.csv: row 1, column 'q2_deg': -125.0 deg "
                                               r"\(-125 deg\) is beyond the limit of joint 2"):
        read(path)


def test_degrees_in_radian_column_beyond_a_turn(tmp_path):
    path = write(tmp_path, [HEADER, "0.1,0.2,95,800,0,400", "0.1,0.2,-35,800,0,400", "0.1,0.2,20,800,0,400"])
    with pytest.raises(CalibrationError, match=r"poses.csv: row 1, column 'q3': 95.0 is more than "
                                               r"a full turn in radians; the column looks like degrees; "
                                               r"name the column q3_deg"):
        read(path)


@pytest.mark.parametrize("cell, message", [
    ("95", r"row 3, column 'q3': 95.0 is more than a full turn in radians; 1 of the column's 3 rows is beyond"),
    ("3.5", r"row 3, column 'q3': 3.5 rad \(200.5 deg\) is beyond the limit .* 1 of the column's 3 rows is beyond"),
])
def test_one_bad_cell_is_not_a_column_in_degrees(tmp_path, cell, message):
    """One impossible cell among radians is named as a wrong cell, not as "the column looks like
    degrees" (a column of 0.3, -2.5 and 95 is no column of degrees)."""
    path = write(tmp_path, [HEADER] + GOOD_ROWS[:2] + [f"1.5,-1.9,{cell},300.0,-510.0,700.0"])
    with pytest.raises(CalibrationError, match=message + r" \+-pi rad, the others read as radians: a wrong cell\?") as exc:
        read(path)
    assert "degrees" not in str(exc.value)


def test_degrees_in_radian_column_within_a_turn(tmp_path):
    # 5 and -4 are below 2 pi but beyond the +-170 deg limit; as degrees they fit
    path = write(tmp_path, ["q1,q2,q3,x,y,z", "5,0.2,0.3,800,0,400", "-4,0.2,0.3,800,0,400"])
    with pytest.raises(CalibrationError, match=r"poses.csv: row 1, column 'q1': 5.0 rad .* beyond "
                                               r"the limit .*the column looks like degrees; name the column "
                                               r"q1_deg"):
        read(path)


@pytest.mark.parametrize("header, rows, column", [
    ("q1_deg,q2_deg,q3_deg", ["0.1,0.2,0.3", "-0.4,1.0,-2.5", "1.5,-1.9,2.9"], "q3_deg"),   # all in radians
    ("q1,q2,q3_deg", ["0.1,0.2,0.3", "-0.4,1.0,-2.5", "1.5,-1.9,2.9"], "q3_deg"),          # one column
])
def test_radians_in_degree_columns(tmp_path, header, rows, column):
    """Degree columns whose values all lie within a full turn in radians while the joints move:
    radians (they ran to a 689 mm nominal error, exit 0)."""
    path = write(tmp_path, [header + ",x,y,z"] + [r + ",800,0,400" for r in rows])
    with pytest.raises(CalibrationError, match=rf"poses.csv: row 3, column '{column}': every value of the degree "
                                               r"column.* is within \+-6.28 \(a full turn in radians; largest 2.9\).*"
                                               r"looks like radians; name the column"):
        read(path)


def test_degree_columns_of_a_joint_held_still_are_degrees(tmp_path):
    """A degree column that does not move (a joint held at 0 deg, 2 deg) is no evidence of radians."""
    data = read(write(tmp_path, ["q1,q2_deg,q3,x,y,z", "0.1,2,0.3,800,0,400", "-0.4,2,-2.5,640,220,300"]))
    np.testing.assert_allclose(data.q[:, 1], np.deg2rad(2.0), rtol=1e-15)


def test_metres_in_millimetre_columns(tmp_path):
    path = write(tmp_path, [HEADER, "0.1,0.2,0.3,0.8125,-0.013,0.44",
                            "0.1,0.2,0.3,0.64,0.22,1.3"])
    with pytest.raises(CalibrationError, match=r"poses.csv: row 2, column 'z': every x, y, z is "
                                               r"below 5 .*looks like metres; the format wants "
                                               r"millimetres"):
        read(path)


def test_partial_orientation(tmp_path):
    path = write(tmp_path, [HEADER + ",rx,ry", GOOD_ROWS[0] + ",0,0"])
    with pytest.raises(CalibrationError, match=r"poses.csv: header row, column 'rz': the "
                                               r"orientation needs rx, ry and rz"):
        read(path)


def test_partial_directions(tmp_path):
    path = write(tmp_path, [HEADER + ",dir1,dir3", GOOD_ROWS[0] + ",1,1"])
    with pytest.raises(CalibrationError, match=r"poses.csv: header row, column 'dir2': approach "
                                               r"directions need dir1..dir3; missing dir2"):
        read(path)


def test_bad_direction_value(tmp_path):
    path = write(tmp_path, [HEADER + ",dir1,dir2,dir3", GOOD_ROWS[0] + ",1,1,0",
                            GOOD_ROWS[1] + ",1,2,0"])
    with pytest.raises(CalibrationError, match=r"poses.csv: row 2, column 'dir2': 2.0 is not an "
                                               r"approach direction, expected \+1, -1 or 0"):
        read(path)


def test_empty_station(tmp_path):
    path = write(tmp_path, [HEADER + ",station", GOOD_ROWS[0] + ",A", GOOD_ROWS[1] + ","])
    with pytest.raises(CalibrationError, match=r"poses.csv: row 2, column 'station': empty cell, "
                                               r"expected a station name"):
        read(path)


def test_missing_file(tmp_path):
    with pytest.raises(CalibrationError, match=r"nowhere.csv: no such file"):
        read(tmp_path / "nowhere.csv")


# --- limit tolerance and prismatic joints ------------------------------------------------------

def test_reading_just_past_a_limit_is_accepted_with_a_warning(tmp_path):
    # joint 2's limit is 120 deg = 2.0944 rad: 2.0990 rad is 0.26 deg past (default tolerance 0.5 deg)
    path = write(tmp_path, [HEADER, GOOD_ROWS[0], "0.1,2.099,0.3,800,0,400", "0.1,-2.097,0.3,800,0,400"])
    with pytest.warns(CalibrationWarning, match=r"poses.csv: column 'q2': joint 2 is past its limit "
                                                 r"\[-120, 120\] deg in rows 2, 3, by up to 0.264 deg; "
                                                 r"accepted \(within the limit tolerance of 0.5 deg"):
        data = read(path)
    assert data.q[1, 1] == 2.099                       # kept as read, not clipped
    with pytest.raises(CalibrationError, match=r"row 2, column 'q2': 2.099 rad .* by 0.264 deg, more than "
                                               r"the limit tolerance of 0 deg"):
        read(path, limit_tol=0.0)


def test_rounding_at_a_limit_is_silent(tmp_path):
    import warnings
    path = write(tmp_path, [HEADER, f"0.1,{repr(float(LIMIT[1]) + 5e-7)},0.3,800,0,400"])
    with warnings.catch_warnings():
        warnings.simplefilter("error", CalibrationWarning)
        read(path)


def test_prismatic_joint_is_read_in_metres(tmp_path):
    kw = dict(lower=[-3.0, 0.0, -3.0], upper=[3.0, 0.35, 3.0], joint_types=["revolute", "prismatic", "revolute"])
    path = write(tmp_path, [HEADER, "0.1,0.3505,0.3,800,0,400"])       # 0.5 mm past: accepted (1 mm)
    with pytest.warns(CalibrationWarning, match=r"joint 2 is past its limit \[0, 0.35\] m in row 1, by up "
                                                 r"to 0.5 mm; accepted \(within the limit tolerance of 1 mm"):
        read_tracker_csv(path, 3, **kw)
    path = write(tmp_path, [HEADER, "0.1,0.3525,0.3,800,0,400"])       # 2.5 mm past
    with pytest.raises(CalibrationError, match=r"row 1, column 'q2': 0.3525 m is beyond the limit of joint 2 "
                                               r"\(prismatic\), \[0, 0.35\] m, by 2.5 mm, more than the limit "
                                               r"tolerance of 1 mm"):
        read_tracker_csv(path, 3, **kw)
    with pytest.warns(CalibrationWarning, match=r"by up to 2.5 mm; accepted \(within the limit tolerance of 3 mm"):
        read_tracker_csv(path, 3, limit_tol=(0.0, 3e-3), **kw)   # a 3 mm tolerance accepts it
    path = write(tmp_path, ["q1,q2_deg,q3,x,y,z", "0.1,0.3,0.3,800,0,400"])
    with pytest.raises(CalibrationError, match=r"column 'q2_deg': joint 2 is prismatic: its value is a "
                                               r"length in m, not an angle; name the column q2"):
        read_tracker_csv(path, 3, **kw)


def test_parse_limit_tolerance():
    from manipcal.io.tracker import LIMIT_TOLERANCE, parse_limit_tolerance
    assert parse_limit_tolerance("0.5deg,1mm") == pytest.approx(LIMIT_TOLERANCE, rel=1e-15)
    assert parse_limit_tolerance("1mm, 0.01rad") == pytest.approx((0.01, 1e-3), rel=1e-15)
    assert parse_limit_tolerance("2deg") == pytest.approx((math.radians(2), LIMIT_TOLERANCE[1]), rel=1e-15)
    for bad, why in (("1", "not a value with its unit"), ("1deg,2rad", "revolute tolerance twice"),
                     ("-1deg", "not a value with its unit"), ("1 inch", "not a value with its unit")):
        with pytest.raises(CalibrationError, match=why):
            parse_limit_tolerance(bad)


# --- columns no format has -----------------------------------------------------------------

@pytest.mark.parametrize("name, nearest", [
    ("Station", "station"),          # a capital: the column was dropped and two stations merged
    ("station\u200b", "station"),    # a zero-width space pasted with the name
    ("ｔｅｍｐ_ｃ", "temp_c"),        # full-width letters (an East Asian input method)
    ("\u0445_true", "x_true"),        # a Cyrillic x (a keyboard layout slip)
    ("tmp_c", "temp_c"),             # a typo
    ("colour", None),                # nothing near it: named, without a guess
])
def test_an_unknown_column_is_named_with_the_nearest_known_one(tmp_path, name, nearest):
    """A column that no manipcal format has is not dropped in silence: a warning names it (with
    repr, so an invisible character shows) and the nearest known column."""
    path = write(tmp_path, [HEADER + f",{name}"] + [r + ",A" for r in GOOD_ROWS])
    hint = "" if nearest is None else rf" \(did you mean '{nearest}'\?\)"
    with pytest.warns(CalibrationWarning, match=rf"poses.csv: column {re.escape(repr(name))}{hint} not read: not "
                                                 r"a column of the format \(q1..q3 .*\); rename it to be read, "
                                                 r"or drop it") as rec:
        data = read(path)
    assert len(rec) == 1 and list(data.station) == ["0", "0", "0"]


def test_known_columns_that_are_not_read_are_silent(tmp_path):
    """What manipcal's own writers add (the IPA import's goals, a simulation's true points,
    predictions.csv's errors) is no misspelling."""
    import warnings
    extra = "x_true,y_true,z_true,source_row,goal_x,std_rz,err_cal_mm,split,u95_mm,x2,plane"
    path = write(tmp_path, [HEADER + ",station,temp_c," + extra] + [r + ",A,20" + ",1" * 11 for r in GOOD_ROWS])
    with warnings.catch_warnings():
        warnings.simplefilter("error", CalibrationWarning)
        read(path)
