"""Recovery clips: re-plan from a dropped object's current state back onto the rest of a sequence.

A recovery clip has three parts, each starting where the previous ended:

1. **Re-grasp** (object static at its current pose): the fingers open (minimum jerk, current -> 0) over
   ``open_frames`` while the wrist starts moving; the wrist travels from its current pose to a pre-grasp pose
   ``pregrasp_distance`` out from the grasp along the object-centre -> index direction and then onto the grasp
   (minimum-jerk position, SLERP orientation); the fingers close onto the grasp (0 -> its angles, targets to its
   squeezed targets) over the last approach part; the grasp is held ``SkillConfig.hold_frames``.
2. **Move** (:func:`~hot_warp.hop.skills.move`): the held object travels from its current pose to the sequence's
   object pose at the resume frame.
3. **The rest of the sequence** from the resume frame on; where the grasp is not the sequence's there, its hand is
   re-expressed in the recovery's grasp while the sequence holds the object (:func:`regrip`).

The grasp is a held one of the grasp set that fits the object's current pose (no hand keypoint below
``SkillConfig.ground_margin``, as :func:`~hot_warp.hop.skills.grasp` rejects): the sequence's own grasps first, then
the others by their wrist distance to the hand's current wrist.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from hot_warp.rotations import pose_inv, pose_mul, quat_angle, quat_normalize, quat_rotate, slerp

from .clips import FRAME_KEYS
from .skills import (
    GraspPose,
    SkillConfig,
    SkillRejected,
    _ground_ok,
    finish_clip,
    hand_geometry,
    min_jerk,
    move,
)


@dataclasses.dataclass
class RecoveryConfig:
    """A recovery after a drop: when a world has dropped its object, how often it may recover, the recovery clip's
    timing (frames at 60 fps) and what completes a task (lengths in metres)."""

    obj_dist: float = 0.1
    """A drop: the object farther than this from its reference [m] ..."""
    hand_dist: float = 0.12
    """... with no fingertip contact and every hand body farther than this from the object's centre [m]."""
    rest_speed: float = 0.05
    """Or the object at rest on the table, no fingertip touching it (speed below this [m/s], lowest point below
    ``rest_height``) ..."""
    rest_height: float = 0.01
    """[m]; also whether the recovery's Move starts / ends with the object on the table."""
    rest_ang_speed: float = 0.3
    """A dropped object still turning faster than this [rad/s] (or moving faster than ``rest_speed``) is rolling: the
    hand waits, fingers opening, before HOP plans from where the object comes to rest ..."""
    rest_frames: int = 6
    """... for this many frames in a row (a bouncing object is still for a frame at the top of each bounce) ..."""
    max_wait_frames: int = 90
    """... waiting at most this many frames (then it plans from where the object is)."""
    ref_lift: float = 0.03
    """... while the reference holds it up (its lowest point above this [m])."""
    max_recoveries: int = 2
    """Recoveries per episode."""
    open_frames: int = 12
    """Frames over which the fingers open from their current angles."""
    reach_frames: int = 36
    """Frames from the current wrist pose to the pre-grasp pose."""
    close_frames: int = 24
    """Frames from the pre-grasp pose onto the grasp (the fingers close meanwhile)."""
    move_frames: int = 60
    """Fewest frames of the Move from the object's current pose to the resume pose ..."""
    move_frames_max: int = 120
    """... most (HOP's own Moves take 60-120, ``SkillConfig.frames``); in between, as many as keep the object's speed
    under ``move_speed`` and its turn under ``move_ang_speed``."""
    move_speed: float = 0.15
    """[m/s]"""
    move_ang_speed: float = 1.0
    """[rad/s]"""
    pregrasp_distance: float = 0.06
    """Pre-grasp wrist offset from the grasp, along object centre -> index keypoint [m]."""
    done_pos: float = 0.05
    """Task completion: final object position within this of the clip's final reference position [m] ..."""
    done_rot: float = math.radians(30.0)
    """... and orientation within this [rad]."""


@dataclasses.dataclass
class HandObjectState:
    """One world's state: wrist pose, finger angles and object pose (float64, world frame, quaternions xyzw)."""

    wrist_pos: np.ndarray
    """[3] [m]"""
    wrist_quat: np.ndarray
    """[4]"""
    finger_q: np.ndarray
    """[D] [rad]"""
    obj_pos: np.ndarray
    """[3] [m]"""
    obj_quat: np.ndarray
    """[4]"""


def _opening(state: HandObjectState, t: np.ndarray, rcfg: RecoveryConfig) -> np.ndarray:
    """[T, D] the fingers opening from their angles in ``state`` to 0 (minimum jerk over ``open_frames``) at frames ``t``."""
    return state.finger_q * (1.0 - min_jerk(np.clip(t / max(rcfg.open_frames, 1), 0.0, 1.0)))[:, None]


def wait_clip(spec, obj, cfg: SkillConfig, rcfg: RecoveryConfig, state: HandObjectState, frames: int) -> dict:
    """``frames`` frames in which the wrist holds its current pose and the fingers open (minimum jerk over
    ``open_frames``) while a dropped object comes to rest where it is (the reference object stays at its pose now)."""
    t = np.arange(int(frames), dtype=np.float64)
    fq = _opening(state, t, rcfg)
    n = len(t)
    return finish_clip(spec, obj, cfg, "wait_recovery", np.broadcast_to(state.wrist_pos, (n, 3)),
                       np.broadcast_to(quat_normalize(state.wrist_quat), (n, 4)), fq, np.broadcast_to(state.obj_pos, (n, 3)),
                       np.broadcast_to(quat_normalize(state.obj_quat), (n, 4)), {"grasps": []})


def grasp_candidates(grasps, state: HandObjectState, spec, cfg: SkillConfig, prefer=()) -> list[GraspPose]:
    """The held grasps of ``grasps`` that fit the object's current pose (every hand keypoint at least
    ``cfg.ground_margin`` above z = 0), ``prefer``'s first (in their order), then by wrist distance to the current
    wrist."""
    hg = hand_geometry(spec)
    held = np.nonzero(np.asarray(grasps.held, dtype=bool))[0]
    out = []
    for i in held:
        g = GraspPose.from_set(grasps, int(i))
        wp, wq = g.wrist_in_world(state.obj_pos, state.obj_quat)
        if _ground_ok(hg.keypoints_of(wp, wq, g.q), cfg):
            out.append((g, float(np.linalg.norm(wp - state.wrist_pos))))
    rank = {int(p): k for k, p in enumerate(prefer)}
    out.sort(key=lambda x: (rank.get(x[0].index, len(rank)), x[1]))
    return [g for g, _ in out]


def _regrasp(spec, obj, cfg: SkillConfig, rcfg: RecoveryConfig, state: HandObjectState, g: GraspPose) -> dict | None:
    """Part 1 (a clip dict, object static), or None where a keypoint dips below the ground."""
    hg = hand_geometry(spec)
    wp_end, wq_end = g.wrist_in_world(state.obj_pos, state.obj_quat)
    kp_end = hg.keypoints_of(wp_end, wq_end, g.q)
    v = kp_end[hg.index1] - (state.obj_pos + quat_rotate(state.obj_quat, obj.center))
    v = v / max(float(np.linalg.norm(v)), 1e-9)
    wp_pre = wp_end + rcfg.pregrasp_distance * v
    n_reach, n_close, n_hold = int(rcfg.reach_frames), int(rcfg.close_frames), int(cfg.hold_frames)
    n = 1 + n_reach + n_close + n_hold
    t = np.arange(n, dtype=np.float64)
    e1 = min_jerk(np.clip(t / max(n_reach, 1), 0.0, 1.0))
    e2 = min_jerk(np.clip((t - n_reach) / max(n_close, 1), 0.0, 1.0))
    wp = state.wrist_pos + (wp_pre - state.wrist_pos) * e1[:, None] + (wp_end - wp_pre) * e2[:, None]
    wq = slerp(quat_normalize(state.wrist_quat), wq_end, e1)
    opening = _opening(state, t, rcfg)
    fq = opening + g.q * e2[:, None]
    ft = opening + g.target * e2[:, None]
    if not _ground_ok(hg.keypoints_of(wp[1:], wq[1:], fq[1:]), cfg):
        return None
    op = np.broadcast_to(state.obj_pos, (n, 3))
    oq = np.broadcast_to(quat_normalize(state.obj_quat), (n, 4))
    return finish_clip(spec, obj, cfg, "regrasp_recovery", wp, wq, fq, op, oq, {"grasps": [g.index]}, end_grasp=g, finger_target=ft)


def regrip(spec, obj, cfg: SkillConfig, rest: dict, g: GraspPose) -> tuple[dict, int]:
    """``rest`` with its hand held in grasp ``g`` over its first frames in which the hand-object pose stays the first
    frame's (the sequence's own grasp, 1 mm / 0.01 rad), and how many frames changed (0 where ``rest`` starts in
    ``g`` already): a recovery with another grasp then carries the object on without a jump at the resume frame."""
    op, oq = np.asarray(rest["obj_pos"], dtype=np.float64), quat_normalize(np.asarray(rest["obj_quat"], dtype=np.float64))
    ip, iq = pose_inv(op, oq)
    rp, rq = pose_mul(ip, iq, np.asarray(rest["wrist_pos"], dtype=np.float64), quat_normalize(np.asarray(rest["wrist_quat"], dtype=np.float64)))
    if np.linalg.norm(rp[0] - g.pos) < 1e-3 and quat_angle(rq[0], g.quat) < 1e-2:
        return rest, 0
    same = (np.linalg.norm(rp - rp[0], axis=1) < 1e-3) & (quat_angle(rq, np.broadcast_to(rq[0], rq.shape)) < 1e-2)
    k = len(same) if same.all() else int(np.argmin(same))
    wp, wq = g.wrist_in_world(op[:k], oq[:k])
    fq = np.broadcast_to(g.q, (k, len(g.q)))
    hg = hand_geometry(spec)
    bp, br = hg.bodies(wp, wq, fq)
    out = {key: np.array(v, copy=True) for key, v in rest.items()}
    out["wrist_pos"][:k], out["wrist_quat"][:k], out["finger_q"][:k], out["finger_target"][:k] = wp, wq, fq, g.target
    out["hand_keypoints"][:k] = hg.keypoints(bp, br)
    out["contact"][:k] = hg.contacts(bp, br, obj, op[:k], oq[:k], cfg.contact_threshold)
    return out, k


def held_frames(clip: dict, tol: float = 1e-4) -> np.ndarray:
    """[T] bool: the frames of ``clip`` (per-frame arrays) in which the hand holds the object: two or more fingertips
    in contact and the hand-object pose the same as at the next frame (within ``tol`` m; the last frame: the
    previous one's)."""
    op, oq = np.asarray(clip["obj_pos"], dtype=np.float64), quat_normalize(np.asarray(clip["obj_quat"], dtype=np.float64))
    ip, iq = pose_inv(op, oq)
    rp, _ = pose_mul(ip, iq, np.asarray(clip["wrist_pos"], dtype=np.float64), quat_normalize(np.asarray(clip["wrist_quat"], dtype=np.float64)))
    steady = np.linalg.norm(np.diff(rp, axis=0), axis=1) < tol
    steady = np.concatenate([steady, steady[-1:]]) if len(steady) else np.ones(len(rp), dtype=bool)
    return (np.asarray(clip["contact"]).sum(axis=1) >= 2) & steady


def move_frames(rcfg: RecoveryConfig, state: HandObjectState, end_pose) -> int:
    """Frames of the recovery's Move from the object's pose in ``state`` to ``end_pose`` (position, quaternion): at
    ``move_speed`` and ``move_ang_speed``, within ``move_frames`` .. ``move_frames_max``."""
    dist = float(np.linalg.norm(np.asarray(end_pose[0]) - state.obj_pos))
    ang = float(quat_angle(quat_normalize(state.obj_quat), end_pose[1]))
    need = 60.0 * max(dist / rcfg.move_speed, ang / rcfg.move_ang_speed)
    return int(np.clip(math.ceil(need), rcfg.move_frames, rcfg.move_frames_max))


def recovery_clip(rng, spec, grasps, rest_poses, obj, cfg: SkillConfig, state: HandObjectState, rest: dict, prefer=(),
                  rcfg: RecoveryConfig | None = None, start_on_ground: bool = True, end_on_ground: bool = False) -> dict:
    """A recovery clip from ``state`` onto ``rest`` (the sequence's frames from the resume frame on: a dict of the
    per-frame arrays ``FRAME_KEYS``, float32 or float64), as one clip dict of ``FRAME_KEYS`` arrays plus ``meta``
    (``grasps``: the grasp used; ``segments``: each part's start frame and length; ``resume``: the frame where ``rest``
    begins).

    Args:
        rng: random generator (the Move's; its poses are given).
        spec, grasps, rest_poses, obj, cfg: as for the skills (:mod:`.skills`).
        state: the world's current hand and object state; the clip's first frame.
        rest: the sequence from the resume frame on; the Move ends at its first object pose.
        prefer: grasp-set indices tried first (the sequence's own grasps, ``meta["grasps"]``).
        rcfg: the timing (:class:`RecoveryConfig`).
        start_on_ground / end_on_ground: whether the object rests on the ground now / at the resume frame (the Move's
            lift).

    Raises:
        SkillRejected: no held grasp fits the object's pose with the hand and object above the ground.
    """
    rcfg = rcfg or RecoveryConfig()
    end_pose = (np.asarray(rest["obj_pos"][0], dtype=np.float64), quat_normalize(np.asarray(rest["obj_quat"][0], dtype=np.float64)))
    mcfg = dataclasses.replace(cfg, frames=(move_frames(rcfg, state, end_pose),) * 2)
    cands = grasp_candidates(grasps, state, spec, cfg, prefer)
    if not cands:
        raise SkillRejected("recovery: no held grasp keeps the hand above the ground at the object's current pose")
    for g in cands:
        part1 = _regrasp(spec, obj, cfg, rcfg, state, g)
        if part1 is None:
            continue
        try:
            part2 = move(rng, spec, grasps, rest_poses, obj, mcfg, grasp=g, start_pose=(state.obj_pos, quat_normalize(state.obj_quat)),
                         end_pose=end_pose, start_on_ground=start_on_ground, end_on_ground=end_on_ground)
        except SkillRejected:
            continue
        n1, n2 = len(part1["wrist_pos"]), len(part2["wrist_pos"])
        tail, changed = regrip(spec, obj, cfg, rest, g)
        out = {}
        # the Move's last frame and the rest's first are one pose: keep the rest's
        for k in FRAME_KEYS:
            out[k] = np.concatenate([part1[k], part2[k][1:-1], np.asarray(tail[k]).astype(part1[k].dtype)])
        meta = {"composition": "recovery", "grasps": [g.index], "resume": n1 + n2 - 2, "regripped_frames": changed,
                "segments": [{"skill": "regrasp_recovery", "start": 0, "len": n1}, {"skill": "move", "start": n1 - 1, "len": n2},
                             {"skill": "rest", "start": n1 + n2 - 2, "len": len(tail["wrist_pos"])}]}
        return out | {"meta": meta}
    raise SkillRejected("recovery: no held grasp fits the object's current pose with a Move to the resume pose above the ground")
