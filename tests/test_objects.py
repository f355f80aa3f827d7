"""Object asset library: procedural objects, USD/JSON writer, Newton import, drop test, mesh import.

Runs on the CPU. The drop test simulates every object at once in one Newton/MuJoCo-Warp world (objects
spaced apart), which takes ~15 s once Warp's kernel cache is warm (the first run compiles MuJoCo-Warp's
kernels, ~2 min).
"""

from __future__ import annotations

import filecmp
import hashlib
import json
import os
import shutil
import warnings

import numpy as np
import pytest
import trimesh

from hot_warp import constants
from hot_warp.assets import object_usd
from hot_warp.assets.errors import AssetError
from hot_warp.assets.import_object import import_object
from hot_warp.assets.objects import (
    MASS_RANGE,
    MAX_HULL_VERTICES,
    N_KEYPOINTS,
    OBJECT_NAMES,
    build_object,
    convex_signed_distance,
)

REQUIRED = {"cube", "bottle", "hammer", "sword", "ball", "bowl", "box", "book", "mug", "wineglass", "pencil", "plate",
            "torus", "stapler", "airplane", "flower", "headphones", "pillow", "basket"}
SURFACE_TOL = 0.0035  # [m] every visual surface sample lies within this of some collider piece
REST_PENETRATION = -0.005  # [m] a resting object's lowest collider point stays above this
IMPACT_PENETRATION = -0.03  # [m] bound on the transient sink at the 2.4 m/s impact (soft contact: ~17-27 mm)


@pytest.fixture(scope="module")
def assets():
    return {name: build_object(name) for name in OBJECT_NAMES}


@pytest.fixture(scope="module")
def usd_dir(tmp_path_factory, assets):
    out = str(tmp_path_factory.mktemp("objects"))
    for asset in assets.values():
        object_usd.write_object_usd(asset, out)
    return out


def _usd(usd_dir, name):
    return os.path.join(usd_dir, f"{name}.usda")


# ---------------------------------------------------------------------------------------------------------
# procedural objects
# ---------------------------------------------------------------------------------------------------------


def test_library_names():
    assert len(OBJECT_NAMES) >= 22
    assert REQUIRED <= set(OBJECT_NAMES)
    assert len(set(OBJECT_NAMES)) == len(OBJECT_NAMES)


def test_unknown_name_lists_valid_names():
    with pytest.raises(ValueError, match="unknown object 'teapot'") as e:
        build_object("teapot")
    assert all(n in str(e.value) for n in OBJECT_NAMES)


def test_build_is_deterministic():
    a, b = build_object("mug"), build_object("mug")
    assert np.array_equal(a.visual.vertices, b.visual.vertices)
    assert np.array_equal(a.keypoints, b.keypoints)
    assert a.mass == b.mass


@pytest.mark.parametrize("name", OBJECT_NAMES)
def test_visual_mesh(assets, name):
    a = assets[name]
    assert a.visual.is_watertight and a.visual.is_winding_consistent
    assert a.visual.volume > 0.0
    # still watertight if a consumer merges duplicate vertices (parts share no edges)
    assert trimesh.Trimesh(a.visual.vertices, a.visual.faces, process=True).is_watertight
    assert len(a.visual.faces) <= 5000
    ext = a.visual.extents
    assert 0.015 < ext.max() < 0.8, f"{name} extents {ext}"


@pytest.mark.parametrize("name", OBJECT_NAMES)
def test_colliders_convex_and_cover_visual(assets, name):
    a = assets[name]
    assert len(a.colliders) == len(a.collider_primitives) >= 1
    for piece in a.colliders:
        assert piece.is_watertight and piece.is_convex and piece.volume > 0.0
        assert len(piece.vertices) <= MAX_HULL_VERTICES
    # the collider union hugs the visual surface ...
    samples, _ = trimesh.sample.sample_surface(a.visual, 1500, seed=1)
    dist = np.min([convex_signed_distance(p, samples) for p in a.colliders], axis=0)
    assert dist.max() < SURFACE_TOL, f"{name}: visual surface {dist.max() * 1000:.1f} mm outside the colliders"
    # ... spans the same box ...
    lo = np.min([p.bounds[0] for p in a.colliders], axis=0)
    hi = np.max([p.bounds[1] for p in a.colliders], axis=0)
    assert np.abs(lo - a.visual.bounds[0]).max() < SURFACE_TOL and np.abs(hi - a.visual.bounds[1]).max() < SURFACE_TOL
    # ... and encloses about the same volume (pieces only touch, so their volumes add; the convex sectors of
    # thin walls fill the chord sag on the inside, up to +35 % for the 3 mm wine glass)
    ratio = sum(p.volume for p in a.colliders) / a.visual.volume
    assert 0.85 < ratio < 1.4, f"{name}: collider/visual volume {ratio:.2f}"


@pytest.mark.parametrize("name", OBJECT_NAMES)
def test_mass_properties(assets, name):
    a = assets[name]
    assert MASS_RANGE[0] <= a.mass <= MASS_RANGE[1]
    assert a.density == pytest.approx(a.mass / a.visual.volume, rel=1e-9)
    assert 50.0 <= a.density <= 8000.0
    assert np.allclose(a.com, 0.0)
    inertia = np.asarray(a.inertia)
    assert np.allclose(inertia, inertia.T)
    m = np.linalg.eigvalsh(inertia)
    assert m[0] > 0.0
    assert m[0] + m[1] >= m[2] * (1 - 1e-9) and m[0] + m[2] >= m[1] and m[1] + m[2] >= m[0]
    # a sanity scale: I ~ m L^2 / 12 for the largest extent L
    assert m[2] < a.mass * float(np.max(a.visual.extents)) ** 2


@pytest.mark.parametrize("name", ["cube", "bottle", "mug", "bowl", "torus", "banana", "headphones"])
def test_single_material_objects_are_centred(assets, name):
    assert np.allclose(assets[name].visual.center_mass, 0.0, atol=1e-6)  # origin at the COM


@pytest.mark.parametrize("name", OBJECT_NAMES)
def test_metadata_fields(assets, name):
    a = assets[name]
    assert 0.8 <= a.friction <= 1.0 and 0.0 <= a.restitution <= 0.1
    assert np.linalg.norm(a.rotation_axis) == pytest.approx(1.0)
    reg = a.rotation_region
    assert reg["type"] == "cylinder" and reg["radius"] > 0.0 and reg["half_length"] > 0.0 and len(reg["center"]) == 3
    lo, hi = a.visual.bounds
    assert np.all(np.asarray(reg["center"]) >= lo - 1e-9) and np.all(np.asarray(reg["center"]) <= hi + 1e-9)
    assert np.linalg.norm(a.rest_orientation) == pytest.approx(1.0)
    assert a.category and a.notes
    kp = a.keypoints
    assert kp.shape == (N_KEYPOINTS, 3) and kp.dtype == np.float64
    assert np.all(kp >= lo - 1e-9) and np.all(kp <= hi + 1e-9)
    d = np.linalg.norm(kp[:, None] - kp[None], axis=-1) + np.eye(len(kp))
    assert d.min() > 1e-3, f"{name}: keypoints closer than 1 mm"
    # farthest-point sampling spreads them: their extent covers most of the object's
    assert np.all(kp.max(0) - kp.min(0) >= 0.6 * (hi - lo))


# ---------------------------------------------------------------------------------------------------------
# USD + sidecar
# ---------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", OBJECT_NAMES)
def test_usd_layout(usd_dir, assets, name):
    from pxr import Usd, UsdGeom, UsdPhysics, UsdShade

    path = _usd(usd_dir, name)
    assert os.path.getsize(path) < 1_000_000
    stage = Usd.Stage.Open(path)
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0 and UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    root = stage.GetDefaultPrim()
    assert root.GetPath() == f"/{name}" and root.IsA(UsdGeom.Xform)
    assert root.HasAPI(UsdPhysics.RigidBodyAPI) and root.HasAPI(UsdPhysics.MassAPI)
    meta = object_usd.read_object_meta(path)
    mass_api = UsdPhysics.MassAPI(root)
    assert mass_api.GetMassAttr().Get() == pytest.approx(meta["mass"], rel=1e-6)
    assert np.allclose(mass_api.GetDiagonalInertiaAttr().Get(), meta["principal_moments"], rtol=1e-6)
    assert mass_api.GetPrincipalAxesAttr().HasAuthoredValue() and mass_api.GetCenterOfMassAttr().HasAuthoredValue()
    assert root.GetCustomDataByKey("hot_warp")["mass"] == meta["mass"]
    visual = stage.GetPrimAtPath(f"/{name}/visual")
    assert visual.IsA(UsdGeom.Mesh) and not visual.HasAPI(UsdPhysics.CollisionAPI)
    pieces = stage.GetPrimAtPath(f"/{name}/collision").GetChildren()
    assert len(pieces) == meta["collider_count"] == len(assets[name].colliders)
    for piece in pieces:
        assert piece.HasAPI(UsdPhysics.CollisionAPI)
        assert UsdGeom.Imageable(piece).ComputePurpose() == UsdGeom.Tokens.guide
        if piece.IsA(UsdGeom.Mesh):
            assert UsdPhysics.MeshCollisionAPI(piece).GetApproximationAttr().Get() == UsdPhysics.Tokens.convexHull
        material, _ = UsdShade.MaterialBindingAPI(piece).ComputeBoundMaterial("physics")
        mat = UsdPhysics.MaterialAPI(material.GetPrim())
        assert mat.GetDynamicFrictionAttr().Get() == pytest.approx(meta["friction"])
        assert mat.GetRestitutionAttr().Get() == pytest.approx(meta["restitution"])


def test_sidecar_metadata(usd_dir, assets):
    for name, a in assets.items():
        meta = object_usd.read_object_meta(os.path.join(usd_dir, f"{name}.json"))
        assert meta["schema"] == object_usd.OBJECT_SCHEMA and meta["name"] == name
        assert meta["mass"] == pytest.approx(a.mass, rel=1e-8)
        assert np.allclose(meta["inertia"], a.inertia, rtol=1e-7, atol=1e-12)
        assert np.array(meta["keypoints"]).shape == (N_KEYPOINTS, 3)
        assert meta["collider_count"] == len(a.colliders)
        assert np.allclose(meta["bounding_box"]["extents"], a.visual.extents, atol=1e-8)
        for key in ("density", "com", "friction", "restitution", "rotation_axis", "rotation_region", "source", "rest_height"):
            assert key in meta
        with open(_usd(usd_dir, name), "rb") as f:
            assert meta["usd_sha256"] == hashlib.sha256(f.read()).hexdigest()


def test_byte_reproducible(tmp_path, usd_dir):
    again = str(tmp_path / "again")
    object_usd.build_all_objects(again)
    names = sorted(os.listdir(usd_dir))
    assert names == sorted(os.listdir(again)) and len(names) == 2 * len(OBJECT_NAMES)
    for f in names:
        assert filecmp.cmp(os.path.join(usd_dir, f), os.path.join(again, f), shallow=False), f


def test_installed_assets_up_to_date(usd_dir):
    installed = object_usd.objects_dir()
    if not os.path.isdir(installed):
        pytest.skip(f"{installed} not generated")
    for name in OBJECT_NAMES:
        for ext in (".usda", ".json"):
            f = os.path.join(installed, name + ext)
            assert os.path.isfile(f), f"{f} missing: run python -m hot_warp.assets.object_usd"
            if filecmp.cmp(f, os.path.join(usd_dir, name + ext), shallow=False):
                continue
            # not byte-equal: numpy / qhull builds may order the same vertices and triangulate the same hulls
            # differently; the asset is current when it holds the same prims, values, vertex sets and surfaces
            if ext == ".usda":
                _assert_same_geometry(f, os.path.join(usd_dir, name + ext))
            else:
                with open(f) as a, open(os.path.join(usd_dir, name + ext)) as b:
                    old, new = json.load(a), json.load(b)
                with open(os.path.join(installed, name + ".usda"), "rb") as u:
                    assert old.pop("usd_sha256") == hashlib.sha256(u.read()).hexdigest(), f"{f}: usd_sha256 is not its .usda's"
                new.pop("usd_sha256")
                assert old == new, f"{f} is stale: rebuild the objects"


def _assert_same_geometry(path_a: str, path_b: str) -> None:
    """Same prims and attribute values; meshes: the same vertex set (to 1e-7 m), face count, volume and area."""
    from pxr import Usd, UsdGeom

    sa, sb = Usd.Stage.Open(path_a), Usd.Stage.Open(path_b)
    prims_a = {str(p.GetPath()): p for p in sa.Traverse()}
    prims_b = {str(p.GetPath()): p for p in sb.Traverse()}
    assert prims_a.keys() == prims_b.keys(), f"{path_a} is stale: other prims"
    topo = ("points", "faceVertexIndices", "faceVertexCounts")
    for path, pa in prims_a.items():
        pb = prims_b[path]
        assert pa.GetTypeName() == pb.GetTypeName(), f"{path_a}:{path} is stale"
        names = {a.GetName() for a in pa.GetAttributes()}
        assert names == {a.GetName() for a in pb.GetAttributes()}, f"{path_a}:{path} is stale: other attributes"
        for n in names - set(topo):
            va, vb = pa.GetAttribute(n).Get(), pb.GetAttribute(n).Get()
            assert va == vb, f"{path_a}:{path}.{n} is stale ({va} vs {vb})"
        rel_a = {r.GetName(): r.GetTargets() for r in pa.GetRelationships()}
        assert rel_a == {r.GetName(): r.GetTargets() for r in pb.GetRelationships()}, f"{path_a}:{path} is stale: relationships"
        if pa.IsA(UsdGeom.Mesh):
            meshes = []
            for p in (pa, pb):
                m = UsdGeom.Mesh(p)
                pts = np.array(m.GetPointsAttr().Get(), dtype=np.float64)
                counts = np.array(m.GetFaceVertexCountsAttr().Get())
                assert np.all(counts == 3), f"{path_a}:{path}: not a triangle mesh"
                faces = np.array(m.GetFaceVertexIndicesAttr().Get()).reshape(-1, 3)
                meshes.append((pts, faces))
            (pts_a, f_a), (pts_b, f_b) = meshes
            assert len(pts_a) == len(pts_b) and len(f_a) == len(f_b), f"{path_a}:{path} is stale: other mesh sizes"
            np.testing.assert_allclose(np.unique(pts_a, axis=0), np.unique(pts_b, axis=0), atol=1e-7, err_msg=f"{path_a}:{path}")
            ta, tb = trimesh.Trimesh(pts_a, f_a, process=False), trimesh.Trimesh(pts_b, f_b, process=False)
            assert abs(ta.area - tb.area) <= 1e-6 * tb.area, f"{path_a}:{path} is stale: other surface area"
            assert abs(ta.volume - tb.volume) <= 1e-6 * abs(tb.volume), f"{path_a}:{path} is stale: other volume"


def test_atomic_write_keeps_old_files(tmp_path, assets, monkeypatch):
    out = str(tmp_path)
    path = object_usd.write_object_usd(assets["cube"], out)
    before = open(path, "rb").read()

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        object_usd.write_object_usd(assets["mug"], out)
    monkeypatch.undo()
    assert sorted(os.listdir(out)) == ["cube.json", "cube.usda"]  # no temp files, no half-written mug
    assert open(path, "rb").read() == before


def test_meta_and_path_errors(tmp_path, usd_dir, monkeypatch):
    monkeypatch.setattr(constants, "ASSETS_DIR", str(tmp_path))
    with pytest.raises(AssetError, match="no such object asset") as e:
        object_usd.object_usd_path("nothing_here")
    assert "nothing_here.usda" in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(AssetError, match="no such object asset"):
        object_usd.read_object_meta("nothing_here")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(AssetError, match="unreadable object metadata"):
        object_usd.read_object_meta(str(bad))
    bad.write_text(json.dumps({"schema": "other/1"}))
    with pytest.raises(AssetError, match="schema"):
        object_usd.read_object_meta(str(bad))
    root = str(tmp_path / "root")
    object_usd.write_object_usd(build_object("cube"), os.path.join(root, "objects"))
    monkeypatch.setattr(constants, "ASSETS_DIR", root)
    assert object_usd.object_usd_path("cube") == os.path.join(root, "objects", "cube.usda")
    assert object_usd.read_object_meta("cube")["name"] == "cube"
    assert object_usd.read_object_meta(_usd(usd_dir, "mug"))["name"] == "mug"
    # a USD without its sidecar still yields the compact metadata from customData
    lone = tmp_path / "lone"
    lone.mkdir()
    shutil.copy(_usd(usd_dir, "mug"), lone / "mug.usda")
    meta = object_usd.read_object_meta(str(lone / "mug.usda"))
    assert meta["sidecar"] is False and meta["name"] == "mug" and meta["collider_count"] == 18
    assert isinstance(meta["rotation_region"]["center"], list) and len(meta["rotation_axis"]) == 3


# ---------------------------------------------------------------------------------------------------------
# Newton import and drop test
# ---------------------------------------------------------------------------------------------------------


def test_newton_imports_every_object(usd_dir, assets):
    import newton
    from newton import GeoType, JointType, ShapeFlags

    for name, a in assets.items():
        builder = newton.ModelBuilder()
        builder.add_usd(_usd(usd_dir, name))
        builder.add_ground_plane()
        model = builder.finalize(device="cpu")
        assert model.body_count == 1, name
        assert model.joint_type.numpy().tolist() == [int(JointType.FREE)], name
        mass = float(model.body_mass.numpy()[0])
        assert mass > 0.0 and mass == pytest.approx(a.mass, rel=1e-6), name
        assert np.allclose(model.body_inertia.numpy()[0], a.inertia, rtol=1e-5, atol=1e-5 * np.abs(a.inertia).max()), name
        assert np.allclose(model.body_com.numpy()[0], 0.0, atol=1e-7), name
        body = model.shape_body.numpy()
        flags = model.shape_flags.numpy()
        types = model.shape_type.numpy()
        colliding = (body == 0) & ((flags & int(ShapeFlags.COLLIDE_SHAPES)) != 0)
        assert colliding.sum() == len(a.colliders), name
        prims = [p["type"] if p else "mesh" for p in a.collider_primitives]
        # approximation "convexHull" makes Newton turn each mesh piece into a CONVEX_MESH shape
        expected = sorted(int({"mesh": GeoType.CONVEX_MESH, "box": GeoType.BOX, "sphere": GeoType.SPHERE}[t]) for t in prims)
        assert sorted(types[colliding].tolist()) == expected, name
        assert ((body == 0) & ~colliding).sum() >= 1, f"{name}: no visual shape"


@pytest.fixture(scope="module")
def drops(usd_dir):
    from hot_warp.assets.drop import drop_test_many

    return drop_test_many([_usd(usd_dir, n) for n in OBJECT_NAMES], seconds=2.0, device="cpu")


@pytest.mark.parametrize("name", OBJECT_NAMES)
def test_drop_comes_to_rest(drops, usd_dir, name):
    r = drops[_usd(usd_dir, name)]
    assert r["at_rest"], f"{name} still moving: {r['lin_speed']:.3f} m/s, {r['ang_speed']:.3f} rad/s"
    assert r["settled_min_height"] > REST_PENETRATION, f"{name} sinks {r['settled_min_height'] * 1000:.1f} mm"
    assert r["final_height"] > REST_PENETRATION
    assert r["min_height"] > IMPACT_PENETRATION, f"{name} passed {r['min_height'] * 1000:.1f} mm into the ground"
    assert np.linalg.norm(r["final_position"][:2]) < 0.1  # it did not slide or roll away


def test_drop_test_single(usd_dir):
    from hot_warp.assets.drop import drop_test

    r = drop_test(_usd(usd_dir, "cube"), seconds=1.0)
    assert r["at_rest"] and r["name"] == "cube" and r["steps"] == 120
    assert r["final_height"] > REST_PENETRATION
    assert r["mass"] == pytest.approx(build_object("cube").mass, rel=1e-6)


# ---------------------------------------------------------------------------------------------------------
# import of user meshes
# ---------------------------------------------------------------------------------------------------------


def _write_usda_cylinder(path, meters_per_unit=0.01, up="Y"):
    """A 6 cm x 10 cm cylinder authored in centimetres, y-up (exercises unit and axis conversion)."""
    from pxr import Gf, Usd, UsdGeom, Vt

    m = trimesh.creation.cylinder(radius=3.0, height=10.0, sections=32)  # cm, axis z
    v = m.vertices @ np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]).T  # z -> y (y-up file)
    stage = Usd.Stage.CreateNew(path)
    UsdGeom.SetStageMetersPerUnit(stage, meters_per_unit)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y if up == "Y" else UsdGeom.Tokens.z)
    xf = UsdGeom.Xform.Define(stage, "/thing")
    xf.AddTranslateOp().Set(Gf.Vec3d(5.0, 0.0, 0.0))
    mesh = UsdGeom.Mesh.Define(stage, "/thing/geo")
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(v.astype(np.float32)))
    mesh.CreateFaceVertexCountsAttr([3] * len(m.faces))
    mesh.CreateFaceVertexIndicesAttr(m.faces.reshape(-1).tolist())
    stage.SetDefaultPrim(xf.GetPrim())
    stage.GetRootLayer().Save()


@pytest.mark.parametrize("kind", ["obj", "stl", "usda"])
def test_import_round_trip(tmp_path, kind):
    import newton

    src = str(tmp_path / f"thing.{kind}")
    if kind == "obj":
        mesh = trimesh.creation.box(extents=[0.05, 0.04, 0.03])
        mesh.apply_translation([0.3, -0.2, 0.1])
        mesh.export(src)
        volume, extents = 0.05 * 0.04 * 0.03, [0.05, 0.04, 0.03]
    elif kind == "stl":
        mesh = trimesh.creation.cylinder(radius=0.03, height=0.1, sections=32)
        mesh.export(src)
        volume, extents = mesh.volume, mesh.extents
    else:
        _write_usda_cylinder(src)
        ref = trimesh.creation.cylinder(radius=0.03, height=0.1, sections=32)
        volume, extents = ref.volume, ref.extents  # metres, z-up after conversion
    out = str(tmp_path / "out")
    path = import_object(src, f"imported_{kind}", out, density=1000.0, use_coacd=False)
    assert path == os.path.join(out, f"imported_{kind}.usda") and os.path.isfile(path.replace(".usda", ".json"))
    meta = object_usd.read_object_meta(path)
    assert meta["mass"] == pytest.approx(1000.0 * volume, rel=1e-6)
    assert np.allclose(sorted(meta["bounding_box"]["extents"]), sorted(extents), atol=1e-6)
    assert np.allclose(meta["bounding_box"]["max"], -np.asarray(meta["bounding_box"]["min"]), atol=1e-6)  # centred
    assert meta["collider_count"] >= 1 and np.array(meta["keypoints"]).shape == (N_KEYPOINTS, 3)
    assert meta["source"].startswith(f"import:thing.{kind}")
    if kind == "usda":
        assert meta["bounding_box"]["extents"][2] == pytest.approx(0.1, abs=1e-6)  # y-up cm file -> z-up metres
    builder = newton.ModelBuilder()
    builder.add_usd(path)
    model = builder.finalize(device="cpu")
    assert model.body_count == 1 and float(model.body_mass.numpy()[0]) == pytest.approx(meta["mass"], rel=1e-6)
    # importing the written asset again gives the same mass (its visual mesh is what is read back)
    again = import_object(path, f"again_{kind}", out, density=1000.0, use_coacd=False)
    assert object_usd.read_object_meta(again)["mass"] == pytest.approx(meta["mass"], rel=1e-5)


def test_import_without_coacd_warns(tmp_path, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_coacd(name, *args, **kwargs):
        if name == "coacd":
            raise ImportError("no coacd")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_coacd)
    src = str(tmp_path / "ring.obj")
    trimesh.creation.annulus(0.03, 0.05, 0.04).export(src)
    with pytest.warns(RuntimeWarning, match="single convex hull"):
        path = import_object(src, "ring", str(tmp_path / "out"))
    assert object_usd.read_object_meta(path)["collider_count"] == 1


def test_import_object_command_line(tmp_path, capsys):
    """``python -m hot_warp.assets import-object`` passes the importer's options through and prints the USD path."""
    from hot_warp.assets.__main__ import main

    src = str(tmp_path / "box.stl")
    trimesh.creation.box(extents=[60.0, 40.0, 30.0]).export(src)  # millimetres
    out = str(tmp_path / "out")
    assert main(["import-object", src, "--name", "cli_box", "--scale", "0.001", "--mass", "0.3", "--friction", "0.5",
                 "--restitution", "0.1", "--category", "test", "--no-coacd", "--out", out]) == 0
    path = capsys.readouterr().out.strip()
    assert path == os.path.join(out, "cli_box.usda")
    meta = object_usd.read_object_meta(path)
    assert meta["mass"] == pytest.approx(0.3) and meta["collider_count"] == 1
    assert (meta["friction"], meta["restitution"], meta["category"]) == (0.5, 0.1, "test")


def test_import_scale_and_units_warning(tmp_path):
    src = str(tmp_path / "big.stl")
    trimesh.creation.box(extents=[60.0, 40.0, 30.0]).export(src)  # millimetres
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        import_object(src, "big_box", str(tmp_path / "a"), use_coacd=False)
    assert any("millimetres" in str(w.message) for w in caught)
    assert any("outside the graspable range" in str(w.message) for w in caught)
    path = import_object(src, "small_box", str(tmp_path / "b"), scale=0.001, use_coacd=False)
    assert np.allclose(object_usd.read_object_meta(path)["bounding_box"]["extents"], [0.06, 0.04, 0.03], atol=1e-9)


def _assert_rejected(path, match, out, name="x"):
    """``import_object(path, name, out)`` raises an AssetError matching ``match``: one line naming ``path``."""
    with pytest.raises(AssetError, match=match) as e:
        import_object(path, name, out)
    msg = str(e.value)
    assert path in msg and "\n" not in msg, msg


def test_import_bad_inputs(tmp_path):
    out = str(tmp_path / "out")
    missing = str(tmp_path / "missing.obj")
    _assert_rejected(missing, "no such file", out)

    for name, text, match in (("points.xyz", "0 0 0\n1 0 0\n0 1 0\n", "unsupported extension '.xyz'"),
                              ("empty.obj", "# no geometry\n", "empty")):
        path = str(tmp_path / name)
        with open(path, "w") as f:
            f.write(text)
        _assert_rejected(path, match, out)

    flat = str(tmp_path / "flat.obj")
    trimesh.Trimesh([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]], [[0, 1, 2]], process=False).export(flat)
    _assert_rejected(flat, "no volume", out)

    sheet = str(tmp_path / "sheet.stl")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trimesh.Trimesh([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0.1, 0.1, 0]], [[0, 1, 2], [1, 3, 2]]).export(sheet)
    _assert_rejected(sheet, "no volume", out)

    good = str(tmp_path / "good.obj")
    trimesh.creation.box(extents=[0.05, 0.05, 0.05]).export(good)
    for bad_name in ("", "9lives", "has space", "a/b", "x" * 65):
        _assert_rejected(good, "invalid object name", out, bad_name)
    with pytest.raises(AssetError, match="density"):
        import_object(good, "ok", out, density=-1.0)
    assert not os.path.exists(out) or not os.listdir(out)
