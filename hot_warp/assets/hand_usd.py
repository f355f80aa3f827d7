"""Write a :class:`~hot_warp.assets.hand_spec.HandSpec` as a UsdPhysics articulation + sidecar JSON, and read
the JSON back.

USD layout (``<name>.usda``, z-up, metres)::

    /<name>                      Xform, ArticulationRootAPI, self-collisions off
    /<name>/<body>               Xform, RigidBodyAPI, MassAPI (mass, com, inertia), mjc:gravcomp
    /<name>/<body>/collision_i   Capsule | Cube, CollisionAPI
    /<name>/joints/<body>        the wrist: a D6 (generic) joint from the world with 3 free translation
                                 and 3 free rotation axes; fingers: RevoluteJoint (1 DoF) or a D6 with locked
                                 translation (2–3 DoF); LimitAPI per axis, DriveAPI per axis (gains per degree
                                 on rotational axes, as UsdPhysics specifies)

The sidecar ``<name>.json`` (schema ``hot_warp.hand/1``) holds the whole spec (so forward kinematics can be
rebuilt without USD) plus derived metadata: DoF names/order, limits, gains, effort limits, fingertips,
keypoints, the MANO keypoint map and the collision filtering rule.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os

import numpy as np

from ..rotations import quat_from_matrix, quat_mul, quat_to_matrix
from .atomic import atomic_write_text
from .hand_spec import (
    WRIST_DOF_NAMES,
    BodySpec,
    Box,
    Capsule,
    DofSpec,
    HandSpec,
    Keypoint,
    body_mass_properties,
    forward_kinematics,
    frame_from_x,
)

HAND_SCHEMA = "hot_warp.hand/1"
DEG = math.pi / 180.0


def spec_to_dict(spec: HandSpec) -> dict:
    return dataclasses.asdict(spec)


def spec_from_dict(d: dict) -> HandSpec:
    """Rebuild a :class:`HandSpec` from :func:`spec_to_dict` output (the ``spec`` key of the sidecar JSON)."""
    bodies = []
    for b in d["bodies"]:
        bodies.append(
            BodySpec(
                name=b["name"],
                parent=b["parent"],
                origin_pos=tuple(b["origin_pos"]),
                origin_quat=tuple(b["origin_quat"]),
                dofs=[DofSpec(**{**x, "axis": tuple(x["axis"])}) for x in b["dofs"]],
                capsules=[Capsule(tuple(c["p0"]), tuple(c["p1"]), c["radius"]) for c in b["capsules"]],
                boxes=[Box(tuple(x["center"]), tuple(x["half_extents"]), tuple(x["quat"])) for x in b["boxes"]],
                armature=b.get("armature", 0.0),
            )
        )
    kw = {k: v for k, v in d.items() if k not in ("bodies", "keypoints")}
    for key in ("wrist_ke", "wrist_kd", "wrist_effort", "wrist_limits"):
        if key in kw:
            kw[key] = tuple(kw[key])
    spec = HandSpec(bodies=bodies, keypoints=[Keypoint(k["name"], k["body"], tuple(k["offset"])) for k in d["keypoints"]], **kw)
    spec.validate()
    return spec


def hand_metadata(spec: HandSpec) -> dict:
    """The sidecar metadata of a hand (everything a consumer needs without parsing USD)."""
    fd = spec.finger_dofs
    masses = [body_mass_properties(b, spec.density)[0] for b in spec.bodies]
    lin_ke, rot_ke = spec.wrist_ke
    lin_kd, rot_kd = spec.wrist_kd
    lin_eff, rot_eff = spec.wrist_effort
    lin_lim, rot_lim = spec.wrist_limits
    return {
        "schema": HAND_SCHEMA,
        "name": spec.name,
        "num_dofs": len(spec.dof_names),
        "num_finger_dofs": len(fd),
        "dof_names": spec.dof_names,
        "finger_dof_names": [d.name for d in fd],
        "finger_dof_lower": [d.lower for d in fd],
        "finger_dof_upper": [d.upper for d in fd],
        "finger_ke": [d.ke for d in fd],
        "finger_kd": [d.kd for d in fd],
        "finger_effort": [d.effort for d in fd],
        "wrist": {
            "dof_names": list(WRIST_DOF_NAMES),
            "joint": "D6 from the world: translation x, y, z then intrinsic rotation X, Y, Z",
            "ke": [lin_ke] * 3 + [rot_ke] * 3,
            "kd": [lin_kd] * 3 + [rot_kd] * 3,
            "effort": [lin_eff] * 3 + [rot_eff] * 3,
            "lower": [-lin_lim] * 3 + [-rot_lim] * 3,
            "upper": [lin_lim] * 3 + [rot_lim] * 3,
        },
        "bodies": [b.name for b in spec.bodies],
        "body_parents": [b.parent for b in spec.bodies],
        "body_masses": masses,
        "total_mass": float(sum(masses)),
        "fingertips": list(spec.fingertips),
        "keypoints": [dataclasses.asdict(k) for k in spec.keypoints],
        "mano_keypoint_map": spec.mano_keypoint_map,
        "collision_filter": "hand self-collisions off (all hand-hand pairs dropped); the hand collides with the object and the ground",
        "gravity_compensation": spec.gravity_compensation,
        "source": spec.source,
        "notes": spec.notes,
        "spec": spec_to_dict(spec),
    }


def _joint_frame(dofs: list[DofSpec]) -> np.ndarray:
    """Rotation (3x3, columns = joint x/y/z in the child body frame) whose first columns are the DoF axes."""
    axes = [np.asarray(d.axis, dtype=np.float64) / np.linalg.norm(d.axis) for d in dofs]
    if len(axes) == 1:
        q = frame_from_x(axes[0], (0.0, 0.0, 1.0) if abs(axes[0][2]) < 0.9 else (1.0, 0.0, 0.0))
        return quat_to_matrix(q)
    if len(axes) == 2:
        axes.append(np.cross(axes[0], axes[1]))
    m = np.stack(axes, axis=1)
    if not np.allclose(m.T @ m, np.eye(3), atol=1e-6) or np.linalg.det(m) < 0:
        raise ValueError(f"joint axes {[d.name for d in dofs]} are not orthonormal and right-handed")
    return m


def write_hand_usd(spec: HandSpec, out_dir: str) -> str:
    """Write ``out_dir/<name>.usda`` and ``out_dir/<name>.json`` atomically; return the USD path."""
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics  # noqa: PLC0415  (pxr: hop imports this module through library, rule 5)

    spec.validate()
    os.makedirs(out_dir, exist_ok=True)
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdPhysics.SetStageKilogramsPerUnit(stage, 1.0)
    root = UsdGeom.Xform.Define(stage, f"/{spec.name}")
    stage.SetDefaultPrim(root.GetPrim())
    UsdPhysics.ArticulationRootAPI.Apply(root.GetPrim())
    root.GetPrim().CreateAttribute("physxArticulation:enabledSelfCollisions", Sdf.ValueTypeNames.Bool).Set(False)
    root.GetPrim().SetCustomDataByKey("hot_warp:schema", HAND_SCHEMA)

    fd_zero = np.zeros(spec.num_finger_dofs)
    body_pos, body_quat = forward_kinematics(spec, np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]), fd_zero)

    def gf_quat(q):
        return Gf.Quatf(float(q[3]), float(q[0]), float(q[1]), float(q[2]))

    def gf_vec(v):
        return Gf.Vec3f(*(float(x) for x in v))

    for i, b in enumerate(spec.bodies):
        path = f"/{spec.name}/{b.name}"
        xf = UsdGeom.Xform.Define(stage, path)
        xf.AddTranslateOp().Set(Gf.Vec3d(*(float(x) for x in body_pos[i])))
        q = body_quat[i]
        xf.AddOrientOp().Set(gf_quat(q))
        prim = xf.GetPrim()
        UsdPhysics.RigidBodyAPI.Apply(prim)
        mass, com, inertia = body_mass_properties(b, spec.density)
        evals, evecs = np.linalg.eigh(inertia)
        if np.linalg.det(evecs) < 0:
            evecs[:, 0] = -evecs[:, 0]
        mapi = UsdPhysics.MassAPI.Apply(prim)
        mapi.CreateMassAttr(float(mass))
        mapi.CreateCenterOfMassAttr(gf_vec(com))
        mapi.CreateDiagonalInertiaAttr(gf_vec(evals))
        mapi.CreatePrincipalAxesAttr(gf_quat(quat_from_matrix(evecs)))
        if spec.gravity_compensation:
            prim.CreateAttribute("mjc:gravcomp", Sdf.ValueTypeNames.Float).Set(1.0)
        if b.name in spec.fingertips:
            prim.SetCustomDataByKey("hot_warp:fingertip", True)
        for k, c in enumerate(b.capsules):
            p0, p1 = np.asarray(c.p0), np.asarray(c.p1)
            h = float(np.linalg.norm(p1 - p0))
            cap = UsdGeom.Capsule.Define(stage, f"{path}/collision_{k}")
            cap.CreateAxisAttr(UsdGeom.Tokens.x)
            cap.CreateRadiusAttr(float(c.radius))
            cap.CreateHeightAttr(h)
            cap.AddTranslateOp().Set(Gf.Vec3d(*(float(x) for x in 0.5 * (p0 + p1))))
            cap.AddOrientOp().Set(gf_quat(frame_from_x(p1 - p0) if h > 1e-9 else (0.0, 0.0, 0.0, 1.0)))
            UsdPhysics.CollisionAPI.Apply(cap.GetPrim())
        for k, bx in enumerate(b.boxes):
            cube = UsdGeom.Cube.Define(stage, f"{path}/collision_box_{k}")
            cube.CreateSizeAttr(2.0)
            cube.AddTranslateOp().Set(Gf.Vec3d(*(float(x) for x in bx.center)))
            cube.AddOrientOp().Set(gf_quat(bx.quat))
            cube.AddScaleOp().Set(gf_vec(bx.half_extents))
            UsdPhysics.CollisionAPI.Apply(cube.GetPrim())

    UsdGeom.Scope.Define(stage, f"/{spec.name}/joints")
    lin_ke, rot_ke = spec.wrist_ke
    lin_kd, rot_kd = spec.wrist_kd
    lin_eff, rot_eff = spec.wrist_effort
    lin_lim, rot_lim = spec.wrist_limits
    for i, b in enumerate(spec.bodies):
        # the index prefix keeps Newton's DFS joint order (siblings sorted by prim path) equal to the spec order
        jpath = f"/{spec.name}/joints/j{i:02d}_{b.name}"
        child = Sdf.Path(f"/{spec.name}/{b.name}")
        if b.parent is None:
            joint = UsdPhysics.Joint.Define(stage, jpath)
            joint.CreateBody1Rel().SetTargets([child])
            joint.CreateLocalPos0Attr(Gf.Vec3f(0.0))
            joint.CreateLocalRot0Attr(Gf.Quatf(1.0))
            joint.CreateLocalPos1Attr(Gf.Vec3f(0.0))
            joint.CreateLocalRot1Attr(Gf.Quatf(1.0))
            for axis in ("transX", "transY", "transZ"):
                _limit(joint, axis, -lin_lim, lin_lim)
                _drive(joint, axis, "force", lin_ke, lin_kd, lin_eff)
            for axis in ("rotX", "rotY", "rotZ"):
                _limit(joint, axis, -rot_lim / DEG, rot_lim / DEG)
                _drive(joint, axis, "force", rot_ke * DEG, rot_kd * DEG, rot_eff)
            continue
        jf = _joint_frame(b.dofs)
        qc = quat_from_matrix(jf)
        q0 = quat_mul(np.asarray(b.origin_quat), qc)
        if len(b.dofs) == 1:
            joint = UsdPhysics.RevoluteJoint.Define(stage, jpath)
            joint.CreateAxisAttr(UsdPhysics.Tokens.x)
            joint.CreateLowerLimitAttr(float(b.dofs[0].lower / DEG))
            joint.CreateUpperLimitAttr(float(b.dofs[0].upper / DEG))
            d = b.dofs[0]
            _drive(joint, "angular", "force", d.ke * DEG, d.kd * DEG, d.effort)
        else:
            joint = UsdPhysics.Joint.Define(stage, jpath)
            for axis in ("transX", "transY", "transZ"):
                _limit(joint, axis, 1.0, -1.0)  # locked
            for axis, d in zip(("rotX", "rotY", "rotZ"), b.dofs, strict=False):
                _limit(joint, axis, d.lower / DEG, d.upper / DEG)
                _drive(joint, axis, "force", d.ke * DEG, d.kd * DEG, d.effort)
            if len(b.dofs) == 2:
                _limit(joint, "rotZ", 1.0, -1.0)
        joint.CreateBody0Rel().SetTargets([Sdf.Path(f"/{spec.name}/{b.parent}")])
        joint.CreateBody1Rel().SetTargets([child])
        joint.CreateLocalPos0Attr(gf_vec(b.origin_pos))
        joint.CreateLocalRot0Attr(gf_quat(q0))
        joint.CreateLocalPos1Attr(Gf.Vec3f(0.0))
        joint.CreateLocalRot1Attr(gf_quat(qc))
        joint.GetPrim().CreateAttribute("newton:armature", Sdf.ValueTypeNames.Float).Set(float(b.armature))

    text = stage.GetRootLayer().ExportToString()
    usd_path = os.path.join(out_dir, f"{spec.name}.usda")
    atomic_write_text(os.path.join(out_dir, f"{spec.name}.json"), json.dumps(hand_metadata(spec), indent=1, sort_keys=True) + "\n")
    atomic_write_text(usd_path, text)
    return usd_path


def _limit(joint, axis: str, low: float, high: float) -> None:
    from pxr import UsdPhysics  # noqa: PLC0415  (pxr: hop imports this module through library, rule 5)

    lim = UsdPhysics.LimitAPI.Apply(joint.GetPrim(), axis)
    lim.CreateLowAttr(float(low))
    lim.CreateHighAttr(float(high))


def _drive(joint, axis: str, kind: str, ke: float, kd: float, max_force: float) -> None:
    from pxr import UsdPhysics  # noqa: PLC0415  (pxr: hop imports this module through library, rule 5)

    drive = UsdPhysics.DriveAPI.Apply(joint.GetPrim(), axis)
    drive.CreateTypeAttr(kind)
    drive.CreateStiffnessAttr(float(ke))
    drive.CreateDampingAttr(float(kd))
    drive.CreateMaxForceAttr(float(max_force))
    drive.CreateTargetPositionAttr(0.0)
