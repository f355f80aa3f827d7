"""Teacher runs as small folders for a GPU call's carry: each run's config.json and its newest checkpoint with the
actor's weights alone (what hot_warp.distill loads; no critic, no optimizer state), under OUT/<run name>.

Usage:
    python bench/gpu/pack_teachers.py runs/grasp_teacher_s23 runs/move_teacher_s23 runs/place_teacher_s24 --out .gpu/teachers
"""

import argparse
import os
import shutil
import sys

import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

from hot_warp.runs import latest_checkpoint  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", help="teacher run folders (hot_warp.train)")
    p.add_argument("--out", required=True, help="folder that gets one sub-folder per run")
    args = p.parse_args(argv)

    for run in args.runs:
        ckpt = latest_checkpoint(run)
        if ckpt is None or not os.path.isfile(os.path.join(run, "config.json")):
            raise SystemExit(f"error: {run}: not a training run (needs config.json and a model_*.pt)")
        state = torch.load(ckpt, weights_only=True, map_location="cpu")
        key = "actor_state_dict" if "actor_state_dict" in state else "student_state_dict"
        if key not in state:
            raise SystemExit(f"error: {ckpt}: no actor weights")
        dest = os.path.join(args.out, os.path.basename(os.path.normpath(run)))
        os.makedirs(dest, exist_ok=True)
        for old in os.listdir(dest):
            if old.startswith("model_") and old.endswith(".pt"):
                os.remove(os.path.join(dest, old))
        shutil.copy(os.path.join(run, "config.json"), dest)
        out = os.path.join(dest, os.path.basename(ckpt))
        torch.save({key: state[key], "iter": state.get("iter")}, out + ".tmp")
        os.replace(out + ".tmp", out)
        print(f"{run} -> {out} ({os.path.getsize(out) / 1e6:.1f} MB, iteration {state.get('iter')})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
