"""Motion-capture import (hop/motion_import.py, hop/retarget.py, `hop import-motion`) on sequences written by
tests/motion_generator.py, which moves the MANO-topology hand around a cube with known joint angles (not HOP)."""

from __future__ import annotations

import dataclasses
import json
import math
import os

import numpy as np
import pytest

from hot_warp import rotations as R
from hot_warp.assets.library import load_hand_spec
from hot_warp.hop import motion_import as M
from hot_warp.hop import retarget as RT
from hot_warp.hop.clips import ClipDataset
from hot_warp.hop.skills import ObjectModel, hand_geometry

from . import motion_generator as G

THRESHOLD = 0.006
"""The importer's default contact threshold [m]."""
LABEL_MARGIN = 0.002
"""Frames whose exact fingertip-cube distance lies within this of the threshold are not compared: outside the cube
ObjectModel.signed_distance is the distance to the nearest of 3000 surface samples, ~2.5 mm apart on a 5.5 cm cube [m]."""


@pytest.fixture(scope="module")
def cube():
    return ObjectModel.load("cube")


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("motion")
    out = {
        "60": str(d / "m60.npz"), "30": str(d / "m30.json"), "120": str(d / "m120.npz"),
        "below": str(d / "below.npz"), "object_below": str(d / "object_below.npz"),
    }
    G.write(out["60"], 60)
    G.write(out["30"], 30, axis_angle=True)
    G.write(out["120"], 120)
    G.write(out["below"], 60, scene_dz=-0.05)
    G.write(out["object_below"], 60, object_dz=-0.05)
    return out


@pytest.fixture(scope="module")
def truth60():
    return G.sequence(60)[1]


def _import(path, hand, cube, **kw):
    return M.import_motion(path, load_hand_spec(hand), cube, **kw)


# ---- the format ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("ext, orientation", [(".npz", "quaternion"), (".json", "axis_angle"), (".json", "quaternion")])
def test_format_round_trip(files, tmp_path, ext, orientation):
    seq = M.read_motion(files["60"], expect_object="cube")
    path = M.write_motion(str(tmp_path / f"copy{ext}"), seq, orientation)
    back = M.read_motion(path, expect_object="cube")
    for key in ("global_orient", "hand_pose", "transl", "obj_transl", "wrist_offset"):
        np.testing.assert_allclose(getattr(back, key), getattr(seq, key), rtol=0, atol=1e-12, err_msg=key)
    assert R.quat_angle(back.obj_quat, seq.obj_quat).max() < 1e-9
    assert (back.fps, back.object, back.num_frames) == (60.0, "cube", 145)
    if ext == ".npz":
        with np.load(path, allow_pickle=False) as z:  # plain arrays and strings only
            assert z["obj_orient"].shape == (145, 4) and str(z["quat_order"]) == "xyzw"
    else:
        assert len(json.load(open(path))["obj_orient"][0]) == (3 if orientation == "axis_angle" else 4)


def test_wxyz_and_y_up_inputs(files, tmp_path, cube, truth60):
    """quat_order 'wxyz' is reordered; a y-up file rotated by -90° about x comes back with --up-axis y."""
    raw = dict(np.load(files["60"], allow_pickle=False))
    wxyz = dict(raw, obj_orient=raw["obj_orient"][:, [3, 0, 1, 2]], quat_order=np.array("wxyz"))
    np.savez(tmp_path / "wxyz.npz", **wxyz)
    seq = M.read_motion(str(tmp_path / "wxyz.npz"))
    assert R.quat_angle(seq.obj_quat, truth60["obj_quat"]).max() < 1e-6
    r = np.array([-math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4)])  # z-up -> y-up
    wrist = R.quat_rotate(r, raw["transl"] + raw["wrist_offset"])
    yup = dict(raw, global_orient=R.quat_to_rotvec(R.quat_mul(r, R.quat_from_rotvec(raw["global_orient"]))).astype(np.float32),
               transl=(wrist - raw["wrist_offset"]).astype(np.float32), obj_transl=R.quat_rotate(r, raw["obj_transl"]).astype(np.float32),
               obj_orient=R.quat_mul(r, raw["obj_orient"]).astype(np.float32))
    np.savez(tmp_path / "yup.npz", **yup)
    clip, _ = _import(str(tmp_path / "yup.npz"), "mano", cube, up_axis="y")
    np.testing.assert_allclose(clip["wrist_pos"], truth60["wrist_pos"], atol=1e-6)
    np.testing.assert_allclose(clip["finger_q"], truth60["finger_q"], atol=1e-5)


# ---- MANO rotations -> the MANO-topology hand's joint angles ---------------------------------------------
def test_mano_rotations_invert_over_the_whole_joint_range():
    """hand_to_mano and mano_to_hand are inverse for any in-limit angles, PIP flexion beyond 90° included (the Euler
    split picks the in-limit one of its two solutions)."""
    spec = load_hand_spec("mano")
    hg = hand_geometry(spec)
    rng = np.random.default_rng(0)
    q = rng.uniform(hg.q_lower, hg.q_upper, size=(300, 45))
    wq = R.random_quat(rng, 300)
    g, hp = M.hand_to_mano(spec, wq, q)
    wq2, q2 = M.mano_to_hand(spec, g, hp)
    assert np.abs(q2 - q).max() < 1e-9
    assert R.quat_angle(wq2, wq).max() < 1e-9
    assert M.is_mano_topology(spec) and not M.is_mano_topology(load_hand_spec("allegro"))


def test_mano_joint_angles_recovered(files, cube, truth60):
    """At 60 fps every output frame is an input sample: the generator's angles come back up to float32 storage.

    Bound 1e-5 rad: float32 axis-angles carry a relative error of 6e-8 (|θ| <= π: 2e-7 rad), which the split into
    abduction/flexion/twist amplifies by at most 1/cos(flexion) (2 at the generator's 60°): ~1e-6, times 10."""
    clip, rep = _import(files["60"], "mano", cube)
    assert rep["mode"] == "mano" and rep["frames"] == 145 and rep["joint_limits"]["clipped"] == 0
    assert np.abs(clip["finger_q"] - truth60["finger_q"]).max() < 1e-5
    assert np.abs(np.diff(truth60["finger_q"], axis=0)).max() > 0.01  # the angles move
    np.testing.assert_allclose(clip["wrist_pos"], truth60["wrist_pos"], atol=1e-6)  # transl + wrist_offset
    assert R.quat_angle(clip["wrist_quat"], truth60["wrist_quat"]).max() < 1e-5
    np.testing.assert_allclose(clip["obj_pos"], truth60["obj_pos"], atol=1e-6)
    assert R.quat_angle(clip["obj_quat"], truth60["obj_quat"]).max() < 1e-5
    assert rep["support"] == {"changes": [], "unrepaired": []}


def test_resampling_from_30_and_120_fps(files, cube, truth60):
    """120 fps: the 60 fps frames are every other input sample (bound 1e-5 rad, as at 60 fps). 30 fps (JSON,
    object axis-angle): every other frame is interpolated, linear interpolation of step h errs by at most
    h²/8 · max|f''|; for a rotation interpolated by SLERP the joint angles err by at most h²/8 (max|q̈| + max|q̇|²) (the
    second term: the curvature that joint coupling adds), with max|q̈|, max|q̇| from the generator's own trajectory."""
    c120, r120 = _import(files["120"], "mano", cube)
    assert (r120["fps_in"], r120["frames_in"], r120["frames"]) == (120.0, 289, 145)
    assert np.abs(c120["finger_q"] - truth60["finger_q"]).max() < 1e-5
    c30, r30 = _import(files["30"], "mano", cube)
    assert (r30["fps_in"], r30["frames_in"], r30["frames"]) == (30.0, 73, 145)
    t = np.linspace(0.0, G.DURATION, 24001)
    q = G.finger_angles(t)
    qd = np.gradient(q, t, axis=0)
    qdd = np.gradient(qd, t, axis=0)
    h = 1.0 / 30.0
    bound = h * h / 8.0 * (np.abs(qdd).max() + np.abs(qd).max() ** 2)
    err = np.abs(c30["finger_q"] - truth60["finger_q"])
    assert err[::2].max() < 1e-5  # the input samples themselves
    assert 1e-4 < err.max() < bound, (err.max(), bound)
    wp, _ = G.wrist_pose(t)
    wdd = np.abs(np.gradient(np.gradient(wp, t, axis=0), t, axis=0)).max()
    assert np.abs(c30["wrist_pos"] - truth60["wrist_pos"]).max() < h * h / 8.0 * wdd + 1e-6


# ---- contact labels ---------------------------------------------------------------------------------------
def test_contact_labels_where_fingertips_touch(files, cube, truth60):
    clip, rep = _import(files["60"], "mano", cube)
    truth = truth60["tip_distance"]
    assert clip["contact"].shape == (145, 5) and list(rep["contact_fraction"]) == G.SPEC.fingertips
    clear = np.abs(truth - THRESHOLD) > LABEL_MARGIN
    np.testing.assert_array_equal(clip["contact"][clear], (truth < THRESHOLD)[clear])
    frac = clip["contact"].mean(axis=0)
    assert frac[0] > 0.5 and frac[1] > 0.5 and np.all(frac[2:] == 0.0)  # index, middle on the cube; pinky, ring, thumb never
    assert not clip["contact"][0].any() and not clip["contact"][-1].any()  # open at the start and the end
    tight, _ = _import(files["60"], "mano", cube, contact_threshold=0.001)
    assert tight["contact"].sum() < clip["contact"].sum()


# ---- retargeting to a robot hand ------------------------------------------------------------------------
def test_retarget_recovers_a_robot_hands_own_motion():
    """The optimiser: with the Allegro hand's own keypoints as targets and its true wrist as the prior, every term but
    the smoothing one vanishes at the truth, so a converged frame costs at most λ_s |q_t - q_(t-1)|² and its tip error
    is at most √λ_s · |q_t - q_(t-1)| (measured: a quarter of that)."""
    spec = load_hand_spec("allegro")
    hg = hand_geometry(spec)
    rng = np.random.default_rng(0)
    s = np.linspace(0.0, 1.0, 40)[:, None]
    mid, half = 0.5 * (hg.q_lower + hg.q_upper), 0.5 * (hg.q_upper - hg.q_lower)
    q0, q1 = (mid + half * rng.uniform(-0.8, 0.8, size=mid.shape) for _ in range(2))
    q = q0 + (q1 - q0) * (3 * s**2 - 2 * s**3)
    wp = np.c_[0.1 * s[:, 0], 0.05 * np.sin(3 * s[:, 0]), 0.2 + 0 * s[:, 0]]
    wq = R.quat_from_rotvec(np.c_[0.3 * s[:, 0], 0.2 * s[:, 0], -0.4 * s[:, 0]])
    kp = hg.keypoints_of(wp, wq, q)
    idx = np.array([i for i, k in enumerate(spec.keypoints) if k.name != "wrist"])
    tips = np.array([spec.keypoints[i].name.endswith("_tip") for i in idx])
    out = RT.retarget(spec, kp[:, idx], idx, np.where(tips, 1.0, 0.1), wp, wq)
    bound = math.sqrt(RT.RetargetConfig().smooth_weight) * np.linalg.norm(np.diff(q, axis=0), axis=1).max()
    assert out["residual"][:, tips].max() < bound, (out["residual"][:, tips].max(), bound)
    assert out["residual"][0, tips].max() < 1e-6  # the first frame has no smoothing term
    assert np.all(out["finger_q"] >= hg.q_lower - 1e-12) and np.all(out["finger_q"] <= hg.q_upper + 1e-12)


def test_retarget_mano_motion_to_allegro(files, cube, truth60):
    """MANO -> Allegro (fingertips matched to the MANO hand's, joints at weight 0.1, the wrist free around its
    prior). Allegro's fingers are longer and thicker than a human's and it has no little finger, so the tips cannot
    all sit exactly on the human ones; bounds: mean error below the 6 mm contact threshold (so contacts carry over)
    and max below the 12 mm Allegro fingertip radius (measured 4.3 mm / 7.3 mm)."""
    clip, rep = _import(files["60"], "allegro", cube)
    rt = rep["retarget"]
    assert rep["mode"] == "retarget" and rt["source_hand"] == "mano" and "pinky_tip" not in rt["keypoints"]
    assert rt["tip_error_mean"] < THRESHOLD and rt["tip_error_max"] < 0.012, rt
    assert clip["finger_q"].shape == (145, 16) and clip["hand_keypoints"].shape == (145, 21, 3)
    hg = hand_geometry(load_hand_spec("allegro"))
    assert np.all(clip["finger_q"] >= hg.q_lower - 1e-6) and np.all(clip["finger_q"] <= hg.q_upper + 1e-6)
    truth = truth60["tip_distance"] < THRESHOLD  # MANO order: index, middle, pinky, ring, thumb
    for j, f in ((0, 0), (1, 1), (2, 3), (3, 4)):  # Allegro: index, middle, ring, thumb
        assert (clip["contact"][:, j] == truth[:, f]).mean() > 0.9, j
    # the same clip through the command line, with a keypoint map file that leaves out the joints
    ds_dir = os.path.join(os.path.dirname(files["60"]), "allegro_tips")
    kmap = os.path.join(os.path.dirname(files["60"]), "tips.json")
    with open(kmap, "w") as f:
        json.dump({"index_tip": "index_tip", "middle_tip": "middle_tip", "ring_tip": "ring_tip", "thumb_tip": "thumb_tip"}, f)
    from hot_warp.hop.__main__ import main

    assert main(["import-motion", files["60"], "--hand", "allegro", "--object", "cube", "--out", ds_dir, "--keypoint-map", kmap]) == 0
    ds = ClipDataset.load(ds_dir)
    assert ds.manifest["hand"] == "allegro" and ds.manifest["object"] == "cube" and ds.manifest["skills"] == ["motion"]
    assert ds.manifest["import"][0]["retarget"]["keypoints"] == ["index_tip", "middle_tip", "ring_tip", "thumb_tip"]
    assert ds.manifest["import"][0]["retarget"]["tip_error_max"] < rt["tip_error_max"]  # tips only: matched more closely


# ---- repairs ----------------------------------------------------------------------------------------------
def test_repair_when_the_object_is_5cm_into_the_table(files, cube, truth60, tmp_path, capsys):
    """The whole capture 5 cm low (a table not at z = 0): hand and object are lifted together; only the object 5 cm
    low: it alone is lifted (then the hand holds it where it moves). Both give back the generator's clip."""
    from hot_warp.hop.__main__ import main

    out = str(tmp_path / "ds")
    assert main(["import-motion", files["below"], files["object_below"], "--hand", "mano", "--object", "cube", "--out", out]) == 0
    err = capsys.readouterr().err
    assert "repaired: the object rests 5.0 cm below the table in" in err and "lifted hand and object by 5.0 cm" in err
    assert "lifted the object alone (the hand then holds it where it moves) by 5.0 cm" in err
    ds = ClipDataset.load(out)
    assert len(ds) == 2
    kinds = [r["support"]["changes"][0]["kind"] for r in ds.manifest["import"]]
    assert kinds == ["scene_offset", "object_offset"]
    for i, rep in enumerate(ds.manifest["import"]):
        assert abs(rep["support"]["changes"][0]["dz"] - 0.05) < 1e-3
        c = ds.clip(i)
        np.testing.assert_allclose(c["wrist_pos"], truth60["wrist_pos"], atol=1e-5)
        np.testing.assert_allclose(c["obj_pos"], truth60["obj_pos"], atol=1e-5)
        assert np.array_equal(c["contact"], ds.clip(0)["contact"])
    clip, rep = _import(files["below"], "mano", cube, repair=False)  # --no-repair: reported, nothing moved
    assert rep["support"]["changes"][0]["kind"] == "scene_offset"
    np.testing.assert_allclose(clip["obj_pos"][:, 2], truth60["obj_pos"][:, 2] - 0.05, atol=1e-5)


def test_repair_lifts_frames_that_dip_into_the_table(tmp_path, cube, truth60):
    """The object pushed 2 cm into the table only while it is carried: those frames are lifted, hand included."""
    held = (np.arange(145) / 60.0 > G.LIFT_T + 0.1) & (np.arange(145) / 60.0 < G.PLACE_T - 0.1)
    raw = G.write(str(tmp_path / "x.npz"), 60)
    z = raw["obj_transl"].copy()
    z[held, 2] = G.CUBE_HALF - 0.02
    G.write(str(tmp_path / "dip.npz"), 60, overrides={"obj_transl": z})
    clip, rep = _import(str(tmp_path / "dip.npz"), "mano", cube)
    lift = [c for c in rep["support"]["changes"] if c["kind"] == "lift"]
    assert len(lift) == 1 and lift[0]["frames"] == int(held.sum()) and abs(lift[0]["dz_max"] - 0.02) < 1e-4
    np.testing.assert_allclose(cube.lowest_z(clip["obj_pos"][held].astype(np.float64), clip["obj_quat"][held].astype(np.float64)), 0.0, atol=1e-5)


# ---- bad input: one line naming the field -----------------------------------------------------------------
T = 145
BAD = [
    (dict(hand_pose=np.zeros((T, 44), np.float32)), "key 'hand_pose' has shape (145, 44), expected (T, 45) or (T, 15, 3)"),
    (dict(obj_transl=np.zeros((T - 1, 3), np.float32)), "key 'obj_transl' has 144 frames, but 'global_orient' has 145"),
    (dict(global_orient=np.zeros((T, 4), np.float32)), "key 'global_orient' has shape (145, 4), expected (T, 3)"),
    (dict(obj_orient=np.zeros((T, 5), np.float32)), "key 'obj_orient' has shape (145, 5), expected (T, 3) or (T, 4)"),
    ("nan", "key 'transl' holds non-finite values (first at frame 7)"),
    ("quat", "key 'obj_orient' holds non-unit quaternions (|q| = 0.9000 at frame 3)"),
    (dict(object="mug"), "key 'object' is 'mug', not 'cube' (--object)"),
    (dict(fps=None), "missing key 'fps'"),
    (dict(fps=np.float32(0.0)), "key 'fps' is 0, expected a positive frame rate"),
    (dict(fps=np.array([30.0, 60.0])), "key 'fps' has shape (2,), expected a scalar"),
    (dict(side="left"), "key 'side' is 'left': only right hands are read"),
    (dict(quat_order="zyxw"), "key 'quat_order' is 'zyxw', expected 'xyzw' or 'wxyz'"),
    (dict(betas=np.zeros(10)), "unknown key 'betas'"),
    (dict(hand_pose=np.array([{"pose": 1}], dtype=object)), "key 'hand_pose' holds Python objects (a pickle), which are not read"),
    (dict(wrist_offset=np.zeros(4)), "key 'wrist_offset' has shape (4,), expected (3,)"),
]


@pytest.mark.parametrize("change, message", BAD, ids=[m.split("'")[1] + "-" + str(i) for i, (_, m) in enumerate(BAD)])
def test_bad_input_is_one_line_naming_the_field(change, message, tmp_path, capsys):
    from hot_warp.hop.__main__ import main

    path = str(tmp_path / "bad.npz")
    if change == "nan":
        raw = G.write(path, 60)
        bad = raw["transl"].copy()
        bad[7, 1] = np.nan
        change = dict(transl=bad)
    elif change == "quat":
        raw = G.write(path, 60)
        bad = raw["obj_orient"].copy()
        bad[3] *= 0.9
        change = dict(obj_orient=bad)
    G.write(path, 60, overrides=change)
    out = str(tmp_path / "out")
    assert main(["import-motion", path, "--hand", "mano", "--object", "cube", "--out", out]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {path}: {message}"), err
    assert not os.path.exists(out)


def test_bad_arguments_and_files(tmp_path, capsys, files):
    from hot_warp.hop.__main__ import main

    cases = [
        (["import-motion", files["60"], "--hand", "nosuch", "--object", "cube"], "error: --hand nosuch: "),
        (["import-motion", files["60"], "--hand", "mano", "--object", "nosuch"], "error: --object nosuch: "),
        (["import-motion", files["60"], "--hand", "mano", "--object", "cube", "--contact-threshold", "0"], "error: --contact-threshold 0: must be > 0"),
        (["import-motion", str(tmp_path / "m.pkl"), "--hand", "mano", "--object", "cube"], f"error: {tmp_path / 'm.pkl'}: unknown motion format '.pkl'"),
        (["import-motion", str(tmp_path / "none.npz"), "--hand", "mano", "--object", "cube"], f"error: {tmp_path / 'none.npz'}: no such motion file"),
    ]
    (tmp_path / "broken.json").write_text('{"fps": 30,')
    cases.append((["import-motion", str(tmp_path / "broken.json"), "--hand", "mano", "--object", "cube"], f"error: {tmp_path / 'broken.json'}: invalid JSON"))
    imported = load_hand_spec("allegro")
    assert imported.mano_keypoint_map  # a hand without a map (an imported one) needs --keypoint-map:
    kmap = tmp_path / "bad_map.json"
    kmap.write_text(json.dumps({"index_tip": "no_such_keypoint"}))
    cases.append((["import-motion", files["60"], "--hand", "allegro", "--object", "cube", "--keypoint-map", str(kmap)],
                  f"error: {kmap}: keypoint map: 'no_such_keypoint' (for 'index_tip') is not a keypoint of hand 'allegro'"))
    for argv, start in cases:
        assert main([*argv, "--out", str(tmp_path / "out")]) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(start), (argv, err)
    assert not os.path.exists(tmp_path / "out")
    with pytest.raises(ValueError, match="has no MANO keypoint map .* pass --keypoint-map"):
        RT.keypoint_pairs(dataclasses.replace(imported, mano_keypoint_map=None), load_hand_spec("mano"))
