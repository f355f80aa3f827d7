"""HOP meta-skills, compositions, rest poses and the ``synth``/``stats``/``export-usd`` CLI (CPU).

The grasps here are built by construction (a palm against a cylinder's side, each finger flexed until its
tip touches), so the tests do not depend on grasp synthesis.
"""

from __future__ import annotations

import dataclasses
import math
import os
import warnings

import numpy as np
import pytest
import trimesh

from hot_warp import rotations as R
from hot_warp.assets.hand_spec import forward_kinematics, keypoint_positions
from hot_warp.assets.library import load_hand_spec
from hot_warp.hop import skills as S
from hot_warp.hop.compose import CompositionError, compose, generate_clips, parse_composition
from hot_warp.hop.grasp_set import GraspSet
from hot_warp.hop.rest_poses import SOLVER_CAPACITY, RestPoses, cluster_orientations, find_rest_poses, solver_capacity

RADIUS, HEIGHT = 0.035, 0.22
SEEDS = range(6)


# ---- fixtures ----------------------------------------------------------------------------------------------
def standin_cylinder(name="standin_bottle") -> S.ObjectModel:
    mesh = trimesh.creation.cylinder(radius=RADIUS, height=HEIGHT, sections=32)
    meta = {"rotation_axis": [0, 0, 1], "rotation_region": {"type": "cylinder", "center": [0, 0, 0], "radius": RADIUS, "half_length": 0.08}, "mass": 0.3}
    return S.ObjectModel.from_meta(name, mesh, [mesh], meta)


def wrap_grasps(spec, obj: S.ObjectModel, count: int, seed: int = 0, radius: float = RADIUS) -> GraspSet:
    """Side grasps of a z-axis cylinder: palm facing the axis, thumb up or down, each finger's three flexion
    joints bent together until its tip touches the surface."""
    rng = np.random.default_rng(seed)
    hg = S.hand_geometry(spec)
    names = [d.name for d in spec.finger_dofs]
    poses = []
    for i in range(count):
        phi, zc, up = rng.uniform(-np.pi, np.pi), rng.uniform(-0.05, 0.05), 1.0 if i % 2 == 0 else -1.0
        n = np.array([np.cos(phi), np.sin(phi), 0.0])
        y = np.array([0.0, 0.0, up])
        rot = np.stack([np.cross(y, n), y, n], axis=1)
        q = R.quat_from_matrix(rot)
        p = np.array([0.0, 0.0, zc]) + n * (radius + 0.016) - rot @ np.array([0.048, -0.003, 0.0])
        fq = np.zeros(len(names))
        for f in ("index", "middle", "ring", "pinky", "thumb"):
            cols = [names.index(f"{f}{level}_flex") for level in (1, 2, 3)]
            lo = np.maximum([spec.finger_dofs[c].lower for c in cols], 0.0)
            hi = np.array([spec.finger_dofs[c].upper for c in cols])
            ts = np.linspace(0.0, 0.9, 40)
            batch = np.repeat(fq[None], len(ts), 0)
            batch[:, cols] = lo + ts[:, None] * (hi - lo)
            bp, br = hg.bodies(np.broadcast_to(p, (len(ts), 3)), np.broadcast_to(q, (len(ts), 4)), batch)
            touch = hg.contacts(bp, br, obj, np.zeros((len(ts), 3)), np.tile([0.0, 0.0, 0.0, 1.0], (len(ts), 1)), 0.0)[:, hg.fingertips.index(f"{f}3")]
            k = int(np.flatnonzero(touch)[0]) if touch.any() else len(ts) - 1
            fq[cols] = batch[k, cols]
        poses.append((p, q, fq))
    wp, wq, fq = (np.array([x[j] for x in poses]) for j in range(3))
    kp = hg.keypoints_of(wp, wq, fq)
    tips = kp[:, [hg.keypoint_names.index(t) for t in ("index_tip", "middle_tip", "ring_tip", "thumb_tip")]]
    _, idx = obj._tree.query(tips.reshape(-1, 3))
    zeros = np.zeros(count)
    return GraspSet(
        hand=spec.name, object=obj.name, dof_names=names, wrist_pos=wp, wrist_quat=wq, finger_q=fq, hand_keypoints=kp,
        contact_points=obj.surface_points[idx].reshape(count, 4, 3), contact_normals=-obj.surface_normals[idx].reshape(count, 4, 3),
        fc_residual=zeros, max_penetration=zeros, contact_distance=zeros, held=np.ones(count, dtype=bool),
    )


def cylinder_rest_poses() -> RestPoses:
    """Upright (z = h/2) and lying on the side (z = r)."""
    return RestPoses(pos=[[0, 0, HEIGHT / 2], [0, 0, RADIUS]], quat=[[0, 0, 0, 1], [math.sqrt(0.5), 0, 0, math.sqrt(0.5)]], frequency=[0.4, 0.6])


@pytest.fixture(scope="module")
def world():
    spec = load_hand_spec("mano")
    obj = standin_cylinder()
    return spec, wrap_grasps(spec, obj, 24), cylinder_rest_poses(), obj, S.SkillConfig()


def run(world, skill, seed, **kw):
    spec, grasps, rest, obj, cfg = world
    return S.SKILLS[skill](np.random.default_rng(seed), spec, grasps, rest, obj, cfg, **kw)


def relative_wrist(clip):
    """Wrist pose in the object frame per frame (float64)."""
    p, q = R.pose_inv(clip["obj_pos"].astype(np.float64), clip["obj_quat"].astype(np.float64))
    return R.pose_mul(p, q, clip["wrist_pos"].astype(np.float64), clip["wrist_quat"].astype(np.float64))


def assert_held(clip, keys):
    """Each of ``keys`` stays at its first frame's value throughout the clip."""
    for k in keys:
        np.testing.assert_array_equal(clip[k], np.broadcast_to(clip[k][0], clip[k].shape))


def grasp_chain(clip) -> list:
    """The clip's grasp ids, checked to be at least two and distinct."""
    ids = clip["meta"]["grasps"]
    assert len(ids) == len(set(ids)) >= 2
    return ids


FRAME_KEYS = ("wrist_pos", "wrist_quat", "finger_q", "hand_keypoints", "obj_pos", "obj_quat", "contact")


# ---- kinematics and geometry ------------------------------------------------------------------------------
def test_fast_kinematics_match_hand_spec(world):
    spec = world[0]
    hg = S.hand_geometry(spec)
    rng = np.random.default_rng(0)
    wp, wq = rng.normal(size=(5, 3)), R.random_quat(rng, 5)
    fq = rng.uniform(hg.q_lower, hg.q_upper, size=(5, len(hg.q_lower)))
    ref_p, ref_q = forward_kinematics(spec, wp, wq, fq)
    p, r = hg.bodies(wp, wq, fq)
    np.testing.assert_allclose(p, ref_p, atol=1e-12)
    np.testing.assert_allclose(r, R.quat_to_matrix(ref_q), atol=1e-12)
    np.testing.assert_allclose(hg.keypoints(p, r), keypoint_positions(spec, wp, wq, fq), atol=1e-12)


def test_signed_distance_of_cylinder(world):
    obj = world[3]
    pts = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.0, 0.2], [0.03, 0.0, 0.0]])
    sd = obj.signed_distance(pts)
    assert sd[0] == pytest.approx(-RADIUS * math.cos(math.pi / 32), abs=1e-6)  # inside, exact
    assert sd[1] == pytest.approx(0.1 - RADIUS, abs=3e-3)
    assert sd[2] == pytest.approx(0.2 - HEIGHT / 2, abs=3e-3)
    assert sd[3] < 0.0


# ---- the skills' defining properties ------------------------------------------------------------------------
@pytest.mark.parametrize("skill", sorted(S.SKILLS))
def test_no_hand_keypoint_below_ground(world, skill):
    cfg = world[4]
    for seed in SEEDS:
        clip = run(world, skill, seed)
        assert clip["hand_keypoints"][..., 2].min() >= cfg.ground_margin - 1e-6
        assert clip["wrist_quat"].dtype == np.float32 and clip["contact"].dtype == bool
        np.testing.assert_allclose(np.linalg.norm(clip["wrist_quat"], axis=-1), 1.0, atol=1e-5)
        np.testing.assert_allclose(np.linalg.norm(clip["obj_quat"], axis=-1), 1.0, atol=1e-5)


@pytest.mark.parametrize("skill", sorted(S.SKILLS))
def test_same_seed_same_clip(world, skill):
    a, b = run(world, skill, 3), run(world, skill, 3)
    for k in FRAME_KEYS:
        np.testing.assert_array_equal(a[k], b[k])
    assert a["meta"] == b["meta"]


def test_place_is_grasp_reversed(world):
    for seed in SEEDS:
        g, p = run(world, "grasp", seed), run(world, "place", seed)
        for k in FRAME_KEYS:
            np.testing.assert_array_equal(p[k], g[k][::-1])
        assert p["skill"] == "place"


def test_paper_throw_is_catch_reversed(world):
    spec, grasps, rest, obj, cfg = world
    paper = (spec, grasps, rest, obj, dataclasses.replace(cfg, throw_windup_frames=0, throw_follow=False))
    for seed in SEEDS:
        c, t = run(paper, "catch", seed), run(paper, "throw", seed)
        for k in FRAME_KEYS:
            np.testing.assert_array_equal(t[k], c[k][::-1])


def test_free_rotation_keeps_angular_momentum_and_energy():
    """A torque-free body's world angular momentum and kinetic energy stay constant (finite differences of the
    returned orientations, both time directions); on a principal axis, or without an inertia, ω is constant."""
    inertia = np.diag([1.0e-3, 2.0e-3, 3.5e-3])
    q0 = R.quat_from_rotvec(np.array([0.3, -0.2, 0.5]))
    w0 = np.array([2.0, -3.0, 1.0])
    dt = 1.0 / 1200.0
    s = np.arange(-400, 401) * dt
    q = S.free_rotation(q0, w0, inertia, s)
    np.testing.assert_allclose(q[400], q0, atol=1e-12)
    rel = R.quat_mul(q[2:], R.quat_conj(q[:-2]))
    w = R.quat_to_rotvec(rel) / (2 * dt)
    rot = R.quat_to_matrix(q[1:-1])
    world_inertia = rot @ inertia @ np.swapaxes(rot, -1, -2)
    momentum = np.einsum("nij,nj->ni", world_inertia, w)
    energy = 0.5 * np.einsum("ni,ni->n", w, momentum)
    l0 = R.quat_to_matrix(q0) @ inertia @ R.quat_to_matrix(q0).T @ w0
    np.testing.assert_allclose(momentum, np.broadcast_to(l0, momentum.shape), rtol=0, atol=2e-5 * np.linalg.norm(l0))
    np.testing.assert_allclose(energy, 0.5 * w0 @ l0, rtol=1e-4)
    assert np.abs(w - w0).max() > 0.5  # an axis off the principal ones turns: not a constant spin
    axis = R.quat_to_matrix(q0) @ np.array([0.0, 0.0, 2.5])  # the body's z, a principal axis
    for inert in (inertia, None):
        np.testing.assert_allclose(S.free_rotation(q0, axis, inert, s), R.quat_mul(R.quat_from_rotvec(axis * s[:, None]), q0), atol=1e-9)


def test_catch_of_a_body_with_inertia_is_the_paper_throw_reversed(world):
    """With the object's inertia the flight's spin is free of torque, and a Throw is still a Catch played backwards."""
    spec, grasps, rest, obj, cfg = world
    heavy = dataclasses.replace(obj, inertia=np.diag([2.0e-3, 2.0e-3, 0.5e-3]))
    paper = (spec, grasps, rest, heavy, dataclasses.replace(cfg, throw_windup_frames=0, throw_follow=False))
    turned = 0
    for seed in SEEDS[:3]:
        c, t = run(paper, "catch", seed), run(paper, "throw", seed)
        for k in FRAME_KEYS:
            np.testing.assert_array_equal(t[k], c[k][::-1])
        const = run((spec, grasps, rest, obj, cfg), "catch", seed)  # the same draws, no inertia: a constant spin
        np.testing.assert_array_equal(c["obj_quat"][-1], const["obj_quat"][-1])  # the same catch pose
        turned += not np.allclose(c["obj_quat"], const["obj_quat"], atol=1e-3)
    assert turned > 0


def test_throw_winds_up_from_rest_releases_on_a_parabola_and_stops(world):
    spec, grasps, rest, obj, cfg = world
    dt = 1.0 / 60.0
    w = cfg.throw_windup_frames
    gz = np.array([0.0, 0.0, -S.GRAVITY])
    for seed in SEEDS:
        t = run(world, "throw", seed)
        assert t["meta"]["release_frame"] == w
        com = t["obj_pos"].astype(np.float64) + R.quat_rotate(t["obj_quat"].astype(np.float64), obj.com)
        v0 = np.asarray(t["meta"]["release_velocity"])
        assert cfg.throw_flight_time[0] - 1e-9 <= t["meta"]["flight_time"] <= cfg.throw_flight_time[1] + 1.0 / 60.0
        assert cfg.throw_speed[0] - 1e-9 <= np.linalg.norm(v0[:2]) <= cfg.throw_speed[1] + 1e-9
        # after the release: a parabola under g leaving at the release velocity
        np.testing.assert_allclose(np.diff(com[w:], 2, axis=0), np.broadcast_to(gz * dt * dt, (len(com) - w - 2, 3)), atol=1e-5)
        np.testing.assert_allclose(com[w + 1] - com[w], v0 * dt + 0.5 * gz * dt * dt, atol=1e-5)
        # the wind-up: uniform acceleration from rest to v0 (displacements 1 : 3 : 5 ...)
        a = v0 / (w * dt)
        np.testing.assert_allclose(np.diff(com[: w + 1], 2, axis=0), np.broadcast_to(a * dt * dt, (w - 1, 3)), atol=1e-5)
        np.testing.assert_allclose(com[1] - com[0], 0.5 * a * dt * dt, atol=1e-5)
        g = S.GraspPose.from_set(grasps, t["meta"]["grasps"][0])
        n = len(com) - w
        close = max(2, int(round(cfg.catch_close_fraction * n)))
        k_open = w + close - 1
        rel_p, _ = relative_wrist(t)
        np.testing.assert_allclose(rel_p[: k_open + 1], np.broadcast_to(g.pos, (k_open + 1, 3)), atol=1e-5)  # the hand follows
        np.testing.assert_allclose(t["finger_q"][: w + 1], np.broadcast_to(g.q, (w + 1, len(g.q))), atol=1e-6)  # closed at the release
        assert np.abs(t["finger_q"][k_open:]).max() < 1e-6  # open once the hand stops following
        # the wrist slows down over throw_stop_frames instead of stopping at once, and ends at rest
        wv = np.diff(t["wrist_pos"].astype(np.float64), axis=0) / dt
        stop = np.linalg.norm(np.diff(wv[k_open - 1:], axis=0), axis=1) / dt
        assert stop.max() < np.linalg.norm(wv[k_open - 1]) / (cfg.throw_stop_frames * dt) * 1.5 + S.GRAVITY
        if len(wv) > k_open + cfg.throw_stop_frames:
            assert np.linalg.norm(wv[-1]) < 1e-3
        assert np.all(t["hand_keypoints"][..., 2] >= cfg.ground_margin - 1e-6)
        assert t["start_grasp"].index == g.index and t["end_grasp"] is None


def test_throw_rejects_a_negative_windup(world):
    spec, grasps, rest, obj, cfg = world
    bad = (spec, grasps, rest, obj, dataclasses.replace(cfg, throw_windup_frames=-1))
    with pytest.raises(ValueError, match="throw_windup_frames"):
        run(bad, "throw", 0)


def test_throw_starts_at_the_given_pose_at_rest(world):
    spec, grasps, rest, obj, cfg = world
    g = S.GraspPose.from_set(grasps, 3)
    p, q = np.array([0.3, -0.1, 0.35]), R.quat_normalize(np.array([0.2, -0.1, 0.3, 0.9]))
    t = run(world, "throw", 1, grasp=g, obj_pose=(p, q))
    np.testing.assert_allclose(t["obj_pos"][0], p, atol=1e-6)
    assert R.quat_angle(t["obj_quat"][0], q) < 1e-3
    wp, wq = g.wrist_in_world(p, q)
    np.testing.assert_allclose(t["wrist_pos"][0], wp, atol=1e-5)
    np.testing.assert_allclose(t["finger_q"][0], g.q, atol=1e-6)


def test_grasp_approaches_in_the_cone_and_ends_at_the_grasp(world):
    spec, grasps, _, obj, cfg = world
    hg = S.hand_geometry(spec)
    for seed in SEEDS:
        clip = run(world, "grasp", seed)
        g = S.GraspPose.from_set(grasps, clip["meta"]["grasps"][0])
        lift = cfg.grasp_lift_frames + cfg.grasp_lift_hold_frames
        e = len(clip["obj_pos"]) - lift - 1  # the last frame on the ground
        np.testing.assert_array_equal(clip["obj_pos"][: e + 1], np.broadcast_to(clip["obj_pos"][0], (e + 1, 3)))  # object static
        np.testing.assert_array_equal(clip["obj_quat"], np.broadcast_to(clip["obj_quat"][0], clip["obj_quat"].shape))
        assert np.all(clip["finger_q"][0] == 0.0)  # open at the start
        np.testing.assert_allclose(clip["finger_q"][e:], np.broadcast_to(g.q, (lift + 1, len(g.q))), atol=1e-6)
        rel_p, rel_q = relative_wrist(clip)
        np.testing.assert_allclose(rel_p[e:], np.broadcast_to(g.pos, (lift + 1, 3)), atol=1e-5)  # held through the lift
        assert R.quat_angle(rel_q[-1], g.quat) < 1e-4
        np.testing.assert_array_equal(clip["wrist_quat"], np.broadcast_to(clip["wrist_quat"][-1], clip["wrist_quat"].shape))
        h = clip["meta"]["lift"]
        assert cfg.grasp_lift[0] <= h <= cfg.grasp_lift[1]
        np.testing.assert_allclose(clip["obj_pos"][-1] - clip["obj_pos"][e], [0.0, 0.0, h], atol=1e-5)  # straight up
        assert np.all(np.diff(clip["obj_pos"][e:, 2]) >= -1e-7)
        end_kp = hg.keypoints_of(clip["wrist_pos"][e], clip["wrist_quat"][e], clip["finger_q"][e])
        v = end_kp[hg.index1] - (clip["obj_pos"][e] + R.quat_rotate(clip["obj_quat"][e], obj.center))
        u = clip["wrist_pos"][0] - clip["wrist_pos"][e]
        angle = math.acos(np.dot(u, v) / np.linalg.norm(u) / np.linalg.norm(v))
        assert angle <= cfg.approach_cone + 1e-4
        assert cfg.approach_distance[0] - 1e-5 <= np.linalg.norm(u) <= cfg.approach_distance[1] + 1e-5
        assert clip["contact"][-1].any() and not clip["contact"][0].any()


def test_place_releases_the_squeeze_before_the_fingers_open(world):
    """A Grasp takes its squeeze (PD target beyond the grasp's angles) on only once the fingers have closed, over
    ``squeeze_ramp_frames`` = k frames, as the Grasp that a Place reverses does (``place_squeeze_ramp_frames`` = k), so
    that the Place releases it before any finger opens, its kinematics still the Grasp's reversed; with
    ``squeeze_ramp_frames`` = 0 the squeeze grows with the closing (HOP <= 0.3.2), on the same kinematics."""
    spec, grasps, rest, obj, cfg = world
    squeezed = dataclasses.replace(grasps, finger_target=grasps.finger_q + 0.05)
    k = cfg.place_squeeze_ramp_frames
    assert cfg.squeeze_ramp_frames == k > 0
    ramped = cfg
    for seed in SEEDS:
        clip = S.grasp(np.random.default_rng(seed), spec, squeezed, rest, obj, ramped)
        g = S.GraspPose.from_set(squeezed, clip["meta"]["grasps"][0])
        j = int(np.argmax(np.abs(g.q)))
        q, tgt = clip["finger_q"].astype(np.float64), clip["finger_target"].astype(np.float64)
        closed = np.all(np.abs(q - g.q) < 1e-6, axis=1)
        first_closed = int(np.argmax(closed))
        assert closed[first_closed:].all() and first_closed > 0
        np.testing.assert_allclose(tgt[:first_closed + 1], q[:first_closed + 1], atol=1e-6)  # no squeeze while closing
        np.testing.assert_allclose(tgt[first_closed + k:], np.broadcast_to(g.target, tgt[first_closed + k:].shape), atol=1e-6)
        squeeze = (tgt - q)[:, j]
        assert np.all(np.diff(squeeze) >= -1e-7) and squeeze[first_closed + k // 2] > 0.0
        place = S.place(np.random.default_rng(seed), spec, squeezed, rest, obj, cfg)
        for key in FRAME_KEYS + ("finger_target",):
            np.testing.assert_array_equal(place[key], clip[key][::-1])
        pq, pt = place["finger_q"].astype(np.float64), place["finger_target"].astype(np.float64)
        opening = np.flatnonzero(np.any(np.abs(pq - g.q) > 1e-6, axis=1))[0]
        np.testing.assert_allclose(pt[opening - 1], pq[opening - 1], atol=1e-6)  # released before the first finger moves
        plain = S.grasp(np.random.default_rng(seed), spec, squeezed, rest, obj, dataclasses.replace(cfg, squeeze_ramp_frames=0))
        for key in FRAME_KEYS:
            np.testing.assert_array_equal(plain[key], clip[key])
        ef = plain["finger_q"][:, j] / g.q[j]
        np.testing.assert_allclose(plain["finger_target"], ef[:, None] * g.target[None], atol=1e-5)
    with pytest.raises(ValueError, match="hold_frames"):
        S.place(np.random.default_rng(0), spec, squeezed, rest, obj, dataclasses.replace(cfg, finger_settle_frames=6))


def test_move_keeps_relative_pose(world):
    for seed in SEEDS:
        clip = run(world, "move", seed)
        rel_p, rel_q = relative_wrist(clip)
        assert np.abs(rel_p - rel_p[0]).max() < 1e-5
        assert R.quat_angle(rel_q, rel_q[0]).max() < 1e-4
        assert np.all(clip["finger_q"] == clip["finger_q"][0])
        assert np.linalg.norm(clip["obj_pos"][-1] - clip["obj_pos"][0]) > 0.0


def test_move_chains_from_given_poses(world):
    spec, grasps, rest, obj, cfg = world
    g = S.GraspPose.from_set(grasps, 0)
    rng = np.random.default_rng(0)
    op, oq, _, _, _ = S.sample_valid_ground_pose(rng, spec, g, rest, cfg)
    clip = run(world, "move", 1, grasp=g, start_pose=(op, oq), start_on_ground=True)
    np.testing.assert_allclose(clip["obj_pos"][0], op, atol=1e-6)
    assert R.quat_angle(clip["obj_quat"][0], oq) < 1e-4
    assert clip["obj_pos"][:, 2].max() > op[2]  # lifted off the ground


def test_catch_object_follows_a_parabola(world):
    obj = world[3]
    dt = 1.0 / 60.0
    for seed in SEEDS:
        clip = run(world, "catch", seed)
        h = world[4].catch_hold_frames
        com = clip["obj_pos"].astype(np.float64) + R.quat_rotate(clip["obj_quat"].astype(np.float64), obj.com)
        np.testing.assert_array_equal(com[-h - 1 :], np.broadcast_to(com[-1], (h + 1, 3)))  # held still after the catch
        com = com[: len(com) - h]
        acc = np.diff(com, 2, axis=0)
        np.testing.assert_allclose(acc[:, 2], -S.GRAVITY * dt * dt, atol=1e-5)
        np.testing.assert_allclose(acc[:, :2], 0.0, atol=1e-5)
        np.testing.assert_array_equal(clip["wrist_pos"], np.broadcast_to(clip["wrist_pos"][0], clip["wrist_pos"].shape))  # hand waits
        assert np.all(clip["finger_q"][0] == 0.0) and np.abs(clip["finger_q"][-1]).max() > 0.1
        rel_p, _ = relative_wrist(clip)
        g = world[1].wrist_pos[clip["meta"]["grasps"][0]]
        np.testing.assert_allclose(rel_p[-1], g, atol=1e-5)  # caught in the grasp


def test_catch_squeezes_only_after_the_catch(world):
    """catch_squeeze_ramp_frames k: the finger targets are the closing fingers themselves up to the catch frame (no
    squeeze meets the arriving object), take the squeeze on over the next k frames and hold the grasp's target after;
    the same flight as k = 0, whose targets are the squeezed grasp scaled by the closing (HOP <= 0.3.2)."""
    spec, grasps, rest, obj, cfg = world
    k, h = cfg.catch_squeeze_ramp_frames, cfg.catch_hold_frames
    assert 0 < k <= h
    # the stand-in grasps with a squeeze: each finger's flexion targets 0.2 rad past its angles
    flex = np.array([d.name.endswith("_flex") for d in spec.finger_dofs])
    grasps = dataclasses.replace(grasps, finger_target=grasps.finger_q + 0.2 * flex)
    world = (spec, grasps, rest, obj, cfg)
    old_world = (spec, grasps, rest, obj, dataclasses.replace(cfg, catch_squeeze_ramp_frames=0))
    squeezed = 0
    for seed in SEEDS:
        clip, old = run(world, "catch", seed), run(old_world, "catch", seed)
        for key in FRAME_KEYS:
            if key != "finger_target":
                np.testing.assert_array_equal(clip[key], old[key])  # only the targets change
        ft, fq = clip["finger_target"].astype(np.float64), clip["finger_q"].astype(np.float64)
        catch = len(fq) - h - 1
        np.testing.assert_allclose(ft[: catch + 1], fq[: catch + 1], atol=1e-6)
        target = old["finger_target"][-1].astype(np.float64)
        np.testing.assert_allclose(ft[catch + k :], np.broadcast_to(target, ft[catch + k :].shape), atol=1e-6)
        ramp = S.min_jerk((np.arange(len(fq)) - catch) / k)
        np.testing.assert_allclose(ft, fq + (target - fq[-1]) * ramp[:, None], atol=1e-6)
        squeezed += np.abs(target - fq[-1]).max() > 0.05
        ef = np.abs(old["finger_q"]).sum(axis=1) / np.abs(old["finger_q"][-1]).sum()
        np.testing.assert_allclose(old["finger_target"], target * ef[:, None], atol=1e-5)  # the old rule
    assert squeezed  # some grasp squeezes: the ramp is seen
    with pytest.raises(ValueError, match="catch_squeeze_ramp_frames"):
        run((spec, grasps, rest, obj, dataclasses.replace(cfg, catch_squeeze_ramp_frames=h + 1)), "catch", 0)


def test_rotate_keeps_the_wrist_fixed_and_turns_about_the_axis(world):
    spec, grasps, _, obj, cfg = world
    eligible = set(S.rotation_eligible(grasps, obj, cfg).tolist())
    assert eligible
    for seed in SEEDS:
        clip = run(world, "rotate", seed)
        assert_held(clip, ("wrist_pos", "wrist_quat", "finger_q"))
        assert clip["meta"]["grasps"][0] in eligible
        axis_world = R.quat_rotate(clip["obj_quat"].astype(np.float64), obj.rotation_axis[1])
        np.testing.assert_allclose(axis_world, np.broadcast_to(axis_world[0], axis_world.shape), atol=1e-5)
        counts = clip["meta"]["keyframe_frames"]
        assert sum(counts) == len(clip["wrist_pos"]) and len(counts) >= cfg.rotate_keyframes[0]
        starts = np.cumsum([0] + counts[:-1])
        for s, n, a0, a1 in zip(starts, counts, [0.0] + clip["meta"]["angles"][:-1], clip["meta"]["angles"], strict=True):
            np.testing.assert_array_equal(clip["obj_quat"][s : s + n], np.broadcast_to(clip["obj_quat"][s], (n, 4)))  # replicated keyframe
            if s:
                lo, hi = cfg.rotate_frames
                assert n == int(np.clip(round(cfg.rotate_frames_per_rad * abs(a1 - a0)), lo, hi))


def test_rotate_ramp_moves_the_angle_linearly_to_each_keyframe(world):
    """rotate_ramp: same seed, same keyframes and frame counts as the held clip; within keyframe i the object's turn
    about its axis steps by (θ_i - θ_{i-1}) / N_i per frame and ends on θ_i, where the held clip already is."""
    import dataclasses

    spec, grasps, rest, obj, cfg = world
    ramp_cfg = dataclasses.replace(cfg, rotate_ramp=True)
    for seed in SEEDS:
        held = run(world, "rotate", seed)
        ramp = S.SKILLS["rotate"](np.random.default_rng(seed), spec, grasps, rest, obj, ramp_cfg)
        assert ramp["meta"]["angles"] == held["meta"]["angles"] and ramp["meta"]["keyframe_frames"] == held["meta"]["keyframe_frames"]
        for k in ("wrist_pos", "wrist_quat", "finger_q"):
            np.testing.assert_array_equal(ramp[k], held[k])
        q0 = ramp["obj_quat"][0].astype(np.float64)
        r = R.quat_mul(R.quat_conj(np.broadcast_to(q0, ramp["obj_quat"].shape)), ramp["obj_quat"].astype(np.float64))
        axis = obj.rotation_axis[1] / np.linalg.norm(obj.rotation_axis[1])
        theta = np.unwrap(2.0 * np.arctan2(r[:, :3] @ axis, r[:, 3]))  # the turn about the axis (object frame)
        counts = ramp["meta"]["keyframe_frames"]
        angles = ramp["meta"]["angles"]
        ends = np.cumsum(counts) - 1
        np.testing.assert_allclose(theta[: counts[0]], 0.0, atol=1e-5)
        for i in range(1, len(counts)):
            seg = theta[ends[i - 1] : ends[i] + 1]
            np.testing.assert_allclose(np.diff(seg), (angles[i] - angles[i - 1]) / counts[i], atol=1e-4)
            assert R.quat_angle(ramp["obj_quat"][ends[i]], held["obj_quat"][ends[i]]) < 1e-3
        assert np.abs(np.diff(theta)).max() < np.abs(np.diff(angles)).max()  # no jump of a whole keyframe


def test_general_rotate_keeps_the_wrist_fixed(world):
    cfg = world[4]
    for seed in SEEDS:
        clip = run(world, "general_rotate", seed)
        assert_held(clip, ("wrist_pos", "wrist_quat"))
        ids = grasp_chain(clip)
        assert len(clip["wrist_pos"]) == cfg.chain_frames * len(ids)


def test_regrasp_keeps_the_object_fixed(world):
    spec, grasps, _, _, cfg = world
    for seed in SEEDS:
        clip = run(world, "regrasp", seed)
        assert_held(clip, ("obj_pos", "obj_quat"))
        ids = grasp_chain(clip)
        rel_p, _ = relative_wrist(clip)
        for j, gi in enumerate(ids):  # keyframe j is grasp ids[j], replicated chain_frames times
            np.testing.assert_allclose(rel_p[j * cfg.chain_frames : (j + 1) * cfg.chain_frames], np.broadcast_to(grasps.wrist_pos[gi], (cfg.chain_frames, 3)), atol=1e-5)
        # the chain is nearest-first: the second grasp is the closest one to the first
        feats = np.asarray(grasps.hand_keypoints, dtype=np.float64)
        d = np.linalg.norm(feats - feats[ids[0]], axis=-1).mean(axis=-1)
        d[ids[0]] = np.inf
        assert ids[1] == int(np.argmin(d))
        steps = [np.linalg.norm(feats[a] - feats[b], axis=-1).mean() for a, b in zip(ids[:-1], ids[1:], strict=True)]
        assert max(steps) <= cfg.regrasp_max_distance


def test_regrasp_refuses_a_grasp_set_too_sparse_for_its_jumps(world):
    """No two grasps within ``regrasp_max_distance``: a one-line rejection naming the set's spacing, not a clip whose
    jumps drop the object."""
    spec, grasps, rest, obj, cfg = world
    sparse = dataclasses.replace(cfg, regrasp_max_distance=1e-4, max_tries=3)
    with pytest.raises(S.SkillRejected, match=r"median nearest-neighbour distance is \d+\.\d cm, regrasp_max_distance 0\.01 cm"):
        S.SKILLS["regrasp"](np.random.default_rng(0), spec, grasps, rest, obj, sparse)


def test_free_move_has_no_contacts(world):
    spec, _, _, obj, cfg = world
    hg = S.hand_geometry(spec)
    for seed in SEEDS:
        clip = run(world, "freemove", seed)
        assert not clip["contact"].any()
        bp, br = hg.bodies(clip["wrist_pos"], clip["wrist_quat"], clip["finger_q"])
        assert hg.clearance(bp, br, obj, clip["obj_pos"], clip["obj_quat"]).min() >= cfg.freemove_clearance - 1e-6
        assert np.all(clip["finger_q"] >= hg.q_lower - 1e-6) and np.all(clip["finger_q"] <= hg.q_upper + 1e-6)


def test_rotate_without_eligible_grasps_is_rejected(world):
    spec, grasps, rest, obj, cfg = world
    far = S.ObjectModel.from_meta("far", obj.visual, obj.colliders, {"rotation_axis": [0, 0, 1], "rotation_region": {"type": "sphere", "center": [1, 1, 1], "radius": 0.01}})
    with pytest.raises(S.SkillRejected, match="rotation region"):
        S.rotate(np.random.default_rng(0), spec, grasps, rest, far, cfg)


# ---- compositions ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("composition", ["grasp-move-place", "grasp-move-rotate-place", "catch-rotate-move", "freemove-grasp-move-place-freemove", "regrasp-throw"])
def test_composition_is_continuous(world, composition):
    spec, grasps, rest, obj, cfg = world
    clip = compose(np.random.default_rng(0), spec, grasps, rest, obj, cfg, composition)
    segs = clip["meta"]["segments"]
    assert clip["meta"]["composition"] == composition
    assert [s["skill"] for s in segs if not s["meta"].get("implicit")] == composition.split("-")
    assert sum(s["len"] for s in segs) - (len(segs) - 1) == len(clip["wrist_pos"])
    for s in segs[1:]:  # each segment starts where the previous ended: no jump at the boundary frame
        b = s["start"]
        assert np.abs(clip["obj_pos"][b + 1] - clip["obj_pos"][b]).max() < 0.1
        assert np.abs(clip["wrist_pos"][b + 1] - clip["wrist_pos"][b]).max() < 0.1
    assert clip["hand_keypoints"][..., 2].min() >= cfg.ground_margin - 1e-6


def test_grasp_move_place_carries_one_grasp(world):
    spec, grasps, rest, obj, cfg = world
    clip = compose(np.random.default_rng(1), spec, grasps, rest, obj, cfg, "grasp-move-place")
    assert len(clip["meta"]["grasps"]) == 1
    seg = clip["meta"]["segments"]
    held = slice(seg[1]["start"], seg[2]["start"] + 1)
    rel_p, _ = relative_wrist({k: v[held] for k, v in clip.items() if isinstance(v, np.ndarray)})
    assert np.abs(rel_p - rel_p[0]).max() < 1e-5
    assert clip["obj_pos"][0, 2] == pytest.approx(rest.pos[0, 2], abs=1e-6) or clip["obj_pos"][0, 2] == pytest.approx(rest.pos[1, 2], abs=1e-6)


@pytest.mark.parametrize("bad", ["grasp-catch", "place-grasp", "move-freemove", "grasp-throw-move", "spin", "grasp--move"])
def test_bad_compositions_are_rejected(bad):
    with pytest.raises(CompositionError):
        parse_composition(bad)


def test_the_grammar_reads_the_skill_records(monkeypatch):
    """HOLD_IN / HOLD_OUT and every transition rule come from ``SKILL_TABLE``: a changed record changes the grammar."""
    import hot_warp.hop.compose as C

    assert C.HOLD_IN == {n for n, r in S.SKILL_TABLE.items() if r.holds_in}
    assert C.HOLD_OUT == {n for n, r in S.SKILL_TABLE.items() if r.holds_out}
    assert S.SKILLS == {n: r.generator for n, r in S.SKILL_TABLE.items()}
    with pytest.raises(CompositionError, match="'catch' must come first"):
        parse_composition("grasp-place-catch")
    monkeypatch.setattr(C, "SKILL_TABLE", dict(S.SKILL_TABLE, catch=dataclasses.replace(S.SKILL_TABLE["catch"], follows=("place",))))
    assert parse_composition("grasp-place-catch-throw") == ["grasp", "place", "catch", "throw"]
    with pytest.raises(CompositionError, match="'catch' must come first or after 'place', not after 'move'"):
        parse_composition("grasp-move-catch")


def test_generate_clips_is_deterministic_across_workers(world):
    spec, grasps, rest, obj, cfg = world
    kw = dict(seed=5, skills=("grasp", "catch", "regrasp"), compositions=("grasp-move-place",), cfg=cfg)
    a = generate_clips(spec, grasps, rest, obj, 8, workers=1, **kw)
    b = generate_clips(spec, grasps, rest, obj, 8, workers=2, **kw)
    assert [c["skill"] for c in a] == ["grasp", "catch", "regrasp", "grasp-move-place"] * 2
    for x, y in zip(a, b, strict=True):
        for k in FRAME_KEYS:
            np.testing.assert_array_equal(x[k], y[k])


# ---- rest poses --------------------------------------------------------------------------------------------
def write_cube_usd(path: str, size: float = 0.05, mass: float = 0.1) -> str:
    from pxr import Gf, Usd, UsdGeom, UsdPhysics

    stage = Usd.Stage.CreateNew(path)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    root = UsdGeom.Xform.Define(stage, "/cube")
    stage.SetDefaultPrim(root.GetPrim())
    UsdPhysics.RigidBodyAPI.Apply(root.GetPrim())
    UsdPhysics.MassAPI.Apply(root.GetPrim()).CreateMassAttr(mass)
    box = trimesh.creation.box(extents=[size] * 3)
    for group in ("visual", "collision"):
        m = UsdGeom.Mesh.Define(stage, f"/cube/{group}/mesh")
        m.CreatePointsAttr([Gf.Vec3f(*map(float, p)) for p in box.vertices])
        m.CreateFaceVertexCountsAttr([3] * len(box.faces))
        m.CreateFaceVertexIndicesAttr(box.faces.reshape(-1).tolist())
        if group == "collision":
            UsdPhysics.CollisionAPI.Apply(m.GetPrim())
            UsdPhysics.MeshCollisionAPI.Apply(m.GetPrim()).CreateApproximationAttr("convexHull")
    stage.GetRootLayer().Save()
    return path


def test_cube_rests_on_a_face(tmp_path):
    size = 0.05
    path = write_cube_usd(str(tmp_path / "cube.usda"), size)
    rest = find_rest_poses(path, count=24, seed=0, cache_dir=str(tmp_path))
    assert len(rest) >= 2 and rest.frequency.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(rest.pos[:, 2], size / 2, atol=1.5e-3)
    np.testing.assert_allclose(rest.pos[:, :2], 0.0)
    down = -R.quat_to_matrix(rest.quat)[:, 2, :]  # world -z in the object frame
    assert np.all(np.abs(down).max(axis=1) > 0.995)  # a face normal points down
    assert rest.info["settled"] >= 20
    cached = [f for f in os.listdir(tmp_path) if f.startswith("rest_poses_cube_")]
    assert len(cached) == 1
    again = find_rest_poses(path, count=24, seed=0, cache_dir=str(tmp_path))
    np.testing.assert_array_equal(again.quat, rest.quat)


def test_clustering_is_modulo_yaw():
    rng = np.random.default_rng(0)
    tilt = np.array([math.sin(0.6), 0.0, 0.0, math.cos(0.6)])
    quats = np.array([R.quat_mul(R.yaw_quat(rng.uniform(-np.pi, np.pi)), tilt) for _ in range(10)] + [[0, 0, 0, 1.0]] * 5)
    pos, quat, freq, n = cluster_orientations(quats, np.full(15, 0.02), math.radians(5.0), 0.1)
    assert n == 2 and len(freq) == 2
    np.testing.assert_allclose(freq, [10 / 15, 5 / 15])
    assert R.quat_angle(quat[0], tilt) < 1e-6


def test_drop_contact_capacity_grows_with_the_colliders():
    """Up to 8 collision shapes the drop keeps its capacity (cached drops stay valid); the 28-piece wineglass gets 8
    contacts a piece and constraint rows in the same proportion (64 a world overflowed its narrowphase)."""
    assert solver_capacity(1) == solver_capacity(8) == SOLVER_CAPACITY
    big = solver_capacity(28)
    assert big["nconmax"] == 8 * 28
    assert big["njmax"] * SOLVER_CAPACITY["nconmax"] >= SOLVER_CAPACITY["njmax"] * big["nconmax"]

# ---- CLI end to end ----------------------------------------------------------------------------------------
def test_cli_synth_stats_export(tmp_path, capsys):
    from pxr import Usd

    from hot_warp.hop.__main__ import main
    from hot_warp.hop.clips import ClipDataset

    spec = load_hand_spec("mano")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the stand-in warning while the asset is not installed
        obj = S.ObjectModel.load("bottle")
    wrap_grasps(spec, obj, 16, radius=_side_radius(obj)).save(str(tmp_path / "grasps"))
    out = str(tmp_path / "ds")
    argv = ["synth", "--object", "bottle", "--clips", "24", "--out", out, "--grasps", str(tmp_path / "grasps"), "--rest-drops", "16", "--workers", "1", "--compositions", "grasp-move-place", "--skill-config", "approach_distance=0.1,0.15"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "grasp-move-place" in text and "wrote" in text
    train, test = ClipDataset.load(os.path.join(out, "train")), ClipDataset.load(os.path.join(out, "test"))
    assert len(train) + len(test) == 24 and len(test) >= 1
    assert train.manifest["split"] == "train" and train.manifest["hand"] == "mano"
    assert train.manifest["skill_config"] == {"approach_distance": [0.1, 0.15]}
    assert main(["stats", os.path.join(out, "train")]) == 0
    stats_text = capsys.readouterr().out
    assert f"{len(train)} clips" in stats_text and "freemove" in stats_text
    usd = str(tmp_path / "clip.usda")
    assert main(["export-usd", os.path.join(out, "train"), "--clip", "1", "--out", usd]) == 0
    stage = Usd.Stage.Open(usd)
    n = int(train.clip_len[1])
    assert stage.GetTimeCodesPerSecond() == 60 and stage.GetEndTimeCode() == n - 1
    for path in ("/World/hand/wrist", "/World/hand/index3", "/World/object"):
        assert len(stage.GetPrimAtPath(path).GetAttribute("xformOp:translate").GetTimeSamples()) == n
    assert stage.GetPrimAtPath("/World/object/visual").GetAttribute("points").Get() is not None
    clip = train.clip(1)
    for f in (0, n // 2, n - 1):  # the sampled poses are the clip's
        wrist = stage.GetPrimAtPath("/World/hand/wrist").GetAttribute("xformOp:translate").Get(f)
        np.testing.assert_allclose(np.array(wrist), clip["wrist_pos"][f], atol=1e-6)
        o = stage.GetPrimAtPath("/World/object").GetAttribute("xformOp:orient").Get(f)
        assert R.quat_angle(np.array([*o.GetImaginary(), o.GetReal()]), clip["obj_quat"][f]) < 1e-3


def test_cli_errors_are_one_line(tmp_path, capsys):
    from hot_warp.hop.__main__ import main

    assert main(["synth", "--skills", "grasp,juggle", "--clips", "2", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error: --skills: unknown skill 'juggle'")
    assert main(["synth", "--compositions", "place-grasp", "--out", str(tmp_path / "x")]) == 2
    assert "'grasp' must come first" in capsys.readouterr().err
    assert main(["stats", str(tmp_path / "missing")]) == 2
    assert capsys.readouterr().err.strip() == f"error: {tmp_path / 'missing'}: no such dataset folder"
    assert main(["synth", "--skill-config", "squeeze_frames=3", "--out", str(tmp_path / "x")]) == 2
    assert "'squeeze_frames=3' is not KEY=VALUE with KEY a SkillConfig field" in capsys.readouterr().err
    assert main(["synth", "--skill-config", "squeeze_ramp_frames=six", "--out", str(tmp_path / "x")]) == 2
    assert "--skill-config squeeze_ramp_frames: cannot read 'six'" in capsys.readouterr().err
    assert main(["synth", "--skill-config", "finger_settle_frames=8", "--out", str(tmp_path / "x")]) == 2  # + place ramp 6 > 10
    assert "fit in hold_frames" in capsys.readouterr().err
    assert main(["synth", "--skill-config", "throw_flight_time=0.4,0.2", "--out", str(tmp_path / "x")]) == 2
    assert "throw_flight_time (0.4, 0.2) must be an ordered range" in capsys.readouterr().err
    assert main(["synth", "--skill-config", "throw_windup_frames=-2", "--out", str(tmp_path / "x")]) == 2
    assert "throw_windup_frames (-2) must be >= 0" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["synth", "--clips", "many", "--out", "x"])
    assert e.value.code == 2


def _side_radius(obj: S.ObjectModel) -> float:
    """Radius of the object's body at its centre height (the wrap grasps assume a z-axis cylinder)."""
    v = obj.vertices
    band = np.abs(v[:, 2] - obj.rotation_axis[0][2]) < 0.03
    return float(np.linalg.norm(v[band, :2], axis=1).max()) if band.any() else RADIUS


# ---- an object whose grasps no rest pose admits (the bowl) --------------------------------------------------
def test_synth_takes_the_embedded_grasp_set_unless_asked_for_new_grasps(tmp_path, capsys, monkeypatch):
    """`hop synth` without --grasps reads the shipped hop/data/grasps_<hand>_<object> (saying so) instead of
    synthesising; --new-grasps synthesises (stopped here at the synthesis call: it would take minutes on the CPU)."""
    import glob
    import shutil

    from hot_warp.hop import synth as synth_mod
    from hot_warp.hop.__main__ import main

    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = tmp_path / "d"
    out.mkdir()
    for npz in glob.glob(os.path.join(repo, "bench", "gpu", "rest_poses_bottle_*.npz")):  # no drop to simulate
        shutil.copy(npz, out)
    assert main(["synth", "--object", "bottle", "--skills", "move", "--clips", "2", "--out", str(out), "--workers", "1"]) == 0
    assert "grasps: the embedded hop/data/grasps_mano_bottle" in capsys.readouterr().err
    assert (out / "train" / "manifest.json").exists() and not (out / "grasps").exists()

    def no_synthesis(*a, **k):
        raise RuntimeError("synthesis asked for")

    monkeypatch.setattr(synth_mod, "make_grasps", no_synthesis)
    with pytest.raises(RuntimeError, match="synthesis asked for"):
        main(["synth", "--object", "bottle", "--skills", "move", "--clips", "2", "--out", str(tmp_path / "n"), "--workers", "1",
              "--new-grasps"])


def test_fallback_warning_names_the_object_the_skill_and_why_no_grasp_fits():
    # the bowl's 11 held grasps (hop/data) clamp rim and base: with the bowl upright the fingers under the base are
    # 1.4 cm or more below the table, upside down the thumb on the rim is; Grasp and Place say so, one line each,
    # and count their own clips only (a Place clip's fallback to Grasp is not a Grasp clip)
    from hot_warp.hop.synth import embedded_grasps

    spec = load_hand_spec("mano")
    obj = S.ObjectModel.load("bowl")
    grasps = GraspSet.load(embedded_grasps("mano", "bowl"))
    folder = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "bench", "gpu", "rest_poses")
    rest = RestPoses.load(next(os.path.join(folder, f) for f in sorted(os.listdir(folder)) if f.startswith("rest_poses_bowl_")))
    cfg = S.SkillConfig()
    heights = S.ground_heights(spec, grasps, rest)
    assert heights.shape == (11, 2) and heights.max() < -0.01
    assert not S.ground_feasible(spec, grasps, rest, cfg).any()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        clips = generate_clips(spec, grasps, rest, obj, 6, skills=("grasp", "move", "place"), cfg=cfg)
    assert [c["skill"] for c in clips] == ["move"] * 6
    lines = sorted(str(w.message) for w in caught if "fell back" in str(w.message))
    assert [line.split(";")[0] for line in lines] == ["bowl: grasp: 2 of 2 clip(s) fell back to another kind",
                                                       "bowl: place: 2 of 2 clip(s) fell back to another kind"]
    assert all("none of the 11 grasps keeps every hand keypoint 0.5 cm above the table in any of the 2 rest poses" in line
               and "--ground-rest-pose" in line and "\n" not in line for line in lines)


def test_rest_pose_ground_plane_is_the_table_in_the_object_frame():
    # a tilted rest pose: object-frame points on (up, height)'s plane lie on the table, points above it above
    q = R.quat_from_rotvec(np.array([0.4, -0.3, 0.0]))
    rest = RestPoses(pos=[[0.0, 0.0, 0.03]], quat=[q], frequency=[1.0])
    up, height = rest.ground_plane(0)
    rng = np.random.default_rng(0)
    p = rng.normal(size=(20, 3))
    p -= ((p @ up) - height)[:, None] * up  # onto the plane
    lift = rng.uniform(0.0, 0.05, size=20)
    world = S.transform_points(rest.pos[0], rest.quat[0], p + lift[:, None] * up)
    np.testing.assert_allclose(world[:, 2], lift, atol=1e-12)
    assert rest.ground_plane(None)[1] == height
    with pytest.raises(ValueError, match="rest pose 1"):
        rest.ground_plane(1)
