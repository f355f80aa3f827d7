"""Carry phase of the hold test (``HoldTestConfig.carry_moves``) on the held grasps of a set, re-tested as stored (as the
env starts a clip), against how often Open-Loop drops each grasp's Move clips.

The carry phase turns the grasp about a random axis through the object's centre (and moves it) with the wrist's PD
targets while the object's weight pulls along a fixed direction: the motion of a Move clip without the rest of the env.
``--angles`` sweeps the turn per motion; ``--dt`` the physics rate (120 Hz = the env's 2 substeps, 240 Hz = 4). With ``--failures LOG`` (the output of ``bench/diag/move_failures.py`` on Move clips made from
this set), each grasp's Open-Loop failure rate is split by its carry verdict.

Usage: python bench/diag/carry_check.py [GRASP_SET] [--angles 30,120] [--moves 2] [--dt 120] [--failures LOG --data DIR --seeds 1]
"""
import argparse
import collections
import dataclasses
import json
import math
import os
import re
import time

import numpy as np

from hot_warp.hop.grasp_filter import HoldTestConfig, retest_stored
from hot_warp.hop.grasp_set import GraspSet


def failure_rates(log: str, data: str, seeds: int) -> dict[int, tuple[int, int]]:
    """grasp index -> (rollouts, Open-Loop failures): the failures from a move_failures.py log (it lists only grasps
    with a failure), the rollouts from the Move clips of ``data``'s manifest times ``seeds``."""
    with open(os.path.join(data, "manifest.json")) as f:
        clips = [c for c in json.load(f)["clips"] if c["composition"] == "move"]
    out = {g: (seeds * n, 0) for g, n in collections.Counter(c["grasps"][0] for c in clips).items()}
    with open(log) as f:
        for line in f:
            m = re.match(r"\s+grasp (\d+): (\d+) rollouts, HOT (\d+), Open-Loop (\d+)", line)
            if m:
                g = int(m.group(1))
                if out.get(g, (0, 0))[0] != int(m.group(2)):
                    raise ValueError(f"{log}: grasp {g} has {m.group(2)} rollouts, the manifest of {data} gives {out.get(g, (0, 0))[0]}")
                out[g] = (int(m.group(2)), int(m.group(4)))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("grasps", nargs="?", default="hop/data/grasps_mano_bottle")
    ap.add_argument("--angles", default="30,120", help="turn per carry motion [deg], comma-separated")
    ap.add_argument("--moves", type=int, default=2, help="carry motions")
    ap.add_argument("--distance", type=float, default=0.3, help="translation per carry motion [m]")
    ap.add_argument("--dt", type=float, default=120.0, help="physics rate [Hz]")
    ap.add_argument("--draws", type=int, default=1)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--failures", default=None, help="move_failures.py log of Move clips from this set")
    ap.add_argument("--data", default=None, help="the clip folder that log evaluated (its manifest gives each clip's grasp)")
    ap.add_argument("--seeds", type=int, default=1, help="the seeds that log ran")
    a = ap.parse_args()
    gs = GraspSet.load(a.grasps)
    idx = np.flatnonzero(gs.held)
    sub = gs.subset(idx)
    rates = failure_rates(a.failures, a.data, a.seeds) if a.failures else None
    for ang in (float(x) for x in a.angles.split(",")):
        dt = 1.0 / a.dt
        cfg = dataclasses.replace(HoldTestConfig(), dt=dt, check_every=int(round(6 * a.dt / 120)), verify_draws=a.draws,
                                  carry_moves=a.moves, carry_angle=math.radians(ang), carry_distance=a.distance)
        t0 = time.time()
        r = retest_stored(sub, a.device, cfg)
        carried = (r["carry_shift"] < cfg.carry_max_shift) & (r["carry_rotation"] < cfg.carry_max_rotation)
        print(f"== turn {ang:g} deg x {a.moves}, {a.distance} m, {a.dt:g} Hz: {int(r['held'].sum())} of {len(idx)} held grasps "
              f"hold again and carry ({int(carried.sum())} carry; {time.time() - t0:.0f} s)", flush=True)
        print("   carry shift [cm] per grasp: " + " ".join(f"{gs_i}:{100 * s:.1f}" for gs_i, s in zip(idx, r["carry_shift"])))
        if rates:
            for name, mask in (("carry", carried), ("drop in carry", ~carried)):
                n = sum(rates.get(int(i), (0, 0))[0] for i in idx[mask])
                f = sum(rates.get(int(i), (0, 0))[1] for i in idx[mask])
                print(f"   {name:14s} {int(mask.sum()):3d} grasps: Open-Loop fails {f} of their {n} Move rollouts "
                      f"({100 * f / max(n, 1):.1f}%)")


if __name__ == "__main__":
    main()
