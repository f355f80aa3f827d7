"""The first PER_SKILL clips of each skill of a clip dataset, saved as another dataset (the diag A/Bs' test clips).

Usage: python bench/diag/test_subset.py SRC_DIR DEST_DIR [PER_SKILL=10]
"""

import sys

import numpy as np

from hot_warp.hop.clips import ClipDataset


def main(argv: list[str]) -> int:
    if len(argv) not in (2, 3):
        print(__doc__.strip().splitlines()[-1], file=sys.stderr)
        return 2
    per_skill = int(argv[2]) if len(argv) == 3 else 10
    ds = ClipDataset.load(argv[0])
    idx = np.concatenate([np.flatnonzero(ds.skill_id == k)[:per_skill] for k in range(len(ds.skills))])
    ds.subset(idx).save(argv[1])
    print(f"{len(idx)} test clips ({', '.join(ds.skills)}) -> {argv[1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
