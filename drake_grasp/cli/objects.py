"""`drake-grasp object add|list|show|check`: the object library (drake_grasp.core.library).

The library folder is --library DIR, else $DRAKE_GRASP_OBJECTS, else ~/.drake_grasp/objects; the flag
sets the variable for this process and the workers it starts."""

from __future__ import annotations

import os
import time
from pathlib import Path

from drake_grasp.cli.common import _emit, positive, writable_file


def use_library(args) -> None:
    """--library DIR for this command and its workers (they read $DRAKE_GRASP_OBJECTS)."""
    from drake_grasp.core.objects import ENV_OBJECTS_DIR

    lib = getattr(args, "library", None)
    if lib:
        os.environ[ENV_OBJECTS_DIR] = str(Path(lib).expanduser().resolve())


def _options(args):
    from drake_grasp.core.mesh_import import ImportOptions

    rgba = tuple(args.rgba) if getattr(args, "rgba", None) else None
    return ImportOptions(scale=args.scale, mass=args.mass, density=args.density, mu=args.mu, rgba=rgba)


def _summary(meta: dict) -> str:
    s = meta["size"]
    poses = ", ".join(f"{p['name']} ({p['top_down_grasps']} top-down grasps)" for p in meta["rest_poses"])
    return (f"{meta['name']}: {s[0] * 100:.1f} x {s[1] * 100:.1f} x {s[2] * 100:.1f} cm, {meta['mass_kg'] * 1000:.0f} g, "
            f"mu {meta['mu']:g}, collision {meta['collision']}; rest poses: {poses}; "
            f"fits the gripper: {'yes' if meta.get('fits_gripper') else 'no'}")


def cmd_add(args) -> int:
    from drake_grasp.core import library

    use_library(args)
    t0 = time.perf_counter()
    model = library.add(args.file, args.name, _options(args), replace=args.replace)
    meta = _read_meta(model.entry)
    print(f"added {_summary(meta)} -> {model.entry} ({time.perf_counter() - t0:.1f} s)")
    _emit(args, {**meta, "entry": model.entry, "wall_s": round(time.perf_counter() - t0, 2)})
    return 0


def _read_meta(entry) -> dict:
    import json

    return json.loads((Path(entry) / "meta.json").read_text())


def cmd_list(args) -> int:
    from drake_grasp.core import library
    from drake_grasp.core.objects import objects_dir

    use_library(args)
    rows = library.entries()
    print(f"object library {objects_dir()}: {len(rows)} entries")
    for m in rows:
        print("  " + _summary(m))
    _emit(args, {"library": str(objects_dir()), "entries": [
        {k: m[k] for k in ("name", "source", "sha256", "mass_kg", "size", "mu", "collision")}
        | {"rest_poses": [p["name"] for p in m["rest_poses"]]} for m in rows]})
    return 0


def cmd_show(args) -> int:
    from drake_grasp.core import library
    from drake_grasp.core.objects import get_object
    from drake_grasp.core.objectview import render_object_sheet

    use_library(args)
    name = library.resolve(args.name)
    model = get_object(name)
    out = writable_file(args.out or f"{name}.png", "--out")
    info = render_object_sheet(model, out)
    print(f"{name}: {info['mass_kg'] * 1000:.0f} g, {info['size_cm']} cm, fits the gripper: "
          f"{'yes' if info['fits_gripper'] else 'no'}; drew {len(model.rest_poses)} rest poses with their grasps in {out}")
    _emit(args, {**info, "png": str(out)})
    return 0


def cmd_check(args) -> int:
    from drake_grasp.core import library

    t0 = time.perf_counter()
    meta = library.check(args.file, _options(args))
    print(f"ok: {_summary(meta)} (import {time.perf_counter() - t0:.1f} s; nothing written)")
    if meta.get("repairs"):
        print(f"repairs: {'; '.join(meta['repairs'])}")
    _emit(args, {k: v for k, v in meta.items() if k != "source"} | {"source": meta["source"]})
    return 0


def add_commands(sub) -> None:
    o = sub.add_parser("object", help="the object library: bring your own mesh or SDF/URDF object",
                       description="Import objects from files (OBJ, STL, PLY, single-body SDF/URDF) into the "
                                   "object library; its entries work wherever a catalogue object does.")
    ops = o.add_subparsers(dest="op", required=True, metavar="OP")

    def lib_arg(p):
        p.add_argument("--library", metavar="DIR", help="the object library folder (default $DRAKE_GRASP_OBJECTS, "
                                                        "else ~/.drake_grasp/objects)")
        p.add_argument("--json", action="store_true")

    def import_args(p):
        p.add_argument("file", help="a mesh (OBJ, STL, PLY) or a single-body SDF/URDF model")
        p.add_argument("--scale", type=positive, default=1.0, help="file units -> metres (a mesh in mm: 0.001)")
        m = p.add_mutually_exclusive_group()
        m.add_argument("--mass", type=positive, help="kg (default: the file's, else volume x density)")
        m.add_argument("--density", type=positive, help="kg/m^3 (default 620: PLA printed at 50%% infill)")
        p.add_argument("--mu", type=positive, help="friction coefficient of its surface (default 0.35)")
        p.add_argument("--rgba", type=float, nargs=4, metavar=("R", "G", "B", "A"), help="colour, 0..1 each")

    a = ops.add_parser("add", help="import a file into the library under a name")
    import_args(a)
    a.add_argument("--name", required=True, help="its name (lower-case letters, digits, _)")
    a.add_argument("--replace", action="store_true", help="replace an entry of that name")
    lib_arg(a)
    a.set_defaults(func=cmd_add)

    ls = ops.add_parser("list", help="the library's entries")
    lib_arg(ls)
    ls.set_defaults(func=cmd_list)

    sh = ops.add_parser("show", help="a PNG of an object's rest poses with their ground-truth grasps")
    sh.add_argument("name", help="a library entry, a catalogue object or a file")
    sh.add_argument("--out", help="the PNG to write (default NAME.png)")
    lib_arg(sh)
    sh.set_defaults(func=cmd_show)

    c = ops.add_parser("check", help="import a file into a temporary folder and report (nothing is written)")
    import_args(c)
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_check)


def resolve_objects(refs, flag: str) -> list[str]:
    """Object names for --object/--objects values: catalogue names, library entries or mesh/model
    files (imported once per content hash); a bad one is a one-line error naming the flag."""
    from drake_grasp.cli.common import UsageError
    from drake_grasp.core import library
    from drake_grasp.core.errors import DrakeGraspError

    out = []
    for r in refs:
        try:
            out.append(library.resolve(r, log=lambda m: print(f"importing {m}", flush=True)))
        except DrakeGraspError as e:
            raise UsageError(f"{flag} {r}: {e}") from None
    return out
