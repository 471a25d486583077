"""The bad-argument cases of every command and the input files they refer to, shared by
tests/test_cli_errors.py and tests/test_cli_consistency.py (the ``files`` fixture of conftest.py
builds the files once per module)."""
from __future__ import annotations

import shutil
from pathlib import Path

from manipcal.__main__ import main

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "iiwa7_tracker.csv"


def make_files(tmp_path_factory) -> dict:
    """Inputs the cases refer to: a calibration, a session, broken files."""
    from helpers import true_diff_spec, write_square_session

    d = tmp_path_factory.mktemp("fuzz")
    shutil.copy(EXAMPLE, d / "ex.csv")
    assert main(["calibrate", str(d / "ex.csv"), "--effects", "geometry", "--no-plots",
                 "--out", str(d / "cal")]) == 0
    session = write_square_session(d / "sessions", true_diff_spec())
    (d / "garbage.csv").write_text("this,is\nnot,a tracker file\n")
    (d / "garbage.toml").write_text("drive = [unclosed\n")
    (d / "garbage.json").write_text("{not json")
    omni = d / "omni" / "990101000001"                 # a 3-wheel session: not the diff base of S
    omni.mkdir(parents=True)
    (omni / f"{omni.name}_metadata.csv").write_text("type,omni3\nngear,43.7\nencRes,64\nLi,0.2,0.2,0.2\n"
                                                    "Di,0.102,0.102,0.102\nN,1\n")
    (omni / f"{omni.name}_run-01.csv").write_text("0,0,0,0,0,0,0\n0.05,0.001,0,0.002,3,4,5\n")
    (d / "garbage.srdf").write_text("<robot><disable_collisions link1='a'")
    from manipcal.io.resources import data_dir
    spec = (data_dir("robots") / "optiodom_diff.toml").read_text()
    (d / "spec_mm.toml").write_text(spec.replace("diameter_m = 0.084", "diameter_m = 84"))
    (d / "empty").mkdir()
    rows = (d / "ex.csv").read_text().splitlines()
    col = rows[0].split(",").index("station")
    cells = rows[3].split(",")
    cells[col] = "B"                                  # data row 3 on a station the calibration lacks
    (d / "station_b.csv").write_text("\n".join(rows[:3] + [",".join(cells)] + rows[4:]) + "\n")
    return {"EX": str(d / "ex.csv"), "CAL": str(d / "cal" / "calibration.json"), "OUT": str(d / "cal"),
            "S": str(session), "META": str(session / f"{session.name}_metadata.csv"),
            "GCSV": str(d / "garbage.csv"), "GTOML": str(d / "garbage.toml"),
            "GJSON": str(d / "garbage.json"), "EMPTY": str(d / "empty"), "D": str(d),
            "MISSING": str(d / "no_such_file.csv"), "STB": str(d / "station_b.csv"), "OMNI": str(omni), "NOSIDE": str(_without_side(session, d / "noside"))}


def _without_side(session: Path, folder: Path) -> Path:
    """A copy of the session whose metadata has no square side L (as the circular sessions)."""
    shutil.copytree(session, folder / session.name)
    meta = folder / session.name / f"{session.name}_metadata.csv"
    meta.write_text("".join(line for line in meta.read_text().splitlines(keepends=True) if not line.startswith("L,")))
    return folder / session.name


# (argv with placeholders, a word the one line must contain: the argument or the file it names)
CASES = [
    # top level
    ("", "COMMAND"),
    ("bogus", "bogus"),
    ("--bogus", "COMMAND"),
    # calibrate: the example and its neighbours
    ("calibrate EX --test-fraction 1.5", "--test-fraction"),
    ("calibrate EX --test-fraction -0.1", "--test-fraction"),
    ("calibrate EX --test-fraction nan", "--test-fraction"),
    ("calibrate EX --test-fraction x", "--test-fraction"),
    ("calibrate EX --test-fraction 0.9 --out D/o1", "test fraction"),
    ("calibrate", "data"),
    ("calibrate MISSING --out D/o2", "no_such_file.csv"),
    ("calibrate GCSV --out D/o3", "garbage.csv"),
    ("calibrate EMPTY --out D/o4", "empty"),
    ("calibrate EX --seed x", "--seed"),
    ("calibrate EX --seed -1 --out D/o16", "--seed"),      # was a numpy ValueError traceback (every --seed)
    ("simulate --seed -1 --out D/s.csv", "--seed"),
    ("plan --poses 5 --seed -1 --out D/pl.csv", "--seed"),
    ("identifiability --seed -1", "--seed"),
    ("calibrate EX --urdf nosuch --out D/o5", "nosuch"),
    ("calibrate EX --tip nosuch_frame --out D/o6", "nosuch_frame"),
    ("calibrate EX --effects magic --out D/o7", "magic"),
    ("calibrate EX --effects compliance@9 --out D/o8", "compliance@9"),
    ("calibrate EX --effects compliance@x --out D/o9", "compliance@x"),
    ("calibrate EX --effects transmission@2+mass --out D/o10", "transmission@2+mass"),
    ("calibrate EX --error-model foo", "--error-model"),
    ("calibrate EX --model foo", "--error-model"),
    ("calibrate EX --limit-tolerance 5parsecs", "--limit-tolerance"),
    ("calibrate EX --urdf ur10 --out D/o11", "ex.csv"),
    ("calibrate EX --out EX", "ex.csv"),
    ("calibrate EX --out CAL", "calibration.json"),
    ("calibrate EX --urdf GCSV --out D/o12", "garbage.csv"),
    ("calibrate EX --out EX/sub", "ex.csv: is a file, not a folder"),     # was found after the fits
    ("predict CAL EX --out EX/p.csv", "ex.csv: is a file, not a folder"),  # was "File exists"
    ("base S --json EX/b.json --no-diagnosis", "ex.csv: is a file"),      # was found after the fits
    ("base S --plots EX/plots --no-diagnosis", "ex.csv: is a file"),
    ("calibrate EX --effects , --out D/o17", "--effects ','"),              # fitted the nominal model only
    ("calibrate EX --tip iiwa_link_0 --out D/o18", "'iiwa_link_0' has no joint"),   # was "n_joints must be ..."
    ("calibrate EX --tool0 0,0,50 --out D/o14", "--tool0"),                 # were ignored on a tracker CSV
    ("calibrate EX --socket-distance A,B,100 --out D/o15", "--socket-distance"),
    # predict
    ("predict", "calibration"),
    ("predict MISSING EX --out D/p.csv", "no_such_file.csv"),
    ("predict GJSON EX --out D/p.csv", "garbage.json"),
    ("predict CAL MISSING --out D/p.csv", "no_such_file.csv"),
    ("predict CAL GCSV --out D/p.csv", "garbage.csv"),
    ("predict CAL EX --out EX", "--out"),
    ("predict CAL EX --frame moon --out D/p.csv", "--frame"),
    ("predict CAL EX --out EMPTY", "empty"),
    ("predict CAL EX --limit-tolerance 1furlong --out D/p.csv", "--limit-tolerance"),
    ("predict CAL EX --uncertainty --out EX", "--out"),
    ("predict CAL STB --out D/p.csv", "station_b.csv: row 3, column 'station': 'B'"),   # named no file nor row
    # compensate
    ("compensate", "calibration"),
    ("compensate CAL MISSING --out D/c.csv", "no_such_file.csv"),
    ("compensate GJSON EX --out D/c.csv", "garbage.json"),
    ("compensate CAL EX --out EX", "ex.csv"),
    ("compensate CAL EX --fix 9=0 --out D/c.csv", "--fix"),
    ("compensate CAL EX --fix x --out D/c.csv", "--fix"),
    ("compensate CAL EX --tcp 1,2 --out D/c.csv", "--tcp"),
    ("compensate CAL EX --mode cartesian --tcp nan,0,0 --out D/c.csv", "--tcp"),   # was empty x, y, z cells
    ("compensate CAL EX --tcp 1,2,3 --out D/c1.csv", "--mode cartesian"),   # was silently ignored (joint mode)
    ("calibrate EX --tool0 0,0,inf --out D/o13", "--tool0"),
    ("compensate CAL EX --tolerance-mm -1 --out D/c.csv", "--tolerance-mm"),
    ("compensate CAL EX --mode foo --out D/c.csv", "--mode"),
    ("compensate CAL EX --frame moon --out D/c.csv", "--frame"),
    ("compensate CAL STB --out D/c.csv", "station_b.csv: row 3, column 'station': 'B'"),
    ("compensate CAL EX --station nosuch --out D/c.csv", "--station 'nosuch'"),
    # plan
    ("plan", "--poses"),
    ("plan --poses 0", "--poses"),
    ("plan --poses x", "--poses"),
    ("plan --poses 5 --fix 9=0 --out D/pl.csv", "--fix"),
    ("plan --poses 5 --from MISSING --out D/pl.csv", "no_such_file.csv"),
    ("plan --poses 5 --from EX --out EX", "--from"),
    ("plan --poses 5 --criterion Z", "--criterion"),
    ("plan --poses 5 --noise-mm -1", "--noise-mm"),
    ("plan --poses 5 --candidates 0", "--candidates"),
    ("plan --poses 5 --margin-deg -5", "--margin-deg"),
    ("plan --poses 5 --urdf nosuch --out D/pl.csv", "nosuch"),
    ("plan --poses 5 --srdf D/no.srdf --out D/pl.csv", "--srdf"),         # were pinocchio tracebacks
    ("plan --poses 5 --srdf EX --out D/pl.csv", "--srdf"),
    ("plan --poses 5 --srdf D/garbage.srdf --out D/pl.csv", "not readable as XML"),
    ("plan --poses 5 --out EX/pl.csv", "ex.csv: is a file"),               # was found after the planning
    # identifiability
    ("identifiability --urdf nosuch", "nosuch"),
    ("identifiability --error-model xyz", "--error-model"),
    ("identifiability --model xyz", "--error-model"),
    ("identifiability --seed abc", "--seed"),
    ("identifiability MISSING", "no_such_file.csv"),
    ("identifiability GCSV", "garbage.csv"),
    ("identifiability --tip nosuch_frame", "nosuch_frame"),
    ("identifiability EX --urdf ur10", "ex.csv"),
    # simulate: the three and their neighbours
    ("simulate --effect compliance=2e-5 --out D/s.csv", "--effect"),
    ("simulate --effect magic@2=1 --out D/s.csv", "--effect"),
    ("simulate --effect compliance@9=1e-5 --out D/s.csv", "--effect compliance@9=1e-5"),
    ("simulate --effect compliance@0=1e-5 --out D/s.csv", "--effect"),
    ("simulate --effect compliance@2=x --out D/s.csv", "--effect"),
    ("simulate --effect compliance@2=inf --out D/s.csv", "--effect"),
    ("simulate --effect compliance@-1=1 --out D/s.csv", "--effect"),
    ("simulate --fix 9=0 --out D/s.csv", "--fix '9=0'"),
    ("simulate --fix 3 --out D/s.csv", "--fix"),
    ("simulate --fix a=1 --out D/s.csv", "--fix"),
    ("simulate --fix 3=abc --out D/s.csv", "--fix"),
    ("simulate --fix 3=nan --out D/s.csv", "--fix '3=nan'"),   # a NaN pose was a LinAlgError traceback
    ("simulate --fix 3=inf --out D/s.csv", "--fix '3=inf'"),
    ("simulate --fix 3=10 --out D/s.csv", "outside joint 3's limits"),     # wrote poses calibrate refused
    ("simulate --urdf tiago --fix 1=0.5 --out D/s.csv", "limits 0..0.35 m"),
    ("compensate CAL EX --fix 3=10 --out D/c.csv", "outside joint 3's limits"),
    ("simulate --poses 0 --out D/s.csv", "--poses"),
    ("simulate --poses -5 --out D/s.csv", "--poses"),
    ("simulate --poses many --out D/s.csv", "--poses"),
    ("simulate --temp 20 --out D/s.csv", "--temp"),
    ("simulate --temp a,b --out D/s.csv", "--temp"),
    ("simulate --harmonics 0 --out D/s.csv", "--harmonics"),
    ("simulate --harmonics 1,x --out D/s.csv", "--harmonics"),
    ("simulate --stations 0,,1 --out D/s.csv", "--stations"),
    ("simulate --stations a,a --out D/s.csv", "--stations"),   # two registrations, one name in the file
    ("simulate --urdf nosuch --out D/s.csv", "nosuch"),
    ("simulate --poses 5 --out EMPTY", "empty"),
    # inspect
    ("inspect", "dir"),
    ("inspect MISSING --html D/x.html", "no_such_file.csv"),
    ("inspect EMPTY --html D/x.html", "empty"),
    ("inspect OUT --html EMPTY", "empty"),
    ("inspect OUT --colour-by foo", "--colour-by"),
    # base
    ("base", "session"),
    ("base MISSING", "no_such_file.csv"),
    ("base EMPTY", "empty"),
    ("base S --method foo", "--method"),
    ("base S --spec nosuch", "nosuch"),
    ("base S --spec GTOML", "garbage.toml"),
    ("base S --spec GCSV", "garbage.csv"),
    ("base S --validate MISSING", "no_such_file.csv"),
    ("base S --validate EMPTY", "empty"),
    ("base S --json META", "--json"),
    ("base S --json S", "--json"),
    ("base S --method omni", "omni"),
    ("base S --method umbmark --no-tuning --no-align", "--no-tuning, --no-align: options of --method trace"),  # were ignored
    ("base S --spec optiodom_omni3 --no-diagnosis", "optiodom_omni3"),
    ("base S --spec omnipaper_omni3 --method umbmark", "umbmark"),
    ("base S --no-diagnosis --json EMPTY", "--json"),
    ("base S --spec D/spec_mm.toml --no-diagnosis", "looks like millimetres"),   # an 84 m wheel, exit 0
    ("base S --validate OMNI --no-diagnosis --no-tuning", "--validate"),   # was "expected a parameter vector ..."
    ("base S --square-side 1 --no-diagnosis", "--square-side"),      # was silently ignored
    ("base S --double-square --square-side -1", "--square-side"),
    ("base NOSIDE --double-square --no-diagnosis --no-tuning", "--square-side"),   # was 0.75 m, silently
]


def argv(text: str, files: dict) -> list[str]:
    """A case's command line with its placeholders (``EX``, ``CAL``, ``S``...) replaced by the files."""
    out = []
    for tok in text.split():
        for key in sorted(files, key=len, reverse=True):   # longest first: S inside S_..., etc.
            if tok == key or tok.startswith(key + "/"):
                tok = files[key] + tok[len(key):]
                break
        out.append(tok)
    return out


