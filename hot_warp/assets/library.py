"""Find and load the installed hands and objects (``assets_usd/hands``, ``assets_usd/objects``).

Every asset is a USD file plus a sidecar JSON of the same stem. Hands: :func:`load_hand_spec` rebuilds the
kinematic :class:`~hot_warp.assets.hand_spec.HandSpec` from the JSON (no USD parsing needed). Objects:
:func:`load_object_geometry` reads the visual mesh and the convex collider pieces from the USD, so imported
objects work exactly like the built-in ones.
"""

from __future__ import annotations

import functools
import json
import os

import numpy as np

from ..constants import ASSETS_DIR
from .errors import AssetError
from .hand_usd import spec_from_dict


def hands_dir(root: str | None = None) -> str:
    return os.path.join(root or ASSETS_DIR, "hands")


def objects_dir(root: str | None = None) -> str:
    return os.path.join(root or ASSETS_DIR, "objects")


def _names(directory: str) -> list[str]:
    if not os.path.isdir(directory):
        return []
    return sorted(f[:-5] for f in os.listdir(directory) if f.endswith(".usda") and os.path.exists(os.path.join(directory, f[:-5] + ".json")))


def list_hands(root: str | None = None) -> list[str]:
    return _names(hands_dir(root))


def list_objects(root: str | None = None) -> list[str]:
    return _names(objects_dir(root))


def _resolve(kind: str, name_or_path: str, root: str | None, ext: str) -> str:
    """Path of a ``kind`` ("hand" or "object") asset's file with suffix ``ext``, from its name (or a path)."""
    directory = (hands_dir if kind == "hand" else objects_dir)(root)
    if os.path.sep in name_or_path or name_or_path.endswith((".usda", ".usd", ".usdc", ".json")):
        path = os.path.splitext(name_or_path)[0] + ext
    else:
        path = os.path.join(directory, name_or_path + ext)
    if not os.path.exists(path):
        known = _names(directory)
        raise AssetError(f"{path}: no such {kind} asset (installed: {', '.join(known) or 'none'}; run `python -m hot_warp.assets build`)")
    return path


def set_wrist_armature(model, dofs_per_world: int, armature: float | None) -> None:
    """Set, in place, the armature [kg·m²] of the wrist's three rotational DoFs in every world of a Newton model whose
    worlds each start with the hand's root D6 joint (3 linear, then 3 angular DoFs) and hold ``dofs_per_world`` DoFs.
    ``None`` keeps the asset's. Call it before the solver is built (SolverMuJoCo copies the armature then).

    Raises:
        ValueError: for a negative armature.
    """
    if armature is None:
        return
    if not armature >= 0.0:
        raise ValueError(f"wrist_armature must be >= 0 (got {armature})")
    arm = model.joint_armature.numpy().reshape(-1, dofs_per_world)
    arm[:, 3:6] = float(armature)
    model.joint_armature.assign(arm.reshape(-1))


def _meta(kind: str, name: str, root: str | None) -> dict:
    """The sidecar JSON of a ``kind`` asset."""
    with open(_resolve(kind, name, root, ".json")) as f:
        return json.load(f)


def hand_usd_path(name: str, root: str | None = None) -> str:
    """Path of a hand's USD file, from its name (or a path)."""
    return _resolve("hand", name, root, ".usda")


def hand_meta(name: str, root: str | None = None) -> dict:
    """A hand's sidecar metadata (schema ``hot_warp.hand/1``)."""
    return _meta("hand", name, root)


@functools.lru_cache(maxsize=32)
def load_hand_spec(name: str, root: str | None = None):
    """The :class:`HandSpec` of an installed hand (cached)."""
    return spec_from_dict(hand_meta(name, root)["spec"])


def object_usd_path(name: str, root: str | None = None) -> str:
    """Path of an object's USD file, from its name (or a path)."""
    return _resolve("object", name, root, ".usda")


def object_meta(name: str, root: str | None = None) -> dict:
    """An object's sidecar metadata (schema ``hot_warp.object/1``)."""
    return _meta("object", name, root)


@functools.lru_cache(maxsize=64)
def load_object_geometry(name: str, root: str | None = None):
    """(visual mesh, [convex collider meshes]) of an object in its own frame, as ``trimesh.Trimesh``.

    Mesh prims under ``/<obj>/visual`` are the visual; those under ``/<obj>/collision`` are colliders
    (primitive collider prims are tessellated to meshes here).
    """
    import trimesh  # noqa: PLC0415  (trimesh: 0.4 s to import, and hop's --help imports this module)
    from pxr import Usd, UsdGeom  # noqa: PLC0415  (pxr: hop imports this module, and the Warp layer stays light, rule 5)

    path = object_usd_path(name, root)
    stage = Usd.Stage.Open(path)
    root_prim = stage.GetDefaultPrim()
    if not root_prim:
        raise AssetError(f"{path}: no default prim")
    cache = UsdGeom.XformCache()
    root_inv = np.array(cache.GetLocalToWorldTransform(root_prim)).T
    root_inv = np.linalg.inv(root_inv)
    visual, colliders = [], []
    for prim in Usd.PrimRange(root_prim):
        parts = str(prim.GetPath()).split("/")
        group = parts[2] if len(parts) > 2 else ""
        mesh = _prim_to_trimesh(prim, cache, root_inv, trimesh)
        if mesh is None:
            continue
        if group == "visual":
            visual.append(mesh)
        elif group == "collision":
            colliders.append(mesh)
    if not visual and not colliders:
        raise AssetError(f"{path}: no visual or collision geometry under {root_prim.GetPath()}")
    vis = trimesh.util.concatenate(visual) if visual else trimesh.util.concatenate(colliders)
    return vis, tuple(colliders or [vis.convex_hull])


def _prim_to_trimesh(prim, cache, root_inv, trimesh):
    from pxr import UsdGeom  # noqa: PLC0415  (pxr: hop imports this module, and the Warp layer stays light, rule 5)

    world = np.array(cache.GetLocalToWorldTransform(prim)).T
    m = root_inv @ world
    if prim.IsA(UsdGeom.Mesh):
        mesh = UsdGeom.Mesh(prim)
        pts = np.asarray(mesh.GetPointsAttr().Get(), dtype=np.float64)
        counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get())
        idx = np.asarray(mesh.GetFaceVertexIndicesAttr().Get())
        faces, o = [], 0
        for c in counts:  # fan-triangulate polygons
            for k in range(1, c - 1):
                faces.append((idx[o], idx[o + k], idx[o + k + 1]))
            o += c
        tm = trimesh.Trimesh(pts, np.asarray(faces), process=False)
    elif prim.IsA(UsdGeom.Cube):
        tm = trimesh.creation.box(extents=[UsdGeom.Cube(prim).GetSizeAttr().Get()] * 3)
    elif prim.IsA(UsdGeom.Sphere):
        tm = trimesh.creation.icosphere(subdivisions=2, radius=UsdGeom.Sphere(prim).GetRadiusAttr().Get())
    elif prim.IsA(UsdGeom.Cylinder) or prim.IsA(UsdGeom.Capsule):
        g = UsdGeom.Cylinder(prim) if prim.IsA(UsdGeom.Cylinder) else UsdGeom.Capsule(prim)
        r, h = g.GetRadiusAttr().Get(), g.GetHeightAttr().Get()
        tm = trimesh.creation.cylinder(radius=r, height=h) if prim.IsA(UsdGeom.Cylinder) else trimesh.creation.capsule(height=h, radius=r)
        axis = g.GetAxisAttr().Get()
        if axis == "X":
            tm.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
        elif axis == "Y":
            tm.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    else:
        return None
    tm.apply_transform(m)
    return tm
