"""How the object leaves the hand: Open-Loop rollouts without failure resets, the object's pose in the wrist frame
compared with its first frame (slip), per rollout. A rollout *drops* the object when the slip exceeds 5 cm. Variants
change one thing at a time on the same clips:

* ``--freeze-keys K1,K2 --freeze F``: hold those reference arrays at frame F of every clip (all of them: a clip that
  does not move; ``wrist_quat`` only: translation alone; ``wrist_pos`` only: rotation alone);
* ``--yaw DEG``: the whole clip turned about the vertical (physics is the same up to the wrist joint's Euler axes);
* ``--substeps N``, ``--gap M``: the physics step and the contact band (``SolverConfig.contact_gap``).

Usage: python bench/diag/slip_trace.py CHECKPOINT TEST_DIR [--perturb 0] [--freeze-keys ...] [--yaw 90] [--substeps 4]
"""
import dataclasses
import os
import sys
import time

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from move_failures import eval_env, probe_args, saved_env_config  # noqa: E402

from hot_warp.hop.clips import ClipDataset  # noqa: E402
from hot_warp.rotations import pose_inv, pose_mul, quat_angle  # noqa: E402
from hot_warp.runs import select_skills  # noqa: E402

ARRAYS = ("wrist_pos", "wrist_quat", "finger_q", "finger_target", "hand_keypoints", "obj_pos", "obj_quat", "contact")


def variant(ds, a):
    """The clips as the flags change them."""
    if a.yaw:
        rz = Rotation.from_euler("z", a.yaw, degrees=True)
        turn = lambda x: rz.apply(x.reshape(-1, 3)).reshape(x.shape).astype(x.dtype)  # noqa: E731
        rot = lambda q: (rz * Rotation.from_quat(q)).as_quat().astype(q.dtype)  # noqa: E731
        ds = dataclasses.replace(ds, wrist_pos=turn(ds.wrist_pos), obj_pos=turn(ds.obj_pos), hand_keypoints=turn(ds.hand_keypoints),
                                 wrist_quat=rot(ds.wrist_quat), obj_quat=rot(ds.obj_quat))
    if a.freeze_keys:
        arrays = {}
        for k in a.freeze_keys.split(","):
            if k not in ARRAYS:
                raise SystemExit(f"error: --freeze-keys: unknown array '{k}' (one of {', '.join(ARRAYS)})")
            x = getattr(ds, k).copy()
            for c in range(len(ds.clip_start)):
                s, L = int(ds.clip_start[c]), int(ds.clip_len[c])
                x[s:s + L] = x[s + min(a.freeze, L - 1)]
            arrays[k] = x
        ds = dataclasses.replace(ds, **arrays)
    return ds


def main():
    ap = probe_args(__doc__, seeds=1)
    ap.add_argument("--perturb", type=float, default=0.0, help="initial-state perturbation scale (eval: 0.3)")
    ap.add_argument("--freeze-keys", default="", help=f"reference arrays to hold fixed ({', '.join(ARRAYS)}, or all)")
    ap.add_argument("--freeze", type=int, default=0, help="the frame they are held at")
    ap.add_argument("--yaw", type=float, default=0.0, help="turn every clip about the vertical [deg]")
    ap.add_argument("--substeps", type=int, default=None)
    ap.add_argument("--gap", type=float, default=None, help="SolverConfig.contact_gap [m]")
    ap.add_argument("--wrist-armature", default=None, help="SolverConfig.wrist_armature [kg·m²] ('none': the asset's, 0; default: the run's)")
    a = ap.parse_args()
    if a.freeze_keys == "all":
        a.freeze_keys = ",".join(ARRAYS)
    base = select_skills(ClipDataset.load(a.data), a.skills.split(","))
    ds = variant(base, a)
    n = len(ds.clip_start)
    cfg = saved_env_config(a.checkpoint, a.device)
    cfg.termination.fail_obj_pos = cfg.termination.fail_hand = 1.0e3  # no failure resets: follow each drop to the end
    if a.substeps is not None:
        cfg.substeps = a.substeps
    if a.gap is not None:
        cfg.solver.contact_gap = a.gap
    if a.wrist_armature is not None:
        cfg.solver.wrist_armature = None if a.wrist_armature == "none" else float(a.wrist_armature)
    a.seeds = 1
    env = eval_env(cfg, ds, a, a.perturb)
    nw, nb = env.num_envs, env.bodies_per_world
    clips = (np.arange(nw) % n).astype(np.int32)
    env.seed = 1000
    env.reset(clips=clips, frames=0)
    lens = env.ref.host["clip_len"][clips] - 1

    def rel_pose():
        bq = env.state_0.body_q.numpy().reshape(nw, nb, 7).copy()  # copy: on the CPU device numpy() is a view
        return pose_mul(*pose_inv(bq[:, 0, :3], bq[:, 0, 3:]), bq[:, env.obj_body, :3], bq[:, env.obj_body, 3:])

    p0, q0 = rel_pose()
    slip = np.zeros((int(lens.max()), nw))
    turn = np.zeros_like(slip)
    tips = np.zeros_like(slip)
    t0 = time.time()
    for t in range(int(lens.max())):
        env.step(None, open_loop=True)
        p, q = rel_pose()
        slip[t] = np.linalg.norm(p - p0, axis=1)
        turn[t] = np.degrees(quat_angle(q, q0))
        tips[t] = env.tip_contact.numpy().sum(1)
    live = np.arange(slip.shape[0])[:, None] < lens[None, :]
    max_slip = np.where(live, slip, 0.0).max(0)
    drop = max_slip > 0.05
    onset = [int(np.argmax(slip[:, i] > 0.01)) for i in np.where(drop)[0]]
    pitch = np.array([np.degrees(np.abs(Rotation.from_quat(base.wrist_quat[int(base.clip_start[c]):int(base.clip_start[c] + base.clip_len[c])])
                                        .as_euler("XYZ")[:, 1])).max() for c in clips])
    print(f"drops (slip > 5 cm): {drop.sum()}/{nw}, clips {sorted(clips[drop].tolist())}")
    print(f"   max slip median {100 * np.median(max_slip):.1f} cm; slip > 1 cm from frame (median) {np.median(onset) if onset else float('nan'):.0f}; "
          f"max turn in the hand median {np.median(np.where(live, turn, 0).max(0)[drop]) if drop.any() else float('nan'):.0f} deg (drops)")
    print(f"   tips in contact, mean: held {tips[:, ~drop][live[:, ~drop]].mean():.2f}, "
          f"drops {tips[:, drop][live[:, drop]].mean() if drop.any() else float('nan'):.2f}")
    print(f"   wrist pitch (intrinsic XYZ), max |.| median: drops {np.median(pitch[drop]) if drop.any() else float('nan'):.1f} deg, held {np.median(pitch[~drop]):.1f} deg")
    print(f"   contacts now {int(env.solver.mjw_data.nacon.numpy()[0]) if hasattr(env.solver, 'mjw_data') else -1}, "
          f"overflowing world-steps {int(env.overflow_count.numpy()[0])}; {time.time() - t0:.1f} s for {slip.shape[0]} steps")


if __name__ == "__main__":
    main()
