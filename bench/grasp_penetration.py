"""Hand–object penetration of grasp data: the paper's "Penetration Comparisons on Grasp Data" and our grasp sets.

Usage:
    python bench/grasp_penetration.py --candidates /tmp/gp/cand_mano --held hop/data/grasps_mano_bottle \\
        --data data/bottle --checkpoint runs/grasp_teacher_fast/model_295.pt --json bench/results/grasp_penetration.json

Two parts, one measurement (:class:`hot_warp.penetration.PenetrationMeter`: the hand's collision shapes of the env's
Newton model against the object's mesh; depth of the deepest hand point inside, volume of the hand inside):

* grasp sets (``--candidates``: every grasp of a set, e.g. a fresh ``python -m hot_warp.hop grasps`` batch, before
  the hold test; ``--held``: the set's held grasps), each grasp one pose in the object frame, at its ``finger_q``
  (for held grasps also at the squeezed ``finger_target``): mean ± std over grasps;
* the Grasp clips of ``--data``'s test split: the reference (kinematic, ``finger_q``; and at ``finger_target``) against
  the simulated rollouts of HOT (``--checkpoint``) and of Open-Loop, all clips in one env (one world each, one seed,
  the eval's initial-state perturbation ``--perturb-scale``), per frame; per clip the max and the mean over its
  frames, then mean ± std over clips, as the paper's table.

Writes ``--json`` and its markdown twin (same stem, ``.md``).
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

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from hot_warp.assets.library import load_object_geometry  # noqa: E402
from hot_warp.hop.grasp_set import GraspSet  # noqa: E402
from hot_warp.hop.grasp_synthesis import passes_thresholds  # noqa: E402
from hot_warp.penetration import PenetrationMeter, hand_shapes, mean_std, table_row  # noqa: E402
from hot_warp.playback import load_policy, play, playback_env, playback_setup, reference_poses  # noqa: E402
from hot_warp.rendering import scene_model  # noqa: E402
from hot_warp.runs import eval_split  # noqa: E402

DEEP = 0.01
"""A grasp counted as deep [m] in the grasp-set rows."""

PAPER = {
    "raw_data": {"max_cm": [-0.92, 0.71], "avg_cm": [-0.23, 0.13]},
    "hot": {"max_cm": [-0.28, 0.13], "avg_cm": [-0.12, 0.08]},
}
"""The paper's table (supplementary, "Penetration Comparisons on Grasp Data"): mean (± std) over bottle Grasp test
sequences of the per-sequence max and average penetration [cm], negative = inside."""


def cpu_name() -> str:
    return f"cpu ({platform.processor() or platform.machine()}, {os.cpu_count()} cores)"


class Scene:
    """One world of a hand and an object as the env builds it, and the penetration meter of its shapes."""

    def __init__(self, hand: str, obj: str, **meter_args):
        self.hand, self.obj = hand, obj
        self.model, self.bodies, self.coords = scene_model(hand, obj)
        visual, _ = load_object_geometry(obj)
        t0 = time.time()
        self.shapes = hand_shapes(self.model, self.bodies - 1)
        self.meter = PenetrationMeter(self.shapes, visual.vertices, visual.faces, **meter_args)
        self.build_s = time.time() - t0

    def poses(self, ref: dict, frames) -> np.ndarray:
        """[T, B, 7] body poses of clip-like arrays ``ref`` at ``frames`` (Newton forward kinematics)."""
        return reference_poses(self.model, self.bodies, self.coords, ref, frames)

    def measure(self, body_q: np.ndarray, per_shape: bool = False):
        """(depth [T] m, volume [T] m³[, per-shape depth [T, S] m]) of body poses [T, B, 7] (hand bodies, then the object)."""
        return self.meter.measure(body_q[:, : self.bodies - 1], body_q[:, self.bodies - 1], per_shape=per_shape)


def grasp_poses(scene: Scene, gs, idx: np.ndarray, finger: str = "finger_q") -> np.ndarray:
    """[G, B, 7] body poses of grasps ``idx`` of a grasp set, the object at the origin."""
    n = len(idx)
    fq = gs.finger_q if finger == "finger_q" else gs.finger_target
    ref = {"wrist_pos": gs.wrist_pos[idx], "wrist_quat": gs.wrist_quat[idx], "finger_q": fq[idx],
           "obj_pos": np.zeros((n, 3), np.float32), "obj_quat": np.tile(np.array([0, 0, 0, 1], np.float32), (n, 1))}
    return scene.poses(ref, np.arange(n))


def grasp_row(depth: np.ndarray, volume: np.ndarray, stored: np.ndarray | None = None) -> dict:
    """Mean ± std over grasps of the depth (signed cm) and volume (cm³), with the median and the worst grasp."""
    m, s = mean_std(depth)
    vm, vs = mean_std(volume)
    row = {"grasps": int(len(depth)), "depth_cm": [-100.0 * m, 100.0 * s], "depth_median_cm": -100.0 * float(np.median(depth)),
           "depth_worst_cm": -100.0 * float(depth.max()), "volume_cm3": [1e6 * vm, 1e6 * vs],
           "penetrating_1mm": float(np.mean(depth > 1e-3))}
    if stored is not None:  # the synthesis's own max_penetration (hop/grasp_synthesis.py: evaluate_grasps), for comparison
        row["stored_max_penetration_cm"] = -100.0 * float(np.mean(np.maximum(stored, 0.0)))
    return row


def grasp_rows(sets: list[str], held_only: bool, scenes: dict, meter_args: dict) -> list[dict]:
    rows = []
    for path in sets:
        gs = GraspSet.load(path)
        key = (gs.hand, gs.object)
        if key not in scenes:
            scenes[key] = Scene(gs.hand, gs.object, **meter_args)
        scene = scenes[key]
        groups = [("held", np.flatnonzero(gs.held))] if held_only else [
            ("candidates", np.arange(len(gs.held))), ("candidates passing the thresholds", np.flatnonzero(passes_thresholds(gs)))]
        fingers = ("finger_q", "finger_target") if held_only else ("finger_q",)
        for label, idx in groups:
            if not len(idx):
                continue
            for finger in fingers:
                t0 = time.time()
                d, v, sd = scene.measure(grasp_poses(scene, gs, idx, finger), per_shape=True)
                row = {"hand": gs.hand, "object": gs.object, "set": path, "grasps_in_set": int(len(gs.held)), "which": label,
                       "pose": finger, "measure_s": time.time() - t0}
                row.update(grasp_row(d, v, gs.max_penetration[idx] if label.startswith("candidates") else None))
                deep = d > DEEP
                row["deeper_than_1cm"] = {"count": int(deep.sum()), "grasps": idx[deep].tolist(),
                                          "deepest_shape": deepest_shapes(scene, [sd[k : k + 1] for k in np.flatnonzero(deep)])}
                rows.append(row)
                print(f"[grasps] {gs.hand} {label} @{finger}: {row['grasps']} grasps, depth {row['depth_cm'][0]:.2f} ± "
                      f"{row['depth_cm'][1]:.2f} cm, volume {row['volume_cm3'][0]:.2f} cm³", flush=True)
    return rows


def record_worlds(env, policy=None, seed: int | None = None) -> np.ndarray:
    """[T, N, B, 7] every world's body poses at each frame of the clips ``env`` holds (world k: clip k), stepped by
    :func:`hot_warp.playback.play` (``policy`` None: Open-Loop)."""
    n, b = env.num_envs, env.bodies_per_world
    frames = []
    for _t, _ in play(env, np.arange(n, dtype=np.int32), policy, seed):
        frames.append(env.state_0.body_q.numpy().reshape(n, b, 7).copy())
    return np.stack(frames)


def deepest_shapes(scene: Scene, shape_depths: list[np.ndarray]) -> dict[str, int]:
    """How often each hand shape holds a clip's deepest point (its max over frames), by the shape's label."""
    names = scene.shapes.labels or [str(i) for i in range(len(scene.shapes.kind))]
    count: dict[str, int] = {}
    for sd in shape_depths:
        if sd.max() > 0.0:
            k = names[int(np.unravel_index(np.argmax(sd), sd.shape)[1])]
            count[k] = count.get(k, 0) + 1
    return dict(sorted(count.items(), key=lambda kv: -kv[1]))


def clip_rows(args, scene: Scene) -> tuple[list[dict], dict]:
    """The paper's table on ``args.data``'s test Grasp clips: the reference and the simulated rollouts."""
    cfg, ds = playback_setup(args.data, args.checkpoint, skills=[args.skill])
    clips = np.arange(len(ds.clip_start))
    lens = ds.clip_len[clips]
    timing = {}
    per_method: dict[str, tuple[list, list]] = {}
    t0 = time.time()
    for finger, method in (("finger_q", "reference"), ("finger_target", "reference_targets")):
        depths, vols, shape_d = [], [], []
        for c in clips:
            clip = ds.clip(int(c))
            ref = dict(clip)
            if finger == "finger_target":
                ref["finger_q"] = clip["finger_target"]
            d, v, sd = scene.measure(scene.poses(ref, np.arange(lens[c])), per_shape=True)
            depths.append(d)
            vols.append(v)
            shape_d.append(sd)
        per_method[method] = (depths, vols, shape_d)
    timing["reference_s"] = time.time() - t0
    t0 = time.time()
    env = playback_env(cfg, ds, clips, device=args.device, perturb_scale=args.perturb_scale, same_length=True)
    timing["env_build_s"] = time.time() - t0
    if hand_shapes(env.model, env.bodies_per_world - 1).body.tolist() != scene.shapes.body.tolist():
        raise RuntimeError("the env's hand shapes differ from the scene model's")
    policy = load_policy(args.checkpoint, env)
    for method, pol in (("hot", policy), ("open_loop", None)):
        t0 = time.time()
        body_q = record_worlds(env, pol, args.seed)
        timing[f"{method}_rollout_s"] = time.time() - t0
        t0 = time.time()
        t, n, b, _ = body_q.shape
        d, v, sd = scene.meter.measure(body_q[:, :, : b - 1].reshape(t * n, b - 1, 7), body_q[:, :, b - 1].reshape(t * n, 7), per_shape=True)
        d, v, sd = d.reshape(t, n), v.reshape(t, n), sd.reshape(t, n, -1)
        per_method[method] = ([d[: lens[k], k] for k in range(n)], [v[: lens[k], k] for k in range(n)], [sd[: lens[k], k] for k in range(n)])
        timing[f"{method}_measure_s"] = time.time() - t0
        print(f"[clips] {method}: rollout {timing[f'{method}_rollout_s']:.1f} s, measure {timing[f'{method}_measure_s']:.1f} s", flush=True)
    rows = []
    for method, (depths, vols, shape_d) in per_method.items():
        row = {"method": method}
        row.update(table_row(depths, vols))
        row["deepest_shape_of_clip"] = deepest_shapes(scene, shape_d)
        row["per_clip_max_cm"] = [round(-100.0 * float(x.max()), 4) for x in depths]
        row["per_clip_avg_cm"] = [round(-100.0 * float(x.mean()), 4) for x in depths]
        row["frames_penetrating_1mm"] = float(np.mean(np.concatenate(depths) > 1e-3))
        rows.append(row)
    meta = {"data": args.data, "split": "test", "skill": args.skill, "clips": int(len(clips)), "checkpoint": args.checkpoint,
            "perturb_scale": args.perturb_scale, "seed": args.seed, "env_device": args.device, "timing": timing}
    return rows, meta


def clip_summary(rows: list[dict]) -> str:
    """What the paper's table shows, from the measured rows (sentences with the numbers)."""
    r = {x["method"]: x for x in rows}
    ref, hot, ol = r["reference"], r["hot"], r["open_loop"]
    cut = 100.0 * (1.0 - hot["max_cm"][0] / ref["max_cm"][0])
    paper_cut = 100.0 * (1.0 - PAPER["hot"]["max_cm"][0] / PAPER["raw_data"]["max_cm"][0])
    text = [f"Measured: the simulated hand penetrates less deeply than the reference, as in the paper: the per-clip max goes from "
            f"{ref['max_cm'][0]:.2f} to {hot['max_cm'][0]:.2f} cm with HOT ({cut:.0f}% less; paper {PAPER['raw_data']['max_cm'][0]:.2f} → "
            f"{PAPER['hot']['max_cm'][0]:.2f}, {paper_cut:.0f}% less) and the per-clip mean from {ref['avg_cm'][0]:.2f} to "
            f"{hot['avg_cm'][0]:.2f} cm (paper {PAPER['raw_data']['avg_cm'][0]:.2f} → {PAPER['hot']['avg_cm'][0]:.2f})."]
    if hot["max_cm"][0] <= ol["max_cm"][0] + 0.05:
        text.append(f"Where we disagree: the cut is the simulator's, not the policy's: Open-Loop in the same env reaches "
                    f"{ol['max_cm'][0]:.2f} / {ol['avg_cm'][0]:.2f} cm, as shallow as HOT ({hot['max_cm'][0]:.2f} / {hot['avg_cm'][0]:.2f}), "
                    "so this table cannot credit HOT's tracking with the refinement; the paper has no Open-Loop row.")
    hv, rv, ov = hot["max_volume_cm3"][0], ref["max_volume_cm3"][0], ol["max_volume_cm3"][0]

    def top(row):
        name, count = next(iter(row["deepest_shape_of_clip"].items()), ("?", 0))
        return f"`{name.rsplit('/', 2)[-2] if '/' in name else name}` in {count} of {row['sequences']}"

    if hv > 0.5 * rv:
        text.append(f"In volume HOT does not improve on the reference ({hv:.2f} against {rv:.2f} cm³ per-clip max; Open-Loop {ov:.2f}): "
                    f"its hand presses shallow but broad (the clip's deepest point is on {top(hot)} clips; reference {top(ref)}, "
                    f"Open-Loop {top(ol)}).")
    if ref["max_cm"][0] > PAPER["raw_data"]["max_cm"][0]:
        text.append(f"Our reference is shallower than the paper's raw data ({ref['max_cm'][0]:.2f} ± {ref['max_cm'][1]:.2f} against "
                    f"{PAPER['raw_data']['max_cm'][0]:.2f} ± {PAPER['raw_data']['max_cm'][1]:.2f} cm): its grasps are the hold test's "
                    "settled poses; at the clips' finger PD targets (the squeezed commands) it is "
                    f"{r['reference_targets']['max_cm'][0]:.2f} cm.")
    return " ".join(text)


def grasp_summary(rows: list[dict]) -> str:
    """One sentence per hand on the grasp-set rows."""
    out = []
    for hand in dict.fromkeys(x["hand"] for x in rows):
        hr = [x for x in rows if x["hand"] == hand]
        parts = []
        for x in hr:
            what = f"{x['which']} at {x['pose']}"
            extra = ""
            if x["deeper_than_1cm"]["count"] and x["pose"] == "finger_q":
                shapes = ", ".join(f"`{k}`" for k in x["deeper_than_1cm"]["deepest_shape"])
                extra = f" ({x['deeper_than_1cm']['count']} of {x['grasps']} deeper than 1 cm, deepest on {shapes})"
            parts.append(f"{what} {x['depth_cm'][0]:.2f} cm / {x['volume_cm3'][0]:.2f} cm³{extra}")
        out.append(f"{hand}: " + "; ".join(parts) + ".")
    return "Mean depth / volume per grasp — " + " ".join(out)


def fmt(pair, digits=2) -> str:
    return f"{pair[0]:.{digits}f} (±{pair[1]:.{digits}f})"


def markdown(report: dict) -> str:
    sp = report["spacing"]
    lines = ["# Penetration of grasp data", "",
             f"device: {report['device']} · date: {report['date']} · wall: {report['wall_s']:.0f} s", "",
             f"Measurement: the hand's collision shapes (the env's Newton model) against the object's mesh; depth = how far the "
             f"deepest hand point lies inside the object, volume = hand volume inside it (surface points {1e3 * sp['surface_m']:.1f} mm "
             f"apart, one interior point per ({1e3 * sp['volume_m']:.1f} mm)³, object SDF grid {1e3 * sp['sdf_m']:.1f} mm; "
             "docs/metrics.md, \"Penetration\"). Negative = inside, as the paper.", ""]
    if report.get("clips"):
        c = report["clips_meta"]
        lines += [f"## The paper's table: {c['clips']} {c['skill'].capitalize()} test clips of `{c['data']}`", "",
                  f"Per clip the max and the mean over its frames, then mean (± std) over clips. HOT: `{c['checkpoint']}`; HOT and "
                  f"Open-Loop simulated in one env (a world per clip, seed {c['seed']}, perturbation scale {c['perturb_scale']}).", "",
                  "| data | max penetration [cm] | avg penetration [cm] | max volume [cm³] | avg volume [cm³] | frames > 1 mm |",
                  "|---|---|---|---|---|---|"]
        lines.append(f"| paper: Raw Data | {fmt(PAPER['raw_data']['max_cm'])} | {fmt(PAPER['raw_data']['avg_cm'])} | – | – | – |")
        lines.append(f"| paper: HOT | {fmt(PAPER['hot']['max_cm'])} | {fmt(PAPER['hot']['avg_cm'])} | – | – | – |")
        names = {"reference": "ours: reference (finger_q)", "reference_targets": "ours: reference at the finger targets",
                 "hot": "ours: HOT", "open_loop": "ours: Open-Loop"}
        for r in report["clips"]:
            lines.append(f"| {names[r['method']]} | {fmt(r['max_cm'])} | {fmt(r['avg_cm'])} | {fmt(r['max_volume_cm3'])} | "
                         f"{fmt(r['avg_volume_cm3'])} | {100 * r['frames_penetrating_1mm']:.1f}% |")
        lines += ["", report.get("clip_summary", ""), ""]
    if report.get("grasps"):
        lines += ["## Grasp sets", "", "Each grasp one pose (object at the origin); mean (± std) over grasps. Candidates: a fresh `hop grasps` batch, all "
                  "of it and the part passing the synthesis's quality thresholds, before any hold test; `stored` is the set's own "
                  "`max_penetration` (the synthesis's sparser measurement, `hop/grasp_synthesis.py`), mean over the same grasps. Held: "
                  "the embedded sets' held grasps at their settled `finger_q` and at their squeezed PD targets `finger_target`.", "",
                  "| hand | grasps | pose | n | depth [cm] | median [cm] | worst [cm] | volume [cm³] | > 1 mm | stored [cm] |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for r in report["grasps"]:
            st = f"{r['stored_max_penetration_cm']:.2f}" if "stored_max_penetration_cm" in r else "–"
            lines.append(f"| {r['hand']} | {r['which']} (`{r['set']}`) | {r['pose']} | {r['grasps']} | {fmt(r['depth_cm'])} | "
                         f"{r['depth_median_cm']:.2f} | {r['depth_worst_cm']:.2f} | {fmt(r['volume_cm3'])} | {100 * r['penetrating_1mm']:.0f}% | {st} |")
        lines += ["", report.get("grasp_summary", ""), ""]
    if report.get("summary"):
        lines += [report["summary"], ""]
    lines += [f"Command: `{report['command']}`", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--candidates", nargs="*", default=[], help="grasp sets measured in full (e.g. a fresh hop grasps batch)")
    p.add_argument("--held", nargs="*", default=[], help="grasp sets whose held grasps are measured")
    p.add_argument("--data", default=None, help="clip dataset whose test split's clips are measured (skip when not given)")
    p.add_argument("--checkpoint", default="runs/grasp_teacher_fast/model_295.pt", help="the HOT checkpoint of --skill")
    p.add_argument("--skill", default="grasp", help="the clips' skill")
    p.add_argument("--perturb-scale", type=float, default=0.3, help="initial-state perturbation of the rollouts (the eval's)")
    p.add_argument("--seed", type=int, default=1000, help="the rollouts' reset seed (the eval's first batch)")
    p.add_argument("--device", default="cpu", help="the env's device")
    p.add_argument("--surface-spacing", type=float, default=1.0e-3, help="surface point spacing of the hand shapes [m]")
    p.add_argument("--volume-spacing", type=float, default=1.0e-3, help="one interior point per spacing³ of hand volume [m]")
    p.add_argument("--sdf-spacing", type=float, default=1.0e-3, help="object signed-distance grid pitch [m]")
    p.add_argument("--summary", default="", help="a further sentence put under the tables")
    p.add_argument("--json", default="bench/results/grasp_penetration.json", help="output JSON (markdown twin beside it)")
    p.add_argument("--markdown-only", action="store_true", help="rewrite the markdown (and the summaries) of an existing --json")
    args = p.parse_args(argv)
    if args.markdown_only:
        with open(args.json) as f:
            report = json.load(f)
        write(report, args.json)
        return 0
    t0 = time.time()
    meter_args = {"surface_spacing": args.surface_spacing, "volume_spacing": args.volume_spacing, "sdf_spacing": args.sdf_spacing}
    scenes: dict = {}
    report = {"device": cpu_name() if args.device == "cpu" else args.device, "date": datetime.date.today().isoformat(),
              "spacing": {"surface_m": args.surface_spacing, "volume_m": args.volume_spacing, "sdf_m": args.sdf_spacing},
              "paper": PAPER, "command": "python " + " ".join([os.path.relpath(__file__)] + (argv if argv is not None else sys.argv[1:]))}
    report["grasps"] = grasp_rows(args.candidates, False, scenes, meter_args) + grasp_rows(args.held, True, scenes, meter_args)
    if args.data:
        ds = eval_split(args.data)
        key = (ds.manifest["hand"], ds.manifest["object"])
        if key not in scenes:
            scenes[key] = Scene(*key, **meter_args)
        report["clips"], report["clips_meta"] = clip_rows(args, scenes[key])
    report["meter"] = {f"{h}/{o}": {"shapes": int(len(s.shapes.kind)), "surface_points": s.meter.num_surface,
                                    "interior_points": s.meter.num_interior, "build_s": s.build_s}
                       for (h, o), s in scenes.items()}
    report["summary"] = args.summary
    report["wall_s"] = time.time() - t0
    write(report, args.json)
    return 0


def write(report: dict, json_path: str) -> None:
    """Write the report (its summaries recomputed) as ``json_path`` and its markdown twin, and print the markdown."""
    if report.get("clips"):
        report["clip_summary"] = clip_summary(report["clips"])
    if report.get("grasps"):
        report["grasp_summary"] = grasp_summary(report["grasps"])
    os.makedirs(os.path.dirname(os.path.abspath(json_path)), exist_ok=True)
    with open(json_path, "w") as f:
        json.dump(report, f, indent=1)
        f.write("\n")
    md = markdown(report)
    with open(os.path.splitext(json_path)[0] + ".md", "w") as f:
        f.write(md)
    print(md)


if __name__ == "__main__":
    raise SystemExit(main())
