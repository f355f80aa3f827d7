"""The language-model planner loop (hop/prompt.py, `hop prompt`): the prompt, stored replies through a model command
(a shell command, no network), wrong replies rejected naming the field, retries with the rejection fed back."""

from __future__ import annotations

import copy
import json
import os
import re
import shlex
import sys

import numpy as np
import pytest

from hot_warp.assets.library import load_hand_spec
from hot_warp.hop import keyframes as KF
from hot_warp.hop import prompt as P
from hot_warp.hop.clips import ClipDataset
from hot_warp.hop.grasp_set import GraspSet
from hot_warp.hop.skills import ObjectModel

REPLIES = os.path.join(os.path.dirname(__file__), "data", "llm_replies")
GOOD = os.path.join(REPLIES, "bottle_left_10cm.txt")
"""A stored reply for the bottle at the origin and candidate 66 of hop/data/grasps_mano_bottle (prose around a fenced
JSON plan, as models write them)."""
TASK = "move the bottle 10 cm to the left"


@pytest.fixture(scope="module")
def scene():
    spec = load_hand_spec("mano")
    obj = ObjectModel.load("bottle")
    grasps = GraspSet.load(os.path.join(os.path.dirname(os.path.dirname(__file__)), "hop", "data", "grasps_mano_bottle"))
    return spec, obj, grasps


def _attempt(scene):
    spec, obj, grasps = scene
    pos, quat = P.start_pose(obj)

    def attempt(plan):
        ds, clip = KF.plan_dataset(plan, spec, grasps, obj)
        P.check_scene(plan, clip, pos, quat)
        return ds, clip

    return attempt


def test_prompt_holds_scene_object_schema_rules_and_candidates(scene):
    spec, obj, grasps = scene
    text = P.build_prompt(TASK, spec, obj, grasps)
    for needle in (f"TASK: {TASK}", "z up", "The table top is the plane z = 0", "60 fps", "[x, y, z, w]", "7.0 x 7.0 x 22.0 cm",
                   "z in [0.000, 0.220] m", "grasp_index is the index of the keypoint whose action is 'grasp'", "grasp_index < release_index",
                   "within 5 mm of z = 0", '"$schema": "https://json-schema.org/draft/2020-12/schema"', "id 66: wrist position"):
        assert needle in text, needle
    ids = [int(i) for i in re.findall(r"^- id (\d+):", text, re.M)]
    assert 1 <= len(ids) <= P.DEFAULT_MAX_GRASPS and all(grasps.held[i] for i in ids)
    # the worked example in the prompt passes every check
    example = json.loads(text.split("EXAMPLE (for a different task, with candidate id")[1].split(":", 1)[1].split("\n\nReply")[0])
    ds, clip = _attempt(scene)(example)
    assert example["grasp_candidate"] == ids[0] and clip["meta"]["table"]["repair"] is None and len(ds) == 1


def test_candidates_keep_the_hand_above_the_table(scene):
    spec, obj, grasps = scene
    pos, quat = P.start_pose(obj, (0.1, -0.05))
    assert abs(obj.lowest_z(pos[None], quat[None])[0]) < 1e-9 and pos[0] == 0.1
    cands = P.grasp_candidates(grasps, spec, obj, pos, quat, max_count=100)
    assert cands and all(c["lowest_hand_z"] >= 0.005 for c in cands)
    assert len(cands) < int(grasps.held.sum())  # grasps from below the bottle's base are left out
    res = [float(grasps.fc_residual[c["id"]]) for c in cands]
    assert res == sorted(res)


def test_parse_reply_finds_the_plan():
    plan = {"keypoints": [], "grasp_index": 1}
    assert P.parse_reply(json.dumps(plan)) == plan
    assert P.parse_reply(f"Here you go:\n```json\n{json.dumps(plan)}\n```\nGood luck.") == plan
    assert P.parse_reply(f"The plan is {json.dumps(plan)}, as asked.") == plan
    for text, message in (("I cannot do that.", "reply: no JSON object found"), ("```json\n{\"a\": 1,}\n```", "reply: invalid JSON at line 1"),
                          ("```\n[1, 2]\n```", "reply: expected a JSON object, got a JSON list")):
        with pytest.raises(KF.PlanError, match=f"^{re.escape(message)}"):
            P.parse_reply(text)


def _good_plan():
    return P.parse_reply(open(GOOD).read())


def _mutate(fn):
    plan = _good_plan()
    fn(plan)
    return "```json\n" + json.dumps(plan) + "\n```"


def _shift(plan, i, dz=0.0, dx=0.0):
    p = plan["keypoints"][i]["position"]
    plan["keypoints"][i]["position"] = [p[0] + dx, p[1], p[2] + dz]


WRONG = [
    ("Sorry, I can only describe the motion in words.", "reply: no JSON object found"),
    ('```json\n{"keypoints": [\n```', "reply: invalid JSON at line 1 column 16"),
    (_mutate(lambda p: p.pop("grasp_index")), "reply: grasp_index: required field is missing"),
    (_mutate(lambda p: p["keypoints"][3].update(quaternion=[0, 0, 1])), "reply: keypoints[3].quaternion: expected 4 numbers, got 3 items"),
    (_mutate(lambda p: p["keypoints"][4].update(quaternion=[0, 0, 0, 3])), "reply: keypoints[4].quaternion: norm 3.000 is not 1"),
    (_mutate(lambda p: p.update(grasp_index=4)), "reply: grasp_index: keypoint 4 has action 'lift', expected 'grasp'"),
    (_mutate(lambda p: p["keypoints"][1].update(action="fly")), "reply: keypoints[1].action: 'fly' is not one of"),
    (_mutate(lambda p: p.update(grasp_candidate=999)), "reply: grasp_candidate: 999 is out of range (the grasp set has 70 grasps)"),
    (_mutate(lambda p: p.update(object="mug")), "reply: object: plan is for 'mug' but the grasp set is for 'bottle'"),
    (_mutate(lambda p: [_shift(p, i, dz=-0.05) for i in range(8)]),
     "reply: keypoints[2].position: the grasp (frame 40) puts the object 5.0 cm below the table"),
    (_mutate(lambda p: _shift(p, 5, dz=0.03)), "reply: keypoints[5].position: the release (frame 100) leaves the object floating 3.0 cm above the table"),
    (_mutate(lambda p: [_shift(p, i, dx=0.05) for i in range(8)]), "reply: keypoints[2].position: the grasp takes the object at"),
]


@pytest.mark.parametrize("reply, message", WRONG, ids=[m.split(": ")[1].split(" ")[0][:40] + f"-{i}" for i, (_, m) in enumerate(WRONG)])
def test_wrong_replies_are_rejected_naming_the_field(scene, reply, message):
    with pytest.raises(KF.PlanError) as e:
        P.plan_loop("PROMPT", lambda text: reply, _attempt(scene))
    assert str(e.value).startswith(message), str(e.value)


def test_the_stored_reply_becomes_a_clip_through_the_client(scene, tmp_path, capsys):
    from hot_warp.hop.__main__ import main

    seen = tmp_path / "prompt_seen.txt"
    client = f"cat > {shlex.quote(str(seen))}; cat {shlex.quote(GOOD)}"  # reads the prompt on stdin, writes the reply
    out = str(tmp_path / "plan")
    assert main(["prompt", "--object", "bottle", "--task", TASK, "--client", client, "--out", out]) == 0
    assert "1 clip" in capsys.readouterr().out
    assert seen.read_text().startswith("You plan the wrist motion") and f"TASK: {TASK}" in seen.read_text()
    ds = ClipDataset.load(out)
    assert ds.manifest["skills"] == ["plan"] and ds.manifest["task"] == TASK and ds.num_frames == 7 * 20 + 1
    c = ds.clip(0)
    spec, obj, grasps = scene
    low = obj.lowest_z(c["obj_pos"].astype(np.float64), c["obj_quat"].astype(np.float64))
    assert abs(low[0]) < 0.005 and abs(low[-1]) < 0.005 and low.min() > -0.005  # on the table, never through it
    np.testing.assert_allclose(c["obj_pos"][-1, :2] - c["obj_pos"][0, :2], [0.0, 0.10], atol=2e-3)  # 10 cm to the left
    assert json.load(open(os.path.join(out, "plan.json")))["grasp_candidate"] == 66
    assert len(json.load(open(os.path.join(out, "transcript.json")))) == 1


def test_a_rejected_reply_is_asked_again_with_the_rejection(tmp_path, capsys):
    from hot_warp.hop.__main__ import main

    bad = tmp_path / "into_table.txt"
    bad.write_text(_mutate(lambda p: [_shift(p, i, dz=-0.05) for i in range(8)]))
    script = tmp_path / "model.py"
    script.write_text(f"import sys\nprompt = sys.stdin.read()\nsys.stdout.write(open({str(GOOD)!r} if 'WAS REJECTED' in prompt else {str(bad)!r}).read())\n")
    client = f"{shlex.quote(sys.executable)} {shlex.quote(str(script))}"
    out = str(tmp_path / "plan")
    assert main(["prompt", "--object", "bottle", "--task", TASK, "--client", client, "--out", out]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: reply: keypoints[2].position: the grasp (frame 40) puts the object 5.0 cm below the table"), err
    assert not os.path.exists(out)
    assert main(["prompt", "--object", "bottle", "--task", TASK, "--client", client, "--out", out, "--retries", "1"]) == 0
    transcript = json.load(open(os.path.join(out, "transcript.json")))
    assert len(transcript) == 2 and "5.0 cm below the table" in transcript[0]["error"]
    assert "YOUR PREVIOUS REPLY WAS REJECTED" in transcript[1]["prompt"] and "error" not in transcript[1]


def test_prompt_command_line(tmp_path, capsys):
    from hot_warp.hop.__main__ import main

    assert main(["prompt", "--object", "bottle", "--task", TASK, "--max-grasps", "3"]) == 0
    text = capsys.readouterr().out
    assert text.startswith("You plan the wrist motion") and len(re.findall(r"^- id \d+:", text, re.M)) == 3
    cases = [
        (["--object", "bottle", "--task", TASK, "--client", "exit 3", "--out", str(tmp_path / "o")], "error: --client: 'exit 3' exited with code 3"),
        (["--object", "bottle", "--task", TASK, "--client", "cat > /dev/null", "--out", str(tmp_path / "o")], "error: --client: 'cat > /dev/null' wrote no reply"),
        (["--object", "bottle", "--task", TASK, "--client", "cat"], "error: --client: needs --out DIR"),
        (["--object", "bottle", "--task", TASK, "--out", str(tmp_path / "o")], "error: --out: a plan is written only with --client"),
        (["--object", "plate", "--task", TASK], "error: --grasps: not given, and no grasp set is embedded for hand 'mano' and object 'plate'"),
        (["--object", "bottle", "--task", TASK, "--grasps", str(tmp_path)], f"error: {tmp_path}"),
        (["--object", "bottle", "--task", TASK, "--object-xy", "1"], "error: --object-xy 1: expected X,Y in metres"),
    ]
    for argv, start in cases:
        assert main(["prompt", *argv]) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(start), (argv, err)
    assert not os.path.exists(tmp_path / "o")


def test_keyframes_command_rejects_or_repairs_the_object_in_the_table(tmp_path, capsys):
    """`hop keyframes` takes a plan through the same path: 5 cm into the table is an error naming the keypoint, and
    --table-check repair lifts wrist and object (reported as a warning)."""
    from hot_warp.hop.__main__ import main

    plan = _good_plan()
    for i in range(8):
        _shift(plan, i, dz=-0.05)
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(plan))
    grasps = os.path.join(os.path.dirname(os.path.dirname(__file__)), "hop", "data", "grasps_mano_bottle")
    out = str(tmp_path / "ds")
    assert main(["keyframes", str(path), "--grasps", grasps, "--out", out]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {path}: keypoints[2].position: the grasp (frame 40) puts the object 5.0 cm below"), err
    assert main(["keyframes", str(path), "--grasps", grasps, "--out", out, "--table-check", "repair"]) == 0
    assert "warning: table check: moved the wrist and object +5.0 cm vertically until the grasp, +5.0 cm from the release on" in capsys.readouterr().err
    c = ClipDataset.load(out).clip(0)
    np.testing.assert_allclose(c["wrist_pos"][40], np.array(_good_plan()["keypoints"][2]["position"]), atol=1e-4)
    assert c["meta"]["table"]["repair"]["dz_grasp"] == pytest.approx(0.05, abs=1e-4)
    plan2 = copy.deepcopy(_good_plan())
    plan2["keypoints"][4]["position"][2] = -0.2  # transport through the table: no repair can fix it
    path.write_text(json.dumps(plan2))
    assert main(["keyframes", str(path), "--grasps", grasps, "--out", out, "--table-check", "repair"]) == 2
    assert "the hand carries the object" in capsys.readouterr().err
