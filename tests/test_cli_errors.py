"""Every command's bad arguments: exit 2, one line naming the argument, never a traceback.

The cases run in-process through ``manipcal.__main__.main`` (an exception escaping ``main`` is
the traceback a user would see, and fails the test); the examples of the issue also run as a
real subprocess. Every option of every command has a help text.
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from cli_cases import CASES, argv as _argv

from manipcal.__main__ import build_parser, main

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "iiwa7_tracker.csv"


@pytest.mark.parametrize("case, named", CASES, ids=[c for c, _ in CASES])
def test_bad_argument_is_one_line_exit_2(case, named, files, capsys):
    argv = _argv(case, files)
    before = Path(files["EX"]).read_bytes()
    try:
        code = main(argv)
    except SystemExit as exc:            # argparse's errors exit through the parser
        code = exc.code
    out = capsys.readouterr()
    lines = out.err.strip().splitlines()
    assert code == 2, (argv, code, out.err)
    assert len(lines) == 1 and "Traceback" not in out.err + out.out, out.err
    assert lines[0].startswith("manipcal") and "error:" in lines[0], lines[0]
    assert named in lines[0], lines[0]
    assert Path(files["EX"]).read_bytes() == before       # an input is never overwritten


@pytest.mark.parametrize("cmd", ["predict", "compensate"])
def test_out_never_overwrites_the_calibration(cmd, files, tmp_path, capsys):
    """--out naming the calibration JSON (an input too, not only the CSV) is refused."""
    cal = tmp_path / "calibration.json"
    shutil.copy(files["CAL"], cal)
    before = cal.read_bytes()
    assert main([cmd, str(cal), files["EX"], "--out", str(cal)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "CALIBRATION" in err[0], err
    assert cal.read_bytes() == before


@pytest.mark.parametrize("args", [
    ["simulate", "--effect", "compliance=2e-5", "--out", "x.csv"],
    ["simulate", "--effect", "magic@2=1", "--out", "x.csv"],
    ["simulate", "--effect", "compliance@9=1e-5", "--out", "x.csv"],
    ["calibrate", str(EXAMPLE), "--test-fraction", "1.5"],
])
def test_issue_examples_in_a_real_process(args, tmp_path):
    """The issue's four commands, as the user runs them."""
    r = subprocess.run([sys.executable, "-m", "manipcal", *args], capture_output=True, text=True,
                       cwd=REPO, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (REPO / "x.csv").exists()


def _parsers(ap: argparse.ArgumentParser, prog: str = "manipcal"):
    yield prog, ap
    for action in ap._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, f"{prog} {name}")


def test_every_option_has_help():
    missing = [f"{prog} {a.option_strings or a.dest}" for prog, ap in _parsers(build_parser())
               for a in ap._actions
               if not isinstance(a, argparse._SubParsersAction) and not (a.help and a.help.strip())]
    assert missing == []
    names = {prog for prog, _ in _parsers(build_parser())}
    assert {"manipcal base", "manipcal calibrate", "manipcal simulate"} <= names


def test_error_model_has_one_name_and_the_old_alias(capsys):
    """--error-model everywhere; --model is kept as the old spelling of the same option."""
    for prog, ap in _parsers(build_parser()):
        for a in ap._actions:
            if "--model" in a.option_strings or "--error-model" in a.option_strings:
                assert a.option_strings == ["--error-model", "--model"] and a.dest == "error_model", prog
    assert main(["identifiability", "--model", "rotxyz", "--json"]) == 0
    old = capsys.readouterr().out
    assert main(["identifiability", "--error-model", "rotxyz", "--json"]) == 0
    assert capsys.readouterr().out == old


def test_version(capsys):
    import manipcal

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == f"manipcal {manipcal.__version__}"


def test_every_typed_option_rejects_nonsense_in_one_line(capsys):
    """Any option with a type or choices (those of commands added later too) refuses a value that
    is no number, name or list: exit 2, one line naming the option."""
    checked = []
    for prog, ap in _parsers(build_parser()):
        for a in ap._actions:
            if not a.option_strings or a.nargs == 0 or (a.type in (None, str, Path) and a.choices is None):
                continue                          # flags, and paths (checked when used)
            if isinstance(a, (argparse._HelpAction, argparse._VersionAction)):
                continue
            from manipcal.cli import common as cli
            # "%bogus%" is a fine station name; nothing typed takes an empty value
            for value in ("",) if a.type is cli.names else ("%bogus%", ""):
                argv = prog.split()[1:] + [a.option_strings[0], value]
                with pytest.raises(SystemExit) as exc:
                    main(argv)
                err = capsys.readouterr().err
                assert exc.value.code == 2, (argv, err)
                assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
                assert a.option_strings[0] in err, err
            checked.append(f"{prog} {a.option_strings[0]}")
    assert {"manipcal calibrate --test-fraction", "manipcal simulate --effect",
            "manipcal base --method"} <= set(checked)


def test_a_broken_dependency_is_one_line_exit_2(files, tmp_path, monkeypatch, capsys):
    """matplotlib that does not import (e.g. built for another numpy): one line saying what to
    install, exit 2, no traceback and no half output."""
    from manipcal.viz import scene

    def broken():
        raise scene.ViewerMissing("the plots need matplotlib: pip install matplotlib (numpy.core.multiarray "
                                  "failed to import)")

    monkeypatch.setattr(scene, "import_pyplot", broken)
    code = main(["calibrate", files["EX"], "--effects", "geometry", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err          # the progress lines ([  0.1 s] ...), then the one error line
    last = err.strip().splitlines()[-1]
    assert code == 2 and "Traceback" not in err and err.count("error:") == 1, err
    assert last.startswith("manipcal calibrate: error:") and "pip install matplotlib" in last, err
    assert not (tmp_path / "o" / "calibration.json").exists()


@pytest.mark.parametrize("side, expected_m, source", [(None, 0.75, "metadata L of"), ("0.5", 0.5, "--square-side")])
def test_double_square_side_comes_from_the_metadata_or_the_option(side, expected_m, source, files, tmp_path, capsys):
    """The simulated squares' side: --square-side, else the session's L (0.75 m in the fixture's
    metadata), said in the JSON and in the text; never a silent constant."""
    import json

    session = files["NOSIDE"] if side else files["S"]
    out = tmp_path / "b.json"
    argv = ["base", session, "--double-square", "--no-diagnosis", "--no-tuning", "--json", str(out)]
    assert main(argv + (["--square-side", side] if side else [])) == 0
    ds = json.loads(out.read_text())["double_square"]
    assert ds["side_m"] == expected_m and ds["side_from"].startswith(source)
    assert f"side {expected_m:g} m from {source}" in capsys.readouterr().out


@pytest.mark.parametrize("cmd", ["predict", "compensate"])
def test_thermal_calibration_without_temperatures_names_the_file(cmd, tmp_path, capsys):
    """A calibration with a thermal effect on poses without temp_c: the file is named (the message
    named no file), and nothing is written."""
    sim, cal_dir = tmp_path / "th.csv", tmp_path / "cal"
    assert main(["simulate", "--poses", "60", "--effect", "thermal@3=1e-4", "--temp", "15,35", "--out", str(sim)]) == 0
    assert main(["calibrate", str(sim), "--effects", "geometry,thermal@3", "--no-plots", "--out", str(cal_dir)]) == 0
    rows = [line.split(",") for line in sim.read_text().splitlines()]
    keep = [k for k, c in enumerate(rows[0]) if c != "temp_c"]
    notemp = tmp_path / "notemp.csv"
    notemp.write_text("\n".join(",".join(r[k] for k in keep) for r in rows) + "\n")
    capsys.readouterr()
    assert main([cmd, str(cal_dir / "calibration.json"), str(notemp), "--out", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "notemp.csv: no temp_c column" in err[0] and "thermal" in err[0], err
    assert not (tmp_path / "o.csv").exists()


def _edit_calibration(src: str, dst: Path, edit) -> Path:
    import json

    d = json.loads(Path(src).read_text())
    edit(d)
    dst.write_text(json.dumps(d))
    return dst


@pytest.mark.parametrize("name, edit, expected", [
    ("null_value", lambda d: d["parameters"][3].update(value=None), "parameter 'reg_0_rx', 'value': expected a finite number"),
    ("text_value", lambda d: d["parameters"][3].update(value="x"), "'value': expected a finite number, got 'x'"),
    ("no_robot", lambda d: d.pop("robot"), "robot: expected"),
    ("null_sigma", lambda d: d["uncertainty"].update(sigma_m=None), "uncertainty, 'sigma_m': expected a number"),
    ("effects_dict", lambda d: d.update(effects={}), "effects: expected a list"),
    ("bad_effect", lambda d: d["effects"][0].update(effect="magic"), "effects[0]: unknown effect 'magic'"),
    ("empty", lambda d: d.clear(), "not a manipcal calibration file"),
    ("joints", lambda d: d["robot"].update(joints=d["robot"]["joints"][:-1]), "its parameters do not apply"),
    ("no_urdf", lambda d: d["robot"].update(urdf="nosuch", urdf_path="/nonexistent.urdf"), "robot: /nonexistent.urdf"),
])
def test_damaged_calibration_file_is_one_line_naming_it(name, edit, expected, files, tmp_path, capsys):
    """A hand-edited calibration.json: one line naming the file and the field (were KeyError,
    TypeError, ValueError and Boost.Python tracebacks; a changed joint list was accepted)."""
    cal = _edit_calibration(files["CAL"], tmp_path / f"{name}.json", edit)
    assert main(["predict", str(cal), files["EX"], "--uncertainty", "--out", str(tmp_path / "p.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{name}.json" in err[0] and expected in err[0], err
    assert not (tmp_path / "p.csv").exists()


def test_a_json_list_is_not_a_calibration_file(tmp_path, files, capsys):
    """Valid JSON that is not an object (the parametrised case above named "a_list" wrote {}: the
    list branch was never run; a list raised AttributeError before)."""
    cal = tmp_path / "list.json"
    cal.write_text("[1, 2]")
    assert main(["predict", str(cal), files["EX"], "--out", str(tmp_path / "p.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "list.json: not a manipcal calibration file" in err[0], err
