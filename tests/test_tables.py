"""bench/tables.py: eval reports merged into the paper's tables (meta-skills, the ablations, the hands)."""

import json
import os
import re
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)

from bench import tables  # noqa: E402
from hot_warp.cli import run_cli  # noqa: E402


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


def test_a_report_over_several_objects_is_pooled_by_episodes_with_rows_per_object(tmp_path):
    recs = [_rec("grasp", "hot", "paper", 0.5) | {"object": "box", "reference_sr": 1.0, "episodes": 30},
            _rec("grasp", "hot", "paper", 0.1, e=2.0) | {"object": "sword", "reference_sr": 0.9, "episodes": 10}]
    out = str(tmp_path / "table")
    assert tables.main(["meta-skills", _report(tmp_path / "m.json", recs), "--out", out]) == 0
    md = open(out + ".md").read()
    # (30 * 0.5 + 10 * 0.1) / 40 = 40%; E_op (30 * 1 + 10 * 2) / 40 = 1.25; the reference (30 + 9) / 40
    assert "| hot | 40.0% | 1.25 | 2.50 | 3.75 | 40.0% | 1.25 | 2.50 | 3.75 |" in md
    assert "| reference | 97.5% |" in md
    assert "| hot | box | 50.0% | 1.00 | 2.00 | 3.00 |" in md and "| hot | sword | 10.0% | 2.00 | 4.00 | 6.00 |" in md


def test_bad_inputs_are_one_line_errors(tmp_path):
    with pytest.raises(SystemExit, match="not a readable eval report"):
        tables.main(["meta-skills", str(tmp_path / "missing.json"), "--out", str(tmp_path / "t")])
    old = tmp_path / "old.json"
    old.write_text(json.dumps({"methods": {}}))
    with pytest.raises(SystemExit, match="no 'records'"):
        tables.main(["meta-skills", str(old), "--out", str(tmp_path / "t")])
    with pytest.raises(SystemExit, match="method must be one of"):
        tables.main(["meta-skills", str(old) + "=nonsense", "--out", str(tmp_path / "t")])


# --- the other tables: ablations and hands -----------------------------------------------------------------------

PAPER_TEX = os.path.join(os.path.dirname(REPO), "shared", "paper", "hot-hop-paper.tex")
"""The paper (../shared/paper beside the repository, in the workspace and in CI)."""

_TEX_SKIP = ("\\toprule", "\\midrule", "\\hline", "\\addlinespace", "\\cline", "\\cmidrule", "\\bottomrule", "\\begin")


def _tex_rows(caption: str) -> list[tuple[str, list[float]]]:
    """(name, numbers) of every all-numeric row of the tabular under ``caption`` in the paper, in order."""
    with open(PAPER_TEX) as f:
        tex = f.read()
    start = tex.index("\\caption{" + caption)
    body = tex[tex.index("\\begin{tabular}", start):tex.index("\\end{tabular}", start)]
    rows = []
    for chunk in body.split("\\\\"):
        text = " ".join(line for line in chunk.splitlines() if not line.strip().startswith(_TEX_SKIP))
        text = re.sub(r"\\cellcolor\{[^}]*\}|~\\cite\{[^}]*\}", "", text)
        cells = [re.sub(r"\\textbf\{([^}]*)\}", r"\1", c).replace("\\%", "").strip() for c in text.split("&")]
        try:
            values = [float(c) for c in cells[1:]]
        except ValueError:
            continue  # a header row
        if values:
            rows.append((cells[0], values))
    return rows


def _flat(rows: dict, columns) -> list[tuple[str, list[float]]]:
    return [(name, [x for c in columns for x in row[c]]) for name, row in rows.items()]


@pytest.mark.skipif(not os.path.exists(PAPER_TEX), reason=f"the paper is not at {PAPER_TEX}")
def test_paper_rows_are_the_tex_tables():
    reward = [("full" if "full" in n else "no_" + re.search(r"r\^\{(\w+)\}", n).group(1), v)
              for n, v in _tex_rows(tables.CAPTIONS["ablation-reward"])]
    assert reward == _flat(tables.PAPER_REWARD, ("grasp", "place"))
    hands = [(n.lower(), v) for n, v in _tex_rows(tables.CAPTIONS["hands"])]
    assert hands == _flat(tables.PAPER_HANDS, ("grasp", "place", "move"))
    model_data = [(n.lower().rstrip("."), v) for n, v in _tex_rows(tables.CAPTIONS["ablation-model-data"])]
    assert model_data == _flat(tables.PAPER_MODEL_DATA, list(tables.PAPER_MODEL_DATA["grasp"]))
    # the meta-skill table: two halves (Grasp..Rotate, then Throw..Regrasp and the paper's own average)
    halves = {}
    for n, v in _tex_rows(tables.CAPTIONS["meta-skills"]):
        halves.setdefault(n, []).extend(v)
    assert [(n, v[:28]) for n, v in halves.items()] == _flat(tables.PAPER_META_SKILLS, tables.SKILLS)


def test_reward_arms_name_the_trainers_terms():
    from hot_warp.kernels.reward import TERM_GROUPS, TERM_NAMES

    assert list(tables.REWARD_ARMS) == list(tables.PAPER_REWARD)  # the paper's row order
    for label, (_, term) in tables.REWARD_ARMS.items():
        assert (term is None) == (label == "full") and (term is None or term in TERM_NAMES or term in TERM_GROUPS)


def _hot(skill, sr, e=1.0, methods=("hot",), protocols=("paper", "frame")):
    return [_rec(skill, m, p, sr, e) for m in methods for p in protocols]


def _report_of(path, records, hand="mano", obj="bottle"):
    with open(path, "w") as f:
        json.dump({"hand": hand, "object": obj, "device": "NVIDIA H100", "records": records}, f)
    return str(path)


def _run(tmp_path, *args):
    out = str(tmp_path / "table")
    assert tables.main([*args, "--out", out]) == 0
    with open(out + ".json") as f, open(out + ".md") as g:
        return json.load(f), g.read()


def test_ablation_reward_arms_beside_the_papers_rows(tmp_path):
    full = _report_of(tmp_path / "full.json", _hot("grasp", 0.9) + _hot("place", 0.8) + _hot("move", 0.1)
                      + _hot("grasp", 0.2, methods=("open_loop_paper",)))
    g = _report_of(tmp_path / "g.json", _hot("grasp", 0.5, 2.0))
    p = _report_of(tmp_path / "p.json", _hot("place", 0.7))
    table, md = _run(tmp_path, "ablation-reward", full, g + "=no_contact", p + "=no_contact")
    got = {(r["label"], r["skill"], r["protocol"]): r["sr"] for r in table["records"]}
    # HOT records of Grasp and Place only (no Move, no Open-Loop); an unlabelled report is the full arm
    assert got == {("full", "grasp", "paper"): 0.9, ("full", "grasp", "frame"): 0.9, ("full", "place", "paper"): 0.8,
                   ("full", "place", "frame"): 0.8, ("no_contact", "grasp", "paper"): 0.5,
                   ("no_contact", "grasp", "frame"): 0.5, ("no_contact", "place", "paper"): 0.7,
                   ("no_contact", "place", "frame"): 0.7}
    rec = table["records"][0]
    assert set(rec) == {*tables.RECORD_KEYS, "label", "hand", "object"} and (rec["hand"], rec["object"]) == ("mano", "bottle")
    assert table["table"] == "ablation-reward" and table["paper"]["caption"] == "Ablation on Reward Design"
    assert table["sources"] == [full, g, p] and table["hand"] == "mano" and table["objects"] == ["bottle"]
    # the paper's layout: no average column; arms in its row order (no_contact before full), both protocols
    assert md.count("| reward | grasp SR | E_op | E_or | E_h | place SR | E_op | E_or | E_h |") == 2
    assert "| paper: w/o r_contact | 0.00% | 6.73 | 1.75 | 9.11 | 95.99% | 1.68 | 9.83 | 4.86 |" in md
    assert "| paper: HOT (full) | 94.44% | 2.10 | 10.27 | 3.63 | 98.18% | 1.04 | 9.05 | 2.65 |" in md
    assert md.index("| no_contact | 50.00% | 2.00 | 4.00 | 6.00 | 70.00% | 1.00 | 2.00 | 3.00 |") < md.index("| full | 90.00%")
    assert "Ablation on Reward Design" in md and "no_wrist: --reward-off wrist" in md


def test_ablation_model_data_labels_columns_and_averages(tmp_path):
    a = _report_of(tmp_path / "a.json", _hot("grasp", 0.3) + _hot("move", 0.6) + _hot("place", 0.9))
    b = _report_of(tmp_path / "b.json", _hot("grasp", 0.5))
    c = _report_of(tmp_path / "c.json", _hot("grasp", 0.1) + _hot("move", 0.2) + _hot("place", 0.3))
    table, md = _run(tmp_path, "ablation-model-data", a + "=hot@1000", b + "=no_local@10", c + "=no_aug@50")
    assert {r["label"] for r in table["records"]} == {"hot@1000", "no_local@10", "no_aug@50"}
    # columns: by clips, then HOT, w/o LR, w/o DA; ours off the paper's grid (50 clips) gets a column of its own
    assert ("| skill | 10 clips: HOT | 10 clips: HOT w/o LR | 10 clips: HOT w/o DA | 50 clips: HOT w/o DA | 100 clips: HOT "
            "| 100 clips: HOT w/o LR | 100 clips: HOT w/o DA | 1000 clips: HOT | 1000 clips: HOT w/o LR | 1000 clips: HOT w/o DA |") in md
    assert ("| paper: Grasp | 31.49% | 19.41% | 31.60% | – | 73.24% | 71.38% | 60.22% | 94.44% | 64.97% | 70.79% |") in md
    assert "| paper: Avg. | 65.36% | 36.52% | 65.45% | – | 90.30% | 86.11% | 83.37% | 93.22% | 86.72% | 88.54% |" in md
    assert "| Grasp | – | 50.00% | – | 10.00% | – | – | – | 30.00% | – | – |" in md
    # our average: over the three skills, only where a column has all three (no_local@10 has Grasp alone)
    assert "| Avg. | – | – | – | 20.00% | – | – | – | 60.00% | – | – |" in md
    assert "at no_aug@100 83.37 (mean 83.70), hot@1000 93.22 (mean 97.25)" in md  # the paper's own Avg. slips
    # only Grasp shown: the paper's rows over Grasp alone, its average recomputed over it
    _, md = _run(tmp_path, "ablation-model-data", b + "=no_local@10")
    assert "| paper: Avg. | 31.49% | 19.41% | 31.60% | 73.24% |" in md and "paper: Move" not in md


def test_ablation_ours_hot_and_open_loop_per_arm(tmp_path):
    both = ("hot", "open_loop_paper", "open_loop_squeezed")
    r = _report_of(tmp_path / "residual.json", _hot("move", 0.9, methods=both))
    s = _report_of(tmp_path / "s.json", _hot("move", 0.4, methods=both))
    table, md = _run(tmp_path, "ablation-ours", r, s + "=squared_errors")
    assert table["skill"] == "move" and "paper" not in table
    assert {(x["label"], x["method"]) for x in table["records"]} == {(lb, m) for lb in ("residual", "squared_errors") for m in both}
    assert "| residual | hot | 90.00% | – | 1.00 | 2.00 | 3.00 | 10 |" in md  # the paper protocol: no clip SR
    assert "| squared_errors | open_loop_squeezed | 40.00% | – | 1.00 | 2.00 | 3.00 | 10 |" in md
    m = _report_of(tmp_path / "m.json", _hot("move", 0.5) + _hot("grasp", 0.5))
    with pytest.raises(SystemExit, match="--skill: the reports have grasp, move"):
        tables.main(["ablation-ours", r, m, "--out", str(tmp_path / "x")])
    table, _ = _run(tmp_path, "ablation-ours", r, m, "--skill", "move")
    assert {x["skill"] for x in table["records"]} == {"move"}


def test_hands_labelled_by_the_reports_hand_with_averages(tmp_path):
    mano = _report_of(tmp_path / "mano.json", _hot("grasp", 0.9) + _hot("place", 0.6) + _hot("move", 0.3))
    shadow = _report_of(tmp_path / "sh.json", _hot("grasp", 0.8, 2.0) + _hot("place", 0.7, 2.0), hand="shadow")
    table, md = _run(tmp_path, "hands", mano, shadow + "=shadow")
    assert {(r["label"], r["hand"]) for r in table["records"]} == {("mano", "mano"), ("shadow", "shadow")}
    assert table["hand"] == "mano+shadow"
    assert "| hand | grasp SR | E_op | E_or | E_h | place SR | E_op | E_or | E_h | move SR | E_op | E_or | E_h | avg SR |" in md
    # the paper's rows with their average over the three skills: (92.58 + 86.28 + 95.82) / 3
    assert ("| paper: Shadow | 92.58% | 1.31 | 8.39 | 3.16 | 86.28% | 1.15 | 6.73 | 2.85 | 95.82% | 2.48 | 16.02 | 4.23 "
            "| 91.56% | 1.65 | 10.38 | 3.41 |") in md
    assert "| mano | 90.00% | 1.00 | 2.00 | 3.00 | 60.00% | 1.00 | 2.00 | 3.00 | 30.00% | 1.00 | 2.00 | 3.00 | 60.00% | 1.00 | 2.00 | 3.00 |" in md
    assert "| shadow | 80.00% | 2.00 | 4.00 | 6.00 | 70.00% | 2.00 | 4.00 | 6.00 | – | – | – | – | – | – | – | – |" in md
    assert md.index("| shadow |") < md.index("| mano |")  # the paper's row order


@pytest.mark.parametrize("table, args, message", [
    ("hands", ["{d}/missing.json"], "{d}/missing.json: not a readable eval report"),
    ("ablation-reward", ["{d}/rotate.json"], "{d}/rotate.json: records: no hot record of grasp or place (it has hot rotate)"),
    ("ablation-model-data", ["{d}/grasp.json=hot@0"], "{d}/grasp.json=hot@0: label must be ARM@CLIPS"),
    ("ablation-model-data", ["{d}/grasp.json"], "{d}/grasp.json: label must be ARM@CLIPS"),
    ("ablation-reward", ["{d}/grasp.json=no_reward"], "{d}/grasp.json=no_reward: label must be one of no_contact, no_interact, no_wrist, no_object, no_hand, full"),
    ("ablation-reward", ["{d}/grasp.json", "{d}/grasp2.json=full"],
     "{d}/grasp2.json: label 'full': a second report of grasp on bottle (the first: {d}/grasp.json)"),
    ("hands", ["{d}/grasp.json=allegro"], "{d}/grasp.json: hand: the report's is 'mano', the label says 'allegro'"),
    ("ablation-ours", ["{d}/grasp.json=a b"], "{d}/grasp.json=a b: label must be letters"),
    ("ablation-reward", ["{d}/grasp.json", "--skill", "grasp"], "--skill grasp: only ablation-ours takes a skill"),
])
def test_bad_inputs_of_the_other_tables_exit_2_and_write_nothing(tmp_path, capsys, table, args, message):
    _report_of(tmp_path / "rotate.json", _hot("rotate", 0.5))
    _report_of(tmp_path / "grasp.json", _hot("grasp", 0.5))
    _report_of(tmp_path / "grasp2.json", _hot("grasp", 0.6))
    argv = [table] + [a.format(d=tmp_path) for a in args] + ["--out", str(tmp_path / "out" / "t")]
    assert run_cli(tables.main, argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: " + message.format(d=tmp_path)), err
    assert not (tmp_path / "out").exists()
