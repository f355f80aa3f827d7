"""Import a user's hand model (URDF, MJCF, USD or a MANO pickle) as a hot_warp hand asset.

:func:`import_hand` parses the file into a tree of links in the file's own frames (:class:`LinkDesc`),
turns the tree into a :class:`~hot_warp.assets.hand_spec.HandSpec` (:func:`assemble_spec`) and writes it with
:func:`~hot_warp.assets.hand_usd.write_hand_usd` (atomic: a bad input never leaves a half-written asset, and
nothing is written until the whole spec has been built and validated).

Rules (the same for every format):

* **Root.** The root link of the tree becomes the hand's root body (wrist/palm). Whatever attaches it to the
  world in the file (nothing, a fixed joint, a floating/free joint) is replaced by hot_warp's 6-DoF wrist. A
  colliderless URDF ``world`` link attached to the hand by a floating or fixed joint is dropped.
* **Frames.** Each link's origin is the file's link origin (URDF: the joint frame; MJCF: the body frame moved
  to the joint anchor; USD: the body frame moved to the joint's ``localPos1``); its axes are turned into
  hot_warp's convention (root: x to the fingers, -z the palm normal; fingers: x along the bone, y the flexion
  axis, z dorsal), derived from the kinematics and colliders by
  :func:`~hot_warp.assets.hand_frames.derive_hand_frames` (``palm_normal`` overrides the palm normal; a
  flexion DoF whose range's long side is negative has its sign flipped). The joint origin is folded into
  ``origin_pos``/``origin_quat`` and every joint axis is expressed in the child body frame. The derived items
  are listed in ``spec.notes`` (``derived ...``) and in ``report``.
* **Fixed joints** merge the child into its parent (colliders and mass carried over, transformed).
* **Joints.** One :class:`BodySpec` per moving link. URDF revolute/continuous joints are 1 DoF; an MJCF body
  with several hinges at one anchor becomes one body with 2–3 DoF when the axes are orthonormal (and
  right-handed for three), otherwise a chain of bodies; an MJCF ball joint is three intrinsic x/y/z hinges
  limited to ±(its range); a USD D6 joint keeps its free rotation axes. A missing limit is an error except for
  URDF ``continuous`` joints, MJCF hinges without a range and USD joints without limits (all unlimited in
  their simulators), which get ±π. Prismatic/slide finger joints are rejected (not supported yet).
* **Colliders.** Boxes stay boxes; spheres become zero-length capsules; cylinders become capsules of the same
  radius and overall length; a mesh collider becomes a box or capsule fitted to the mesh's bounding box when
  the mesh can be read (trimesh), else a capsule along the link (origin to its children, or along the
  parent's bone for a leaf); URDF links with no ``<collision>`` fall back to their ``<visual>`` geometry.
  A moving link that still has no collider gets a sphere of radius :data:`PLACEHOLDER_RADIUS` at its
  origin (HandSpec takes mass from colliders); every such fallback is listed in ``spec.notes``.
* **Mass.** HandSpec has one collider density; when the file gives masses (URDF ``<inertial>``, MJCF body
  masses, USD ``MassAPI``), the density is set so the total collider mass equals the file's total mass,
  else 1000 kg/m³.
* **Gains.** From the file where it says: MJCF position actuators (``kp`` → ke, ``kv`` or the joint's
  ``damping`` → kd, ``forcerange`` → effort), MJCF motors (effort from ``ctrlrange``·``gear``), USD
  ``DriveAPI`` (stiffness/damping per degree converted to per radian, ``maxForce``). Otherwise (URDF has no
  gains) ke = 10 × effort [N·m/rad], kd = ke / 20 [N·m·s/rad], effort from the file's effort limit or
  :data:`DEFAULT_EFFORT`. Armature from the file (MJCF ``armature``, USD ``newton:armature``) or
  :data:`DEFAULT_ARMATURE`.
* **Fingertips** are the leaf bodies. **Keypoints**: ``wrist`` at the root origin, one per moving body at its
  joint origin (named after the body), and ``<tip>_tip`` at each fingertip's collider point farthest along
  its bone (+x). Body names are made valid USD identifiers (``link_0.0`` → ``link_0_0``); DoF names keep the
  file's joint names. No MANO keypoint map is guessed (``mano_keypoint_map`` is ``None``).

Bad input raises :class:`~hot_warp.assets.errors.AssetError` whose one-line message names the file and the
problem (missing file, unknown extension, malformed XML, no joints / no movable joints, cycles, several
roots, missing limits, prismatic joints, MJCF without ``<worldbody>``, USD without rigid bodies, ...).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
import re
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import trimesh
from pxr import Usd, UsdGeom, UsdPhysics

from ..constants import ASSETS_DIR
from ..rotations import quat_from_matrix, quat_to_matrix
from .errors import AssetError
from .hand_spec import (
    WRIST_DOF_NAMES,
    BodySpec,
    Box,
    Capsule,
    DofSpec,
    HandSpec,
    Keypoint,
    capsule_mass_properties,
    box_mass_properties,
)
from .hand_frames import derive_hand_frames, support_point
from .hand_usd import write_hand_usd
from .mano_pkl import build_mano_from_pkl

DEFAULT_EFFORT = 1.0
"""Effort limit [N·m] of a joint whose file gives none."""
DEFAULT_ARMATURE = 1e-3
"""Armature [kg·m²] of a joint whose file gives none (armature 0 makes light finger bodies soft in contact)."""
PLACEHOLDER_RADIUS = 0.005
"""Radius [m] of the sphere given to a moving link that has no collider."""
KE_PER_EFFORT = 10.0
"""Default stiffness per unit effort: ke [N·m/rad] = 10 × effort [N·m]."""
KD_PER_KE = 1.0 / 20.0
"""Default damping per unit stiffness: kd [N·m·s/rad] = ke / 20 (a 50 ms time constant)."""

URDF_EXTENSIONS = (".urdf",)
MJCF_EXTENSIONS = (".xml", ".mjcf")
USD_EXTENSIONS = (".usd", ".usda", ".usdc", ".usdz")
PKL_EXTENSIONS = (".pkl",)

_MISSING_MESH_RADIUS = 0.00123457  # marks MJCF geoms whose mesh file is missing (replaced after compiling)
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


# ---- the intermediate tree ---------------------------------------------------------------------------------
@dataclasses.dataclass
class LinkDesc:
    """A link of a hand's kinematic tree in its source's frames (before fixed links are merged).

    The link frame is the joint frame: ``pos``/``quat`` place it in the parent link frame at zero joint
    angles, and DoF axes are in this frame.
    """

    name: str
    parent: str | None
    """Parent link name; ``None`` for the root."""
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Link frame origin in the parent link frame [m]."""
    quat: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    """Link frame orientation in the parent link frame, xyzw."""
    dofs: list[DofSpec] = dataclasses.field(default_factory=list)
    """Rotational DoF (axes in this frame, applied in order); empty: fixed to the parent."""
    capsules: list[Capsule] = dataclasses.field(default_factory=list)
    boxes: list[Box] = dataclasses.field(default_factory=list)
    armature: float = 0.0
    """Armature [kg·m²] of every DoF of the link's joint."""
    mass: float | None = None
    """Mass from the file [kg], if given."""
    needs_length_collider: bool = False
    """The link's only collider was unreadable: fit a capsule to the link's length (see module doc)."""


def _err(path: str, problem: str) -> AssetError:
    """An :class:`AssetError` whose message is one line: ``<path>: <problem>``."""
    problem = " ".join(str(problem).split())
    return AssetError(f"{path}: {problem}")


def _mat(quat) -> np.ndarray:
    return quat_to_matrix(np.asarray(quat, dtype=np.float64))


def _quat(m) -> tuple[float, float, float, float]:
    return tuple(float(v) for v in quat_from_matrix(np.asarray(m, dtype=np.float64)))


def _tup(v) -> tuple[float, float, float]:
    return tuple(float(x) for x in np.asarray(v, dtype=np.float64).reshape(3))


def _signed_permutation(m: np.ndarray) -> bool:
    return bool(np.all(np.isclose(np.abs(m), 0.0, atol=1e-9) | np.isclose(np.abs(m), 1.0, atol=1e-9)))


def make_box(center, half_extents, rot=None) -> Box:
    """A :class:`Box` from a centre [m], half extents [m] along its own axes and its rotation [3, 3] in the
    body frame; a rotation that only permutes/flips axes is folded into the half extents (identity quat)."""
    rot = np.eye(3) if rot is None else np.asarray(rot, dtype=np.float64)
    h = np.abs(np.asarray(half_extents, dtype=np.float64))
    if _signed_permutation(rot):
        return Box(_tup(center), _tup(np.abs(rot) @ h))
    return Box(_tup(center), _tup(h), _quat(rot))


def transform_capsule(c: Capsule, p, rot) -> Capsule:
    """``c`` moved by the rigid transform x → rot·x + p."""
    p = np.asarray(p, dtype=np.float64)
    return Capsule(_tup(rot @ np.asarray(c.p0) + p), _tup(rot @ np.asarray(c.p1) + p), c.radius)


def transform_box(b: Box, p, rot) -> Box:
    """``b`` moved by the rigid transform x → rot·x + p."""
    return make_box(rot @ np.asarray(b.center) + np.asarray(p, dtype=np.float64), b.half_extents, rot @ _mat(b.quat))


def reframe_links(links: list[LinkDesc], frame, root_offset=(0.0, 0.0, 0.0)) -> list[LinkDesc]:
    """Re-express a tree in new body frames: every link frame is rotated by ``frame``, the root's is moved too.

    The new frame of each link is the old one rotated by ``frame`` (columns: the new x/y/z axes in the old
    link frame), one rotation for every link or a dict link name -> rotation; the root's new origin is
    ``root_offset`` [m] in the old root frame. Kinematics and joint angles are unchanged (axes are
    re-expressed), so joint values keep their meaning.

    Args:
        links: the tree, parents before children.
        frame: rotation [3, 3] (right-handed), or a dict of them with an entry for every link.
        root_offset: new root origin in the old root frame [m].

    Returns:
        New links (the inputs are not modified).
    """
    frames = frame if isinstance(frame, dict) else {lk.name: frame for lk in links}
    mats = {}
    for lk in links:
        a = np.asarray(frames[lk.name], dtype=np.float64)
        if not np.allclose(a.T @ a, np.eye(3), atol=1e-9) or np.linalg.det(a) < 0:
            raise ValueError(f"reframe_links: frame of '{lk.name}' is not a rotation")
        mats[lk.name] = a
    o = np.asarray(root_offset, dtype=np.float64)
    root = next(lk.name for lk in links if lk.parent is None)
    out = []
    for lk in links:
        a = mats[lk.name]
        shift = o if lk.parent is None else np.zeros(3)
        pshift = o if lk.parent == root else np.zeros(3)
        new = copy.deepcopy(lk)
        if lk.parent is not None:
            ap = mats[lk.parent]
            new.pos = _tup(ap.T @ (np.asarray(lk.pos) - pshift))
            new.quat = _quat(ap.T @ _mat(lk.quat) @ a)
        new.dofs = [dataclasses.replace(d, axis=_tup(a.T @ np.asarray(d.axis, dtype=np.float64))) for d in lk.dofs]
        new.capsules = [transform_capsule(c, -a.T @ shift, a.T) for c in lk.capsules]
        new.boxes = [transform_box(b, -a.T @ shift, a.T) for b in lk.boxes]
        out.append(new)
    return out


def links_to_bodies(links: list[LinkDesc]) -> list[BodySpec]:
    """BodySpecs of a tree without fixed links (parents before children)."""
    return [
        BodySpec(
            name=lk.name,
            parent=lk.parent,
            origin_pos=_tup(lk.pos),
            origin_quat=tuple(float(v) for v in lk.quat),
            dofs=list(lk.dofs),
            capsules=list(lk.capsules),
            boxes=list(lk.boxes),
            armature=float(lk.armature),
        )
        for lk in links
    ]


def default_gains(effort: float | None) -> tuple[float, float, float]:
    """(ke [N·m/rad], kd [N·m·s/rad], effort [N·m]) for a joint whose file gives no gains."""
    eff = float(effort) if effort is not None and effort > 0 else DEFAULT_EFFORT
    ke = KE_PER_EFFORT * eff
    return ke, ke * KD_PER_KE, eff


def collider_volume(capsules: list[Capsule], boxes: list[Box]) -> float:
    """Total collider volume [m³] (overlaps counted twice, as the mass helpers do)."""
    return sum(capsule_mass_properties(c, 1.0)[0] for c in capsules) + sum(box_mass_properties(b, 1.0)[0] for b in boxes)


def table_spec(name: str, links: list[LinkDesc], joints, tips, *, total_mass: float, mano_keypoint_map: dict,
               source: str, notes: str) -> HandSpec:
    """A validated :class:`HandSpec` of a hand written as tables in hot_warp's frames (fingers along +x).

    Args:
        name: hand name.
        links: the tree in hot_warp's frames without fixed links, the root link ``palm``.
        joints: (keypoint name, body) of each joint-centre keypoint (at the body's origin).
        tips: (keypoint name, body) of each fingertip keypoint, at the body's collider point farthest along +x;
            the bodies are the spec's fingertips, in this order.
        total_mass: hand mass [kg], reached with one collider density.
        mano_keypoint_map: MANO keypoint -> this hand's keypoint.
        source: provenance string for ``spec.source``.
        notes: ``spec.notes``.
    """
    volume = sum(collider_volume(lk.capsules, lk.boxes) for lk in links)
    keypoints = [Keypoint("wrist", "palm", (0.0, 0.0, 0.0))]
    keypoints += [Keypoint(k, b, (0.0, 0.0, 0.0)) for k, b in joints]
    by_name = {lk.name: lk for lk in links}
    for k, b in tips:
        tip = support_point(by_name[b].capsules, by_name[b].boxes, (1.0, 0.0, 0.0))
        keypoints.append(Keypoint(k, b, tuple(float(v) for v in tip)))
    spec = HandSpec(
        name=name,
        bodies=links_to_bodies(links),
        keypoints=keypoints,
        fingertips=[b for _, b in tips],
        density=total_mass / volume,
        mano_keypoint_map=mano_keypoint_map,
        source=source,
        notes=notes,
    )
    spec.validate()
    return spec


# ---- tree assembly -------------------------------------------------------------------------------------------
def _topo(path: str, links: list[LinkDesc]) -> list[LinkDesc]:
    """Links depth-first, siblings by name (the order Newton's ``add_usd`` gives the written joints: its
    default ``joint_ordering="dfs"`` visits sibling joints by path, so the spec's DoF order is Newton's);
    errors for duplicates, unknown parents, cycles and several roots."""
    by_name: dict[str, LinkDesc] = {}
    for lk in links:
        if lk.name in by_name:
            raise _err(path, f"duplicate link name '{lk.name}'")
        by_name[lk.name] = lk
    for lk in links:
        if lk.parent is not None and lk.parent not in by_name:
            raise _err(path, f"link '{lk.name}' has unknown parent '{lk.parent}'")
    for lk in links:
        seen = {lk.name}
        p = lk.parent
        while p is not None:
            if p in seen:
                raise _err(path, f"kinematic cycle through link '{p}'")
            seen.add(p)
            p = by_name[p].parent
    roots = [lk.name for lk in links if lk.parent is None]
    if len(roots) != 1:
        raise _err(path, f"expected one root link, found {len(roots)} ({', '.join(roots[:5])})")
    children: dict[str, list[str]] = {n: [] for n in by_name}
    for lk in links:
        if lk.parent is not None:
            children[lk.parent].append(lk.name)
    order, stack = [], [roots[0]]
    while stack:
        n = stack.pop()
        order.append(by_name[n])
        stack.extend(sorted(children[n], reverse=True))
    return order


def _length_colliders(links: list[LinkDesc], notes: list[str]) -> None:
    """Give links flagged ``needs_length_collider`` (and without colliders) a collider spanning the link."""
    children: dict[str, list[LinkDesc]] = {lk.name: [] for lk in links}
    for lk in links:
        if lk.parent is not None:
            children[lk.parent].append(lk)
    for lk in links:
        if not lk.needs_length_collider or lk.capsules or lk.boxes:
            continue
        kids = [np.asarray(c.pos, dtype=np.float64) for c in children[lk.name]]
        if lk.parent is None:
            pts = np.array([np.zeros(3)] + kids)
            lo, hi = pts.min(axis=0) - 0.01, pts.max(axis=0) + 0.01
            lk.boxes.append(Box(_tup(0.5 * (lo + hi)), _tup(0.5 * (hi - lo))))
        else:
            target = np.mean(kids, axis=0) if kids else np.zeros(3)
            if np.linalg.norm(target) < 1e-3 and kids:
                target = max(kids, key=np.linalg.norm)
            if np.linalg.norm(target) < 1e-3:
                bone = _mat(lk.quat).T @ np.asarray(lk.pos, dtype=np.float64)
                length = 0.7 * float(np.linalg.norm(bone))
                d = bone / np.linalg.norm(bone) if length > 1e-4 else np.array([1.0, 0.0, 0.0])
                length = max(length, 0.01)
                r = float(np.clip(0.2 * length, PLACEHOLDER_RADIUS, 0.012))
                target = d * max(length - r, 0.0)
            else:
                r = float(np.clip(0.2 * np.linalg.norm(target), PLACEHOLDER_RADIUS, 0.012))
            lk.capsules.append(Capsule((0.0, 0.0, 0.0), _tup(target), r))
        notes.append(f"link '{lk.name}': mesh collider unreadable, fitted to the link length")


def _merge_fixed(links: list[LinkDesc]) -> list[LinkDesc]:
    """Merge every fixed (DoF-less) non-root link into its nearest moving ancestor; links in topological order."""
    kept: dict[str, LinkDesc] = {}
    to_kept: dict[str, tuple[str, np.ndarray, np.ndarray]] = {}
    order = []
    for lk in links:
        if lk.parent is None:
            kept[lk.name] = copy.deepcopy(lk)
            to_kept[lk.name] = (lk.name, np.zeros(3), np.eye(3))
            order.append(lk.name)
            continue
        kname, p, r = to_kept[lk.parent]
        pl = p + r @ np.asarray(lk.pos, dtype=np.float64)
        rl = r @ _mat(lk.quat)
        if lk.dofs:
            new = copy.deepcopy(lk)
            new.parent, new.pos, new.quat = kname, _tup(pl), _quat(rl)
            kept[lk.name] = new
            to_kept[lk.name] = (lk.name, np.zeros(3), np.eye(3))
            order.append(lk.name)
        else:
            target = kept[kname]
            target.capsules += [transform_capsule(c, pl, rl) for c in lk.capsules]
            target.boxes += [transform_box(b, pl, rl) for b in lk.boxes]
            if lk.mass is not None:
                target.mass = (target.mass or 0.0) + lk.mass
            to_kept[lk.name] = (kname, pl, rl)
    return [kept[n] for n in order]


def _identifier(name: str, used: set[str]) -> str:
    base = re.sub(r"[^A-Za-z0-9_]", "_", name) or "body"
    if not base[0].isalpha() and base[0] != "_":
        base = "_" + base
    return _unique(base, used)


def assemble_spec(path: str, name: str, links: list[LinkDesc], *, source: str, notes: list[str] | None = None,
                  palm_normal=None, report: list[str] | None = None) -> HandSpec:
    """Turn a parsed tree into a validated :class:`HandSpec` (see the module doc for the rules).

    Args:
        path: the source file (named in error messages).
        name: hand name (a USD identifier).
        links: the tree in the file's frames, any order; fixed links allowed.
        source: provenance string for ``spec.source``.
        notes: notes gathered while parsing (extended here).
        palm_normal: optional direction out of the palm [3] in the file's root frame
            (:func:`~hot_warp.assets.hand_frames.derive_hand_frames`; default: derived).
        report: if given, extended with one line per derived convention item.

    Returns:
        The spec (validated).

    Raises:
        AssetError: no movable joints, cycles, several roots, or an inconsistent tree.
    """
    notes = list(notes or [])
    if not _IDENT.fullmatch(name):
        raise _err(path, f"hand name '{name}' is not a valid identifier (letters, digits, '_'; not starting with a digit)")
    ordered = _topo(path, links)
    _length_colliders(ordered, notes)
    total_mass = sum(lk.mass for lk in ordered if lk.mass is not None and lk.mass > 0)
    massed_volume = 0.0
    merged = _merge_fixed(ordered)
    if len(merged) < 2:
        raise _err(path, "no movable joints: the hand has no finger DoF")
    placeholders = []
    for lk in merged:
        if not lk.capsules and not lk.boxes:
            lk.capsules.append(Capsule((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), PLACEHOLDER_RADIUS))
            placeholders.append(lk.name)
        if lk.mass is not None and lk.mass > 0:
            massed_volume += collider_volume(lk.capsules, lk.boxes)
    if placeholders:
        notes.append(f"links without colliders got a {PLACEHOLDER_RADIUS * 1000:.0f} mm sphere: {', '.join(placeholders)}")
    density = total_mass / massed_volume if total_mass > 0 and massed_volume > 0 else 1000.0
    derived = derive_hand_frames(merged, palm_normal, path)
    flip = set(derived.flipped)
    for lk in merged:
        lk.dofs = [dataclasses.replace(d, axis=_tup(-np.asarray(d.axis)), lower=-d.upper, upper=-d.lower) if d.name in flip else d
                   for d in lk.dofs]
    merged = reframe_links(merged, derived.frames)
    for lk in merged[1:]:  # capsules run proximal -> distal (p1 is the fingertip cap)
        lk.capsules = [Capsule(c.p1, c.p0, c.radius) if c.p1[0] < c.p0[0] else c for c in lk.capsules]
    notes += [f"derived {line}" for line in derived.report]
    if report is not None:
        report.extend(derived.report)

    used: set[str] = set()
    ident = {lk.name: _identifier(lk.name, used) for lk in merged}
    for lk in merged:
        lk.name, lk.parent = ident[lk.name], (ident[lk.parent] if lk.parent is not None else None)
    merged = _topo(path, merged)
    dof_used = set(WRIST_DOF_NAMES)
    for lk in merged:
        lk.dofs = [dataclasses.replace(d, name=_unique(d.name, dof_used)) for d in lk.dofs]
    bodies = links_to_bodies(merged)
    parents = {b.parent for b in bodies}
    tips = [b.name for b in bodies[1:] if b.name not in parents]
    if not tips:
        raise _err(path, "the hand has no leaf links (fingertips)")
    kp_used: set[str] = set()
    keypoints = [Keypoint(_unique("wrist", kp_used), bodies[0].name, (0.0, 0.0, 0.0))]
    keypoints += [Keypoint(_unique(b.name, kp_used), b.name, (0.0, 0.0, 0.0)) for b in bodies[1:]]
    for lk in merged:
        if lk.name not in tips:
            continue
        tip = support_point(lk.capsules, lk.boxes, (1.0, 0.0, 0.0))  # +x: along the bone
        keypoints.append(Keypoint(_unique(f"{lk.name}_tip", kp_used), lk.name, _tup(tip)))
    spec = HandSpec(
        name=name,
        bodies=bodies,
        keypoints=keypoints,
        fingertips=tips,
        density=float(density),
        mano_keypoint_map=None,
        source=source,
        notes="; ".join(notes),
    )
    try:
        spec.validate()
    except ValueError as e:
        raise _err(path, str(e)) from None
    return spec


def _unique(name: str, used: set[str]) -> str:
    out, k = name, 1
    while out in used:
        out = f"{name}_{k}"
        k += 1
    used.add(out)
    return out


# ---- mesh fitting ---------------------------------------------------------------------------------------------
def fit_bounds(lo, hi) -> tuple[list[Capsule], list[Box]]:
    """A capsule (elongated, roughly round cross-section) or box fitted to an axis-aligned bounding box [m]."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    c, h = 0.5 * (lo + hi), np.maximum(0.5 * (hi - lo), 1e-4)
    order = np.argsort(h)
    small, mid, big = h[order]
    if big >= 1.3 * mid and mid <= 1.5 * small:
        axis = np.zeros(3)
        axis[order[2]] = 1.0
        r = 0.5 * (small + mid)
        half = max(big - r, 0.0)
        return [Capsule(_tup(c - half * axis), _tup(c + half * axis), float(r))], []
    return [], [Box(_tup(c), _tup(h))]


def _mesh_bounds(file: str, scale) -> tuple[np.ndarray, np.ndarray] | None:
    """Bounding box of a mesh file in its own frame (scaled) or ``None`` if it cannot be read."""
    if not file or not os.path.isfile(file):
        return None
    try:
        mesh = trimesh.load(file, force="mesh")
        v = np.asarray(mesh.vertices, dtype=np.float64) * np.asarray(scale, dtype=np.float64)
    except Exception:  # noqa: BLE001 - any reader failure means "unreadable"
        return None
    if v.ndim != 2 or len(v) == 0:
        return None
    return v.min(axis=0), v.max(axis=0)


# ---- URDF ---------------------------------------------------------------------------------------------------
def _floats(text: str | None, n: int, default, path: str, what: str) -> np.ndarray:
    if text is None:
        return np.asarray(default, dtype=np.float64)
    try:
        v = np.array([float(x) for x in text.split()], dtype=np.float64)
    except ValueError:
        raise _err(path, f"{what}: '{text}' is not {n} numbers") from None
    if v.size != n:
        raise _err(path, f"{what}: '{text}' is not {n} numbers")
    return v


def rpy_to_matrix(rpy) -> np.ndarray:
    """URDF roll-pitch-yaw [rad] → rotation matrix: Rz(yaw)·Ry(pitch)·Rx(roll)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _urdf_origin(el, path: str, what: str) -> tuple[np.ndarray, np.ndarray]:
    o = el.find("origin") if el is not None else None
    if o is None:
        return np.zeros(3), np.eye(3)
    return _floats(o.get("xyz"), 3, (0, 0, 0), path, f"{what} origin xyz"), rpy_to_matrix(
        _floats(o.get("rpy"), 3, (0, 0, 0), path, f"{what} origin rpy")
    )


def _resolve_urdf_file(path: str, filename: str) -> str | None:
    base = os.path.dirname(os.path.abspath(path))
    if filename.startswith("file://"):
        f = filename[len("file://"):]
        return f if os.path.isabs(f) else os.path.join(base, f)
    if filename.startswith("package://"):
        rest = filename[len("package://"):]
        pkg, _, sub = rest.partition("/")
        d = base
        for _ in range(4):
            for cand in (os.path.join(d, sub), os.path.join(d, pkg, sub)):
                if os.path.isfile(cand):
                    return cand
            d = os.path.dirname(d)
        return None
    return filename if os.path.isabs(filename) else os.path.join(base, filename)


def _urdf_geometry(path: str, link: str, el, notes: list[str]) -> tuple[list[Capsule], list[Box], bool]:
    """Colliders of one <collision>/<visual> element in the link frame; flag = an unreadable mesh."""
    p, r = _urdf_origin(el, path, f"link '{link}' geometry")
    g = el.find("geometry")
    if g is None or len(g) == 0:
        return [], [], False
    shape = g[0]
    caps, boxes = [], []
    try:
        if shape.tag == "box":
            size = _floats(shape.get("size"), 3, None, path, f"link '{link}' box size")
            boxes.append(make_box(p, 0.5 * size, r))
        elif shape.tag == "sphere":
            rad = float(shape.get("radius"))
            caps.append(Capsule(_tup(p), _tup(p), rad))
        elif shape.tag in ("cylinder", "capsule"):
            rad, length = float(shape.get("radius")), float(shape.get("length"))
            half = max(0.5 * length - rad, 0.0) if shape.tag == "cylinder" else 0.5 * length
            axis = r[:, 2]
            caps.append(Capsule(_tup(p - half * axis), _tup(p + half * axis), rad))
        elif shape.tag == "mesh":
            file = _resolve_urdf_file(path, shape.get("filename", ""))
            scale = _floats(shape.get("scale"), 3, (1, 1, 1), path, f"link '{link}' mesh scale")
            bounds = _mesh_bounds(file, scale)
            if bounds is None:
                notes.append(f"link '{link}': mesh '{shape.get('filename')}' not found or unreadable")
                return [], [], True
            c2, b2 = fit_bounds(*bounds)
            caps += [transform_capsule(c, p, r) for c in c2]
            boxes += [transform_box(b, p, r) for b in b2]
        else:
            notes.append(f"link '{link}': geometry <{shape.tag}> ignored")
    except (TypeError, ValueError):
        raise _err(path, f"link '{link}': bad <{shape.tag}> geometry attributes") from None
    return caps, boxes, False


def parse_urdf(path: str, root_el) -> tuple[list[LinkDesc], list[str]]:
    """Links of a URDF (see the module doc). Returns (links, notes)."""
    notes: list[str] = []
    link_els = {}
    for el in root_el.findall("link"):
        n = el.get("name")
        if not n:
            raise _err(path, "a <link> has no name")
        if n in link_els:
            raise _err(path, f"duplicate link '{n}'")
        link_els[n] = el
    joint_els = root_el.findall("joint")
    if not joint_els:
        raise _err(path, "URDF has no joints")
    parent_of: dict[str, object] = {}
    for j in joint_els:
        jn = j.get("name", "?")
        pe, ce = j.find("parent"), j.find("child")
        if pe is None or ce is None:
            raise _err(path, f"joint '{jn}' lacks <parent> or <child>")
        for ln in (pe.get("link"), ce.get("link")):
            if ln not in link_els:
                raise _err(path, f"joint '{jn}' refers to unknown link '{ln}'")
        child = ce.get("link")
        if child in parent_of:
            raise _err(path, f"link '{child}' has two parent joints (a kinematic loop)")
        parent_of[child] = j
    if not any(j.get("type") not in ("fixed",) for j in joint_els):
        raise _err(path, "URDF has no movable joints (all joints are fixed)")
    roots = [n for n in link_els if n not in parent_of]
    if not roots:
        raise _err(path, "kinematic cycle: every link has a parent")
    if len(roots) > 1:
        used = {j.find("parent").get("link") for j in joint_els} | set(parent_of)
        roots = [n for n in roots if n in used] or roots
        if len(roots) > 1:
            raise _err(path, f"several root links ({', '.join(roots[:5])}): not a single tree")
    root = roots[0]
    dropped = None
    # drop a colliderless world link that carries the hand by a floating/fixed joint
    kids = [j for j in joint_els if j.find("parent").get("link") == root]
    bare = link_els[root].find("collision") is None and link_els[root].find("visual") is None
    if len(kids) == 1 and kids[0].get("type") in ("floating", "fixed") and bare:
        dropped, root = root, kids[0].find("child").get("link")
        notes.append(f"base link '{dropped}' dropped; '{root}' is the root")

    def geometry(name: str) -> tuple[list[Capsule], list[Box], bool, float | None]:
        el = link_els[name]
        caps, boxes, missing = [], [], False
        elems = el.findall("collision")
        if not elems and el.findall("visual"):
            elems = el.findall("visual")
            notes.append(f"link '{name}': no <collision>, visual geometry used")
        for g in elems:
            c, b, m = _urdf_geometry(path, name, g, notes)
            caps += c
            boxes += b
            missing |= m
        mass = None
        inertial = el.find("inertial")
        if inertial is not None and inertial.find("mass") is not None:
            try:
                mass = float(inertial.find("mass").get("value"))
            except (TypeError, ValueError):
                raise _err(path, f"link '{name}': bad <mass>") from None
        return caps, boxes, missing and not caps and not boxes, mass

    links = []
    caps, boxes, missing, mass = geometry(root)
    links.append(LinkDesc(root, None, capsules=caps, boxes=boxes, mass=mass, needs_length_collider=missing))
    stack = [root]
    visited = {root} | ({dropped} if dropped else set())
    children_of: dict[str, list] = {}
    for j in joint_els:
        children_of.setdefault(j.find("parent").get("link"), []).append(j)
    while stack:
        parent = stack.pop()
        for j in children_of.get(parent, []):
            jn, jt = j.get("name", "?"), j.get("type")
            child = j.find("child").get("link")
            if child in visited:
                raise _err(path, f"kinematic cycle through link '{child}'")
            visited.add(child)
            p, r = _urdf_origin(j, path, f"joint '{jn}'")
            dofs = []
            if jt in ("revolute", "continuous"):
                axis_el = j.find("axis")
                axis = _floats(axis_el.get("xyz") if axis_el is not None else None, 3, (1, 0, 0), path, f"joint '{jn}' axis")
                if np.linalg.norm(axis) < 1e-9:
                    raise _err(path, f"joint '{jn}' has a zero axis")
                lim = j.find("limit")
                effort = None
                if lim is not None and lim.get("effort") is not None:
                    effort = float(lim.get("effort"))
                if jt == "continuous":
                    lo, hi = -math.pi, math.pi
                else:
                    if lim is None or lim.get("lower") is None or lim.get("upper") is None:
                        raise _err(path, f"revolute joint '{jn}' has no lower/upper <limit> (add one or make it continuous)")
                    lo, hi = float(lim.get("lower")), float(lim.get("upper"))
                    if not lo < hi:
                        raise _err(path, f"joint '{jn}' has lower limit {lo} >= upper limit {hi}")
                ke, kd, eff = default_gains(effort)
                dofs = [DofSpec(jn, _tup(axis / np.linalg.norm(axis)), lo, hi, ke, kd, eff)]
                mimic = j.find("mimic")
                if mimic is not None:
                    ratio = mimic.get("multiplier", "1")
                    notes.append(f"joint '{jn}' mimics '{mimic.get('joint')}' (multiplier {ratio}); modelled as independent")
            elif jt == "prismatic":
                raise _err(path, f"joint '{jn}' is prismatic: prismatic finger joints are not supported yet")
            elif jt != "fixed":
                raise _err(path, f"joint '{jn}' has unsupported type '{jt}' (only revolute, continuous and fixed below the root)")
            caps, boxes, missing, mass = geometry(child)
            links.append(
                LinkDesc(child, parent, _tup(p), _quat(r), dofs, caps, boxes, DEFAULT_ARMATURE if dofs else 0.0, mass, missing)
            )
            stack.append(child)
    if any(j.find("parent").get("link") not in visited for j in joint_els):
        notes.append("joints outside the hand's tree ignored")
    if any(lk.dofs for lk in links):
        notes.append("URDF has no gains: ke = 10 x effort, kd = ke / 20")
    return links, notes


# ---- MJCF (compiled by MuJoCo) ------------------------------------------------------------------------------
def _mjcf_prepare(path: str, root_el) -> str:
    """The MJCF as a self-contained XML string: includes inlined, asset paths absolute, textures dropped and
    geoms whose mesh file is missing turned into marker spheres (replaced after compiling)."""
    base = os.path.dirname(os.path.abspath(path))

    def inline(el, directory: str, depth: int = 0) -> None:
        for i, child in enumerate(list(el)):
            if child.tag == "include":
                f = os.path.join(directory, child.get("file", ""))
                if depth > 8 or not os.path.isfile(f):
                    raise _err(path, f"<include file='{child.get('file')}'> not found")
                try:
                    inc = ET.parse(f).getroot()
                except ET.ParseError as e:
                    raise _err(path, f"malformed XML in included '{f}': {e}") from None
                inline(inc, os.path.dirname(f), depth + 1)
                el.remove(child)
                for k, sub in enumerate(list(inc)):
                    el.insert(i + k, sub)
            else:
                inline(child, directory, depth)

    inline(root_el, base)
    if root_el.find("worldbody") is None:
        raise _err(path, "MJCF has no <worldbody>")
    comp = root_el.find("compiler")
    meshdir = ""
    if comp is not None:
        meshdir = comp.get("meshdir", comp.get("assetdir", ""))
        for key in ("meshdir", "assetdir", "texturedir"):
            comp.attrib.pop(key, None)
    missing = set()
    for asset in root_el.findall("asset"):
        for el in list(asset):
            if el.tag in ("texture", "hfield", "skin"):
                asset.remove(el)
            elif el.tag == "material":
                el.attrib.pop("texture", None)
            elif el.tag == "mesh" and el.get("file"):
                f = el.get("file")
                full = f if os.path.isabs(f) else os.path.join(base, meshdir, f)
                if os.path.isfile(full):
                    el.set("file", os.path.abspath(full))
                else:
                    missing.add(el.get("name") or os.path.splitext(os.path.basename(f))[0])
                    asset.remove(el)
    for el in root_el.iter():
        if el.tag == "geom" and el.get("mesh") in missing:
            el.attrib.pop("mesh")
            el.set("type", "sphere")
            el.set("size", repr(_MISSING_MESH_RADIUS))
            for key in ("fromto", "mass"):
                el.attrib.pop(key, None)
        if el.tag == "geom" and el.get("type") == "hfield":
            el.set("type", "sphere")
            el.set("size", "0.001")
            el.attrib.pop("hfield", None)
    return ET.tostring(root_el, encoding="unicode")


def parse_mjcf(path: str, root_el) -> tuple[list[LinkDesc], list[str]]:
    """Links of an MJCF, compiled by MuJoCo (defaults, frames, angle units resolved). Returns (links, notes)."""
    xml = _mjcf_prepare(path, root_el)
    try:
        m = mujoco.MjModel.from_xml_string(xml)
    except Exception as e:  # noqa: BLE001 - MuJoCo's compiler raises ValueError with a multi-line message
        raise _err(path, f"MuJoCo cannot compile the MJCF: {_first_line(e)}") from None
    notes: list[str] = []
    jt = mujoco.mjtJoint

    def body_name(b: int) -> str:
        return m.body(b).name or f"body_{b}"

    def joint_name(j: int) -> str:
        return m.joint(j).name or f"joint_{j}"

    subtree_joints = np.zeros(m.nbody, dtype=np.int64)
    for b in range(m.nbody - 1, 0, -1):
        own = sum(1 for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]) if m.jnt_type[j] != jt.mjJNT_FREE)
        subtree_joints[b] += own
        subtree_joints[m.body_parentid[b]] += subtree_joints[b]
    tops = [b for b in range(1, m.nbody) if m.body_parentid[b] == 0 and m.body_mocapid[b] < 0]
    articulated = [b for b in tops if subtree_joints[b] > 0]
    if m.njnt == 0 or not articulated:
        raise _err(path, "MJCF has no movable joints")
    if len(articulated) > 1:
        raise _err(path, f"MJCF has several articulated top-level bodies ({', '.join(body_name(b) for b in articulated[:5])})")
    root = articulated[0]

    gains: dict[int, tuple[float | None, float | None, float | None]] = {}
    for a in range(m.nu):
        if m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT:
            continue
        j = int(m.actuator_trnid[a, 0])
        g = float(m.actuator_gear[a, 0])
        kp, bias = float(m.actuator_gainprm[a, 0]), m.actuator_biasprm[a]
        effort = None
        if m.actuator_forcelimited[a]:
            effort = float(np.max(np.abs(m.actuator_forcerange[a]))) * abs(g)
        is_servo = m.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_AFFINE and kp > 0 and abs(bias[1] + kp) <= 1e-9 * max(kp, 1.0)
        if is_servo:
            kv = -float(bias[2]) if bias[2] < 0 else None
            gains[j] = (kp * g * g, kv * g * g if kv is not None else None, effort)
        elif m.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_NONE:
            if effort is None and m.actuator_ctrllimited[a]:
                effort = float(np.max(np.abs(m.actuator_ctrlrange[a]))) * abs(g) * kp
            gains[j] = (None, None, effort)
    if m.ntendon:
        notes.append("tendon couplings in the MJCF are not modelled (joints are independent)")

    def dof(j: int, name: str, axis, lo: float, hi: float) -> DofSpec:
        ke, kd, eff = gains.get(j, (None, None, None))
        if eff is None and m.jnt_actfrclimited[j]:
            eff = float(np.max(np.abs(m.jnt_actfrcrange[j])))
        dke, dkd, deff = default_gains(eff)
        if ke is None:
            ke = dke
        if kd is None:
            damping = float(m.dof_damping[m.jnt_dofadr[j]])
            kd = damping if damping > 0 else ke * KD_PER_KE
        return DofSpec(name, _tup(axis), float(lo), float(hi), float(ke), float(kd), float(deff if eff is None else eff))

    links: list[LinkDesc] = []
    shift = {root: np.zeros(3)}
    in_tree = {root}
    for b in range(root, m.nbody):
        if b != root and m.body_parentid[b] not in in_tree:
            continue
        in_tree.add(b)
        name = body_name(b)
        parent = None if b == root else body_name(m.body_parentid[b])
        bpos = np.asarray(m.body_pos[b], dtype=np.float64) - (shift[m.body_parentid[b]] if b != root else 0.0)
        bq = m.body_quat[b]
        bquat = (float(bq[1]), float(bq[2]), float(bq[3]), float(bq[0]))
        entries = []  # (joint id, dof name, axis, lo, hi, anchor)
        for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
            t, jn = m.jnt_type[j], joint_name(j)
            if b == root:
                if t != jt.mjJNT_FREE:
                    notes.append(f"root joint '{jn}' replaced by the 6-DoF wrist")
                continue
            if t == jt.mjJNT_FREE:
                raise _err(path, f"free joint '{jn}' below the root body")
            if t == jt.mjJNT_SLIDE:
                raise _err(path, f"joint '{jn}' is a slide joint: prismatic finger joints are not supported yet")
            anchor = np.asarray(m.jnt_pos[j], dtype=np.float64)
            if t == jt.mjJNT_HINGE:
                lo, hi = (float(m.jnt_range[j, 0]), float(m.jnt_range[j, 1])) if m.jnt_limited[j] else (-math.pi, math.pi)
                if not m.jnt_limited[j]:
                    notes.append(f"hinge '{jn}' has no range: limits set to ±pi")
                if not lo < hi:
                    raise _err(path, f"joint '{jn}' has an empty range [{lo}, {hi}]")
                entries.append((j, jn, np.asarray(m.jnt_axis[j], dtype=np.float64), lo, hi, anchor))
            elif t == jt.mjJNT_BALL:
                r = float(m.jnt_range[j, 1]) if m.jnt_limited[j] and m.jnt_range[j, 1] > 0 else math.pi
                for k, ax in enumerate(np.eye(3)):
                    entries.append((j, f"{jn}_{'xyz'[k]}", ax, -r, r, anchor))
                notes.append(f"ball joint '{jn}' modelled as intrinsic x/y/z hinges limited to ±{r:.3f} rad")
        armature = 0.0
        if entries:
            armature = max(float(m.dof_armature[m.jnt_dofadr[e[0]]]) for e in entries)
        armature = armature if armature > 0 else (DEFAULT_ARMATURE if entries else 0.0)
        geoms_c, geoms_b, missing = [], [], False
        for gi in range(m.body_geomadr[b], m.body_geomadr[b] + m.body_geomnum[b]):
            if m.geom_contype[gi] == 0 and m.geom_conaffinity[gi] == 0:
                continue
            c, bx, miss = _mjcf_geom(m, gi, notes)
            geoms_c += c
            geoms_b += bx
            missing |= miss
        missing = missing and not geoms_c and not geoms_b
        mass = float(m.body_mass[b])
        if not entries:
            links.append(LinkDesc(name, parent, _tup(bpos), bquat, [], geoms_c, geoms_b, 0.0, mass, missing))
            shift[b] = np.zeros(3)
            continue
        anchors = np.array([e[5] for e in entries])
        axes = np.array([e[2] / np.linalg.norm(e[2]) for e in entries])
        same_anchor = np.allclose(anchors, anchors[0], atol=1e-9)
        ortho = np.allclose(axes @ axes.T, np.eye(len(axes)), atol=1e-6)
        right = len(axes) < 3 or np.dot(np.cross(axes[0], axes[1]), axes[2]) > 0
        groups = [entries] if same_anchor and ortho and right and len(entries) <= 3 else [[e] for e in entries]
        if len(groups) > 1:
            notes.append(f"body '{name}': {len(entries)} joints split into a chain of bodies")
        prev_anchor = np.zeros(3)
        for gk, grp in enumerate(groups):
            anchor = grp[0][5]
            last = gk == len(groups) - 1
            lname = name if last else f"{name}_{grp[0][1]}"
            if gk == 0:
                lpos, lquat, lparent = bpos + _mat(bquat) @ anchor, bquat, parent
            else:
                lpos, lquat, lparent = anchor - prev_anchor, (0.0, 0.0, 0.0, 1.0), links[-1].name
            dofs = [dof(e[0], e[1], e[2] / np.linalg.norm(e[2]), e[3], e[4]) for e in grp]
            if last:
                caps = [transform_capsule(c, -anchor, np.eye(3)) for c in geoms_c]
                boxes = [transform_box(bx, -anchor, np.eye(3)) for bx in geoms_b]
                links.append(LinkDesc(lname, lparent, _tup(lpos), lquat, dofs, caps, boxes, armature, mass, missing))
            else:
                links.append(LinkDesc(lname, lparent, _tup(lpos), lquat, dofs, [], [], armature, None))
            prev_anchor = anchor
        shift[b] = prev_anchor
    return links, notes


def _mjcf_geom(m, gi: int, notes: list[str]) -> tuple[list[Capsule], list[Box], bool]:
    """One compiled MuJoCo geom as colliders in its body frame; flag = placeholder for a missing mesh."""
    gt = mujoco.mjtGeom
    t, size = m.geom_type[gi], np.asarray(m.geom_size[gi], dtype=np.float64)
    p = np.asarray(m.geom_pos[gi], dtype=np.float64)
    q = m.geom_quat[gi]
    r = _mat((q[1], q[2], q[3], q[0]))
    z = r[:, 2]
    if t == gt.mjGEOM_SPHERE:
        if abs(size[0] - _MISSING_MESH_RADIUS) < 1e-9:
            return [], [], True
        return [Capsule(_tup(p), _tup(p), float(size[0]))], [], False
    if t == gt.mjGEOM_CAPSULE:
        return [Capsule(_tup(p - size[1] * z), _tup(p + size[1] * z), float(size[0]))], [], False
    if t == gt.mjGEOM_CYLINDER:
        half = max(size[1] - size[0], 0.0)
        return [Capsule(_tup(p - half * z), _tup(p + half * z), float(size[0]))], [], False
    if t == gt.mjGEOM_BOX:
        return [], [make_box(p, size, r)], False
    if t == gt.mjGEOM_ELLIPSOID:
        caps, boxes = fit_bounds(-size, size)
        return [transform_capsule(c, p, r) for c in caps], [transform_box(b, p, r) for b in boxes], False
    if t == gt.mjGEOM_MESH:
        mid = m.geom_dataid[gi]
        adr, num = m.mesh_vertadr[mid], m.mesh_vertnum[mid]
        v = np.asarray(m.mesh_vert[adr:adr + num], dtype=np.float64)
        caps, boxes = fit_bounds(v.min(axis=0), v.max(axis=0))
        return [transform_capsule(c, p, r) for c in caps], [transform_box(b, p, r) for b in boxes], False
    if t != gt.mjGEOM_PLANE:
        notes.append(f"geom {gi} of type {int(t)} ignored")
    return [], [], False


# ---- USD (UsdPhysics) --------------------------------------------------------------------------------------
def _gf_to_np(mat) -> np.ndarray:
    """A Gf.Matrix4d (row-vector convention) as a 4x4 column-vector transform."""
    return np.array([[mat[i][j] for j in range(4)] for i in range(4)], dtype=np.float64).T


def _gf_quat(q) -> np.ndarray:
    im = q.GetImaginary()
    return np.array([im[0], im[1], im[2], q.GetReal()], dtype=np.float64)


def parse_usd(path: str) -> tuple[list[LinkDesc], list[str]]:
    """Links of a UsdPhysics articulation (rigid bodies + joints). Returns (links, notes)."""
    try:
        stage = Usd.Stage.Open(path)
    except Exception as e:  # noqa: BLE001 - pxr raises Tf errors with multi-line text
        raise _err(path, f"cannot open USD: {_first_line(e)}") from None
    if stage is None:
        raise _err(path, "cannot open USD")
    notes: list[str] = []
    mpu = UsdGeom.GetStageMetersPerUnit(stage) or 1.0
    t0 = Usd.TimeCode.Default()
    bodies, joints = {}, []
    for prim in stage.Traverse():
        if prim.HasAPI(UsdPhysics.RigidBodyAPI):
            bodies[str(prim.GetPath())] = prim
        if prim.IsA(UsdPhysics.Joint):
            joints.append(prim)
    if not bodies:
        raise _err(path, "USD has no rigid bodies (UsdPhysics.RigidBodyAPI)")
    if not joints:
        raise _err(path, "USD has no joints")

    def world(prim) -> np.ndarray:
        t = _gf_to_np(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(t0))
        t[:3, 3] *= mpu
        return t

    def targets(rel) -> str | None:
        ts = rel.GetTargets() if rel else []
        return str(ts[0]) if ts else None

    edges: dict[str, tuple] = {}
    for jp in joints:
        j = UsdPhysics.Joint(jp)
        b0, b1 = targets(j.GetBody0Rel()), targets(j.GetBody1Rel())
        if b1 not in bodies:
            b0, b1 = b1, b0
            if b1 not in bodies:
                continue
        lp0 = np.array(j.GetLocalPos0Attr().Get() or (0, 0, 0), dtype=np.float64) * mpu
        lp1 = np.array(j.GetLocalPos1Attr().Get() or (0, 0, 0), dtype=np.float64) * mpu
        lr0 = _gf_quat(j.GetLocalRot0Attr().Get()) if j.GetLocalRot0Attr().Get() is not None else np.array([0.0, 0, 0, 1])
        lr1 = _gf_quat(j.GetLocalRot1Attr().Get()) if j.GetLocalRot1Attr().Get() is not None else np.array([0.0, 0, 0, 1])
        if b0 not in bodies:  # attached to the world: replaced by the 6-DoF wrist
            continue
        if b1 in edges:
            raise _err(path, f"body '{b1}' has two parent joints (a kinematic loop)")
        edges[b1] = (b0, jp, lp0, lr0, lp1, lr1)
    roots = [b for b in bodies if b not in edges]
    if len(roots) > 1:
        attached = {e[0] for e in edges.values()}
        roots = [b for b in roots if b in attached] or roots
    if len(roots) != 1:
        found = f" ({', '.join(roots[:4])})" if roots else " (kinematic cycle)"
        raise _err(path, f"expected one root body, found {len(roots)}{found}")
    root = roots[0]

    def drive(jp, axis: str) -> tuple[float | None, float | None, float | None]:
        if not jp.HasAPI(UsdPhysics.DriveAPI, axis):
            return None, None, None
        d = UsdPhysics.DriveAPI(jp, axis)
        ke, kd, eff = d.GetStiffnessAttr().Get(), d.GetDampingAttr().Get(), d.GetMaxForceAttr().Get()
        per_rad = 180.0 / math.pi
        return (
            float(ke) * per_rad if ke is not None else None,
            float(kd) * per_rad if kd is not None else None,
            float(eff) if eff is not None and math.isfinite(eff) and eff > 0 else None,
        )

    def make_dof(name: str, axis, lo, hi, g) -> DofSpec:
        ke, kd, eff = g
        dke, _dkd, deff = default_gains(eff)
        ke = dke if ke is None or ke <= 0 else ke
        kd = ke * KD_PER_KE if kd is None or kd <= 0 else kd
        return DofSpec(name, _tup(axis), lo, hi, ke, kd, deff if eff is None else eff)

    def limits(jn: str, lo, hi) -> tuple[float, float] | None:
        """(lo, hi) [rad] from degrees; None when locked; ±pi when unlimited."""
        lo = -math.inf if lo is None else float(lo)
        hi = math.inf if hi is None else float(hi)
        if lo > hi:
            return None
        if not math.isfinite(lo) or not math.isfinite(hi):
            notes.append(f"joint '{jn}' has no limits: set to ±pi")
            return -math.pi, math.pi
        if lo == hi:
            return None
        return math.radians(lo), math.radians(hi)

    links: list[LinkDesc] = []
    frame_shift: dict[str, np.ndarray] = {root: np.zeros(3)}
    order = [root]
    children: dict[str, list[str]] = {}
    for c, e in edges.items():
        children.setdefault(e[0], []).append(c)
    k = 0
    while k < len(order):
        order += children.get(order[k], [])
        k += 1
    if len(order) < len(bodies):
        notes.append(f"{len(bodies) - len(order)} rigid bodies outside the hand's tree ignored")

    for bp in order:
        prim = bodies[bp]
        name = prim.GetName()
        dofs, parent = [], None
        pos, quat = np.zeros(3), np.array([0.0, 0, 0, 1])
        if bp != root:
            b0, jp, lp0, lr0, lp1, lr1 = edges[bp]
            parent = bodies[b0].GetName()
            frame_shift[bp] = lp1
            r1 = _mat(lr1)
            pos = lp0 - frame_shift[b0]
            quat = quat_from_matrix(_mat(lr0) @ r1.T)
            jn = jp.GetName()
            if jp.IsA(UsdPhysics.RevoluteJoint):
                rj = UsdPhysics.RevoluteJoint(jp)
                lim = limits(jn, rj.GetLowerLimitAttr().Get(), rj.GetUpperLimitAttr().Get())
                if lim is None:
                    raise _err(path, f"revolute joint '{jn}' has an empty range")
                axis = r1[:, "XYZ".index(str(rj.GetAxisAttr().Get() or "X"))]
                dofs = [make_dof(jn, axis, lim[0], lim[1], drive(jp, "angular"))]
            elif jp.IsA(UsdPhysics.PrismaticJoint):
                raise _err(path, f"joint '{jn}' is prismatic: prismatic finger joints are not supported yet")
            elif jp.IsA(UsdPhysics.FixedJoint):
                dofs = []
            elif jp.IsA(UsdPhysics.SphericalJoint) or jp.GetTypeName() == "PhysicsJoint":
                spherical = jp.IsA(UsdPhysics.SphericalJoint)
                for ax in ("transX", "transY", "transZ"):
                    if spherical:
                        break
                    lo, hi = 0.0, 1.0  # no LimitAPI: a free axis
                    if jp.HasAPI(UsdPhysics.LimitAPI, ax):
                        lim_api = UsdPhysics.LimitAPI(jp, ax)
                        lo, hi = lim_api.GetLowAttr().Get(), lim_api.GetHighAttr().Get()
                    if lo is None or hi is None or lo < hi:
                        raise _err(path, f"joint '{jn}' has a free translation axis {ax}: prismatic finger joints are not supported yet")
                for i, ax in enumerate(("rotX", "rotY", "rotZ")):
                    if spherical:
                        cone = UsdPhysics.SphericalJoint(jp).GetConeAngle0LimitAttr().Get()
                        cone = cone if cone is not None and cone >= 0 else None
                        lim = limits(jn, -cone if cone is not None else None, cone)
                    elif jp.HasAPI(UsdPhysics.LimitAPI, ax):
                        la = UsdPhysics.LimitAPI(jp, ax)
                        lim = limits(jn, la.GetLowAttr().Get(), la.GetHighAttr().Get())
                    else:
                        lim = limits(jn, None, None)
                    if lim is not None:
                        dofs.append(make_dof(f"{jn}_{ax}", r1[:, i], lim[0], lim[1], drive(jp, ax)))
                if not dofs:
                    notes.append(f"joint '{jn}' has every axis locked: treated as fixed")
            else:
                raise _err(path, f"joint '{jn}' has unsupported type '{jp.GetTypeName()}'")
        shift = frame_shift[bp]
        tb = world(prim)
        tb_inv = np.linalg.inv(tb)
        caps, boxes = [], []
        for g in Usd.PrimRange(prim):
            if g != prim and g.HasAPI(UsdPhysics.RigidBodyAPI):
                continue
            if not g.HasAPI(UsdPhysics.CollisionAPI):
                continue
            rel = tb_inv @ world(g)
            c, b = _usd_collider(g, rel, mpu, notes)
            caps += [transform_capsule(x, -shift, np.eye(3)) for x in c]
            boxes += [transform_box(x, -shift, np.eye(3)) for x in b]
        mass = None
        if prim.HasAPI(UsdPhysics.MassAPI):
            mv = UsdPhysics.MassAPI(prim).GetMassAttr().Get()
            mass = float(mv) if mv is not None and mv > 0 else None
        armature = 0.0
        if dofs:
            for attr in ("newton:armature", "mjc:armature", "physxJoint:armature"):
                a = edges[bp][1].GetAttribute(attr)
                if a and a.Get() is not None:
                    armature = float(a.Get())
                    break
            armature = armature if armature > 0 else DEFAULT_ARMATURE
        links.append(LinkDesc(name, parent, _tup(pos), tuple(float(v) for v in quat), dofs, caps, boxes, armature, mass))
    return links, notes


def _usd_collider(g, rel: np.ndarray, mpu: float, notes: list[str]) -> tuple[list[Capsule], list[Box]]:
    """A UsdGeom collider prim as colliders in its body frame (``rel``: 4x4 geom-to-body transform, metres)."""
    m3 = rel[:3, :3]
    scale = np.linalg.norm(m3, axis=0)
    rot = m3 / np.where(scale > 0, scale, 1.0)
    p = rel[:3, 3]
    if g.IsA(UsdGeom.Capsule) or g.IsA(UsdGeom.Cylinder):
        shape = UsdGeom.Capsule(g) if g.IsA(UsdGeom.Capsule) else UsdGeom.Cylinder(g)
        ax = "XYZ".index(str(shape.GetAxisAttr().Get() or "Z"))
        radius = float(shape.GetRadiusAttr().Get()) * mpu * float(np.max(np.delete(scale, ax)))
        half = 0.5 * float(shape.GetHeightAttr().Get()) * mpu * float(scale[ax])
        if g.IsA(UsdGeom.Cylinder):
            half = max(half - radius, 0.0)
        axis = rot[:, ax]
        return [Capsule(_tup(p - half * axis), _tup(p + half * axis), radius)], []
    if g.IsA(UsdGeom.Sphere):
        radius = float(UsdGeom.Sphere(g).GetRadiusAttr().Get()) * mpu * float(scale.max())
        return [Capsule(_tup(p), _tup(p), radius)], []
    if g.IsA(UsdGeom.Cube):
        size = float(UsdGeom.Cube(g).GetSizeAttr().Get() or 2.0) * mpu
        return [], [make_box(p, 0.5 * size * scale, rot)]
    if g.IsA(UsdGeom.Mesh):
        pts = UsdGeom.Mesh(g).GetPointsAttr().Get()
        if pts is None or len(pts) == 0:
            notes.append(f"mesh collider '{g.GetPath()}' has no points: ignored")
            return [], []
        v = np.asarray(pts, dtype=np.float64) * mpu * scale
        caps, boxes = fit_bounds(v.min(axis=0), v.max(axis=0))
        return [transform_capsule(c, p, rot) for c in caps], [transform_box(b, p, rot) for b in boxes]
    notes.append(f"collider '{g.GetPath()}' of type {g.GetTypeName()} ignored")
    return [], []


# ---- entry point ------------------------------------------------------------------------------------------------
def _first_line(e: BaseException) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


def _read_xml(path: str):
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as e:
        raise _err(path, f"malformed XML: {e}") from None
    except OSError as e:
        raise _err(path, f"cannot read: {e.strerror or e}") from None


def load_hand_spec(path: str, name: str, mano: str | None = None, *, palm_normal=None, report: list[str] | None = None) -> HandSpec:
    """Parse a hand file into a validated :class:`HandSpec` without writing anything.

    Args:
        path: URDF (``.urdf``, or ``.xml`` with a ``<robot>`` root), MJCF (``.xml``/``.mjcf`` with a
            ``<mujoco>`` root), USD (``.usd``/``.usda``/``.usdc``/``.usdz``) or a MANO pickle (``.pkl``).
            Ignored when ``mano`` is given (may be ``None`` then).
        name: the hand's name (a USD identifier: letters, digits and ``_``).
        mano: path of a user-supplied ``MANO_RIGHT.pkl``; routes to
            :func:`hot_warp.assets.mano_pkl.build_mano_from_pkl`.
        palm_normal: optional direction out of the palm [3] in the file's root frame (default: derived).
        report: if given, extended with one line per derived convention item (not for MANO pickles, which
            are built in hot_warp's convention).

    Returns:
        The spec.

    Raises:
        AssetError: any bad input (one line naming the file and the problem).
    """
    if mano is not None or (path is not None and str(path).lower().endswith(PKL_EXTENSIONS)):
        pkl = mano if mano is not None else path
        if not _IDENT.fullmatch(name):
            raise _err(pkl, f"hand name '{name}' is not a valid identifier (letters, digits, '_'; not starting with a digit)")
        return build_mano_from_pkl(pkl, name=name)
    if path is None:
        raise AssetError("<no file>: no hand file given")
    path = os.fspath(path)
    if not os.path.exists(path):
        raise _err(path, "file not found")
    if not os.path.isfile(path):
        raise _err(path, "not a file")
    ext = os.path.splitext(path)[1].lower()
    base = os.path.basename(path)
    if ext in URDF_EXTENSIONS + MJCF_EXTENSIONS:
        root = _read_xml(path)
        if root.tag == "robot":
            links, notes = parse_urdf(path, root)
            source = f"imported from URDF {base}"
        elif root.tag == "mujoco":
            links, notes = parse_mjcf(path, root)
            source = f"imported from MJCF {base}"
        else:
            raise _err(path, f"XML root is <{root.tag}>, expected <robot> (URDF) or <mujoco> (MJCF)")
    elif ext in USD_EXTENSIONS:
        links, notes = parse_usd(path)
        source = f"imported from USD {base}"
    else:
        known = ", ".join(URDF_EXTENSIONS + MJCF_EXTENSIONS + USD_EXTENSIONS + PKL_EXTENSIONS)
        raise _err(path, f"unknown extension '{ext or '(none)'}' (expected one of {known})")
    return assemble_spec(path, name, links, source=source, notes=notes, palm_normal=palm_normal, report=report)


def import_hand(path: str | None, name: str, out_dir: str | None = None, mano: str | None = None, *,
                palm_normal=None, report: list[str] | None = None) -> str:
    """Import a hand file and write it as ``<out_dir>/<name>.usda`` + ``<name>.json``.

    Args:
        path: the hand file (URDF, MJCF, USD or MANO ``.pkl``; see :func:`load_hand_spec`).
        name: the hand's name (a USD identifier).
        out_dir: output directory; default ``hot_warp.constants.ASSETS_DIR + "/hands"``.
        mano: a user-supplied ``MANO_RIGHT.pkl`` (then ``path`` is ignored).
        palm_normal: optional direction out of the palm [3] in the file's root frame (default: derived).
        report: if given, extended with one line per derived convention item.

    Returns:
        The written USD path.

    Raises:
        AssetError: bad input; nothing is written.
    """
    spec = load_hand_spec(path, name, mano=mano, palm_normal=palm_normal, report=report)
    out_dir = out_dir if out_dir is not None else os.path.join(ASSETS_DIR, "hands")
    try:
        return write_hand_usd(spec, out_dir)
    except OSError as e:
        raise _err(out_dir, f"cannot write the asset: {e.strerror or e}") from None


__all__ = [
    "LinkDesc",
    "assemble_spec",
    "import_hand",
    "load_hand_spec",
    "parse_mjcf",
    "parse_urdf",
    "parse_usd",
    "reframe_links",
    "links_to_bodies",
]
