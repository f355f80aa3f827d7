"""Does a flying object follow its reference? Open-Loop's object errors frame by frame before the first contact.

Plays the first ``--clips`` clips of one skill (default Catch: the object flies into the open hand) with the squeezed
Open-Loop from each clip's exact first frame (no perturbation, no failure resets; ``hot_warp.playback.open_loop_fingers``) and prints, for
every ``--every``-th frame until the earliest first reference contact among the clips, the mean E_op [cm] and E_or
[deg] over the clips. Before any contact nothing but the reset's start velocity, gravity and the integrator moves the
object, so E_op measures how well a flight starts on its reference parabola (kernels/reset.py) and E_or how well the
reference's spin is one a rigid body keeps.

Usage:
    python bench/diag/flight_drift.py --data DIR [--skill catch] [--clips 8] [--every 5] [--device cpu]

8 Catch clips take about 20 s on 2 CPU cores.
"""

from __future__ import annotations

import argparse

import numpy as np

from hot_warp.cli import UserError, markdown_stdout, run_cli
from hot_warp.config import EnvConfig
from hot_warp.playback import open_loop_fingers
from hot_warp.runs import eval_split, select_skills


def drift(ds, skill_clips: int, device: str) -> tuple[np.ndarray, np.ndarray, int]:
    """``(e_op [T, C] m, e_or [T, C] rad, frames)``: Open-Loop's object errors at frames 0..frames-1 of the first
    ``skill_clips`` clips of ``ds``, up to the earliest first reference contact."""
    clips = np.arange(min(skill_clips, len(ds.clip_start)))
    first_contact = []
    for c in clips:
        s, n = int(ds.clip_start[c]), int(ds.clip_len[c])
        touch = np.flatnonzero(ds.contact[s : s + n].any(axis=1))
        first_contact.append(int(touch[0]) if len(touch) else n)
    frames = min(first_contact)
    if frames < 2:
        raise UserError(f"a clip is in reference contact from frame {frames}: no flight to measure")
    _, errors = open_loop_fingers(ds, EnvConfig(hand=ds.manifest["hand"], obj=ds.manifest["object"], device=device), clips)
    e_op = np.stack([e[:frames, 0] for e in errors], axis=1)
    e_or = np.stack([e[:frames, 1] for e in errors], axis=1)
    return e_op, e_or, frames


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--data", required=True, help="dataset folder (its test split, else the folder itself)")
    p.add_argument("--skill", default="catch", help="the skill whose clips are played")
    p.add_argument("--clips", type=int, default=8, help="first N clips of the skill")
    p.add_argument("--every", type=int, default=5, help="print every N-th frame")
    p.add_argument("--device", default="cpu", help="Warp device")
    a = p.parse_args(argv)
    if a.clips < 1 or a.every < 1:
        raise UserError("--clips and --every must be >= 1")
    ds = select_skills(eval_split(a.data), [a.skill])
    with markdown_stdout():
        e_op, e_or, frames = drift(ds, a.clips, a.device)
    print(f"# Open-Loop object errors before the first contact: {min(a.clips, len(ds.clip_start))} {a.skill} clips of {a.data}\n")
    print(f"frames before the earliest first reference contact: {frames}; device {a.device}\n")
    print("| frame | E_op [cm] | E_or [deg] |\n|---|---|---|")
    for t in list(range(0, frames, a.every)) + ([frames - 1] if (frames - 1) % a.every else []):
        print(f"| {t} | {100 * e_op[t].mean():.2f} | {np.degrees(e_or[t].mean()):.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
