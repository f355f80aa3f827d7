"""Hand–object penetration: how deep, and how much of, the hand's collision geometry lies inside the object.

The hand is its collision shapes in a Newton model (capsules, spheres, boxes, cylinders of the hand bodies, posed by
the bodies' transforms); the object is a closed triangle mesh in its body frame (the asset's mesh). Each hand shape
carries two fixed point sets in its own frame: surface points about ``surface_spacing`` apart (the deepest point of
a convex shape pressed into the object lies on its surface) and low-discrepancy (Halton) points inside it, one
per ``volume_spacing``³, each weighted by the shape's exact volume over their count. The object's
signed distance (negative inside) is a grid of pitch ``sdf_spacing`` over its bounds, built once from the mesh
(distance by Warp's closest-point query, inside/outside by its winding-number and ray-parity tests together) and read
by trilinear interpolation. Per frame:

* **depth** [m] = max(0, −min over all hand points of sdf): how far the deepest hand point lies inside the object;
* **volume** [m³] = the summed weights of the interior points inside the object, each counted once where hand shapes
  overlap (a point also inside an earlier shape of the hand is skipped): the hand's volume inside the object.

A shape whose centre is farther from the object than its bounding radius is skipped for that frame (the signed
distance is 1-Lipschitz), and a shape's interior points are read only where its surface points enter the object (an
object wholly inside one hand shape is not seen): 10⁴ frames of a MANO Grasp rollout take about a minute on one CPU
core. The report's arithmetic
(:func:`sequence_stats`, :func:`mean_std`) follows the paper's penetration table: per sequence the max and the mean
over frames, then mean ± std over sequences, signed negative (inside) in cm. docs/metrics.md, "Penetration".
"""

from __future__ import annotations

import dataclasses
import math

import newton
import numpy as np
import warp as wp

SPHERE, CAPSULE, BOX, CYLINDER = 0, 1, 2, 3
"""Shape kinds of :class:`HandShapes` (sizes: sphere (r, -, -), capsule (r, half length of the axis segment, -),
box (half extents), cylinder (r, half height, -); capsule and cylinder axes along the shape frame's z, as Newton's)."""

FAR = 1.0e6
"""Initial value of the per-frame minimum signed distance [m]: a frame with no hand shape near the object keeps it."""


@dataclasses.dataclass
class HandShapes:
    """The hand's collision shapes of one world, each fixed to a body."""

    body: np.ndarray
    """[S] int: body index (within the world's hand bodies) each shape is fixed to."""
    kind: np.ndarray
    """[S] int: :data:`SPHERE`, :data:`CAPSULE`, :data:`BOX` or :data:`CYLINDER`."""
    size: np.ndarray
    """[S, 3] float: the kind's sizes [m] (see :data:`SPHERE`)."""
    xform: np.ndarray
    """[S, 7] float: the shape's frame in its body's frame (p [m], q xyzw)."""
    labels: list[str] = dataclasses.field(default_factory=list)
    """Optional names of the shapes (the model's shape labels)."""


_NEWTON_KINDS = {"SPHERE": SPHERE, "CAPSULE": CAPSULE, "BOX": BOX, "CYLINDER": CYLINDER}


def hand_shapes(model, hand_bodies: int) -> HandShapes:
    """The colliding shapes of bodies ``0 .. hand_bodies - 1`` (world 0's hand) of a Newton ``model``.

    Raises:
        ValueError: a hand collider of a kind this measurement does not sample (mesh, ellipsoid, ...).
    """
    kinds = {int(getattr(newton.GeoType, k)): v for k, v in _NEWTON_KINDS.items()}
    body = model.shape_body.numpy()
    types = model.shape_type.numpy()
    flags = model.shape_flags.numpy()
    scale = model.shape_scale.numpy()
    xf = model.shape_transform.numpy()
    keep = np.flatnonzero((body >= 0) & (body < hand_bodies) & ((flags & int(newton.ShapeFlags.COLLIDE_SHAPES)) != 0))
    bad = sorted({int(types[i]) for i in keep} - set(kinds))
    if bad:
        names = [newton.GeoType(t).name for t in bad]
        raise ValueError(f"hand_shapes: hand colliders of type {', '.join(names)} are not sampled (sphere, capsule, box, cylinder are)")
    size = np.zeros((len(keep), 3), dtype=np.float64)
    kind = np.array([kinds[int(types[i])] for i in keep], dtype=np.int32)
    for k, i in enumerate(keep):
        s = scale[i]
        size[k] = (s[0], 0.0, 0.0) if kind[k] == SPHERE else (s[0], s[1], 0.0) if kind[k] in (CAPSULE, CYLINDER) else s[:3]
    labels = [str(model.shape_label[i]) for i in keep] if getattr(model, "shape_label", None) is not None else []
    return HandShapes(body=body[keep].astype(np.int32), kind=kind, size=size, xform=xf[keep].astype(np.float64), labels=labels)


# ---------------------------------------------------------------------------------------------------------
# point sets of one shape, in its frame
# ---------------------------------------------------------------------------------------------------------
def _fibonacci_sphere(n: int) -> np.ndarray:
    """[n, 3] nearly uniform unit vectors (Fibonacci lattice)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = math.pi * (3.0 - math.sqrt(5.0)) * i
    r = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _ring(radius: float, spacing: float) -> np.ndarray:
    n = max(int(math.ceil(2.0 * math.pi * radius / spacing)), 3)
    a = 2.0 * math.pi * np.arange(n) / n
    return np.stack([radius * np.cos(a), radius * np.sin(a)], axis=1)


def _disc(radius: float, spacing: float) -> np.ndarray:
    """[n, 2] points of a disc: concentric rings ``spacing`` apart out to the rim, and the centre."""
    rings = [np.zeros((1, 2))]
    m = max(int(math.ceil(radius / spacing)), 1)
    rings += [_ring(radius * k / m, spacing) for k in range(1, m + 1)]
    return np.concatenate(rings)


def _grid_face(h0: float, h1: float, spacing: float) -> np.ndarray:
    u = np.linspace(-h0, h0, max(int(math.ceil(2.0 * h0 / spacing)), 1) + 1)
    v = np.linspace(-h1, h1, max(int(math.ceil(2.0 * h1 / spacing)), 1) + 1)
    return np.stack(np.meshgrid(u, v, indexing="ij"), axis=-1).reshape(-1, 2)


def surface_points(kind: int, size, spacing: float) -> np.ndarray:
    """[n, 3] points on the surface of a shape (its frame), about ``spacing`` [m] apart, edges and rims included."""
    r, hh = float(size[0]), float(size[1])
    if kind == SPHERE:
        return r * _fibonacci_sphere(max(int(math.ceil(4.0 * math.pi * r * r / spacing**2)), 8))
    if kind == CAPSULE:
        cap = r * _fibonacci_sphere(max(int(math.ceil(4.0 * math.pi * r * r / spacing**2)), 8))
        top, bottom = cap[cap[:, 2] >= 0.0] + (0.0, 0.0, hh), cap[cap[:, 2] < 0.0] - (0.0, 0.0, hh)
        ring = _ring(r, spacing)
        zs = np.linspace(-hh, hh, max(int(math.ceil(2.0 * hh / spacing)), 1) + 1)
        side = np.concatenate([np.column_stack([ring, np.full(len(ring), z)]) for z in zs])
        return np.concatenate([top, bottom, side])
    if kind == CYLINDER:
        ring = _ring(r, spacing)
        zs = np.linspace(-hh, hh, max(int(math.ceil(2.0 * hh / spacing)), 1) + 1)
        side = np.concatenate([np.column_stack([ring, np.full(len(ring), z)]) for z in zs])
        disc = _disc(r, spacing)
        caps = [np.column_stack([disc, np.full(len(disc), z)]) for z in (-hh, hh)]
        return np.concatenate([side, *caps])
    if kind == BOX:
        h = np.asarray(size, dtype=np.float64)
        faces = []
        for ax in range(3):
            u, v = [a for a in range(3) if a != ax]
            g = _grid_face(h[u], h[v], spacing)
            for sign in (-1.0, 1.0):
                p = np.zeros((len(g), 3))
                p[:, u], p[:, v], p[:, ax] = g[:, 0], g[:, 1], sign * h[ax]
                faces.append(p)
        return np.concatenate(faces)
    raise ValueError(f"surface_points: unknown shape kind {kind}")


def shape_volume(kind: int, size) -> float:
    """The exact volume of a shape [m³]."""
    r, hh = float(size[0]), float(size[1])
    if kind == SPHERE:
        return 4.0 / 3.0 * math.pi * r**3
    if kind == CAPSULE:
        return math.pi * r * r * 2.0 * hh + 4.0 / 3.0 * math.pi * r**3
    if kind == CYLINDER:
        return math.pi * r * r * 2.0 * hh
    if kind == BOX:
        return 8.0 * float(np.prod(size))
    raise ValueError(f"shape_volume: unknown shape kind {kind}")


def inside_shape_np(kind: int, size, p: np.ndarray) -> np.ndarray:
    """[n] bool: points [n, 3] (shape frame) inside the shape (NumPy twin of the kernel's test)."""
    r, hh = float(size[0]), float(size[1])
    if kind == SPHERE:
        return np.einsum("ij,ij->i", p, p) <= r * r
    if kind == CAPSULE:
        q = p.copy()
        q[:, 2] -= np.clip(p[:, 2], -hh, hh)
        return np.einsum("ij,ij->i", q, q) <= r * r
    if kind == CYLINDER:
        return (p[:, 0] ** 2 + p[:, 1] ** 2 <= r * r) & (np.abs(p[:, 2]) <= hh)
    if kind == BOX:
        return np.all(np.abs(p) <= np.asarray(size)[None], axis=1)
    raise ValueError(f"inside_shape_np: unknown shape kind {kind}")


def halton(n: int, bases=(2, 3, 5)) -> np.ndarray:
    """[n, len(bases)] the first ``n`` points (from index 1) of the Halton sequence in [0, 1)^d."""
    out = np.zeros((n, len(bases)))
    for d, b in enumerate(bases):
        i = np.arange(1, n + 1)
        f = 1.0
        while np.any(i > 0):
            f /= b
            out[:, d] += f * (i % b)
            i //= b
    return out


def interior_points(kind: int, size, spacing: float) -> np.ndarray:
    """[n, 3] low-discrepancy (Halton) points inside a shape (its frame), one per ``spacing``³ of its volume.

    Unlike a regular grid, whose layers alias with a flat face (a slab of points enters the object at once), the
    count of these points inside a region converges to its volume share as n grows, at every depth."""
    r, hh = float(size[0]), float(size[1])
    ext = np.asarray({SPHERE: (r, r, r), CAPSULE: (r, r, r + hh), CYLINDER: (r, r, hh)}.get(kind, tuple(size)), dtype=np.float64)
    want = max(int(math.ceil(shape_volume(kind, size) / spacing**3)), 8)
    box = 8.0 * float(np.prod(ext))
    n = int(math.ceil(want * box / shape_volume(kind, size))) + 16
    p = (2.0 * halton(n) - 1.0) * ext
    return p[inside_shape_np(kind, size, p)]


# ---------------------------------------------------------------------------------------------------------
# kernels
# ---------------------------------------------------------------------------------------------------------
@wp.func
def _inside_shape(kind: int, size: wp.vec3, p: wp.vec3) -> bool:
    if kind == 0:
        return wp.dot(p, p) <= size[0] * size[0]
    if kind == 1:
        q = wp.vec3(p[0], p[1], p[2] - wp.clamp(p[2], -size[1], size[1]))
        return wp.dot(q, q) <= size[0] * size[0]
    if kind == 3:
        return p[0] * p[0] + p[1] * p[1] <= size[0] * size[0] and wp.abs(p[2]) <= size[1]
    return wp.abs(p[0]) <= size[0] and wp.abs(p[1]) <= size[1] and wp.abs(p[2]) <= size[2]


@wp.struct
class SdfGrid:
    """A signed distance field [m] on a regular grid of the object frame: node (i, j, k) at ``origin`` + (i, j, k) / ``inv_h``."""

    values: wp.array3d(dtype=float)
    origin: wp.vec3
    inv_h: float


@wp.func
def _grid_sdf(grid: SdfGrid, p: wp.vec3) -> float:
    """Trilinear signed distance at ``p`` (object frame); outside the grid a lower bound (distance to the grid box)."""
    sdf, inv_h = grid.values, grid.inv_h
    u = (p - grid.origin) * inv_h
    nx, ny, nz = sdf.shape[0], sdf.shape[1], sdf.shape[2]
    hi = wp.vec3(float(nx - 1), float(ny - 1), float(nz - 1))
    c = wp.vec3(wp.clamp(u[0], 0.0, hi[0]), wp.clamp(u[1], 0.0, hi[1]), wp.clamp(u[2], 0.0, hi[2]))
    outside = wp.length(u - c) / inv_h
    i = wp.min(int(wp.floor(c[0])), nx - 2)
    j = wp.min(int(wp.floor(c[1])), ny - 2)
    k = wp.min(int(wp.floor(c[2])), nz - 2)
    fx, fy, fz = c[0] - float(i), c[1] - float(j), c[2] - float(k)
    c00 = wp.lerp(sdf[i, j, k], sdf[i + 1, j, k], fx)
    c10 = wp.lerp(sdf[i, j + 1, k], sdf[i + 1, j + 1, k], fx)
    c01 = wp.lerp(sdf[i, j, k + 1], sdf[i + 1, j, k + 1], fx)
    c11 = wp.lerp(sdf[i, j + 1, k + 1], sdf[i + 1, j + 1, k + 1], fx)
    d = wp.lerp(wp.lerp(c00, c10, fy), wp.lerp(c01, c11, fy), fz)
    return d + outside


@wp.func
def _inside_votes(mesh: wp.uint64, p: wp.vec3, max_dist: float) -> int:
    """Votes for "inside" of the winding-number and the ray-parity tests at ``p`` (0, 1 or 2)."""
    w = wp.mesh_query_point_sign_winding_number(mesh, p, max_dist)
    r = wp.mesh_query_point_sign_parity(mesh, p, max_dist)
    return int(w.result and w.sign < 0.0) + int(r.result and r.sign < 0.0)


@wp.kernel(enable_backward=False)
def mesh_sdf_grid_kernel(
    # Model:
    mesh: wp.uint64,
    origin: wp.vec3,
    spacing: float,
    max_dist: float,
    # Data out:
    sdf_out: wp.array3d[float],
):
    i, j, k = wp.tid()
    p = origin + spacing * wp.vec3(float(i), float(j), float(k))
    q = wp.mesh_query_point_no_sign(mesh, p, max_dist)
    d = max_dist
    if q.result:
        d = wp.length(p - wp.mesh_eval_position(mesh, q.face, q.u, q.v))
    # inside/outside: the winding number and ray parity agree almost everywhere; both can fail on a point that lines
    # up exactly with mesh vertices (seen on the bottle's grid), so a disagreement is settled by two jittered points
    votes = _inside_votes(mesh, p, max_dist)
    inside = votes == 2
    if votes == 1:  # 3 or more of 6 votes
        e = 1.0e-3 * spacing
        votes = votes + _inside_votes(mesh, p + wp.vec3(0.37 * e, 0.61 * e, 0.83 * e), max_dist)
        votes = votes + _inside_votes(mesh, p - wp.vec3(0.71 * e, 0.29 * e, 0.53 * e), max_dist)
        inside = votes >= 3
    if inside:
        d = -d
    sdf_out[i, j, k] = d


@wp.kernel(enable_backward=False)
def shape_frames_kernel(
    # Model:
    shape_body: wp.array[int],
    shape_xform: wp.array[wp.transform],
    shape_reach: wp.array[float],
    grid: SdfGrid,
    slack: float,
    # Data in:
    hand_body_q_in: wp.array2d[wp.transform],
    obj_q_in: wp.array[wp.transform],
    # Data out:
    shape_in_obj_out: wp.array2d[wp.transform],
    active_out: wp.array2d[int],
):
    f, s = wp.tid()
    x = wp.transform_inverse(obj_q_in[f]) * hand_body_q_in[f, shape_body[s]] * shape_xform[s]
    shape_in_obj_out[f, s] = x
    # a shape can reach inside only if its centre is nearer the surface than its bounding radius (sdf is 1-Lipschitz)
    active_out[f, s] = int(_grid_sdf(grid, wp.transform_get_translation(x)) < shape_reach[s] + slack)


@wp.kernel(enable_backward=False)
def surface_depth_kernel(
    # Model:
    sample_shape: wp.array[int],
    sample_local: wp.array[wp.vec3],
    grid: SdfGrid,
    # Data in:
    shape_in_obj_in: wp.array2d[wp.transform],
    active_in: wp.array2d[int],
    # Data out:
    shape_min_sdf_out: wp.array2d[float],
):
    f, i = wp.tid()
    s = sample_shape[i]
    if active_in[f, s] == 0:
        return
    p = wp.transform_point(shape_in_obj_in[f, s], sample_local[i])
    wp.atomic_min(shape_min_sdf_out, f, s, _grid_sdf(grid, p))


@wp.kernel(enable_backward=False)
def interior_volume_kernel(
    # Model:
    sample_shape: wp.array[int],
    sample_local: wp.array[wp.vec3],
    sample_weight: wp.array[float],
    shape_kind: wp.array[int],
    shape_size: wp.array[wp.vec3],
    grid: SdfGrid,
    # Data in:
    shape_in_obj_in: wp.array2d[wp.transform],
    shape_min_sdf_in: wp.array2d[float],
    # Data out:
    min_sdf_out: wp.array[float],
    volume_out: wp.array[float],
):
    f, i = wp.tid()
    s = sample_shape[i]
    # a shape none of whose surface points is inside the object has no interior point inside it either (unless the
    # whole object fits inside the shape)
    if shape_min_sdf_in[f, s] >= 0.0:
        return
    p = wp.transform_point(shape_in_obj_in[f, s], sample_local[i])
    d = _grid_sdf(grid, p)
    if d >= 0.0:
        return
    wp.atomic_min(min_sdf_out, f, d)
    # the union of the hand's shapes: a point also inside an earlier penetrating shape is that shape's
    for j in range(s):
        if shape_min_sdf_in[f, j] < 0.0:
            if _inside_shape(shape_kind[j], shape_size[j], wp.transform_point(wp.transform_inverse(shape_in_obj_in[f, j]), p)):
                return
    wp.atomic_add(volume_out, f, sample_weight[i])


@wp.kernel(enable_backward=False)
def probe_sdf_kernel(
    # Model:
    grid: SdfGrid,
    # Data in:
    points_in: wp.array[wp.vec3],
    # Data out:
    sdf_out: wp.array[float],
):
    i = wp.tid()
    sdf_out[i] = _grid_sdf(grid, points_in[i])


# ---------------------------------------------------------------------------------------------------------
# the measurement
# ---------------------------------------------------------------------------------------------------------
class PenetrationMeter:
    """Per-frame penetration depth and volume of a hand's collision shapes in an object mesh.

    Args:
        shapes: the hand's collision shapes (:func:`hand_shapes`).
        vertices: [V, 3] the object's closed mesh in its body frame [m].
        faces: [T, 3] its triangles.
        surface_spacing: distance between surface points of a hand shape [m] (depth resolution).
        volume_spacing: pitch of the interior points of a hand shape [m] (volume resolution).
        sdf_spacing: pitch of the object's signed-distance grid [m].
        device: Warp device.
    """

    def __init__(self, shapes: HandShapes, vertices, faces, surface_spacing: float = 1.0e-3, volume_spacing: float = 1.0e-3,
                 sdf_spacing: float = 1.0e-3, device: str = "cpu"):
        self.shapes = shapes
        self.device = device
        self.spacing = {"surface_m": surface_spacing, "volume_m": volume_spacing, "sdf_m": sdf_spacing}
        kinds, sizes = shapes.kind, shapes.size
        surf, inner, reach = [], [], []
        for k, size in zip(kinds, sizes):
            surf.append(surface_points(int(k), size, surface_spacing))
            inner.append(interior_points(int(k), size, volume_spacing))
            reach.append(float(np.max(np.linalg.norm(surf[-1], axis=1))))
        f32 = np.float32
        self.num_surface = int(sum(len(x) for x in surf))
        self.num_interior = int(sum(len(x) for x in inner))
        self.num_samples = self.num_surface + self.num_interior
        self.surface_shape = wp.array(np.concatenate([np.full(len(x), s) for s, x in enumerate(surf)]).astype(np.int32), dtype=int, device=device)
        self.surface_local = wp.array(np.concatenate(surf).astype(f32), dtype=wp.vec3, device=device)
        self.interior_shape = wp.array(np.concatenate([np.full(len(x), s) for s, x in enumerate(inner)]).astype(np.int32), dtype=int, device=device)
        self.interior_local = wp.array(np.concatenate(inner).astype(f32), dtype=wp.vec3, device=device)
        weights = [np.full(len(x), shape_volume(int(k), size) / len(x)) for x, k, size in zip(inner, kinds, sizes)]
        self.interior_weight = wp.array(np.concatenate(weights).astype(f32), dtype=float, device=device)
        self.shape_body = wp.array(shapes.body.astype(np.int32), dtype=int, device=device)
        self.shape_kind = wp.array(kinds.astype(np.int32), dtype=int, device=device)
        self.shape_size = wp.array(sizes.astype(f32), dtype=wp.vec3, device=device)
        self.shape_xform = wp.array(shapes.xform.astype(f32), dtype=wp.transform, device=device)
        self.shape_reach = wp.array(np.asarray(reach, dtype=f32), dtype=float, device=device)
        self.hand_bodies = int(shapes.body.max()) + 1 if len(shapes.body) else 0
        self._build_sdf(np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int32), sdf_spacing)

    def _build_sdf(self, vertices: np.ndarray, faces: np.ndarray, h: float) -> None:
        margin = 4.37 * h  # a fraction of h off the vertices' round coordinates (built objects have them)
        lo, hi = vertices.min(0) - margin, vertices.max(0) + margin
        dims = tuple(int(math.ceil(e / h)) + 1 for e in hi - lo)
        mesh = wp.Mesh(points=wp.array(vertices.astype(np.float32), dtype=wp.vec3, device=self.device),
                       indices=wp.array(faces.reshape(-1), dtype=int, device=self.device))
        self.grid = SdfGrid()
        self.grid.values = wp.zeros(dims, dtype=float, device=self.device)
        self.grid.origin = wp.vec3(*lo.astype(np.float32))
        self.grid.inv_h = 1.0 / h
        wp.launch(mesh_sdf_grid_kernel, dim=dims, inputs=[mesh.id, self.grid.origin, float(h), float(np.linalg.norm(hi - lo))],
                  outputs=[self.grid.values], device=self.device)
        # a distance field changes by at most the node spacing between neighbours: a wrong inside/outside sign
        # (an open or self-intersecting mesh) breaks that
        g = self.grid.values.numpy()
        jump = max(float(np.abs(np.diff(g, axis=a)).max()) for a in range(3))
        if jump > 1.01 * h + 1e-6:
            raise ValueError(f"PenetrationMeter: the object's signed distance jumps by {jump:.4g} m between grid nodes {h:.4g} m apart: "
                             "is its mesh closed and consistently oriented?")

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """[n] the grid's signed distance [m] at points [n, 3] of the object frame (negative inside)."""
        pts = wp.array(np.asarray(points, dtype=np.float32).reshape(-1, 3), dtype=wp.vec3, device=self.device)
        out = wp.zeros(pts.shape[0], dtype=float, device=self.device)
        wp.launch(probe_sdf_kernel, dim=pts.shape[0], inputs=[self.grid, pts], outputs=[out], device=self.device)
        return out.numpy().astype(np.float64)

    def measure(self, hand_body_q: np.ndarray, obj_q: np.ndarray, per_shape: bool = False, chunk_frames: int | None = None):
        """Penetration of ``F`` frames.

        Args:
            hand_body_q: [F, H, 7] the hand bodies' poses (p [m], q xyzw), any common frame (e.g. world).
            obj_q: [F, 7] the object body's pose in that frame.
            per_shape: also return each shape's depth.
            chunk_frames: frames per kernel launch (default: as many as keep a launch under 2³⁰ threads).

        Returns:
            depth [F] [m] (≥ 0), volume [F] [m³] and, with ``per_shape``, the depth of each shape's surface points
            [F, S] [m] (≥ 0).
        """
        hand_body_q = np.asarray(hand_body_q, dtype=np.float32)
        obj_q = np.asarray(obj_q, dtype=np.float32)
        if hand_body_q.ndim != 3 or hand_body_q.shape[1] < self.hand_bodies or hand_body_q.shape[2] != 7:
            raise ValueError(f"measure: hand_body_q must be [F, >= {self.hand_bodies}, 7], got {hand_body_q.shape}")
        if obj_q.shape != (hand_body_q.shape[0], 7):
            raise ValueError(f"measure: obj_q must be [{hand_body_q.shape[0]}, 7], got {obj_q.shape}")
        n, s = hand_body_q.shape[0], len(self.shapes.kind)
        chunk = int(chunk_frames or max(1, (1 << 30) // max(self.num_surface, self.num_interior, 1)))
        depth, volume, shape_depth = np.zeros(n), np.zeros(n), np.zeros((n, s))
        for lo in range(0, n, chunk):
            hb = wp.array(hand_body_q[lo : lo + chunk], dtype=wp.transform, device=self.device)
            oq = wp.array(obj_q[lo : lo + chunk], dtype=wp.transform, device=self.device)
            m = hb.shape[0]
            frames = wp.zeros((m, s), dtype=wp.transform, device=self.device)
            active = wp.zeros((m, s), dtype=int, device=self.device)
            wp.launch(shape_frames_kernel, dim=(m, s), inputs=[self.shape_body, self.shape_xform, self.shape_reach, self.grid,
                                                               1.0 / self.grid.inv_h, hb, oq], outputs=[frames, active], device=self.device)
            shape_min = wp.full((m, s), FAR, dtype=float, device=self.device)
            wp.launch(surface_depth_kernel, dim=(m, self.num_surface), inputs=[self.surface_shape, self.surface_local, self.grid, frames, active],
                      outputs=[shape_min], device=self.device)
            min_sdf = wp.full(m, FAR, dtype=float, device=self.device)
            vol = wp.zeros(m, dtype=float, device=self.device)
            wp.launch(interior_volume_kernel, dim=(m, self.num_interior),
                      inputs=[self.interior_shape, self.interior_local, self.interior_weight, self.shape_kind, self.shape_size, self.grid,
                              frames, shape_min], outputs=[min_sdf, vol], device=self.device)
            per = shape_min.numpy().astype(np.float64)
            deepest = np.minimum(per.min(axis=1), min_sdf.numpy())
            depth[lo : lo + m] = np.maximum(-deepest, 0.0)
            volume[lo : lo + m] = vol.numpy()
            shape_depth[lo : lo + m] = np.maximum(-per, 0.0)
        return (depth, volume, shape_depth) if per_shape else (depth, volume)


# ---------------------------------------------------------------------------------------------------------
# the report's arithmetic (the paper's penetration table)
# ---------------------------------------------------------------------------------------------------------
def sequence_stats(per_frame: np.ndarray) -> tuple[float, float]:
    """(max, mean) over the frames of one sequence of a per-frame quantity (depth or volume)."""
    x = np.asarray(per_frame, dtype=np.float64)
    return float(x.max()), float(x.mean())


def mean_std(values) -> tuple[float, float]:
    """(mean, population std) over sequences."""
    x = np.asarray(values, dtype=np.float64)
    return float(x.mean()), float(x.std())


def table_row(depths: list[np.ndarray], volumes: list[np.ndarray] | None = None) -> dict:
    """The paper's row of a set of sequences: per sequence the max and the mean over frames, then mean ± std over
    sequences; depths [m] → signed cm (negative = inside), volumes [m³] → cm³.

    Args:
        depths: per sequence, [T] depth per frame [m] (≥ 0).
        volumes: per sequence, [T] volume per frame [m³].
    """
    seq = np.array([sequence_stats(d) for d in depths])
    row = {"sequences": len(depths), "frames": int(sum(len(d) for d in depths))}
    for key, col in (("max_cm", 0), ("avg_cm", 1)):
        mean, std = mean_std(seq[:, col])
        row[key] = [-100.0 * mean, 100.0 * std]  # signed as the paper: negative = inside; the std stays positive
    if volumes is not None:
        sv = np.array([sequence_stats(v) for v in volumes])
        row["max_volume_cm3"] = [1.0e6 * v for v in mean_std(sv[:, 0])]
        row["avg_volume_cm3"] = [1.0e6 * v for v in mean_std(sv[:, 1])]
    return row
