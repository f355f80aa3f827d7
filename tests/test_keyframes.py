"""Keyframe plans: schema validation, Bezier + SLERP interpolation, finger/object fill-in, the CLI verb."""

from __future__ import annotations

import copy
import json
import math
import os

import numpy as np
import pytest
import trimesh

from hot_warp import rotations as R
from hot_warp.assets.library import load_hand_spec
from hot_warp.hop import keyframes as KF
from hot_warp.hop import skills as S
from hot_warp.hop.grasp_set import GraspSet
from hot_warp.rotations import quat_from_axis_angle


def _q(axis, deg):
    return [float(v) for v in quat_from_axis_angle(axis, math.radians(deg))]


# the grasp and release keypoints put the stand-in bottle (22 cm, centred) on the table: build_plan checks it
PLAN = {
    "task": "move the bottle 20 cm along +x",
    "object": "standin",
    "grasp_candidate": 1,
    "grasp_index": 3,
    "release_index": 6,
    "samples_per_keypoint": 12,
    "keypoints": [
        {"index": 1, "position": [0.0, -0.25, 0.30], "quaternion": _q([0, 0, 1], 0), "action": "start"},
        {"index": 2, "position": [0.0, -0.15, 0.22], "quaternion": _q([0, 0, 1], 20), "action": "approach"},
        {"index": 3, "position": [0.0, -0.08, 0.13], "quaternion": _q([0, 0, 1], 30), "action": "grasp"},
        {"index": 4, "position": [0.08, -0.08, 0.25], "quaternion": _q([1, 0, 0], 40), "action": "lift"},
        {"index": 5, "position": [0.16, -0.08, 0.25], "quaternion": _q([1, 1, 0], 150), "action": "transport"},
        {"index": 6, "position": [0.20, -0.08, 0.0911], "quaternion": [-v for v in _q([1, 1, 0], 170)], "action": "release"},
        {"index": 7, "position": [0.20, -0.20, 0.25], "quaternion": _q([0, 1, 0], 90), "action": "retreat"},
        {"index": 8, "position": [0.20, -0.30, 0.30], "quaternion": _q([0, 1, 0], 90), "action": "end"},
    ],
}


@pytest.fixture(scope="module")
def world():
    spec = load_hand_spec("mano")
    mesh = trimesh.creation.cylinder(radius=0.035, height=0.22, sections=24)
    obj = S.ObjectModel.from_meta("standin", mesh, [mesh], {"rotation_axis": [0, 0, 1]})
    d = spec.num_finger_dofs
    rng = np.random.default_rng(0)
    fq = rng.uniform(0.0, 0.8, size=(2, d))
    wp = np.array([[0.0, -0.09, 0.0], [0.0, -0.08, 0.02]])
    wq = np.array([[0.0, 0.0, 0.0, 1.0], _q([0, 0, 1], 30)])
    kp = S.hand_geometry(spec).keypoints_of(wp, wq, fq)
    grasps = GraspSet(
        hand="mano", object="standin", dof_names=[x.name for x in spec.finger_dofs], wrist_pos=wp, wrist_quat=wq, finger_q=fq, hand_keypoints=kp,
        contact_points=np.zeros((2, 4, 3)), contact_normals=np.tile([0.0, 0.0, 1.0], (2, 4, 1)), fc_residual=np.zeros(2),
        max_penetration=np.zeros(2), contact_distance=np.zeros(2), held=np.ones(2, dtype=bool),
    )
    return spec, grasps, obj


def test_schema_file_is_draft_2020_12_and_matches_the_validator():
    schema = KF.load_schema()
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert set(schema["required"]) == {"keypoints", "grasp_index", "release_index", "grasp_candidate"}
    item = schema["properties"]["keypoints"]["items"]
    assert set(item["required"]) == {"index", "position", "quaternion", "action"}
    assert {"start", "grasp", "release", "end", "transport", "approach", "retreat"} <= set(item["properties"]["action"]["enum"])
    KF.validate_plan(PLAN)


def _broken(path_fn):
    plan = copy.deepcopy(PLAN)
    path_fn(plan)
    return plan


BAD_PLANS = [
    (lambda p: p["keypoints"][3].update(quaternion=[0, 0, 1]), "keypoints[3].quaternion: expected 4 numbers"),
    (lambda p: p["keypoints"][2].update(position=[0, "a", 0]), "keypoints[2].position: expected 3 numbers"),
    (lambda p: p["keypoints"][0].update(position="0 0 0"), "keypoints[0].position: expected 3 numbers"),
    (lambda p: p["keypoints"][1].pop("action"), "keypoints[1].action: required field is missing"),
    (lambda p: p["keypoints"][1].update(action="teleport"), "keypoints[1].action: 'teleport' is not one of"),
    (lambda p: p["keypoints"][4].update(index=2), "keypoints[4].index: duplicate index 2"),
    (lambda p: p["keypoints"][4].update(index=1.5), "keypoints[4].index: expected an integer"),
    (lambda p: p["keypoints"][5].update(quaternion=[0, 0, 0, 2]), "keypoints[5].quaternion: norm 2.000 is not 1"),
    (lambda p: p.pop("grasp_index"), "grasp_index: required field is missing"),
    (lambda p: p.update(grasp_index=4), "grasp_index: keypoint 4 has action 'lift', expected 'grasp'"),
    (lambda p: p.update(release_index=42), "release_index: no keypoint has index 42"),
    (lambda p: p.update(grasp_candidate=-1), "grasp_candidate: -1 is below the minimum 0"),
    (lambda p: p.update(keypoints=p["keypoints"][:1]), "keypoints: expected at least 2 items"),
    (lambda p: p.update(samples_per_keypoint=0), "samples_per_keypoint: 0 is below the minimum 1"),
    (lambda p: p.update(object=3), "object: expected a string"),
]


@pytest.mark.parametrize("mutate, message", BAD_PLANS)
def test_malformed_plans_name_the_field(mutate, message):
    with pytest.raises(KF.PlanError) as e:
        KF.validate_plan(_broken(mutate))
    assert str(e.value).startswith(message), str(e.value)


def test_release_must_follow_grasp():
    plan = copy.deepcopy(PLAN)
    plan["keypoints"][2]["action"], plan["keypoints"][5]["action"] = "release", "grasp"
    plan["grasp_index"], plan["release_index"] = 6, 3
    with pytest.raises(KF.PlanError, match="^release_index: 3 must be greater than grasp_index 6"):
        KF.validate_plan(plan)
    with pytest.raises(KF.PlanError, match="^plan: expected an object"):
        KF.validate_plan([1, 2])


def test_load_plan_reports_the_file(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"keypoints": [}')
    with pytest.raises(KF.PlanError, match=r"bad\.json: invalid JSON at line 1"):
        KF.load_plan(str(bad))
    wrong = tmp_path / "wrong.json"
    wrong.write_text(json.dumps(_broken(lambda p: p["keypoints"][3].update(quaternion=[1]))))
    with pytest.raises(KF.PlanError, match=r"wrong\.json: keypoints\[3\]\.quaternion: expected 4 numbers"):
        KF.load_plan(str(wrong))


def test_interpolation_hits_keyframes_and_is_smooth():
    kps = PLAN["keypoints"]
    p = np.array([k["position"] for k in kps])
    q = np.array([k["quaternion"] for k in kps])
    n = 12
    pos, quat, frames = KF.interpolate_keyframes(p, q, [2, 5], n)
    assert len(pos) == len(quat) == (len(kps) - 1) * n + 1
    np.testing.assert_array_equal(frames, np.arange(len(kps)) * n)
    np.testing.assert_allclose(pos[frames], p, atol=1e-12)  # exact at every keyframe, incl. segment boundaries
    qc = KF.sign_continuous(q)
    np.testing.assert_allclose(quat[frames], qc, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-12)
    assert np.all(np.sum(quat[1:] * quat[:-1], axis=1) > 0.0)  # no sign flips
    # C0 with bounded steps: no frame moves further than the longest keyframe gap allows
    gap = np.linalg.norm(np.diff(p, axis=0), axis=1).max()
    assert np.linalg.norm(np.diff(pos, axis=0), axis=1).max() < 2.0 * gap / n
    ang = R.quat_angle(quat[1:], quat[:-1])
    assert ang.max() < 2.0 * R.quat_angle(qc[1:], qc[:-1]).max() / n + 1e-9


def test_segments_are_independent():
    """Moving a keyframe after the release does not change the trajectory before it."""
    kps = PLAN["keypoints"]
    p = np.array([k["position"] for k in kps])
    q = np.array([k["quaternion"] for k in kps])
    a, _, _ = KF.interpolate_keyframes(p, q, [2, 5], 10)
    p2 = p.copy()
    p2[6] += [0.1, -0.2, 0.3]
    b, _, _ = KF.interpolate_keyframes(p2, q, [2, 5], 10)
    np.testing.assert_array_equal(a[: 5 * 10 + 1], b[: 5 * 10 + 1])
    assert np.abs(a[5 * 10 + 1 :] - b[5 * 10 + 1 :]).max() > 0.01


def test_bezier_tangents_follow_the_anchors():
    anchors = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    curve = KF.bezier_segment(anchors, 10)
    np.testing.assert_allclose(curve[:, 1:], 0.0)  # collinear anchors give a straight line
    np.testing.assert_allclose(curve[:, 0], np.linspace(0.0, 2.0, 21), atol=1e-12)  # evenly spaced


def test_build_plan_fills_fingers_and_object(world):
    spec, grasps, obj = world
    clip = KF.build_plan(PLAN, spec, grasps, obj)
    m = clip["meta"]
    fg, fr = m["grasp_frame"], m["release_frame"]
    assert (fg, fr) == (2 * 12, 5 * 12) and m["keyframe_frames"][-1] == len(clip["wrist_pos"]) - 1
    for k, f in zip(PLAN["keypoints"], m["keyframe_frames"], strict=True):
        np.testing.assert_allclose(clip["wrist_pos"][f], k["position"], atol=1e-6)
        assert R.quat_angle(clip["wrist_quat"][f], k["quaternion"]) < 1e-3
    g = grasps.finger_q[1]
    assert np.all(clip["finger_q"][0] == 0.0) and np.all(clip["finger_q"][-1] == 0.0)
    np.testing.assert_allclose(clip["finger_q"][fg : fr + 1], np.broadcast_to(g, (fr - fg + 1, len(g))), atol=1e-6)
    assert np.all(np.diff(np.abs(clip["finger_q"][: fg + 1]).sum(axis=1)) >= -1e-5)  # closing monotonically
    for k in ("obj_pos", "obj_quat"):
        np.testing.assert_array_equal(clip[k][: fg + 1], np.broadcast_to(clip[k][fg], clip[k][: fg + 1].shape))  # static before
        np.testing.assert_array_equal(clip[k][fr:], np.broadcast_to(clip[k][fr], clip[k][fr:].shape))  # static after
    # rigidly attached between grasp and release: wrist in the object frame == the grasp
    p, q = R.pose_inv(clip["obj_pos"][fg : fr + 1].astype(np.float64), clip["obj_quat"][fg : fr + 1].astype(np.float64))
    rel_p, rel_q = R.pose_mul(p, q, clip["wrist_pos"][fg : fr + 1].astype(np.float64), clip["wrist_quat"][fg : fr + 1].astype(np.float64))
    np.testing.assert_allclose(rel_p, np.broadcast_to(grasps.wrist_pos[1], rel_p.shape), atol=1e-5)
    assert R.quat_angle(rel_q, grasps.wrist_quat[1]).max() < 1e-3
    assert np.all(np.sum(clip["wrist_quat"][1:] * clip["wrist_quat"][:-1], axis=1) > 0.0)


def test_build_plan_checks_the_grasp_set(world):
    spec, grasps, obj = world
    with pytest.raises(KF.PlanError, match="^grasp_candidate: 5 is out of range"):
        KF.build_plan(_broken(lambda p: p.update(grasp_candidate=5)), spec, grasps, obj)
    with pytest.raises(KF.PlanError, match="^object: plan is for 'mug'"):
        KF.build_plan(_broken(lambda p: p.update(object="mug")), spec, grasps, obj)


def test_plan_from_arrays(world):
    spec, grasps, obj = world
    t = np.linspace(0.0, 1.0, 90)
    wp = np.stack([0.2 * t, np.zeros_like(t), 0.2 + 0.1 * np.sin(np.pi * t)], axis=1)
    wq = R.slerp(np.array([0.0, 0.0, 0.0, 1.0]), np.array(_q([0, 1, 0], 60)), t)
    wq[40:] *= -1.0  # a sign flip in the input is repaired
    g = S.GraspPose.from_set(grasps, 0)
    with pytest.raises(KF.TableError, match=r"^the grasp \(frame 30\) leaves the object floating"):
        KF.plan_from_arrays(spec, obj, wp, wq, 30, 60, g)
    clip = KF.plan_from_arrays(spec, obj, wp, wq, 30, 60, g, table="repair")  # the wrist path floats the object: moved down
    assert len(clip["wrist_pos"]) == 90 and clip["skill"] == "plan"
    rep = clip["meta"]["table"]["repair"]
    assert rep["dz_grasp"] < -0.05 and rep["dz_release"] < -0.05
    np.testing.assert_allclose(obj.lowest_z(clip["obj_pos"][[0, -1]].astype(np.float64), clip["obj_quat"][[0, -1]].astype(np.float64)), 0.0, atol=1e-6)
    assert np.all(np.sum(clip["wrist_quat"][1:] * clip["wrist_quat"][:-1], axis=1) > 0.0)
    np.testing.assert_allclose(clip["finger_q"][30:61], np.broadcast_to(g.q, (31, len(g.q))), atol=1e-6)
    with pytest.raises(ValueError, match="grasp_frame"):
        KF.plan_from_arrays(spec, obj, wp, wq, 60, 30, g)
    with pytest.raises(ValueError, match=r"wrist_quat \[T, 4\]"):
        KF.plan_from_arrays(spec, obj, wp, wq[:-1], 30, 60, g)


def test_cli_keyframes(world, tmp_path, capsys, monkeypatch):
    from hot_warp.hop import __main__ as cli
    from hot_warp.hop.clips import ClipDataset

    spec, grasps, obj = world
    grasps.save(str(tmp_path / "grasps"))
    plan_path = tmp_path / "plan.json"
    plan_path.write_text(json.dumps(PLAN))
    monkeypatch.setattr(S.ObjectModel, "load", classmethod(lambda cls, name: obj))
    out = str(tmp_path / "ds")
    assert cli.main(["keyframes", str(plan_path), "--grasps", str(tmp_path / "grasps"), "--out", out]) == 0
    assert "grasp at frame 24" in capsys.readouterr().out
    ds = ClipDataset.load(out)
    assert len(ds) == 1 and ds.manifest["skills"] == ["plan"] and ds.num_frames == 7 * 12 + 1
    assert os.path.basename(ds.manifest["plan"]) == "plan.json"
    plan_path.write_text(json.dumps(_broken(lambda p: p["keypoints"][3].update(quaternion=[0, 0, 1]))))
    assert cli.main(["keyframes", str(plan_path), "--grasps", str(tmp_path / "grasps"), "--out", out]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"error: {plan_path}: keypoints[3].quaternion: expected 4 numbers, got 3 items"
