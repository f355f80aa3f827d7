"""Which success threshold the unsuccessful frames miss, and where in the clip, for a checkpoint and Open-Loop.

Clip SR counts a rollout only if every frame succeeds (E_op < 5 cm, E_or < 30 deg, E_h < 5 cm), so a policy with high
frame SR can still finish few clips. Per method: the unsuccessful frames of rollouts that did not fail, split by the
thresholds they miss (object position, object orientation, hand; a frame can miss several), the share of rollouts
with at least one such frame, and where those frames sit in the clip (tenths of its length), and the largest hand and wrist errors near its end. Same rollouts as
``hot_warp.eval`` (``bench/diag/move_failures.py``'s env and seeds).

Usage: python bench/diag/frame_misses.py CHECKPOINT TEST_DIR [--skills place] [--seeds 2] [--device cpu]
"""
import numpy as np


from move_failures import checkpoint_probe, trace  # noqa: I001  (the diag folder is on sys.path)


def report(name, rolls, tc) -> None:
    live = [r for r in rolls if r[6] < 0]  # move_failures.trace's tuples
    miss = [~r[5] for r in live]
    n_miss = sum(int(m.sum()) for m in miss)
    frames = sum(r[2] for r in rolls)
    print(f"== {name}: {len(rolls)} rollouts, {frames} frames, {len(rolls) - len(live)} failed; "
          f"{n_miss} unsuccessful frames in the {len(live)} that did not fail, in {sum(bool(m.any()) for m in miss)} of them")
    if not n_miss:
        return
    op = sum(int((m & (r[3] >= tc.success_obj_pos)).sum()) for m, r in zip(miss, live))
    orr = sum(int((m & (r[7] >= tc.success_obj_rot)).sum()) for m, r in zip(miss, live))
    h = sum(int((m & (r[4] >= tc.success_hand)).sum()) for m, r in zip(miss, live))
    print(f"   missing E_op {op} ({100 * op / n_miss:.0f}%), E_or {orr} ({100 * orr / n_miss:.0f}%), E_h {h} ({100 * h / n_miss:.0f}%)"
          f"; rollouts with an E_h miss {sum(bool((m & (r[4] >= tc.success_hand)).any()) for m, r in zip(miss, live))}, "
          f"an E_or miss {sum(bool((m & (r[7] >= tc.success_obj_rot)).any()) for m, r in zip(miss, live))}")
    tenth = np.zeros(10, dtype=int)
    for m, r in zip(miss, live):
        idx = np.nonzero(m)[0]
        np.add.at(tenth, np.minimum(9, (10 * idx) // max(r[2], 1)), 1)
    print("   by tenth of the clip: " + " ".join(f"{100 * v / n_miss:.0f}%" for v in tenth))
    eh_end = [100 * np.nanmax(r[4][int(0.8 * r[2]):]) for r in live]
    ewp_end = [100 * np.nanmax(r[8][int(0.8 * r[2]):]) for r in live]
    print(f"   max over the last fifth of the clip: E_h median {np.median(eh_end):.2f} cm, p90 {np.percentile(eh_end, 90):.2f} cm; "
          f"wrist position error median {np.median(ewp_end):.2f} cm, p90 {np.percentile(ewp_end, 90):.2f} cm")


def main():
    a, ds, env, policy = checkpoint_probe(__doc__, skills="place")
    n = len(ds.clip_start)
    for name, pol in (("hot", policy), ("open_loop", None)):
        report(name, trace(env, list(range(n)), a.seeds, pol), env.cfg.termination)


if __name__ == "__main__":
    main()
