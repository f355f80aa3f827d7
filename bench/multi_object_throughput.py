"""Multi-object env throughput: env-steps/s of one TrackingEnv over several objects against one-object envs.

Usage:
    python bench/multi_object_throughput.py --objects bottle,cube --worlds 64 --steps 60 --device cpu \\
        --json /tmp/multi_object.json
    python bench/multi_object_throughput.py --objects bottle,box,hammer,sword --scene held --worlds 4096 \\
        --device cuda --json bench/results/multi_object_throughput.json

For N worlds it builds, per object, a one-object env of N worlds and, once, the env of N worlds over all the objects
(round-robin), each on the same clips; steps each Open-Loop (the first steps, with compilation and graph capture,
are timed apart) and reports env-steps/s: per second of this process's CPU time on the CPU device (Warp's CPU
launches run in the calling thread, so a machine shared with other jobs does not inflate it; ``wall_step_ms`` has
the wall clock too), per wall-clock second on CUDA. ``expected`` is the one-object envs' step time weighted by each object's
share of the worlds, ``overhead = t_multi / t_expected - 1``: what sharing one model costs beyond the objects'
own physics. ``--repeats`` interleaves the envs that many times and keeps each one's fastest run (a shared machine).

Scenes (``--scene``): ``hover``, an open hand moving 5 cm in the air beside the object resting on the table (no
hand-object contact); ``held``, the embedded MANO/bottle grasps (``hop/data/grasps_mano_bottle``) placed on each
object, which moves 12 cm in the air (hand-object contacts; a grasp that does not fit an object drops it, the same in
both envs). Writes the records to ``--json`` (a list, merged by objects/scene/worlds/device) and a markdown table beside.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import time

import numpy as np
import warp as wp

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from hot_warp.assets.hand_spec import keypoint_positions  # noqa: E402
from hot_warp.assets.library import load_hand_spec, object_meta  # noqa: E402
from hot_warp.config import EnvConfig  # noqa: E402
from hot_warp.constants import REPO_ROOT  # noqa: E402
from hot_warp.env import TrackingEnv  # noqa: E402
from hot_warp.hop.grasp_set import GraspSet  # noqa: E402
from hot_warp.rotations import quat_mul, quat_rotate  # noqa: E402


def hover_clips(hand: str, obj: str, frames: int = 60, num_clips: int = 4) -> dict:
    """The open hand moving 5 cm in the air beside the object resting on the table, one clip per y offset."""
    spec, meta = load_hand_spec(hand), object_meta(obj)
    clips = []
    for c in range(num_clips):
        wp_ = np.stack([-0.35 + np.linspace(0.0, 0.05, frames), np.full(frames, 0.05 * c), np.full(frames, 0.2)], axis=1)
        wq = np.tile([0.0, 0.0, 0.0, 1.0], (frames, 1))
        lo = np.array([d.lower for d in spec.finger_dofs])
        hi = np.array([d.upper for d in spec.finger_dofs])
        fq = np.clip(np.zeros((frames, spec.num_finger_dofs)), lo, hi)
        clips.append(dict(wrist_pos=wp_, wrist_quat=wq, finger_q=fq, hand_keypoints=keypoint_positions(spec, wp_, wq, fq),
                          obj_pos=np.tile([0.0, 0.0, float(meta["rest_height"])], (frames, 1)), obj_quat=wq.copy(),
                          contact=np.zeros((frames, len(spec.fingertips)), dtype=bool)))
    return _dataset(clips, "freemove", obj)


def held_clips(hand: str, obj: str, frames: int = 60, num_clips: int = 4) -> dict:
    """The embedded MANO/bottle grasps on ``obj``, which moves 12 cm in the air (every fingertip labelled in contact)."""
    if hand != "mano":
        raise SystemExit("error: --scene held uses the embedded MANO grasps (--hand mano)")
    grasps = GraspSet.load(os.path.join(REPO_ROOT, "hop", "data", "grasps_mano_bottle"))
    spec = load_hand_spec(hand)
    s = 0.5 - 0.5 * np.cos(np.linspace(0.0, np.pi, frames))
    obj_pos = np.stack([0.12 * s, np.zeros(frames), np.full(frames, 0.30)], axis=1)
    obj_quat = np.tile([0.0, 0.0, 0.0, 1.0], (frames, 1))
    clips = []
    for g in np.nonzero(grasps.held)[0][:num_clips]:
        wrist_pos = obj_pos + quat_rotate(obj_quat, np.broadcast_to(grasps.wrist_pos[g], (frames, 3)))
        wrist_quat = quat_mul(obj_quat, np.broadcast_to(grasps.wrist_quat[g], (frames, 4)))
        fq = np.broadcast_to(grasps.finger_q[g], (frames, spec.num_finger_dofs))
        clips.append(dict(wrist_pos=wrist_pos, wrist_quat=wrist_quat, finger_q=fq,
                          finger_target=np.broadcast_to(grasps.finger_target[g], fq.shape), obj_pos=obj_pos, obj_quat=obj_quat,
                          hand_keypoints=keypoint_positions(spec, wrist_pos, wrist_quat, fq),
                          contact=np.ones((frames, len(spec.fingertips)), dtype=bool)))
    return _dataset(clips, "move", obj)


def _dataset(clips: list, skill: str, obj: str) -> dict:
    keys = clips[0].keys()
    ds = {k: np.concatenate([c[k] for c in clips]).astype(bool if k == "contact" else np.float32) for k in keys}
    n = len(clips[0]["wrist_pos"])
    ds.update(clip_start=np.arange(len(clips)) * n, clip_len=np.full(len(clips), n), skill_id=np.zeros(len(clips), dtype=np.int32),
              skills=[skill], object=obj)
    return ds


def time_env(env, steps: int, warmup: int) -> tuple[float, float, float]:
    """(first steps [s], wall seconds per step, process CPU seconds per step): ``warmup`` Open-Loop steps (compile,
    capture), then ``steps`` timed."""
    env.reset()
    t0 = time.perf_counter()
    for _ in range(warmup):
        env.step(open_loop=True)
    wp.synchronize_device(env.device)
    first = time.perf_counter() - t0
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        env.step(open_loop=True)
    wp.synchronize_device(env.device)
    return first, (time.perf_counter() - t0) / steps, (time.process_time() - c0) / steps


def device_label(device: str) -> str:
    d = wp.get_device(device)
    return d.name if d.is_cuda else f"cpu ({platform.machine()}, {os.cpu_count()} cores)"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--objects", default="bottle,cube", help="comma-separated objects")
    ap.add_argument("--hand", default="mano")
    ap.add_argument("--scene", choices=("hover", "held"), default="hover")
    ap.add_argument("--worlds", default="64", help="comma-separated world counts")
    ap.add_argument("--steps", type=int, default=60, help="timed steps per env and repeat")
    ap.add_argument("--warmup", type=int, default=3, help="steps before timing (compile, CUDA graph capture)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--json", default="/tmp/hot_warp_bench/multi_object_throughput.json")
    args = ap.parse_args(argv)

    wp.config.quiet = True
    objects = tuple(o.strip() for o in args.objects.split(",") if o.strip())
    if len(objects) < 2:
        raise SystemExit("error: --objects needs at least two objects")
    make = hover_clips if args.scene == "hover" else held_clips
    clips = {o: make(args.hand, o) for o in objects}
    records = []
    for n in (int(x) for x in args.worlds.split(",")):
        base = dict(hand=args.hand, num_envs=n, device=args.device, perturb_scale=0.0)
        envs = {o: TrackingEnv(EnvConfig(obj=o, **base), clips[o]) for o in objects}
        t0 = time.perf_counter()
        envs["multi"] = TrackingEnv(EnvConfig(objects=objects, **base), [clips[o] for o in objects])
        build_multi = time.perf_counter() - t0
        share = np.bincount(envs["multi"].world_object, minlength=len(objects)) / n
        wall = {k: np.inf for k in envs}
        cpu = {k: np.inf for k in envs}
        first = {}
        for r in range(args.repeats):
            for k, env in envs.items():
                f, t, c = time_env(env, args.steps, args.warmup if r == 0 else 1)
                first.setdefault(k, f)
                wall[k], cpu[k] = min(wall[k], t), min(cpu[k], c)
        # on the CPU, Warp's launches run in this process's thread: its CPU time is the work, whatever else shares the
        # cores; on CUDA the wall clock
        best = wall if wp.get_device(args.device).is_cuda else cpu
        expected = float(sum(share[i] * best[o] for i, o in enumerate(objects)))
        rec = {"objects": list(objects), "hand": args.hand, "scene": args.scene, "worlds": n, "device": device_label(args.device),
               "date": datetime.date.today().isoformat(), "steps": args.steps, "repeats": args.repeats,
               "clock": "wall" if best is wall else "process_cpu",
               "env_steps_per_s": {k: n / t for k, t in best.items()}, "step_ms": {k: 1e3 * t for k, t in best.items()},
               "wall_step_ms": {k: 1e3 * t for k, t in wall.items()}, "cpu_step_ms": {k: 1e3 * t for k, t in cpu.items()},
               "first_steps_s": first, "expected_multi_step_ms": 1e3 * expected, "overhead": best["multi"] / expected - 1.0,
               "build_multi_s": build_multi, "converted_colliders": [list(c) for c in envs["multi"].converted_colliders],
               "command": "python bench/multi_object_throughput.py " + " ".join(argv if argv is not None else sys.argv[1:]),
               "versions": {"warp": wp.__version__}}
        print(json.dumps({k: rec[k] for k in ("worlds", "env_steps_per_s", "expected_multi_step_ms", "overhead")}), flush=True)
        records.append(rec)
        del envs
    os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
    old = json.load(open(args.json)) if os.path.exists(args.json) else []
    key = lambda r: (tuple(r["objects"]), r["hand"], r["scene"], r["worlds"], r["device"])  # noqa: E731
    merged = {key(r): r for r in old}
    merged.update({key(r): r for r in records})
    out = sorted(merged.values(), key=key)
    with open(args.json, "w") as f:
        json.dump(out, f, indent=1)
    lines = ["| objects | scene | worlds | device | clock | one-object env-steps/s | multi env-steps/s | overhead |", "|---|---|---|---|---|---|---|---|"]
    for r in out:
        singles = ", ".join(f"{o} {r['env_steps_per_s'][o]:.0f}" for o in r["objects"])
        lines.append(f"| {'+'.join(r['objects'])} | {r['scene']} | {r['worlds']} | {r['device']} | {r.get('clock', 'wall')} | {singles} | "
                     f"{r['env_steps_per_s']['multi']:.0f} | {100 * r['overhead']:+.1f}% |")
    with open(os.path.splitext(args.json)[0] + ".md", "w") as f:
        f.write("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
