"""Compositions of meta-skills from a small grammar, and the dataset-level clip generator.

A composition is skill names joined by ``-`` (e.g. ``grasp-move-place``, ``grasp-move-rotate-place``,
``catch-rotate-move``). Segments are chained so that each starts exactly where the previous one ended: the
same grasp is carried through (re-expressed after a Rotate, replaced by the chain's last grasp after a
Regrasp or General Rotate), the object pose and the hand state are continuous, and the shared boundary
frame appears once. The result is one clip whose ``meta["composition"]`` is the composition string and whose
``meta["segments"]`` lists each segment's skill, first frame and length.

Grammar (the hand is *free* or *holding*; the object rests on the ground, is held, or flies), as the skill records
of :data:`~.skills.SKILL_TABLE` give it (``holds_in``, ``holds_out``, ``follows``, ``last``):

* ``grasp`` (free -> holding) comes first or after ``freemove``;
* ``place`` (holding -> free) comes first or after a holding segment; a Move right before a Place ends on
  the ground, and after any other in-air segment an implicit Move (``meta["implicit"]``) carries the object
  to a rest pose first;
* ``move``, ``rotate``, ``general_rotate``, ``regrasp`` (holding -> holding) come first or after a segment
  that ends holding;
* ``catch`` (flying -> holding) comes first; ``throw`` (holding -> flying) comes last, after a holding
  segment;
* ``freemove`` (free -> free) comes first or after ``place``.
"""

from __future__ import annotations

import dataclasses

import multiprocessing
import os
import warnings
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from hot_warp.progress import progress as progress_bar

from .clips import FRAME_KEYS
from .skills import (
    SKILL_TABLE,
    SKILLS,
    GraspPose,
    SkillConfig,
    SkillRejected,
    rotation_eligible,
    sample_grasp,
    sample_valid_ground_pose,
)

HOLD_IN = {name for name, s in SKILL_TABLE.items() if s.holds_in}
"""Skills that start with the hand holding the object (``Skill.holds_in``)."""
HOLD_OUT = {name for name, s in SKILL_TABLE.items() if s.holds_out}
"""Skills that end with the hand holding the object (``Skill.holds_out``)."""
CARRIER = next(s for s in SKILL_TABLE.values() if s.carrier)
"""The skill that carries a held object between poses (``Skill.carrier``, Move): the implicit segment before Place."""


class CompositionError(ValueError):
    """A composition string that the grammar does not accept (the message names the offending token)."""


def parse_composition(text: str) -> list[str]:
    """Split and validate a composition string.

    Args:
        text: skill names joined by ``-``, e.g. ``"grasp-move-place"``.

    Returns:
        The skill names in order.

    Raises:
        CompositionError: an unknown skill or a transition the grammar forbids (see the module docstring).
    """
    tokens = [t.strip() for t in str(text).split("-")]
    if not tokens or any(not t for t in tokens):
        raise CompositionError(f"composition '{text}': empty skill name")
    for i, t in enumerate(tokens):
        if t not in SKILLS:
            raise CompositionError(f"composition '{text}': unknown skill '{t}' (known: {', '.join(SKILLS)})")
        prev = tokens[i - 1] if i else None
        rec = SKILL_TABLE[t]
        if rec.follows == () and i:
            raise CompositionError(f"composition '{text}': '{t}' must come first")
        if rec.last and i != len(tokens) - 1:
            raise CompositionError(f"composition '{text}': '{t}' must come last")
        if rec.follows and prev not in (None, *rec.follows):
            after = " or ".join(f"'{f}'" for f in rec.follows)
            raise CompositionError(f"composition '{text}': '{t}' must come first or after {after}, not after '{prev}'")
        if rec.holds_in and prev is not None and not SKILL_TABLE[prev].holds_out:
            raise CompositionError(f"composition '{text}': '{t}' needs a held object, but '{prev}' ends with the hand free")
    return tokens


def _last_pose(clip) -> tuple[np.ndarray, np.ndarray]:
    return clip["obj_pos"][-1].astype(np.float64), clip["obj_quat"][-1].astype(np.float64)


def _hand_state(clip, frame: int):
    return (clip["wrist_pos"][frame].astype(np.float64), clip["wrist_quat"][frame].astype(np.float64), clip["finger_q"][frame].astype(np.float64))


def _carry(rng, spec, rest_poses, cfg, rec, args, held, pose, on_ground: bool, to_ground: bool) -> dict:
    """A carrier segment (``Skill.carrier``, Move) from ``pose``; with ``to_ground`` it ends at a rest pose."""
    end = None
    if to_ground:
        op, oq, _, _, _ = sample_valid_ground_pose(rng, spec, held, rest_poses, cfg)
        end = (op, oq)
    return rec.generator(*args, grasp=held, start_pose=pose, end_pose=end, start_on_ground=on_ground, end_on_ground=to_ground)


def _compose_once(rng, spec, grasps, rest_poses, obj, cfg, tokens: list[str]) -> dict:
    if len(tokens) > 1:
        # a Grasp or Place inside a composition stays on the ground: the Move next to it does the lifting
        cfg = dataclasses.replace(cfg, grasp_lift=(0.0, 0.0))
    recs = [SKILL_TABLE[t] for t in tokens]
    segs: list[list] = []  # [record, clip or None (a gap, filled in afterwards)]
    held: GraspPose | None = None
    pose = None
    on_ground = False
    rotate_pool = rotation_eligible(grasps, obj, cfg) if any(r.rotation_grasps for r in recs) else None
    if rotate_pool is not None and rotate_pool.size == 0:
        raise SkillRejected("rotate: no grasp contacts the object's rotation region")
    if recs[0].holds_in:
        held = sample_grasp(rng, grasps, rotate_pool)
    args = (rng, spec, grasps, rest_poses, obj, cfg)
    for i, rec in enumerate(recs):
        nxt = recs[i + 1] if i + 1 < len(recs) else None
        if rec.fills_gap:
            segs.append([rec, None])
            continue
        if rec.needs_ground and pose is not None and not on_ground:
            # the object is held in the air: carry it to a rest pose first (an implicit carrier segment)
            clip = _carry(rng, spec, rest_poses, cfg, CARRIER, args, held, pose, on_ground=False, to_ground=True)
            clip["meta"]["implicit"] = True
            segs.append([CARRIER, clip])
            pose, on_ground = _last_pose(clip), True
        if rec.carrier:
            to_ground = nxt is not None and nxt.needs_ground
            clip = _carry(rng, spec, rest_poses, cfg, rec, args, held, pose, on_ground, to_ground)
        else:
            g = sample_grasp(rng, grasps, rotate_pool) if rec.new_grasp else held
            clip = rec.generator(*args, grasp=g, **({rec.pose_arg: pose} if rec.pose_arg else {}))
            to_ground = rec.ends_on_ground
        segs.append([rec, clip])
        on_ground = to_ground
        held = clip.get("end_grasp")
        pose = _last_pose(clip)
    for i, (rec, clip) in enumerate(segs):
        if clip is not None:
            continue
        prev = segs[i - 1][1] if i > 0 else None
        nxt = segs[i + 1][1] if i + 1 < len(segs) else None
        start = _hand_state(prev, -1) if prev is not None else None
        end = _hand_state(nxt, 0) if nxt is not None else None
        if prev is not None:
            obj_pose = _last_pose(prev)
        elif nxt is not None:
            obj_pose = (nxt["obj_pos"][0].astype(np.float64), nxt["obj_quat"][0].astype(np.float64))
        else:
            obj_pose = None
        segs[i][1] = rec.generator(*args, start=start, end=end, obj_pose=obj_pose)
    return join_segments([c for _, c in segs], "-".join(tokens))


def join_segments(segments: list[dict], composition: str) -> dict:
    """Concatenate chained clips, dropping each later segment's first frame (equal to the previous last).

    Raises:
        RuntimeError: consecutive segments do not meet (a chaining bug, not bad luck).
    """
    out = {k: [segments[0][k]] for k in FRAME_KEYS}
    seg_meta = [{"skill": segments[0]["skill"], "start": 0, "len": len(segments[0]["wrist_pos"]), "meta": segments[0]["meta"]}]
    frame = len(segments[0]["wrist_pos"])
    for a, b in zip(segments[:-1], segments[1:], strict=True):
        for key in ("wrist_pos", "obj_pos", "finger_q"):
            gap = float(np.abs(a[key][-1].astype(np.float64) - b[key][0]).max())
            if gap > 1e-4:
                raise RuntimeError(f"composition '{composition}': '{a['skill']}' -> '{b['skill']}' jumps by {gap:.2e} in {key}")
        for key in FRAME_KEYS:
            out[key].append(b[key][1:])
        seg_meta.append({"skill": b["skill"], "start": frame - 1, "len": len(b["wrist_pos"]), "meta": b["meta"]})
        frame += len(b["wrist_pos"]) - 1
    clip = {k: np.concatenate(v, axis=0) for k, v in out.items()}
    grasp_ids: list[int] = []
    for s in segments:
        grasp_ids += [g for g in s["meta"].get("grasps", []) if g not in grasp_ids]
    clip.update(skill=composition, meta={"composition": composition, "grasps": grasp_ids, "segments": seg_meta}, start_grasp=segments[0].get("start_grasp"), end_grasp=segments[-1].get("end_grasp"))
    return clip


def compose(rng, spec, grasps, rest_poses, obj, cfg: SkillConfig, composition: str, tries: int = 20) -> dict:
    """Generate one clip of a composition (resampling the whole chain when a segment is rejected).

    Args:
        rng: random generator.
        spec, grasps, rest_poses, obj, cfg: as for the skills (:mod:`.skills`).
        composition: e.g. ``"grasp-move-place"``.
        tries: whole-chain attempts before giving up.

    Returns:
        A clip dict (``skill`` = the composition string).

    Raises:
        CompositionError: the composition is not in the grammar.
        SkillRejected: no attempt succeeded.
    """
    tokens = parse_composition(composition)
    last = None
    for _ in range(tries):
        try:
            return _compose_once(rng, spec, grasps, rest_poses, obj, cfg, tokens)
        except SkillRejected as e:
            last = e
    raise SkillRejected(f"composition '{composition}': {last}")


def generate_one(kind: str, rng, spec, grasps, rest_poses, obj, cfg: SkillConfig) -> dict:
    """One clip of a skill name or a composition string."""
    if kind in SKILLS:
        return SKILLS[kind](rng, spec, grasps, rest_poses, obj, cfg)
    return compose(rng, spec, grasps, rest_poses, obj, cfg, kind)


_WORKER_CONTEXT: dict = {}


def _generate_index(i: int):
    c = _WORKER_CONTEXT
    kinds = c["kinds"]
    errors = []
    for j in range(len(kinds)):
        kind = kinds[(i + j) % len(kinds)]
        rng = np.random.default_rng([c["seed"], i, j])
        try:
            clip = generate_one(kind, rng, c["spec"], c["grasps"], c["rest_poses"], c["obj"], c["cfg"])
        except SkillRejected as e:
            errors.append(f"{kind}: {e}")
            continue
        clip.pop("start_grasp", None)
        clip.pop("end_grasp", None)
        if j:
            clip["meta"]["fallback_from"] = kinds[i % len(kinds)]
        return i, clip, errors
    return i, None, errors


def generate_clips(
    spec,
    grasps,
    rest_poses,
    obj,
    count: int,
    seed: int = 0,
    skills=("grasp", "move", "place", "rotate", "catch", "throw", "regrasp", "freemove"),
    compositions=(),
    cfg: SkillConfig | None = None,
    workers: int = 1,
    progress: bool = False,
) -> list[dict]:
    """Generate ``count`` clips round-robin over skills and compositions, deterministically for a seed.

    Clip i is of kind ``kinds[i % len(kinds)]`` (``kinds`` = skills then compositions) with its own random
    stream ``default_rng([seed, i, 0])``, so results do not depend on ``workers``. A kind that cannot be
    generated (e.g. Rotate without a grasp in the rotation region) falls back to the next kind for that
    clip (``meta["fallback_from"]``), with a warning.

    Args:
        spec: the hand.
        grasps: grasp set.
        rest_poses: rest poses.
        obj: object model.
        count: number of clips.
        seed: random seed.
        skills: skill names.
        compositions: composition strings (validated up front).
        cfg: skill configuration.
        workers: processes (fork) generating clips in parallel.
        progress: show a progress bar on a terminal (:mod:`hot_warp.progress`).

    Returns:
        Clip dicts in index order.

    Raises:
        CompositionError: an invalid composition.
        ValueError: an unknown skill, or no kind could produce clip i.
    """
    cfg = cfg or SkillConfig()
    for s in skills:
        if s not in SKILLS:
            raise ValueError(f"unknown skill '{s}' (known: {', '.join(SKILLS)})")
    for c in compositions:
        parse_composition(c)
    kinds = list(skills) + list(compositions)
    if not kinds:
        raise ValueError("no skills or compositions given")
    _WORKER_CONTEXT.update(kinds=kinds, seed=int(seed), spec=spec, grasps=grasps, rest_poses=rest_poses, obj=obj, cfg=cfg)
    results: list[dict | None] = [None] * count
    failures: dict[str, int] = {}
    bar = progress_bar(total=count, desc="synth", unit="clip", disable=not progress)

    def collect(i, clip, errors):
        if errors and clip is not None:  # the clip's own kind failed (a failed fallback kind is not that kind's clip)
            k, _, why = errors[0].partition(": ")
            failures.setdefault(k, {}).setdefault(why, 0)
            failures[k][why] += 1
        if clip is None:
            raise ValueError(f"clip {i}: no skill could be generated ({'; '.join(errors)})")
        results[i] = clip
        bar.update(1)

    try:
        if workers > 1 and count > 1 and "fork" in multiprocessing.get_all_start_methods():
            ctx = multiprocessing.get_context("fork")
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
                for i, clip, errors in pool.map(_generate_index, range(count), chunksize=max(1, min(32, count // (4 * workers)))):
                    collect(i, clip, errors)
        else:
            for i in range(count):
                collect(*_generate_index(i))
    finally:
        _WORKER_CONTEXT.clear()
        bar.close()
    asked: dict[str, int] = {}
    for j, k in enumerate(kinds):
        asked[k] = asked.get(k, 0) + len(range(j, count, len(kinds)))
    for k, reasons in sorted(failures.items()):
        n = sum(reasons.values())
        why = max(reasons, key=reasons.get)
        warnings.warn(f"{obj.name}: {k}: {n} of {asked.get(k, n)} clip(s) fell back to another kind; {reasons[why]} of them: {why}", stacklevel=2)
    return results


def default_workers() -> int:
    """Worker processes for :func:`generate_clips`: the CPU count (at most 8)."""
    return max(1, min(8, os.cpu_count() or 1))
