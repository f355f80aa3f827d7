"""Held grasps and Grasp/Move/Place clips for every object of the split (hot_warp/assets/split.py), in one process.

The steps of ``python -m hot_warp.hop synth`` per object (``hop/synth.py``), in two passes so that a call that runs
out of time has done the GPU-only part first:

1. grasps, object by object: ``--count`` candidates × ``--steps`` steps (``synthesize_grasps``), the geometry gate,
   the hold test with its verification re-test and force-closure gate (``filter_grasps``); ``--keep-grasps`` of the
   held grasps, spread over the set, are written as ``DATA/grasps/grasps_<hand>_<object>`` (the layout of hop/data). An object whose set exists there is skipped;
   with ``--embedded`` a set shipped as hop/data/grasps_<hand>_<object> is copied instead of synthesised.
2. clips, object by object: rest poses and ``--clips`` Grasp/Move/Place clips from the held grasps into
   ``DATA/<object>/{train,test}`` (``synthesize_dataset``; skipped where ``test/manifest.json`` exists).

After each object, OUT gets ``summary.json`` / ``summary.md`` (one record per object: candidates, gated, held, times,
clips) and ``grasps.tar`` (every held set and rest-pose cache so far): what a call that is stopped still returns.
No new step starts when less time is left of ``--time-limit`` than 1.2 × the longest such step so far (at first 20 s
for an object's grasps, 10 s for its clips).

Usage:
    python bench/gpu/objects.py --device cuda --count 2048 --out $OUT/objects --time-limit 500
    python bench/gpu/objects.py --device cpu --objects cube,pb_blob --count 32 --clips 12 --data /tmp/od --out /tmp/o
    python bench/gpu/objects.py --device cuda --objects bowl --no-embedded --ground-for bowl --out $OUT/objects
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import shutil
import sys
import tarfile
import time

import warp as wp

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

from hot_warp.assets.library import object_meta  # noqa: E402
from hot_warp.assets.split import TRAIN_OBJECTS, split_objects  # noqa: E402
from hot_warp.cli import output_dir  # noqa: E402
from hot_warp.hop.clips import ClipDataset  # noqa: E402
from hot_warp.hop.grasp_filter import filter_grasps  # noqa: E402
from hot_warp.hop.grasp_synthesis import SynthesisConfig, synthesize_grasps  # noqa: E402
from hot_warp.hop.synth import (  # noqa: E402
    SynthConfig,
    embedded_grasps,
    gate_grasps,
    ground_terms,
    hold_config,
    quiet_warp,
    synthesize_dataset,
)
from hot_warp.progress import QuietAction  # noqa: E402


def _counts(default: int, overrides: list[str]) -> dict:
    out = {}
    for item in overrides:
        name, _, value = item.partition("=")
        if not value.isdigit() or int(value) < 1:
            raise SystemExit(f"error: --count-for {item}: expected OBJECT=N with N >= 1")
        out[name] = int(value)
    return {"default": default, **out}


def _device_name(device: str) -> str:
    d = wp.get_device(device)
    return d.name if d.is_cuda else "cpu"


def _cell(record: dict, col: str) -> str:
    """A summary.md cell; a step that did not run shows why ("no time", "no held grasps") under held / clips_train."""
    value = record.get(col, record.get({"held": "grasps", "clips_train": "clips"}.get(col, ""), ""))
    return " ".join(f"{k} {n}" for k, n in value.items()) if isinstance(value, dict) else str(value)


class Run:
    """The per-object records and the files of OUT, rewritten after every step."""

    def __init__(self, args):
        self.args, self.t0 = args, time.time()
        self.path = os.path.join(args.data, "summary.json")  # beside the data: a later call's OUT starts empty
        self.records = {}
        if os.path.exists(self.path):  # a second call on the same machine continues the records
            with open(self.path) as f:
                self.records = {r["object"]: r for r in json.load(f)["objects"]}
        self.longest = {"grasps": 20.0, "clips": 10.0}  # [s] until a step has been timed: an H200's estimate (bench/gpu/README.md)

    def left(self) -> float:
        return self.args.time_limit - (time.time() - self.t0) if self.args.time_limit > 0 else float("inf")

    def has_time(self, step: str) -> bool:
        return self.left() > 1.2 * self.longest[step]

    def record(self, obj: str, **fields) -> None:
        r = self.records.setdefault(obj, {"object": obj})
        r.update(fields)
        self.write()

    def write(self) -> None:
        a = self.args
        rows = [self.records[o] for o in a.objects if o in self.records]
        with open(self.path + ".tmp", "w") as f:
            json.dump({"device": a.device_name, "hand": a.hand, "count": a.counts, "steps": a.steps, "contacts": a.contacts,
                       "gate": a.gate, "clips": a.clips, "skills": a.skills, "seed": a.seed, "objects": rows}, f, indent=1)
        os.replace(self.path + ".tmp", self.path)
        shutil.copy(self.path, os.path.join(a.out, "summary.json"))
        cols = ("object", "split", "source", "candidates", "gated", "held", "kept", "grasp_s", "rest_poses", "clips_train", "clips_test",
                "clips_per_skill", "clips_s")
        lines = [f"# Held grasps and clips per object ({a.device_name}, {a.hand}, {a.steps} steps, gate {a.gate}, verified)", "",
                 "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
        lines += ["| " + " | ".join(_cell(r, c) for c in cols) + " |" for r in rows]
        with open(os.path.join(a.out, "summary.md"), "w") as f:
            f.write("\n".join(lines) + "\n")
        tmp = os.path.join(a.out, "grasps.tar.tmp")
        with tarfile.open(tmp, "w") as tar:
            for d in sorted(glob.glob(os.path.join(a.data, "grasps", f"grasps_{a.hand}_*"))):
                tar.add(d, arcname=os.path.join("grasps", os.path.basename(d)))
            for o in a.objects:
                for npz in sorted(glob.glob(os.path.join(a.data, o, "rest_poses_*.npz"))):
                    tar.add(npz, arcname=os.path.join("rest_poses", os.path.basename(npz)))
        os.replace(tmp, os.path.join(a.out, "grasps.tar"))


def grasps_pass(run: Run, obj: str) -> None:
    """Synthesise, gate and hold-test the candidates of one object; write its held grasps."""
    a = run.args
    dest = os.path.join(a.data, "grasps", f"grasps_{a.hand}_{obj}")
    if os.path.exists(os.path.join(dest, "manifest.json")):
        print(f"== {obj}: grasps kept ({dest})", flush=True)
        return
    shipped = embedded_grasps(a.hand, obj) if a.embedded else None
    if shipped:
        shutil.copytree(shipped, dest)
        with open(os.path.join(dest, "manifest.json")) as f:
            m = json.load(f)
        run.record(obj, grasps="embedded", candidates=m["count"], held=m["num_held"])
        print(f"== {obj}: grasps from {shipped} ({m['num_held']} held)", flush=True)
        return
    if not run.has_time("grasps"):
        run.record(obj, grasps="no time")
        print(f"== {obj}: grasps skipped ({run.left():.0f} s left)", flush=True)
        return
    count = a.counts.get(obj, a.counts["default"])
    t0 = time.time()
    ground = {}
    if obj in a.ground_for:  # the hand kept above the table under the most frequent rest pose (the committed cache)
        ground = ground_terms(obj, 0, a.device, next((f for f in a.rest_poses.split(",") if glob.glob(os.path.join(f, f"rest_poses_{obj}_*.npz"))), None))
    cands = synthesize_grasps(a.hand, obj, count, seed=a.seed, device=a.device, steps=a.steps, progress=not a.quiet,
                              config=SynthesisConfig(num_contacts=a.contacts, **ground))
    t_synth = time.time() - t0
    gated = gate_grasps(cands, a.gate)
    t1 = time.time()
    tested = filter_grasps(gated, device=a.device, seed=a.seed, config=hold_config(verify=True)) if len(gated) else gated
    t_hold = time.time() - t1
    held = tested.subset(tested.held)
    num_held = len(held)
    if a.keep_grasps and len(held):
        held = held.subset(held.diverse(a.keep_grasps))
    held.extra.update(candidates=count, gated=len(gated), held=num_held, steps=a.steps, seed=a.seed, device=a.device_name,
                      made_by="bench/gpu/objects.py")
    if len(held):
        with output_dir(dest) as tmp:
            held.save(tmp)
    took = time.time() - t0
    run.longest["grasps"] = max(run.longest["grasps"], took)
    run.record(obj, grasps="synthesised", candidates=count, gated=len(gated), held=num_held, kept=len(held), synth_s=round(t_synth, 1),
               hold_s=round(t_hold, 1), grasp_s=round(took, 1))
    print(f"== {obj}: {count} candidates, {len(gated)} gated, {num_held} held, {len(held)} kept (synthesis {t_synth:.1f} s, hold test "
          f"{t_hold:.1f} s; {run.left():.0f} s left)", flush=True)


def clips_pass(run: Run, obj: str) -> None:
    """Rest poses and Grasp/Move/Place clips of one object from its held grasps."""
    a = run.args
    grasps = os.path.join(a.data, "grasps", f"grasps_{a.hand}_{obj}")
    out = os.path.join(a.data, obj)
    if os.path.exists(os.path.join(out, "test", "manifest.json")):
        print(f"== {obj}: clips kept ({out})", flush=True)
    elif not os.path.exists(os.path.join(grasps, "manifest.json")):
        run.record(obj, clips="no held grasps")
        return
    elif not run.has_time("clips"):
        run.record(obj, clips="no time")
        print(f"== {obj}: clips skipped ({run.left():.0f} s left)", flush=True)
        return
    else:
        for folder in a.rest_poses.split(","):  # a committed drop's cache skips the drop (and its compile on a fresh machine)
            for npz in glob.glob(os.path.join(folder, f"rest_poses_{obj}_*.npz")):
                os.makedirs(out, exist_ok=True)
                shutil.copy(npz, out)
        t0 = time.time()
        synthesize_dataset(SynthConfig(hand=a.hand, obj=obj, skills=tuple(x for x in a.skills.split(",") if x),
                                       compositions=tuple(x for x in a.compositions.split(",") if x), clips=a.clips, grasps=grasps,
                                       test_fraction=a.test_fraction, seed=a.seed, device=a.device, workers=a.workers, rest_drops=a.rest_drops), out)
        took = time.time() - t0
        run.longest["clips"] = max(run.longest["clips"], took)
        run.record(obj, clips_s=round(took, 1))
    train, test = ClipDataset.load(os.path.join(out, "train")), ClipDataset.load(os.path.join(out, "test"))
    rest = train.manifest.get("rest_poses", {}).get("frequency", [])
    per_skill = {k: v["clips"] for k, v in train.stats()["per_skill"].items()}
    run.record(obj, clips="made", clips_train=len(train), clips_test=len(test), frames_train=train.num_frames,
               rest_poses=len(rest), clips_per_skill=per_skill, grasps_used=train.manifest.get("num_grasps"))
    print(f"== {obj}: {len(train)} train + {len(test)} test clips {per_skill}, {len(rest)} rest poses "
          f"({run.left():.0f} s left)", flush=True)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", default="all", help="comma-separated objects, or a split name: train, unseen, all (default: %(default)s)")
    p.add_argument("--hand", default="mano", help="hand asset (default: %(default)s)")
    p.add_argument("--device", default="cuda", help="device of synthesis, hold test and rest poses (default: %(default)s)")
    p.add_argument("--count", type=int, default=2048, help="grasp candidates per object (default: %(default)s)")
    p.add_argument("--count-for", action="append", default=[], metavar="OBJECT=N", help="another candidate count for one object")
    p.add_argument("--ground-for", default="", metavar="OBJECTS",
                   help="comma-separated objects whose synthesis keeps the hand above the table under their most frequent rest "
                        "pose (hop grasps --ground-rest-pose 0; the bowl: docs/objects.md) (default: none)")
    p.add_argument("--steps", type=int, default=1000, help="synthesis steps (default: %(default)s)")
    p.add_argument("--contacts", type=int, default=5, help="contact points per grasp (default: %(default)s)")
    p.add_argument("--keep-grasps", type=int, default=32, metavar="N",
                   help="held grasps kept per object, spread over the set (GraspSet.diverse; 0 = all) (default: %(default)s)")
    p.add_argument("--gate", default="geometry", choices=("none", "geometry", "all"), help="hold-test candidates (default: %(default)s)")
    p.add_argument("--clips", type=int, default=1112, help="clips per object, all skills (default: %(default)s)")
    p.add_argument("--test-fraction", type=float, default=SynthConfig.test_fraction,
                   help="share of each skill's clips in the test split (default: %(default)s)")
    p.add_argument("--skills", default="grasp,move,place", help="skills of the clips (default: %(default)s)")
    p.add_argument("--compositions", default="", help="comma-separated compositions too, e.g. grasp-move-place (default: none)")
    p.add_argument("--rest-drops", type=int, default=64, help="drops of the rest-pose search (default: %(default)s)")
    p.add_argument("--rest-poses", default="bench/gpu/rest_poses,bench/gpu",
                   help="comma-separated folders of committed rest_poses_<object>_*.npz caches (default: %(default)s)")
    p.add_argument("--workers", type=int, default=None, help="clip processes (default: the machine's)")
    p.add_argument("--seed", type=int, default=0, help="seed (default: %(default)s)")
    p.add_argument("--embedded", action=argparse.BooleanOptionalAction, default=True,
                   help="use hop/data/grasps_<hand>_<object> where shipped instead of synthesising (default: %(default)s)")
    p.add_argument("--no-clips", action="store_true", help="grasps only")
    p.add_argument("--data", default="data/objects", help="grasp sets and clip datasets (default: %(default)s)")
    p.add_argument("--out", required=True, help="summary.json, summary.md and grasps.tar")
    p.add_argument("--time-limit", type=float, default=0.0, help="seconds this run may take; 0: no limit (default: %(default)s)")
    p.add_argument("--quiet", action=QuietAction, help="no progress bars")
    args = p.parse_args(argv)
    if args.keep_grasps < 0:
        p.error(f"--keep-grasps is {args.keep_grasps}, expected 0 (all) or more")
    names = split_objects(args.objects) if args.objects in ("train", "unseen", "all") else tuple(s for s in args.objects.split(",") if s)
    for o in names:
        object_meta(o)  # an unknown object fails here, before any work
    args.objects, args.counts = names, _counts(args.count, args.count_for)
    args.ground_for = tuple(s for s in args.ground_for.split(",") if s)
    os.makedirs(args.out, exist_ok=True)
    os.makedirs(os.path.join(args.data, "grasps"), exist_ok=True)
    quiet_warp()
    args.device_name = _device_name(args.device)
    run = Run(args)
    for o in names:
        run.record(o, split="train" if o in TRAIN_OBJECTS else "unseen",
                   source="import" if str(object_meta(o).get("source", "")).startswith("import:") else "code")
    print(f"== {len(names)} objects on {args.device_name}: {', '.join(names)}", flush=True)
    for o in names:
        grasps_pass(run, o)
    if not args.no_clips:
        for o in names:
            clips_pass(run, o)
    run.write()
    print(f"== done in {time.time() - run.t0:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
