"""bench/tables.py: eval reports merged into the paper's meta-skill table."""

import json
import os
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)

from bench import tables  # noqa: E402


def _rec(skill, method, protocol, sr, e=1.0):
    return {"skill": skill, "method": method, "protocol": protocol, "sr": sr, "clip_sr": None, "e_op": e, "e_or": 2 * e,
            "e_h": 3 * e, "episodes": 10}


def _report(path, records, device="NVIDIA H200"):
    with open(path, "w") as f:
        json.dump({"hand": "mano", "object": "bottle", "device": device, "records": records}, f)
    return str(path)


def test_reports_merge_with_baselines_renamed_and_repeats_kept_once(tmp_path):
    teacher = _report(tmp_path / "t.json", [_rec("grasp", "hot", "paper", 0.9) | {"reference_sr": 1.0},
                                            _rec("grasp", "open_loop_paper", "paper", 0.3), _rec("rotate", "hot", "paper", 0.5) | {"reference_sr": 0.8}])
    base = _report(tmp_path / "b.json", [_rec("grasp", "hot", "paper", 0.6), _rec("grasp", "open_loop_paper", "paper", 0.99)])
    out = str(tmp_path / "table")
    assert tables.main(["meta-skills", teacher, base + "=skillmimic", "--out", out]) == 0
    table = json.load(open(out + ".json"))
    got = {(r["skill"], r["method"]): r["sr"] for r in table["records"]}
    # the baseline's policy is filed as skillmimic; its Open-Loop repeat is dropped (the teacher's run gave it first)
    assert got == {("grasp", "hot"): 0.9, ("grasp", "open_loop_paper"): 0.3, ("rotate", "hot"): 0.5, ("grasp", "skillmimic"): 0.6}
    md = open(out + ".md").read()
    # ours: grasp then rotate (paper order), the average over both; skillmimic lacks rotate, so no average
    assert "| hot | 90.0% | 1.00 | 2.00 | 3.00 | 50.0% | 1.00 | 2.00 | 3.00 | 70.0% | 1.00 | 2.00 | 3.00 |" in md
    assert "| skillmimic | 60.0% | 1.00 | 2.00 | 3.00 | – | – | – | – | – | – | – | – |" in md
    assert "| reference | 100.0% | – | – | – | 80.0% | – | – | – | 90.0% | – | – | – |" in md  # a perfect tracker's SR
    # the paper's HOT row over the same two skills: (85.97 + 56.23) / 2
    assert "| paper: HOT (Teacher) | 86.0% | 3.80 | 11.76 | 4.32 | 56.2% | 2.38 | 44.96 | 2.57 | 71.1% |" in md


def test_bad_inputs_are_one_line_errors(tmp_path):
    with pytest.raises(SystemExit, match="not a readable eval report"):
        tables.main(["meta-skills", str(tmp_path / "missing.json"), "--out", str(tmp_path / "t")])
    old = tmp_path / "old.json"
    old.write_text(json.dumps({"methods": {}}))
    with pytest.raises(SystemExit, match="no 'records'"):
        tables.main(["meta-skills", str(old), "--out", str(tmp_path / "t")])
    with pytest.raises(SystemExit, match="method must be one of"):
        tables.main(["meta-skills", str(old) + "=nonsense", "--out", str(tmp_path / "t")])
