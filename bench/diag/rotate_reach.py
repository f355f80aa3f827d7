"""Does random finger motion ever turn the held object about its rotation axis? (CPU, Rotate clips)

    python bench/diag/rotate_reach.py DATA_SPLIT [--noise 0,0.1,0.3,0.6] [--hold 10 | --ar 10] [--seeds 2] [--num-envs 120]

PPO explores with noise on the actions; if no noise turns the object in the hand, there is nothing for it to
reinforce. Each Rotate clip of ``DATA_SPLIT`` is rolled out from frame 0 (eval settings: perturbation 0.3, no
pushes) with the wrist on the reference (``wrist_around_reference``) and the finger PD targets at the reference's
plus a random offset ``s · u``, ``u`` uniform in [-1, 1] per finger DoF, redrawn every ``--hold`` frames
(``finger_residual`` = s; s = 0 is Open-Loop with the wrist around the reference). With ``--ar K`` the offsets are
instead Gaussian of std s, AR(1)-correlated over K frames: the training's noise under ``--exploration-frames K`` is
s = 0.0275 (std 0.055 × finger residual scale 0.5). Per noise level it prints, over
the rollouts:

* the twist: the object's rotation about its declared axis (object frame) relative to its first frame, max |twist|
  over the frames where it is still held (E_op < 5 cm, no failure), as median / p90 / max [deg];
* the share of rollouts that reach a twist of 10° and 20° while held, and the share that fail (drop it);
* the reference's max |twist| for comparison, and the E_or of the rollout (mean over tracked frames) [deg].
"""

import argparse

import numpy as np
import torch

from hot_warp.config import EnvConfig
from hot_warp.eval import make_eval_env, rollout_batches
from hot_warp.exploration import CorrelatedGaussianDistribution
from hot_warp.hop.clips import ClipDataset
from hot_warp.hop.skills import ObjectModel, quat_conj, quat_mul
from hot_warp.train import select_skills


def twist_deg(q0: np.ndarray, q: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Signed rotation [deg] of ``q0⁻¹ q`` about ``axis`` (the twist of a swing-twist split), xyzw, batched."""
    r = quat_mul(quat_conj(q0), q)
    return np.degrees(2.0 * np.arctan2(r[..., :3] @ axis, r[..., 3]))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("data")
    p.add_argument("--noise", default="0,0.1,0.3,0.6", help="finger offset scales s [rad]")
    p.add_argument("--hold", type=int, default=10, help="frames each random offset is held")
    p.add_argument("--ar", type=float, default=0.0,
                   help="instead of uniform offsets held --hold frames: Gaussian offsets of std s, AR(1)-correlated over "
                        "this many frames (hot_warp.exploration, the noise of train --exploration-frames); 0: off")
    p.add_argument("--hand", default="mano")
    p.add_argument("--object", default="bottle")
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--num-envs", type=int, default=120)
    a = p.parse_args()
    ds = select_skills(ClipDataset.load(a.data), ["rotate"])
    axis = np.asarray(ObjectModel.load(a.object).rotation_axis[1], dtype=np.float64)
    axis /= np.linalg.norm(axis)
    n_clips = len(ds.clip_start)
    ref_twist = np.array([np.abs(twist_deg(ds.obj_quat[s][None].astype(np.float64), ds.obj_quat[s:s + L].astype(np.float64), axis)).max()
                          for s, L in zip(ds.clip_start, ds.clip_len, strict=True)])
    print(f"{n_clips} Rotate clips x {a.seeds} seeds; reference max |twist| median {np.median(ref_twist):.1f}°, "
          f"max {ref_twist.max():.1f}°")
    print("| finger offset s [rad] | max |twist| held: median / p90 / max [deg] | >= 10° | >= 20° | failed | E_or [deg] |")
    print("|---|---|---|---|---|---|")
    rng = np.random.default_rng(0)
    for s in (float(x) for x in a.noise.split(",")):
        cfg = EnvConfig(hand=a.hand, obj=a.object, device="cpu")
        cfg.action.wrist_around_reference = True
        cfg.action.finger_residual = max(s, 1e-6)
        env = make_eval_env(cfg, ds, min(a.num_envs, n_clips * a.seeds), 0.3)
        n, bpw, ob, D = env.num_envs, env.bodies_per_world, env.obj_body, env.num_fingers
        best, failed, e_or = [], [], []
        for batch, _, steps in rollout_batches(env, list(range(n_clips)), a.seeds):
            T = int(steps[:len(batch)].max())
            q0 = None
            tw = np.zeros(n)
            alive = np.ones(n, dtype=bool)
            dropped = np.zeros(n, dtype=bool)
            eor_sum, eor_n = np.zeros(n), np.zeros(n)
            act = torch.zeros(n, 6 + D)
            if a.ar > 0.0:
                ar = CorrelatedGaussianDistribution(6 + D, correlation_frames=a.ar, correlated_from=6, init_std=1.0, learn_std=False)
                ar.update(torch.zeros(n, 6 + D))
            for t in range(T):
                if a.ar > 0.0:
                    act[:, 6:] = ar.sample()[:, 6:]
                elif t % a.hold == 0:
                    act[:, 6:] = torch.from_numpy(rng.uniform(-1.0, 1.0, size=(n, D)).astype(np.float32))
                _, _, done, info = env.step(act, open_loop=False)
                q = env.state_0.body_q.numpy().reshape(n, bpw, 7)[:, ob, 3:].astype(np.float64)
                if q0 is None:
                    q0 = q.copy()
                m = info["metrics"].cpu().numpy()
                d = done.cpu().numpy().astype(bool)
                to = info["time_outs"].cpu().numpy().astype(bool)
                live = alive & (t < steps)
                # a world that is done this step has been reset inside it: its body_q is the next episode's
                held = live & ~d & (m[:, 0] < cfg.termination.success_obj_pos)
                tw[held] = np.maximum(tw[held], np.abs(twist_deg(q0[held], q[held], axis)))
                eor_sum[live] += np.degrees(m[live, 1])
                eor_n[live] += 1
                f = live & ((d & ~to) | info["nonfinite"].cpu().numpy().astype(bool))  # failed: dropped it
                dropped |= f
                alive &= ~f
            k = len(batch)
            best.append(tw[:k])
            failed.append(dropped[:k])
            e_or.append(eor_sum[:k] / np.maximum(eor_n[:k], 1))
        b, f, e = np.concatenate(best), np.concatenate(failed), np.concatenate(e_or)
        print(f"| {s:g} | {np.median(b):.1f} / {np.percentile(b, 90):.1f} / {b.max():.1f} | {100 * (b >= 10).mean():.0f}% | "
              f"{100 * (b >= 20).mean():.0f}% | {100 * f.mean():.0f}% | {e.mean():.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
