"""The clip dataset (schema ``hot_warp.clips/1``): hand-object reference trajectories for the tracker.

A dataset is a folder holding ``clips.npz`` (the arrays) and ``manifest.json``. Clips are concatenated along
the frame axis T; ``clip_start``/``clip_len`` index them. All poses are in the world frame (z-up, metres),
quaternions are xyzw, angles radians, 60 frames per second.

=====================  ================  ==============================================================
key                    shape, dtype      meaning
=====================  ================  ==============================================================
``wrist_pos``          [T, 3] float32    wrist (root body) position [m]
``wrist_quat``         [T, 4] float32    wrist orientation, xyzw, unit
``finger_q``           [T, D] float32    finger joint angles in the manifest's ``dof_names`` order [rad]: where
                                         the fingers are (keypoints and contact labels are computed from it)
``finger_target``      [T, D] float32    finger PD targets that produce ``finger_q`` [rad]: beyond it where the
                                         hand squeezes a held object (a held grasp's ``finger_target``), else
                                         equal. Open-Loop commands it and the policy observes it as its
                                         finger goal.
                                         Optional in a file (datasets written before it existed): loaded as
                                         ``finger_q``
``hand_keypoints``     [T, K, 3] f32     hand keypoints [m] (K = 21 for MANO topology)
``obj_pos``            [T, 3] float32    object position [m]
``obj_quat``           [T, 4] float32    object orientation, xyzw, unit
``contact``            [T, F] bool       reference contact of each fingertip with the object
``clip_start``         [C] int64         first frame of each clip
``clip_len``           [C] int64         frame count of each clip (> 0)
``skill_id``           [C] int32         index into the manifest's ``skills``
=====================  ================  ==============================================================

``manifest.json`` holds ``schema``, ``hand``, ``dof_names`` (the D finger DoF names), ``object``,
``object_scale``, ``fps`` (60), ``skills``, ``seed``, ``hop_version``, ``split`` (``train``, ``test`` or
``all``) and optionally ``fingertips`` (F names, the ``contact`` columns), ``keypoint_names`` (K names) and
``clips`` (one JSON object per clip, e.g. ``{"composition": "grasp-move-place", "grasps": [3]}``). ``grasps``
indexes the grasps ``hop synth`` used, which is the set's held subset when any grasp is held (``grasp_source``
``"held"``: index i is ``GraspSet.subset(set.held)``'s i-th grasp, not the set's), else its threshold-passing subset.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os

import numpy as np

from hot_warp.assets.atomic import atomic_write_bytes, atomic_write_text, read_json, read_npz

from .version import HOP_VERSION

CLIP_SCHEMA = "hot_warp.clips/1"
CLIPS_FILE = "clips.npz"
MANIFEST_FILE = "manifest.json"
FPS = 60
QUAT_TOL = 1e-3
"""Allowed deviation of a stored quaternion's norm from 1."""
SPLITS = ("train", "test", "all")

FRAME_KEYS = ("wrist_pos", "wrist_quat", "finger_q", "finger_target", "hand_keypoints", "obj_pos", "obj_quat", "contact")
"""Per-frame arrays (leading dimension T)."""
CLIP_KEYS = ("clip_start", "clip_len", "skill_id")
"""Per-clip arrays (leading dimension C)."""
ARRAY_KEYS = FRAME_KEYS + CLIP_KEYS
OPTIONAL_KEYS = {"finger_target": "finger_q"}
"""Keys a file (or a clip dict) may lack, with the key whose values they take."""

# key -> (trailing shape with symbols D/K/F, dtype)
_SCHEMA: dict[str, tuple[tuple, np.dtype]] = {
    "wrist_pos": ((3,), np.dtype(np.float32)),
    "wrist_quat": ((4,), np.dtype(np.float32)),
    "finger_q": (("D",), np.dtype(np.float32)),
    "finger_target": (("D",), np.dtype(np.float32)),
    "hand_keypoints": (("K", 3), np.dtype(np.float32)),
    "obj_pos": ((3,), np.dtype(np.float32)),
    "obj_quat": ((4,), np.dtype(np.float32)),
    "contact": (("F",), np.dtype(np.bool_)),
    "clip_start": ((), np.dtype(np.int64)),
    "clip_len": ((), np.dtype(np.int64)),
    "skill_id": ((), np.dtype(np.int32)),
}

_MANIFEST_TYPES: dict[str, tuple] = {
    "schema": (str,),
    "hand": (str,),
    "dof_names": (list,),
    "object": (str,),
    "object_scale": (int, float),
    "fps": (int,),
    "skills": (list,),
    "seed": (int,),
    "hop_version": (str,),
    "split": (str,),
}


@dataclasses.dataclass
class ClipDataset:
    """Concatenated hand-object clips plus their manifest (see the module docstring for the keys)."""

    wrist_pos: np.ndarray
    """[T, 3] wrist position [m]."""
    wrist_quat: np.ndarray
    """[T, 4] wrist orientation, xyzw."""
    finger_q: np.ndarray
    """[T, D] finger joint angles [rad]."""
    hand_keypoints: np.ndarray
    """[T, K, 3] hand keypoints [m]."""
    obj_pos: np.ndarray
    """[T, 3] object position [m]."""
    obj_quat: np.ndarray
    """[T, 4] object orientation, xyzw."""
    contact: np.ndarray
    """[T, F] per-fingertip reference contact."""
    clip_start: np.ndarray
    """[C] first frame of each clip."""
    clip_len: np.ndarray
    """[C] frame count of each clip."""
    skill_id: np.ndarray
    """[C] index into ``manifest["skills"]``."""
    manifest: dict
    """The manifest (schema, hand, dof_names, object, object_scale, fps, skills, seed, hop_version, split, ...)."""
    finger_target: np.ndarray | None = None
    """[T, D] finger PD targets [rad] (default: ``finger_q``)."""

    def __post_init__(self) -> None:
        if self.finger_target is None:
            self.finger_target = np.array(self.finger_q, copy=True)
        for key in ARRAY_KEYS:
            setattr(self, key, np.ascontiguousarray(np.asarray(getattr(self, key)), dtype=_SCHEMA[key][1]))

    # ---- construction ---------------------------------------------------------------------------------
    @classmethod
    def from_clips(
        cls,
        clips: list[dict],
        *,
        hand: str,
        dof_names: list[str],
        object_name: str,
        skills: list[str] | None = None,
        object_scale: float = 1.0,
        seed: int = 0,
        split: str = "all",
        fingertips: list[str] | None = None,
        keypoint_names: list[str] | None = None,
        extra: dict | None = None,
    ) -> ClipDataset:
        """Concatenate clip dicts (as returned by :mod:`.skills`) into a dataset.

        Args:
            clips: one dict per clip with the per-frame arrays (``FRAME_KEYS``), a ``skill`` name and optional
                JSON-serialisable metadata under ``meta``.
            hand: hand asset name.
            dof_names: finger DoF names (the ``finger_q`` columns).
            object_name: object asset name.
            skills: skill names defining ``skill_id``; defaults to the clips' skills in first-seen order.
            object_scale: object scale factor relative to its asset.
            seed: generator seed recorded in the manifest.
            split: ``train``, ``test`` or ``all``.
            fingertips: names of the ``contact`` columns.
            keypoint_names: names of the K hand keypoints.
            extra: more manifest keys (JSON-serialisable).

        Returns:
            The validated dataset.
        """
        if skills is None:
            skills = []
            for c in clips:
                if c["skill"] not in skills:
                    skills.append(c["skill"])
        skill_index = {s: i for i, s in enumerate(skills)}
        if not clips:
            raise ValueError("from_clips: no clips")
        lens = np.array([len(c["wrist_pos"]) for c in clips], dtype=np.int64)
        arrays = {k: np.concatenate([np.asarray(c[k] if k in c else c[OPTIONAL_KEYS[k]]) for c in clips], axis=0) for k in FRAME_KEYS}
        arrays["clip_len"] = lens
        arrays["clip_start"] = np.concatenate([[0], np.cumsum(lens)[:-1]]).astype(np.int64)
        try:
            arrays["skill_id"] = np.array([skill_index[c["skill"]] for c in clips], dtype=np.int32)
        except KeyError as e:
            raise ValueError(f"from_clips: clip skill {e} is not in skills {skills}") from None
        manifest = {
            "schema": CLIP_SCHEMA,
            "hand": hand,
            "dof_names": list(dof_names),
            "object": object_name,
            "object_scale": float(object_scale),
            "fps": FPS,
            "skills": list(skills),
            "seed": int(seed),
            "hop_version": HOP_VERSION,
            "split": split,
            "quat_order": "xyzw",
            "clips": [_jsonable(c.get("meta", {})) for c in clips],
        }
        if fingertips is not None:
            manifest["fingertips"] = list(fingertips)
        if keypoint_names is not None:
            manifest["keypoint_names"] = list(keypoint_names)
        if extra:
            manifest.update(_jsonable(extra))
        ds = cls(manifest=manifest, **arrays)
        ds.validate()
        return ds

    # ---- views ----------------------------------------------------------------------------------------
    def __len__(self) -> int:
        return int(self.clip_len.shape[0])

    @property
    def num_frames(self) -> int:
        """Total frame count T."""
        return int(self.wrist_pos.shape[0])

    @property
    def skills(self) -> list[str]:
        return list(self.manifest["skills"])

    def clip(self, i: int) -> dict:
        """Views of clip ``i``: the per-frame arrays (no copies), ``skill`` and ``meta``.

        Raises:
            IndexError: ``i`` is out of range.
        """
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"clip {i} out of range (dataset has {n} clips)")
        i = i % n
        s, length = int(self.clip_start[i]), int(self.clip_len[i])
        out = {k: getattr(self, k)[s : s + length] for k in FRAME_KEYS}
        out["skill"] = self.manifest["skills"][int(self.skill_id[i])]
        metas = self.manifest.get("clips")
        out["meta"] = metas[i] if metas else {}
        return out

    def subset(self, indices, split: str | None = None) -> ClipDataset:
        """A new dataset holding the clips ``indices`` (in that order); ``split`` overrides the manifest's."""
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        if idx.size == 0:
            raise ValueError("subset: no clips selected")
        frames = np.concatenate([np.arange(self.clip_start[i], self.clip_start[i] + self.clip_len[i]) for i in idx])
        arrays = {k: getattr(self, k)[frames] for k in FRAME_KEYS}
        lens = self.clip_len[idx].copy()
        arrays["clip_len"] = lens
        arrays["clip_start"] = np.concatenate([[0], np.cumsum(lens)[:-1]]).astype(np.int64)
        arrays["skill_id"] = self.skill_id[idx].copy()
        manifest = json.loads(json.dumps(self.manifest))
        if "clips" in manifest:
            manifest["clips"] = [manifest["clips"][int(i)] for i in idx]
        if split is not None:
            manifest["split"] = split
        return ClipDataset(manifest=manifest, **arrays)

    def split(self, test_fraction: float = 0.1, seed: int = 0) -> tuple[ClipDataset, ClipDataset | None]:
        """Deterministic train/test split, stratified by skill.

        Each skill's clips are permuted with ``seed`` and ``round(n * test_fraction)`` of them go to the test
        set (at least one when the skill has two or more clips and ``test_fraction > 0``). Clip order within
        each split follows the original order.

        Args:
            test_fraction: share of clips for the test split, in [0, 1).
            seed: permutation seed.

        Returns:
            (train, test); ``test`` is ``None`` when it would be empty.
        """
        if not 0.0 <= test_fraction < 1.0:
            raise ValueError(f"split: test_fraction must be in [0, 1), got {test_fraction}")
        rng = np.random.default_rng(seed)
        test = []
        for sid in range(len(self.manifest["skills"])):
            members = np.flatnonzero(self.skill_id == sid)
            n_test = int(round(len(members) * test_fraction))
            if test_fraction > 0 and n_test == 0 and len(members) >= 2:
                n_test = 1
            if n_test:
                test.extend(rng.permutation(members)[:n_test].tolist())
        test_mask = np.zeros(len(self), dtype=bool)
        test_mask[test] = True
        train = self.subset(np.flatnonzero(~test_mask), split="train")
        test_ds = self.subset(np.flatnonzero(test_mask), split="test") if test_mask.any() else None
        return train, test_ds

    # ---- statistics -----------------------------------------------------------------------------------
    def stats(self) -> dict:
        """Summary statistics (JSON-serialisable).

        Returns:
            A dict with ``clips``, ``frames``, ``seconds``, ``clip_len`` (min/mean/max frames), ``per_skill``
            (clips, frames, contact fraction per skill), ``keypoint_ground_penetration_mean``/``_max`` [m]
            (per frame, the depth of the lowest hand keypoint below z = 0, zero when above), ``contact_fraction``
            (overall and per fingertip), ``obj_height`` (min/max z [m]), ``wrist_speed_max`` and
            ``obj_speed_max`` [m/s] (within clips), ``squeeze_frames`` (share of frames whose ``finger_target``
            differs from ``finger_q``: the hand squeezes a held grasp) and ``squeeze_max`` [rad].
        """
        fps = float(self.manifest.get("fps", FPS))
        pen = np.maximum(0.0, -self.hand_keypoints[..., 2].min(axis=-1))
        tips = self.manifest.get("fingertips") or [f"tip{i}" for i in range(self.contact.shape[1])]
        per_skill = {}
        for sid, name in enumerate(self.manifest["skills"]):
            sel = np.flatnonzero(self.skill_id == sid)
            if sel.size == 0:
                continue
            frames = np.concatenate([np.arange(self.clip_start[i], self.clip_start[i] + self.clip_len[i]) for i in sel])
            per_skill[name] = {
                "clips": int(sel.size),
                "frames": int(frames.size),
                "contact_fraction": float(self.contact[frames].mean()) if self.contact.size else 0.0,
                "keypoint_ground_penetration_max": float(pen[frames].max()),
            }
        squeeze = np.abs(self.finger_target - self.finger_q).max(axis=-1) if self.num_frames else np.zeros(0)
        same_clip = np.ones(max(self.num_frames - 1, 0), dtype=bool)
        same_clip[self.clip_start[1:] - 1] = False
        wv = np.linalg.norm(np.diff(self.wrist_pos, axis=0), axis=-1)[same_clip] * fps
        ov = np.linalg.norm(np.diff(self.obj_pos, axis=0), axis=-1)[same_clip] * fps
        return {
            "clips": len(self),
            "frames": self.num_frames,
            "seconds": self.num_frames / fps,
            "hand": self.manifest["hand"],
            "object": self.manifest["object"],
            "split": self.manifest["split"],
            "clip_len": {"min": int(self.clip_len.min()), "mean": float(self.clip_len.mean()), "max": int(self.clip_len.max())},
            "per_skill": per_skill,
            "keypoint_ground_penetration_mean": float(pen.mean()),
            "keypoint_ground_penetration_max": float(pen.max()),
            "contact_fraction": float(self.contact.mean()) if self.contact.size else 0.0,
            "contact_fraction_per_fingertip": {t: float(self.contact[:, j].mean()) for j, t in enumerate(tips)},
            "obj_height": {"min": float(self.obj_pos[:, 2].min()), "max": float(self.obj_pos[:, 2].max())},
            "wrist_speed_max": float(wv.max()) if wv.size else 0.0,
            "obj_speed_max": float(ov.max()) if ov.size else 0.0,
            "squeeze_frames": float(np.mean(squeeze > 1e-6)) if squeeze.size else 0.0,
            "squeeze_max": float(squeeze.max()) if squeeze.size else 0.0,
        }

    # ---- validation and I/O -----------------------------------------------------------------------------
    def validate(self, path: str = "<memory>") -> None:
        """Check the arrays and the manifest; raise ``ValueError`` naming ``path`` and the offending key."""
        validate_manifest(self.manifest, path)
        validate_arrays({k: getattr(self, k) for k in ARRAY_KEYS}, self.manifest, path)

    def save(self, directory: str) -> str:
        """Write ``directory/clips.npz`` and ``directory/manifest.json`` atomically; return ``directory``."""
        self.validate(os.path.join(directory, CLIPS_FILE))
        buf = io.BytesIO()
        np.savez_compressed(buf, **{k: getattr(self, k) for k in ARRAY_KEYS})
        atomic_write_bytes(os.path.join(directory, CLIPS_FILE), buf.getvalue())
        atomic_write_text(os.path.join(directory, MANIFEST_FILE), json.dumps(self.manifest, indent=1, sort_keys=True) + "\n")
        return directory

    @classmethod
    def load(cls, directory: str) -> ClipDataset:
        """Read and validate a dataset folder.

        Raises:
            ValueError: naming the file and the offending key (missing key, wrong shape or dtype, non-finite
                values, non-unit quaternion, inconsistent clip index, bad manifest).
        """
        mpath = os.path.join(directory, MANIFEST_FILE)
        cpath = os.path.join(directory, CLIPS_FILE)
        manifest = read_json(mpath, "manifest")
        validate_manifest(manifest, mpath)
        arrays = read_npz(cpath)
        for key, default in OPTIONAL_KEYS.items():
            if key not in arrays and default in arrays:
                arrays[key] = arrays[default]
        validate_arrays(arrays, manifest, cpath)
        return cls(manifest=manifest, **{k: arrays[k] for k in ARRAY_KEYS})


def concat(datasets: list[ClipDataset], split: str | None = None) -> ClipDataset:
    """Concatenate datasets of the same hand, object and DoF order; skills are merged (first-seen order).

    Raises:
        ValueError: the datasets disagree on hand, object or ``dof_names``, or the list is empty.
    """
    if not datasets:
        raise ValueError("concat: no datasets")
    first = datasets[0].manifest
    for d in datasets[1:]:
        for key in ("hand", "object", "dof_names", "fps"):
            if d.manifest[key] != first[key]:
                raise ValueError(f"concat: key '{key}' differs ({d.manifest[key]!r} vs {first[key]!r})")
    skills: list[str] = []
    for d in datasets:
        skills += [s for s in d.manifest["skills"] if s not in skills]
    arrays = {k: np.concatenate([getattr(d, k) for d in datasets], axis=0) for k in FRAME_KEYS}
    arrays["clip_len"] = np.concatenate([d.clip_len for d in datasets])
    arrays["clip_start"] = np.concatenate([[0], np.cumsum(arrays["clip_len"])[:-1]]).astype(np.int64)
    arrays["skill_id"] = np.concatenate(
        [np.array([skills.index(d.manifest["skills"][s]) for s in d.skill_id], dtype=np.int32) for d in datasets]
    )
    manifest = json.loads(json.dumps(first))
    manifest["skills"] = skills
    if all("clips" in d.manifest for d in datasets):
        manifest["clips"] = [m for d in datasets for m in d.manifest["clips"]]
    else:
        manifest.pop("clips", None)
    if split is not None:
        manifest["split"] = split
    ds = ClipDataset(manifest=manifest, **arrays)
    ds.validate()
    return ds


def validate_manifest(manifest, path: str) -> None:
    """Raise ``ValueError`` naming ``path`` and the key if the manifest is not a valid ``hot_warp.clips/1``."""
    if not isinstance(manifest, dict):
        raise ValueError(f"{path}: manifest must be a JSON object")
    for key, types in _MANIFEST_TYPES.items():
        if key not in manifest:
            raise ValueError(f"{path}: missing manifest key '{key}'")
        v = manifest[key]
        if isinstance(v, bool) or not isinstance(v, types):
            raise ValueError(f"{path}: manifest key '{key}' has type {type(v).__name__}, expected {'/'.join(t.__name__ for t in types)}")
    if manifest["schema"] != CLIP_SCHEMA:
        raise ValueError(f"{path}: manifest key 'schema' is {manifest['schema']!r}, expected {CLIP_SCHEMA!r}")
    if manifest["fps"] != FPS:
        raise ValueError(f"{path}: manifest key 'fps' is {manifest['fps']}, expected {FPS}")
    if manifest["split"] not in SPLITS:
        raise ValueError(f"{path}: manifest key 'split' is {manifest['split']!r}, expected one of {SPLITS}")
    if not manifest["object_scale"] > 0:
        raise ValueError(f"{path}: manifest key 'object_scale' must be > 0")
    for key in ("dof_names", "skills", "fingertips", "keypoint_names"):
        if key in manifest:
            v = manifest[key]
            if not isinstance(v, list) or not all(isinstance(s, str) for s in v):
                raise ValueError(f"{path}: manifest key '{key}' must be a list of strings")
    if not manifest["skills"]:
        raise ValueError(f"{path}: manifest key 'skills' is empty")
    if len(set(manifest["skills"])) != len(manifest["skills"]):
        raise ValueError(f"{path}: manifest key 'skills' has duplicates")
    if "clips" in manifest and not isinstance(manifest["clips"], list):
        raise ValueError(f"{path}: manifest key 'clips' must be a list")


def validate_arrays(arrays: dict, manifest: dict, path: str) -> None:
    """Check keys, dtypes, shapes, finiteness, unit quaternions and the clip index against the manifest.

    Raises:
        ValueError: naming ``path`` and the offending key.
    """
    for key in ARRAY_KEYS:
        if key not in arrays:
            raise ValueError(f"{path}: missing key '{key}'")
    sizes = {"D": len(manifest["dof_names"])}
    if "fingertips" in manifest:
        sizes["F"] = len(manifest["fingertips"])
    if "keypoint_names" in manifest:
        sizes["K"] = len(manifest["keypoint_names"])
    lead = {}
    for key, (trail, dtype) in _SCHEMA.items():
        a = arrays[key]
        if a.dtype != dtype:
            raise ValueError(f"{path}: key '{key}' has dtype {a.dtype}, expected {dtype}")
        group = "T" if key in FRAME_KEYS else "C"
        if a.ndim != 1 + len(trail):
            raise ValueError(f"{path}: key '{key}' has shape {a.shape}, expected {len(trail) + 1} dimensions ({group}, {', '.join(map(str, trail))})")
        lead.setdefault(group, a.shape[0])
        expected = [lead[group]]
        for j, s in enumerate(trail):
            if isinstance(s, str):
                sizes.setdefault(s, a.shape[1 + j])
                expected.append(sizes[s])
            else:
                expected.append(s)
        if tuple(a.shape) != tuple(expected):
            raise ValueError(f"{path}: key '{key}' has shape {a.shape}, expected {tuple(expected)}")
        if dtype.kind == "f" and not np.all(np.isfinite(a)):
            bad = np.flatnonzero(~np.isfinite(a).reshape(a.shape[0], -1).all(axis=1))[0]
            raise ValueError(f"{path}: key '{key}' holds non-finite values (first at frame {bad})")
    for key in ("wrist_quat", "obj_quat"):
        n = np.linalg.norm(arrays[key].astype(np.float64), axis=-1)
        if n.size and np.max(np.abs(n - 1.0)) > QUAT_TOL:
            bad = int(np.argmax(np.abs(n - 1.0)))
            raise ValueError(f"{path}: key '{key}' holds non-unit quaternions (|q| = {n[bad]:.4f} at frame {bad})")
    t = lead["T"]
    start, length = arrays["clip_start"], arrays["clip_len"]
    if start.size == 0:
        raise ValueError(f"{path}: key 'clip_len' is empty (no clips)")
    if np.any(length <= 0):
        raise ValueError(f"{path}: key 'clip_len' has non-positive lengths")
    expected_start = np.concatenate([[0], np.cumsum(length)[:-1]])
    if not np.array_equal(start, expected_start):
        raise ValueError(f"{path}: key 'clip_start' is inconsistent with 'clip_len' (clips must be contiguous from frame 0)")
    if int(length.sum()) != t:
        raise ValueError(f"{path}: key 'clip_len' sums to {int(length.sum())}, but there are {t} frames")
    sid = arrays["skill_id"]
    if np.any(sid < 0) or np.any(sid >= len(manifest["skills"])):
        raise ValueError(f"{path}: key 'skill_id' has values outside [0, {len(manifest['skills'])})")
    if "clips" in manifest and len(manifest["clips"]) != start.size:
        raise ValueError(f"{path}: manifest key 'clips' has {len(manifest['clips'])} entries, expected {start.size}")


def _jsonable(x):
    """Convert numpy scalars/arrays inside ``x`` to plain JSON types."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating):
        return float(x)
    return x


def format_stats(stats: dict) -> str:
    """Human-readable multi-line summary of :meth:`ClipDataset.stats`."""
    lines = [
        f"dataset: {stats['clips']} clips, {stats['frames']} frames ({stats['seconds']:.1f} s), "
        f"hand {stats['hand']}, object {stats['object']}, split {stats['split']}",
        f"clip length [frames]: min {stats['clip_len']['min']}, mean {stats['clip_len']['mean']:.1f}, max {stats['clip_len']['max']}",
        f"{'skill':28s} {'clips':>6s} {'frames':>8s} {'contact':>8s} {'kp pen max [cm]':>16s}",
    ]
    for name, s in stats["per_skill"].items():
        lines.append(f"{name:28s} {s['clips']:6d} {s['frames']:8d} {s['contact_fraction']:8.3f} {100 * s['keypoint_ground_penetration_max']:16.2f}")
    lines.append(
        f"hand keypoint ground penetration [cm]: mean {100 * stats['keypoint_ground_penetration_mean']:.3f}, "
        f"max {100 * stats['keypoint_ground_penetration_max']:.3f}"
    )
    tips = ", ".join(f"{k} {v:.2f}" for k, v in stats["contact_fraction_per_fingertip"].items())
    lines.append(f"contact fraction: {stats['contact_fraction']:.3f} ({tips})")
    lines.append(
        f"object height [m]: {stats['obj_height']['min']:.3f} .. {stats['obj_height']['max']:.3f}; "
        f"max speed [m/s]: wrist {stats['wrist_speed_max']:.2f}, object {stats['obj_speed_max']:.2f}"
    )
    if "squeeze_frames" in stats:
        lines.append(f"finger targets beyond the pose (squeeze): {stats['squeeze_frames']:.3f} of the frames, max {stats['squeeze_max']:.2f} rad")
    return "\n".join(lines)
