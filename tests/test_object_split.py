"""The object split of the generalisation study (hot_warp/assets/split.py, docs/objects.md): 15 training and 5 unseen
objects, disjoint, every one installed, at least two of the unseen ones imported from mesh files, and every one builds
into a TrackingEnv on the CPU and rests there in its declared pose while the hand hovers beside it."""

import hashlib
import os

import numpy as np
import pytest

from hot_warp.assets.library import load_object_geometry, object_meta
from hot_warp.assets.split import SPLITS, TRAIN_OBJECTS, UNSEEN_OBJECTS, split_objects
from hot_warp.config import EnvConfig
from hot_warp.constants import ASSETS_DIR
from hot_warp.env import TrackingEnv

from .envutil import hover_clips


def _imported(name: str) -> bool:
    return str(object_meta(name).get("source", "")).startswith("import:")


def test_split_sizes_and_disjoint():
    assert len(TRAIN_OBJECTS) == 15 and len(set(TRAIN_OBJECTS)) == 15
    assert len(UNSEEN_OBJECTS) >= 5 and len(set(UNSEEN_OBJECTS)) == len(UNSEEN_OBJECTS)
    assert not set(TRAIN_OBJECTS) & set(UNSEEN_OBJECTS)
    assert split_objects("all") == TRAIN_OBJECTS + UNSEEN_OBJECTS and set(SPLITS) == {"train", "unseen", "all"}
    with pytest.raises(ValueError, match="unknown object split"):
        split_objects("test")


def test_every_object_is_installed_with_geometry():
    for name in split_objects("all"):
        meta = object_meta(name)
        assert meta["name"] == name and meta["mass"] > 0.0
        visual, colliders = load_object_geometry(name)
        assert len(visual.faces) > 0 and len(colliders) == meta["collider_count"]


def test_unseen_set_holds_at_least_two_objects_imported_from_mesh_files_with_their_sources():
    imported = [o for o in UNSEEN_OBJECTS if _imported(o)]
    assert len(imported) >= 2
    assert not any(_imported(o) for o in TRAIN_OBJECTS)
    for name in imported:
        folder = os.path.join(ASSETS_DIR, "objects", name)
        with open(os.path.join(folder, "SOURCE.md")) as f:
            source = f.read()
        assert "licence" in source.lower()
        mesh = os.path.join(folder, f"{name}.obj")
        assert os.path.getsize(mesh) < 1 << 20  # a committed mesh stays small
        # the asset is the import of the committed file (its sha256 prefix is in the asset's source)
        with open(mesh, "rb") as f:
            digest = hashlib.sha256(f.read()).hexdigest()[:16]
        assert object_meta(name)["source"].startswith(f"import:{name}.obj sha256:{digest}")


def _resting_clips(obj: str) -> dict:
    """Hover clips (tests/envutil.py) with the object in its declared rest orientation and height."""
    clips = hover_clips(obj=obj)
    meta = object_meta(obj)
    clips["obj_quat"][:] = np.asarray(meta["rest_orientation"], dtype=np.float32)
    clips["obj_pos"][:, 2] = meta["rest_height"]
    return clips


@pytest.mark.parametrize("obj", split_objects("all"))
def test_object_builds_into_an_env_on_cpu(obj):
    env = TrackingEnv(EnvConfig(obj=obj, num_envs=2, perturb_scale=0.0, device="cpu"), _resting_clips(obj))
    env.reset(frames=0)
    for _ in range(10):
        obs, _, done, info = env.step(open_loop=True)
    metrics = info["metrics"].cpu().numpy()
    assert np.isfinite(obs.cpu().numpy()).all() and not done.cpu().numpy().any()
    assert metrics[:, 2].max() < 0.01  # the hand tracks its hover path
    assert metrics[:, 0].max() < 0.03  # the object stays where it rests (the flower settles 1.5 cm, the banana 0.6)
