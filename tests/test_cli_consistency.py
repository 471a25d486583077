"""Options mean the same on every command; the summary says what was fitted; the Python API takes
what it returns; long steps show a progress bar on a terminal only (issue 29, section 3).

The commands run in-process through ``manipcal.__main__.main`` (as tests/test_cli_errors.py),
inputs in temporary folders, the current folder a temporary one where a default ``--out`` is
written.
"""
from __future__ import annotations

import argparse
import ast
import io
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from manipcal.__main__ import build_parser, main, written_line
from cli_cases import CASES, argv as _argv

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "iiwa7_tracker.csv"
COMMANDS = ("calibrate", "predict", "compensate", "identifiability", "simulate", "plan", "inspect", "base")


def _sub(name: str) -> argparse.ArgumentParser:
    for action in build_parser()._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices[name]
    raise AssertionError("no subcommands")


def _options(name: str) -> set[str]:
    """Every option of command ``name``, its own subcommands' too (``fleet calibrate --jobs``)."""
    out, todo = set(), [_sub(name)]
    while todo:
        parser = todo.pop()
        for a in parser._actions:
            out |= set(a.option_strings)
            if isinstance(a, argparse._SubParsersAction):
                todo += list(a.choices.values())
    return out


def _run(argv, capsys) -> tuple[int, str, str]:
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:            # argparse's errors exit through the parser
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def cal_dir(tmp_path_factory):
    """A geometry calibration of the example file."""
    d = tmp_path_factory.mktemp("cal")
    assert main(["calibrate", str(EXAMPLE), "--effects", "geometry", "--no-plots", "--out", str(d / "cal"), "-q"]) == 0
    return d / "cal"


# -- --fix ----------------------------------------------------------------------------------

def _fixed_columns(path: Path):
    """q3 and q5 of every row of a CSV with q1..q7 columns (and maybe others)."""
    lines = path.read_text().splitlines()
    head = lines[0].split(",")
    rows = [line.split(",") for line in lines[1:]]
    return (np.array([float(r[head.index("q3")]) for r in rows]), np.array([float(r[head.index("q5")]) for r in rows]))


@pytest.mark.parametrize("cmd", ["compensate", "plan", "simulate"])
def test_fix_takes_several_pairs_on_every_command(cmd, cal_dir, tmp_path, capsys):
    """``--fix 3=0 5=0.1`` holds both joints on each command (plan and simulate refused the second
    pair: "unrecognized arguments: 5=0.1"), and the option has one help text."""
    out = tmp_path / f"{cmd}.csv"
    argv = {"compensate": ["compensate", cal_dir / "calibration.json", EXAMPLE],
            "plan": ["plan", "--poses", "3", "--candidates", "200"],
            "simulate": ["simulate", "--poses", "20"]}[cmd]
    code, _, err = _run(argv + ["--fix", "3=0", "5=0.1", "--out", out, "-q"], capsys)
    assert code == 0, err
    q3, q5 = _fixed_columns(out)
    assert np.all(q3 == 0.0) and np.all(q5 == 0.1)   # held exactly: never moved by the solvers
    # the repeated form means the same
    out2 = tmp_path / f"{cmd}_2.csv"
    assert _run(argv + ["--fix", "3=0", "--fix", "5=0.1", "--out", out2, "-q"], capsys)[0] == 0
    assert out2.read_text() == out.read_text()


def test_fix_has_one_help_and_one_form():
    actions = [next(a for a in _sub(c)._actions if "--fix" in a.option_strings) for c in ("compensate", "plan", "simulate")]
    assert len({(a.help, a.nargs, a.metavar, type(a).__name__) for a in actions}) == 1


# -- options the messages name ----------------------------------------------------------------

_CMD_OPTION = re.compile(r"\b(" + "|".join(COMMANDS) + r")(?: with)? (--[a-z][a-z0-9-]*)")
_OPTION = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")


def _named_options(cmd: str, text: str) -> list[tuple[str, str]]:
    """(command, option) for every option ``text`` names: of ``cmd``, or of the command named
    just before it ("calibrate with --kinematics")."""
    other = {m.start(2): m.group(1) for m in _CMD_OPTION.finditer(text)}
    return [(other.get(m.start(), cmd), m.group()) for m in _OPTION.finditer(text)]


def _limit_files(d: Path) -> dict:
    """Joint CSVs whose joint 1 is past the iiwa7's limit (2.9671 rad): within the default
    tolerance of 0.5 deg (a warning) and beyond it (an error); both messages name the option."""
    rows = EXAMPLE.read_text().splitlines()
    head = rows[0].split(",")
    out = {}
    for name, q1 in (("within", 2.9671 + np.radians(0.3)), ("beyond", 2.9671 + np.radians(2.0))):
        cells = rows[1].split(",")
        cells[head.index("q1")] = repr(float(q1))
        (d / f"{name}.csv").write_text("\n".join([rows[0], ",".join(cells)] + rows[2:40]) + "\n")
        out[name] = d / f"{name}.csv"
    return out


def test_every_option_a_message_names_is_an_option_of_its_command(files, tmp_path, capsys):
    """Walk the one-line messages of every bad-argument case of test_cli_errors, and of the joint
    readers' limit messages on each command that reads joints: each option named is one the
    command takes (``plan --from`` told the user to pass ``--limit-tolerance``, which plan did not
    take; so did ``identifiability DATA``)."""
    lim = _limit_files(tmp_path)
    cases = [(_argv(c, files), "") for c, _ in CASES]
    for name in ("within", "beyond"):
        cases += [(["plan", "--poses", "3", "--candidates", "200", "--from", str(lim[name]),
                    "--out", str(tmp_path / f"pl_{name}.csv")], "--limit-tolerance"),
                  (["identifiability", str(lim[name])], "--limit-tolerance"),
                  (["predict", files["CAL"], str(lim[name]), "--out", str(tmp_path / f"p_{name}.csv")],
                   "--limit-tolerance")]
    bad, checked = [], 0
    for argv, must in cases:
        code, out, err = _run(argv, capsys)
        text = " ".join(line for line in (out + err).splitlines() if "error:" in line or "warning:" in line)
        assert must in text, (argv, out, err)
        if not argv or argv[0] not in COMMANDS:
            continue
        for cmd, opt in _named_options(argv[0], text):
            checked += 1
            if opt not in _options(cmd) and opt != "--help":
                bad.append((" ".join(argv[:1]), opt, text[:200]))
    assert checked > 100                 # the walk saw the messages
    assert bad == []


def _string_constants(path: Path):
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            yield node.value


#: Options in manipcal's strings that are not manipcal's: headless Chromium's, for the page
#: screenshot of manipcal.viz.arm.
_NOT_OURS = {"manipcal/viz/arm.py"}


def _script_options() -> set[str]:
    """The options the scripts declare (``parser.add_argument("--unit", ...)`` in scripts/*.py):
    the library's messages name some of them (manipcal.io.mocap, for import_mocap.py)."""
    out = set()
    for path in (REPO / "scripts").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "add_argument":
                out |= {a.value for a in node.args if isinstance(a, ast.Constant) and str(a.value).startswith("--")}
    return out


def test_every_option_in_the_library_text_exists_on_some_command():
    """Every ``--option`` written in manipcal's messages, help and docstrings is an option of some
    command or script (a renamed or removed option leaves no hint behind)."""
    every = {s for c in COMMANDS + ("fleet",) for s in _options(c)} | {"--help", "--version"} | _script_options()
    found = {}
    for path in sorted((REPO / "manipcal").rglob("*.py")):
        if path.relative_to(REPO).as_posix() in _NOT_OURS:
            continue
        for text in _string_constants(path):
            for opt in _OPTION.findall(text):
                found.setdefault(opt, path.relative_to(REPO).as_posix())
    assert len(found) > 30
    assert {o: p for o, p in found.items() if o not in every} == {}


# -- --station, --limit-tolerance, --out -------------------------------------------------------

def test_predict_takes_station_as_compensate(tmp_path, capsys):
    """``predict --station B`` predicts every pose in station B's frame, as ``compensate --station``
    takes every target in it; both options have the same help."""
    sim, out = tmp_path / "sim.csv", tmp_path / "cal"
    assert _run(["simulate", "--poses", "240", "--stations", "A,B", "--out", sim, "-q"], capsys)[0] == 0
    assert _run(["calibrate", sim, "--effects", "geometry", "--no-plots", "--out", out, "-q"], capsys)[0] == 0
    rows = sim.read_text().splitlines()
    head = rows[0].split(",")
    q_cols = [head.index(f"q{j}") for j in range(1, 8)]
    poses = tmp_path / "poses.csv"                # joints only: no station column
    poses.write_text("\n".join(",".join(line.split(",")[k] for k in q_cols) for line in rows[:21]) + "\n")
    pred = tmp_path / "pred.csv"
    code, _, err = _run(["predict", out / "calibration.json", poses, "--station", "B", "--out", pred], capsys)
    assert code == 0, err
    import manipcal
    cal = manipcal.load_calibration(out / "calibration.json")
    q = np.array([[float(line.split(",")[k]) for k in q_cols] for line in rows[1:21]])
    got = np.array([[float(v) for v in line.split(",")] for line in pred.read_text().splitlines()[1:]])
    # the file holds repr() of the mm values: equal to the API's metres x 1000 to round-off
    assert np.allclose(got, cal.predict(q, station="B") * 1e3, rtol=0, atol=1e-9)
    assert not np.allclose(got, cal.predict(q, station="A") * 1e3, atol=1.0)   # A's frame is another
    code, _, err = _run(["predict", out / "calibration.json", poses, "--station", "C", "--out", tmp_path / "c.csv"],
                        capsys)
    assert code == 2 and "--station 'C'" in err and "['A', 'B']" in err
    helps = {c: next(a for a in _sub(c)._actions if "--station" in a.option_strings).help
             for c in ("predict", "compensate")}
    assert helps["predict"].replace("pose", "target") == helps["compensate"]


def test_plan_from_takes_limit_tolerance(tmp_path, capsys):
    """``plan --from`` reads the measured poses with the limit tolerance of every other reader of
    joints: past the limit by 2 deg is an error naming the option, accepted with it."""
    lim = _limit_files(tmp_path)
    base = ["plan", "--poses", "3", "--candidates", "200", "--from", lim["beyond"]]
    code, _, err = _run(base + ["--out", tmp_path / "a.csv"], capsys)
    assert code == 2 and "--limit-tolerance" in err, err
    code, _, err = _run(base + ["--limit-tolerance", "3deg", "--out", tmp_path / "b.csv", "-q"], capsys)
    assert code == 0, err
    assert (tmp_path / "b.csv").exists()


#: The commands whose job is to write files, the default of their --out.
WRITERS = {"calibrate": "out", "predict": "predicted.csv", "compensate": "commands.csv", "simulate": "simulated.csv",
           "plan": "poses.csv"}


@pytest.mark.parametrize("cmd", sorted(WRITERS))
def test_out_has_a_default_shown_in_help(cmd):
    """One rule: every command that writes takes ``--out``, optional, with its default named in
    its help (predict, compensate and simulate required it; calibrate defaulted to a folder)."""
    a = next(a for a in _sub(cmd)._actions if "--out" in a.option_strings)
    assert not a.required and a.default == WRITERS[cmd]
    assert f"default {WRITERS[cmd]}" in " ".join(a.help.split())
    assert "--force" in _options(cmd)


@pytest.mark.parametrize("cmd", ["predict", "compensate", "simulate"])
def test_the_default_out_is_written_once_and_kept_without_force(cmd, cal_dir, tmp_path, monkeypatch, capsys):
    """The default file lands in the current folder; a second run refuses to write over it
    without --force (a file the user may have made), naming --out; with --force it is replaced."""
    monkeypatch.chdir(tmp_path)
    argv = {"predict": ["predict", cal_dir / "calibration.json", EXAMPLE],
            "compensate": ["compensate", cal_dir / "calibration.json", EXAMPLE],
            "simulate": ["simulate", "--poses", "10"]}[cmd] + ["-q"]
    default = tmp_path / WRITERS[cmd]
    code, out, err = _run(argv, capsys)
    assert code == 0, err
    assert default.is_file() and WRITERS[cmd] in out
    default.write_text("the user's own file\n")
    code, _, err = _run(argv, capsys)
    assert code == 2 and "--out" in err and "--force" in err, err
    assert default.read_text() == "the user's own file\n"
    assert _run(argv + ["--force"], capsys)[0] == 0
    assert default.read_text() != "the user's own file\n"


# -- a wrong option names the subcommand ------------------------------------------------------

_VALID = {"calibrate": ["x.csv"], "predict": ["c.json", "p.csv"], "compensate": ["c.json", "t.csv"],
          "identifiability": [], "simulate": [], "plan": ["--poses", "3"], "inspect": ["out"], "base": ["s"]}


@pytest.mark.parametrize("cmd", COMMANDS)
def test_a_wrong_option_names_the_subcommand(cmd, capsys):
    code, _, err = _run([cmd, *_VALID[cmd], "--bogus"], capsys)
    assert code == 2
    assert err.strip() == (f"manipcal {cmd}: error: unrecognized arguments: --bogus (see manipcal {cmd} --help)")


def test_an_unknown_option_before_the_command_is_the_top_level_parsers(capsys):
    code, _, err = _run(["--bogus", "plan", "--poses", "3"], capsys)
    assert code == 2 and err.startswith("manipcal: error: unrecognized arguments: --bogus"), err


def test_quiet_goes_before_or_after_the_command(no_delay, tmp_path, capsys):
    """``manipcal -q plan ...`` and ``manipcal plan ... -q`` are the same (argparse lets a
    command's own default overwrite an option given before its name)."""
    for k, argv in enumerate((["-q", *_PLAN], [*_PLAN, "-q"])):
        code, _, err = _run(argv + ["--out", tmp_path / f"p{k}.csv"], capsys)
        assert code == 0 and err == ""
    code, _, err = _run(_PLAN + ["--out", tmp_path / "p2.csv"], capsys)
    assert code == 0 and "candidates (" in err          # not quiet by default


# -- the summary ------------------------------------------------------------------------------

def _wrote(out: str) -> tuple[str, list[str]]:
    line = next(line for line in out.splitlines() if line.startswith("wrote "))
    first, *rest = line.removeprefix("wrote ").split(", ")
    return line, [Path(first).name] + rest


def test_the_summary_names_the_learned_part_and_every_file(tmp_path, capsys):
    """With ``--effects geometry,compliance@2,learned`` the selected line names the learned part,
    as calibration.json holds it; the wrote line lists every file the run wrote, predictions.csv
    included (it named neither)."""
    out = tmp_path / "o"
    code, text, err = _run(["calibrate", EXAMPLE, "--effects", "geometry,compliance@2,learned", "--no-plots",
                            "--out", out, "-q"], capsys)
    assert code == 0, err
    assert "learned" in json.loads((out / "calibration.json").read_text())
    assert "\nselected: geometry + compliance@2 + learned\n" in text
    line, named = _wrote(text)
    on_disk = sorted(p.name for p in out.iterdir() if not p.name.startswith("."))
    assert "predictions.csv" in on_disk and sorted(named) == on_disk, (line, on_disk)
    code, text, _ = _run(["calibrate", EXAMPLE, "--effects", "geometry,compliance@2", "--no-plots",
                          "--out", tmp_path / "o2", "-q"], capsys)
    assert code == 0 and "\nselected: geometry + compliance@2\n" in text


def test_the_wrote_line_counts_evidence_plots_and_folders(tmp_path):
    for name in ("report.md", "calibration.json", "predictions.csv", "learning_curve.png", "evidence_a.png",
                 "evidence_a.csv", "evidence_b.png", "evidence_b.csv", ".manipcal-output.json"):
        (tmp_path / name).write_text("x")
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "link.stl").write_text("x")
    assert written_line(tmp_path) == (f"wrote {tmp_path}/calibration.json, report.md, predictions.csv, "
                                      "learning_curve.png, meshes/ (1 files), "
                                      "2 evidence plots (evidence_*.png, each with its .csv)")


# -- the Python API ---------------------------------------------------------------------------

def test_compensate_refuses_millimetre_targets(cal_dir):
    """What ``predict`` returns (metres) ``compensate`` takes; the same points in millimetres are
    refused as such (they were "unreachable, 3822 m")."""
    import manipcal

    cal = manipcal.load_calibration(cal_dir / "calibration.json")
    q = np.array([[0.1, 0.5, -0.2, -1.2, 0.3, 0.8, 0.0], [-0.4, 0.9, 0.3, -0.9, -0.2, 0.4, 0.5]])
    p = cal.predict(q)
    comp = cal.compensate(p, q)
    assert list(comp.status) == ["ok", "ok"]
    with pytest.raises(manipcal.CalibrationError, match=r"targets look like millimetres.*the API takes metres"):
        cal.compensate(p * 1e3, q)
    with pytest.raises(manipcal.CalibrationError, match="look like millimetres"):
        cal.compensate(p * 1e3, q, frame="tracker", station="0")


def _two_station_cal(names):
    """A calibration of the iiwa7 with two stations ``names``, station k shifted by k m along x."""
    import manipcal
    from manipcal.arm.model import ArmModel

    robot = manipcal.load_robot("iiwa7")
    model = ArmModel(robot, tuple(names), ())
    x = np.zeros(len(model.space()))
    x[6] = 1.0                                  # station 1's registration: 1 m along x
    return manipcal.Calibration(model, x)


def test_point_predictor_takes_a_station_by_name_or_index(cal_dir):
    """``cal.point_predictor(0)`` works when the stations are strings ("0" here), as does an index
    into other names; a station that is neither is refused with the list of stations."""
    import manipcal

    cal = manipcal.load_calibration(cal_dir / "calibration.json")
    assert cal.model.stations == ("0",)
    q = np.array([0.1, 0.5, -0.2, -1.2, 0.3, 0.8, 0.0])
    assert np.array_equal(cal.point_predictor(0)(q), cal.point_predictor("0")(q))
    two = _two_station_cal(["A", "B"])
    assert np.array_equal(two.point_predictor(1)(q), two.point_predictor("B")(q))
    assert np.allclose(two.point_predictor(1)(q) - two.point_predictor(0)(q), [1.0, 0, 0], atol=1e-12)
    assert np.array_equal(two.predict(q[None], station=1), two.predict(q[None], station="B"))
    assert np.array_equal(two.predict(np.stack([q, q]), station=[0, "B"]),
                          two.predict(np.stack([q, q]), station=["A", "B"]))
    with pytest.raises(manipcal.CalibrationError, match=r"unknown tracker station 2; this calibration knows \['A', 'B'\]"):
        two.point_predictor(2)
    with pytest.raises(manipcal.CalibrationError, match=r"unknown tracker station 'C'.*\['A', 'B'\]"):
        two.point_predictor("C")
    swapped = _two_station_cal(["1", "0"])       # index 0 is "1", and a station is named "0": which?
    with pytest.raises(manipcal.CalibrationError, match="give the name as a string"):
        swapped.point_predictor(0)
    assert np.allclose(swapped.point_predictor("0")(q) - swapped.point_predictor("1")(q), [1.0, 0, 0], atol=1e-12)


def test_the_api_docstrings_say_metres():
    import manipcal

    for meth in (manipcal.Calibration.predict, manipcal.Calibration.compensate):
        assert "[m]" in meth.__doc__ and "metres" in meth.__doc__


# -- progress ---------------------------------------------------------------------------------

class _Terminal(io.StringIO):
    """A stderr that says it is a terminal."""

    def isatty(self):
        return True


@pytest.fixture
def no_delay(monkeypatch):
    """Bars drawn from the start (the delay of 2 s is tqdm's own ``delay=``, not tested here)."""
    from manipcal.core import progress

    monkeypatch.setattr(progress, "DELAY_S", 0.0)


_PLAN = ["plan", "--poses", "4", "--candidates", "300"]


def test_plan_shows_a_bar_on_a_terminal(no_delay, tmp_path, monkeypatch):
    term = _Terminal()
    monkeypatch.setattr("sys.stderr", term)
    assert main(_PLAN + ["--out", str(tmp_path / "p.csv")]) == 0
    text = term.getvalue()
    assert "plan: choosing 4 of 300 candidates" in text and "pose/s" in text   # tqdm's bar and rate
    assert "candidates (" in text                                               # the step lines, above it


def test_nothing_but_the_step_lines_when_piped(no_delay, tmp_path, capsys):
    code, _, err = _run(_PLAN + ["--out", tmp_path / "p.csv"], capsys)
    assert code == 0 and "choosing" not in err and "\r" not in err
    assert err.startswith("[") and "candidates (" in err


def test_quiet_silences_the_bar_and_the_step_lines(no_delay, tmp_path, monkeypatch):
    term = _Terminal()
    monkeypatch.setattr("sys.stderr", term)
    assert main(_PLAN + ["--out", str(tmp_path / "p.csv"), "-q"]) == 0
    assert term.getvalue() == ""


def test_verbose_gives_the_debug_records(tmp_path, capsys):
    code, _, err = _run(_PLAN + ["--out", tmp_path / "p.csv", "-v"], capsys)
    assert code == 0
    assert re.search(r"^debug manipcal\.core\.progress: plan: choosing 4 of 300 candidates: \d+ pose in [\d.]+ s$", err, re.M)


def test_the_library_is_silent_off_a_terminal(no_delay, capsys):
    """Called from Python, not through the command line: no bar on a stderr that is not a terminal."""
    from manipcal.arm.plan import make_plan
    import manipcal

    make_plan(manipcal.load_robot("iiwa7"), 3, candidates=200)
    out = capsys.readouterr()
    assert out.out == "" and out.err == ""


def test_calibrate_shows_the_diagnosis_and_learning_curve_bars(no_delay, tmp_path, monkeypatch):
    term = _Terminal()
    monkeypatch.setattr("sys.stderr", term)
    assert main(["calibrate", str(EXAMPLE), "--out", str(tmp_path / "o")]) == 0
    text = term.getvalue()
    assert "diagnosis: fitting the models" in text
    assert "learning curve: refitting the models" in text


def test_base_tuning_shows_a_bar(no_delay, tmp_path, monkeypatch):
    from helpers import true_diff_spec, write_square_session

    from manipcal.mobile import tuning
    from manipcal.mobile.model import spec_from_session
    from manipcal.io.optiodom import read_session
    from manipcal.mobile.trace import runs_from_session
    from manipcal.core.progress import session

    s = read_session(write_square_session(tmp_path, true_diff_spec()))
    spec = spec_from_session(s)
    runs = runs_from_session(s, spec)
    term = _Terminal()
    monkeypatch.setattr("sys.stderr", term)
    with session():
        tuning.select_setup(runs, spec, setups=tuning.candidate_setups(spec)[:2])
    assert "base: tuning the trace fit" in term.getvalue() and "2/2" in term.getvalue()


_TWO_STEPS = """
import time
from manipcal.core import progress
with progress.bar(4, "short step") as b:     # 0.4 s: below the delay, never drawn
    for _ in range(4):
        time.sleep(0.1); b.update()
with progress.bar(6, "long step") as b:      # 3 s: drawn once it has run 2 s
    for _ in range(6):
        time.sleep(0.5); b.update()
"""


@pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a pseudo-terminal (POSIX)")
def test_a_real_terminal_gets_the_bar_of_a_long_step_only_and_a_pipe_nothing():
    """In a real process: on a pseudo-terminal (100 columns, as a terminal window has: tqdm draws
    nothing at width 0) the 3 s step is drawn and the 0.4 s one is not; with stderr a pipe neither is."""
    import fcntl
    import struct
    import termios

    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    p = subprocess.Popen([sys.executable, "-c", _TWO_STEPS], cwd=REPO, stdout=subprocess.DEVNULL, stderr=slave)
    os.close(slave)
    seen = b""
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError:          # EIO: the child closed its end
            break
        if not chunk:
            break
        seen += chunk
    os.close(master)
    assert p.wait(timeout=60) == 0
    text = seen.decode()
    # drawn, but not at its start (without the delay tqdm draws "0/6" when the bar is made)
    assert "long step" in text and "0/6" not in text
    assert "short step" not in text
    piped = subprocess.run([sys.executable, "-c", _TWO_STEPS], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert piped.returncode == 0 and piped.stderr == ""
