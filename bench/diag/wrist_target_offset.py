"""Does a policy command its wrist lag, or does the drive lag behind the command?

The wrist target accumulates the policy's residual actions (kernels/action.py), so a bias in them drifts the
target away from the reference. Per tenth of the clip, over the rollouts of ``hot_warp.eval`` (same env, seeds and
perturbations as ``bench/diag/move_failures.py``): the distance of the commanded wrist target from the reference's
next wrist position (``offset``), its component along the clip's overall wrist motion (``along``: negative = behind
the motion), and the simulated wrist's error (``e_wp``), in cm.

Usage: python bench/diag/wrist_target_offset.py CHECKPOINT TEST_DIR [--skills place] [--seeds 2] [--device cpu]
"""
import numpy as np
import torch

from hot_warp.evaluation import env_obs, rollout_batches

from move_failures import checkpoint_probe  # noqa: I001  (the diag folder is on sys.path)


def profile(env, clip_ids, seeds, policy):
    """Per tenth of the clip: mean offset, along-motion offset and e_wp [m], pooled over the steps of live rollouts."""
    host = env.ref.host
    ref_pos = host["wrist_pos"]
    starts, lens = host["clip_start"], host["clip_len"]
    n = env.num_envs
    acc = np.zeros((3, 10))
    cnt = np.zeros(10)
    for batch, clips, steps in rollout_batches(env, clip_ids, seeds):
        motion = ref_pos[starts[clips] + lens[clips] - 1] - ref_pos[starts[clips]]
        direction = motion / np.maximum(np.linalg.norm(motion, axis=1, keepdims=True), 1e-6)
        alive = np.ones(n, dtype=bool)
        alive[len(batch):] = False
        for t in range(int(steps[:len(batch)].max())):
            with torch.inference_mode():
                a = policy(env_obs(env)) if policy is not None else None
            frame = env.env_frame.numpy().copy()
            _, _, done, info = env.step(a, open_loop=policy is None)
            target = env.wrist_target_pos.numpy()
            nxt = np.minimum(frame + 1, starts[clips] + lens[clips] - 1)
            off = target - ref_pos[nxt]
            ewp = info["metrics"].cpu().numpy()[:, 3]
            d = done.cpu().numpy().astype(bool)  # a finished world (failure or end of clip) was reset: skip its step
            act = alive & (t < steps) & ~d
            k = np.minimum(9, (10 * t) // np.maximum(steps, 1))
            for i in np.nonzero(act)[0]:
                acc[:, k[i]] += (np.linalg.norm(off[i]), off[i] @ direction[i], ewp[i])
                cnt[k[i]] += 1
            alive &= ~d
    return acc / np.maximum(cnt, 1)


def main():
    a, ds, env, policy = checkpoint_probe(__doc__, skills="place")
    prof = profile(env, list(range(len(ds.clip_start))), a.seeds, policy)
    print("| cm, per tenth of the clip | " + " | ".join(str(k + 1) for k in range(10)) + " |")
    print("|---|" + "---|" * 10)
    for name, row in zip(("target offset", "along the motion", "e_wp (simulated wrist)"), prof):
        print(f"| {name} | " + " | ".join(f"{100 * v:.2f}" for v in row) + " |")


if __name__ == "__main__":
    main()
