"""bench/clip_bench.py: records are well-formed (no timing thresholds)."""

import json
import math
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "bench"))


def test_clip_bench_records(tmp_path):
    import clip_bench

    out = str(tmp_path / "clips.json")
    assert clip_bench.main(["--clips", "4", "--workers", "1", "--kinds", "grasp,catch,grasp-move-place", "--rest-drops", "8", "--json", out]) == 0
    with open(out) as f:
        recs = json.load(f)
    assert [r["kind"] for r in recs] == ["grasp", "catch", "grasp-move-place"]
    for r in recs:
        assert r["clips"] == 4 and r["frames"] >= 4 * 30 and r["device"].startswith("cpu (")
        assert math.isfinite(r["clips_per_s"]) and r["clips_per_s"] > 0 and r["frames_per_s"] > r["clips_per_s"]
    assert os.path.exists(str(tmp_path / "clips.md"))
