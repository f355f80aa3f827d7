"""The eight HOP meta-skills: Free Move, Grasp, Place, Move, Catch, Throw, Rotate, Regrasp (+ General Rotate).

Each generator has the signature ``(rng, spec, grasps, rest_poses, obj, cfg, **constraints) -> clip`` where

* ``rng`` is a ``numpy.random.Generator`` (the only source of randomness: a seed fixes the clip),
* ``spec`` the :class:`~hot_warp.assets.hand_spec.HandSpec`,
* ``grasps`` a :class:`~hot_warp.hop.grasp_set.GraspSet` (poses in the object frame),
* ``rest_poses`` a :class:`~hot_warp.hop.rest_poses.RestPoses` (stable poses on the ground),
* ``obj`` an :class:`ObjectModel` (the object's metadata and collider geometry, from ``object_meta``),
* ``cfg`` a :class:`SkillConfig`,
* keyword constraints (a fixed grasp, object pose or hand state) used by :mod:`.compose` to chain skills.

A clip is a dict of per-frame arrays (world frame, xyzw quaternions, 60 fps)::

    wrist_pos [T, 3]  wrist_quat [T, 4]  finger_q [T, D]  hand_keypoints [T, K, 3]
    obj_pos [T, 3]    obj_quat [T, 4]    contact [T, F] bool (per fingertip)

plus ``skill`` (its name), ``meta`` (JSON-serialisable: composition, grasp indices, ...) and
``start_grasp``/``end_grasp`` (the :class:`GraspPose` held at the first/last frame, or ``None``). Clips that cannot satisfy the skill's
constraints (ground penetration, collisions) are resampled up to ``cfg.max_tries`` times, then
:class:`SkillRejected` is raised.

Generators follow the paper (HOP, "Synthesizing Meta-Skill Trajectories" and the appendix); where the paper
leaves a choice open (ranges, easing, timing) the choice is a :class:`SkillConfig` field.
"""

from __future__ import annotations

import dataclasses
import math
import os
import warnings
from collections.abc import Callable

import numpy as np

from hot_warp.assets.errors import AssetError
from hot_warp.assets.hand_spec import HandSpec
from hot_warp.assets.library import load_object_geometry, object_meta, object_usd_path
from hot_warp.rotations import (
    pose_inv,
    pose_mul,
    quat_conj,
    quat_from_rotvec,
    quat_mul,
    quat_normalize,
    quat_rotate,
    quat_to_matrix,
    quat_to_rotvec,
    random_quat,
    slerp,
    yaw_quat,
)

GRAVITY = 9.81
"""Gravitational acceleration [m/s²] (acting along -z)."""


class SkillRejected(RuntimeError):
    """No clip satisfying the skill's constraints was found within ``cfg.max_tries`` attempts."""


# ==========================================================================================================
# configuration
# ==========================================================================================================
@dataclasses.dataclass
class SkillConfig:
    """Ranges and tolerances of the meta-skill generators (lengths [m], angles [rad], times [s])."""

    fps: int = 60
    """Frames per second of every clip."""
    frames: tuple[int, int] = (60, 120)
    """Inclusive range of frame counts of interpolated skills (Free Move, Grasp approach, Move)."""
    workspace_low: tuple[float, float, float] = (-0.25, -0.25, 0.15)
    """Lower corner of the operational space box for in-air wrist and object positions [m]."""
    workspace_high: tuple[float, float, float] = (0.25, 0.25, 0.45)
    """Upper corner of the operational space box [m]."""
    table_low: tuple[float, float] = (-0.15, -0.15)
    """Lower xy corner where objects rest on the ground [m]."""
    table_high: tuple[float, float] = (0.15, 0.15)
    """Upper xy corner where objects rest on the ground [m]."""
    ground_margin: float = 0.005
    """Every hand keypoint stays at z >= this in every frame [m]."""
    object_ground_tolerance: float = 0.003
    """Object collider vertices may dip at most this far below z = 0 [m] (resting contact)."""
    contact_threshold: float = 0.006
    """A fingertip is in contact when its collider surface is within this distance of the object [m]."""
    approach_cone: float = math.radians(30.0)
    """Half-angle of the cone around v (object centre -> first index joint) for the Grasp start [rad]."""
    approach_distance: tuple[float, float] = (0.08, 0.2)
    """Range of the Grasp start's wrist offset along the cone direction [m]."""
    finger_delay: float = 0.3
    """Share of the Grasp approach before the fingers start closing (0 = close over the whole approach)."""
    hold_frames: int = 10
    """Frames the grasp is held (static, on the ground) after a Grasp closes (before a Place opens)."""
    grasp_lift: tuple[float, float] = (0.15, 0.25)
    """Range of the height a Grasp lifts the object by after the hold [m] (a Place lowers it from there). (0, 0): no
    lift, the clip ends on the ground (Grasp and Place inside compositions, where a Move does the lifting). The paper's
    Grasp success rule needs the object 0.1 m above the table for most of the episode (docs/metrics.md)."""
    grasp_lift_frames: int = 30
    """Frames over which a Grasp lifts the object (minimum jerk, straight up)."""
    grasp_lift_hold_frames: int = 90
    """Frames the lifted object is held still at the end of a Grasp (the start of a Place)."""
    finger_settle_frames: int = 0
    """Frames after the wrist stops over which a Grasp's fingers finish closing (taken from the hold; in a Place
    the fingers open this long before the wrist leaves). 0: fingers and wrist arrive together."""
    squeeze_ramp_frames: int = 6
    """k > 0: a Grasp's finger PD targets follow the fingers while they close and the squeeze (``target`` - ``q``)
    ramps in over the next k frames of the hold (taken from the hold with ``finger_settle_frames``). 0: the targets
    scale with the closing (0 -> the grasp's squeezed ``target``), so the squeeze grows as the fingers close (HOP
    <= 0.3.2), which lifts the bottle in fewer Open-Loop episodes (docs/experiments/catch-squeeze.md)."""
    place_squeeze_ramp_frames: int = 6
    """``squeeze_ramp_frames`` of the Grasp that a Place reverses: the Place releases the squeeze over k frames before
    any finger opens (its kinematics are the Grasp's reversed either way). With 0 each finger leaves the object at
    its own moment while the others still squeeze (docs/experiments/place-release.md)."""
    freemove_clearance: float = 0.02
    """Free Move keeps every hand collider at least this far from the object [m]."""
    freemove_finger_scale: float = 1.0
    """Free Move samples finger angles uniformly in this share of each joint's range around its centre."""
    move_max_angle: float = math.radians(120.0)
    """Largest rotation between a Move's start and end object orientation [rad]."""
    move_lift: float = 0.1
    """Extra height at mid-motion when a Move starts or ends on the ground [m]."""
    move_chain_prob: tuple[float, float] = (0.25, 0.25)
    """Probabilities that a stand-alone Move starts at a Grasp end / ends at a Place start (on the ground)."""
    catch_flight_time: tuple[float, float] = (0.4, 0.8)
    """Range of the Catch flight duration [s] (the clip has round(t · fps) + 1 frames)."""
    catch_height: tuple[float, float] = (0.38, 0.5)
    """Range of the object's height at the catch [m]. The paper's Catch rule wants object and wrist more than 0.3 m
    above the table over the flight's last 45% (docs/metrics.md)."""
    catch_start_height: tuple[float, float] = (0.3, 0.6)
    """Range of the object's height at the (virtual) release, a Catch's first frame [m]."""
    throw_release_height: tuple[float, float] = (0.2, 0.45)
    """Range of the object's height at a Throw's release [m]."""
    throw_height: tuple[float, float] = (0.1, 0.5)
    """Range of the object's height at the end of a Throw's flight (its last frame) [m]."""
    catch_speed: tuple[float, float] = (0.3, 1.5)
    """Range of the horizontal speed of the flight [m/s]."""
    catch_direction_jitter: float = math.radians(45.0)
    """The flight's horizontal direction is towards the palm, turned by up to ± this [rad]."""
    catch_spin: tuple[float, float] = (0.0, 4.0)
    """Range of the object's angular speed at the catch [rad/s] (it spins free of torque in flight)."""
    catch_hold_frames: int = 40
    """Frames a Catch holds the caught object still after the catch frame (the paper's Catch rule reads the last 44%
    of the episode, after the catch: docs/metrics.md)."""
    catch_close_fraction: float = 0.35
    """Share of the Catch (at its end) during which the fingers close from zero to the grasp."""
    catch_squeeze_ramp_frames: int = 6
    """k > 0: a Catch's finger PD targets follow the closing fingers (no squeeze) up to the catch frame, and the
    squeeze (``target`` - ``q``) ramps in over the next k frames of the hold. 0: the targets scale with the closing
    (the squeezed grasp from the start of the close, HOP <= 0.3.2), which closes the fingers into the path of the
    arriving object (docs/experiments/catch-squeeze.md). At most ``catch_hold_frames``."""
    catch_collision_tolerance: float = 0.01
    """A Catch is rejected when, before the catch frame, the hand penetrates the object deeper than at the
    catch frame plus this [m]."""
    throw_windup_frames: int = 24
    """Frames over which a Throw's hand and object accelerate from rest to the release velocity; 0 with
    ``throw_follow`` off = the paper's Throw (the Catch time-reversed, physically impossible: see :func:`throw`;
    docs/experiments/throw.md)."""
    throw_flight_time: tuple[float, float] = (0.25, 0.4)
    """Range of a Throw's flight duration [s] (the Catch's ``catch_flight_time`` for the paper's Throw). Shorter and
    slower than a Catch's: the release velocity is what the wind-up must reach with the object in the grasp."""
    throw_speed: tuple[float, float] = (0.2, 0.6)
    """Range of a Throw's horizontal flight speed [m/s] (the Catch's ``catch_speed`` for the paper's Throw)."""
    throw_follow: bool = True
    """A Throw's hand keeps the grasp relative to the flying object until the fingers are open, then stops (off:
    it stops at the release)."""
    throw_stop_frames: int = 12
    """Frames over which a Throw's hand decelerates to rest after following the object."""
    rotate_keyframes: tuple[int, int] = (3, 5)
    """Inclusive range of keyframe counts k for Rotate."""
    rotate_angle: tuple[float, float] = (math.radians(20.0), math.radians(90.0))
    """Range of the rotation magnitude between consecutive Rotate keyframes [rad] (random sign)."""
    rotate_frames_per_rad: float = 30.0
    """Rotate keyframe repetition N_i = frames_per_rad · |Δθ_i| (clamped to ``rotate_frames``)."""
    rotate_frames: tuple[int, int] = (10, 40)
    """Clamp range of N_i; the first keyframe is held for the lower bound."""
    rotate_ramp: bool = False
    """Rotate's object angle moves linearly from keyframe i-1's to keyframe i's over keyframe i's N_i frames, reaching
    it on the last (off: each keyframe's angle is held from its first frame, the paper's piecewise-constant clip; the
    reference then jumps by up to ``rotate_angle`` in one frame)."""
    rotate_region_fraction: float = 1.0
    """Share of a grasp's contact points that must lie in the rotation region for Rotate."""
    region_margin: float = 0.01
    """Tolerance of the rotation-region test [m]."""
    chain_keyframes: tuple[int, int] = (3, 5)
    """Inclusive range of keyframe counts k for General Rotate and Regrasp."""
    chain_frames: int = 20
    """Frames N each General Rotate / Regrasp keyframe is replicated for."""
    chain_max_distance: float = 0.08
    """General Rotate's chains end when the nearest remaining grasp is farther than this (mean keypoint distance
    [m]): the replicated keyframes jump, and a jump this size is the most a tracker is asked to absorb (Regrasp's:
    ``regrasp_max_distance``)."""
    regrasp_max_distance: float = 0.02
    """Regrasp's chains end where the nearest remaining grasp is farther than this (mean hand-keypoint distance in the
    object frame [m]). Under PD the object falls at larger jumps: the squeezed Open-Loop's paper-rule SR on the same
    bottle Regrasp clips is 56% at 8 cm, 62% at 3 cm, 75% at 2 cm, and 0% on a grasp set thinned to a 4 cm
    nearest-neighbour spacing (docs/experiments/regrasp-density.md)."""
    max_tries: int = 100
    """Rejection-sampling attempts per clip before :class:`SkillRejected`."""


# ==========================================================================================================
# sampling helpers (rotations: hot_warp.rotations)
# ==========================================================================================================
def random_unit_vector(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)




def transform_points(p, q, pts) -> np.ndarray:
    """Points pts [..., N, 3] from a frame with pose (p [..., 3], q [..., 4]) into its parent frame."""
    r = quat_to_matrix(q)
    return np.einsum("...ij,...nj->...ni", r, np.asarray(pts, dtype=np.float64)) + np.asarray(p, dtype=np.float64)[..., None, :]


def min_jerk(s) -> np.ndarray:
    """Minimum-jerk easing 10s³ - 15s⁴ + 6s⁵ of s in [0, 1] (zero velocity and acceleration at both ends)."""
    s = np.clip(np.asarray(s, dtype=np.float64), 0.0, 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


def sample_cone(rng: np.random.Generator, axis, half_angle: float) -> np.ndarray:
    """A unit vector uniformly distributed on the spherical cap of ``half_angle`` [rad] around ``axis``."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    cos_t = 1.0 - rng.random() * (1.0 - math.cos(half_angle))
    sin_t = math.sqrt(max(0.0, 1.0 - cos_t * cos_t))
    phi = rng.random() * 2.0 * math.pi
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(a, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    return cos_t * a + sin_t * (math.cos(phi) * e1 + math.sin(phi) * e2)


# ==========================================================================================================
# object model
# ==========================================================================================================
STANDIN_OBJECTS = {"cube": ("box", (0.05, 0.05, 0.05)), "bottle": ("cylinder", (0.035, 0.22))}
"""Primitive stand-ins (matching :mod:`.grasp_synthesis`) used when an object asset is not installed:
``cube`` a 5 cm box, ``bottle`` a cylinder of radius 3.5 cm and height 22 cm (axis z)."""


@dataclasses.dataclass
class ObjectModel:
    """An object's geometry and HOP metadata, all in the object frame [m]."""

    name: str
    visual: object
    """Visual mesh (``trimesh.Trimesh``)."""
    colliders: list
    """Convex collider pieces (``trimesh.Trimesh``)."""
    keypoints: np.ndarray
    """[N, 3] surface keypoints (from the metadata, else sampled on the surface)."""
    rotation_axis: tuple[np.ndarray, np.ndarray] | None = None
    """(point on the axis [3], unit direction [3]) for Rotate, or ``None`` (the longest principal axis)."""
    rotation_region: object = None
    """Rotatable region (dict or list of dicts, see :func:`in_region`), ``None`` = the whole object."""
    mass: float = 0.1
    """[kg]."""
    com: np.ndarray | None = None
    """[3] centre of mass; defaults to the visual mesh's (or the collider vertices' centroid)."""
    scale: float = 1.0
    """Scale relative to the asset."""
    inertia: np.ndarray | None = None
    """[3, 3] inertia about the centre of mass in the object frame [kg·m²] (the sidecar's ``inertia``, what the
    simulation uses); ``None``: unknown, a flight then spins at a constant angular velocity."""
    usd_path: str | None = None
    """The object's USD file (rest-pose simulation), when it is an installed asset."""
    meta: dict = dataclasses.field(default_factory=dict)
    """The raw sidecar metadata."""
    surface_samples: int = 3000
    """Surface points sampled on the colliders for distance queries (contact labels, clearance)."""

    def __post_init__(self) -> None:
        import trimesh  # noqa: PLC0415  (trimesh: only where an object is loaded; hop --help stays fast)
        from scipy.spatial import cKDTree  # noqa: PLC0415  (scipy: optional, the dev extra)

        rng = np.random.default_rng(0)
        self.planes = []
        verts = []
        pts, nrm = [], []
        areas = np.array([max(c.area, 1e-12) for c in self.colliders])
        for piece, area in zip(self.colliders, areas, strict=True):
            hull = piece.convex_hull
            n = np.asarray(hull.face_normals, dtype=np.float64)
            d = np.einsum("ij,ij->i", n, np.asarray(hull.vertices)[hull.faces[:, 0]])
            _, keep = np.unique(np.round(np.concatenate([n, d[:, None]], axis=1), 7), axis=0, return_index=True)
            keep = np.sort(keep)
            hv = np.asarray(hull.vertices, dtype=np.float64)
            centre = 0.5 * (hv.min(axis=0) + hv.max(axis=0))
            self.planes.append((n[keep], d[keep], centre, float(np.linalg.norm(hv - centre, axis=1).max())))
            verts.append(np.asarray(hull.vertices, dtype=np.float64))
            k = max(64, int(self.surface_samples * area / areas.sum()))
            p, fi = trimesh.sample.sample_surface(hull, k, seed=int(rng.integers(2**31)))
            pts.append(np.asarray(p))
            nrm.append(np.asarray(hull.face_normals)[fi])
        self.vertices = np.concatenate(verts, axis=0)
        """[V, 3] collider hull vertices (ground checks)."""
        self.surface_points = np.concatenate(pts, axis=0)
        """[S, 3] surface samples of the colliders."""
        self.surface_normals = np.concatenate(nrm, axis=0)
        self._tree = cKDTree(self.surface_points)
        self.center = 0.5 * (self.vertices.min(axis=0) + self.vertices.max(axis=0))
        """[3] bounding-box centre."""
        self.radius = float(np.linalg.norm(self.vertices - self.center, axis=-1).max())
        """Bounding-sphere radius about ``center`` [m]."""
        if self.com is None:
            vis = self.visual
            self.com = np.asarray(vis.center_mass if vis.is_watertight else self.vertices.mean(axis=0), dtype=np.float64)
        self.com = np.asarray(self.com, dtype=np.float64)
        self.keypoints = np.asarray(self.keypoints, dtype=np.float64).reshape(-1, 3)
        if self.keypoints.shape[0] == 0:
            idx = np.random.default_rng(1).choice(len(self.surface_points), size=min(32, len(self.surface_points)), replace=False)
            self.keypoints = self.surface_points[idx].copy()
        if self.rotation_axis is None:
            # longest principal direction of the collider vertices, through the bounding-box centre
            c = self.vertices - self.vertices.mean(axis=0)
            w, v = np.linalg.eigh(c.T @ c)
            self.rotation_axis = (self.center.copy(), v[:, int(np.argmax(w))])
        o, d = self.rotation_axis
        d = np.asarray(d, dtype=np.float64)
        self.rotation_axis = (np.asarray(o, dtype=np.float64), d / np.linalg.norm(d))

    # ---- construction ---------------------------------------------------------------------------------
    @classmethod
    def load(cls, name: str) -> ObjectModel:
        """Load an installed object asset (``assets_usd/objects``) by name or path.

        Falls back to ``hot_warp.assets.objects.build_object`` and then to :data:`STANDIN_OBJECTS` (with a
        warning) when the asset is not installed.

        Raises:
            hot_warp.assets.errors.AssetError: unknown object.
        """
        try:
            visual, colliders = load_object_geometry(name)
            meta = object_meta(name)
            stem = os.path.splitext(os.path.basename(name))[0]
            return cls.from_meta(meta.get("name", stem), visual, list(colliders), meta, usd_path=object_usd_path(name))
        except AssetError as err:
            import trimesh  # noqa: PLC0415  (trimesh: only where an object is loaded; hop --help stays fast)

            from hot_warp.assets.objects import build_object  # noqa: PLC0415  (trimesh)

            try:
                asset = build_object(name)
            except (KeyError, ValueError):
                asset = None
            if asset is not None:
                meta = {k: getattr(asset, k) for k in ("mass", "com", "keypoints", "rotation_axis", "rotation_region") if hasattr(asset, k)}
                warnings.warn(f"{err}; using hot_warp.assets.objects.build_object('{name}')", stacklevel=2)
                return cls.from_meta(name, asset.visual, list(asset.colliders), _plain(meta))
            if name not in STANDIN_OBJECTS:
                raise
            kind, dims = STANDIN_OBJECTS[name]
            if kind == "box":
                mesh = trimesh.creation.box(extents=dims)
                meta = {"rotation_axis": [0.0, 0.0, 1.0]}
            else:
                mesh = trimesh.creation.cylinder(radius=dims[0], height=dims[1], sections=32)
                meta = {"rotation_axis": [0.0, 0.0, 1.0], "rotation_region": {"type": "cylinder", "center": [0, 0, 0], "radius": dims[0], "half_length": 0.5 * dims[1]}}
            warnings.warn(f"{err}; using a built-in stand-in for '{name}'", stacklevel=2)
            return cls.from_meta(name, mesh, [mesh], meta)

    @classmethod
    def from_meta(cls, name: str, visual, colliders, meta: dict, usd_path: str | None = None) -> ObjectModel:
        """Build from geometry and an ``object_meta`` dict (keys read: keypoints, rotation_axis,
        rotation_region, mass, com, inertia, scale; missing keys get defaults)."""
        kp = meta.get("keypoints")
        if isinstance(kp, dict):
            kp = kp.get("positions", kp.get("points"))
        if kp and isinstance(kp[0], dict):
            kp = [k.get("position", k.get("pos")) for k in kp]
        region = meta.get("rotation_region")
        axis = meta.get("rotation_axis")
        if isinstance(axis, dict):
            axis = (axis.get("origin", axis.get("point")), axis.get("direction", axis.get("axis")))
        elif axis is not None:
            flat = np.asarray(axis, dtype=np.float64).reshape(-1)
            axis = (flat[3:6], flat[:3]) if flat.size == 6 else (None, flat[:3])
        if axis is not None and axis[0] is None:
            # the axis passes through the rotation region's centre, else the centre of mass
            if isinstance(region, dict) and "center" in region:
                origin = region["center"]
            elif meta.get("com") is not None:
                origin = meta["com"]
            else:
                v = np.concatenate([np.asarray(c.vertices) for c in colliders])
                origin = 0.5 * (v.min(axis=0) + v.max(axis=0))
            axis = (origin, axis[1])
        if axis is not None:
            axis = (np.asarray(axis[0], dtype=np.float64), np.asarray(axis[1], dtype=np.float64))
        return cls(
            name=name,
            visual=visual,
            colliders=list(colliders),
            keypoints=np.asarray(kp if kp else np.zeros((0, 3)), dtype=np.float64),
            rotation_axis=axis,
            rotation_region=region,
            mass=float(meta.get("mass", 0.1)),
            com=np.asarray(meta["com"], dtype=np.float64) if meta.get("com") is not None else None,
            scale=float(meta.get("scale", 1.0)),
            inertia=np.asarray(meta["inertia"], dtype=np.float64).reshape(3, 3) if meta.get("inertia") is not None else None,
            usd_path=usd_path,
            meta=dict(meta),
        )

    # ---- geometry queries -----------------------------------------------------------------------------
    def signed_distance(self, points) -> np.ndarray:
        """Approximate signed distance to the collider union [...] [m] (negative inside).

        Inside a convex piece the value is exact (the largest face-plane distance); outside it is the distance
        to the nearest of ``surface_samples`` surface points (an upper bound within the sample spacing).
        Face planes are only evaluated for points inside a piece's bounding sphere.
        """
        p = np.asarray(points, dtype=np.float64)
        flat = p.reshape(-1, 3)
        inside = np.full(flat.shape[0], np.inf)
        for n, d, centre, radius in self.planes:
            near = np.flatnonzero(np.sum((flat - centre) ** 2, axis=1) < radius * radius)
            if near.size:
                inside[near] = np.minimum(inside[near], (flat[near] @ n.T - d).max(axis=1))
        out, _ = self._tree.query(flat)
        sd = np.where(inside < 0.0, inside, np.where(np.isfinite(inside), np.maximum(out, inside), out))
        return sd.reshape(p.shape[:-1])

    def lowest_z(self, pos, quat) -> np.ndarray:
        """Lowest collider vertex height [T] [m] for object poses pos [T, 3], quat [T, 4]."""
        return transform_points(pos, quat, self.vertices)[..., 2].min(axis=-1)


def _plain(x):
    """numpy arrays inside ``x`` -> lists (metadata dicts)."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, np.ndarray):
        return x.tolist()
    return x


def in_region(points, region, margin: float = 0.0, default_axis=(0.0, 0.0, 1.0)) -> np.ndarray:
    """[N] bool: which object-frame points [N, 3] lie in a rotation region (within ``margin`` [m]).

    A region is ``None`` (everything), a list of regions (union), or a dict with ``type``:
    ``box``/``aabb`` (``min``/``max`` or ``center``/``half_extents``), ``cylinder`` (``center``, ``axis``
    (default ``default_axis``, the object's rotation axis), ``radius``, ``half_length`` or ``height``) or
    ``sphere`` (``center``, ``radius``).

    Raises:
        ValueError: unknown region type.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if region is None:
        return np.ones(len(p), dtype=bool)
    if isinstance(region, (list, tuple)):
        out = np.zeros(len(p), dtype=bool)
        for r in region:
            out |= in_region(p, r, margin, default_axis)
        return out
    kind = str(region.get("type", "box")).lower()
    if kind in ("box", "aabb"):
        if "min" in region:
            lo, hi = np.asarray(region["min"], dtype=np.float64), np.asarray(region["max"], dtype=np.float64)
        else:
            c, h = np.asarray(region["center"], dtype=np.float64), np.asarray(region["half_extents"], dtype=np.float64)
            lo, hi = c - h, c + h
        return np.all((p >= lo - margin) & (p <= hi + margin), axis=1)
    if kind == "cylinder":
        c = np.asarray(region.get("center", region.get("origin", (0.0, 0.0, 0.0))), dtype=np.float64)
        a = np.asarray(region.get("axis", default_axis), dtype=np.float64)
        a = a / np.linalg.norm(a)
        half = float(region["half_length"]) if "half_length" in region else 0.5 * float(region["height"])
        t = (p - c) @ a
        radial = np.linalg.norm((p - c) - t[:, None] * a, axis=1)
        return (np.abs(t) <= half + margin) & (radial <= float(region["radius"]) + margin)
    if kind == "sphere":
        c = np.asarray(region["center"], dtype=np.float64)
        return np.linalg.norm(p - c, axis=1) <= float(region["radius"]) + margin
    raise ValueError(f"rotation_region: unknown type '{kind}' (expected box, cylinder or sphere)")


# ==========================================================================================================
# hand geometry per frame
# ==========================================================================================================
@dataclasses.dataclass
class GraspPose:
    """A grasp as a wrist pose in the object frame plus finger angles."""

    pos: np.ndarray
    """[3] wrist position in the object frame [m]."""
    quat: np.ndarray
    """[4] wrist orientation in the object frame, xyzw."""
    q: np.ndarray
    """[D] finger joint angles [rad] (where the fingers are: for a held grasp, its settled angles)."""
    index: int = -1
    """Source index in the grasp set (-1 when derived, e.g. re-expressed after a Rotate)."""
    target: np.ndarray | None = None
    """[D] finger PD targets that produce the grasp [rad] (the grasp set's ``finger_target``; default ``q``)."""

    def __post_init__(self) -> None:
        if self.target is None:
            self.target = np.array(self.q, dtype=np.float64, copy=True)

    @classmethod
    def from_set(cls, grasps, i: int) -> GraspPose:
        return cls(np.asarray(grasps.wrist_pos[i], dtype=np.float64), quat_normalize(grasps.wrist_quat[i]), np.asarray(grasps.finger_q[i], dtype=np.float64), int(i),
                   np.asarray(grasps.finger_target[i], dtype=np.float64))

    def wrist_in_world(self, obj_pos, obj_quat):
        """(wrist_pos [..., 3], wrist_quat [..., 4]) for object poses (broadcasts)."""
        return pose_mul(obj_pos, obj_quat, self.pos, self.quat)


def _axis_angle_matrices(axes, angles) -> np.ndarray:
    """Rotation matrices [..., D, 3, 3] about unit axes [D, 3] by angles [..., D] (Rodrigues)."""
    k = np.zeros(axes.shape[:1] + (3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -axes[:, 2], axes[:, 1], -axes[:, 0]
    k[:, 1, 0], k[:, 2, 0], k[:, 2, 1] = axes[:, 2], -axes[:, 1], axes[:, 0]
    k2 = k @ k
    s = np.sin(angles)[..., None, None]
    c = np.cos(angles)[..., None, None]
    return np.eye(3) + s * k + (1.0 - c) * k2


class HandGeometry:
    """Per-hand data for fast batched kinematics: the body tree, colliders as spheres, fingertips, keypoints.

    :meth:`bodies` evaluates the same forward kinematics as
    :func:`hot_warp.assets.hand_spec.forward_kinematics` with rotation matrices (several times faster for
    the few-hundred-frame batches of a clip).
    """

    def __init__(self, spec: HandSpec):
        self.spec = spec
        self.body_index = {b.name: i for i, b in enumerate(spec.bodies)}
        self.parent = [self.body_index[b.parent] if b.parent is not None else -1 for b in spec.bodies]
        self.origin_pos = np.array([b.origin_pos for b in spec.bodies], dtype=np.float64)
        self.origin_rot = quat_to_matrix(np.array([b.origin_quat for b in spec.bodies], dtype=np.float64))
        self.dof_axes = np.array([d.axis for d in spec.finger_dofs], dtype=np.float64).reshape(-1, 3)
        self.dof_axes /= np.maximum(np.linalg.norm(self.dof_axes, axis=1, keepdims=True), 1e-12)
        slices, k = [], 0
        for b in spec.bodies:
            n = len(b.dofs) if b.parent is not None else 0
            slices.append(range(k, k + n))
            k += n
        self.dof_slices = slices
        self.kp_body = np.array([self.body_index[kp.body] for kp in spec.keypoints])
        self.kp_offset = np.array([kp.offset for kp in spec.keypoints], dtype=np.float64)
        # colliders as spheres: along each capsule (spacing <= radius), a grid in each box's mid-plane
        sb, sp, sr = [], [], []
        for i, b in enumerate(spec.bodies):
            for c in b.capsules:
                p0, p1 = np.asarray(c.p0, dtype=np.float64), np.asarray(c.p1, dtype=np.float64)
                n = max(2, int(math.ceil(np.linalg.norm(p1 - p0) / max(c.radius, 1e-6))) + 1)
                for t in np.linspace(0.0, 1.0, n):
                    sb.append(i)
                    sp.append(p0 + t * (p1 - p0))
                    sr.append(c.radius)
            for x in b.boxes:
                h = np.asarray(x.half_extents, dtype=np.float64)
                r = float(h.min())
                thin = int(np.argmin(h))
                axes = [j for j in range(3) if j != thin]
                rot = quat_to_matrix(np.asarray(x.quat, dtype=np.float64))
                grids = [np.linspace(-max(h[j] - r, 0.0), max(h[j] - r, 0.0), max(2, int(math.ceil(2 * (h[j] - r) / r)) + 1)) for j in axes]
                for u in grids[0]:
                    for v in grids[1]:
                        local = np.zeros(3)
                        local[axes[0]], local[axes[1]] = u, v
                        sb.append(i)
                        sp.append(np.asarray(x.center, dtype=np.float64) + rot @ local)
                        sr.append(r)
        self.sph_body = np.array(sb, dtype=np.int64)
        self.sph_local = np.array(sp, dtype=np.float64).reshape(-1, 3)
        self.sph_r = np.array(sr, dtype=np.float64)
        self.fingertips = list(spec.fingertips)
        self.tip_body = np.array([self.body_index[t] for t in self.fingertips], dtype=np.int64)
        # each fingertip: points along its body's first capsule (+ radius), else its distal keypoint
        tip_pts, tip_r = [], []
        for t in self.fingertips:
            b = spec.body(t)
            if b.capsules:
                c = b.capsules[0]
                p0, p1 = np.asarray(c.p0, dtype=np.float64), np.asarray(c.p1, dtype=np.float64)
                tip_pts.append([p0 + s * (p1 - p0) for s in np.linspace(0.0, 1.0, 4)])
                tip_r.append(c.radius)
            else:
                offs = [kp.offset for kp in spec.keypoints if kp.body == t] or [(0.0, 0.0, 0.0)]
                far = np.asarray(max(offs, key=lambda o: float(np.linalg.norm(o))), dtype=np.float64)
                tip_pts.append([far] * 4)
                tip_r.append(0.0)
        self.tip_local = np.array(tip_pts, dtype=np.float64)
        """[F, 4, 3] sample points on each fingertip collider's axis (body frame)."""
        self.tip_r = np.array(tip_r, dtype=np.float64)
        names = [kp.name for kp in spec.keypoints]
        mapped = (spec.mano_keypoint_map or {}).get("index1", "index1")
        self.index1 = names.index(mapped) if mapped in names else min(1, len(names) - 1)
        """Keypoint index of the first index-finger joint (the Grasp cone axis)."""
        self.keypoint_names = names
        self.q_lower = np.array([d.lower for d in spec.finger_dofs])
        self.q_upper = np.array([d.upper for d in spec.finger_dofs])

    def bodies(self, wrist_pos, wrist_quat, finger_q):
        """World body poses: (pos [..., B, 3], rot [..., B, 3, 3]), bodies in spec order."""
        wrist_pos = np.asarray(wrist_pos, dtype=np.float64)
        finger_q = np.asarray(finger_q, dtype=np.float64)
        batch = np.broadcast_shapes(wrist_pos.shape[:-1], np.shape(wrist_quat)[:-1], finger_q.shape[:-1])
        dof_r = _axis_angle_matrices(self.dof_axes, np.broadcast_to(finger_q, batch + finger_q.shape[-1:]))
        nb = len(self.parent)
        pos = np.empty(batch + (nb, 3))
        rot = np.empty(batch + (nb, 3, 3))
        pos[..., 0, :] = wrist_pos
        rot[..., 0, :, :] = quat_to_matrix(wrist_quat)
        for i in range(1, nb):
            p = self.parent[i]
            pos[..., i, :] = pos[..., p, :] + rot[..., p, :, :] @ self.origin_pos[i]
            r = rot[..., p, :, :] @ self.origin_rot[i]
            for k in self.dof_slices[i]:
                r = r @ dof_r[..., k, :, :]
            rot[..., i, :, :] = r
        return pos, rot

    def keypoints(self, body_pos, body_rot) -> np.ndarray:
        """Keypoints [..., K, 3] from body poses."""
        return body_pos[..., self.kp_body, :] + np.einsum("...kij,kj->...ki", body_rot[..., self.kp_body, :, :], self.kp_offset)

    def keypoints_of(self, wrist_pos, wrist_quat, finger_q) -> np.ndarray:
        """Keypoints [..., K, 3] of hand states."""
        return self.keypoints(*self.bodies(wrist_pos, wrist_quat, finger_q))

    def _to_object(self, points, obj_pos, obj_quat):
        """World points [T, ..., 3] -> object frame for object poses [T, 3], [T, 4]."""
        r = quat_to_matrix(obj_quat)
        rel = points - np.asarray(obj_pos, dtype=np.float64).reshape((-1,) + (1,) * (points.ndim - 2) + (3,))
        return np.einsum("tji,t...j->t...i", r.reshape(-1, 3, 3), rel)

    def tip_distances(self, body_pos, body_rot, obj: ObjectModel, obj_pos, obj_quat) -> np.ndarray:
        """[T, F] signed distance [m] from each fingertip collider's surface to the object's (negative = inside)."""
        pts = body_pos[:, self.tip_body, None, :] + np.einsum("tfij,fsj->tfsi", body_rot[:, self.tip_body], self.tip_local)
        return obj.signed_distance(self._to_object(pts, obj_pos, obj_quat)).min(axis=-1) - self.tip_r

    def contacts(self, body_pos, body_rot, obj: ObjectModel, obj_pos, obj_quat, threshold: float) -> np.ndarray:
        """[T, F] bool: fingertip collider surface within ``threshold`` [m] of the object surface."""
        return self.tip_distances(body_pos, body_rot, obj, obj_pos, obj_quat) < threshold

    def clearance(self, body_pos, body_rot, obj: ObjectModel, obj_pos, obj_quat) -> np.ndarray:
        """[T] smallest hand-collider-to-object distance [m]; negative = the deepest penetration."""
        pts = body_pos[:, self.sph_body, :] + np.einsum("tsij,sj->tsi", body_rot[:, self.sph_body], self.sph_local)
        return (obj.signed_distance(self._to_object(pts, obj_pos, obj_quat)) - self.sph_r).min(axis=-1)


_GEOMETRY_CACHE: dict[int, HandGeometry] = {}


def hand_geometry(spec: HandSpec) -> HandGeometry:
    """The (cached) :class:`HandGeometry` of a spec."""
    g = _GEOMETRY_CACHE.get(id(spec))
    if g is None or g.spec is not spec:
        g = HandGeometry(spec)
        _GEOMETRY_CACHE[id(spec)] = g
    return g


# ==========================================================================================================
# shared building blocks
# ==========================================================================================================
def finish_clip(spec, obj, cfg, skill, wrist_pos, wrist_quat, finger_q, obj_pos, obj_quat, meta=None, start_grasp=None, end_grasp=None, finger_target=None) -> dict:
    """Assemble a clip dict: adds keypoints and contact labels, casts to float32, normalises quaternions.

    ``start_grasp``/``end_grasp`` are the :class:`GraspPose` held at the first/last frame (``None`` when the
    hand does not hold the object there); :mod:`.compose` carries them across segments. ``finger_q`` is where
    the fingers are (keypoints and contact labels come from it); ``finger_target`` [T, D] the PD targets that
    produce it (the grasps' ``target`` where the hand holds the object; default ``finger_q``).
    """
    hg = hand_geometry(spec)
    wrist_pos = np.asarray(wrist_pos, dtype=np.float64)
    wrist_quat = quat_normalize(wrist_quat)
    obj_quat = quat_normalize(obj_quat)
    obj_pos = np.asarray(obj_pos, dtype=np.float64)
    finger_q = np.asarray(finger_q, dtype=np.float64)
    finger_target = finger_q if finger_target is None else np.asarray(finger_target, dtype=np.float64)
    if finger_target.shape != finger_q.shape:
        raise ValueError(f"finish_clip: finger_target has shape {finger_target.shape}, finger_q {finger_q.shape}")
    bp, br = hg.bodies(wrist_pos, wrist_quat, finger_q)
    kp = hg.keypoints(bp, br)
    contact = hg.contacts(bp, br, obj, obj_pos, obj_quat, cfg.contact_threshold)
    meta = dict(meta or {})
    meta.setdefault("composition", skill)
    return {
        "wrist_pos": wrist_pos.astype(np.float32),
        "wrist_quat": wrist_quat.astype(np.float32),
        "finger_q": finger_q.astype(np.float32),
        "finger_target": finger_target.astype(np.float32),
        "hand_keypoints": kp.astype(np.float32),
        "obj_pos": obj_pos.astype(np.float32),
        "obj_quat": obj_quat.astype(np.float32),
        "contact": contact,
        "skill": skill,
        "meta": meta,
        "start_grasp": start_grasp,
        "end_grasp": end_grasp,
    }


def reverse_clip(clip: dict, skill: str) -> dict:
    """The clip time-reversed (every per-frame array flipped along T), renamed ``skill``."""
    out = {k: np.ascontiguousarray(v[::-1]) for k, v in clip.items() if isinstance(v, np.ndarray)}
    meta = dict(clip["meta"])
    meta["composition"] = skill
    meta["reversed_from"] = clip["skill"]
    out.update(skill=skill, meta=meta, end_grasp=clip.get("start_grasp"), start_grasp=clip.get("end_grasp"))
    return out


def _n_frames(rng, cfg) -> int:
    lo, hi = cfg.frames
    return int(rng.integers(lo, hi + 1))


def _ground_ok(kp, cfg) -> bool:
    return bool(np.min(kp[..., 2]) >= cfg.ground_margin)


def sample_grasp(rng, grasps, eligible=None) -> GraspPose:
    """A uniformly chosen grasp (from ``eligible`` indices when given)."""
    idx = np.arange(len(grasps)) if eligible is None else np.asarray(eligible)
    if idx.size == 0:
        raise SkillRejected("no eligible grasps")
    return GraspPose.from_set(grasps, int(idx[rng.integers(idx.size)]))


def _place_rest_pose(rng, rest_poses, k: int, cfg):
    """Rest pose ``k`` at a random yaw and xy on the table. Returns (pos, quat)."""
    yaw = rng.uniform(-math.pi, math.pi)
    q = quat_mul(yaw_quat(yaw), np.asarray(rest_poses.quat[k], dtype=np.float64))
    xy = rng.uniform(cfg.table_low, cfg.table_high)
    pos = quat_rotate(yaw_quat(yaw), np.asarray(rest_poses.pos[k], dtype=np.float64))
    pos[:2] += xy
    return pos, q


def sample_ground_pose(rng, rest_poses, cfg):
    """A rest pose (frequency-weighted) at a random yaw and xy on the table. Returns (pos, quat, k)."""
    k = int(rng.choice(len(rest_poses.frequency), p=rest_poses.frequency / rest_poses.frequency.sum()))
    return (*_place_rest_pose(rng, rest_poses, k, cfg), k)


_FEASIBLE_CACHE: dict = {}


def ground_heights(spec, grasps, rest_poses) -> np.ndarray:
    """[G, R] height [m] of the lowest hand keypoint of grasp g with the object in rest pose r (the same at every yaw
    and table position). Cached per (grasps, rest poses)."""
    key = (id(grasps), id(rest_poses), len(grasps), len(rest_poses.frequency))
    hit = _FEASIBLE_CACHE.get(key)
    if hit is not None and hit[0] is grasps and hit[1] is rest_poses:
        return hit[2]
    hg = hand_geometry(spec)
    kp = hg.keypoints_of(np.asarray(grasps.wrist_pos, dtype=np.float64), quat_normalize(grasps.wrist_quat), np.asarray(grasps.finger_q, dtype=np.float64))
    heights = np.stack([transform_points(np.asarray(rest_poses.pos[r], dtype=np.float64), np.asarray(rest_poses.quat[r], dtype=np.float64), kp)[..., 2].min(axis=-1)
                        for r in range(len(rest_poses.frequency))], axis=1)
    _FEASIBLE_CACHE.clear()  # one (grasps, rest poses) pair per process in practice
    _FEASIBLE_CACHE[key] = (grasps, rest_poses, heights)
    return heights


def ground_feasible(spec, grasps, rest_poses, cfg) -> np.ndarray:
    """[G, R] bool: grasp g on rest pose r keeps every hand keypoint at least ``cfg.ground_margin`` above z = 0.

    Exact for every yaw and table position of the rest pose (neither changes a height), so Grasp samples only
    pairs that can pass its ground test instead of rejecting blind: for big hands most pairs fail (Allegro on
    the bottle: 2 of 27 grasps fit any rest pose, ~1% of blind draws pass).
    """
    return ground_heights(spec, grasps, rest_poses) >= cfg.ground_margin


def ground_misfit(spec, grasps, rest_poses, cfg) -> str:
    """Why no grasp fits any rest pose (:func:`ground_feasible`), in one clause: the best pair's lowest hand keypoint
    per rest pose, and what makes grasps that fit."""
    h = ground_heights(spec, grasps, rest_poses)
    best = ", ".join(f"{100 * h[:, r].max():.1f} cm in rest pose {r}" for r in range(h.shape[1]))
    return (f"none of the {len(grasps)} grasps keeps every hand keypoint {100 * cfg.ground_margin:g} cm above the table in any of "
            f"the {h.shape[1]} rest poses (at best the lowest keypoint is at {best}): the grasps hold the object where it "
            f"touches the table; synthesise grasps reachable from above (hop grasps --ground-rest-pose K)")


def sample_feasible_grasp_and_pose(rng, spec, grasps, rest_poses, cfg, grasp: GraspPose | None = None):
    """A grasp and a ground pose (rest pose frequency-weighted among those that fit, random yaw and table xy) for
    which the grasp keeps the hand above the ground. Returns (GraspPose, pos, quat, k).

    Raises:
        SkillRejected: no rest pose fits any grasp (or ``grasp``).
    """
    feasible = ground_feasible(spec, grasps, rest_poses, cfg)
    if grasp is not None:
        if grasp.index < 0:  # a derived pose: no row in the table, fall back to blind sampling
            op, oq, k, _, _ = sample_valid_ground_pose(rng, spec, grasp, rest_poses, cfg)
            return grasp, op, oq, k
        fits = feasible[grasp.index][None]
    else:
        fits = feasible
    freq = np.asarray(rest_poses.frequency, dtype=np.float64) * fits.any(axis=0)
    if freq.sum() <= 0.0:
        if grasp is None:
            raise SkillRejected(ground_misfit(spec, grasps, rest_poses, cfg))
        raise SkillRejected(f"no rest pose keeps the hand above the ground for grasp {grasp.index}")
    k = int(rng.choice(freq.size, p=freq / freq.sum()))
    if grasp is None:
        grasp = GraspPose.from_set(grasps, int(rng.choice(np.flatnonzero(feasible[:, k]))))
    return (grasp, *_place_rest_pose(rng, rest_poses, k, cfg), k)


def sample_air_pose(rng, cfg):
    """A uniform position in the operational space box and a uniform orientation. Returns (pos, quat)."""
    return rng.uniform(cfg.workspace_low, cfg.workspace_high), random_quat(rng)


def sample_valid_ground_pose(rng, spec, g: GraspPose, rest_poses, cfg, tries: int | None = None):
    """A ground pose for which grasp ``g`` keeps every hand keypoint above ``cfg.ground_margin``.

    Returns:
        (obj_pos [3], obj_quat [4], rest pose index, wrist_pos [3], wrist_quat [4]).

    Raises:
        SkillRejected: none found.
    """
    hg = hand_geometry(spec)
    for _ in range(tries or cfg.max_tries):
        op, oq, k = sample_ground_pose(rng, rest_poses, cfg)
        wp, wq = g.wrist_in_world(op, oq)
        if _ground_ok(hg.keypoints_of(wp, wq, g.q), cfg):
            return op, oq, k, wp, wq
    raise SkillRejected(f"grasp {g.index}: no rest pose keeps the hand above the ground")


def rotation_eligible(grasps, obj: ObjectModel, cfg) -> np.ndarray:
    """Indices of grasps whose contact points lie in the object's rotation region (Rotate's g¹ candidates)."""
    cp = np.asarray(grasps.contact_points, dtype=np.float64)
    if cp.ndim != 3 or cp.shape[1] == 0:
        return np.arange(len(grasps))
    inside = in_region(cp.reshape(-1, 3), obj.rotation_region, cfg.region_margin, obj.rotation_axis[1]).reshape(cp.shape[:2])
    return np.flatnonzero(inside.mean(axis=1) >= cfg.rotate_region_fraction - 1e-9)


def _axis_rotation(obj: ObjectModel, angle: float):
    """Pose (in the object frame) of a rotation by ``angle`` about the object's rotation axis."""
    o, d = obj.rotation_axis
    q = quat_from_rotvec(d * angle)
    return o - quat_rotate(q, o), q


# ==========================================================================================================
# the meta-skills
# ==========================================================================================================
def free_move(rng, spec, grasps, rest_poses, obj, cfg, *, start=None, end=None, obj_pose=None) -> dict:
    """Free Move: the hand travels between two random poses without touching the object.

    Wrist start/end positions are uniform in the operational space box, orientations uniform on SO(3);
    finger angles are uniform within ``freemove_finger_scale`` of each joint's range. Position and fingers
    follow a minimum-jerk interpolation, orientation SLERP with the same easing, over ``cfg.frames`` frames.
    The object rests on the ground at a random rest pose (static). Clips where a hand collider comes
    within ``freemove_clearance`` of the object (or closer than a fixed end state already is), a fingertip
    is labelled in contact, or a keypoint goes below ``ground_margin`` are resampled.

    Args:
        start: optional fixed start hand state (wrist_pos [3], wrist_quat [4], finger_q [D]).
        end: optional fixed end hand state.
        obj_pose: optional fixed (obj_pos [3], obj_quat [4]).
    """
    hg = hand_geometry(spec)
    mid, half = 0.5 * (hg.q_lower + hg.q_upper), 0.5 * (hg.q_upper - hg.q_lower) * cfg.freemove_finger_scale

    def random_state():
        return rng.uniform(cfg.workspace_low, cfg.workspace_high), random_quat(rng), rng.uniform(mid - half, mid + half)

    for _ in range(cfg.max_tries):
        if obj_pose is None:
            op, oq, k = sample_ground_pose(rng, rest_poses, cfg)
        else:
            (op, oq), k = obj_pose, -1
        s0 = start if start is not None else random_state()
        s1 = end if end is not None else random_state()
        n = _n_frames(rng, cfg)
        e = min_jerk(np.linspace(0.0, 1.0, n))
        wp = s0[0] + (np.asarray(s1[0]) - s0[0]) * e[:, None]
        wq = slerp(s0[1], s1[1], e)
        fq = s0[2] + (np.asarray(s1[2]) - s0[2]) * e[:, None]
        bp, br = hg.bodies(wp, wq, fq)
        clip = None
        if _ground_ok(hg.keypoints(bp, br), cfg):
            clear = hg.clearance(bp, br, obj, np.broadcast_to(op, (n, 3)), np.broadcast_to(oq, (n, 4)))
            # fixed end states (chained from a Place or into a Grasp) may start closer than the clearance
            need = min([cfg.freemove_clearance] + ([clear[0]] if start is not None else []) + ([clear[-1]] if end is not None else []))
            if clear.min() >= need - 1e-9:
                clip = finish_clip(spec, obj, cfg, "freemove", wp, wq, fq, np.broadcast_to(op, (n, 3)), np.broadcast_to(oq, (n, 4)), {"grasps": [], "rest_pose": k})
        if clip is not None and not clip["contact"].any():
            return clip
        if start is not None and end is not None and obj_pose is not None:
            break
    raise SkillRejected("freemove: no collision-free motion found")


def check_grasp_timing(cfg) -> None:
    """Raise ValueError unless ``finger_settle_frames`` and each of ``squeeze_ramp_frames`` and
    ``place_squeeze_ramp_frames`` are >= 0 and together fit in ``hold_frames``."""
    settle = int(cfg.finger_settle_frames)
    for name in ("squeeze_ramp_frames", "place_squeeze_ramp_frames"):
        ramp = int(getattr(cfg, name))
        if settle < 0 or ramp < 0 or settle + ramp > cfg.hold_frames:
            raise ValueError(f"SkillConfig: finger_settle_frames ({settle}) and {name} ({ramp}) must be >= 0 "
                             f"and together fit in hold_frames ({cfg.hold_frames})")


def _grasp_schedule(cfg, n: int, wp_init, wp_end, g: GraspPose):
    """Wrist positions [n, 3], finger angles and finger PD targets [n, D] of a Grasp of n frames.

    The wrist moves (minimum jerk) over the first n - ``hold_frames`` frames and then stays. The fingers close
    (minimum jerk, 0 -> g.q) from ``finger_delay`` of the approach until ``finger_settle_frames`` after the wrist
    stops. The targets follow the fingers and take on the squeeze over the next ``squeeze_ramp_frames`` frames, or
    scale with the closing (``squeeze_ramp_frames`` = 0).
    """
    check_grasp_timing(cfg)
    settle, ramp = int(cfg.finger_settle_frames), int(cfg.squeeze_ramp_frames)
    n_app = max(2, n - cfg.hold_frames)
    t = np.arange(n, dtype=np.float64)
    ew = min_jerk(t / (n_app - 1))
    t0 = cfg.finger_delay * (n_app - 1)
    t1 = n_app - 1 + settle
    ef = min_jerk((t - t0) / max(1e-9, t1 - t0))
    wp = np.asarray(wp_init) + (np.asarray(wp_end) - np.asarray(wp_init)) * ew[:, None]
    return wp, g.q * ef[:, None], squeeze_targets(g, ef, t1, ramp)


def squeeze_targets(g: GraspPose, ef: np.ndarray, closed_frame: int, ramp: int) -> np.ndarray:
    """Finger PD targets [T, D] of fingers closing as ``ef`` [T] (0 -> 1, reached at ``closed_frame``) onto grasp g:
    ``ramp`` k > 0: the fingers' angles g.q·ef plus the squeeze (g.target - g.q) ramping in (minimum jerk) over the
    k frames after ``closed_frame``; k = 0: the squeezed targets scaled by the closing, g.target·ef."""
    if ramp == 0:
        return g.target * ef[:, None]
    es = min_jerk((np.arange(len(ef), dtype=np.float64) - closed_frame) / ramp)
    return g.q * ef[:, None] + (g.target - g.q) * es[:, None]


def _lift(rng, cfg, wp, fq, ft, op):
    """A Grasp's frames (wrist positions, finger angles and targets, object positions) with the lift of
    ``grasp_lift`` appended (hand and object rise together, the last frame's grasp held), and the height [m]."""
    lo, hi = cfg.grasp_lift
    if hi <= 0.0:
        return wp, fq, ft, op, 0.0
    if lo < 0.0 or hi < lo or cfg.grasp_lift_frames < 1 or cfg.grasp_lift_hold_frames < 0:
        raise ValueError(f"SkillConfig: grasp_lift {cfg.grasp_lift} must be 0 <= low <= high, grasp_lift_frames "
                         f"({cfg.grasp_lift_frames}) >= 1 and grasp_lift_hold_frames ({cfg.grasp_lift_hold_frames}) >= 0")
    h = float(rng.uniform(lo, hi))
    m = cfg.grasp_lift_frames
    rise = np.concatenate([h * min_jerk(np.arange(1, m + 1) / m), np.full(cfg.grasp_lift_hold_frames, h)])
    up = np.zeros((len(rise), 3))
    up[:, 2] = rise

    def extend(x, last):
        return np.concatenate([x, np.broadcast_to(last, (len(rise),) + last.shape)])

    return (np.concatenate([wp, wp[-1] + up]), extend(fq, fq[-1]), extend(ft, ft[-1]),
            np.concatenate([op, op[-1] + up]), h)


def grasp(rng, spec, grasps, rest_poses, obj, cfg, *, grasp=None, obj_pose=None) -> dict:
    """Grasp: approach and close on an object resting on the ground (the object is static).

    A rest pose h (frequency-weighted among the rest poses that fit some grasp, random yaw and table
    position, or ``obj_pose``) and a grasp g (uniform among those that fit h, or ``grasp``) give g_end = h ∘ g,
    where "fit" means no hand keypoint of g_end below ``ground_margin`` (:func:`ground_feasible`). The start wrist position is g_end's plus d · u, with u uniform in the cone of
    half-angle ``approach_cone`` around v (object centre -> first index joint) and d uniform in
    ``approach_distance``; the start fingers are zero and the orientation equals g_end's. The wrist follows a
    minimum-jerk path; the fingers close (minimum-jerk, 0 -> g) after ``finger_delay`` of the approach; the
    final pose is held ``hold_frames`` frames (the finger timing: :func:`_grasp_schedule`). Then hand and object rise
    together by a height uniform in ``grasp_lift`` over ``grasp_lift_frames`` (minimum jerk) and stay there
    ``grasp_lift_hold_frames`` (no lift when ``grasp_lift`` is (0, 0)).
    """
    hg = hand_geometry(spec)
    for _ in range(cfg.max_tries):
        if obj_pose is None:
            g, op, oq, k = sample_feasible_grasp_and_pose(rng, spec, grasps, rest_poses, cfg, grasp)
        else:
            g = grasp if grasp is not None else sample_grasp(rng, grasps)
            (op, oq), k = obj_pose, -1
        wp_end, wq_end = g.wrist_in_world(op, oq)
        kp_end = hg.keypoints_of(wp_end, wq_end, g.q)
        if not _ground_ok(kp_end, cfg):
            continue
        v = kp_end[hg.index1] - (np.asarray(op) + quat_rotate(oq, obj.center))
        if np.linalg.norm(v) < 1e-6:
            continue
        u = sample_cone(rng, v, cfg.approach_cone)
        wp_init = wp_end + rng.uniform(*cfg.approach_distance) * u
        n = _n_frames(rng, cfg)
        wp, fq, ft = _grasp_schedule(cfg, n, wp_init, wp_end, g)
        wq = np.broadcast_to(wq_end, (n, 4))
        kp = hg.keypoints_of(wp, wq, fq)
        if not _ground_ok(kp, cfg):
            continue
        meta = {"grasps": [g.index], "rest_pose": k}
        op = np.broadcast_to(op, (n, 3))
        wp, fq, ft, op, lift = _lift(rng, cfg, wp, fq, ft, op)
        if lift > 0.0:
            meta["lift"] = lift
        n = len(wp)
        return finish_clip(spec, obj, cfg, "grasp", wp, np.broadcast_to(wq_end, (n, 4)), fq, op, np.broadcast_to(oq, (n, 4)), meta, end_grasp=g, finger_target=ft)
    raise SkillRejected("grasp: every sampled grasp put the hand below the ground")


_grasp_skill = grasp


def place(rng, spec, grasps, rest_poses, obj, cfg, *, grasp=None, obj_pose=None) -> dict:
    """Place: a Grasp clip time-reversed (the held object is set down on the ground and released); the Grasp is built
    with ``place_squeeze_ramp_frames``, so the squeeze comes off before the fingers open."""
    cfg = dataclasses.replace(cfg, squeeze_ramp_frames=cfg.place_squeeze_ramp_frames)
    clip = _grasp_skill(rng, spec, grasps, rest_poses, obj, cfg, grasp=grasp, obj_pose=obj_pose)
    return reverse_clip(clip, "place")


def _random_turn(rng, q, max_angle: float) -> np.ndarray:
    """``q`` rotated about a uniform axis by an angle uniform in [0, max_angle]."""
    return quat_mul(quat_from_rotvec(random_unit_vector(rng) * rng.uniform(0.0, max_angle)), q)


def move(rng, spec, grasps, rest_poses, obj, cfg, *, grasp=None, start_pose=None, end_pose=None, start_on_ground=None, end_on_ground=None) -> dict:
    """Move: the object travels between two poses while the hand holds it with a fixed grasp.

    Object start/end positions are uniform in the operational space box; the start orientation is uniform
    and the end orientation is the start rotated about a uniform axis by up to ``move_max_angle``. With
    probabilities ``move_chain_prob`` the start (end) is instead a rest pose on the ground valid for the
    grasp, i.e. a Grasp's last frame (a Place's first frame). Position: minimum-jerk lerp, plus a vertical
    bump of ``move_lift`` · 4e(1 - e) when an end is on the ground; orientation: SLERP with the same easing
    e. The wrist is the object pose composed with the grasp's relative pose at every frame, so the
    hand-object relative pose is constant. Clips where a keypoint or the object goes below the ground are
    resampled.

    Args:
        grasp: fixed :class:`GraspPose` (default: uniform over the set).
        start_pose / end_pose: fixed (obj_pos [3], obj_quat [4]).
        start_on_ground / end_on_ground: whether the fixed poses rest on the ground (adds the lift).
    """
    hg = hand_geometry(spec)
    for _ in range(cfg.max_tries):
        g = grasp if grasp is not None else sample_grasp(rng, grasps)
        on0, on1 = bool(start_on_ground), bool(end_on_ground)
        mode = "given"
        if start_pose is None and end_pose is None:
            r = rng.random()
            mode = "from_ground" if r < cfg.move_chain_prob[0] else "to_ground" if r < sum(cfg.move_chain_prob) else "air"
        try:
            p0 = q0 = p1 = q1 = None
            if start_pose is not None:
                p0, q0 = start_pose
            elif mode == "from_ground":
                p0, q0, _, _, _ = sample_valid_ground_pose(rng, spec, g, rest_poses, cfg, tries=10)
                on0 = True
            if end_pose is not None:
                p1, q1 = end_pose
            elif mode == "to_ground":
                p1, q1, _, _, _ = sample_valid_ground_pose(rng, spec, g, rest_poses, cfg, tries=10)
                on1 = True
        except SkillRejected:
            continue
        if p0 is None and p1 is None:
            p0, q0 = sample_air_pose(rng, cfg)
        if p1 is None:
            p1, q1 = rng.uniform(cfg.workspace_low, cfg.workspace_high), _random_turn(rng, q0, cfg.move_max_angle)
        elif p0 is None:
            p0, q0 = rng.uniform(cfg.workspace_low, cfg.workspace_high), _random_turn(rng, q1, cfg.move_max_angle)
        n = _n_frames(rng, cfg)
        e = min_jerk(np.linspace(0.0, 1.0, n))
        op = np.asarray(p0) + (np.asarray(p1) - np.asarray(p0)) * e[:, None]
        if on0 or on1:
            op[:, 2] += cfg.move_lift * 4.0 * e * (1.0 - e)
        oq = slerp(q0, q1, e)
        if np.any(obj.lowest_z(op, oq) < -cfg.object_ground_tolerance):
            if start_pose is not None and end_pose is not None:
                break
            continue
        wp, wq = g.wrist_in_world(op, oq)
        if not _ground_ok(hg.keypoints_of(wp, wq, np.broadcast_to(g.q, (n, len(g.q)))), cfg):
            if start_pose is not None and end_pose is not None:
                break
            continue
        return finish_clip(spec, obj, cfg, "move", wp, wq, np.broadcast_to(g.q, (n, len(g.q))), op, oq, {"grasps": [g.index], "move_mode": mode}, start_grasp=g, end_grasp=g,
                           finger_target=np.broadcast_to(g.target, (n, len(g.q))))
    raise SkillRejected("move: no path keeps the hand and the object above the ground")


def _sample_flight(rng, hg, grasps, obj, cfg, grasp=None, obj_pose=None, flight_time=None, speed_range=None, heights=None):
    """One Catch flight (float64), or None when this draw is rejected: see :func:`catch` for the sampling
    (``flight_time``, ``speed_range`` and ``heights`` (hand end, far end) replace ``catch_flight_time``,
    ``catch_speed`` and (``catch_height``, ``catch_start_height``))."""
    hand_height, far_height = heights or (cfg.catch_height, cfg.catch_start_height)
    gz = np.array([0.0, 0.0, -GRAVITY])
    g = grasp if grasp is not None else sample_grasp(rng, grasps)
    if obj_pose is None:
        p_t = np.array([*rng.uniform(cfg.workspace_low[:2], cfg.workspace_high[:2]), rng.uniform(*hand_height)])
        q_t = random_quat(rng)
    else:
        p_t, q_t = np.asarray(obj_pose[0], dtype=np.float64), quat_normalize(obj_pose[1])
    wp_end, wq_end = g.wrist_in_world(p_t, q_t)
    if not _ground_ok(hg.keypoints_of(wp_end, wq_end, g.q), cfg):
        return None
    n = int(round(rng.uniform(*(flight_time or cfg.catch_flight_time)) * cfg.fps)) + 1
    tau = (n - 1) / cfg.fps
    com_t = p_t + quat_rotate(q_t, obj.com)
    palm = hg.keypoints_of(wp_end, wq_end, np.zeros_like(g.q)).mean(axis=0)
    d = palm[:2] - com_t[:2]
    heading = math.atan2(d[1], d[0]) if np.linalg.norm(d) > 1e-6 else rng.uniform(-math.pi, math.pi)
    heading += rng.uniform(-cfg.catch_direction_jitter, cfg.catch_direction_jitter)
    speed = rng.uniform(*(speed_range or cfg.catch_speed))
    z0 = rng.uniform(*far_height)
    vz = (com_t[2] - z0 + 0.5 * gz[2] * tau * tau) / tau
    v_t = np.array([speed * math.cos(heading), speed * math.sin(heading), vz])
    omega = random_unit_vector(rng) * rng.uniform(*cfg.catch_spin)
    close = max(2, int(round(cfg.catch_close_fraction * n)))
    return {"g": g, "p_t": p_t, "q_t": q_t, "n": n, "tau": tau, "v_t": v_t, "omega": omega, "close": close}


FREE_ROTATION_STEP = 1.0 / 600.0
"""Largest integration step of :func:`free_rotation` [s]."""


def free_rotation(q, omega, inertia, s) -> np.ndarray:
    """Orientations [len(s), 4] at times ``s`` [s] (either sign) of a rigid body free of torque that has orientation
    ``q`` and world angular velocity ``omega`` at time 0: its angular momentum L = R I Rᵀ ω stays constant in the
    world, so ω = R I⁻¹ Rᵀ L turns with the body unless it lies on a principal axis (RK4 on the quaternion, steps of
    at most :data:`FREE_ROTATION_STEP`; with ``inertia`` None, or ω on a principal axis, a constant ω). Times of
    opposite sign are integrated with the same arithmetic (L and the step both negated), so a flight played backwards
    is the reverse of the flight played forwards exactly."""
    s = np.asarray(s, dtype=np.float64)
    q = quat_normalize(np.asarray(q, dtype=np.float64))
    omega = np.asarray(omega, dtype=np.float64)
    if inertia is None:
        return quat_mul(quat_from_rotvec(omega * s[:, None]), q)
    inertia = np.asarray(inertia, dtype=np.float64)
    inv = np.linalg.inv(inertia)
    r0 = quat_to_matrix(q)
    momentum = r0 @ inertia @ r0.T @ omega

    def rate(qc, lw):
        r = quat_to_matrix(qc)
        w = r @ inv @ r.T @ lw
        return 0.5 * quat_mul(np.array([w[0], w[1], w[2], 0.0]), qc)

    out = np.empty((len(s), 4))
    for sign in (1.0, -1.0):
        idx = np.flatnonzero(sign * s > 0.0)
        order = idx[np.argsort(np.abs(s[idx]), kind="stable")]
        lw, qc, tc = sign * momentum, q.copy(), 0.0  # integrate |t| forwards with L negated for t < 0
        for i in order:
            span = abs(s[i]) - tc
            k = max(1, int(math.ceil(span / FREE_ROTATION_STEP - 1e-9)))
            h = span / k
            for _ in range(k):
                k1 = rate(qc, lw)
                k2 = rate(qc + 0.5 * h * k1, lw)
                k3 = rate(qc + 0.5 * h * k2, lw)
                k4 = rate(qc + h * k3, lw)
                qc = quat_normalize(qc + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4))
            tc = abs(s[i])
            out[i] = qc
    out[s == 0.0] = q
    return out


def _ballistic(obj, p, q, v, omega, s):
    """Object poses [len(s)] at times s [s] after leaving pose (p, q) with COM velocity v and spin omega (free of
    torque: :func:`free_rotation` with the object's inertia)."""
    s = np.asarray(s, dtype=np.float64)
    com = p + quat_rotate(q, obj.com) + v * s[:, None] + 0.5 * np.array([0.0, 0.0, -GRAVITY]) * (s * s)[:, None]
    oq = free_rotation(q, omega, obj.inertia, s)
    return com - quat_rotate(oq, obj.com), oq


def catch(rng, spec, grasps, rest_poses, obj, cfg, *, grasp=None, obj_pose=None) -> dict:
    """Catch: the object flies on a parabola under gravity into the open hand, which closes at the end.

    The catch pose [T^o(T), R^o(T)] (position uniform in the workspace xy at a height in ``catch_height``,
    uniform orientation, or ``obj_pose``) composed with a grasp g gives g_end. The flight lasts τ
    (``catch_flight_time``); its centre of mass follows c(t) = c_T + v_T (t - τ) + ½ g (t - τ)² with
    g = (0, 0, -9.81) m/s², where the horizontal velocity points from the object towards the palm (turned
    by up to ``catch_direction_jitter``) with speed in ``catch_speed`` and the vertical velocity makes the
    flight start at a height in ``catch_start_height``. The object spins free of torque (:func:`free_rotation`), with
    an angular velocity at the catch of magnitude in ``catch_spin`` about a uniform axis. The hand stays at g_end's wrist pose throughout with zero
    finger angles, closing (minimum-jerk) over the last ``catch_close_fraction`` of the clip. Clips whose
    object path dips below the ground, or where the hand penetrates the object before the catch frame
    deeper than at the catch frame plus ``catch_collision_tolerance``, are rejected. After the catch frame the grasp
    holds the object still for ``catch_hold_frames``.
    """
    check_throw_config(cfg)
    hg = hand_geometry(spec)
    for _ in range(cfg.max_tries):
        f = _sample_flight(rng, hg, grasps, obj, cfg, grasp, obj_pose)
        if f is None:
            continue
        g, n, close = f["g"], f["n"], f["close"]
        t = np.arange(n) / cfg.fps - f["tau"]  # <= 0, zero at the catch
        op, oq = _ballistic(obj, f["p_t"], f["q_t"], f["v_t"], f["omega"], t)
        if np.any(obj.lowest_z(op, oq) < 0.0):
            continue
        ef = min_jerk(np.clip((np.arange(n) - (n - close)) / (close - 1), 0.0, 1.0))
        fq = g.q * ef[:, None]
        wp_end, wq_end = g.wrist_in_world(f["p_t"], f["q_t"])
        wp, wq = np.broadcast_to(wp_end, (n, 3)), np.broadcast_to(wq_end, (n, 4))
        bp, br = hg.bodies(wp, wq, fq)
        if not _ground_ok(hg.keypoints(bp, br), cfg):
            continue
        pen = -hg.clearance(bp, br, obj, op, oq)
        if np.any(pen[:-1] > max(pen[-1], 0.0) + cfg.catch_collision_tolerance):
            continue
        meta = {"grasps": [g.index], "flight_time": f["tau"], "catch_velocity": f["v_t"].tolist(), "spin": f["omega"].tolist()}
        h = max(0, int(cfg.catch_hold_frames))
        ef = np.concatenate([ef, np.ones(h)])
        fq = g.q * ef[:, None]
        op, oq = np.concatenate([op, np.broadcast_to(op[-1], (h, 3))]), np.concatenate([oq, np.broadcast_to(oq[-1], (h, 4))])
        wp, wq = np.broadcast_to(wp_end, (n + h, 3)), np.broadcast_to(wq_end, (n + h, 4))
        return finish_clip(spec, obj, cfg, "catch", wp, wq, fq, op, oq, meta, end_grasp=g,
                           finger_target=squeeze_targets(g, ef, n - 1, int(cfg.catch_squeeze_ramp_frames)))
    raise SkillRejected("catch: every sampled flight collided with the hand or the ground")


def check_throw_config(cfg) -> None:
    """Raise ValueError unless ``catch_squeeze_ramp_frames`` fits in ``catch_hold_frames``, ``throw_windup_frames``
    >= 0, ``throw_stop_frames`` >= 1 and the Throw's flight ranges are ordered and positive."""
    if not 0 <= cfg.catch_squeeze_ramp_frames <= cfg.catch_hold_frames:
        raise ValueError(f"SkillConfig: catch_squeeze_ramp_frames ({cfg.catch_squeeze_ramp_frames}) must be >= 0 and at most "
                         f"catch_hold_frames ({cfg.catch_hold_frames})")
    if cfg.throw_windup_frames < 0 or cfg.throw_stop_frames < 1:
        raise ValueError(f"SkillConfig: throw_windup_frames ({cfg.throw_windup_frames}) must be >= 0 and throw_stop_frames "
                         f"({cfg.throw_stop_frames}) >= 1")
    for name in ("throw_flight_time", "throw_speed"):
        lo, hi = getattr(cfg, name)
        if not 0.0 <= lo <= hi or (name == "throw_flight_time" and lo <= 0.0):
            raise ValueError(f"SkillConfig: {name} ({lo}, {hi}) must be an ordered range of positive values")


def throw(rng, spec, grasps, rest_poses, obj, cfg, *, grasp=None, obj_pose=None) -> dict:
    """Throw: a Catch's flight time-reversed, launched by a wind-up and released by a hand that follows it.

    With ``throw_windup_frames`` = 0 and ``throw_follow`` off this is the paper's Throw, the Catch clip
    time-reversed: the hand stays still while the object leaves it at the flight's speed, which no
    controller can reproduce (nothing accelerates the object). By default the clip is made physical:

    * wind-up (``throw_windup_frames`` W): hand and object, in the grasp, accelerate uniformly from rest at
      the start pose (the sampled catch pose, or ``obj_pose``) to the release, where the object has the
      reversed flight's velocity -v_T and spin -ω;
    * release: the object flies a Catch flight reversed, drawn with the Throw's own, shorter and slower ranges
      (``throw_flight_time``, ``throw_speed``); the fingers open (minimum-jerk) over the first
      ``catch_close_fraction`` of the flight as in the reversed Catch;
    * follow (``throw_follow``): until the fingers are open the hand keeps the grasp's pose relative to the
      flying object, then it decelerates uniformly to rest over ``throw_stop_frames`` frames.

    Rejected: object or hand keypoints below the ground, or, after the release, the hand penetrating the
    object deeper than at the release plus ``catch_collision_tolerance``.
    """
    if cfg.throw_windup_frames == 0 and not cfg.throw_follow:
        return reverse_clip(catch(rng, spec, grasps, rest_poses, obj, cfg, grasp=grasp, obj_pose=obj_pose), "throw")
    check_throw_config(cfg)
    hg = hand_geometry(spec)
    w = int(cfg.throw_windup_frames)
    t_w = w / cfg.fps
    for _ in range(cfg.max_tries):
        f = _sample_flight(rng, hg, grasps, obj, cfg, grasp, obj_pose, cfg.throw_flight_time, cfg.throw_speed,
                           (cfg.throw_release_height, cfg.throw_height))
        if f is None:
            continue
        g, n, close = f["g"], f["n"], f["close"]
        v0, w0 = -f["v_t"], -f["omega"]
        p_s, q_s = f["p_t"], f["q_t"]
        # wind-up: COM c(s) = c_rel + v0 (s + s²/2T_w) and spin angle ω0 (s + s²/2T_w) for s in [-T_w, 0]
        s = (np.arange(w + n) - w) / cfg.fps
        phi = np.where(s < 0.0, s + s * s / (2.0 * max(t_w, 1e-9)), s)
        q_rel = quat_mul(quat_from_rotvec(w0 * 0.5 * t_w), q_s)
        p_rel = p_s + quat_rotate(q_s, obj.com) + v0 * 0.5 * t_w - quat_rotate(q_rel, obj.com)
        op, oq = _ballistic(obj, p_rel, q_rel, v0, w0, np.maximum(s, 0.0))
        com_up = p_rel + quat_rotate(q_rel, obj.com) + v0 * phi[:, None]
        oq[:w] = quat_mul(quat_from_rotvec(w0 * phi[:w, None]), q_rel)
        op[:w] = com_up[:w] - quat_rotate(oq[:w], obj.com)
        if np.any(obj.lowest_z(op, oq) < 0.0):
            continue
        ef = np.ones(w + n)
        ef[w:] = min_jerk(np.clip((close - 1 - np.arange(n)) / (close - 1), 0.0, 1.0))
        fq = g.q * ef[:, None]
        wp, wq = g.wrist_in_world(op, oq)
        k_open = w + close - 1  # first frame with the fingers open
        if not cfg.throw_follow:
            wp[w:], wq[w:] = wp[w], wq[w]
        elif k_open + 1 < w + n:
            # uniform deceleration from the follow's last velocity to rest over throw_stop_frames
            t_d = max(1, int(cfg.throw_stop_frames)) / cfg.fps
            u = (wp[k_open] - wp[k_open - 1]) * cfg.fps
            om = quat_to_rotvec(quat_mul(wq[k_open], quat_conj(wq[k_open - 1]))) * cfg.fps
            tau = np.minimum(np.arange(1, w + n - k_open) / cfg.fps, t_d)
            e = tau - tau * tau / (2.0 * t_d)
            wp[k_open + 1:] = wp[k_open] + u * e[:, None]
            wq[k_open + 1:] = quat_mul(quat_from_rotvec(om * e[:, None]), wq[k_open])
        bp, br = hg.bodies(wp, wq, fq)
        if not _ground_ok(hg.keypoints(bp, br), cfg):
            continue
        pen = -hg.clearance(bp, br, obj, op, oq)
        if np.any(pen[w + 1:] > max(pen[w], 0.0) + cfg.catch_collision_tolerance):
            continue
        meta = {"grasps": [g.index], "flight_time": f["tau"], "release_velocity": v0.tolist(), "spin": w0.tolist(),
                "windup_frames": w, "release_frame": w, "follow": bool(cfg.throw_follow)}
        return finish_clip(spec, obj, cfg, "throw", wp, wq, fq, op, oq, meta, start_grasp=g, finger_target=g.target * ef[:, None])
    raise SkillRejected("throw: every sampled throw put the hand or the object below the ground or into the object")


def _repeat_keyframes(states: list, counts: list[int]):
    return [np.concatenate([np.repeat(np.asarray(s[j], dtype=np.float64)[None], c, axis=0) for s, c in zip(states, counts, strict=True)]) for j in range(len(states[0]))]


def rotate(rng, spec, grasps, rest_poses, obj, cfg, *, grasp=None, start_pose=None) -> dict:
    """Rotate (simplified, the paper's main-text version): in-hand rotation about the object's axis.

    A grasp g¹ whose contacts lie in the object's rotation region (``rotation_eligible``) at a random
    in-air object pose (or ``start_pose``) is the first keyframe; the wrist stays at that pose. Each next
    keyframe rotates the object about its declared axis by a random signed angle with magnitude in
    ``rotate_angle`` (k keyframes, k in ``rotate_keyframes``); the hand (wrist and fingers) keeps g¹'s
    configuration, so each keyframe's grasp is g¹ re-expressed in the rotated object frame. Keyframe i is
    replicated N_i = clamp(round(``rotate_frames_per_rad`` · |Δθ_i|), ``rotate_frames``) frames (the first
    for the lower bound): the clip is piecewise constant, as in the paper's Eq. (3). With ``rotate_ramp`` the object's
    angle instead moves linearly to θ_i over keyframe i's N_i frames (same frame count and keyframe angles).
    """
    hg = hand_geometry(spec)
    eligible = None if grasp is not None else rotation_eligible(grasps, obj, cfg)
    if eligible is not None and eligible.size == 0:
        raise SkillRejected("rotate: no grasp contacts the object's rotation region")
    for _ in range(cfg.max_tries):
        g = grasp if grasp is not None else sample_grasp(rng, grasps, eligible)
        p0, q0 = start_pose if start_pose is not None else sample_air_pose(rng, cfg)
        wp, wq = g.wrist_in_world(p0, q0)
        if not _ground_ok(hg.keypoints_of(wp, wq, g.q), cfg):
            continue
        k = int(rng.integers(cfg.rotate_keyframes[0], cfg.rotate_keyframes[1] + 1))
        thetas, counts = [0.0], [cfg.rotate_frames[0]]
        for _ in range(k - 1):
            dtheta = rng.uniform(*cfg.rotate_angle) * rng.choice([-1.0, 1.0])
            thetas.append(thetas[-1] + dtheta)
            counts.append(int(np.clip(round(cfg.rotate_frames_per_rad * abs(dtheta)), *cfg.rotate_frames)))
        if cfg.rotate_ramp:
            # per frame: keyframe i's N_i frames step from θ_{i-1} to θ_i (the first keyframe is held)
            frame_theta = np.concatenate([np.full(counts[0], thetas[0])] + [
                thetas[i - 1] + (thetas[i] - thetas[i - 1]) * np.arange(1, counts[i] + 1) / counts[i] for i in range(1, len(thetas))])
        else:
            frame_theta = np.repeat(thetas, counts)
        op, oq = (np.stack(x).astype(np.float64) for x in zip(*(pose_mul(p0, q0, *_axis_rotation(obj, th)) for th in frame_theta), strict=True))
        if np.any(obj.lowest_z(op, oq) < -cfg.object_ground_tolerance):
            if start_pose is not None:
                break
            continue
        n = len(op)
        rp, rq = pose_inv(*_axis_rotation(obj, thetas[-1]))
        end = GraspPose(*pose_mul(rp, rq, g.pos, g.quat), g.q.copy(), -1, g.target.copy())
        meta = {"grasps": [g.index], "angles": thetas, "keyframe_frames": counts}
        return finish_clip(spec, obj, cfg, "rotate", np.broadcast_to(wp, (n, 3)), np.broadcast_to(wq, (n, 4)), np.broadcast_to(g.q, (n, len(g.q))), op, oq, meta, start_grasp=g, end_grasp=end,
                           finger_target=np.broadcast_to(g.target, (n, len(g.q))))
    raise SkillRejected("rotate: no keyframe sequence keeps the object above the ground")


def _grasp_chain(grasps, first: GraspPose, first_feature: np.ndarray, k: int, features: np.ndarray, accept, max_distance: float = np.inf) -> list[GraspPose]:
    """Nearest-neighbour chain of up to k grasps starting at ``first``.

    Repeatedly takes the remaining grasp whose features are closest (mean point distance) to the current
    one, removing every examined grasp from the pool; grasps that ``accept`` rejects and exact duplicates
    (distance < 10 µm) are skipped; the chain ends when the nearest candidate is beyond ``max_distance``.
    """
    chain = [first]
    remaining = np.ones(len(grasps), dtype=bool)
    if first.index >= 0:
        remaining[first.index] = False
    cur = first_feature
    while len(chain) < k and remaining.any():
        cand = np.flatnonzero(remaining)
        d = np.linalg.norm(features[cand] - cur, axis=-1).mean(axis=-1)
        for j, dj in zip(cand[np.argsort(d, kind="stable")], np.sort(d, kind="stable"), strict=True):
            if dj > max_distance:
                return chain
            remaining[j] = False
            if dj < 1e-5:
                continue
            g = GraspPose.from_set(grasps, int(j))
            if accept(g):
                chain.append(g)
                cur = features[j]
                break
        else:
            break
    return chain


def _object_frame_features(spec, grasps) -> np.ndarray:
    """[G, K, 3] hand keypoints in the object frame (Regrasp's distance)."""
    return np.asarray(grasps.hand_keypoints, dtype=np.float64)


def _object_frame_feature(spec, g: GraspPose) -> np.ndarray:
    return hand_geometry(spec).keypoints_of(g.pos, g.quat, g.q)


def _wrist_frame_features(spec, grasps, obj: ObjectModel) -> np.ndarray:
    """[G, N + K, 3] object keypoints and hand keypoints in the wrist frame (General Rotate's distance)."""
    p, q = pose_inv(np.asarray(grasps.wrist_pos, dtype=np.float64), quat_normalize(grasps.wrist_quat))
    obj_kp = transform_points(p, q, obj.keypoints)
    hand_kp = transform_points(p, q, np.asarray(grasps.hand_keypoints, dtype=np.float64))
    return np.concatenate([obj_kp, hand_kp], axis=1)


def _wrist_frame_feature(spec, g: GraspPose, obj: ObjectModel) -> np.ndarray:
    p, q = pose_inv(g.pos, g.quat)
    hand_kp = hand_geometry(spec).keypoints_of(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]), g.q)
    return np.concatenate([transform_points(p, q, obj.keypoints), hand_kp], axis=0)


def general_rotate(rng, spec, grasps, rest_poses, obj, cfg, *, grasp=None, start_pose=None) -> dict:
    """General Rotate (appendix): a nearest-grasp chain g¹..gᵏ with every wrist aligned to g¹'s.

    g¹ (uniform, or ``grasp``) at a random in-air object pose (or ``start_pose``) fixes the wrist; each next
    grasp is the nearest remaining one (mean distance of object and hand keypoints in the wrist frame),
    removed from the pool. Keyframe i puts the object at wrist ∘ (gⁱ)⁻¹ with gⁱ's fingers; each keyframe is
    replicated ``chain_frames`` frames, k in ``chain_keyframes`` (fewer, at least 2, when no grasp is within
    ``chain_max_distance``). Grasps putting the object or the hand below the ground are skipped.
    """
    hg = hand_geometry(spec)
    feats = _wrist_frame_features(spec, grasps, obj)
    for _ in range(cfg.max_tries):
        g1 = grasp if grasp is not None else sample_grasp(rng, grasps)
        p0, q0 = start_pose if start_pose is not None else sample_air_pose(rng, cfg)
        wp, wq = g1.wrist_in_world(p0, q0)
        if not _ground_ok(hg.keypoints_of(wp, wq, g1.q), cfg) or obj.lowest_z(np.asarray(p0)[None], np.asarray(q0)[None])[0] < -cfg.object_ground_tolerance:
            if start_pose is not None and grasp is not None:
                break
            continue

        def accept(g, wp=wp, wq=wq):
            op, oq = pose_mul(wp, wq, *pose_inv(g.pos, g.quat))
            return obj.lowest_z(op[None], oq[None])[0] >= -cfg.object_ground_tolerance and _ground_ok(hg.keypoints_of(wp, wq, g.q), cfg)

        k = int(rng.integers(cfg.chain_keyframes[0], cfg.chain_keyframes[1] + 1))
        first = feats[g1.index] if g1.index >= 0 else _wrist_frame_feature(spec, g1, obj)
        chain = _grasp_chain(grasps, g1, first, k, feats, accept, cfg.chain_max_distance)
        if len(chain) < 2:
            continue
        obj_poses = [(np.asarray(p0, dtype=np.float64), quat_normalize(q0))] + [pose_mul(wp, wq, *pose_inv(g.pos, g.quat)) for g in chain[1:]]
        counts = [cfg.chain_frames] * len(chain)
        op, oq = _repeat_keyframes(obj_poses, counts)
        fq, ft = _repeat_keyframes([(g.q, g.target) for g in chain], counts)
        n = len(op)
        meta = {"grasps": [g.index for g in chain], "keyframe_frames": counts}
        return finish_clip(spec, obj, cfg, "general_rotate", np.broadcast_to(wp, (n, 3)), np.broadcast_to(wq, (n, 4)), fq, op, oq, meta, start_grasp=chain[0], end_grasp=chain[-1], finger_target=ft)
    raise SkillRejected("general_rotate: no grasp chain found")


def regrasp(rng, spec, grasps, rest_poses, obj, cfg, *, grasp=None, start_pose=None) -> dict:
    """Regrasp (appendix): a nearest-grasp chain g¹..gᵏ aligned to one fixed object pose.

    The object stays at a random in-air pose (or ``start_pose``); g¹ is uniform (or ``grasp``) and each
    next grasp the nearest remaining one (mean hand-keypoint distance in the object frame), removed from the
    pool. Keyframe i puts the wrist at object ∘ gⁱ with gⁱ's fingers, replicated ``chain_frames`` frames;
    k in ``chain_keyframes`` (fewer, at least 2, when no grasp is within ``regrasp_max_distance``). Grasps
    putting a hand keypoint below the ground are skipped.
    """
    hg = hand_geometry(spec)
    feats = _object_frame_features(spec, grasps)
    for _ in range(cfg.max_tries):
        g1 = grasp if grasp is not None else sample_grasp(rng, grasps)
        p0, q0 = start_pose if start_pose is not None else sample_air_pose(rng, cfg)

        def accept(g, p0=p0, q0=q0):
            wp, wq = g.wrist_in_world(p0, q0)
            return _ground_ok(hg.keypoints_of(wp, wq, g.q), cfg)

        if not accept(g1) or obj.lowest_z(np.asarray(p0)[None], np.asarray(q0)[None])[0] < -cfg.object_ground_tolerance:
            if start_pose is not None and grasp is not None:
                break
            continue
        k = int(rng.integers(cfg.chain_keyframes[0], cfg.chain_keyframes[1] + 1))
        first = feats[g1.index] if g1.index >= 0 else _object_frame_feature(spec, g1)
        chain = _grasp_chain(grasps, g1, first, k, feats, accept, cfg.regrasp_max_distance)
        if len(chain) < 2:
            continue
        counts = [cfg.chain_frames] * len(chain)
        wp, wq = _repeat_keyframes([g.wrist_in_world(p0, q0) for g in chain], counts)
        fq, ft = _repeat_keyframes([(g.q, g.target) for g in chain], counts)
        n = len(wp)
        meta = {"grasps": [g.index for g in chain], "keyframe_frames": counts}
        return finish_clip(spec, obj, cfg, "regrasp", wp, wq, fq, np.broadcast_to(p0, (n, 3)), np.broadcast_to(q0, (n, 4)), meta, start_grasp=chain[0], end_grasp=chain[-1], finger_target=ft)
    raise SkillRejected(f"regrasp: no grasp chain found in {cfg.max_tries} tries: the grasp set's median nearest-neighbour "
                        f"distance is {100 * _nearest_spacing(feats):.1f} cm, regrasp_max_distance {100 * cfg.regrasp_max_distance:g} cm "
                        "(a denser grasp set is needed)")


def _nearest_spacing(features: np.ndarray) -> float:
    """Median over grasps of the mean keypoint distance to the nearest other grasp [m] (inf for fewer than 2)."""
    if len(features) < 2:
        return float("inf")
    d = np.linalg.norm(features[:, None] - features[None], axis=-1).mean(axis=-1)
    np.fill_diagonal(d, np.inf)
    return float(np.median(d.min(axis=1)))


# ==========================================================================================================
# the skill records
# ==========================================================================================================
@dataclasses.dataclass(frozen=True)
class Skill:
    """One meta-skill: its generator, its place in a composition's grammar and how :mod:`.compose` chains it, the paper
    rule its episodes are scored by (:mod:`hot_warp.protocol`) and what its clips get in training
    (``hot_warp.config.skill_terms``)."""

    name: str
    generator: Callable[..., dict]
    """``(rng, spec, grasps, rest_poses, obj, cfg, **constraints) -> clip`` (module docstring)."""
    holds_in: bool
    """The clip starts with the hand holding the object."""
    holds_out: bool
    """The clip ends with the hand holding the object."""
    follows: tuple[str, ...] | None = None
    """Inside a composition, the skills it may come right after (``()``: first only; ``None``: any whose end fits
    ``holds_in``); it may always come first."""
    last: bool = False
    """Comes last in a composition (the object is left flying)."""
    pose_arg: str | None = None
    """The generator keyword that gets the object pose the previous segment ended in (``obj_pose``, ``start_pose``;
    None: the skill picks its own start, Catch)."""
    new_grasp: bool = False
    """In a composition it takes a newly sampled grasp, not the held one (Grasp, Catch)."""
    ends_on_ground: bool = False
    """In a composition it leaves the object on the ground (Grasp, Place)."""
    needs_ground: bool = False
    """In a composition it starts with the object on the ground: a carrier right before it ends on the ground, and
    after any other in-air segment an implicit carrier segment takes the object down first (Place)."""
    carrier: bool = False
    """Carries the held object from the previous pose (Move): the generator takes ``start_pose``, ``end_pose``,
    ``start_on_ground`` and ``end_on_ground``; the implicit segment before a ``needs_ground`` skill."""
    fills_gap: bool = False
    """Generated after the other segments, between its neighbours' hand states (``start``, ``end``, ``obj_pose``; Free Move)."""
    rotation_grasps: bool = False
    """Needs a grasp touching the object's rotation region: a composition with it samples its grasps from those (Rotate)."""
    paper_rule: str = "move"
    """The paper rule its episodes are scored by (``hot_warp.protocol.SKILLS``; Move's where the paper has none)."""
    lam_p: float | None = None
    """λ of the hand-keypoint reward term (None: ``RewardConfig.lam_p``)."""
    lam_r: float | None = None
    """λ of the finger-angle reward term (None: ``RewardConfig.lam_r``)."""
    perturb_prob: float | None = None
    """Probability that a reset is perturbed (None: ``PerturbConfig.prob``)."""
    wrist_perturb: bool = False
    """A perturbed reset also offsets the wrist (default of ``PerturbConfig.wrist_skills``)."""
    pushes: bool = False
    """The object is pushed while tracking (default of ``PerturbConfig.push_skills``)."""


SKILL_TABLE: dict[str, Skill] = {s.name: s for s in (
    Skill("freemove", free_move, holds_in=False, holds_out=False, follows=("place",), fills_gap=True),
    Skill("grasp", grasp, holds_in=False, holds_out=True, follows=("freemove",), pose_arg="obj_pose", new_grasp=True,
          ends_on_ground=True, paper_rule="grasp"),
    Skill("place", place, holds_in=True, holds_out=False, pose_arg="obj_pose", ends_on_ground=True, needs_ground=True,
          paper_rule="place"),
    Skill("move", move, holds_in=True, holds_out=True, pose_arg="start_pose", carrier=True, paper_rule="move", pushes=True),
    Skill("catch", catch, holds_in=False, holds_out=True, follows=(), new_grasp=True, paper_rule="catch"),
    Skill("throw", throw, holds_in=True, holds_out=False, last=True, pose_arg="obj_pose", paper_rule="throw"),
    Skill("rotate", rotate, holds_in=True, holds_out=True, pose_arg="start_pose", rotation_grasps=True, paper_rule="rotate"),
    Skill("general_rotate", general_rotate, holds_in=True, holds_out=True, pose_arg="start_pose"),
    Skill("regrasp", regrasp, holds_in=True, holds_out=True, pose_arg="start_pose", paper_rule="regrasp", lam_p=200.0,
          lam_r=200.0, perturb_prob=0.5, wrist_perturb=True),
)}
"""Skill name -> its record: the paper's eight meta-skills plus ``general_rotate`` (the appendix's variant). The one
table that :mod:`.compose`'s grammar, the tracker's per-skill reward weights and perturbations
(``hot_warp.config.skill_terms``) and the evaluation's paper rules read."""

SKILLS = {name: s.generator for name, s in SKILL_TABLE.items()}
"""Skill name -> generator (:data:`SKILL_TABLE`'s generators)."""

DEFAULT_SKILLS = ("grasp", "move", "place", "rotate", "catch", "throw", "regrasp", "freemove")
