"""The ``python -m physics`` command line."""

import json
import subprocess
import sys

from physics.__main__ import main


def test_solve_json_and_plots(tmp_path, capsys):
    rc = main(["solve", "femto-public", "--load-gf", "2.5", "--json", "--plot", str(tmp_path)])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["converged"] and out["load_gf"] == 2.5
    assert len(out["stiffness"]) == 3 and out["stable"] is True
    assert set(out["forces"]) >= {"air_bearing", "air_shear_x", "load"}
    for name in ("pressure.png", "spacing.png"):
        assert (tmp_path / name).stat().st_size > 10_000


def test_solve_table(capsys):
    assert main(["solve", "--protrusion-nm", "3", "--nx", "81", "--ny", "61"]) == 0
    out = capsys.readouterr().out
    for label in ("flying height (trans.)", "minimum spacing d*", "pitch", "roll", "eigenvalues", "stable"):
        assert label in out


def test_bad_slider_is_a_clear_error():
    proc = subprocess.run([sys.executable, "-m", "physics", "solve", "no-such-slider"],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "unknown slider 'no-such-slider'" in proc.stderr
