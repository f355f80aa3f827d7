"""Build, list and import hand and object assets.

Usage:
    python -m hot_warp.assets build [--out DIR] [--only mano,bottle,...]
    python -m hot_warp.assets list [--root DIR]
    python -m hot_warp.assets import-hand PATH --name NAME [--mano MANO_RIGHT.pkl] [--out DIR] [--palm-normal X,Y,Z]
    python -m hot_warp.assets import-object PATH --name NAME [--scale S] [--density RHO | --mass M] [--out DIR]
"""

from __future__ import annotations

import argparse
import os
import sys

from ..constants import ASSETS_DIR
from ..cli import ArgumentParser, run_cli
from .errors import AssetError
from .hand_usd import write_hand_usd
from .library import hand_meta, list_hands, list_objects, object_meta
from .mano_hand import build_mano_spec


def _hand_builders():
    builders = {"mano": build_mano_spec}
    try:
        from .allegro_hand import build_allegro_spec  # noqa: PLC0415  (optional builders: skipped where their importer's dependencies are missing)
        from .shadow_hand import build_shadow_spec  # noqa: PLC0415  (optional builders: skipped where their importer's dependencies are missing)

        builders.update(allegro=build_allegro_spec, shadow=build_shadow_spec)
    except ImportError:
        pass
    return builders


def build(out: str, only: set[str] | None = None, verbose: bool = True) -> list[str]:
    """Regenerate the built-in assets under ``out`` (byte-for-byte reproducible); return the written paths."""
    written = []
    for name, fn in _hand_builders().items():
        if only and name not in only:
            continue
        written.append(write_hand_usd(fn(), os.path.join(out, "hands")))
        if verbose:
            print(f"hand   {name:12s} -> {written[-1]}")
    try:
        from .object_usd import write_object_usd  # noqa: PLC0415  (trimesh, pxr: the procedural objects, skipped where they are missing)
        from .objects import OBJECT_NAMES, build_object  # noqa: PLC0415  (trimesh, pxr: the procedural objects, skipped where they are missing)
    except ImportError:
        return written
    for name in OBJECT_NAMES:
        if only and name not in only:
            continue
        written.append(write_object_usd(build_object(name), os.path.join(out, "objects")))
        if verbose:
            print(f"object {name:12s} -> {written[-1]}")
    return written


def _list(root: str) -> None:
    print(f"assets in {root}")
    print("hands:")
    for h in list_hands(root):
        m = hand_meta(h, root)
        print(f"  {h:14s} {m['num_dofs']:3d} DoF ({m['num_finger_dofs']} finger)  {len(m['fingertips'])} fingertips  "
              f"{m['total_mass']:.3f} kg  [{m['source']}]")
    print("objects:")
    for o in list_objects(root):
        m = object_meta(o, root)
        print(f"  {o:14s} {m.get('mass', float('nan')):7.3f} kg  {m.get('collider_count', '?')} colliders  [{m.get('source', '')}]")


def _run(argv: list[str]) -> int:
    parser = ArgumentParser(prog="python -m hot_warp.assets", description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("build", help="regenerate the built-in hands and objects")
    p.add_argument("--out", default=ASSETS_DIR, help="output root (default: %(default)s)")
    p.add_argument("--only", default="", help="comma-separated asset names (default: all)")
    p = sub.add_parser("list", help="show installed assets")
    p.add_argument("--root", default=ASSETS_DIR, help="asset root (default: %(default)s)")
    p = sub.add_parser("import-hand", help="import a hand from URDF, MJCF or USD (or MANO pkl)")
    p.add_argument("path", nargs="?", default=None, help="hand file (.urdf, .xml, .usd, .usda, .usdc)")
    p.add_argument("--name", required=True, help="asset name")
    p.add_argument("--mano", default=None, help="user-supplied MANO_RIGHT.pkl (builds the 45-DoF MANO hand)")
    p.add_argument("--out", default=os.path.join(ASSETS_DIR, "hands"), help="output dir (default: %(default)s)")
    p.add_argument("--palm-normal", default=None, metavar="X,Y,Z",
                   help="direction out of the palm in the file's root link frame (default: derived from the fingers' curl)")
    p = sub.add_parser("import-object", help="import an object mesh (.obj .stl .glb .ply .usd[a])")
    p.add_argument("path", help="mesh file")
    p.add_argument("--name", required=True, help="asset name")
    p.add_argument("--scale", type=float, default=1.0, help="uniform scale to metres (default: %(default)s)")
    p.add_argument("--density", type=float, default=None, help="density [kg/m^3] (default: the importer's)")
    p.add_argument("--mass", type=float, default=None, help="total mass [kg] (instead of --density)")
    p.add_argument("--friction", type=float, default=0.9, help="Coulomb friction coefficient (default: %(default)s)")
    p.add_argument("--restitution", type=float, default=0.05, help="coefficient of restitution (default: %(default)s)")
    p.add_argument("--category", default="imported", help="category stored in the metadata (default: %(default)s)")
    p.add_argument("--no-coacd", action="store_true", help="use one convex hull even if coacd is installed")
    p.add_argument("--out", default=os.path.join(ASSETS_DIR, "objects"), help="output dir (default: %(default)s)")
    args = parser.parse_args(argv)
    if args.cmd == "build":
        only = {s for s in args.only.split(",") if s} or None
        build(args.out, only)
    elif args.cmd == "list":
        _list(args.root)
    elif args.cmd == "import-hand":
        from .import_hand import import_hand  # noqa: PLC0415  (mujoco, pxr, trimesh: --help stays fast)

        if args.path is None and args.mano is None:
            raise AssetError("import-hand: give a hand file PATH or --mano MANO_RIGHT.pkl")
        palm = None
        if args.palm_normal is not None:
            try:
                palm = [float(v) for v in args.palm_normal.split(",")]
            except ValueError:
                palm = []
            if len(palm) != 3 or not any(palm):
                raise AssetError(f"import-hand: --palm-normal '{args.palm_normal}' is not three numbers X,Y,Z (not all zero)")
        report: list[str] = []
        usd = import_hand(args.path, args.name, args.out, mano=args.mano, palm_normal=palm, report=report)
        for line in report:
            print(f"derived {line}")
        print(usd)
    elif args.cmd == "import-object":
        from .import_object import import_object  # noqa: PLC0415  (trimesh, pxr: --help stays fast)

        print(import_object(args.path, args.name, args.out, density=args.density, scale=args.scale, mass=args.mass,
                            friction=args.friction, restitution=args.restitution, category=args.category,
                            use_coacd=False if args.no_coacd else None))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit code (0, or 2 for bad input: hot_warp/cli.py)."""
    return run_cli(_run, argv)


if __name__ == "__main__":
    sys.exit(main())
