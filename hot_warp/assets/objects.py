"""Procedural object library: hand-sized household objects built with trimesh, deterministically.

Every object is assembled from *parts*. A part is one closed (watertight, outward-facing) mesh with its own
density and its own convex collider pieces, built convex by construction (a ring of annular sectors for a
bowl or mug wall, a chain of tube segments for a handle or a torus, boxes and hulls for tool heads). Parts
only touch or overlap by a few millimetres, so the visual mesh is the concatenation of the part meshes
(watertight edge-wise, volume additive) and the mass properties are the sum of the parts' (overlaps below
~1 % of the volume).

Conventions: z-up, metres, kilograms, seconds, radians, quaternions xyzw. The object frame has its origin at
the centre of mass, with the object in a canonical pose (the axis of a bottle, mug, pencil or hammer handle
along +z; an airplane's fuselage along +x; flat objects lying in the xy plane). ``rest_orientation`` is the
rotation (object -> world) that puts the object in a stable pose on a table.

Usage::

    from hot_warp.assets.objects import OBJECT_NAMES, build_object
    asset = build_object("mug")
    asset.mass, asset.inertia, asset.keypoints.shape   # 0.33 kg, (3, 3), (32, 3)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import trimesh

from ..rotations import quat_from_axis_angle, quat_from_matrix, quat_to_matrix

N_KEYPOINTS = 32
"""Number of surface keypoints per object."""
KEYPOINT_SEED = 0
"""Seed of the surface sampling behind the farthest-point keypoints."""
MASS_RANGE = (0.02, 1.5)
"""Graspable mass range [kg] that every built-in object satisfies."""
MAX_HULL_VERTICES = 64
"""Upper bound on the vertex count of each convex collider piece (Newton's default hull limit)."""

_INTERNAL_TOL = 1.0e-4  # [m] a sample closer than this to the inside of another part is not on the surface


@dataclass
class ObjectAsset:
    """A rigid object ready to be written as USD.

    All geometry is in the object frame (origin at the centre of mass), in metres.

    Attributes:
        name: Asset name (a valid USD prim name).
        visual: Watertight visual mesh (closed parts, concatenated without merging vertices).
        colliders: Convex collider pieces, each a convex ``trimesh.Trimesh`` with at most
            :data:`MAX_HULL_VERTICES` vertices.
        density: Effective density [kg/m^3] = mass / visual volume (parts may differ in density).
        mass: Total mass [kg].
        com: Centre of mass (3,) [m] in the object frame (zero up to round-off for built-in objects).
        inertia: Inertia tensor (3, 3) [kg m^2] about the centre of mass, object-frame axes.
        keypoints: Surface keypoints (N, 3) [m], farthest-point sampled on the visual surface.
        friction: Coulomb friction coefficient (static = dynamic).
        restitution: Coefficient of restitution.
        rotation_axis: Unit vector (3,), object frame: the axis a hand spins the object about.
        rotation_region: Where a hand grasps to spin it: ``{"type": "cylinder", "center": [x, y, z],
            "radius": r, "half_length": h}`` -- the points within ``r`` [m] of the axis line through
            ``center`` and within ``h`` [m] of ``center`` along ``rotation_axis``.
        category: Coarse category (``primitive``, ``kitchen``, ``tool``, ``toy``, ``food``, ...).
        notes: Free text: material, real-world reference, modelling choices.
        collider_primitives: One entry per collider piece: ``None`` (a convex mesh) or an exact primitive
            ``{"type": "box", "center": [3], "half_extents": [3]}`` /
            ``{"type": "sphere", "center": [3], "radius": r}`` (axis-aligned in the object frame).
        rest_orientation: Quaternion xyzw (4,), object -> world, of a stable resting pose on a table.
        color: Display colour (r, g, b) in [0, 1].
        source: Where the geometry came from (``"procedural"`` or an import description).
    """

    name: str
    visual: trimesh.Trimesh
    colliders: list[trimesh.Trimesh]
    density: float
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    keypoints: np.ndarray
    friction: float
    restitution: float
    rotation_axis: np.ndarray
    rotation_region: dict
    category: str
    notes: str = ""
    collider_primitives: list = field(default_factory=list)
    rest_orientation: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))
    color: tuple = (0.7, 0.7, 0.7)
    source: str = "procedural"

    def __post_init__(self) -> None:
        if not self.collider_primitives:
            self.collider_primitives = [None] * len(self.colliders)
        if len(self.collider_primitives) != len(self.colliders):
            raise ValueError(f"{self.name}: {len(self.collider_primitives)} collider_primitives for {len(self.colliders)} colliders")


@dataclass
class _Part:
    """One closed component of an object: its mesh, density [kg/m^3] and convex collider pieces."""

    mesh: trimesh.Trimesh
    density: float
    colliders: list[trimesh.Trimesh]
    primitives: list | None = None


# ----------------------------------------------------------------------------------------------------------
# Small math helpers (quaternions are xyzw)
# ----------------------------------------------------------------------------------------------------------


def principal_axes(inertia) -> tuple[np.ndarray, np.ndarray]:
    """Principal moments and axes of an inertia tensor, stable for symmetric objects.

    Off-diagonal terms below 1e-9 of the trace are treated as round-off, so an axis-aligned symmetric
    object gets the identity rotation instead of an arbitrary eigenbasis.

    Args:
        inertia: Inertia tensor (3, 3) [kg m^2].

    Returns:
        ``(moments (3,), quat_xyzw (4,))``: ``inertia ~= R diag(moments) R^T`` with ``R`` the rotation
        of the quaternion (right-handed).
    """
    inertia = 0.5 * (np.asarray(inertia, dtype=np.float64) + np.asarray(inertia, dtype=np.float64).T)
    scale = max(float(np.trace(inertia)), 1e-30)
    off = inertia - np.diag(np.diag(inertia))
    if np.all(np.abs(off) <= 1e-9 * scale):
        return np.diag(inertia).copy(), np.array([0.0, 0.0, 0.0, 1.0])
    moments, vecs = np.linalg.eigh(inertia)
    for k in range(3):  # deterministic sign: largest component of each axis positive
        if vecs[np.argmax(np.abs(vecs[:, k])), k] < 0.0:
            vecs[:, k] = -vecs[:, k]
    if np.linalg.det(vecs) < 0.0:
        vecs[:, 2] = -vecs[:, 2]
    return moments, quat_from_matrix(vecs)


# ----------------------------------------------------------------------------------------------------------
# Geometry helpers
# ----------------------------------------------------------------------------------------------------------


def _hull(points) -> trimesh.Trimesh:
    """Convex hull (watertight, outward) of points (n, 3); at most :data:`MAX_HULL_VERTICES` vertices."""
    hull = trimesh.convex.convex_hull(np.asarray(points, dtype=np.float64))
    if len(hull.vertices) > MAX_HULL_VERTICES:
        raise ValueError(f"convex piece has {len(hull.vertices)} > {MAX_HULL_VERTICES} vertices")
    return hull


def _coarse_hull(mesh: trimesh.Trimesh, count: int = MAX_HULL_VERTICES) -> trimesh.Trimesh:
    """Convex hull of ``count`` farthest-point-sampled vertices of ``mesh`` (an inscribed convex piece)."""
    return _hull(farthest_point_keypoints(np.asarray(mesh.vertices), count))


def _closed(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Return ``mesh`` oriented outward (positive volume); raise if it is not watertight."""
    if not mesh.is_watertight:
        raise ValueError("part mesh is not watertight")
    if mesh.volume < 0.0:
        mesh.invert()
    return mesh


def _transform(mesh: trimesh.Trimesh, rot=None, trans=None) -> trimesh.Trimesh:
    """Apply ``x -> rot @ x + trans`` to a copy of ``mesh``."""
    m = np.eye(4)
    if rot is not None:
        m[:3, :3] = rot
    if trans is not None:
        m[:3, 3] = trans
    out = mesh.copy()
    out.apply_transform(m)
    return out


def _rot(axis, angle: float) -> np.ndarray:
    """Rotation matrix (3, 3) by ``angle`` [rad] about ``axis`` (3,)."""
    return quat_to_matrix(quat_from_axis_angle(axis, angle))


def _box(lo, hi) -> trimesh.Trimesh:
    """Axis-aligned box from corner ``lo`` (3,) to ``hi`` (3,)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.translation_matrix(0.5 * (lo + hi)))


def _box_part(lo, hi, density: float) -> _Part:
    """A box part with an exact box primitive collider."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    mesh = _box(lo, hi)
    prim = {"type": "box", "center": (0.5 * (lo + hi)).tolist(), "half_extents": (0.5 * (hi - lo)).tolist()}
    return _Part(mesh, density, [mesh.copy()], [prim])


def _revolve(profile, sections: int) -> trimesh.Trimesh:
    """Solid of revolution about +z of a closed (r, z) profile that starts and ends on the axis.

    Args:
        profile: (n, 2) points (r [m], z [m]); first and last with r = 0.
        sections: Number of angular sections (the first vertex ring point lies on +x).
    """
    p = np.asarray(profile, dtype=np.float64)
    return _closed(trimesh.creation.revolve(p, sections=sections))


def _ring(r: float, z: float, angles) -> np.ndarray:
    """Points (k, 3) at radius ``r`` and height ``z`` [m] for azimuths ``angles`` (k,) [rad]."""
    angles = np.asarray(angles, dtype=np.float64)
    return np.stack([r * np.cos(angles), r * np.sin(angles), np.full_like(angles, z)], axis=1)


def _rev_full(profile, sections: int) -> trimesh.Trimesh:
    """Convex hull of a profile revolved about +z (for convex solids of revolution).

    Args:
        profile: (n, 2) points (r, z); points with r = 0 are kept only where no ring shares their z.
        sections: Points per ring.
    """
    angles = 2.0 * np.pi * np.arange(sections) / sections
    pts, ring_z = [], [z for r, z in profile if r > 1e-9]
    for r, z in profile:
        if r > 1e-9:
            pts.append(_ring(r, z, angles))
        elif not any(abs(z - rz) < 1e-9 for rz in ring_z):
            pts.append(np.array([[0.0, 0.0, z]]))
    return _hull(np.concatenate(pts))


def _rev_sectors(outer, inner, sectors: int) -> list[trimesh.Trimesh]:
    """Convex annular sectors approximating a revolved wall band (a cup, bowl or basket wall).

    Each sector is the hull of the ``outer`` profile points at the sector's two edge angles and its mid
    angle (so the outer surface is followed closely) and the two end ``inner`` points at the edge angles.

    Args:
        outer: (k, 2) outer-surface profile points (r, z) of the band, k >= 2.
        inner: (2, 2) inner-surface end points (r, z) of the band.
        sectors: Number of angular sectors.
    """
    pieces = []
    for k in range(sectors):
        a0, a1 = 2.0 * np.pi * k / sectors, 2.0 * np.pi * (k + 1) / sectors
        pts = [_ring(r, z, [a0, 0.5 * (a0 + a1), a1]) for r, z in outer]
        pts += [_ring(r, z, [a0, a1]) for r, z in inner]
        pieces.append(_hull(np.concatenate(pts)))
    return pieces


def _rings(points, tangents, section, scales=None, normal=(0.0, 1.0, 0.0)) -> np.ndarray:
    """Cross-section rings (n, m, 3) of a planar sweep.

    The section's first coordinate runs along ``tangent x normal`` (in the path plane), the second along
    ``normal`` (the path plane's normal).
    """
    b = np.asarray(normal, dtype=np.float64)
    b = b / np.linalg.norm(b)
    sec = np.asarray(section, dtype=np.float64)
    scales = np.ones(len(points)) if scales is None else np.asarray(scales, dtype=np.float64)
    out = []
    for p, t, s in zip(points, tangents, scales):
        u = np.cross(t, b)
        u /= np.linalg.norm(u)
        out.append(p + s * (sec[:, :1] * u + sec[:, 1:2] * b))
    return np.asarray(out)


def _tube_from_rings(rings, closed: bool) -> trimesh.Trimesh:
    """Watertight tube (fan caps unless ``closed``) from cross-section rings (n, m, 3)."""
    n, m = rings.shape[:2]
    verts = rings.reshape(-1, 3)
    faces = []
    for i in range(n if closed else n - 1):
        i1 = (i + 1) % n
        for j in range(m):
            j1 = (j + 1) % m
            a, b, c, d = i * m + j, i * m + j1, i1 * m + j1, i1 * m + j
            faces += [(a, b, c), (a, c, d)]
    if not closed:
        c0, c1 = len(verts), len(verts) + 1
        verts = np.vstack([verts, rings[0].mean(axis=0), rings[-1].mean(axis=0)])
        for j in range(m):
            j1 = (j + 1) % m
            faces += [(c0, j1, j), (c1, (n - 1) * m + j, (n - 1) * m + j1)]
    return _closed(trimesh.Trimesh(verts, np.asarray(faces), process=False))


def _sweep(points, tangents, section, scales=None, closed: bool = False) -> trimesh.Trimesh:
    """Watertight tube swept along a planar path (xz plane), capped with fans unless ``closed``.

    Args:
        points: Path points (n, 3) [m].
        tangents: Unit tangents (n, 3).
        section: Cross-section polygon (m, 2) [m], convex, in (in-plane, out-of-plane) coordinates.
        scales: Optional per-point section scale (n,).
        closed: Join the last ring to the first (a torus); ``points`` must not repeat the first point.
    """
    return _tube_from_rings(_rings(points, tangents, section, scales), closed)


def _sweep_pieces(path_fn, s_breaks, section, scale_fn=None, samples: int = 3) -> list[trimesh.Trimesh]:
    """Convex pieces of a swept tube: the hull of ``samples`` rings on each parameter interval.

    Args:
        path_fn: ``s (k,) -> (points (k, 3), tangents (k, 3))`` for a path parameter ``s``.
        s_breaks: Increasing parameter values; one piece per consecutive pair.
        section: Collider cross-section polygon (m, 2).
        scale_fn: Optional ``s (k,) -> scales (k,)``.
        samples: Rings per piece (>= 2).
    """
    pieces = []
    for s0, s1 in zip(s_breaks[:-1], s_breaks[1:]):
        s = np.linspace(s0, s1, samples)
        pts, tan = path_fn(s)
        rings = _rings(pts, tan, section, None if scale_fn is None else scale_fn(s))
        pieces.append(_hull(rings.reshape(-1, 3)))
    return pieces


def _ellipse(a: float, b: float, n: int, phase: float = 0.0) -> np.ndarray:
    """Polygon (n, 2) on the ellipse with semi-axes ``a``, ``b`` [m], starting at angle ``phase`` [rad]."""
    t = phase + 2.0 * np.pi * np.arange(n) / n
    return np.stack([a * np.cos(t), b * np.sin(t)], axis=1)


def _rounded_rect(hu: float, hv: float, chamfer: float) -> np.ndarray:
    """Octagon (8, 2): a ``2 hu x 2 hv`` rectangle with chamfered corners (no vertex on either axis)."""
    c = chamfer
    return np.array(
        [[hu, -hv + c], [hu, hv - c], [hu - c, hv], [-hu + c, hv], [-hu, hv - c], [-hu, -hv + c], [-hu + c, -hv], [hu - c, -hv]]
    )


def _ellipsoid(center, semi_axes, rot=None, subdivisions: int = 2) -> trimesh.Trimesh:
    """Ellipsoid mesh: an icosphere scaled by ``semi_axes`` (3,) [m], rotated by ``rot`` (3, 3), moved to ``center``."""
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    m.vertices = m.vertices * np.asarray(semi_axes, dtype=np.float64)
    return _closed(_transform(m, rot, center))


# ----------------------------------------------------------------------------------------------------------
# The objects. Each builder returns (parts, info) in a convenient build frame; _assemble centres at the COM.
# ----------------------------------------------------------------------------------------------------------

_Z = (0.0, 0.0, 1.0)
_X = (1.0, 0.0, 0.0)
_Y = (0.0, 1.0, 0.0)
_LIE_DOWN = quat_from_axis_angle(_X, -0.5 * math.pi).tolist()  # object +z -> world +y: a long object lies flat


def _region(center, radius: float, half_length: float) -> dict:
    """A cylindrical rotation region (see :attr:`ObjectAsset.rotation_region`) in the build frame."""
    return {"type": "cylinder", "center": [float(c) for c in center], "radius": float(radius), "half_length": float(half_length)}


def _cube():
    s = 0.055
    parts = [_box_part([-s / 2] * 3, [s / 2] * 3, 700.0)]
    return parts, dict(
        friction=0.9, restitution=0.05, axis=_Z, region=_region([0, 0, 0], s / 2, s / 2), category="primitive",
        notes="5.5 cm wooden cube (beech, 700 kg/m^3); exact box collider.", color=(0.85, 0.6, 0.3),
    )


def _cylinder():
    r, h = 0.025, 0.10
    prof = [(0, 0), (r, 0), (r, h), (0, h)]
    parts = [_Part(_revolve(prof, 32), 700.0, [_rev_full(prof, 32)])]
    return parts, dict(
        friction=0.9, restitution=0.05, axis=_Z, region=_region([0, 0, h / 2], r, 0.04), category="primitive",
        notes="5 cm x 10 cm wooden cylinder (700 kg/m^3).", color=(0.8, 0.55, 0.35),
    )


def _can():
    prof = [(0, 0), (0.026, 0), (0.033, 0.012), (0.033, 0.108), (0.028, 0.122), (0, 0.122)]
    parts = [_Part(_revolve(prof, 48), 900.0, [_rev_full(prof, 16)])]
    return parts, dict(
        friction=0.8, restitution=0.05, axis=_Z, region=_region([0, 0, 0.06], 0.033, 0.045), category="kitchen",
        notes="330 ml soda can, full (effective 900 kg/m^3 incl. headspace); one convex piece.", color=(0.8, 0.1, 0.1),
    )


def _bottle():
    body = [(0, 0), (0.033, 0), (0.035, 0.003), (0.035, 0.14)]
    shoulder = [(0.034, 0.15), (0.031, 0.16), (0.027, 0.17), (0.022, 0.178), (0.017, 0.185), (0.013, 0.19)]
    cap = [(0.013, 0.203), (0.015, 0.203), (0.015, 0.22), (0, 0.22)]
    visual = _revolve(body + shoulder + cap, 48)
    colliders = [
        _rev_full([(0.033, 0), (0.035, 0.003), (0.035, 0.14)], 20),
        _rev_full([(0.035, 0.14), (0.031, 0.16), (0.022, 0.178), (0.013, 0.19)], 16),
        _rev_full([(0.013, 0.19), (0.013, 0.203)], 16),
        _rev_full([(0.015, 0.203), (0.015, 0.22)], 20),
    ]
    return [_Part(visual, 700.0, colliders)], dict(
        friction=0.8, restitution=0.05, axis=_Z, region=_region([0, 0, 0.07], 0.035, 0.06), category="kitchen",
        notes="0.5 l PET water bottle, 7 cm x 22 cm, filled (effective 700 kg/m^3); body, shoulder, neck, cap pieces.",
        color=(0.55, 0.75, 0.95),
    )


def _hammer():
    handle_prof = [(0, 0), (0.016, 0), (0.016, 0.01), (0.0135, 0.03), (0.0125, 0.2), (0.014, 0.27), (0, 0.27)]
    handle = _Part(
        _revolve(handle_prof, 24), 750.0,
        [
            _rev_full([(0.016, 0), (0.016, 0.01), (0.0135, 0.03)], 20),
            _rev_full([(0.0135, 0.03), (0.0125, 0.2)], 20),
            _rev_full([(0.0125, 0.2), (0.014, 0.27)], 20),
        ],
    )
    head = _box_part([-0.04, -0.011, 0.27], [0.05, 0.011, 0.292], 7850.0)
    face_mesh = _transform(trimesh.creation.cylinder(radius=0.0125, height=0.012, sections=24), _rot(_Y, 0.5 * math.pi), [0.056, 0, 0.281])
    face = _Part(_closed(face_mesh), 7850.0, [face_mesh.copy()])
    claw_pts = np.array(
        [[-0.04, sy * 0.0105, z] for sy in (-1, 1) for z in (0.2705, 0.2915)]
        + [[-0.075, sy * 0.005, z] for sy in (-1, 1) for z in (0.286, 0.2915)]
    )
    claw_mesh = _hull(claw_pts)
    claw = _Part(_closed(claw_mesh.copy()), 7850.0, [claw_mesh])
    return [handle, head, face, claw], dict(
        friction=0.9, restitution=0.02, axis=_Z, region=_region([0, 0, 0.12], 0.0135, 0.09), category="tool",
        notes="30 cm claw hammer: hickory handle (750 kg/m^3), steel head (7850 kg/m^3); spin about the handle.",
        color=(0.45, 0.45, 0.5), rest=_LIE_DOWN,
    )


def _sword():
    pommel_mesh = _ellipsoid([0, 0, 0], [0.018] * 3, subdivisions=2)
    pommel = _Part(pommel_mesh, 7850.0, [_coarse_hull(pommel_mesh)])
    grip_prof = [(0, 0.016), (0.014, 0.016), (0.014, 0.15), (0, 0.15)]
    grip = _Part(_revolve(grip_prof, 8), 700.0, [_rev_full(grip_prof, 8)])
    guard = _box_part([-0.06, -0.015, 0.15], [0.06, 0.015, 0.17], 700.0)

    def hexagon(w, t, z):
        return [[w / 2, 0, z], [-w / 2, 0, z], [w / 4.1, t / 2, z], [w / 4.1, -t / 2, z], [-w / 4.1, t / 2, z], [-w / 4.1, -t / 2, z]]

    blade_mesh = _hull(np.array(hexagon(0.045, 0.012, 0.17) + hexagon(0.032, 0.01, 0.66) + [[0, 0, 0.72]]))
    blade = _Part(_closed(blade_mesh.copy()), 700.0, [blade_mesh])
    return [pommel, grip, guard, blade], dict(
        friction=0.9, restitution=0.02, axis=_Z, region=_region([0, 0, 0.083], 0.014, 0.06), category="toy",
        notes="72 cm wooden practice sword (700 kg/m^3) with a steel pommel for balance; spin about the grip.",
        color=(0.7, 0.55, 0.35), rest=_LIE_DOWN,
    )


def _ball():
    r = 0.036
    visual = _closed(trimesh.creation.icosphere(subdivisions=3, radius=r))
    coll = _coarse_hull(visual)
    part = _Part(visual, 740.0, [coll], [{"type": "sphere", "center": [0.0, 0.0, 0.0], "radius": r}])
    return [part], dict(
        friction=0.9, restitution=0.1, axis=_Z, region=_region([0, 0, 0], r, r), category="toy",
        notes="7.2 cm baseball-size ball (0.145 kg); exact sphere collider.", color=(0.95, 0.95, 0.9),
    )


def _apple():
    t = np.linspace(0.0, np.pi, 25)
    a, b = 0.038, 0.034
    prof = [(0.0, 0.0)] + [(a * math.sin(x), b * (1 - math.cos(x))) for x in t[1:-1]] + [(0.0, 2 * b)]
    body_mesh = _revolve(prof, 48)
    body = _Part(body_mesh, 830.0, [_coarse_hull(body_mesh)])
    stem_prof = [(0, 0.066), (0.0025, 0.066), (0.0022, 0.082), (0, 0.082)]
    stem = _Part(_revolve(stem_prof, 8), 600.0, [_rev_full(stem_prof, 8)])
    return [body, stem], dict(
        friction=0.9, restitution=0.05, axis=_Z, region=_region([0, 0, b], a, 0.02), category="food",
        notes="7.6 cm apple (830 kg/m^3) with a stem.", color=(0.8, 0.15, 0.1),
    )


def _bowl():
    outer = [(0.040, 0.0), (0.056, 0.012), (0.066, 0.026), (0.072, 0.043), (0.075, 0.062)]
    inner = [(0.036, 0.006), (0.051, 0.016), (0.061, 0.029), (0.067, 0.045), (0.070, 0.062)]
    prof = [(0, 0)] + outer + inner[::-1] + [(0, 0.006)]
    colliders = [_rev_full([(0.04, 0.0), (0.036, 0.006)], 24)]
    colliders += _rev_sectors(outer[0:3], [inner[0], inner[2]], 12)
    colliders += _rev_sectors(outer[2:5], [inner[2], inner[4]], 12)
    return [_Part(_revolve(prof, 48), 2200.0, colliders)], dict(
        friction=0.8, restitution=0.05, axis=_Z, region=_region([0, 0, 0.05], 0.075, 0.012), category="kitchen",
        notes="15 cm ceramic bowl (2200 kg/m^3), 5 mm wall; base disc + 2 x 12 convex wall sectors.", color=(0.9, 0.9, 0.85),
    )


def _plate():
    prof = [(0, 0), (0.08, 0), (0.11, 0.018), (0.108, 0.022), (0.077, 0.006), (0, 0.006)]
    colliders = [_rev_full([(0.08, 0.0), (0.077, 0.006)], 32)]
    colliders += _rev_sectors([(0.08, 0.0), (0.11, 0.018)], [(0.077, 0.006), (0.108, 0.022)], 16)
    return [_Part(_revolve(prof, 64), 1500.0, colliders)], dict(
        friction=0.8, restitution=0.05, axis=_Z, region=_region([0, 0, 0.011], 0.11, 0.011), category="kitchen",
        notes="22 cm melamine plate (1500 kg/m^3); centre disc + 16 rim sectors; grasp at the rim.", color=(0.95, 0.95, 0.97),
    )


def _mug():
    prof = [(0, 0), (0.039, 0), (0.041, 0.002), (0.041, 0.095), (0.036, 0.095), (0.036, 0.007), (0, 0.007)]
    colliders = [_rev_full([(0.039, 0), (0.041, 0.002), (0.041, 0.007)], 20)]
    colliders += _rev_sectors([(0.041, 0.007), (0.041, 0.095)], [(0.036, 0.007), (0.036, 0.095)], 12)
    body = _Part(_revolve(prof, 48), 2200.0, colliders)
    center, rho, phi = (0.045, 0.0, 0.05), 0.03, math.radians(102.5)

    def path(s):
        a = -phi + (2 * phi) * np.asarray(s)
        pts = np.asarray(center) + rho * np.stack([np.cos(a), np.zeros_like(a), np.sin(a)], axis=1)
        return pts, np.stack([-np.sin(a), np.zeros_like(a), np.cos(a)], axis=1)

    pts, tan = path(np.linspace(0, 1, 33))
    handle_mesh = _sweep(pts, tan, _ellipse(0.0045, 0.0065, 16, phase=np.pi / 16))
    handle = _Part(handle_mesh, 2200.0, _sweep_pieces(path, np.linspace(0, 1, 6), _ellipse(0.0045, 0.0065, 10)))
    return [body, handle], dict(
        friction=0.8, restitution=0.05, axis=_Z, region=_region([0, 0, 0.05], 0.041, 0.04), category="kitchen",
        notes="Ceramic mug (2200 kg/m^3), 8.2 cm x 9.5 cm, 5 mm wall; base + 12 wall sectors + 5 handle segments.",
        color=(0.2, 0.4, 0.7),
    )


def _wineglass():
    prof = [
        (0, 0), (0.035, 0), (0.035, 0.005), (0.012, 0.005), (0.0045, 0.013), (0.0045, 0.075),
        (0.02, 0.08), (0.033, 0.092), (0.04, 0.11), (0.041, 0.13), (0.038, 0.165),
        (0.0355, 0.165), (0.0385, 0.13), (0.0375, 0.112), (0.0305, 0.096), (0.017, 0.086), (0, 0.083),
    ]
    colliders = [
        _rev_full([(0.035, 0), (0.035, 0.005)], 24),
        _rev_full([(0.012, 0.005), (0.0045, 0.013)], 12),
        _rev_full([(0.0045, 0.013), (0.0045, 0.075)], 10),
        _rev_full([(0.0045, 0.075), (0.02, 0.08), (0.017, 0.086)], 16),
    ]
    colliders += _rev_sectors([(0.02, 0.08), (0.033, 0.092), (0.04, 0.11)], [(0.017, 0.086), (0.0375, 0.112)], 12)
    colliders += _rev_sectors([(0.04, 0.11), (0.041, 0.13), (0.038, 0.165)], [(0.0375, 0.112), (0.0355, 0.165)], 12)
    return [_Part(_revolve(prof, 48), 2500.0, colliders)], dict(
        friction=0.8, restitution=0.05, axis=_Z, region=_region([0, 0, 0.044], 0.0045, 0.025), category="kitchen",
        notes="Wine glass (2500 kg/m^3), 16.5 cm, 2.5-3 mm walls; foot, stem, bowl bottom + 2 x 12 bowl sectors; spin by the stem.",
        color=(0.85, 0.92, 0.95),
    )


def _pencil():
    rc = 0.0075 / math.cos(math.pi / 6)  # circumradius of a 15 mm (across flats) hexagon
    body_prof = [(0, 0), (rc, 0), (rc, 0.16), (0.0015, 0.182), (0, 0.185)]
    body = _Part(
        _revolve(body_prof, 6), 700.0,
        [_rev_full([(rc, 0), (rc, 0.16)], 6), _rev_full([(rc, 0.16), (0.0015, 0.182), (0, 0.185)], 6)],
    )
    eraser_prof = [(0, -0.018), (0.0082, -0.018), (0.0085, -0.015), (0.0085, 0), (0, 0)]
    eraser = _Part(_revolve(eraser_prof, 16), 1200.0, [_rev_full(eraser_prof, 16)])
    return [body, eraser], dict(
        friction=0.9, restitution=0.05, axis=_Z, region=_region([0, 0, 0.07], rc, 0.06), category="stationery",
        notes="Jumbo hexagonal pencil, 15 mm across flats x 20 cm (a 7 mm pencil weighs 5 g, below the graspable floor).",
        color=(0.95, 0.8, 0.1), rest=_LIE_DOWN,
    )


def _torus():
    big, small = 0.05, 0.015
    n = 48
    a = 2 * np.pi * np.arange(n) / n

    def ring(angle, m):  # circular cross-section (m, 3) of the tube at azimuth ``angle``
        t = 2 * np.pi * np.arange(m) / m
        radial = np.array([math.cos(angle), math.sin(angle), 0.0])
        return big * radial + small * (np.cos(t)[:, None] * radial + np.sin(t)[:, None] * np.array(_Z))

    mesh = _tube_from_rings(np.asarray([ring(x, 16) for x in a]), closed=True)
    pieces = [_hull(np.concatenate([ring(x, 12) for x in 2 * np.pi * (k + np.array([0.0, 0.5, 1.0])) / 12])) for k in range(12)]
    return [_Part(mesh, 900.0, pieces)], dict(
        friction=1.0, restitution=0.1, axis=_Z, region=_region([0, 0, 0], big + small, small), category="toy",
        notes="Rubber ring (torus R 5 cm, r 1.5 cm, 900 kg/m^3); 12 convex tube segments.", color=(0.95, 0.5, 0.1),
    )


def _stapler():
    base = _box_part([-0.08, -0.02, 0.0], [0.08, 0.02, 0.012], 1400.0)
    hinge = _box_part([-0.079, -0.019, 0.012], [-0.05, 0.019, 0.03], 1400.0)
    arm_pts = [[x, sy * 0.017, 0.03] for x in (-0.0795, 0.075) for sy in (-1, 1)]
    arm_pts += [[x, sy * 0.012, 0.055] for x in (-0.075, 0.062) for sy in (-1, 1)]
    arm_pts += [[0.072, sy * 0.014, 0.045] for sy in (-1, 1)]
    arm_mesh = _hull(np.array(arm_pts))
    arm = _Part(_closed(arm_mesh.copy()), 1400.0, [arm_mesh])
    return [base, hinge, arm], dict(
        friction=0.8, restitution=0.02, axis=_X, region=_region([0.0, 0, 0.03], 0.03, 0.06), category="stationery",
        notes="16 cm desk stapler (steel + plastic, effective 1400 kg/m^3): base, hinge block, top arm.",
        color=(0.15, 0.15, 0.2),
    )


def _airplane():
    prof = [(0, -0.1), (0.006, -0.1), (0.016, -0.03), (0.016, 0.06), (0.012, 0.085), (0.005, 0.098), (0, 0.1)]
    to_x = _rot(_Y, 0.5 * math.pi)
    fuselage = _Part(_closed(_transform(_revolve(prof, 24), to_x)), 500.0, [_transform(_rev_full(prof, 12), to_x)])
    parts = [fuselage]

    def slab(root_y, tip_y, root_x, tip_x, root_t, tip_t):
        pts = [[x, root_y, sz * root_t] for x in root_x for sz in (-1, 1)]
        pts += [[x, tip_y, sz * tip_t] for x in tip_x for sz in (-1, 1)]
        mesh = _hull(np.array(pts))
        return _Part(_closed(mesh.copy()), 500.0, [mesh])

    for sy in (-1, 1):
        parts.append(slab(sy * 0.0155, sy * 0.12, (-0.01, 0.05), (0.0, 0.035), 0.004, 0.003))
        parts.append(slab(sy * 0.0055, sy * 0.045, (-0.098, -0.07), (-0.097, -0.08), 0.0025, 0.002))
    fin_pts = [[x, sy * 0.0025, 0.005] for x in (-0.098, -0.07) for sy in (-1, 1)]
    fin_pts += [[x, sy * 0.002, 0.045] for x in (-0.1, -0.088) for sy in (-1, 1)]
    fin_mesh = _hull(np.array(fin_pts))
    parts.append(_Part(_closed(fin_mesh.copy()), 500.0, [fin_mesh]))
    return parts, dict(
        friction=0.9, restitution=0.05, axis=_X, region=_region([-0.045, 0, 0], 0.016, 0.025), category="toy",
        notes="20 cm toy airplane (24 cm span, 500 kg/m^3): fuselage, wings, tailplane, fin; roll about the fuselage.",
        color=(0.9, 0.9, 0.95),
    )


def _flower():
    stem_prof = [(0, 0), (0.005, 0), (0.005, 0.24), (0, 0.24)]
    stem = _Part(_revolve(stem_prof, 16), 900.0, [_rev_full(stem_prof, 16)])
    disc_prof = [(0, 0.24), (0.015, 0.24), (0.015, 0.252), (0, 0.252)]
    disc = _Part(_revolve(disc_prof, 24), 900.0, [_rev_full(disc_prof, 24)])
    parts = [stem, disc]
    for k in range(6):
        ang = 2 * np.pi * k / 6 + np.pi / 6
        rot = _rot(_Z, ang)
        center = rot @ np.array([0.033, 0.0, 0.246])
        mesh = _ellipsoid(center, [0.02, 0.011, 0.003], rot, subdivisions=2)
        parts.append(_Part(mesh, 900.0, [_coarse_hull(mesh)]))
    return parts, dict(
        friction=0.9, restitution=0.05, axis=_Z, region=_region([0, 0, 0.12], 0.005, 0.08), category="toy",
        notes="Wooden toy flower (900 kg/m^3; a real one weighs ~10 g): stem, centre disc, 6 petals; twirl by the stem.",
        color=(0.9, 0.3, 0.5), rest=_LIE_DOWN,
    )


def _headphones():
    big = 0.085
    section = _rounded_rect(0.005, 0.015, 0.0015)
    def path(s):
        a = np.pi * np.asarray(s)
        pts = big * np.stack([np.cos(a), np.zeros_like(a), np.sin(a)], axis=1)
        return pts, np.stack([-np.sin(a), np.zeros_like(a), np.cos(a)], axis=1)

    pts, tan = path(np.linspace(0, 1, 41))
    band = _Part(_sweep(pts, tan, section), 850.0, _sweep_pieces(path, np.linspace(0, 1, 9), section))
    parts = [band]
    cup_prof = [(0, 0), (0.035, 0), (0.035, 0.028), (0, 0.028)]
    for sx in (-1, 1):
        rot = _rot(_Y, sx * 0.5 * math.pi)  # +z -> sx * x
        trans = [sx * 0.067, 0.0, -0.03]
        parts.append(_Part(_closed(_transform(_revolve(cup_prof, 32), rot, trans)), 850.0, [_transform(_rev_full(cup_prof, 20), rot, trans)]))
    return parts, dict(
        friction=1.0, restitution=0.02, axis=_Z, region=_region([0, 0, big], 0.02, 0.015), category="household",
        notes="Over-ear headphones (effective 850 kg/m^3): 8 band segments + 2 ear cups; spin by the top of the band.",
        color=(0.1, 0.1, 0.12), rest=quat_from_axis_angle(_X, 0.5 * math.pi).tolist(),
    )


def _superellipsoid_points(dirs, a, b, c, e1, e2) -> np.ndarray:
    """Points (n, 3) where the rays along ``dirs`` (n, 3) meet the superellipsoid (semi-axes a, b, c; exponents e1, e2)."""
    x, y, z = dirs[:, 0] / a, dirs[:, 1] / b, dirs[:, 2] / c
    f = (np.abs(x) ** (2 / e2) + np.abs(y) ** (2 / e2)) ** (e2 / e1) + np.abs(z) ** (2 / e1)
    return dirs * (f ** (-e1 / 2))[:, None]


def _superellipsoid_param(lat: float, lon, a, b, c, e1, e2) -> np.ndarray:
    """Points (n, 3) of the superellipsoid at latitude ``lat`` and longitudes ``lon`` (n,) [rad]."""
    def spow(v, e):
        return np.sign(v) * np.abs(v) ** e

    lon = np.asarray(lon, dtype=np.float64)
    ce = spow(math.cos(lat), e1)
    return np.stack([a * ce * spow(np.cos(lon), e2), b * ce * spow(np.sin(lon), e2), np.full_like(lon, c * spow(math.sin(lat), e1))], axis=1)


def _pillow():
    a, b, c, e1, e2 = 0.10, 0.07, 0.035, 0.7, 0.35
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    visual = _closed(trimesh.Trimesh(_superellipsoid_points(sphere.vertices, a, b, c, e1, e2), sphere.faces, process=False))
    # collider: the parametric surface at 4 latitudes x 15 longitudes + the poles (62 points; <= 3 mm inside)
    pts = [[0.0, 0.0, -c], [0.0, 0.0, c]]
    for k, lat in enumerate(np.radians([-45.0, -15.0, 15.0, 45.0])):
        lon = 2 * np.pi * (np.arange(15) + 0.5 * (k % 2)) / 15
        pts += _superellipsoid_param(lat, lon, a, b, c, e1, e2).tolist()
    return [_Part(visual, 100.0, [_hull(np.asarray(pts))])], dict(
        friction=1.0, restitution=0.0, axis=_Z, region=_region([0, 0, 0], 0.07, 0.035), category="household",
        notes="20 x 14 x 7 cm cushion (superellipsoid, stuffed 100 kg/m^3); one convex piece.", color=(0.75, 0.7, 0.9),
    )


def _basket():
    prof = [(0, 0), (0.06, 0), (0.08, 0.10), (0.0739, 0.10), (0.0551, 0.006), (0, 0.006)]
    colliders = [_rev_full([(0.06, 0.0), (0.0612, 0.006)], 32)]
    colliders += _rev_sectors([(0.0612, 0.006), (0.08, 0.10)], [(0.0551, 0.006), (0.0739, 0.10)], 16)
    body = _Part(_revolve(prof, 48), 450.0, colliders)
    big = 0.077
    section = _rounded_rect(0.003, 0.007, 0.001)

    def path(s):
        a = np.pi * np.asarray(s)
        pts = np.array([0.0, 0.0, 0.10]) + big * np.stack([np.cos(a), np.zeros_like(a), np.sin(a)], axis=1)
        return pts, np.stack([-np.sin(a), np.zeros_like(a), np.cos(a)], axis=1)

    pts, tan = path(np.linspace(0, 1, 41))
    handle = _Part(_sweep(pts, tan, section), 450.0, _sweep_pieces(path, np.linspace(0, 1, 9), section))
    return [body, handle], dict(
        friction=1.0, restitution=0.02, axis=_Z, region=_region([0, 0, 0.10 + big], 0.02, 0.01), category="household",
        notes="Wicker basket (effective 450 kg/m^3), 16 cm rim, 10 cm deep, arched handle; base + 16 wall sectors + 8 handle segments.",
        color=(0.75, 0.6, 0.35),
    )


def _banana():
    big, half = 0.12, math.radians(50.0)
    center = np.array([0.0, 0.0, big])

    def path(s):
        a = 1.5 * np.pi - half + 2 * half * np.asarray(s)
        pts = center + big * np.stack([np.cos(a), np.zeros_like(a), np.sin(a)], axis=1)
        return pts, np.stack([-np.sin(a), np.zeros_like(a), np.cos(a)], axis=1)

    def scale(s):
        s = np.asarray(s)
        return np.maximum(np.sin(np.pi * s) ** 0.6, 0.25)

    t = 2 * np.pi * np.arange(15) / 15
    section = np.stack([0.018 * (1 + 0.05 * np.cos(5 * t)) * np.cos(t), 0.018 * (1 + 0.05 * np.cos(5 * t)) * np.sin(t)], axis=1)
    s = np.linspace(0, 1, 41)
    pts, tan = path(s)
    mesh = _sweep(pts, tan, section, scale(s))
    tc = 2 * np.pi * np.arange(10) / 10
    coll_section = np.stack([0.018 * np.cos(tc), 0.018 * np.sin(tc)], axis=1)
    pieces = _sweep_pieces(path, np.linspace(0, 1, 7), coll_section, scale)
    return [_Part(mesh, 950.0, pieces)], dict(
        friction=0.9, restitution=0.02, axis=_X, region=_region([0, 0, 0.012], 0.018, 0.05), category="food",
        notes="Banana (950 kg/m^3), 21 cm along the curve; 6 convex segments.", color=(0.95, 0.85, 0.2),
        rest=quat_from_axis_angle(_X, 0.5 * math.pi).tolist(),
    )


def _screwdriver():
    handle_prof = [(0, 0), (0.012, 0), (0.015, 0.01), (0.015, 0.085), (0.011, 0.1), (0, 0.1)]
    handle = _Part(_revolve(handle_prof, 8), 1150.0, [_rev_full(handle_prof, 8)])
    ang = 2 * np.pi * np.arange(12) / 12 + np.pi / 12
    shaft_pts = np.concatenate([_ring(0.003, 0.1, ang), _ring(0.003, 0.2, ang), [[sx * 0.0028, sy * 0.0005, 0.211] for sx in (-1, 1) for sy in (-1, 1)]])
    shaft_mesh = _hull(shaft_pts)
    shaft = _Part(_closed(shaft_mesh.copy()), 7850.0, [shaft_mesh])
    return [handle, shaft], dict(
        friction=0.9, restitution=0.02, axis=_Z, region=_region([0, 0, 0.05], 0.015, 0.04), category="tool",
        notes="21 cm flat screwdriver: octagonal plastic handle (1150 kg/m^3), steel shaft (7850 kg/m^3); spin by the handle.",
        color=(0.9, 0.2, 0.15), rest=_LIE_DOWN,
    )


def _box_object():
    e = np.array([0.12, 0.08, 0.06])
    return [_box_part(-e / 2, e / 2, 250.0)], dict(
        friction=0.9, restitution=0.02, axis=_Z, region=_region([0, 0, 0], 0.04, 0.03), category="household",
        notes="12 x 8 x 6 cm cardboard tea box, full (effective 250 kg/m^3); exact box collider.", color=(0.3, 0.6, 0.35),
    )


def _book():
    e = np.array([0.18, 0.11, 0.025])
    return [_box_part(-e / 2, e / 2, 650.0)], dict(
        friction=0.9, restitution=0.02, axis=_Y, region=_region([0, 0, 0], 0.02, 0.05), category="household",
        notes="18 x 11 x 2.5 cm paperback (650 kg/m^3); exact box collider; flip about the spine (y).", color=(0.7, 0.2, 0.25),
    )


_BUILDERS = {
    "cube": _cube,
    "cylinder": _cylinder,
    "can": _can,
    "bottle": _bottle,
    "hammer": _hammer,
    "sword": _sword,
    "ball": _ball,
    "apple": _apple,
    "bowl": _bowl,
    "box": _box_object,
    "book": _book,
    "mug": _mug,
    "wineglass": _wineglass,
    "pencil": _pencil,
    "plate": _plate,
    "torus": _torus,
    "stapler": _stapler,
    "airplane": _airplane,
    "flower": _flower,
    "headphones": _headphones,
    "pillow": _pillow,
    "basket": _basket,
    "banana": _banana,
    "screwdriver": _screwdriver,
}

OBJECT_NAMES: tuple[str, ...] = tuple(_BUILDERS)
"""Names of the built-in procedural objects, in library order."""


# ----------------------------------------------------------------------------------------------------------
# Assembly: mass properties, centring, keypoints, validation
# ----------------------------------------------------------------------------------------------------------


def _planes(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """Outward face planes ``(normals (F, 3), offsets (F,))`` of a convex mesh: inside iff ``n.p <= d``."""
    n = np.asarray(mesh.face_normals)
    d = np.einsum("ij,ij->i", n, mesh.triangles[:, 0, :])
    return n, d


def convex_signed_distance(mesh: trimesh.Trimesh, points) -> np.ndarray:
    """Max-plane signed distance (P,) [m] of points (P, 3) to a convex mesh (exact inside, a lower bound outside)."""
    n, d = _planes(mesh)
    return (np.asarray(points) @ n.T - d).max(axis=1)


def combine_mass_properties(meshes, densities) -> tuple[float, np.ndarray, np.ndarray, float]:
    """Mass properties of closed meshes with given densities, summed.

    Args:
        meshes: Closed outward-facing meshes.
        densities: Density [kg/m^3] of each mesh.

    Returns:
        ``(mass [kg], com (3,) [m], inertia about the com (3, 3) [kg m^2], volume [m^3])``.
    """
    props = [trimesh.triangles.mass_properties(m.triangles, density=rho) for m, rho in zip(meshes, densities)]
    masses = np.array([p["mass"] for p in props])
    coms = np.array([p["center_mass"] for p in props])
    total = float(masses.sum())
    com = (masses[:, None] * coms).sum(axis=0) / total
    inertia = np.zeros((3, 3))
    for p, m, c in zip(props, masses, coms):
        dvec = c - com
        inertia += np.asarray(p["inertia"]) + m * (np.dot(dvec, dvec) * np.eye(3) - np.outer(dvec, dvec))
    return total, com, 0.5 * (inertia + inertia.T), float(sum(p["volume"] for p in props))


def farthest_point_keypoints(points, count: int = N_KEYPOINTS) -> np.ndarray:
    """Farthest-point subset (count, 3) of points (P, 3), deterministic.

    Starts from the point farthest from the centroid and greedily adds the point farthest from the set.
    """
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) <= count:
        return pts.copy()
    idx = [int(np.argmax(np.linalg.norm(pts - pts.mean(axis=0), axis=1)))]
    dist = np.linalg.norm(pts - pts[idx[0]], axis=1)
    for _ in range(count - 1):
        k = int(np.argmax(dist))
        idx.append(k)
        dist = np.minimum(dist, np.linalg.norm(pts - pts[k], axis=1))
    return pts[idx]


def surface_keypoints(visual: trimesh.Trimesh, owners=None, part_colliders=None, count: int = N_KEYPOINTS, seed: int = KEYPOINT_SEED) -> np.ndarray:
    """Keypoints (count, 3) on the outer surface of ``visual`` by farthest-point sampling.

    Args:
        visual: Surface mesh.
        owners: Optional (F,) part index of each face of ``visual``.
        part_colliders: Optional convex pieces of each part; a sample of part ``i`` that lies inside (within
            0.1 mm) a piece of another part is on a hidden interface and is discarded.
        count: Number of keypoints.
        seed: Seed of the uniform surface sampling (deterministic).
    """
    samples, faces = trimesh.sample.sample_surface(visual, 40 * count, seed=seed)
    keep = np.ones(len(samples), dtype=bool)
    if owners is not None and part_colliders is not None and len(part_colliders) > 1:
        own = np.asarray(owners)[faces]
        for j, pieces in enumerate(part_colliders):
            others = own != j
            for piece in pieces:
                keep &= ~(others & (convex_signed_distance(piece, samples) < _INTERNAL_TOL))
    return farthest_point_keypoints(samples[keep] if keep.sum() >= count else samples, count)


def _concatenate(meshes) -> tuple[trimesh.Trimesh, np.ndarray]:
    """Concatenate meshes without merging vertices; return the mesh and the (F,) owner index per face."""
    verts, faces, owners, off = [], [], [], 0
    for i, m in enumerate(meshes):
        verts.append(np.asarray(m.vertices))
        faces.append(np.asarray(m.faces) + off)
        owners.append(np.full(len(m.faces), i))
        off += len(m.vertices)
    return trimesh.Trimesh(np.vstack(verts), np.vstack(faces), process=False), np.concatenate(owners)


def _snap(x, eps: float = 1e-12) -> np.ndarray:
    """Copy of ``x`` with entries smaller than ``eps`` in magnitude set to exactly zero."""
    x = np.array(x, dtype=np.float64)
    x[np.abs(x) < eps] = 0.0
    return x


def _assemble(name: str, parts: list[_Part], info: dict) -> ObjectAsset:
    mass, com, inertia, volume = combine_mass_properties([p.mesh for p in parts], [p.density for p in parts])
    shift = -com
    meshes = [_transform(p.mesh, trans=shift) for p in parts]
    part_colliders = [[_transform(c, trans=shift) for c in p.colliders] for p in parts]
    visual, owners = _concatenate(meshes)
    colliders, prims = [], []
    for p, pcs in zip(parts, part_colliders):
        colliders += pcs
        for prim in p.primitives or [None] * len(pcs):
            if prim is not None:
                prim = dict(prim, center=_snap(np.asarray(prim["center"]) + shift).tolist())
            prims.append(prim)
    region = dict(info["region"], center=_snap(np.asarray(info["region"]["center"]) + shift).tolist())
    axis = np.asarray(info["axis"], dtype=np.float64)
    asset = ObjectAsset(
        name=name,
        visual=visual,
        colliders=colliders,
        density=mass / volume,
        mass=mass,
        com=np.zeros(3),
        inertia=_snap(inertia, 1e-15),
        keypoints=surface_keypoints(visual, owners, part_colliders),
        friction=float(info["friction"]),
        restitution=float(info["restitution"]),
        rotation_axis=axis / np.linalg.norm(axis),
        rotation_region=region,
        category=info["category"],
        notes=info.get("notes", ""),
        collider_primitives=prims,
        rest_orientation=np.asarray(info.get("rest", [0.0, 0.0, 0.0, 1.0]), dtype=np.float64),
        color=tuple(float(c) for c in info.get("color", (0.7, 0.7, 0.7))),
    )
    validate_asset(asset)
    return asset


def validate_asset(asset: ObjectAsset, mass_range: tuple[float, float] | None = MASS_RANGE, require_watertight: bool = True) -> None:
    """Check an asset's invariants; raise ``ValueError`` naming the object and the first violation.

    Checks: watertight visual with positive volume (skipped if not ``require_watertight``), convex
    watertight colliders within the hull vertex limit, mass in ``mass_range`` (skipped if ``None``), a
    symmetric positive-definite inertia satisfying the triangle inequalities, a unit rotation axis,
    :data:`N_KEYPOINTS` finite keypoints.
    """
    def fail(msg):
        raise ValueError(f"object {asset.name!r}: {msg}")

    if require_watertight and not asset.visual.is_watertight:
        fail("visual mesh is not watertight")
    if require_watertight and not asset.visual.volume > 0.0:
        fail(f"visual volume {asset.visual.volume:.3g} m^3 is not positive")
    if not asset.colliders:
        fail("no collider pieces")
    for i, c in enumerate(asset.colliders):
        if not (c.is_watertight and c.is_convex and c.volume > 0.0):
            fail(f"collider piece {i} is not a closed convex mesh")
        if len(c.vertices) > MAX_HULL_VERTICES:
            fail(f"collider piece {i} has {len(c.vertices)} > {MAX_HULL_VERTICES} vertices")
    if mass_range is not None and not (mass_range[0] <= asset.mass <= mass_range[1]):
        fail(f"mass {asset.mass:.4f} kg outside {mass_range} kg")
    inertia = np.asarray(asset.inertia)
    if not np.allclose(inertia, inertia.T, atol=1e-12):
        fail("inertia is not symmetric")
    moments = np.linalg.eigvalsh(inertia)
    if moments[0] <= 0.0:
        fail(f"inertia is not positive definite (moments {moments})")
    if moments[0] + moments[1] < moments[2] * (1.0 - 1e-6):
        fail(f"principal moments {moments} violate the triangle inequality")
    if abs(np.linalg.norm(asset.rotation_axis) - 1.0) > 1e-9:
        fail("rotation axis is not a unit vector")
    if asset.keypoints.shape != (N_KEYPOINTS, 3) or not np.all(np.isfinite(asset.keypoints)):
        fail(f"keypoints have shape {asset.keypoints.shape}, expected ({N_KEYPOINTS}, 3)")


def build_object(name: str) -> ObjectAsset:
    """Build a built-in object by name (deterministic).

    Args:
        name: One of :data:`OBJECT_NAMES`.

    Returns:
        The :class:`ObjectAsset`, centred at its centre of mass.

    Raises:
        ValueError: For an unknown name (the message lists the valid names).
    """
    builder = _BUILDERS.get(name)
    if builder is None:
        raise ValueError(f"unknown object {name!r}; valid names: {', '.join(OBJECT_NAMES)}")
    parts, info = builder()
    return _assemble(name, parts, info)
