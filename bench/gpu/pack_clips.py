"""Pack the clips of some skills of a dataset folder (train/ and test/) into one gzipped tarball that comes back from
the GPU machine (a file of $OUT is at most 16 MiB) and travels to a later one (bench/gpu/README.md, "Refined clips").

Usage:
    python bench/gpu/pack_clips.py DATA OUT.tgz --skills rotate,catch,regrasp [--name bottle]

The tarball holds NAME/train and NAME/test (NAME defaults to DATA's folder name), each with only the clips of
``--skills`` (their manifests' ``clips`` entries, refinement records included, kept).
"""

from __future__ import annotations

import argparse
import os
import sys
import tarfile
import tempfile

from hot_warp.cli import UserError
from hot_warp.hop.clips import ClipDataset
from hot_warp.runs import select_skills

LIMIT = 16 * 2**20


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("data", help="dataset folder with train/ and test/")
    p.add_argument("out", help="the tarball (.tgz)")
    p.add_argument("--skills", required=True, help="comma-separated skills whose clips are packed")
    p.add_argument("--name", default="", help="top folder in the tarball (default: DATA's name)")
    a = p.parse_args(argv)
    skills = [s for s in a.skills.split(",") if s]
    name = a.name or os.path.basename(os.path.normpath(a.data))
    with tempfile.TemporaryDirectory() as tmp:
        for split in ("train", "test"):
            try:
                select_skills(ClipDataset.load(os.path.join(a.data, split)), skills).save(os.path.join(tmp, name, split))
            except (OSError, ValueError, UserError) as e:
                raise SystemExit(f"error: {a.data}/{split}: {e}") from None
        with tarfile.open(a.out + ".tmp", "w:gz") as tar:
            tar.add(os.path.join(tmp, name), arcname=name)
    os.replace(a.out + ".tmp", a.out)
    size = os.path.getsize(a.out)
    print(f"{a.out}: {name} ({','.join(skills)}), {size / 2**20:.1f} MiB" + (" - over the 16 MiB a file may have" if size > LIMIT else ""))
    return 0 if size <= LIMIT else 1


if __name__ == "__main__":
    sys.exit(main())
