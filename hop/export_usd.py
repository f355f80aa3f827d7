"""Export one clip of a dataset as a time-sampled USD stage (to look at it in usdview, Omniverse, Blender).

Layout (z-up, metres, ``timeCodesPerSecond`` = ``framesPerSecond`` = 60, time codes 0 .. T - 1)::

    /World                        Xform (default prim); customLayerData holds the clip's skill and metadata
    /World/ground                 Mesh, a 1 m x 1 m quad at z = 0
    /World/hand/<body>            Xform per hand body, translate + orient sampled every frame (forward
                                  kinematics of the clip's wrist pose and finger angles)
    /World/hand/<body>/capsule_i  Capsule / Sphere colliders of the HandSpec (static in the body frame);
                                  fingertip colliders turn red in frames labelled in contact
    /World/hand/<body>/box_i      Cube colliders (scaled)
    /World/object                 Xform, translate + orient sampled every frame
    /World/object/visual          Mesh, the object's visual mesh (:func:`hot_warp.assets.library.load_object_geometry`)
"""

from __future__ import annotations

import json
import os
import tempfile

import numpy as np

from hot_warp.assets.atomic import atomic_write_text
from hot_warp.assets.hand_spec import forward_kinematics
from hot_warp.assets.library import load_hand_spec
from hot_warp.rotations import quat_between

from .clips import ClipDataset
from .skills import ObjectModel

SKIN = (0.87, 0.72, 0.62)
CONTACT = (0.9, 0.1, 0.1)


def _gf_quat(Gf, q):
    return Gf.Quatf(float(q[3]), float(q[0]), float(q[1]), float(q[2]))


def _object_mesh(name: str):
    """The visual mesh of an installed object (or of its stand-in)."""
    return ObjectModel.load(name).visual


def export_clip_usd(dataset, clip_index: int, out_path: str, hand=None, object_mesh=None) -> str:
    """Write clip ``clip_index`` of a dataset as a time-sampled USD file, atomically.

    Args:
        dataset: a :class:`~hot_warp.hop.clips.ClipDataset` or the path of a dataset folder.
        clip_index: which clip (negative counts from the end).
        out_path: ``.usda`` (text), ``.usdc`` or ``.usd`` (binary).
        hand: hand name or :class:`~hot_warp.assets.hand_spec.HandSpec` (default: the manifest's hand).
        object_mesh: ``trimesh.Trimesh`` to show (default: the manifest object's visual mesh).

    Returns:
        ``out_path``.

    Raises:
        ValueError: unreadable dataset or bad clip index (named).
    """
    from pxr import Gf, Usd, UsdGeom, Vt  # noqa: PLC0415  (pxr: the Warp layer stays light, rule 5)

    ds = ClipDataset.load(dataset) if isinstance(dataset, str) else dataset
    try:
        clip = ds.clip(clip_index)
    except IndexError as e:
        raise ValueError(str(e)) from None
    spec = load_hand_spec(ds.manifest["hand"]) if hand is None else (load_hand_spec(hand) if isinstance(hand, str) else hand)
    if len(spec.finger_dofs) != clip["finger_q"].shape[1]:
        raise ValueError(f"hand '{spec.name}' has {len(spec.finger_dofs)} finger DoF but the clip has {clip['finger_q'].shape[1]}")
    mesh = object_mesh if object_mesh is not None else _object_mesh(ds.manifest["object"])
    n = len(clip["wrist_pos"])
    bpos, bquat = forward_kinematics(spec, clip["wrist_pos"], clip["wrist_quat"], clip["finger_q"])
    tips = ds.manifest.get("fingertips") or list(spec.fingertips)

    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(60)
    stage.SetFramesPerSecond(60)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(n - 1)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    stage.GetRootLayer().customLayerData = {
        "hot_warp": {"skill": clip["skill"], "meta": json.dumps(clip["meta"], sort_keys=True), "hand": spec.name, "object": ds.manifest["object"], "clip": int(clip_index % len(ds)), "frames": n}
    }
    ground = UsdGeom.Mesh.Define(stage, "/World/ground")
    ground.CreatePointsAttr(Vt.Vec3fArray([Gf.Vec3f(x, y, 0.0) for x, y in ((-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5))]))
    ground.CreateFaceVertexCountsAttr(Vt.IntArray([4]))
    ground.CreateFaceVertexIndicesAttr(Vt.IntArray([0, 1, 2, 3]))
    ground.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(0.5, 0.5, 0.5)]))

    UsdGeom.Xform.Define(stage, "/World/hand")
    for bi, body in enumerate(spec.bodies):
        xf = UsdGeom.Xform.Define(stage, f"/World/hand/{body.name}")
        t_op = xf.AddTranslateOp()
        r_op = xf.AddOrientOp()
        for f in range(n):
            t_op.Set(Gf.Vec3d(*map(float, bpos[f, bi])), f)
            r_op.Set(_gf_quat(Gf, bquat[f, bi]), f)
        tip = tips.index(body.name) if body.name in tips else -1
        for ci, c in enumerate(body.capsules):
            p0, p1 = np.asarray(c.p0, dtype=np.float64), np.asarray(c.p1, dtype=np.float64)
            length = float(np.linalg.norm(p1 - p0))
            path = f"/World/hand/{body.name}/capsule_{ci}"
            if length < 1e-9:
                g = UsdGeom.Sphere.Define(stage, path)
                g.CreateRadiusAttr(float(c.radius))
                g.AddTranslateOp().Set(Gf.Vec3d(*map(float, p0)))
            else:
                g = UsdGeom.Capsule.Define(stage, path)
                g.CreateAxisAttr(UsdGeom.Tokens.z)
                g.CreateRadiusAttr(float(c.radius))
                g.CreateHeightAttr(length)
                g.AddTranslateOp().Set(Gf.Vec3d(*map(float, 0.5 * (p0 + p1))))
                g.AddOrientOp().Set(_gf_quat(Gf, quat_between([0.0, 0.0, 1.0], p1 - p0)))
            color = g.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*SKIN)]))
            if tip >= 0 and ci == 0:
                state = None
                for f in range(n):
                    on = bool(clip["contact"][f, tip])
                    if on != state:
                        color.Set(Vt.Vec3fArray([Gf.Vec3f(*(CONTACT if on else SKIN))]), f)
                        state = on
        for xi, box in enumerate(body.boxes):
            g = UsdGeom.Cube.Define(stage, f"/World/hand/{body.name}/box_{xi}")
            g.CreateSizeAttr(2.0)
            g.AddTranslateOp().Set(Gf.Vec3d(*map(float, box.center)))
            g.AddOrientOp().Set(_gf_quat(Gf, box.quat))
            g.AddScaleOp().Set(Gf.Vec3f(*map(float, box.half_extents)))
            g.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*SKIN)]))
    obj = UsdGeom.Xform.Define(stage, "/World/object")
    t_op = obj.AddTranslateOp()
    r_op = obj.AddOrientOp()
    for f in range(n):
        t_op.Set(Gf.Vec3d(*map(float, clip["obj_pos"][f])), f)
        r_op.Set(_gf_quat(Gf, clip["obj_quat"][f]), f)
    vis = UsdGeom.Mesh.Define(stage, "/World/object/visual")
    vis.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.asarray(mesh.vertices, dtype=np.float32)))
    vis.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(mesh.faces)))
    vis.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.asarray(mesh.faces, dtype=np.int32).reshape(-1)))
    vis.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(0.55, 0.75, 0.95)]))

    layer = stage.GetRootLayer()
    if out_path.endswith(".usda"):
        atomic_write_text(out_path, layer.ExportToString())
    else:
        directory = os.path.dirname(os.path.abspath(out_path))
        os.makedirs(directory, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".tmp_", suffix=os.path.splitext(out_path)[1] or ".usdc", dir=directory)
        os.close(fd)
        try:
            if not layer.Export(tmp):
                raise ValueError(f"{out_path}: USD export failed")
            os.replace(tmp, out_path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    return out_path

