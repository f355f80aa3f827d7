"""Where the held grasps of grasp sets hold: the hold test's contacts against the synthesised ones (CPU, minutes).

    python bench/diag/hold_contacts.py hop/data/grasps_allegro_bottle [MORE_SETS...] [--json OUT.json]

For the held grasps of each set, as stored, it simulates the hold test's settle phase (``record_hold_contacts``:
the start of the verification re-test, no loads) and reads the hand–object contacts that carry force at its end.
Per set (a markdown row each): the share of grasps in force closure (Ferrari–Canny ε > 0) at the synthesised contacts
(``contact_points``) and at the simulation's contacts, at μ = 0.5 and at the object's friction; the friction the
simulation applies; how far the synthesised contact points are from the nearest simulated contact (median, and the
share more than 5 mm away); the grasps with a palm contact and the share of the normal force on bodies other than
the fingertips; the grasps with a contact deeper than 5 mm and the median total normal force
(docs/experiments/grasp-force-closure.md).
"""

import argparse
import json
import os
import time

import numpy as np

from hot_warp.assets.library import load_hand_spec
from hot_warp.hop.force_closure import ferrari_canny, object_friction
from hot_warp.hop.grasp_filter import record_hold_contacts
from hot_warp.hop.grasp_set import GraspSet


def measure(path: str) -> dict:
    """The row of one grasp set (see the module docstring)."""
    full = GraspSet.load(path)
    g = full.subset(np.flatnonzero(full.held))
    spec = load_hand_spec(g.hand)
    tips = {i for i, b in enumerate(spec.bodies) if b.name in set(spec.fingertips)}
    mu_obj = object_friction(g.object)
    t = time.perf_counter()
    res = record_hold_contacts(g)
    sim_s = time.perf_counter() - t
    on = (res["settled_contact_body"] >= 0) & (res["settled_contact_force"] > 0.0)
    row = {"set": os.path.basename(os.path.normpath(path)), "hand": g.hand, "grasps": len(full), "held": len(g), "mu_object": mu_obj,
           "simulate_s": round(sim_s, 1), "settled": int(res["held"].sum())}
    for mu in (0.5, mu_obj):
        syn = [ferrari_canny(g.contact_points[i], g.contact_normals[i], mu) for i in range(len(g))]
        sim = [ferrari_canny(res["settled_contact_points"][i][on[i]], res["settled_contact_normals"][i][on[i]], mu) if on[i].any() else 0.0
               for i in range(len(g))]
        row[f"fc_synthesis_mu{mu:g}"] = float(np.mean(np.asarray(syn) > 0))
        row[f"fc_simulation_mu{mu:g}"] = float(np.mean(np.asarray(sim) > 0))
    row["mu_simulation"] = sorted({round(float(x), 4) for x in res["settled_contact_friction"][on]})
    gap = []
    for i in range(len(g)):
        p = res["settled_contact_points"][i][on[i]]
        if len(p):
            gap.extend(np.linalg.norm(g.contact_points[i][:, None] - p[None], axis=-1).min(axis=1))
    gap = np.asarray(gap)
    row["synthesis_to_simulation_median_mm"] = float(np.median(gap) * 1e3) if gap.size else None
    row["synthesis_over_5mm"] = float(np.mean(gap > 0.005)) if gap.size else None
    body, force = res["settled_contact_body"], np.where(on, res["settled_contact_force"], 0.0)
    row["palm_contact"] = float(np.mean((on & (body == 0)).any(axis=1)))
    off_tip = np.isin(body, list(tips), invert=True) & on
    row["force_off_fingertips"] = float((force * off_tip).sum() / max(force.sum(), 1e-12))
    row["contacts_median"] = float(np.median(on.sum(axis=1)))
    row["deeper_than_5mm"] = float(np.mean((on & (res["settled_contact_dist"] < -0.005)).any(axis=1)))
    row["total_force_median_n"] = float(np.median(force.sum(axis=1)))
    return row


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("sets", nargs="+", help="grasp set folders")
    p.add_argument("--json", default=None, help="also write the rows here")
    args = p.parse_args()
    rows = [measure(s) for s in args.sets]
    mu = rows[0]["mu_object"]
    print(f"| set | held | FC synth μ=0.5 / {mu:g} | FC sim contacts μ=0.5 / {mu:g} | sim μ | synth→sim median, >5 mm | palm | force off tips "
          "| contacts | >5 mm deep | total force |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        m = r["mu_object"]
        print(f"| {r['set']} | {r['held']} | {r['fc_synthesis_mu0.5']:.0%} / {r[f'fc_synthesis_mu{m:g}']:.0%} | "
              f"{r['fc_simulation_mu0.5']:.0%} / {r[f'fc_simulation_mu{m:g}']:.0%} | {', '.join(f'{x:g}' for x in r['mu_simulation'])} | "
              f"{r['synthesis_to_simulation_median_mm']:.1f} mm, {r['synthesis_over_5mm']:.0%} | {r['palm_contact']:.0%} | "
              f"{r['force_off_fingertips']:.0%} | {r['contacts_median']:.0f} | {r['deeper_than_5mm']:.0%} | {r['total_force_median_n']:.0f} N |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
