"""Issue 36 on the CPU: bench/generalisation.py's arithmetic on synthetic eval reports (seen/unseen split, averages,
the paper's rows equal to the .tex, bad inputs refused), a policy trained on two objects evaluated on a third it never
saw, and a distillation from two teachers of different skills over two objects (``hop synth`` clips from the embedded
grasp sets, the committed rest poses)."""

import glob
import json
import os
import re
import shutil
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)

from bench import generalisation as G  # noqa: E402

TEX = os.path.join(REPO, "..", "shared", "paper", "hot-hop-paper.tex")
"""The paper, beside the checkout (the project's ../shared)."""


def _tex_rows(caption: str) -> list[tuple[str, list[float]]]:
    """(first cell, numbers) of each data row of the .tex table captioned ``caption`` (``\\textbf``, ``%`` and cell
    colours stripped), between its ``\\midrule``/``\\hline`` and its ``\\bottomrule``/last ``\\hline``."""
    if not os.path.exists(TEX):
        pytest.skip(f"{TEX} is absent (the paper lives in the project's ../shared)")
    text = open(TEX).read()
    i = text.index("\\caption{" + caption + "}")
    begin, end = text.rfind("\\begin{table", 0, i), text.find("\\end{table", i)
    body = text[begin:end]
    body = re.sub(r"\\cellcolor\{[^}]*\}|\\textbf\{([^}]*)\}|\\textit\{([^}]*)\}", lambda m: m.group(1) or m.group(2) or "", body)
    rows = []
    for row in body.split("\\\\"):
        cells = [c.strip() for c in row.replace("\\%", "").split("&")]
        name = cells[0].split("\\midrule")[-1].split("\\hline")[-1].strip()
        try:
            nums = [float(c) for c in cells[1:]]
        except ValueError:
            continue
        if nums:
            rows.append((name, nums))
    return rows


def _flat(groups) -> list[float]:
    return [x for g in groups for x in g]


def test_paper_rows_are_the_tex_tables():
    objects = _tex_rows("Multi-Object Distillation Performance Comparison")
    assert [n for n, _ in objects] == list(G.PAPER_OBJECTS)
    for name, nums in objects:
        assert _flat(G.PAPER_OBJECTS[name][p] for p in G.PAPER_OBJECT_POLICIES) == nums, name
    long = _tex_rows("HOI Tracking Performance on Long-Horizon Task.")
    assert {n.split(" (")[0]: v for n, v in long} == {k: list(v) for k, v in G.PAPER_LONG_HORIZON.items()}
    multi = _tex_rows("Multi-Task Distillation Performance Comparison")  # two tables: Grasp, Move; then Place, Rotate
    assert [n for n, _ in multi] == ["Teacher", "Student", "Naive Multi-Task"] * 2
    for k, (name, nums) in enumerate(multi):
        skills = ("grasp", "move") if k < 3 else ("place", "rotate")
        assert _flat(G.PAPER_MULTITASK[name][(s, sp)] for s in skills for sp in ("train", "test")) == nums, name


def _rec(skill, sr, obj=None, method="hot", protocol="paper", e=1.0, episodes=10):
    return {"skill": skill, "method": method, "protocol": protocol, "sr": sr, "clip_sr": None, "e_op": e, "e_or": 2 * e,
            "e_h": 3 * e, "episodes": episodes} | ({"object": obj} if obj else {})


def _report(path, records, **extra):
    with open(path, "w") as f:
        json.dump({"hand": "mano", "object": "+".join(sorted({r.get("object", "bottle") for r in records})), "records": records} | extra, f)
    return str(path)


def test_objects_report_splits_seen_and_unseen_and_averages(tmp_path):
    # a 2-object policy (its training objects from the report) evaluated on both and on an unseen one
    two = _report(tmp_path / "two.json", [_rec("grasp", 0.8, "cube"), _rec("move", 0.6, "cube"), _rec("grasp", 0.4, "box"),
                                          _rec("move", 1.0, "box"), _rec("grasp", 0.2, "pb_blob"), _rec("move", 0.5, "pb_blob"),
                                          _rec("grasp", 0.9, "cube", method="open_loop_paper"), _rec("grasp", 0.3, "cube", protocol="frame")],
                  train_objects=["cube", "box"])
    # a one-object report (object from the report), its training objects a count of the split's first ones
    one = _report(tmp_path / "one.json", [_rec("grasp", 0.5)])
    out = str(tmp_path / "gen")
    assert G.main(["objects", two + "=distill_rl", one + "=bottle_policy:1", "--out", out]) == 0
    table = json.load(open(out + ".json"))
    recs = {(r["policy"], r["object"], r["skill"], r["protocol"]): r for r in table["records"]}
    assert len(recs) == 8  # the Open-Loop's record is not the policy's
    r = recs[("distill_rl", "pb_blob", "grasp", "paper")]
    assert set(r) == {"policy", "train_objects", "object", "seen", "skill", "protocol", "sr", "clip_sr", "e_op", "e_or", "e_h", "episodes"}
    assert r["seen"] is False and r["train_objects"] == ["cube", "box"] and r["sr"] == 0.2
    assert recs[("distill_rl", "box", "move", "paper")]["seen"] is True
    assert recs[("bottle_policy", "bottle", "grasp", "paper")]["train_objects"] == ["bottle"]
    s = G.object_summary(table["records"], "paper")["distill_rl"]
    assert s["objects"]["cube"]["avg"] == pytest.approx(0.7)
    assert s["seen"]["sr"] == pytest.approx({"grasp": 0.6, "move": 0.8}) and s["seen"]["avg"] == pytest.approx(0.7)
    assert s["unseen"]["objects"] == 1 and s["unseen"]["avg"] == pytest.approx(0.35)
    md = open(out + ".md").read()
    assert "| distill_rl | 2 | pb_blob | no | 0.20 | 0.50 | 0.35 |" in md
    assert "| distill_rl | 2 | seen | 2 | 0.60 | 0.80 | 0.70 |" in md
    assert "| distill_rl | 2 | cube | yes | 0.30 | – | 0.30 |" in md  # the frame protocol's table
    assert "| Average | 0.43 | 0.78 | 0.71 | 0.64 | 0.65 | 0.89 | 0.85 | 0.80 |" in md  # the paper's rows beside ours
    assert os.path.exists(out + ".png") or "matplotlib is not installed" in md


def test_long_horizon_and_multitask_reports(tmp_path):
    gmp = "grasp-move-place"
    rs = [_rec(gmp, 0.5 + 0.1 * k, o, e=k + 1.0) for k, o in enumerate(("bottle", "box", "hammer", "sword"))]
    student = _report(tmp_path / "s.json", rs + [_rec("grasp", 1.0, "bottle")])
    teacher = _report(tmp_path / "t.json", [_rec(gmp, 0.9)])  # a one-object teacher of bottle composites
    out = str(tmp_path / "long")
    assert G.main(["long-horizon", student + "=student15", teacher + "=teacher", "--out", out]) == 0
    md = open(out + ".md").read()
    assert "| bottle | paper: HOT | 58.54% | 9.00 | 34.77 | 4.94 | |" in md
    assert "| Average | student15 | 65.00% | 2.50 | 5.00 | 7.50 | |" in md  # (50 + 60 + 70 + 80) / 4
    assert "| Average | teacher | – | – | – | – | |" in md  # bottle only: no average
    assert len(json.load(open(out + ".json"))["records"]) == 5
    # multi-task: a distillation's eval.json gives the student, and its routed teachers for a teacher label
    dist = _report(tmp_path / "d.json", [_rec("rotate", 0.4, "cube", method="student", episodes=1), _rec("rotate", 0.8, "box", method="student", episodes=3),
                                         _rec("rotate", 0.9, "cube", method="teachers")])
    naive = _report(tmp_path / "n.json", [_rec("grasp", 0.25)])
    out = str(tmp_path / "multi")
    assert G.main(["multitask", dist + "=student@test", dist + "=teacher@test", naive + "=naive@train", "--out", out]) == 0
    got = {(r["role"], r["split"], r["skill"]): r for r in json.load(open(out + ".json"))["records"]}
    assert got[("student", "test", "rotate")]["sr"] == pytest.approx(0.7) and got[("student", "test", "rotate")]["episodes"] == 4
    assert got[("teacher", "test", "rotate")]["sr"] == 0.9 and got[("naive", "train", "grasp")]["sr"] == 0.25
    md = open(out + ".md").read()
    assert "| paper: Teacher | 98.19% | 1.03 | 6.20 | 3.74 | 73.89% |" in md
    assert "| student | " + "– | " * 28 + "70.00% | 1.00 | 2.00 | 3.00 |" in md  # rotate test: the 8th of 8 groups


def test_bad_inputs_are_one_line_errors_and_write_nothing(tmp_path, capsys):
    good = _report(tmp_path / "good.json", [_rec("grasp", 0.5, "cube")], train_objects=["cube"])
    (tmp_path / "broken.json").write_text("{")
    no_sr = _report(tmp_path / "no_sr.json", [{k: v for k, v in _rec("grasp", 0.5).items() if k != "sr"}])
    big = _report(tmp_path / "big.json", [_rec("grasp", 1.5)])
    ol = _report(tmp_path / "ol.json", [_rec("grasp", 0.5, method="open_loop_paper")])
    out = str(tmp_path / "o")
    cases = [
        (["objects", str(tmp_path / "missing.json") + "=p"], "missing.json: not a readable eval report"),
        (["objects", str(tmp_path / "broken.json") + "=p"], "broken.json: not a readable eval report"),
        (["objects", good], "expected REPORT=POLICY[:TRAIN_OBJECTS]"),
        (["objects", no_sr + "=p:1"], "no_sr.json: records[0]: no 'sr'"),
        (["objects", big + "=p:1"], "big.json: records[0].sr: 1.5 is not a fraction"),
        (["objects", ol + "=p:1"], "ol.json: records: no method hot or student"),
        (["objects", good + "=p:box"], "good.json: train_objects: the report's cube, not box"),
        (["objects", _report(tmp_path / "nt.json", [_rec("grasp", 0.5)]) + "=p"], "nt.json: train_objects: not in the report"),
        (["objects", good + "=p:99"], "good.json: train_objects: 99 is not a count"),
        (["long-horizon", good + "=s"], "good.json: records: no grasp-move-place record"),
        (["multitask", good + "=tutor@test"], "good.json: label 'tutor@test': ROLE@SPLIT"),
    ]
    for argv, msg in cases:
        assert G.main([*argv, "--out", out]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("error: ") and msg in err and "\n" not in err, (argv, err)
        assert not glob.glob(out + ".*")


# --- simulation: several objects, one held out of training; a distillation over two objects and two teachers ---

TRAIN = ("cube", "box")
HELD_OUT = "pb_blob"


def _synth(root: str, obj: str) -> str:
    """Grasp and Move clips of ``obj`` from its embedded grasp set (4 train + 2 test), with the committed rest poses
    copied in so that no drop is simulated (as bench/gpu/objects.py does)."""
    from hot_warp.hop.synth import SynthConfig, embedded_grasps, synthesize_dataset

    out = os.path.join(root, obj)
    os.makedirs(out)
    for npz in glob.glob(os.path.join(REPO, "bench", "gpu", "rest_poses", f"rest_poses_{obj}_*.npz")):
        shutil.copy(npz, out)
    synthesize_dataset(SynthConfig(obj=obj, skills=("grasp", "move"), clips=6, grasps=embedded_grasps("mano", obj), test_fraction=0.34,
                                   workers=1), out)
    return out


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = str(tmp_path_factory.mktemp("gen_data"))
    return {o: _synth(root, o) for o in (*TRAIN, HELD_OUT)}


@pytest.fixture(scope="module")
def teachers(data, tmp_path_factory):
    """A Grasp teacher (2 PPO iterations) and a Move teacher (1) over the two training objects."""
    from hot_warp.train import main

    runs = str(tmp_path_factory.mktemp("gen_runs"))
    out = {}
    for skill, iters in (("grasp", 2), ("move", 1)):
        assert main(["--data", *(data[o] for o in TRAIN), "--skills", skill, "--preset", "tiny", "--device", "cpu", "--max-iterations",
                     str(iters), "--runs", runs, "--no-eval", "--save-interval", "1"]) == 0
        (out[skill],) = glob.glob(os.path.join(runs, f"{skill}__mano__{'+'.join(TRAIN)}__0__*"))
    return out


def test_a_policy_trained_on_two_objects_runs_on_a_third_it_never_saw(teachers, data, tmp_path):
    from hot_warp.cli import UserError
    from hot_warp.eval import main

    ckpt = os.path.join(teachers["grasp"], "model_1.pt")
    args = ["--checkpoint", ckpt, "--skills", "grasp", "--seeds", "1", "--num-envs", "4", "--device", "cpu"]
    with pytest.raises(UserError, match="or --unseen-objects"):  # without the flag another object is refused
        main([*args, "--data", data[HELD_OUT]])
    out = str(tmp_path / "unseen.json")
    assert main([*args, "--data", data[HELD_OUT], data["box"], "--unseen-objects", "--json", out]) == 0
    rep = json.load(open(out))
    assert rep["train_objects"] == list(TRAIN) and rep["objects"] == [HELD_OUT, "box"]
    rows = {(r["method"], r["protocol"], r["object"]): r for r in rep["records"]}
    for protocol in ("frame", "paper"):
        held, box = rows[("hot", protocol, HELD_OUT)], rows[("hot", protocol, "box")]
        assert held["seen"] is False and box["seen"] is True and held["episodes"] == 1 and 0.0 <= held["sr"] <= 1.0
    # the report feeds the generalisation table as it is (its training objects recorded)
    assert G.main(["objects", out + "=grasp_teacher", "--out", str(tmp_path / "gen")]) == 0
    recs = json.load(open(tmp_path / "gen.json"))["records"]
    assert {(r["object"], r["seen"]) for r in recs} == {(HELD_OUT, False), ("box", True)}


def test_distillation_over_two_objects_from_two_teachers_of_different_skills(teachers, data, tmp_path):
    from hot_warp.distill import main

    runs = str(tmp_path / "druns")
    assert main(["--teachers", teachers["grasp"], teachers["move"], "--data", *(data[o] for o in TRAIN), "--max-iterations", "2",
                 "--stage1-iters", "1", "--stage2-iters", "2", "--runs", runs, "--eval-seeds", "1", "--num-envs", "4", "--device", "cpu"]) == 0
    (d,) = glob.glob(os.path.join(runs, f"distill-grasp-move__mano__{'+'.join(TRAIN)}__0__*"))
    cfg = json.load(open(os.path.join(d, "config.json")))
    assert cfg["env"]["objects"] == list(TRAIN) and cfg["skills"] == ["grasp", "move"]
    assert cfg["teachers"] == [os.path.abspath(teachers[s]) for s in ("grasp", "move")]
    assert os.path.exists(os.path.join(d, "model_1.pt"))
    rep = json.load(open(os.path.join(d, "eval.json")))
    assert rep["train_objects"] == list(TRAIN)
    got = {(r["method"], r["object"], r["skill"]) for r in rep["records"]}
    assert got == {(m, o, s) for m in ("student", "teachers", "open_loop_squeezed") for o in TRAIN for s in ("grasp", "move")}
    assert all(r["seen"] for r in rep["records"])
