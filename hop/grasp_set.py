"""A set of static grasps of one hand on one object (schema ``hot_warp.grasps/1``).

A grasp set lives in a folder as ``grasps.npz`` (the arrays) plus ``manifest.json`` (schema, hand, object,
DoF names, counts). Every pose is expressed in the object's frame: the object sits at the origin with
identity orientation, so a grasp can be placed on an object at any world pose by composing transforms.
Quaternions are xyzw, lengths metres, angles radians.

Arrays (G grasps, D finger DoF, K hand keypoints, C contacts, M recorded hold-test contacts):

=====================  ===============  ==========================================================
key                    shape, dtype     meaning
=====================  ===============  ==========================================================
``wrist_pos``          [G, 3] float32   wrist (root body) position in the object frame [m]
``wrist_quat``         [G, 4] float32   wrist orientation in the object frame, xyzw, unit
``finger_q``           [G, D] float32   finger joint angles in the hand's finger-DoF order [rad]: the pose
                                        itself (for a held grasp, the angles it settled at in the hold test)
``finger_target``      [G, D] float32   finger PD targets that produce the grasp [rad]: for a held grasp the
                                        squeezed targets that held the object (a PD hand commanded to
                                        ``finger_q`` would exert no grip), else ``finger_q``. Optional in a
                                        file (sets written before it existed): loaded as ``finger_q``
``hand_keypoints``     [G, K, 3] f32    hand keypoints in the object frame [m] (K = 21 for MANO)
``contact_points``     [G, C, 3] f32    chosen contact points on the object surface [m]
``contact_normals``    [G, C, 3] f32    inward (into the object) unit surface normals at the contacts
``fc_residual``        [G] float32      force-closure residual ``||G c||²`` of unit normal forces
                                        (DexGraspNet's E_fc: ``|Σ n_i|² + |Σ p_i × n_i|²``, torques
                                        about the object origin = COM, p in metres)
``max_penetration``    [G] float32      deepest hand–object interpenetration [m], positive = penetrating
``contact_distance``   [G] float32      mean |signed distance| of the chosen contacts to the surface [m]
``held``               [G] bool         passed the in-simulation hold test (:mod:`.grasp_filter`)
``hold_contact_points``  [G, M, 3] f32  the hand–object contacts of the hold test's simulation at the end of the
                                        settle phase, from the stored configuration [m] (the contacts that carry
                                        the grip; :func:`.grasp_filter.hand_object_contacts`)
``hold_contact_normals`` [G, M, 3] f32  their inward unit normals (the direction the hand pushes)
``hold_contact_force``   [G, M] f32     their normal forces [N]; 0 = no contact (padding, grasps not held)
``hold_contact_body``    [G, M] int32   the hand body of each (index into the hand's bodies), -1 = padding
=====================  ===============  ==========================================================

``contact_points``/``contact_normals`` are the synthesis' chosen contacts (at the synthesised pose); a held grasp
holds at its ``hold_contact_*``, which include palm and link contacts. The ``hold_contact_*`` keys are optional in a
file (sets written before them load with M = 0: no record).
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import os

import numpy as np

from hot_warp.assets.atomic import atomic_write_bytes, atomic_write_text, read_json, read_npz

GRASP_SCHEMA = "hot_warp.grasps/1"
GRASPS_FILE = "grasps.npz"
MANIFEST_FILE = "manifest.json"
QUAT_TOL = 1e-3
"""Allowed deviation of a stored quaternion's norm from 1."""

# key -> (trailing shape spec, dtype kind); symbols: D finger DoF, K keypoints, C contacts
_SCHEMA: dict[str, tuple[tuple, str]] = {
    "wrist_pos": ((3,), "f"),
    "wrist_quat": ((4,), "f"),
    "finger_q": (("D",), "f"),
    "hand_keypoints": (("K", 3), "f"),
    "contact_points": (("C", 3), "f"),
    "contact_normals": (("C", 3), "f"),
    "fc_residual": ((), "f"),
    "max_penetration": ((), "f"),
    "contact_distance": ((), "f"),
    "held": ((), "b"),
    "finger_target": (("D",), "f"),
    "hold_contact_points": (("M", 3), "f"),
    "hold_contact_normals": (("M", 3), "f"),
    "hold_contact_force": (("M",), "f"),
    "hold_contact_body": (("M",), "i"),
}
HOLD_CONTACT_KEYS = ("hold_contact_points", "hold_contact_normals", "hold_contact_force", "hold_contact_body")
ARRAY_KEYS = tuple(_SCHEMA)
OPTIONAL_KEYS = {"finger_target": "finger_q"}
"""Keys a file may lack, with the key they default to."""
_DTYPES = {"f": np.float32, "b": bool, "i": np.int32}


def _without_per_grasp_records(extra: dict) -> dict:
    """``extra`` with the hold test's per-grasp lists removed (at any depth of merged parts): they are indexed by
    the grasps of the set they were written for, so a subset would carry them misaligned (and a merged subset's
    manifest would grow with every source's full lists). Scalar settings stay."""
    out = {}
    for key, value in extra.items():
        if key == "hold_test" and isinstance(value, dict):  # its lists (and its parts' lists: force_closure) are per grasp
            out[key] = {k: {kk: vv for kk, vv in v.items() if not isinstance(vv, list)} if isinstance(v, dict) else v
                        for k, v in value.items() if not isinstance(v, list)}
        elif isinstance(value, dict):
            out[key] = _without_per_grasp_records(value)
        elif isinstance(value, list):
            out[key] = [_without_per_grasp_records(v) if isinstance(v, dict) else v for v in value]
        else:
            out[key] = value
    return out


@dataclasses.dataclass
class GraspSet:
    """Grasps of one hand on one object, all in the object's frame (see the module docstring for keys)."""

    hand: str
    """Hand asset name (e.g. ``mano``)."""
    object: str
    """Object asset name (e.g. ``bottle``)."""
    dof_names: list[str]
    """Finger DoF names in ``finger_q`` column order."""
    wrist_pos: np.ndarray
    """[G, 3] wrist position [m]."""
    wrist_quat: np.ndarray
    """[G, 4] wrist orientation, xyzw."""
    finger_q: np.ndarray
    """[G, D] finger joint angles [rad]."""
    hand_keypoints: np.ndarray
    """[G, K, 3] hand keypoints [m]."""
    contact_points: np.ndarray
    """[G, C, 3] contact points on the object surface [m]."""
    contact_normals: np.ndarray
    """[G, C, 3] inward unit normals."""
    fc_residual: np.ndarray
    """[G] force-closure residual of unit normal forces (force part unitless, torque part [m²])."""
    max_penetration: np.ndarray
    """[G] deepest penetration [m], positive = penetrating."""
    contact_distance: np.ndarray
    """[G] mean |distance| of the contacts to the surface [m]."""
    held: np.ndarray
    """[G] passed the hold test."""
    finger_target: np.ndarray | None = None
    """[G, D] finger PD targets [rad] (default: ``finger_q``); see the module docstring."""
    hold_contact_points: np.ndarray | None = None
    """[G, M, 3] the hold test's contacts [m], object frame (default: M = 0, none recorded)."""
    hold_contact_normals: np.ndarray | None = None
    """[G, M, 3] their inward unit normals."""
    hold_contact_force: np.ndarray | None = None
    """[G, M] their normal forces [N], 0 = padding."""
    hold_contact_body: np.ndarray | None = None
    """[G, M] their hand bodies (index into the hand's bodies), -1 = padding."""
    extra: dict = dataclasses.field(default_factory=dict)
    """Free-form JSON-serialisable metadata stored in the manifest (seed, steps, thresholds, ...)."""

    def __post_init__(self) -> None:
        if self.finger_target is None:
            self.finger_target = np.array(self.finger_q, copy=True)
        g = np.asarray(self.wrist_pos).shape[0]
        for key in HOLD_CONTACT_KEYS:
            if getattr(self, key) is None:
                setattr(self, key, np.full((g, 0, *_SCHEMA[key][0][1:]), -1 if key == "hold_contact_body" else 0))
        for key in ARRAY_KEYS:
            setattr(self, key, np.ascontiguousarray(np.asarray(getattr(self, key)), dtype=_DTYPES[_SCHEMA[key][1]]))
        self.dof_names = [str(n) for n in self.dof_names]

    def __len__(self) -> int:
        return int(self.wrist_pos.shape[0])

    def subset(self, mask) -> GraspSet:
        """A new set with the grasps selected by a boolean mask [G] or an index array."""
        sel = np.asarray(mask)
        if sel.dtype == bool and sel.shape != (len(self),):
            raise ValueError(f"subset: mask has shape {sel.shape}, expected ({len(self)},)")
        arrays = {k: getattr(self, k)[sel] for k in ARRAY_KEYS}
        idx = np.arange(len(self))[sel]
        if len(idx) == len(self) and np.array_equal(idx, np.arange(len(self))):
            extra = dict(self.extra)  # a copy: per-grasp records still line up
        else:
            extra = dict(_without_per_grasp_records(self.extra), subset_of=len(self))
        return GraspSet(hand=self.hand, object=self.object, dof_names=list(self.dof_names), extra=extra, **arrays)

    def diverse(self, n: int) -> np.ndarray:
        """Indices of ``n`` grasps spread over the set: farthest-point sampling on the hand keypoints in the object
        frame (the mean keypoint distance between two grasps, m), from the grasp nearest the set's mean hand. All
        indices, in order, when the set has at most ``n``. Deterministic.

        Raises:
            ValueError: if ``n`` < 1.
        """
        if n < 1:
            raise ValueError(f"diverse: n is {n}, expected at least 1")
        g = len(self)
        if g <= n:
            return np.arange(g)
        kp = self.hand_keypoints.astype(np.float64)
        first = int(np.argmin(np.linalg.norm(kp - kp.mean(axis=0), axis=-1).mean(axis=-1)))
        chosen = [first]
        dist = np.linalg.norm(kp - kp[first], axis=-1).mean(axis=-1)
        for _ in range(n - 1):
            nxt = int(np.argmax(dist))
            chosen.append(nxt)
            dist = np.minimum(dist, np.linalg.norm(kp - kp[nxt], axis=-1).mean(axis=-1))
        return np.sort(np.asarray(chosen))

    @classmethod
    def concat(cls, sets: list[GraspSet], sources: list[str] | None = None) -> GraspSet:
        """One set holding the grasps of ``sets`` in order (same hand, object and finger DoF names).

        The merged manifest's ``extra`` keeps each part's ``extra`` (and its source name, if given) under
        ``"parts"``, so the generator settings of every grasp stay on record.

        Raises:
            ValueError: if ``sets`` is empty or the parts disagree on hand, object, DoF names or contact count.
        """
        if not sets:
            raise ValueError("concat: no grasp sets given")
        if sources is not None and len(sources) != len(sets):
            raise ValueError(f"concat: {len(sources)} source names for {len(sets)} grasp sets")
        first = sets[0]
        for i, g in enumerate(sets[1:], start=1):
            name = sources[i] if sources else f"set {i}"
            for key in ("hand", "object", "dof_names"):
                if getattr(g, key) != getattr(first, key):
                    raise ValueError(f"concat: {name} has {key} {getattr(g, key)!r}, the first set has {getattr(first, key)!r}")
            if g.contact_points.shape[1:] != first.contact_points.shape[1:]:
                raise ValueError(f"concat: {name} has {g.contact_points.shape[1]} contacts per grasp, "
                                 f"the first set has {first.contact_points.shape[1]}")
        m = max(g.hold_contact_force.shape[1] for g in sets)
        arrays = {k: np.concatenate([pad_hold_contacts(getattr(g, k), m, k) if k in HOLD_CONTACT_KEYS else getattr(g, k) for g in sets], axis=0)
                  for k in ARRAY_KEYS}
        parts = []
        for i, g in enumerate(sets):
            part = {"count": len(g), "num_held": int(g.held.sum()), "extra": g.extra}
            if sources:
                part["source"] = sources[i]
            parts.append(part)
        return cls(hand=first.hand, object=first.object, dof_names=list(first.dof_names), extra={"parts": parts}, **arrays)

    def manifest(self) -> dict:
        """The ``manifest.json`` content."""
        return {
            "schema": GRASP_SCHEMA,
            "hand": self.hand,
            "object": self.object,
            "dof_names": list(self.dof_names),
            "count": len(self),
            "num_contacts": int(self.contact_points.shape[1]),
            "num_keypoints": int(self.hand_keypoints.shape[1]),
            "num_held": int(self.held.sum()),
            "quat_order": "xyzw",
            "frame": "object (object at the origin, identity orientation)",
            "extra": _round_floats(self.extra),
        }

    def save(self, directory: str) -> str:
        """Write ``directory/grasps.npz`` and ``directory/manifest.json`` atomically; return ``directory``.

        The hold-test contacts are trimmed to the most any grasp has (padding columns are not written) and the
        arrays compressed: most grasps of a candidate set have none."""
        arrays = {k: getattr(self, k) for k in ARRAY_KEYS}
        _validate_arrays(arrays, len(self.dof_names), os.path.join(directory, GRASPS_FILE))
        used = int((self.hold_contact_body >= 0).sum(axis=1).max(initial=0))
        for k in HOLD_CONTACT_KEYS:
            arrays[k] = arrays[k][:, :used]
        os.makedirs(directory, exist_ok=True)
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        atomic_write_bytes(os.path.join(directory, GRASPS_FILE), buf.getvalue())
        atomic_write_text(os.path.join(directory, MANIFEST_FILE), json.dumps(self.manifest(), indent=1, sort_keys=True) + "\n")
        return directory

    @classmethod
    def load(cls, directory: str) -> GraspSet:
        """Read and validate a grasp set folder.

        Raises:
            ValueError: naming the file and the offending key (missing key, wrong shape or dtype, non-finite
                values, non-unit quaternion, bad manifest).
        """
        mpath = os.path.join(directory, MANIFEST_FILE)
        gpath = os.path.join(directory, GRASPS_FILE)
        manifest = read_json(mpath, "manifest")
        if manifest.get("schema") != GRASP_SCHEMA:
            raise ValueError(f"{mpath}: key 'schema' is {manifest.get('schema')!r}, expected {GRASP_SCHEMA!r}")
        for key in ("hand", "object", "dof_names"):
            if key not in manifest:
                raise ValueError(f"{mpath}: missing key '{key}'")
        if not isinstance(manifest["dof_names"], list):
            raise ValueError(f"{mpath}: key 'dof_names' must be a list")
        arrays = read_npz(gpath)
        for key, default in OPTIONAL_KEYS.items():
            if key not in arrays and default in arrays:
                arrays[key] = arrays[default]
        if "wrist_pos" in arrays and not any(k in arrays for k in HOLD_CONTACT_KEYS):
            g = np.asarray(arrays["wrist_pos"]).shape[0]
            arrays.update({k: np.full((g, 0, *_SCHEMA[k][0][1:]), -1 if k == "hold_contact_body" else 0, dtype=_DTYPES[_SCHEMA[k][1]])
                           for k in HOLD_CONTACT_KEYS})
        _validate_arrays(arrays, len(manifest["dof_names"]), gpath)
        if "count" in manifest and manifest["count"] != arrays["wrist_pos"].shape[0]:
            raise ValueError(f"{mpath}: key 'count' is {manifest['count']} but {gpath} holds {arrays['wrist_pos'].shape[0]} grasps")
        return cls(
            hand=manifest["hand"],
            object=manifest["object"],
            dof_names=manifest["dof_names"],
            extra=manifest.get("extra", {}),
            **{k: arrays[k] for k in ARRAY_KEYS},
        )


def _round_floats(obj, digits: int = 7):
    """``obj`` with every float rounded to ``digits`` significant digits (float32 precision: the per-grasp metadata
    comes from float32 arrays, and 17-digit reprs made the manifests several times larger than the grasps)."""
    if isinstance(obj, float):
        return float(f"{obj:.{digits}g}") if math.isfinite(obj) else obj
    if isinstance(obj, dict):
        return {k: _round_floats(v, digits) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_round_floats(v, digits) for v in obj]
    return obj


def pad_hold_contacts(a: np.ndarray, m: int, key: str) -> np.ndarray:
    """Hold-contact array ``a`` [G, M', ...] padded along its contact axis to ``m`` (force 0, body -1)."""
    if a.shape[1] >= m:
        return a
    pad = np.full((a.shape[0], m - a.shape[1], *a.shape[2:]), -1 if key == "hold_contact_body" else 0, dtype=a.dtype)
    return np.concatenate([a, pad], axis=1)


def _validate_arrays(arrays: dict, num_dofs: int, path: str) -> None:
    """Check keys, shapes, dtypes, finiteness and unit quaternions; raise ``ValueError`` naming key and file."""
    for key in ARRAY_KEYS:
        if key not in arrays:
            raise ValueError(f"{path}: missing key '{key}'")
    g = arrays["wrist_pos"].shape[0] if arrays["wrist_pos"].ndim >= 1 else -1
    sizes = {"D": num_dofs}
    for key, (trail, kind) in _SCHEMA.items():
        a = np.asarray(arrays[key])
        if kind == "b" and a.dtype != np.bool_:
            raise ValueError(f"{path}: key '{key}' has dtype {a.dtype}, expected bool")
        if kind == "f" and a.dtype.kind != "f":
            raise ValueError(f"{path}: key '{key}' has dtype {a.dtype}, expected a float type")
        if kind == "i" and a.dtype.kind not in "iu":
            raise ValueError(f"{path}: key '{key}' has dtype {a.dtype}, expected an integer type")
        expected = [g]
        for s in trail:
            if isinstance(s, str):
                if s not in sizes and a.ndim == 1 + len(trail):
                    sizes[s] = a.shape[1 + trail.index(s)]
                expected.append(sizes.get(s, -1))
            else:
                expected.append(s)
        if a.ndim != len(expected) or any(e != d for e, d in zip(expected, a.shape, strict=True)):
            raise ValueError(f"{path}: key '{key}' has shape {a.shape}, expected {tuple(expected)}")
        if kind == "f" and not np.all(np.isfinite(a)):
            raise ValueError(f"{path}: key '{key}' holds non-finite values")
    if arrays["contact_normals"].shape[1] != arrays["contact_points"].shape[1]:
        raise ValueError(f"{path}: key 'contact_normals' has {arrays['contact_normals'].shape[1]} contacts, 'contact_points' {arrays['contact_points'].shape[1]}")
    qn = np.linalg.norm(np.asarray(arrays["wrist_quat"], dtype=np.float64), axis=-1)
    if qn.size and np.max(np.abs(qn - 1.0)) > QUAT_TOL:
        raise ValueError(f"{path}: key 'wrist_quat' holds non-unit quaternions (|q| = {qn[np.argmax(np.abs(qn - 1.0))]:.4f})")
    nn = np.linalg.norm(np.asarray(arrays["contact_normals"], dtype=np.float64), axis=-1)
    if nn.size and np.max(np.abs(nn - 1.0)) > QUAT_TOL:
        raise ValueError(f"{path}: key 'contact_normals' holds non-unit normals")
    used = np.asarray(arrays["hold_contact_body"]) >= 0
    hn = np.linalg.norm(np.asarray(arrays["hold_contact_normals"], dtype=np.float64), axis=-1)[used]
    if hn.size and np.max(np.abs(hn - 1.0)) > QUAT_TOL:
        raise ValueError(f"{path}: key 'hold_contact_normals' holds non-unit normals")
