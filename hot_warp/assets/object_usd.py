"""Write an :class:`~hot_warp.assets.objects.ObjectAsset` as a UsdPhysics rigid body + sidecar JSON; read back.

USD layout (``<name>.usda``; z-up, metersPerUnit 1, kilogramsPerUnit 1; defaultPrim ``/<name>``)::

    /<name>                       Xform, PhysicsRigidBodyAPI, PhysicsMassAPI (mass, centerOfMass,
                                  diagonalInertia, principalAxes); customData["hot_warp"] = compact metadata
    /<name>/visual                Mesh (triangles, purpose "default", displayColor); no collision API
    /<name>/collision             Scope
    /<name>/collision/piece_NNN   Mesh (purpose "guide") with PhysicsCollisionAPI + PhysicsMeshCollisionAPI
                                  (approximation "convexHull"; each piece is convex with <= 64 vertices), or an
                                  exact Cube (size 1, scaled) / Sphere primitive with PhysicsCollisionAPI;
                                  every piece binds the physics material (purpose "physics")
    /<name>/PhysicsMaterial       Material with PhysicsMaterialAPI (static/dynamic friction, restitution, density)

The object frame is the body frame: its origin is the centre of mass. Newton (``ModelBuilder.add_usd``) turns
the lone rigid body into a free-floating body (a FREE joint to the world) and takes the authored mass, centre
of mass and inertia as they are (all three are authored, so its mass computer is not used and the material
density only matters to consumers that ignore ``MassAPI``).

The sidecar ``<name>.json`` (schema ``hot_warp.object/1``, sorted keys, floats rounded to 9 significant digits)
holds everything a consumer needs without parsing USD, including the SHA-256 of the USD bytes it was written
with. Both files are written atomically and are byte-for-byte reproducible.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os

import numpy as np
from pxr import Gf, Usd, UsdGeom, UsdPhysics, UsdShade, Vt

from .. import constants
from ..rotations import quat_to_matrix
from .atomic import atomic_write_text
from .errors import AssetError
from .objects import OBJECT_NAMES, ObjectAsset, build_object, principal_axes

OBJECT_SCHEMA = "hot_warp.object/1"
_SIG = 9  # significant digits of every float written


def _f(x) -> float:
    """Round a float to :data:`_SIG` significant digits (and turn -0.0 into 0.0)."""
    v = float(f"{float(x):.{_SIG}g}")
    return 0.0 if v == 0.0 else v


def _fl(a) -> list:
    """Nested list of rounded floats from an array-like."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 0:
        return _f(arr)
    return [_fl(x) for x in arr]


def _round_tree(obj):
    if isinstance(obj, dict):
        return {str(k): _round_tree(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_round_tree(v) for v in obj]
    if isinstance(obj, (bool, str)) or obj is None:
        return obj
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return _f(obj)
    if isinstance(obj, np.ndarray):
        return _round_tree(obj.tolist())
    raise TypeError(f"cannot serialise {type(obj).__name__}")


def objects_dir(root: str | None = None) -> str:
    """Directory of the installed objects: ``<root or ASSETS_DIR>/objects``."""
    return os.path.join(root or constants.ASSETS_DIR, "objects")


def _installed(directory: str) -> list[str]:
    if not os.path.isdir(directory):
        return []
    return sorted(f[:-5] for f in os.listdir(directory) if f.endswith(".usda"))


def rest_height(asset: ObjectAsset) -> float:
    """Height [m] of the centre of mass above a table when the object rests in ``rest_orientation``."""
    rot = quat_to_matrix(asset.rest_orientation)
    lowest = math.inf
    for piece, prim in zip(asset.colliders, asset.collider_primitives):
        if prim is not None and prim["type"] == "sphere":
            lowest = min(lowest, (rot @ np.asarray(prim["center"]))[2] - prim["radius"])
        else:
            lowest = min(lowest, float((np.asarray(piece.vertices) @ rot.T)[:, 2].min()))
    return -lowest


def object_metadata(asset: ObjectAsset) -> dict:
    """The sidecar metadata of an object (schema ``hot_warp.object/1``), floats rounded.

    Keys: ``schema, name, category, notes, source, mass [kg], density [kg/m^3], volume [m^3], com (3,) [m],
    inertia (3x3) [kg m^2] about the com, principal_moments (3,), principal_axes (quat xyzw), friction,
    restitution, keypoints (N x 3) [m], num_keypoints, rotation_axis (3,), rotation_region,
    rest_orientation (quat xyzw), rest_height [m], bounding_box {min, max, extents} [m], collider_count,
    collider_types, visual_faces, color, usd``.
    """
    moments, axes = principal_axes(asset.inertia)
    lo, hi = np.asarray(asset.visual.bounds)
    return _round_tree(
        {
            "schema": OBJECT_SCHEMA,
            "name": asset.name,
            "category": asset.category,
            "notes": asset.notes,
            "source": asset.source,
            "mass": asset.mass,
            "density": asset.density,
            "volume": float(asset.visual.volume),
            "com": np.asarray(asset.com),
            "inertia": np.asarray(asset.inertia),
            "principal_moments": moments,
            "principal_axes": axes,
            "friction": asset.friction,
            "restitution": asset.restitution,
            "keypoints": np.asarray(asset.keypoints),
            "num_keypoints": int(len(asset.keypoints)),
            "rotation_axis": np.asarray(asset.rotation_axis),
            "rotation_region": asset.rotation_region,
            "rest_orientation": np.asarray(asset.rest_orientation),
            "rest_height": rest_height(asset),
            "bounding_box": {"min": lo, "max": hi, "extents": hi - lo},
            "collider_count": len(asset.colliders),
            "collider_types": ["mesh" if p is None else p["type"] for p in asset.collider_primitives],
            "visual_faces": int(len(asset.visual.faces)),
            "color": list(asset.color),
            "usd": f"{asset.name}.usda",
        }
    )


def _compact(meta: dict) -> dict:
    keys = ("schema", "name", "category", "mass", "density", "friction", "restitution", "rotation_axis",
            "rotation_region", "rest_orientation", "rest_height", "collider_count", "source")
    return {k: meta[k] for k in keys}


def _to_vt(value):
    """Python metadata -> USD customData values (dicts stay dicts, float lists become double arrays)."""
    if isinstance(value, dict):
        return {k: _to_vt(v) for k, v in value.items()}
    if isinstance(value, list):
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            return Vt.DoubleArray([float(v) for v in value])
        return Vt.StringArray([str(v) for v in value])
    return value


def _points(mesh) -> tuple:
    pts = np.round(np.asarray(mesh.vertices, dtype=np.float64), 7).astype(np.float32)
    faces = np.asarray(mesh.faces, dtype=np.int32)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    extent = Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))])
    return Vt.Vec3fArray.FromNumpy(pts), Vt.IntArray([3] * len(faces)), Vt.IntArray.FromNumpy(faces.reshape(-1)), extent


def object_usd_text(asset: ObjectAsset, meta: dict | None = None) -> str:
    """The ``.usda`` text of an object (deterministic: same asset, same bytes)."""
    meta = meta or object_metadata(asset)
    name = asset.name
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdPhysics.SetStageKilogramsPerUnit(stage, 1.0)
    root = UsdGeom.Xform.Define(stage, f"/{name}")
    prim = root.GetPrim()
    stage.SetDefaultPrim(prim)
    UsdPhysics.RigidBodyAPI.Apply(prim)
    mass_api = UsdPhysics.MassAPI.Apply(prim)
    mass_api.CreateMassAttr(meta["mass"])
    mass_api.CreateCenterOfMassAttr(Gf.Vec3f(*meta["com"]))
    mass_api.CreateDiagonalInertiaAttr(Gf.Vec3f(*meta["principal_moments"]))
    qx, qy, qz, qw = meta["principal_axes"]
    mass_api.CreatePrincipalAxesAttr(Gf.Quatf(qw, qx, qy, qz))
    prim.SetCustomDataByKey("hot_warp", _to_vt(_compact(meta)))

    visual = UsdGeom.Mesh.Define(stage, f"/{name}/visual")
    pts, counts, idx, extent = _points(asset.visual)
    visual.CreatePointsAttr(pts)
    visual.CreateFaceVertexCountsAttr(counts)
    visual.CreateFaceVertexIndicesAttr(idx)
    visual.CreateExtentAttr(extent)
    visual.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    visual.CreatePurposeAttr(UsdGeom.Tokens.default_)
    visual.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*meta["color"])]))

    material = UsdShade.Material.Define(stage, f"/{name}/PhysicsMaterial")
    mat_api = UsdPhysics.MaterialAPI.Apply(material.GetPrim())
    mat_api.CreateStaticFrictionAttr(meta["friction"])
    mat_api.CreateDynamicFrictionAttr(meta["friction"])
    mat_api.CreateRestitutionAttr(meta["restitution"])
    mat_api.CreateDensityAttr(meta["density"])

    UsdGeom.Scope.Define(stage, f"/{name}/collision")
    for i, (piece, primitive) in enumerate(zip(asset.colliders, asset.collider_primitives)):
        path = f"/{name}/collision/piece_{i:03d}"
        if primitive is None:
            geom = UsdGeom.Mesh.Define(stage, path)
            pts, counts, idx, extent = _points(piece)
            geom.CreatePointsAttr(pts)
            geom.CreateFaceVertexCountsAttr(counts)
            geom.CreateFaceVertexIndicesAttr(idx)
            geom.CreateExtentAttr(extent)
            geom.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
            UsdPhysics.CollisionAPI.Apply(geom.GetPrim())
            UsdPhysics.MeshCollisionAPI.Apply(geom.GetPrim()).CreateApproximationAttr(UsdPhysics.Tokens.convexHull)
        elif primitive["type"] == "box":
            geom = UsdGeom.Cube.Define(stage, path)
            geom.CreateSizeAttr(1.0)
            geom.AddTranslateOp().Set(Gf.Vec3d(*_fl(primitive["center"])))
            geom.AddScaleOp().Set(Gf.Vec3f(*[2.0 * h for h in _fl(primitive["half_extents"])]))
            UsdPhysics.CollisionAPI.Apply(geom.GetPrim())
        elif primitive["type"] == "sphere":
            geom = UsdGeom.Sphere.Define(stage, path)
            geom.CreateRadiusAttr(_f(primitive["radius"]))
            geom.AddTranslateOp().Set(Gf.Vec3d(*_fl(primitive["center"])))
            UsdPhysics.CollisionAPI.Apply(geom.GetPrim())
        else:
            raise ValueError(f"object {name!r}: unknown collider primitive {primitive['type']!r}")
        geom.CreatePurposeAttr(UsdGeom.Tokens.guide)
        UsdShade.MaterialBindingAPI.Apply(geom.GetPrim()).Bind(material, UsdShade.Tokens.weakerThanDescendants, "physics")
    return stage.GetRootLayer().ExportToString()


def write_object_usd(asset: ObjectAsset, out_dir: str) -> str:
    """Write ``out_dir/<name>.usda`` and ``out_dir/<name>.json`` atomically; return the USD path.

    Each file goes to a temp file in ``out_dir`` first and is then moved in place with ``os.replace``, so a
    reader sees either the old or the new file, never a part. The JSON carries ``usd_sha256``, the hash of
    the USD bytes written alongside it. The output is byte-for-byte reproducible.

    Args:
        asset: The object (geometry in its COM-centred frame).
        out_dir: Output directory (created if missing).

    Returns:
        Path of the written ``.usda``.
    """
    meta = object_metadata(asset)
    text = object_usd_text(asset, meta)
    meta["usd_sha256"] = hashlib.sha256(text.encode("utf-8")).hexdigest()
    os.makedirs(out_dir, exist_ok=True)
    usd_path = os.path.join(out_dir, f"{asset.name}.usda")
    atomic_write_text(usd_path, text)
    atomic_write_text(os.path.join(out_dir, f"{asset.name}.json"), json.dumps(meta, indent=1, sort_keys=True) + "\n")
    return usd_path


def object_usd_path(name: str, root: str | None = None) -> str:
    """Path of an installed object's USD (``<root or ASSETS_DIR>/objects/<name>.usda``), or of a given path.

    Raises:
        AssetError: If the file does not exist (the message lists the installed objects).
    """
    if os.sep in name or name.endswith((".usd", ".usda", ".usdc")):
        path = name
    else:
        path = os.path.join(objects_dir(root), f"{name}.usda")
    if not os.path.isfile(path):
        known = _installed(objects_dir(root))
        raise AssetError(
            f"{path}: no such object asset (installed: {', '.join(known) or 'none'}; "
            "run `python -m hot_warp.assets.object_usd` to build them)"
        )
    return path


def read_object_meta(name_or_path: str, root: str | None = None) -> dict:
    """Metadata of an object, from its sidecar JSON.

    Args:
        name_or_path: An installed object's name, a ``.json`` sidecar path, or a ``.usd/.usda/.usdc`` path
            (its sidecar of the same stem is read; without one, the compact ``customData["hot_warp"]`` of
            the USD's default prim is returned, with ``"sidecar": False``).
        root: Asset root (default: ``ASSETS_DIR``).

    Returns:
        The metadata dict (schema ``hot_warp.object/1``).

    Raises:
        AssetError: Missing file, unreadable JSON, or a different schema.
    """
    if name_or_path.endswith(".json"):
        json_path = name_or_path
    elif name_or_path.endswith((".usd", ".usda", ".usdc")) or os.sep in name_or_path:
        json_path = os.path.splitext(name_or_path)[0] + ".json"
        if not os.path.isfile(json_path) and os.path.isfile(name_or_path):
            return _meta_from_usd(name_or_path)
    else:
        json_path = os.path.splitext(object_usd_path(name_or_path, root))[0] + ".json"
    if not os.path.isfile(json_path):
        raise AssetError(f"{json_path}: no such object metadata file")
    try:
        with open(json_path, encoding="utf-8") as f:
            meta = json.load(f)
    except (OSError, ValueError) as e:
        raise AssetError(f"{json_path}: unreadable object metadata ({str(e).splitlines()[0]})") from e
    if not isinstance(meta, dict) or meta.get("schema") != OBJECT_SCHEMA:
        got = meta.get("schema") if isinstance(meta, dict) else type(meta).__name__
        raise AssetError(f"{json_path}: schema {got!r} is not {OBJECT_SCHEMA!r}")
    return meta


def _from_vt(value):
    """USD customData values -> plain Python (dicts, lists of floats/strings, scalars)."""
    if isinstance(value, dict):
        return {str(k): _from_vt(v) for k, v in value.items()}
    if hasattr(value, "__len__") and not isinstance(value, str):
        return [_from_vt(v) for v in value]
    return value


def _meta_from_usd(path: str) -> dict:
    stage = Usd.Stage.Open(path)
    prim = stage.GetDefaultPrim() if stage else None
    data = prim.GetCustomDataByKey("hot_warp") if prim else None
    if not data:
        raise AssetError(f"{path}: no sidecar JSON and no customData['hot_warp'] on the default prim")
    meta = _from_vt(dict(data))
    if meta.get("schema") != OBJECT_SCHEMA:
        raise AssetError(f"{path}: schema {meta.get('schema')!r} is not {OBJECT_SCHEMA!r}")
    meta["sidecar"] = False
    return meta


def build_all_objects(out_dir: str | None = None, names=None, verbose: bool = False) -> list[str]:
    """Build the built-in objects and write them to ``out_dir`` (default ``ASSETS_DIR/objects``).

    Args:
        out_dir: Output directory.
        names: Optional subset of :data:`~hot_warp.assets.objects.OBJECT_NAMES`.
        verbose: Print one line per object.

    Returns:
        The written USD paths, in library order.
    """
    out_dir = out_dir or objects_dir()
    paths = []
    for name in names or OBJECT_NAMES:
        asset = build_object(name)
        paths.append(write_object_usd(asset, out_dir))
        if verbose:
            print(f"{name:12s} {asset.mass:6.3f} kg  {len(asset.colliders):3d} colliders  -> {paths[-1]}")
    return paths


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="Build the built-in objects (USD + sidecar JSON).")
    parser.add_argument("--out", default=None, help="output directory (default: ASSETS_DIR/objects)")
    parser.add_argument("--only", default="", help="comma-separated object names (default: all)")
    args = parser.parse_args()
    build_all_objects(args.out, [s for s in args.only.split(",") if s] or None, verbose=True)
