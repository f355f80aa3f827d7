"""Derive the imported test objects' meshes from pybullet's data files (pybullet 3.2.7 wheel, zlib licence).

Writes ``pb_mug/pb_mug.obj``, ``pb_blocks/pb_blocks.obj`` and ``pb_blob/pb_blob.obj`` beside this file; each folder's
SOURCE.md names the source file, the licence and the ``import-object`` command that made the asset. The source
meshes are unions of overlapping convex pieces (or, for the mug, a cup plus an open handle), so they are not
watertight as they come; the boolean union (manifold3d) makes each one closed solid, which the importer needs for
its mass properties and CoACD decomposition. Nothing else changes (no scaling: the import command scales).

Usage (manifold3d is only needed here, not by the project)::

    pip download pybullet==3.2.7 --no-deps -d /tmp/pb && pip install --target /tmp/tools manifold3d
    python assets_usd/objects/pybullet_meshes.py /tmp/pb/pybullet-3.2.7-*.whl --tools /tmp/tools
"""

from __future__ import annotations

import argparse
import io
import os
import sys
import zipfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def _load(wheel: zipfile.ZipFile, name: str):
    import trimesh  # noqa: PLC0415  (after --tools is on sys.path: trimesh looks for manifold3d on import)

    data = wheel.read(f"pybullet_data/{name}")
    return trimesh.load(io.BytesIO(data), file_type="obj", force="mesh")


def _union(parts: list):
    import trimesh  # noqa: PLC0415

    out = trimesh.boolean.union(parts, engine="manifold") if len(parts) > 1 else parts[0]
    if not out.is_watertight or len(out.split()) != 1:
        raise ValueError("the union is not one closed solid")
    return out


def mug(wheel: zipfile.ZipFile):
    """objects/mug.obj's cup (closed, hollow) joined with the 5 handle boxes of objects/mug_col.obj (the visual
    handle is an open tube)."""
    cup = max(_load(wheel, "objects/mug.obj").split(only_watertight=False), key=lambda b: len(b.faces))
    handle = [p for p in _load(wheel, "objects/mug_col.obj").split(only_watertight=False) if p.bounds[0][1] > 0.03]
    if len(handle) != 5:
        raise ValueError(f"expected the 5 handle pieces of mug_col.obj, found {len(handle)}")
    return _union([cup] + handle)


def random_object(wheel: zipfile.ZipFile, index: str):
    """random_urdfs/<index>/<index>.obj: the union of its convex pieces (in the file's units; the URDF scales by 0.015)."""
    return _union(_load(wheel, f"random_urdfs/{index}/{index}.obj").split(only_watertight=False))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("wheel", help="pybullet-3.2.7 wheel (.whl)")
    p.add_argument("--tools", default="", help="folder holding manifold3d (pip install --target), appended to sys.path")
    args = p.parse_args(argv)
    if args.tools:
        sys.path.append(args.tools)
    with zipfile.ZipFile(args.wheel) as wheel:
        meshes = {"pb_mug": mug(wheel), "pb_blocks": random_object(wheel, "645"), "pb_blob": random_object(wheel, "293")}
    for name, mesh in meshes.items():
        os.makedirs(os.path.join(HERE, name), exist_ok=True)
        path = os.path.join(HERE, name, f"{name}.obj")
        from trimesh.exchange.obj import export_obj  # noqa: PLC0415

        text = export_obj(mesh, include_normals=False, include_color=False, include_texture=False, digits=6, header=None)
        with open(path, "w") as f:
            f.write(f"# {name}: derived from pybullet 3.2.7's pybullet_data (zlib licence), see SOURCE.md\n{text}")
        print(f"{path}: {len(mesh.vertices)} vertices, {len(mesh.faces)} faces, extents {np.round(mesh.extents, 4).tolist()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
