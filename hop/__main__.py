"""HOP command line: grasps, rest poses, meta-skill clips, keyframe plans, dataset statistics, USD export.

Usage:
    python -m hot_warp.hop grasps --hand mano --object bottle --count 256 --out DIR [--filter] [--verify] [--contacts 4]
                                  [--device cpu] [--seed 0] [--steps 3000] [--gate geometry] [--gate-threshold TERM=VALUE]
                                  [--ground-rest-pose K [--rest-poses DIR]]
    python -m hot_warp.hop filter GRASPS_DIR --out DIR [--device cpu] [--seed 0] [--verify | --verify-only | --contacts-only]
                                  [--diagonal-loads] [--gate geometry] [--gate-threshold TERM=VALUE] [--no-force-closure]
    python -m hot_warp.hop merge GRASPS_DIR [GRASPS_DIR ...] --out DIR [--held-only] [--keep N]
    python -m hot_warp.hop rest-poses --object bottle [--count 64] [--seed 0] [--device cpu] [--out FILE.npz]
    python -m hot_warp.hop synth --hand mano --object bottle --clips 1000 --out DIR [--skills grasp,move,...]
                                 [--compositions grasp-move-place,...] [--grasps DIR] [--test-fraction 0.1] [--seed 0]
    python -m hot_warp.hop keyframes PLAN.json --grasps DIR --out DIR [--hand mano] [--object NAME] [--table-check error|repair]
    python -m hot_warp.hop import-motion FILE.npz [FILE ...] --hand allegro --object cube --out DIR [--contact-threshold 0.006]
                                         [--up-axis z] [--keypoint-map MAP.json] [--no-repair]
    python -m hot_warp.hop prompt --object bottle --task "move it 20 cm left" [--hand mano] [--grasps DIR]
                                  [--client "CMD" --out DIR [--retries 0]]
    python -m hot_warp.hop stats DATASET|GRASPS_DIR [--json] [--mu MU]
    python -m hot_warp.hop export-usd DATASET --clip I --out clip.usda

Bad input ends with a one-line ``error: ...`` on stderr and exit code 2 (``--debug``: with its traceback;
hot_warp/cli.py); a command that fails leaves no output behind.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings

from hot_warp.assets.errors import AssetError
from hot_warp.assets.library import load_hand_spec
from hot_warp.cli import ArgumentParser, UserError, output_dir, read_json, run_cli
from hot_warp.constants import REPO_ROOT

from .clips import ClipDataset, format_stats
from .compose import default_workers
from .export_usd import export_clip_usd
from .grasp_set import GRASPS_FILE, GraspSet
from .keyframes import load_plan, plan_dataset
from .motion_import import format_report, import_motion, is_mano_topology
from .prompt import build_prompt, check_scene, plan_loop, run_client, start_pose
from .rest_poses import find_rest_poses
from .retarget import keypoint_pairs
from .skills import SKILLS, ObjectModel, SkillRejected
from .synth import (
    GATE_CHOICES,
    CliError,
    SynthConfig,
    embedded_grasps,
    gate_grasps,
    ground_terms,
    hold_config,
    load_grasps,
    make_grasps,
    quiet_warp,
    synthesize_dataset,
)


def _one_line_warnings() -> None:
    def show(message, category, filename, lineno, file=None, line=None):
        sys.stderr.write(f"warning: {message}\n")

    warnings.showwarning = show


def _split_list(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


# ---- commands --------------------------------------------------------------------------------------------
def cmd_grasps(args) -> None:
    quiet_warp()
    ground = None if args.ground_rest_pose is None else ground_terms(args.object, args.ground_rest_pose, args.device, args.rest_poses)
    grasps = make_grasps(args.hand, args.object, args.count, args.seed, args.device, args.steps, args.filter or args.verify,
                         contacts=args.contacts, verify=args.verify, gate=args.gate, gate_overrides=args.gate_threshold, ground=ground)
    with output_dir(args.out) as tmp:
        grasps.save(tmp)
    print(f"wrote {args.out}: {len(grasps)} grasps, {int(grasps.held.sum())} held")


def cmd_filter(args) -> None:
    try:
        from .grasp_filter import filter_grasps, gate_force_closure, verify_grasps  # noqa: PLC0415  (Warp, trimesh: --help stays fast; a missing dependency is a CliError)
    except ImportError as e:
        raise CliError(f"grasp filtering is not available ({e})") from None
    quiet_warp()
    if args.verify_only and args.verify:
        raise CliError("--verify-only and --verify: choose one (--verify runs the whole hold test, then verifies)")
    if args.contacts_only and (args.verify or args.verify_only):
        raise CliError("--contacts-only records the contacts of the held grasps as stored: --verify/--verify-only do not apply")
    if args.contacts_only and args.no_force_closure:
        raise CliError("--contacts-only applies the force-closure gate: --no-force-closure contradicts it")
    for flag, name in ((args.verify_only, "--verify-only re-tests"), (args.contacts_only, "--contacts-only records the contacts of")):
        if flag and (args.gate != "none" or args.gate_threshold):
            raise CliError(f"{name} the held grasps as stored: --gate does not apply")
    run = verify_grasps if args.verify_only else filter_grasps
    if args.contacts_only:
        run = lambda grasps, device, seed, config: gate_force_closure(grasps, device, config)  # noqa: E731  (deterministic: no seed)
    source = gate_grasps(load_grasps(args.grasps), args.gate, args.gate_threshold)
    if not (args.verify_only or args.contacts_only) and source.held.any():
        # a held grasp's finger_q already is its squeezed PD target: the whole hold test squeezes it once more
        print(f"note: {int(source.held.sum())} held grasps of {args.grasps} store the squeezed targets of an earlier hold "
              "test, which this hold test squeezes again; --verify-only re-tests them as stored", file=sys.stderr)
    config = hold_config(args.verify, args.diagonal_loads, args.carry_moves, args.physics_hz)
    config.force_closure = not args.no_force_closure
    grasps = run(source, device=args.device, seed=args.seed, config=config)
    with output_dir(args.out) as tmp:
        grasps.save(tmp)
    fc = grasps.extra.get("hold_test", {}).get("force_closure", {})
    gate = f"; force closure (ε > {fc['min_epsilon']:g} at μ = {fc['mu']:g}): {fc['passed']} of {fc['tested']} tested" if fc.get("on") else ""
    print(f"wrote {args.out}: {len(grasps)} grasps, {int(grasps.held.sum())} held{gate}")


def cmd_merge(args) -> None:
    sets = [load_grasps(path) for path in args.grasps]
    try:
        merged = GraspSet.concat(sets, sources=list(args.grasps))
    except ValueError as e:
        raise CliError(str(e)) from None
    if args.held_only:
        merged = merged.subset(merged.held)
    if args.keep is not None:
        if args.keep < 1:
            raise CliError(f"--keep is {args.keep}, expected at least 1")
        merged = merged.subset(merged.diverse(args.keep))
    with output_dir(args.out) as tmp:
        merged.save(tmp)
    print(f"wrote {args.out}: {len(merged)} grasps, {int(merged.held.sum())} held (from {len(sets)} sets)")


def cmd_rest_poses(args) -> None:
    quiet_warp()
    obj = ObjectModel.load(args.object)
    t0 = time.time()
    rest = find_rest_poses(obj, count=args.count, seed=args.seed, device=args.device)
    print(f"{len(rest)} rest poses of '{obj.name}' from {rest.info['settled']}/{rest.info['drops']} settled drops ({time.time() - t0:.1f} s)")
    for k in range(len(rest)):
        q = ", ".join(f"{v:+.3f}" for v in rest.quat[k])
        print(f"  {k}: height {rest.pos[k, 2]:.4f} m, quat [{q}], frequency {rest.frequency[k]:.3f}")
    if args.out:
        rest.save(args.out)
        print(f"wrote {args.out}")


def cmd_synth(args) -> None:
    if not args.grasps and not args.new_grasps:
        shipped = embedded_grasps(args.hand, args.object)
        if shipped:
            args.grasps = shipped
            print(f"grasps: the embedded {os.path.relpath(shipped, REPO_ROOT)} (--new-grasps synthesises a set instead)",
                  file=sys.stderr)
    synthesize_dataset(SynthConfig(
        hand=args.hand, obj=args.object, skills=tuple(_split_list(args.skills)), compositions=tuple(_split_list(args.compositions)),
        clips=args.clips, grasps=args.grasps, grasp_count=args.grasp_count, grasp_steps=args.grasp_steps, hold_test=not args.no_filter,
        verify=args.verify, grasp_contacts=args.grasp_contacts, gate=args.gate, gate_thresholds=tuple(args.gate_threshold),
        test_fraction=args.test_fraction, rest_drops=args.rest_drops, seed=args.seed, device=args.device, workers=args.workers,
        skill_config=tuple(args.skill_config)), args.out)


def cmd_keyframes(args) -> None:
    plan = load_plan(args.plan)
    grasps = load_grasps(args.grasps)
    spec = load_hand_spec(args.hand or grasps.hand)
    obj = ObjectModel.load(args.object or plan.get("object") or grasps.object)
    try:
        ds, clip = plan_dataset(plan, spec, grasps, obj, samples_per_keypoint=args.samples_per_keypoint, table=args.table_check,
                                extra={"plan": os.path.abspath(args.plan)})
    except ValueError as e:
        raise ValueError(f"{args.plan}: {e}") from None
    _report_plan_clip(clip)
    with output_dir(args.out) as tmp:
        ds.save(tmp)
    print(f"wrote {args.out}: 1 clip, {ds.num_frames} frames (grasp at frame {clip['meta']['grasp_frame']}, release at {clip['meta']['release_frame']})")


def _report_plan_clip(clip) -> None:
    """Warnings for a plan's clip: a table repair (what moved) and hand keypoints below the ground."""
    rep = clip["meta"]["table"]["repair"]
    if rep:
        warnings.warn(f"table check: moved the wrist and object {100 * rep['dz_grasp']:+.1f} cm vertically until the grasp, "
                      f"{100 * rep['dz_release']:+.1f} cm from the release on (ramped in between) to rest the object on the table", stacklevel=2)
    if clip["meta"]["min_keypoint_z"] < 0.0:
        warnings.warn(f"the plan puts a hand keypoint {-100 * clip['meta']['min_keypoint_z']:.1f} cm below the ground", stacklevel=2)


def _hand_and_object(hand: str, obj_name: str):
    """(HandSpec, ObjectModel) of installed assets; an unknown name is a one-line error naming --hand / --object."""
    try:
        spec = load_hand_spec(hand)
    except AssetError as e:
        raise UserError(f"--hand {hand}: {e}") from None
    try:
        obj = ObjectModel.load(obj_name)
    except AssetError as e:
        raise UserError(f"--object {obj_name}: {e}") from None
    return spec, obj


def cmd_import_motion(args) -> None:
    spec, obj = _hand_and_object(args.hand, args.object)
    if not args.contact_threshold > 0.0:
        raise UserError(f"--contact-threshold {args.contact_threshold:g}: must be > 0 (metres)")
    mano = None
    if not is_mano_topology(spec):
        mano, _ = _hand_and_object(args.mano_hand, args.object)
        if not is_mano_topology(mano):
            raise UserError(f"--mano-hand {args.mano_hand}: not a MANO-topology hand (45 finger DoF named index1_abd ... thumb3_twist)")
    kmap = None
    if args.keypoint_map:
        kmap = read_json(args.keypoint_map, "keypoint map")
        bad = [k for k, v in kmap.items() if not isinstance(v, str)]
        if bad:
            raise UserError(f"{args.keypoint_map}: key '{bad[0]}' must map to a keypoint name (a string)")
    if mano is not None:
        try:
            keypoint_pairs(spec, mano, kmap)
        except ValueError as e:
            raise UserError(f"{args.keypoint_map or '--hand ' + args.hand}: {e}") from None
    clips, reports = [], []
    for path in args.files:
        try:
            clip, report = import_motion(path, spec, obj, mano_spec=mano, contact_threshold=args.contact_threshold, keypoint_map=kmap,
                                         up_axis=args.up_axis, repair=not args.no_repair, skill=args.skill)
        except ValueError as e:
            msg = str(e)
            raise UserError(msg if msg.startswith(path) else f"{path}: {msg}") from None
        for line in format_report(report):
            print(line, file=sys.stderr)
        clips.append(clip)
        reports.append(report)
    ds = ClipDataset.from_clips(
        clips, hand=spec.name, dof_names=[d.name for d in spec.finger_dofs], object_name=obj.name, skills=[args.skill], object_scale=obj.scale,
        fingertips=list(spec.fingertips), keypoint_names=[k.name for k in spec.keypoints], extra={"import": reports},
    )
    with output_dir(args.out) as tmp:
        ds.save(tmp)
    print(f"wrote {args.out}: {len(ds)} clip{'s' if len(ds) > 1 else ''}, {ds.num_frames} frames of hand {spec.name} and object {obj.name}")


def cmd_prompt(args) -> None:
    hand = args.hand or "mano"
    path = args.grasps or os.path.join(REPO_ROOT, "hop", "data", f"grasps_{hand}_{args.object}")
    if not os.path.isdir(path):
        raise UserError(f"--grasps {path}: no such grasp set folder" if args.grasps else
                        f"--grasps: not given, and no grasp set is embedded for hand '{hand}' and object '{args.object}' ({path})")
    grasps = GraspSet.load(path)
    spec, obj = _hand_and_object(args.hand or grasps.hand, args.object)
    if grasps.hand != spec.name or grasps.object != obj.name:
        raise UserError(f"--grasps {path}: the grasp set is for hand '{grasps.hand}' and object '{grasps.object}', not '{spec.name}' and '{obj.name}'")
    try:
        xy = [float(v) for v in args.object_xy.split(",")]
    except ValueError:
        xy = []
    if len(xy) != 2:
        raise UserError(f"--object-xy {args.object_xy}: expected X,Y in metres")
    if args.retries < 0:
        raise UserError(f"--retries {args.retries}: must be >= 0")
    text = build_prompt(args.task, spec, obj, grasps, object_xy=xy, max_grasps=args.max_grasps)
    if not args.client:
        if args.out:
            raise UserError("--out: a plan is written only with --client (without it the prompt is printed)")
        sys.stdout.write(text)
        return
    if not args.out:
        raise UserError("--client: needs --out DIR for the clips of the plan")
    pos, quat = start_pose(obj, xy)

    def ask(prompt_text):
        try:
            return run_client(args.client, prompt_text, args.client_timeout)
        except ValueError as e:
            raise UserError(f"--client: {e}") from None

    def attempt(plan):
        ds, clip = plan_dataset(plan, spec, grasps, obj, samples_per_keypoint=args.samples_per_keypoint, table=args.table_check,
                                extra={"task": args.task, "grasps": os.path.abspath(path)})
        check_scene(plan, clip, pos, quat)
        return ds, clip

    plan, (ds, clip), transcript = plan_loop(text, ask, attempt, retries=args.retries)
    _report_plan_clip(clip)
    with output_dir(args.out) as tmp:
        ds.save(tmp)
        with open(os.path.join(tmp, "plan.json"), "w") as f:
            json.dump(plan, f, indent=1)
        with open(os.path.join(tmp, "transcript.json"), "w") as f:
            json.dump(transcript, f, indent=1)
    print(f"wrote {args.out}: 1 clip, {ds.num_frames} frames (grasp candidate {plan['grasp_candidate']}, "
          f"{len(transcript)} model call{'s' if len(transcript) > 1 else ''}); plan.json and transcript.json beside it")


def cmd_stats(args) -> None:
    if not os.path.isdir(args.dataset):
        raise CliError(f"{args.dataset}: no such dataset folder")
    if os.path.exists(os.path.join(args.dataset, GRASPS_FILE)):
        from .force_closure import force_closure_summary, format_force_closure  # noqa: PLC0415  (trimesh: --help stays fast)

        grasps = load_grasps(args.dataset)
        summary = {"hand": grasps.hand, "object": grasps.object, "count": len(grasps), "held": int(grasps.held.sum()),
                   "force_closure": force_closure_summary(grasps, mu=args.mu)}
        print(json.dumps(summary, indent=1) if args.json else f"{args.dataset}: {format_force_closure(summary)}")
        return
    stats = ClipDataset.load(args.dataset).stats()
    print(json.dumps(stats, indent=1) if args.json else format_stats(stats))


def cmd_export_usd(args) -> None:
    if not os.path.isdir(args.dataset):
        raise CliError(f"{args.dataset}: no such dataset folder")
    if not args.out.endswith((".usda", ".usdc", ".usd")):
        raise CliError(f"--out {args.out}: expected a .usda, .usdc or .usd path")
    export_clip_usd(args.dataset, args.clip, args.out, hand=args.hand)
    print(f"wrote {args.out}")


# ---- argument parsing ------------------------------------------------------------------------------------
def _add_gate_arguments(p: argparse.ArgumentParser) -> None:
    """``--gate`` and ``--gate-threshold``: which candidates the hold test sees."""
    p.add_argument("--gate", choices=GATE_CHOICES, default="none",
                   help="candidates for the hold test: all, those meeting the penetration and contact-distance thresholds "
                        "(geometry: the GPU benchmark's gate), or all three thresholds; the others are left out of the output")
    p.add_argument("--gate-threshold", action="append", default=[], metavar="TERM=VALUE",
                   help="replace a gate term's threshold or add a term, e.g. contact_distance=0.003 or fc_residual=3 (repeatable)")


def build_parser() -> argparse.ArgumentParser:
    fmt = argparse.ArgumentDefaultsHelpFormatter
    p = ArgumentParser(prog="python -m hot_warp.hop", description="Hand-Object Planner (HOP).", formatter_class=fmt)
    sub = p.add_subparsers(dest="command", required=True)

    g = sub.add_parser("grasps", help="synthesise a grasp set", formatter_class=fmt)
    g.add_argument("--hand", default="mano", help="hand asset name")
    g.add_argument("--object", default="bottle", help="object asset name")
    g.add_argument("--count", type=int, default=256, help="number of grasps")
    g.add_argument("--out", required=True, help="output grasp set folder")
    g.add_argument("--device", default="cpu", help="torch device")
    g.add_argument("--seed", type=int, default=0, help="random seed")
    g.add_argument("--steps", type=int, default=3000, help="optimisation steps")
    g.add_argument("--filter", action="store_true", help="run the in-simulation hold test afterwards")
    g.add_argument("--verify", action="store_true", help="hold test plus its verification re-test (implies --filter)")
    g.add_argument("--contacts", type=int, default=4, help="contact points per grasp")
    g.add_argument("--ground-rest-pose", type=int, default=None, metavar="K",
                   help="keep the hand above the table under the object's rest pose K (0: the most frequent), so that Grasp "
                        "and Place can reach the grasps (the synthesis' ground term; an open vessel needs it: docs/objects.md)")
    g.add_argument("--rest-poses", default=None, metavar="DIR",
                   help="cache folder of the rest-pose search that --ground-rest-pose reads (e.g. bench/gpu/rest_poses)")
    _add_gate_arguments(g)
    g.set_defaults(func=cmd_grasps)

    f = sub.add_parser("filter", help="run the hold test on a grasp set", formatter_class=fmt)
    f.add_argument("grasps", help="grasp set folder")
    f.add_argument("--out", required=True, help="output grasp set folder")
    f.add_argument("--device", default="cpu", help="device")
    f.add_argument("--seed", type=int, default=0, help="random seed")
    f.add_argument("--verify-only", action="store_true",
                   help="only re-test the held grasps as stored (for sets filtered before the verification step)")
    f.add_argument("--verify", action="store_true", help="the hold test, then its verification re-test of the held grasps")
    f.add_argument("--contacts-only", action="store_true",
                   help="only record the hold-test contacts of the held grasps as stored (the settle phase) and apply the "
                        "force-closure gate (for sets filtered before it)")
    f.add_argument("--no-force-closure", action="store_true",
                   help="keep held grasps whose hold-test contacts are not in force closure (HoldTestConfig.force_closure)")
    f.add_argument("--diagonal-loads", action="store_true",
                   help="also load along the 8 cube diagonals after the 6 axes (HoldTestConfig.diagonals)")
    f.add_argument("--carry-moves", type=int, default=0,
                   help="carry phase: turn and move the grasp this many times with the wrist (HoldTestConfig.carry_moves; 0 = off)")
    f.add_argument("--physics-hz", type=float, default=120.0,
                   help="physics rate of the test (HoldTestConfig.dt = 1/rate): 120 matches the env's 2 substeps, 240 hot_warp.train --substeps 4")
    _add_gate_arguments(f)
    f.set_defaults(func=cmd_filter)

    m = sub.add_parser("merge", help="concatenate grasp sets of one hand and object", formatter_class=fmt)
    m.add_argument("grasps", nargs="+", help="grasp set folders")
    m.add_argument("--out", required=True, help="output grasp set folder")
    m.add_argument("--held-only", action="store_true", help="keep only the grasps that passed the hold test")
    m.add_argument("--keep", type=int, default=None, metavar="N",
                   help="keep N grasps spread over the set (farthest-point sampling on the hand keypoints; after --held-only)")
    m.set_defaults(func=cmd_merge)

    r = sub.add_parser("rest-poses", help="find stable rest poses by dropping the object", formatter_class=fmt)
    r.add_argument("--object", default="bottle", help="object asset name")
    r.add_argument("--count", type=int, default=64, help="number of drops")
    r.add_argument("--seed", type=int, default=0, help="random seed")
    r.add_argument("--device", default="cpu", help="Warp device")
    r.add_argument("--out", default="", help="optional .npz to write")
    r.set_defaults(func=cmd_rest_poses)

    s = sub.add_parser("synth", help="generate a clip dataset (train/test)", formatter_class=fmt)
    s.add_argument("--hand", default=SynthConfig.hand, help="hand asset name")
    s.add_argument("--object", default=SynthConfig.obj, help="object asset name")
    s.add_argument("--skills", default=",".join(SynthConfig.skills), help=f"comma-separated skills ({', '.join(SKILLS)})")
    s.add_argument("--compositions", default="", help="comma-separated compositions, e.g. grasp-move-place,catch-rotate-move")
    s.add_argument("--clips", type=int, default=SynthConfig.clips, help="number of clips")
    s.add_argument("--out", required=True, help="output folder (gets train/, test/, rest poses, grasps/)")
    s.add_argument("--grasps", default="", help="grasp set folder (default: the embedded hop/data/grasps_<hand>_<object> "
                   "where one is shipped, else synthesise one into OUT/grasps)")
    s.add_argument("--new-grasps", action="store_true", help="synthesise a grasp set into OUT/grasps even where one is embedded")
    s.add_argument("--grasp-count", type=int, default=SynthConfig.grasp_count, help="grasps to synthesise when --grasps is not given")
    s.add_argument("--grasp-steps", type=int, default=SynthConfig.grasp_steps, help="grasp optimisation steps when synthesising")
    s.add_argument("--no-filter", action="store_true", help="skip the hold test when synthesising grasps")
    s.add_argument("--verify", action="store_true", help="verify held grasps when synthesising (hold test step 6)")
    s.add_argument("--grasp-contacts", type=int, default=SynthConfig.grasp_contacts, help="contact points per grasp when synthesising")
    _add_gate_arguments(s)
    s.add_argument("--test-fraction", type=float, default=SynthConfig.test_fraction, help="share of clips (per skill) in the test split")
    s.add_argument("--rest-drops", type=int, default=SynthConfig.rest_drops, help="drops for the rest-pose search")
    s.add_argument("--seed", type=int, default=SynthConfig.seed, help="random seed")
    s.add_argument("--device", default=SynthConfig.device, help="device for grasp synthesis and rest poses")
    s.add_argument("--workers", type=int, default=default_workers(), help="processes generating clips")
    s.add_argument("--skill-config", action="append", default=[], metavar="KEY=VALUE",
                   help="override a hot_warp.hop.skills.SkillConfig field (repeatable), e.g. finger_settle_frames=4")
    s.set_defaults(func=cmd_synth)

    k = sub.add_parser("keyframes", help="turn a keyframe plan (JSON) into a one-clip dataset", formatter_class=fmt)
    k.add_argument("plan", help="plan JSON (schema hop/keyframe_schema.json)")
    k.add_argument("--grasps", required=True, help="grasp set folder the plan's grasp_candidate indexes")
    k.add_argument("--out", required=True, help="output dataset folder")
    k.add_argument("--hand", default="", help="hand asset name (default: the grasp set's)")
    k.add_argument("--object", default="", help="object asset name (default: the plan's, else the grasp set's)")
    k.add_argument("--samples-per-keypoint", type=int, default=None, help="frames per keyframe interval (default: the plan's, else 20)")
    k.add_argument("--table-check", choices=("error", "repair"), default="error",
                   help="the object below the table or floating above it before the grasp or after the release: reject the plan, or "
                        "move wrist and object vertically to rest it on the table (hot_warp.hop.keyframes.check_table)")
    k.set_defaults(func=cmd_keyframes)

    im = sub.add_parser("import-motion", help="MANO-based hand-object motion capture (npz/json) -> a clip dataset", formatter_class=fmt)
    im.add_argument("files", nargs="+", metavar="FILE", help="motion files (.npz or .json; format: docs/hop.md), one clip each")
    im.add_argument("--hand", required=True, help="hand of the clips: MANO topology (joint angles converted) or any other (retargeted)")
    im.add_argument("--object", required=True, help="object asset name (must match the files' 'object')")
    im.add_argument("--out", required=True, help="output dataset folder")
    im.add_argument("--mano-hand", default="mano", help="MANO-topology hand that carries the MANO rotations when --hand is another hand")
    im.add_argument("--keypoint-map", default="", help="JSON {MANO keypoint: hand keypoint} for hands without a mano_keypoint_map")
    im.add_argument("--contact-threshold", type=float, default=0.006, help="fingertip-object distance labelled as contact [m]")
    im.add_argument("--up-axis", choices=("z", "y"), default="z", help="the files' up axis (y: rotated +90 deg about x)")
    im.add_argument("--no-repair", action="store_true", help="report the object below or above the table without moving anything")
    im.add_argument("--skill", default="motion", help="skill name of the clips")
    im.set_defaults(func=cmd_import_motion)

    pr = sub.add_parser("prompt", help="write the language-model planner prompt; with --client, ask a model and write its plan's clip",
                        formatter_class=fmt)
    pr.add_argument("--object", required=True, help="object asset name")
    pr.add_argument("--task", required=True, help="the instruction, e.g. 'move the bottle 20 cm to the left'")
    pr.add_argument("--hand", default="", help="hand asset name (default: the grasp set's, else mano)")
    pr.add_argument("--grasps", default="", help="grasp set folder of the candidates (default: hop/data/grasps_<hand>_<object>)")
    pr.add_argument("--client", default="", help="model command: a shell command that reads the prompt on stdin and writes the reply on stdout")
    pr.add_argument("--out", default="", help="output dataset folder (with --client)")
    pr.add_argument("--retries", type=int, default=0, help="ask again this many times after a rejected reply (the rejection appended)")
    pr.add_argument("--client-timeout", type=float, default=600.0, help="seconds the model command may take per reply")
    pr.add_argument("--max-grasps", type=int, default=8, help="most grasp candidates in the prompt")
    pr.add_argument("--object-xy", default="0,0", help="where the object rests on the table, X,Y [m]")
    pr.add_argument("--samples-per-keypoint", type=int, default=None, help="frames per keyframe interval (default: the plan's, else 20)")
    pr.add_argument("--table-check", choices=("error", "repair"), default="error", help="as for keyframes")
    pr.set_defaults(func=cmd_prompt)

    st = sub.add_parser("stats", help="print clip dataset statistics, or a grasp set's force closure", formatter_class=fmt)
    st.add_argument("dataset", help="clip dataset folder, or grasp set folder (grasps.npz)")
    st.add_argument("--json", action="store_true", help="print JSON")
    st.add_argument("--mu", type=float, default=None, help="friction of the force-closure check (default: the object's)")
    st.set_defaults(func=cmd_stats)

    e = sub.add_parser("export-usd", help="write one clip as a time-sampled USD stage", formatter_class=fmt)
    e.add_argument("dataset", help="dataset folder")
    e.add_argument("--clip", type=int, default=0, help="clip index")
    e.add_argument("--out", required=True, help="output .usda/.usdc")
    e.add_argument("--hand", default=None, help="hand asset name (default: the dataset's)")
    e.set_defaults(func=cmd_export_usd)
    return p


def _run(argv) -> int:
    _one_line_warnings()
    args = build_parser().parse_args(argv)
    args.func(args)
    return 0


def main(argv=None) -> int:
    """Run the CLI; returns the exit code (0, or 2 for bad input: hot_warp/cli.py)."""
    return run_cli(_run, argv, errors=(AssetError, SkillRejected))


if __name__ == "__main__":
    sys.exit(main())
