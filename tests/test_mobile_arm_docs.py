"""docs/mobile_manipulator.md: its figure is the script's, its session columns the reader's."""
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_protocol_names_the_session_columns_and_its_figure():
    doc = (ROOT / "docs" / "mobile_manipulator.md").read_text()
    for col in ("`t`", "`w1` .. `wW`", "`q1` .. `qN`", "`x, y, z`"):
        assert col in doc
    assert "(mobile_manipulator.png)" in doc and (ROOT / "docs" / "mobile_manipulator.png").stat().st_size > 20_000


def test_figure_script_draws_it(tmp_path):
    out = tmp_path / "fig.png"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    subprocess.run([sys.executable, str(ROOT / "scripts" / "mobile_manipulator_figure.py"), "--out", str(out)],
                   check=True, env=env, cwd=tmp_path, capture_output=True)
    assert out.stat().st_size > 20_000
