"""The study command end to end on a coarse grid (one case), and its resume."""

import json

from physics.__main__ import main


def test_study_one_case_coarse_and_resume(tmp_path, capsys):
    out = tmp_path / "study"
    args = ["study", "--out", str(out), "--cases", "t1.0_B", "--tp-max", "30", "--nx", "41", "--ny", "31",
            "--workers", "1"]
    assert main(args) == 0
    summary = json.loads((out / "study.json").read_text())
    row = summary["cases"]["t1.0_B"]
    onset, end, jump = row["onset"], row["end"], row["jump"]
    # lubricant contact makes the flying branch fold; solid contact restores stability
    assert onset["kind"] == "fold" and 0 < onset["min_spacing_nm"] < 5 and 5 < onset["tp_nm"] < 30
    assert end is not None and end["tp_nm"] < onset["tp_nm"]
    assert jump["to_min_spacing_nm"] < jump["from_min_spacing_nm"] - 1
    for fig in ("fig04_dstar_vs_tp.png", "fig07_disturbance.png", "fig08_adhesion_vs_spacing.png",
                "fig11_protrusion_profiles.png"):
        assert (out / fig).stat().st_size > 10_000
    case = out / "cases" / "t1.0_B.json"
    stamp = case.stat().st_mtime_ns
    capsys.readouterr()
    # a second run reuses the finished case instead of recomputing it
    assert main(args) == 0
    assert case.stat().st_mtime_ns == stamp
    assert "t1.0_B" in capsys.readouterr().out
