"""Committed CPU results re-derived from their documented commands (docs/experiments/paper-rule-clips.md).

The Open-Loop eval is re-run for Throw (the shortest clips) under the paper protocol only: its rollouts are unperturbed,
so a world's result does not depend on the other worlds or their number. The frame protocol's perturbation draws do
(``kernels/reset.py`` seeds world w by ``w + step_counter * num_worlds``, and the counter of the second method's reset
is the first method's step count, set by the longest clip of all seven skills): its records reproduce only in the
documented run (all 210 test clips in 420 worlds, 5.5 min on 2 cores) and are not checked here.
"""
import json
import os
import sys

import numpy as np
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)

from bench import tables  # noqa: E402

EVAL_REPORT = "bench/results/eval_mano_bottle_open_loop_all_cpu.json"
TABLE = "bench/results/table_meta_skills_open_loop_cpu"
SYNTH_SKILLS = ("grasp", "place", "move", "rotate", "throw", "catch", "regrasp")
"""``hop synth --skills`` of the documented run (``--clips 2100``, seed 0, test fraction 0.1: 30 test clips a skill)."""
SYNTH_CLIPS = 2100
REST_POSES = "bench/gpu/rest_poses_bottle_e81100423f5e.npz"
"""The rest poses of the committed run (a GPU drop; the cache key ignores the device, and a CPU drop's poses, 1e-7
apart, change the Grasp, Place and Move clips)."""
SKILL = "throw"


def _read(path: str) -> str:
    with open(os.path.join(REPO, path)) as f:
        return f.read()


def test_meta_skill_table_rebuilds_from_the_eval_report(tmp_path, monkeypatch):
    """``python bench/tables.py meta-skills EVAL_REPORT --out TABLE`` writes the committed table (date and --out aside)."""
    monkeypatch.chdir(REPO)  # the command's source path is relative to the repository
    out = str(tmp_path / "table")
    assert tables.main(["meta-skills", EVAL_REPORT, "--out", out]) == 0
    want = json.loads(_read(TABLE + ".json"))
    got = json.loads(_read(out + ".json"))
    assert want["command"] == f"python bench/tables.py meta-skills {EVAL_REPORT} --out {TABLE}"
    assert got["command"] == f"python bench/tables.py meta-skills {EVAL_REPORT} --out {out}"
    assert {**got, "date": want["date"], "command": want["command"]} == want
    want_md = _read(TABLE + ".md").replace(f"date: {want['date']}", f"date: {got['date']}").replace(want["command"], got["command"])
    assert _read(out + ".md") == want_md


def _test_clip_ids(skill: str) -> np.ndarray:
    """Indices among the documented synth's clips of ``skill``'s test clips: ``ClipDataset.split`` of stand-in
    one-frame clips numbered by ``wrist_pos[:, 0]``, clip i of kind ``SYNTH_SKILLS[i % 7]`` (``generate_clips``'
    round-robin; the documented run had no fallback)."""
    from hot_warp.hop.clips import ClipDataset

    n = SYNTH_CLIPS
    ids = np.arange(n)
    stand_in = ClipDataset(wrist_pos=np.stack([ids, 0 * ids, 0 * ids], 1), wrist_quat=np.tile([0, 0, 0, 1], (n, 1)),
                           finger_q=np.zeros((n, 1)), hand_keypoints=np.zeros((n, 1, 3)), obj_pos=np.zeros((n, 3)),
                           obj_quat=np.tile([0, 0, 0, 1], (n, 1)), contact=np.zeros((n, 1)), clip_start=ids, clip_len=np.ones(n),
                           skill_id=ids % len(SYNTH_SKILLS), manifest={"skills": list(SYNTH_SKILLS)})
    _, test = stand_in.split(0.1, seed=0)
    keep = test.skill_id == SYNTH_SKILLS.index(skill)
    return test.wrist_pos[keep, 0].astype(np.int64)


def _synth_test_clips(skill: str):
    """``skill``'s test clips of ``hop synth --hand mano --object bottle --skills SYNTH_SKILLS --clips 2100 --grasps
    hop/data/grasps_mano_bottle --out D --device cpu`` with ``bench/gpu/rest_poses_bottle_*.npz`` copied into D (as in
    the committed run), made alone: clip i is drawn from ``default_rng([0, i, 0])`` whatever the other clips (Throw's
    byte-equal to the full run's, checked on 2026-12-24)."""
    from hot_warp.assets.library import load_hand_spec
    from hot_warp.hop.clips import ClipDataset
    from hot_warp.hop.compose import generate_one
    from hot_warp.hop.rest_poses import RestPoses
    from hot_warp.hop.skills import ObjectModel
    from hot_warp.hop.synth import embedded_grasps, load_grasps, quiet_warp, select_grasps, skill_config

    quiet_warp()
    spec, obj = load_hand_spec("mano"), ObjectModel.load("bottle")
    grasps, _ = select_grasps(load_grasps(embedded_grasps("mano", "bottle")))
    rest = RestPoses.load(os.path.join(REPO, REST_POSES))
    cfg, _ = skill_config(())
    clips = [generate_one(skill, np.random.default_rng([0, int(i), 0]), spec, grasps, rest, obj, cfg) for i in _test_clip_ids(skill)]
    return ClipDataset.from_clips(clips, hand=spec.name, dof_names=[d.name for d in spec.finger_dofs], object_name=obj.name,
                                  skills=list(SYNTH_SKILLS), object_scale=obj.scale, seed=0, split="test",
                                  fingertips=list(spec.fingertips), keypoint_names=[k.name for k in spec.keypoints])


def test_open_loop_eval_paper_protocol_reproduces():
    """``python -m hot_warp.eval --open-loop-only --data D/test --seeds 2 --num-envs 420 --device cpu`` on the Throw
    test clips: the committed paper-protocol records of both Open-Loops, exactly."""
    from hot_warp.config import EnvConfig
    from hot_warp.evaluation import evaluate_config

    ds = _synth_test_clips(SKILL)
    assert len(ds) == 30
    report = evaluate_config(EnvConfig(hand="mano", obj="bottle", device="cpu"), ds, seeds=2, num_envs=420, perturb_scale=0.3,
                             protocol="paper")
    committed = json.loads(_read(EVAL_REPORT))
    want = {r["method"]: r for r in committed["records"] if r["skill"] == SKILL and r["protocol"] == "paper"}
    got = {r["method"]: r for r in report["records"]}
    assert sorted(got) == sorted(want) == ["open_loop_paper", "open_loop_squeezed"]
    for m, w in want.items():  # counts and rates exactly; errors [cm, deg] to float round-off (equal to the bit on 2026-12-24)
        g = got[m]
        assert [g[k] for k in ("sr", "clip_sr", "episodes")] == [w[k] for k in ("sr", "clip_sr", "episodes")], m
        assert [g[k] for k in ("e_op", "e_or", "e_h")] == pytest.approx([w[k] for k in ("e_op", "e_or", "e_h")], rel=1e-6, abs=0), m
        assert g["reference_sr"] == committed["methods"][m]["paper"]["per_skill"][SKILL]["reference_sr"], m
