"""Rebase a clip dataset's reference hand on the simulated Open-Loop hand (a HOP step; not in the paper).

Usage:
    python -m hot_warp.rebase DATA --out OUT [--skills catch,regrasp] [--blend 10] [--device cpu]

A clip's ``finger_q`` is where the reference fingers are and ``finger_target`` the PD command that holds the object;
after refinement (``python -m hot_warp.refine``) the squeezed Open-Loop's simulated fingers follow the command, away
from ``finger_q``, and the imitation reward's hand terms (``r_p`` on the keypoints, ``r_r`` on the finger angles) pay a
policy for loosening the grip that holds the object towards the kinematic ``finger_q`` (docs/hop.md).

This command plays every clip of ``--skills`` once with the squeezed Open-Loop, noise-free and from the clip's exact
first frame (the policy that a ``--residual-to-reference`` training starts from), and writes the simulated finger
angles as the clip's ``finger_q`` for the frames where the object is still where the reference has it (E_op below the
frame success rule's ``success_obj_pos``: a turned object is still held, a dropped one is not); after the first frame
past it, the reference goes back to the original over ``--blend`` frames (linearly). ``hand_keypoints`` and the contact labels are recomputed
from the new ``finger_q`` on the reference wrist and object (``hop.skills.finish_clip``'s geometry). ``finger_target``,
the wrist and the object are not changed, so Open-Loop squeezed replays exactly as before, while the paper's
Open-Loop (which commands ``finger_q``) now commands the simulated hand. Each rebased clip's manifest entry gets
``rebase``: the frames rebased, the first untracked frame (or null) and the RMS finger-angle gap between the
simulated hand and ``finger_q`` before and after.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time

import numpy as np

from .assets.library import load_hand_spec
from .cli import ArgumentParser, DocFormatter, output_dir, run_cli
from .config import EnvConfig
from .hop.clips import ClipDataset, concat
from .hop.skills import ObjectModel, SkillConfig, hand_geometry
from .playback import open_loop_fingers
from .runs import load_splits, split_back

DEFAULT_SKILLS = "catch,regrasp"


def rebased_fingers(orig: np.ndarray, sim: np.ndarray, e_op: np.ndarray, success_pos: float, blend: int,
                    min_steps: int = 2) -> tuple[np.ndarray, int | None]:
    """One clip's new ``finger_q`` [T, D]: ``sim`` up to the first frame (from ``min_steps`` on) whose object position
    error ``e_op`` [T] is ``success_pos`` or more, then back to ``orig`` linearly over ``blend`` frames; and that frame
    (None: tracked to the end)."""
    bad = np.flatnonzero(e_op >= success_pos)
    bad = bad[bad >= min_steps]
    lost = int(bad[0]) if len(bad) else None
    out = sim.astype(np.float64).copy()
    if lost is not None:
        gap = sim[lost - 1] - orig[lost - 1]
        k = np.arange(len(orig) - lost)
        w = np.clip(1.0 - (k + 1) / (blend + 1), 0.0, 1.0) if blend > 0 else np.zeros(len(k))
        out[lost:] = orig[lost:] + w[:, None] * gap[None, :]
    return out, lost


def rebase_dataset(ds: ClipDataset, env_cfg: EnvConfig, skills=("catch", "regrasp"), blend: int = 10,
                   max_worlds: int = 1024, log=None) -> ClipDataset:
    """A copy of ``ds`` whose clips of ``skills`` have their reference hand rebased (module docstring).

    Args:
        ds: the dataset (one split, or splits concatenated).
        env_cfg: hand, object and device of the simulation (other fields as for training).
        skills: skill names whose clips are rebased; the others are copied unchanged.
        blend: frames over which the reference goes back to the original after the object is lost.
        max_worlds: worlds (clips) per simulated batch.
        log: ``print``-like progress callback, or None.
    """
    names = ds.manifest["skills"]
    unknown = [s for s in skills if s not in names]
    if unknown:
        raise ValueError(f"skills {unknown} are not in the dataset (it has {names})")
    if blend < 0:
        raise ValueError(f"blend must be >= 0, got {blend}")
    spec = load_hand_spec(ds.manifest["hand"])
    obj = ObjectModel.load(ds.manifest["object"])
    scale = float(ds.manifest.get("object_scale", 1.0))
    if not math.isclose(scale, float(obj.scale), rel_tol=1e-6):
        raise ValueError(f"the dataset's object_scale {scale} is not object '{obj.name}''s scale {obj.scale}")
    threshold = float(ds.manifest.get("skill_config", {}).get("contact_threshold", SkillConfig().contact_threshold))
    hg = hand_geometry(spec)
    term = env_cfg.termination
    idx = np.array([i for i in range(len(ds.clip_start)) if names[ds.skill_id[i]] in skills], dtype=np.int64)
    finger_q, keypoints, contact = ds.finger_q.copy(), ds.hand_keypoints.copy(), ds.contact.copy()
    manifest = dict(ds.manifest)
    per_clip = [dict(c) for c in manifest.get("clips", [{} for _ in range(len(ds.clip_start))])]
    manifest["rebase"] = {"skills": list(skills), "blend": int(blend), "success_obj_pos": term.success_obj_pos}
    t0 = time.time()
    sims, errs = open_loop_fingers(ds, env_cfg, idx, max_worlds) if len(idx) else ([], [])
    for c, sim, err in zip(idx, sims, errs, strict=True):
        rows = slice(int(ds.clip_start[c]), int(ds.clip_start[c] + ds.clip_len[c]))
        orig = ds.finger_q[rows].astype(np.float64)
        new, lost = rebased_fingers(orig, sim, err[:, 0], term.success_obj_pos, blend, term.min_steps_before_fail)
        wp, wq = ds.wrist_pos[rows].astype(np.float64), ds.wrist_quat[rows].astype(np.float64)
        bp, br = hg.bodies(wp, wq, new)
        finger_q[rows] = new
        keypoints[rows] = hg.keypoints(bp, br)
        contact[rows] = hg.contacts(bp, br, obj, ds.obj_pos[rows], ds.obj_quat[rows], threshold)
        rms = lambda a: float(np.sqrt(np.mean((sim - a) ** 2)))  # noqa: E731
        per_clip[c]["rebase"] = {"frames": int(len(new) if lost is None else lost), "lost_at": lost,
                                 "gap_before": rms(orig), "gap_after": rms(new)}
    if log is not None and len(idx):
        before = np.mean([per_clip[c]["rebase"]["gap_before"] for c in idx])
        after = np.mean([per_clip[c]["rebase"]["gap_after"] for c in idx])
        kept = sum(per_clip[c]["rebase"]["lost_at"] is None for c in idx)
        log(f"rebased {len(idx)} clips ({time.time() - t0:.0f} s): {kept} tracked to the end; simulated-to-reference "
            f"finger gap {before:.3f} -> {after:.3f} rad RMS")
    manifest["clips"] = per_clip
    return dataclasses.replace(ds, finger_q=finger_q.astype(ds.finger_q.dtype), hand_keypoints=keypoints.astype(ds.hand_keypoints.dtype),
                               contact=contact.astype(ds.contact.dtype), manifest=manifest)


def main(argv=None) -> int:
    p = ArgumentParser(prog="python -m hot_warp.rebase", description=__doc__, formatter_class=DocFormatter)
    p.add_argument("data", help="dataset folder: one split (has manifest.json) or a folder with train/ and test/")
    p.add_argument("--out", required=True, help="output folder (same layout as DATA)")
    p.add_argument("--skills", default=DEFAULT_SKILLS, help="comma-separated skills whose clips are rebased")
    p.add_argument("--blend", type=int, default=10, help="frames back to the original reference after the object is lost")
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    p.add_argument("--max-worlds", type=int, default=1024, help="worlds (clips) per simulated batch")
    a = p.parse_args(argv)
    if a.blend < 0 or a.max_worlds < 1:
        raise SystemExit("error: --blend must be >= 0 and --max-worlds >= 1")
    splits, datasets = load_splits(a.data)
    skills = [s for s in a.skills.split(",") if s]
    joint = datasets[0] if len(datasets) == 1 else concat(datasets)
    env_cfg = EnvConfig(hand=joint.manifest["hand"], obj=joint.manifest["object"], device=a.device)
    print(f"{a.data}: {len(joint.clip_start)} clips", file=sys.stderr)
    try:
        out_ds = rebase_dataset(joint, env_cfg, skills, a.blend, a.max_worlds, log=lambda m: print(m, file=sys.stderr))
    except ValueError as e:
        raise SystemExit(f"error: {a.data}: {e}") from None
    with output_dir(a.out) as tmp:
        for (name, _), out in zip(splits, split_back(out_ds, datasets, ("finger_q", "hand_keypoints", "contact"), "rebase"), strict=True):
            out.save(os.path.join(tmp, name) if name else tmp)
            print(f"{os.path.join(a.out, name) if name else a.out}: "
                  f"{sum('rebase' in c for c in out.manifest['clips'])} clips rebased")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
