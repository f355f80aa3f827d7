"""An imported hand end to end on the CPU: import → grasps + hold test → clips → PPO iterations → evaluation.

The hand is not a built-in asset: the built-in Allegro written as URDF with every link frame turned by a random
rotation (``rotated_allegro_urdf``). It is imported (the library call behind ``python -m hot_warp.assets
import-hand``) into an asset root under ``tmp_path`` (``HOT_WARP_ASSETS``: the library's ``ASSETS_DIR``, patched
for this process and set for any child), whose ``objects/`` links to the installed objects; nothing is written to
the repository's ``assets_usd/``. Every later stage finds the hand by its name, as the command lines do.

Settings (seed 0, CPU): 16 grasp candidates of 1500 optimisation steps on the bottle, hold-tested (3/16 held when
written; the test needs >= 1); 3 ``move`` clips from the held grasps (2 train, 1 test; ``grasp`` clips start on
the ground, where the Allegro's bottle grasps rarely keep the hand above it: skills.ground_feasible), 16 rest-pose
drops; 2 PPO iterations of the ``tiny`` preset; one evaluation seed over the test clip.
"""

from __future__ import annotations

import glob
import json
import math
import os

import numpy as np
import pytest

pytest.importorskip("newton")
pytest.importorskip("torch")
pytest.importorskip("mujoco")

from hot_warp import constants  # noqa: E402
from hot_warp.assets import library  # noqa: E402
from hot_warp.constants import REPO_ROOT  # noqa: E402

from .test_import_hand import rotated_allegro_urdf  # noqa: E402

HAND = "imported_allegro"
OBJECT = "bottle"
SKILL = "move"
GRASP_COUNT, GRASP_STEPS = 16, 1500
CLIPS = 3


@pytest.fixture
def asset_root(tmp_path, monkeypatch):
    """An asset root under ``tmp_path``: an empty ``hands/`` and ``objects/`` linking to the installed objects."""
    root = tmp_path / "assets"
    (root / "hands").mkdir(parents=True)
    os.symlink(library.objects_dir(), root / "objects", target_is_directory=True)
    monkeypatch.setenv("HOT_WARP_ASSETS", str(root))
    monkeypatch.setattr(constants, "ASSETS_DIR", str(root))
    monkeypatch.setattr(library, "ASSETS_DIR", str(root))
    return root


def test_imported_hand_end_to_end(tmp_path, asset_root):
    from hot_warp.assets.import_hand import import_hand
    from hot_warp.eval import main as eval_main
    from hot_warp.hop.clips import ClipDataset
    from hot_warp.hop.grasp_set import GraspSet
    from hot_warp.hop.synth import SynthConfig, make_grasps, synthesize_dataset
    from hot_warp.train import main as train_main

    assert HAND not in library.list_hands(os.path.join(REPO_ROOT, "assets_usd"))  # not a built-in asset

    # (1)-(2) write the hand file and import it where the pipeline looks for hands
    report: list[str] = []
    urdf = rotated_allegro_urdf(tmp_path, seed=0)
    usd = import_hand(urdf, HAND, library.hands_dir(), report=report)
    assert os.path.dirname(usd) == str(asset_root / "hands") and os.path.exists(usd.replace(".usda", ".json"))
    assert any(line.startswith("palm normal") for line in report)
    assert library.list_hands() == [HAND]
    spec = library.load_hand_spec(HAND)
    dof_names = [d.name for d in spec.finger_dofs]
    assert spec.name == HAND and len(dof_names) == 16 and len(spec.fingertips) == 4

    # (3) grasp synthesis and the in-simulation hold test
    grasps = make_grasps(HAND, OBJECT, GRASP_COUNT, seed=0, device="cpu", steps=GRASP_STEPS, do_filter=True)
    assert len(grasps) == GRASP_COUNT and (grasps.hand, grasps.object) == (HAND, OBJECT)
    assert list(grasps.dof_names) == dof_names
    assert grasps.wrist_pos.shape == (GRASP_COUNT, 3) and grasps.finger_q.shape == (GRASP_COUNT, 16)
    assert np.isfinite(grasps.wrist_pos).all() and np.isfinite(grasps.finger_q).all()
    held = int(grasps.held.sum())
    assert held >= 1, f"no held grasp of {GRASP_COUNT}"
    grasp_dir = str(tmp_path / "grasps")
    grasps.save(grasp_dir)
    assert int(GraspSet.load(grasp_dir).held.sum()) == held

    # (4) clips from the held grasps
    data = str(tmp_path / "data")
    train, test = synthesize_dataset(SynthConfig(hand=HAND, obj=OBJECT, skills=(SKILL,), clips=CLIPS, grasps=grasp_dir, rest_drops=16,
                                                 test_fraction=0.34, seed=0, device="cpu", workers=1), data)
    assert test is not None and len(train) + len(test) == CLIPS and len(test) >= 1
    for split in ("train", "test"):
        ds = ClipDataset.load(os.path.join(data, split))
        m = ds.manifest
        assert (m["hand"], m["object"], m["grasp_source"], m["num_grasps"]) == (HAND, OBJECT, "held", held)
        assert list(m["dof_names"]) == dof_names and m["skills"] == [SKILL]
        assert ds.finger_q.shape == (ds.num_frames, 16) and ds.hand_keypoints.shape[1:] == (len(spec.keypoints), 3)
        assert int(ds.clip_len.sum()) == ds.num_frames and (ds.clip_len > 1).all()
        assert np.isfinite(ds.wrist_pos).all() and np.isfinite(ds.obj_pos).all() and np.isfinite(ds.finger_q).all()

    # (5) a few PPO iterations (tiny preset)
    runs = str(tmp_path / "runs")
    assert train_main(["--data", data, "--skills", SKILL, "--preset", "tiny", "--device", "cpu", "--max-iterations", "2",
                       "--runs", runs, "--no-eval", "--save-interval", "1"]) == 0
    (run,) = glob.glob(os.path.join(runs, f"{SKILL}__{HAND}__{OBJECT}__0__*"))
    with open(os.path.join(run, "config.json")) as f:
        cfg = json.load(f)
    assert (cfg["env"]["hand"], cfg["env"]["obj"], cfg["preset"]["name"]) == (HAND, OBJECT, "tiny")
    checkpoint = os.path.join(run, "model_1.pt")
    assert os.path.exists(checkpoint)

    # (6) evaluation: HOT and the Open-Loop baselines, finite SR and E_op
    out = str(tmp_path / "eval.json")
    assert eval_main(["--checkpoint", checkpoint, "--data", os.path.join(data, "test"), "--seeds", "1", "--device", "cpu", "--json", out]) == 0
    with open(out) as f:
        rep = json.load(f)
    assert (rep["hand"], rep["object"], rep["clips"], rep["seeds"]) == (HAND, OBJECT, len(test), 1)
    for method in ("hot", "open_loop_squeezed", "open_loop_paper"):
        for row in (rep["methods"][method]["per_skill"][SKILL], rep["methods"][method]["paper"]["per_skill"][SKILL]):
            assert 0.0 <= row["sr"] <= 1.0 and math.isfinite(row["e_op_cm"]) and row["e_op_cm"] >= 0.0, (method, row)
