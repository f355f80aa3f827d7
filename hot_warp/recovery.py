"""Closed-loop recovery after a drop (``python -m hot_warp.eval --recover``).

While a world tracks a clip, :meth:`Recovery.detect` watches it for a drop: the object more than ``RecoveryConfig.obj_dist``
from its reference with no fingertip in contact and every hand body farther than ``hand_dist`` from it, or the object
at rest on the table, untouched by the fingertips, while the reference holds it up. If the object still moves (a dropped bottle rolls),
:meth:`Recovery.wait` first holds the hand where it is, fingers opening, until the object rests. Then
:meth:`Recovery.recover` reads the world's state (object
pose, wrist pose, finger angles: :func:`world_state`) and makes a recovery clip with HOP
(:func:`hot_warp.hop.recovery.recovery_clip`: re-grasp from the hand's current pose, a Move to the reference's
object pose at the resume frame, the rest of the clip from there). The world then tracks it without a reset: the env
keeps one slot of spare reference frames per world (:meth:`~hot_warp.env.TrackingEnv.reserve_frames`), the clip is
written into the world's slot and its frame pointer moved there (:meth:`~hot_warp.env.TrackingEnv.switch_reference`).
Normal training and eval envs reserve nothing and run as before.

:func:`recovery_rollout` rolls every clip out to its end (the paper protocol's env: no failure thresholds, clips
padded by one frame) with or without recovery, on the same clips and seeds, and scores task completion: the object's
final pose within ``RecoveryConfig.done_pos`` and ``done_rot`` of the clip's final reference pose.
"""

from __future__ import annotations

import collections
import copy
import math
import os
import time

import numpy as np
import torch

from .config import EnvConfig
from .env import TrackingEnv
from .evaluation import (
    OUTCOMES,
    _as_list,
    _busy,
    env_obs,
    load_policy,
    make_paper_env,
    rollout_batches,
)
from .hop.clips import FRAME_KEYS
from .hop.compose import parse_composition
from .hop.grasp_set import GraspSet
from .hop.recovery import HandObjectState, RecoveryConfig, held_frames, recovery_clip, wait_clip
from .hop.skills import SKILL_TABLE, ObjectModel, SkillConfig, SkillRejected
from .progress import progress
from .rotations import quat_angle, quat_from_euler_xyz
from .runs import device_name


def holding_skills(skills) -> list[str]:
    """The skills (or compositions) of ``skills`` in which the hand holds the object at some point."""
    out = []
    for s in skills:
        try:
            tokens = parse_composition(s)
        except ValueError:
            tokens = [s]
        if any(t in SKILL_TABLE and (SKILL_TABLE[t].holds_in or SKILL_TABLE[t].holds_out) for t in tokens):
            out.append(s)
    return out


def world_state(env: TrackingEnv, worlds) -> list[HandObjectState]:
    """The hand and object state of ``worlds`` read from the env's joint coordinates (wrist position and XYZ Euler
    angles, finger angles, object pose)."""
    d = env.num_fingers
    q = env.state_0.joint_q.numpy().reshape(env.num_envs, env.coords_per_world).astype(np.float64)
    out = []
    for w in np.atleast_1d(worlds):
        x = q[int(w)]
        out.append(HandObjectState(wrist_pos=x[:3].copy(), wrist_quat=quat_from_euler_xyz(x[3:6]), finger_q=x[6 : 6 + d].copy(),
                                   obj_pos=x[6 + d : 9 + d].copy(), obj_quat=x[9 + d : 13 + d] / np.linalg.norm(x[9 + d : 13 + d])))
    return out


class Recovery:
    """The recovery machinery of one env: a spare reference slot per world, the host mirror of the bank's frames,
    the grasp set and object model, and the drop detector.

    Args:
        env: the env (its bank gets ``num_envs`` × ``slot_frames`` spare frames).
        grasps: the object's grasp set (held grasps are the recovery's candidates).
        obj: the object's :class:`~hot_warp.hop.skills.ObjectModel`.
        cfg: drop thresholds, recovery count and the recovery clip's timing.
        prefer: per clip of the bank, the grasp-set indices it uses (its manifest ``meta["grasps"]``).
        skill_cfg: HOP's constraints.
    """

    def __init__(self, env: TrackingEnv, grasps, obj, cfg: RecoveryConfig | None = None, prefer=None, skill_cfg: SkillConfig | None = None):
        self.env, self.grasps, self.obj = env, grasps, obj
        self.cfg = cfg or RecoveryConfig()
        self.skill_cfg = skill_cfg or SkillConfig()
        self.prefer = prefer or {}
        overhead = 1 + self.cfg.reach_frames + self.cfg.close_frames + self.skill_cfg.hold_frames + self.cfg.move_frames_max
        self.slot_frames = max(int(np.max(env.ref.host["clip_len"])) + overhead, self.cfg.max_wait_frames + 2)
        self.resume_from: dict[int, tuple[int, int]] = {}  # world -> (frame, last) of the clip it dropped, while it waits
        self.base = env.reserve_frames(env.num_envs * self.slot_frames)
        # the bank's frames on the host, with the spare frames reserve_frames appended (copies of the last frame)
        self.host = {k: np.concatenate([v, np.repeat(v[-1:], env.num_envs * self.slot_frames, axis=0)])
                     for k, v in ((k, np.asarray(env.ref.host[k])) for k in FRAME_KEYS)}
        self.spec = env.spec
        self.rng = np.random.default_rng(0)

    def slot(self, w: int) -> int:
        """First frame of world ``w``'s spare slot."""
        return self.base + int(w) * self.slot_frames

    def detect(self, worlds_mask: np.ndarray) -> np.ndarray:
        """[N] bool: the worlds of ``worlds_mask`` whose object has dropped (:class:`RecoveryConfig`)."""
        env, c = self.env, self.cfg
        n, nb = env.num_envs, env.bodies_per_world
        bq = env.state_0.body_q.numpy().reshape(n, nb, 7).astype(np.float64)
        bqd = env.state_0.body_qd.numpy().reshape(n, nb, 6)
        frame = env.env_frame.numpy()
        obj_p, obj_q = bq[:, env.obj_body, :3], bq[:, env.obj_body, 3:]
        ref_p, ref_q = self.host["obj_pos"][frame].astype(np.float64), self.host["obj_quat"][frame].astype(np.float64)
        far = np.linalg.norm(obj_p - ref_p, axis=1) > c.obj_dist
        tips = env.tip_contact.numpy().reshape(n, -1).sum(axis=1) > 0
        hand = np.linalg.norm(bq[:, : env.obj_body, :3] - obj_p[:, None], axis=2).min(axis=1) < c.hand_dist
        low = self.obj.lowest_z(obj_p, obj_q) < c.rest_height
        still = np.linalg.norm(bqd[:, env.obj_body, :3], axis=1) < c.rest_speed
        held_up = self.obj.lowest_z(ref_p, ref_q) > c.ref_lift
        # at rest on the table with a fingertip on it is a hand that lifts late, not a drop
        return worlds_mask & ~tips & ((far & ~hand) | (low & still & held_up))

    def moving(self) -> np.ndarray:
        """[N] bool: the worlds whose object moves faster than ``rest_speed`` or turns faster than ``rest_ang_speed``."""
        env, c = self.env, self.cfg
        bqd = env.state_0.body_qd.numpy().reshape(env.num_envs, env.bodies_per_world, 6)[:, env.obj_body].astype(np.float64)
        return (np.linalg.norm(bqd[:, :3], axis=1) >= c.rest_speed) | (np.linalg.norm(bqd[:, 3:], axis=1) >= c.rest_ang_speed)

    def wait(self, w: int) -> None:
        """Hold world ``w``'s hand where it is, fingers opening, while its dropped object comes to rest
        (:func:`~hot_warp.hop.recovery.wait_clip`, ``max_wait_frames`` + 2 frames in its slot); :meth:`recover` then
        plans onto the rest of the clip it dropped."""
        env = self.env
        self.resume_from[int(w)] = (int(env.env_frame.numpy()[w]), int(env.env_last.numpy()[w]))
        clip = wait_clip(self.spec, self.obj, self.skill_cfg, self.cfg, world_state(env, w)[0], self.cfg.max_wait_frames + 2)
        start = self.slot(w)
        end = env.write_frames(start, clip)
        for k in FRAME_KEYS:
            self.host[k][start : end + 1] = clip[k]
        env.switch_reference(w, start, end)

    def recover(self, w: int) -> bool:
        """Plan a recovery clip for world ``w`` from its current state onto the rest of what it tracks (from the next
        frame in which the reference holds the object, :func:`~hot_warp.hop.recovery.held_frames`, off the table where
        it does; after a
        :meth:`wait`, of the clip it dropped), write it into its slot and switch the world onto it; False (nothing
        changed) where the reference holds the object on no frame left or no held grasp fits."""
        env = self.env
        frame, last, clip = (int(a.numpy()[w]) for a in (env.env_frame, env.env_last, env.env_clip))
        frame, last = self.resume_from.pop(int(w), (frame, last))
        held = np.nonzero(held_frames({k: self.host[k][frame : last + 1] for k in FRAME_KEYS}))[0]
        if not len(held):
            return False
        # resume where the reference holds the object off the table if it does: a Move from the table onto the table
        # turns a lying object (and the hand with it) about the table
        ids = frame + held
        up = self.obj.lowest_z(self.host["obj_pos"][ids].astype(np.float64), self.host["obj_quat"][ids].astype(np.float64)) >= self.cfg.rest_height
        resume = int(ids[np.argmax(up)] if up.any() else ids[0])
        if resume >= last:
            return False
        rest = {k: self.host[k][resume : last + 1].copy() for k in FRAME_KEYS}
        state = world_state(env, w)[0]
        on_ground = bool(self.obj.lowest_z(state.obj_pos, state.obj_quat) < self.cfg.rest_height)
        end_ground = bool(self.obj.lowest_z(rest["obj_pos"][0].astype(np.float64), rest["obj_quat"][0].astype(np.float64)) < self.cfg.rest_height)
        try:
            rec = recovery_clip(self.rng, self.spec, self.grasps, None, self.obj, self.skill_cfg, state, rest, self.prefer.get(clip, ()), self.cfg,
                                start_on_ground=on_ground, end_on_ground=end_ground)
        except SkillRejected:
            return False
        start = self.slot(w)
        end = env.write_frames(start, rec)
        for k in FRAME_KEYS:
            self.host[k][start : end + 1] = rec[k]
        env.switch_reference(w, start, end)
        self.last_clip = rec
        return True


def recovery_rollout(env: TrackingEnv, clip_ids: list[int], seeds: int, policy=None, recovery: Recovery | None = None, detector: Recovery | None = None,
                     desc: str = "recovery") -> dict[int, list[dict]]:
    """Roll each clip out ``seeds`` times from frame 0 to the end of what its world tracks (``env``: the paper protocol's,
    :func:`make_recovery_env`), recovering from drops with ``recovery`` (None: drops are only counted, by ``detector``).
    Return per-clip lists of ``{"complete", "drops", "recoveries", "steps", "pos_err", "rot_err"}`` (the final object
    pose against the clip's final reference pose [m], [rad]). A drop counts once until the world recovers from it; the
    push stream restarts at every batch (the same pushes at the same steps with and without recovery)."""
    n = env.num_envs
    rec = recovery or detector
    cfg = rec.cfg if rec is not None else RecoveryConfig()
    host = env.ref.host
    out: dict[int, list[dict]] = {c: [] for c in clip_ids}
    bar = progress(total=len(clip_ids) * seeds, desc=desc, unit="episode")
    extra = (rec.slot_frames if rec is not None else 0) * (cfg.max_recoveries + 1)
    for batch, clips, steps in rollout_batches(env, clip_ids, seeds):
        # the push stream counts steps: from 0 in every batch, so both passes draw the same pushes at the same steps
        env.step_counter.zero_()
        busy = _busy(batch, n)
        finished = ~busy
        drops, recoveries, latched = np.zeros(n, dtype=int), np.zeros(n, dtype=int), np.zeros(n, dtype=bool)
        env.push_off.zero_()  # pushes go on until a world's first drop (the disturbance that knocked the object away)
        push_off = np.zeros(n, dtype=np.int32)
        waited = np.full(n, -1)  # frames a world has waited for its dropped object to come to rest (-1: not waiting)
        still = np.zeros(n, dtype=int)  # frames in a row its object has been at rest while it waits
        if recovery is not None:
            recovery.resume_from.clear()
        final = env.state_0.body_q.numpy().reshape(n, -1, 7)[:, env.obj_body].astype(np.float64)
        ran = np.zeros(n, dtype=int)
        for _ in range(int(steps[busy].max()) + extra + 2):
            if finished.all():
                break
            with torch.inference_mode():
                actions = policy(env_obs(env)) if policy is not None else None
            _, _, done, info = env.step(actions, open_loop=policy is None)
            d = done.cpu().numpy().astype(bool) | info["nonfinite"].cpu().numpy().astype(bool)
            finished |= d
            live = ~finished
            ran[live] += 1
            final[live] = env.state_0.body_q.numpy().reshape(n, -1, 7)[live, env.obj_body]
            if rec is None:
                continue
            hit = rec.detect(live & ~latched)
            waiting = live & (waited >= 0)
            moving = recovery.moving() if recovery is not None and (hit.any() or waiting.any()) else None
            plan = []
            for w in np.nonzero(waiting)[0]:
                waited[w] += 1
                still[w] = 0 if moving[w] else still[w] + 1
                if still[w] >= cfg.rest_frames or waited[w] >= cfg.max_wait_frames:
                    waited[w] = -1
                    plan.append(w)
            if hit.any() and not push_off[hit].all():
                push_off[hit] = 1
                env.push_off.assign(push_off)
            for w in np.nonzero(hit)[0]:
                drops[w] += 1
                latched[w] = True
                if recovery is not None and recoveries[w] < cfg.max_recoveries:
                    if moving[w]:
                        recovery.wait(int(w))
                        waited[w], still[w] = 0, 0
                    else:
                        plan.append(w)
            for w in plan:
                if recovery.recover(int(w)):
                    recoveries[w] += 1
                    latched[w] = False
        for i, job in enumerate(batch):
            if job is None:
                continue
            c = job[0]
            f = int(host["clip_start"][c] + host["clip_len"][c] - 1)
            pe = float(np.linalg.norm(final[i, :3] - host["obj_pos"][f]))
            re = float(quat_angle(final[i, 3:] / np.linalg.norm(final[i, 3:]), host["obj_quat"][f].astype(np.float64)))
            out[c].append({"complete": bool(pe < cfg.done_pos and re < cfg.done_rot), "drops": int(drops[i]), "recoveries": int(recoveries[i]),
                           "steps": int(ran[i]), "pos_err": pe, "rot_err": re})
            bar.update(1)
    bar.close()
    return out


def episode_outcome(r: dict, cfg: RecoveryConfig) -> str:
    """The :data:`~hot_warp.evaluation.OUTCOMES` entry of one episode record of :func:`recovery_rollout`."""
    if r["complete"]:
        return "recovered_complete" if r["recoveries"] else "complete"
    if r["drops"] == 0:
        return "off_position" if r["pos_err"] >= cfg.done_pos else "off_orientation"
    if r["recoveries"] == 0:
        return "dropped"
    return "recovered_dropped_again" if r["drops"] > r["recoveries"] else "recovered_off_pose"


def _count_outcomes(rolls: list[dict], cfg: RecoveryConfig) -> dict[str, int]:
    counts = collections.Counter(episode_outcome(r, cfg) for r in rolls)
    return {k: counts[k] for k in OUTCOMES}


def summarise_recovery(without: dict[int, list[dict]], with_: dict[int, list[dict]], skill_of: dict[int, str],
                       cfg: RecoveryConfig | None = None) -> dict:
    """Per skill: task completion without and with recovery, drops and recoveries (the same clips and seeds), and how
    the episodes of each pass ended (``outcomes``, ``outcomes_recover``: counts of :data:`OUTCOMES`)."""
    cfg = cfg or RecoveryConfig()
    rows = {}
    for skill in sorted(set(skill_of.values())):
        a = [r for c, rs in without.items() if skill_of[c] == skill for r in rs]
        b = [r for c, rs in with_.items() if skill_of[c] == skill for r in rs]
        rows[skill] = {"completion": float(np.mean([r["complete"] for r in a])), "completion_recover": float(np.mean([r["complete"] for r in b])),
                       "drops": int(sum(r["drops"] for r in a)), "drops_recover": int(sum(r["drops"] for r in b)),
                       "recoveries": int(sum(r["recoveries"] for r in b)), "episodes": len(a),
                       "outcomes": _count_outcomes(a, cfg), "outcomes_recover": _count_outcomes(b, cfg)}
    return rows


def make_recovery_env(env_cfg: EnvConfig, test_ds, num_envs: int, push_scale: float) -> TrackingEnv:
    """The paper protocol's env (:func:`~hot_warp.evaluation.make_paper_env`: no failure thresholds, no initial-state
    perturbation, clips padded by one frame) with pushes on every clip while its reference holds the object:
    probability ``PerturbConfig.push_prob`` per step, up to ``push_scale`` × ``PerturbConfig.push_force`` [N]
    (``push_scale`` 0: none)."""
    cfg = copy.deepcopy(env_cfg)
    push_prob = cfg.perturb.push_prob if push_scale > 0 else 0.0
    env = make_paper_env(cfg, test_ds, num_envs)
    env.mdp_model.push_prob = push_prob
    env.mdp_model.push_held_only = 1  # a dropped object lying on the table is not pushed away from the hand
    env.perturb_scale.fill_(1.0)  # pushes at their own strength; the reset perturbation stays off:
    env.clip_perturb_prob.zero_()
    env.clip_push_force.fill_(float(cfg.perturb.push_force * push_scale))
    return env


def load_grasps(path: str | None, test_ds) -> GraspSet:
    """The grasp set of a recovery: ``path``, else the test dataset's own (manifest ``grasp_source``).

    Raises:
        ValueError: neither is a grasp set directory.
    """
    src = path or _as_list(test_ds)[0].manifest.get("grasp_source")
    if not src or not os.path.isdir(str(src)):
        raise ValueError(f"--recover needs the clips' grasp set: give --grasps DIR (the test clips' manifest names "
                         f"{'no grasp_source' if not src else repr(src) + ', not a directory'})")
    grasps = GraspSet.load(str(src))
    manifest = _as_list(test_ds)[0].manifest
    if (grasps.hand, grasps.object) != (manifest.get("hand"), manifest.get("object")):
        raise ValueError(f"--grasps {src}: a grasp set of {grasps.hand}/{grasps.object}, the test clips are of {manifest.get('hand')}/{manifest.get('object')}")
    return grasps


def evaluate_recovery(env_cfg: EnvConfig, test_ds, seeds: int, num_envs: int, grasps: GraspSet, checkpoint: str | None = None,
                      push_scale: float = 0.0, max_recoveries: int = 2) -> dict:
    """Task completion with and without recovery (:func:`recovery_rollout`) of ``checkpoint``'s policy (None: the
    squeezed Open-Loop) on ``test_ds``, the same clips and seeds; the report's ``recovery`` section."""
    if isinstance(test_ds, (list, tuple)):
        raise ValueError("--recover takes one test dataset (one object)")
    skills = sorted({test_ds.manifest["skills"][int(i)] for i in test_ds.skill_id})
    if not holding_skills(skills):
        raise ValueError(f"--recover needs clips in which the hand holds the object (skills {skills} hold nothing)")
    t0 = time.time()
    jobs = max(1, min(num_envs, len(test_ds.clip_start) * seeds))
    env = make_recovery_env(env_cfg, test_ds, jobs, push_scale)
    policy = load_policy(checkpoint, env)[0] if checkpoint else None
    if policy is None:
        env.set_open_loop_fingers("target")
    prefer = {c: list(m.get("grasps", [])) for c, m in enumerate(test_ds.manifest.get("clips", []))}
    cfg = RecoveryConfig(max_recoveries=max_recoveries)
    rec = Recovery(env, grasps, ObjectModel.load(env.objects[0]), cfg, prefer)
    clip_ids = list(range(env.ref.num_clips))
    skill_of = {c: env.ref.skills[env.ref.skill_id[c]] for c in clip_ids}
    without = recovery_rollout(env, clip_ids, seeds, policy, detector=rec, desc="no recovery")
    with_ = recovery_rollout(env, clip_ids, seeds, policy, recovery=rec, desc="recovery")
    return {"method": "hot" if checkpoint else "open_loop_squeezed", "device": device_name(env), "push_scale": push_scale,
            "max_recoveries": max_recoveries,
            "per_skill": summarise_recovery(without, with_, skill_of, cfg), "wall_s": time.time() - t0,
            "definition": f"completion: the object's final pose within {cfg.done_pos * 100:g} cm and {math.degrees(cfg.done_rot):g} deg "
                          f"of the clip's final reference pose; drop: object > {cfg.obj_dist * 100:g} cm from its reference with no "
                          f"fingertip contact and the hand > {cfg.hand_dist * 100:g} cm away, or at rest on the table with no fingertip contact while the reference "
                          "holds it up; paper-protocol env (no failure thresholds) with pushes"}


