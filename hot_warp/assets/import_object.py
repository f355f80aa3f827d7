"""Import a user mesh as an object asset (USD + sidecar JSON), like the built-in objects.

Supported inputs: ``.obj .stl .ply .off .glb .gltf`` (read with trimesh; a scene is merged into one mesh with
its node transforms applied) and ``.usd .usda .usdc`` (every visible Mesh prim that is not a collider and not
``guide`` purpose, in the stage's units and up axis, converted to metres and z-up; a file with only collider
meshes uses those).

The mesh is repaired (merged vertices, degenerate faces dropped, consistent outward normals, small holes
filled), scaled, centred at its centre of mass, convex-decomposed (CoACD when the optional ``coacd`` package is
installed, else one convex hull with a warning), given keypoints, a rotation axis (the long principal axis)
and a resting orientation (the most stable convex-hull facet down), and written with
:func:`~hot_warp.assets.object_usd.write_object_usd`.

CLI::

    python -m hot_warp.assets import-object mesh.obj --name my_mug --scale 0.001 --density 2200
"""

from __future__ import annotations

import hashlib
import os
import re
import warnings

import numpy as np
import trimesh
from pxr import Usd, UsdGeom, UsdPhysics

from ..rotations import quat_between
from .errors import AssetError
from .objects import (
    MAX_HULL_VERTICES,
    MASS_RANGE,
    ObjectAsset,
    combine_mass_properties,
    farthest_point_keypoints,
    surface_keypoints,
    validate_asset,
)
from .object_usd import objects_dir, write_object_usd

MESH_EXTENSIONS = (".obj", ".stl", ".ply", ".off", ".glb", ".gltf")
USD_EXTENSIONS = (".usd", ".usda", ".usdc")
SUPPORTED_EXTENSIONS = MESH_EXTENSIONS + USD_EXTENSIONS
DEFAULT_DENSITY = 700.0
"""Density [kg/m^3] used when neither ``density`` nor ``mass`` is given (wood / dense plastic)."""
MIN_VOLUME = 1.0e-9
"""Volumes below this [m^3] (1 mm^3) count as no volume."""
_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]{0,63}$")


def _load_trimesh(path: str) -> trimesh.Trimesh:
    try:
        loaded = trimesh.load(path, force="mesh")
    except Exception as e:  # noqa: BLE001 -- trimesh raises many types for corrupt files
        raise AssetError(f"{path}: unreadable mesh ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else 'no detail'})") from e
    if isinstance(loaded, trimesh.Scene):
        geoms = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)]
        loaded = trimesh.util.concatenate(geoms) if geoms else trimesh.Trimesh()
    if not isinstance(loaded, trimesh.Trimesh):
        raise AssetError(f"{path}: no triangle mesh in the file (got {type(loaded).__name__})")
    return loaded


def _load_usd(path: str) -> trimesh.Trimesh:
    try:
        stage = Usd.Stage.Open(path)
    except Exception as e:  # noqa: BLE001 -- pxr raises Tf.ErrorException
        raise AssetError(f"{path}: unreadable USD ({str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__})") from e
    if stage is None:
        raise AssetError(f"{path}: unreadable USD")
    meters = UsdGeom.GetStageMetersPerUnit(stage) or 1.0
    up = UsdGeom.GetStageUpAxis(stage)
    cache = UsdGeom.XformCache()
    chosen, fallback = [], []
    for prim in stage.Traverse(Usd.TraverseInstanceProxies()):
        if not prim.IsA(UsdGeom.Mesh):
            continue
        img = UsdGeom.Imageable(prim)
        (fallback if prim.HasAPI(UsdPhysics.CollisionAPI) or img.ComputePurpose() in (UsdGeom.Tokens.guide, UsdGeom.Tokens.proxy)
         or img.ComputeVisibility() == UsdGeom.Tokens.invisible else chosen).append(prim)
    verts, faces, off = [], [], 0
    for prim in chosen or fallback:
        mesh = UsdGeom.Mesh(prim)
        pts = mesh.GetPointsAttr().Get()
        counts = mesh.GetFaceVertexCountsAttr().Get()
        idx = mesh.GetFaceVertexIndicesAttr().Get()
        if not pts or not counts or not idx:
            continue
        pts = np.asarray(pts, dtype=np.float64)
        idx = np.asarray(idx, dtype=np.int64)
        world = np.array(cache.GetLocalToWorldTransform(prim)).T
        tri, o = [], 0
        for c in counts:
            tri += [(idx[o], idx[o + k], idx[o + k + 1]) for k in range(1, c - 1)]
            o += c
        if not tri:
            continue
        verts.append(pts @ world[:3, :3].T + world[:3, 3])
        faces.append(np.asarray(tri, dtype=np.int64) + off)
        off += len(pts)
    if not verts:
        raise AssetError(f"{path}: no Mesh prims with faces in the stage")
    v = np.vstack(verts) * meters
    if up == UsdGeom.Tokens.y:
        v = v @ np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]).T
    return trimesh.Trimesh(v, np.vstack(faces), process=True)


def load_mesh(path: str, scale: float = 1.0) -> trimesh.Trimesh:
    """Read a mesh file as one repaired triangle mesh in metres (z-up).

    Args:
        path: Mesh file (see :data:`SUPPORTED_EXTENSIONS`).
        scale: Uniform scale applied after loading (e.g. 0.001 for a file in millimetres).

    Raises:
        AssetError: Missing file, unsupported extension, unreadable or empty mesh, non-positive scale.
    """
    if not os.path.exists(path):
        raise AssetError(f"{path}: no such file")
    if not os.path.isfile(path):
        raise AssetError(f"{path}: not a regular file")
    ext = os.path.splitext(path)[1].lower()
    if ext not in SUPPORTED_EXTENSIONS:
        raise AssetError(f"{path}: unsupported extension {ext or '(none)'!r} (supported: {' '.join(SUPPORTED_EXTENSIONS)})")
    if not (np.isfinite(scale) and scale > 0.0):
        raise AssetError(f"{path}: scale must be positive, got {scale}")
    with np.errstate(invalid="ignore", divide="ignore"):  # trimesh divides by a zero volume on flat input
        return _repair(path, _load_usd(path) if ext in USD_EXTENSIONS else _load_trimesh(path), scale)


def _repair(path: str, mesh: trimesh.Trimesh, scale: float) -> trimesh.Trimesh:
    if len(mesh.faces) == 0 or len(mesh.vertices) < 3:
        raise AssetError(f"{path}: the mesh is empty (no triangles)")
    if not np.all(np.isfinite(mesh.vertices)):
        raise AssetError(f"{path}: the mesh has non-finite vertex coordinates")
    mesh = trimesh.Trimesh(np.asarray(mesh.vertices, dtype=np.float64) * scale, np.asarray(mesh.faces), process=True)
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) == 0:
        raise AssetError(f"{path}: the mesh has only degenerate triangles (no area)")
    trimesh.repair.fix_normals(mesh)
    if not mesh.is_watertight:
        trimesh.repair.fill_holes(mesh)
    return mesh


def _hull_pieces(mesh: trimesh.Trimesh, use_coacd, max_hulls: int, path: str) -> list[trimesh.Trimesh]:
    coacd = None
    if use_coacd is not False:
        try:
            import coacd  # noqa: PLC0415  (coacd: optional, the import extra)
        except ImportError:
            if use_coacd:
                raise AssetError(f"{path}: use_coacd=True but the optional 'coacd' package is not installed (pip install coacd)") from None
    if coacd is None or not mesh.is_watertight:
        why = "the optional 'coacd' package is not installed" if coacd is None else "the mesh is not watertight"
        if use_coacd is not False:
            warnings.warn(f"{path}: {why}; using a single convex hull as the collider (concave parts are filled)", RuntimeWarning, stacklevel=3)
        return [_limit_hull(mesh.convex_hull)]
    if hasattr(coacd, "set_log_level"):
        coacd.set_log_level("error")
    parts = coacd.run_coacd(coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)), threshold=0.05, max_convex_hull=max_hulls, seed=0)
    pieces = [_limit_hull(trimesh.convex.convex_hull(np.asarray(v))) for v, _ in parts if len(v) >= 4]
    return [p for p in pieces if p.volume > 0.0] or [_limit_hull(mesh.convex_hull)]


def _limit_hull(hull: trimesh.Trimesh) -> trimesh.Trimesh:
    """A convex hull with at most :data:`MAX_HULL_VERTICES` vertices (farthest-point subset if larger)."""
    if len(hull.vertices) <= MAX_HULL_VERTICES:
        return hull
    return trimesh.convex.convex_hull(farthest_point_keypoints(np.asarray(hull.vertices), MAX_HULL_VERTICES))


def _rest_direction(hull: trimesh.Trimesh) -> np.ndarray:
    """Outward normal (3,) of the convex-hull facet the object rests on most stably (COM at the origin).

    Every facet (group of coplanar hull faces) the centre of mass projects into is a static resting pose;
    the chosen one maximises the tipping margin: the in-plane distance from the projected centre of mass to
    the facet's boundary divided by the height of the centre of mass above the facet.
    """
    groups = [np.asarray(f) for f in hull.facets]
    grouped = set(np.concatenate(groups).tolist()) if groups else set()
    groups += [np.array([i]) for i in range(len(hull.faces)) if i not in grouped]
    best, best_normal = -np.inf, hull.face_normals[0]
    for faces in groups:
        normal = hull.face_normals[faces[0]]
        tris = hull.triangles[faces]
        height = float(np.dot(normal, tris[0, 0]))
        if height <= 0.0:
            continue
        all_edges = np.sort(hull.faces[faces][:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        pairs = all_edges[trimesh.grouping.group_rows(all_edges, require_count=1)]  # the facet's boundary
        centroid = tris.reshape(-1, 3).mean(axis=0)
        foot = height * normal  # the COM (origin) projected onto the facet plane
        a, b = hull.vertices[pairs[:, 0]], hull.vertices[pairs[:, 1]]
        out = np.cross(b - a, normal)
        out /= np.linalg.norm(out, axis=1, keepdims=True)
        out[np.einsum("ij,ij->i", out, centroid - a) > 0.0] *= -1.0
        margin = -float(np.max(np.einsum("ij,ij->i", out, foot - a)))
        score = round(margin / height, 9)
        if score > best:
            best, best_normal = score, normal
    return np.asarray(best_normal, dtype=np.float64)


def import_object(
    path: str,
    name: str,
    out_dir: str | None = None,
    density: float | None = None,
    scale: float = 1.0,
    mass: float | None = None,
    friction: float = 0.9,
    restitution: float = 0.05,
    category: str = "imported",
    use_coacd: bool | None = None,
    max_hulls: int = 16,
) -> str:
    """Import a mesh file as an object asset and write ``out_dir/<name>.usda`` + ``<name>.json``.

    Args:
        path: Input file: ``.obj .stl .ply .off .glb .gltf .usd .usda .usdc``.
        name: Asset name: letters, digits and underscores, not starting with a digit, at most 64 characters.
        out_dir: Output directory (default ``ASSETS_DIR/objects``).
        density: Density [kg/m^3] (default :data:`DEFAULT_DENSITY`); mutually exclusive with ``mass``.
        scale: Uniform scale to metres (0.001 for millimetres). A largest extent over 5 m or under 5 mm
            after scaling triggers a units warning (the scale is honoured as given).
        mass: Total mass [kg]; sets the density from the volume.
        friction: Coulomb friction coefficient.
        restitution: Coefficient of restitution.
        category: Category string stored in the metadata.
        use_coacd: ``None``: CoACD if installed, else one hull with a warning; ``True``: require CoACD;
            ``False``: one convex hull, silently.
        max_hulls: Most convex pieces CoACD may produce.

    Returns:
        Path of the written ``.usda``.

    Raises:
        AssetError: Missing file, unsupported extension, unreadable or empty mesh, a mesh with no volume
            (a flat or open surface), an invalid name, or invalid density/mass/scale.
    """
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise AssetError(f"{path}: invalid object name {name!r} (letters, digits and '_', not starting with a digit, <= 64 chars)")
    if density is not None and mass is not None:
        raise AssetError(f"{path}: give density or mass, not both")
    for label, value in (("density", density), ("mass", mass)):
        if value is not None and not (np.isfinite(value) and value > 0.0):
            raise AssetError(f"{path}: {label} must be positive, got {value}")
    mesh = load_mesh(path, scale)
    extent = float(np.max(mesh.extents))
    if extent > 5.0:
        warnings.warn(f"{path}: largest extent is {extent:.3g} m after scale={scale}; if the file is in millimetres pass scale=0.001 "
                      "(centimetres: 0.01)", RuntimeWarning, stacklevel=2)
    elif extent < 0.005:
        warnings.warn(f"{path}: largest extent is {extent:.3g} m after scale={scale}; if the file is in metres-but-tiny or "
                      "another unit, fix the scale", RuntimeWarning, stacklevel=2)

    solid = mesh
    with np.errstate(invalid="ignore", divide="ignore"):
        closed = mesh.is_watertight and abs(mesh.volume) >= MIN_VOLUME
    if not closed:
        try:
            with np.errstate(invalid="ignore", divide="ignore"):
                hull = mesh.convex_hull
                hull_volume = float(hull.volume)
        except Exception:  # noqa: BLE001 -- qhull fails on flat (coplanar) input
            hull_volume = 0.0
        if hull_volume < MIN_VOLUME:
            kind = "a flat or open surface" if not mesh.is_watertight else "a closed surface enclosing no volume"
            raise AssetError(f"{path}: the mesh has no volume ({kind}; volume {max(hull_volume, 0.0):.3g} m^3): "
                             "an object needs a solid, closed mesh")
        warnings.warn(f"{path}: the mesh is not watertight; mass properties use its convex hull", RuntimeWarning, stacklevel=2)
        solid = hull
    if solid.volume < 0.0:
        solid.invert()
    volume = float(solid.volume)
    if mass is not None:
        density = mass / volume
    density = DEFAULT_DENSITY if density is None else float(density)
    total, com, inertia, _ = combine_mass_properties([solid], [density])
    watertight_visual = solid is mesh
    mesh.apply_translation(-com)
    if not watertight_visual:
        solid.apply_translation(-com)
    if not (MASS_RANGE[0] <= total <= MASS_RANGE[1]):
        warnings.warn(f"{path}: mass {total:.4g} kg is outside the graspable range {MASS_RANGE} kg", RuntimeWarning, stacklevel=2)
    colliders = _hull_pieces(solid, use_coacd, max_hulls, path)

    moments, vecs = np.linalg.eigh(0.5 * (inertia + inertia.T))
    long_axis = vecs[:, 0] if moments[1] - moments[0] > 0.05 * moments[1] else np.array([0.0, 0.0, 1.0])
    long_axis = -long_axis if long_axis[np.argmax(np.abs(long_axis))] < 0 else long_axis
    along = mesh.vertices @ long_axis
    radial = np.linalg.norm(mesh.vertices - np.outer(along, long_axis), axis=1)
    down = _rest_direction(solid.convex_hull)
    with open(path, "rb") as f:
        digest = hashlib.sha256(f.read()).hexdigest()
    asset = ObjectAsset(
        name=name,
        visual=mesh,
        colliders=colliders,
        density=total / volume,
        mass=total,
        com=np.zeros(3),
        inertia=inertia,
        keypoints=surface_keypoints(mesh),
        friction=float(friction),
        restitution=float(restitution),
        rotation_axis=long_axis / np.linalg.norm(long_axis),
        rotation_region={"type": "cylinder", "center": [0.0, 0.0, 0.0], "radius": float(np.median(radial)),
                         "half_length": float(0.25 * (along.max() - along.min()))},
        category=category,
        notes=f"imported from {os.path.basename(path)}",
        rest_orientation=quat_between(down, [0.0, 0.0, -1.0]),
        source=f"import:{os.path.basename(path)} sha256:{digest[:16]} scale:{scale:g}",
    )
    try:
        validate_asset(asset, mass_range=None, require_watertight=watertight_visual)
    except ValueError as e:
        raise AssetError(f"{path}: {e}") from e

    return write_object_usd(asset, out_dir or objects_dir())
