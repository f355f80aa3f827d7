"""The gallery: a short GIF per hand and skill that has a trained teacher, and docs/gallery.md listing them.

Usage:
    python bench/gallery.py                      # the teachers of TEACHERS whose checkpoints are on this machine
    python bench/gallery.py --teacher mano/move=runs/RUN/model_500.pt --teacher mano/place=runs/RUN/model_400.pt
    python bench/gallery.py --open-loop           # also Open-Loop on every meta-skill of the MANO hand (no checkpoint)

Each GIF is one ``python -m hot_warp.render`` call: the teacher's mean action from the clip's first frame, the
reference as a green ghost, 240x180 px, every second frame (30 fps, real time), on the first test clip of its skill in
the gallery dataset ``data/gallery_<hand>_<object>``. That dataset is made here when missing (``hop synth`` with the
embedded grasps, seed 1: none of its clips is one of the seed-0 clips the teachers trained on). docs/gallery.md gets a
row per skill of the meta-skill table and hand: the GIF with its checkpoint, clip and command, or why there is none.
With ``--open-loop`` it also shows Open-Loop PD (the residual policy's start) on the first test clip of every meta-skill
so each skill can be seen, and where open-loop tracking loses the object, before any teacher exists.
Without ``--open-loop`` the page keeps the Open-Loop section it has. The dataset is made again when its clips come
from another ``HOP_VERSION``.
Runs on the CPU (MuJoCo's offscreen renderer through EGL); about a minute for five teachers.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from hot_warp.hop.version import HOP_VERSION  # noqa: E402
from hot_warp.progress import QuietAction, progress, write  # noqa: E402

META_SKILLS = ("grasp", "move", "place", "rotate", "catch", "throw", "regrasp", "freemove")
"""The paper's meta-skill table, in its order."""
HANDS = {"mano": "MANO", "allegro": "Allegro", "shadow": "Shadow"}
TEACHERS = {
    ("mano", "grasp"): "runs/grasp_teacher_lift/model_236.pt",
    ("mano", "move"): "runs/move_teacher_cpu/model_59.pt",
    ("mano", "place"): "runs/place_teacher_cpu/model_59.pt",
    ("mano", "rotate"): "runs/rotate_teacher_s30/model_474.pt",
    ("mano", "catch"): "runs/catch_teacher_s30/model_756.pt",
    ("mano", "throw"): "runs/throw_teacher_s30/model_760.pt",
    ("mano", "regrasp"): "runs/regrasp_teacher_s30/model_715.pt",
}
"""(hand, skill) -> checkpoint (relative to the repository) of the teachers trained so far; None where the teacher
was trained on a GPU machine (README, Status) but its checkpoint is not in this tree."""
NOTES = {
    ("mano", "grasp"): "trained on an NVIDIA H200 for 237 PPO iterations in 230 s (8,192 worlds) on HOP 0.3.0 clips, which lift "
                       "the bottle 0.15-0.25 m; eval bench/results/eval_mano_bottle_grasp_lift_h200.md: paper-protocol SR 53.6% "
                       "vs Open-Loop 4.5% (squeezed) / 0.5% (paper's), frame SR 64.8% vs 46.4% / 43.0%",
    ("mano", "move"): "trained on the CPU (2 cores) for 60 PPO iterations (64 worlds, the `cpu` preset at commit dcb0441: `python -m hot_warp.train "
                      "--skills move --run-name move_teacher_cpu --anchor-decay 0.97`, 578 s) on HOP 0.3.0 clips; its eval (12 test clips x 2 seeds, "
                      "runs/move_teacher_cpu/eval.md): frame SR 100% vs Open-Loop 100% (squeezed) / 66.5% (paper's), paper-protocol "
                      "SR 100% vs 100% / 58.3%; the GPU Move teacher of the README's Status table (NVIDIA H200) is not on this machine",
    ("mano", "place"): "trained on the CPU (2 cores) for 60 PPO iterations (64 worlds, the `cpu` preset at commit dcb0441: `python -m hot_warp.train "
                       "--skills place --run-name place_teacher_cpu --anchor-decay 0.97`, 189 s) on HOP 0.3.0 clips; its eval (12 test clips x 2 seeds, "
                       "runs/place_teacher_cpu/eval.md): frame SR 91.4% vs Open-Loop 82.1% (squeezed) / 18.4% (paper's), "
                       "paper-protocol SR 100% vs 100% / 83.3%; the GPU Place teacher of the README's Status table (NVIDIA H100) is "
                       "not on this machine",
    ("mano", "rotate"): "trained on an NVIDIA H200 for 475 PPO iterations in 626 s over two runs (8,192 worlds) on HOP 0.3.0 "
                        "clips; it does not beat Open-Loop yet: eval bench/results/eval_mano_bottle_rotate_h200.md gives "
                        "paper-protocol SR 0.0% for it and both Open-Loops, frame SR 29.2% vs Open-Loop 29.1% (squeezed) / "
                        "22.3% (paper's)",
    ("mano", "catch"): "trained on an NVIDIA H200 for 757 PPO iterations in 745 s over two runs (4,096 worlds) on HOP 0.3.0 "
                       "clips; eval bench/results/eval_mano_bottle_catch_h200.md: paper-protocol SR 65.3% vs Open-Loop 20.7% "
                       "(squeezed) / 38.7% (paper's), frame SR 59.6% vs 35.2% / 38.6%",
    ("mano", "throw"): "trained on an NVIDIA H200 for 761 PPO iterations in 744 s over two runs (4,096 worlds) on HOP 0.3.0 "
                       "clips; eval bench/results/eval_mano_bottle_throw_h200.md: paper-protocol SR 93.7% vs Open-Loop 91.4% "
                       "(squeezed) / 56.8% (paper's), frame SR 78.2% vs 72.5% / 45.7%",
    ("mano", "regrasp"): "trained on an NVIDIA H200 for 716 PPO iterations in 745 s over two runs (4,096 worlds) on HOP 0.3.0 "
                         "clips; eval bench/results/eval_mano_bottle_regrasp_h200.md: paper-protocol SR 41.0% vs Open-Loop "
                         "37.8% (squeezed) / 5.0% (paper's), frame SR 83.7% vs 83.3% / 41.3%",
}
OPEN_LOOP_HEADING = "## MANO, Open-Loop on every meta-skill"
"""The gallery page's last section, written with ``--open-loop`` and kept as it is by a run without it."""
GIF_LIMIT = 1 << 20
"""Largest GIF kept in the tree [bytes]."""


def _run(cmd: list[str]) -> str:
    env = dict(os.environ, HOT_WARP_QUIET="1")
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env=env)
    if p.returncode:
        raise SystemExit(f"bench/gallery.py: {' '.join(cmd)} failed:\n{p.stderr.strip()[-2000:]}")
    return p.stdout.strip().splitlines()[-1] if p.stdout.strip() else ""


def gallery_data(hand: str, obj: str, skills: list[str]) -> tuple[str, list[str]]:
    """The gallery dataset of ``hand``/``obj`` (made when missing or lacking one of ``skills``) and its synth command."""
    path = os.path.join("data", f"gallery_{hand}_{obj}")
    cmd = [sys.executable, "-m", "hot_warp.hop", "synth", "--hand", hand, "--object", obj, "--skills", ",".join(skills),
           "--clips", str(40 * len(skills)), "--seed", "1", "--out", path]
    grasps = os.path.join("hop", "data", f"grasps_{hand}_{obj}")
    if os.path.isdir(os.path.join(ROOT, grasps)):
        cmd += ["--grasps", grasps]
    manifest = os.path.join(ROOT, path, "test", "manifest.json")
    meta = json.load(open(manifest)) if os.path.exists(manifest) else {}
    if not set(skills) <= set(meta.get("skills", [])) or meta.get("hop_version") != HOP_VERSION:
        write(f"gallery: synthesising {path} ({', '.join(skills)}; HOP {HOP_VERSION})")
        shutil.rmtree(os.path.join(ROOT, path), ignore_errors=True)
        _run(cmd)
    return path, cmd


def render_gif(cmd: list[str], gif: str) -> str:
    """Run the render ``cmd`` that writes ``gif``; its summary line (the size limit checked)."""
    summary = _run(cmd)
    size = os.path.getsize(gif)
    if size > GIF_LIMIT:
        raise SystemExit(f"bench/gallery.py: {gif} is {size / 1e6:.2f} MB (limit {GIF_LIMIT / 1e6:.2f} MB)")
    write(f"gallery: {summary} ({size / 1e3:.0f} kB)")
    return summary


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--teacher", action="append", default=[], metavar="HAND/SKILL=CHECKPOINT",
                   help="a teacher's checkpoint (adds to or replaces TEACHERS; repeatable)")
    p.add_argument("--clip", type=int, default=0, help="test clip of each skill to show (default: %(default)s)")
    p.add_argument("--open-loop", action="store_true", help="also Open-Loop on every meta-skill of the MANO hand and the bottle")
    p.add_argument("--out", default="docs", help="folder of gallery.md; the GIFs go to OUT/gallery/ (default: %(default)s)")
    p.add_argument("--device", default="cpu", help="simulation device (default: %(default)s)")
    p.add_argument("--quiet", action=QuietAction, help="no progress bar (it is drawn only on a terminal)")
    args = p.parse_args(argv)
    teachers = dict(TEACHERS)
    for t in args.teacher:
        key, sep, ck = t.partition("=")
        hand, _, skill = key.partition("/")
        if not sep or hand not in HANDS or skill not in META_SKILLS:
            p.error(f"--teacher {t}: expected HAND/SKILL=CHECKPOINT with HAND one of {', '.join(HANDS)} and SKILL one of {', '.join(META_SKILLS)}")
        teachers[(hand, skill)] = ck
    present = {k: ck for k, ck in teachers.items() if ck and os.path.isfile(os.path.join(ROOT, ck))}
    gif_dir = os.path.join(ROOT, args.out, "gallery")
    os.makedirs(gif_dir, exist_ok=True)
    rows = {}
    by_scene: dict[tuple[str, str], list[str]] = {}
    for (hand, skill), ck in present.items():
        run_cfg = json.load(open(os.path.join(ROOT, os.path.dirname(ck), "config.json")))
        by_scene.setdefault((hand, run_cfg["env"]["obj"]), []).append(skill)
    # one dataset per hand and object, with clips of every skill that has (or had) a teacher: the same command each time
    # (the MANO bottle set has every meta-skill, so teachers and the Open-Loop section share its clips)
    wanted = {(hand, obj): list(META_SKILLS) if (hand, obj) == ("mano", "bottle")
              else [s for s in META_SKILLS if (hand, s) in teachers] for hand, obj in by_scene}
    datasets = {scene: gallery_data(*scene, skills) for scene, skills in wanted.items()}
    for (hand, obj), skills in by_scene.items():
        data, synth = datasets[(hand, obj)]
        for skill in progress(skills, desc=f"gallery {hand}", unit="gif"):
            ck = present[(hand, skill)]
            gif = os.path.join(gif_dir, f"{hand}_{skill}.gif")
            cmd = [sys.executable, "-m", "hot_warp.render", "--checkpoint", ck, "--data", data, "--skills", skill, "--clip",
                   str(args.clip), "--width", "240", "--height", "180", "--stride", "2", "--device", args.device, "--out",
                   os.path.relpath(gif, ROOT)]
            summary = render_gif(cmd, gif)
            rows[(hand, skill)] = {"gif": os.path.relpath(gif, os.path.join(ROOT, args.out)), "checkpoint": ck, "data": data, "obj": obj,
                                   "summary": summary.split("; ", 1)[-1], "render": " ".join(["python"] + cmd[1:]),
                                   "synth": " ".join(["python"] + synth[1:])}
    open_loop = {}
    if args.open_loop:
        data, synth = datasets.get(("mano", "bottle")) or gallery_data("mano", "bottle", list(META_SKILLS))
        for skill in progress(META_SKILLS, desc="gallery open-loop", unit="gif"):
            gif = os.path.join(gif_dir, f"mano_open_loop_{skill}.gif")
            cmd = [sys.executable, "-m", "hot_warp.render", "--open-loop", "--data", data, "--skills", skill, "--clip", str(args.clip),
                   "--width", "240", "--height", "180", "--stride", "2", "--device", args.device, "--out", os.path.relpath(gif, ROOT)]
            summary = render_gif(cmd, gif)
            open_loop[skill] = {"gif": os.path.relpath(gif, os.path.join(ROOT, args.out)), "summary": summary.split("; ", 1)[-1],
                                "render": " ".join(["python"] + cmd[1:]), "synth": " ".join(["python"] + synth[1:]), "data": data}
    md = markdown(rows, teachers, args.clip, open_loop)
    md_path = os.path.join(ROOT, args.out, "gallery.md")
    if not args.open_loop:  # keep the Open-Loop section (and its GIFs) of the last --open-loop run
        md += kept_open_loop(md_path)
    with open(md_path, "w") as f:
        f.write(md)
    write(f"wrote {os.path.join(args.out, 'gallery.md')} ({len(rows)} GIFs)")
    return 0


def kept_open_loop(md_path: str) -> str:
    """The Open-Loop section of the gallery page at ``md_path`` as it stands ("" when it has none)."""
    text = open(md_path).read() if os.path.exists(md_path) else ""
    start = text.find(OPEN_LOOP_HEADING)
    return "\n" + text[start:] if start >= 0 else ""


def markdown(rows: dict, teachers: dict, clip: int, open_loop: dict | None = None) -> str:
    lines = ["# Gallery", "",
             "Tracking rollouts of the trained teachers, one per hand and skill of the meta-skill table. Skin-coloured hand and "
             "blue object: the simulation (`hot_warp.env.TrackingEnv`, the teacher's mean action from the clip's first frame, "
             "no perturbation); translucent green: the reference clip. Each picture names the skill, the frame, whether the "
             "frame succeeds by the eval's rule (docs/metrics.md) and E_op / E_h. GIFs at 240x180, every second frame (30 fps, "
             "real time), on CPU (MuJoCo's offscreen renderer through EGL).", "",
             "Made by one command, `python bench/gallery.py` (add teachers with `--teacher HAND/SKILL=CHECKPOINT`); each "
             "GIF is the `python -m hot_warp.render` call under it. The clips are test clips of a dataset synthesised with "
             "seed 1 (the command under each GIF), so none of them is a clip the teachers trained on.", ""]
    for hand, name in HANDS.items():
        skills = [s for s in META_SKILLS if (hand, s) in rows or (hand, s) in teachers]
        if not skills:
            lines += [f"## {name}", "", "No teacher trained yet.", ""]
            continue
        lines += [f"## {name}", "", "| skill | rollout | checkpoint and clip |", "|---|---|---|"]
        for skill in META_SKILLS:
            r = rows.get((hand, skill))
            note = NOTES.get((hand, skill), "")
            if r:
                lines.append(f"| {skill.capitalize()} | ![{hand} {skill}]({r['gif']}) | `{r['checkpoint']}` ({note}); test clip {clip} of "
                             f"{skill} in `{r['data']}` ({r['obj']}): {r['summary']}.<br>`{r['render']}`<br>data: `{r['synth']}` |")
            elif (hand, skill) in teachers:
                ck = teachers[(hand, skill)]
                why = f"checkpoint `{ck}` not found" if ck else (note or "checkpoint not on this machine")
                lines.append(f"| {skill.capitalize()} | missing | {why}; with it: `python bench/gallery.py --teacher {hand}/{skill}=CHECKPOINT` |")
            else:
                lines.append(f"| {skill.capitalize()} | – | no teacher trained yet |")
        lines.append("")
    if open_loop:
        first = next(iter(open_loop.values()))
        lines += [OPEN_LOOP_HEADING, "",
                  "PD towards the reference's next wrist pose and the clip's squeezed finger targets (the residual policy's "
                  f"start, no checkpoint), test clip {clip} of each skill in `{first['data']}` (HOP {HOP_VERSION}); "
                  f"`python bench/gallery.py --open-loop`. Data: `{first['synth']}`.", "",
                  "| skill | Open-Loop rollout | frames that succeed and render command |", "|---|---|---|"]
        for skill, r in open_loop.items():
            lines.append(f"| {skill.capitalize()} | ![mano open-loop {skill}]({r['gif']}) | {r['summary']}.<br>`{r['render']}` |")
        lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
