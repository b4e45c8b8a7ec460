"""The object library: imported objects (core.mesh_import) kept by name in a folder, usable wherever
a catalogue object is (core.objects.get_object finds them).

The folder is `--library DIR`, else $DRAKE_GRASP_OBJECTS, else ~/.drake_grasp/objects (never inside
the repository). Layout:

    LIBRARY/NAME/               one entry per `drake-grasp object add` (meta.json, model.sdf, meshes)
    LIBRARY/.cache/STEM_HASH/   imports of files named directly (a scenario's `file:`, a path given
                                to --object/--objects), keyed by the file's content hash and the
                                import options: a second use is instant, a changed file is imported anew

Every entry is written into a temporary folder beside its final place and renamed there when it is
complete, so a failed or interrupted import leaves no half-written entry.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

from drake_grasp.core import mesh_import
from drake_grasp.core.errors import DrakeGraspError
from drake_grasp.core.mesh_import import ImportOptions, ObjectImportError
from drake_grasp.core.objects import CACHE_SUBDIR, CATALOGUE, MeshObject, find_imported, load_mesh_object, objects_dir

FILE_SUFFIXES = mesh_import.MESH_SUFFIXES + mesh_import.MODEL_SUFFIXES


class LibraryError(DrakeGraspError, ValueError):
    """A library request that cannot be done (the message names the entry or the folder)."""


def _root(library=None, create: bool = False) -> Path:
    root = objects_dir(library)
    if create:
        try:
            root.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise LibraryError(f"object library {root}: cannot create the folder ({e.strerror})") from None
    return root


def _atomic_import(path, final: Path, name: str, options: ImportOptions, log=None) -> dict:
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{final.name}-", dir=final.parent))
    try:
        meta = mesh_import.import_object(path, tmp / "entry", name, options, log=log)
        if final.exists():
            shutil.rmtree(final)
        (tmp / "entry").rename(final)
        _touch_mtime(final)
        return meta
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _touch_mtime(entry: Path) -> None:
    meta = entry / "meta.json"
    meta.write_text(meta.read_text())  # a new mtime: loaded copies of an older entry are not reused


def _cache_name(path: Path, sha: str) -> str:
    return f"{mesh_import.sanitize_name(path.stem)}_{sha[:12]}"


def import_cached(path, options: ImportOptions = ImportOptions(), library=None, log=None) -> MeshObject:
    """The object of a file, imported once per content hash (and options) into the library's cache."""
    path = Path(path)
    options.validate(str(path))
    sha = mesh_import.content_hash(path, options)
    name = _cache_name(path, sha)
    entry = _root(library, create=True) / CACHE_SUBDIR / name
    if not (entry / "meta.json").is_file():
        _atomic_import(path, entry, name, options, log)
    return load_mesh_object(entry)


def check(path, options: ImportOptions = ImportOptions(), log=None) -> dict:
    """Imports into a temporary folder and removes it: the meta an `add` would record (no side effects)."""
    with tempfile.TemporaryDirectory(prefix="drake-grasp-check-") as tmp:
        return mesh_import.import_object(path, Path(tmp) / "entry", "", options, log=log)


def add(path, name: str, options: ImportOptions = ImportOptions(), library=None, replace: bool = False,
        log=None) -> MeshObject:
    """Imports `path` as library entry `name` (an earlier import of the same content is reused)."""
    from drake_grasp.core.shapes import procedural_shapes

    path = Path(path)
    if not name or mesh_import.sanitize_name(name) != name:
        raise LibraryError(f"--name {name!r}: use lower-case letters, digits and _ (starting with a letter), "
                           f"e.g. {mesh_import.sanitize_name(name or path.stem)!r}")
    if name in CATALOGUE:
        raise LibraryError(f"--name {name!r}: is a catalogue object ({', '.join(CATALOGUE)}); choose another name")
    if name in {m.name for m in procedural_shapes()}:
        raise LibraryError(f"--name {name!r}: is a procedural shape's name; choose another name")
    root = _root(library, create=True)
    final = root / name
    if final.exists() and not replace:
        raise LibraryError(f"--name {name!r}: the library {root} already has an entry of that name "
                           "(`drake-grasp object show` it, or pass --replace)")
    cached = import_cached(path, options, library, log)
    tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{name}-", dir=root))
    try:
        shutil.copytree(cached.entry, tmp / "entry")
        meta = json.loads((tmp / "entry" / "meta.json").read_text())
        sdf = (tmp / "entry" / "model.sdf").read_text()
        (tmp / "entry" / "model.sdf").write_text(sdf.replace(f'<model name="{meta["name"]}">', f'<model name="{name}">'))
        meta["name"] = name
        (tmp / "entry" / "meta.json").write_text(json.dumps(meta, indent=1))
        if final.exists():
            shutil.rmtree(final)
        (tmp / "entry").rename(final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return load_mesh_object(final)


def entries(library=None) -> list[dict]:
    """The library's entries' meta dicts, by name."""
    root = _root(library)
    if not root.is_dir():
        return []
    out = []
    for d in sorted(root.iterdir()):
        if d.is_dir() and not d.name.startswith(".") and (d / "meta.json").is_file():
            out.append(json.loads((d / "meta.json").read_text()))
    return out


def is_file_ref(ref: str) -> bool:
    return Path(ref).suffix.lower() in FILE_SUFFIXES


def resolve(ref: str, options: ImportOptions = ImportOptions(), library=None, base=None, log=None) -> str:
    """The object name for `ref`: a catalogue name, a library entry, or a mesh/model file path
    (imported into the cache; relative to `base` when given). LibraryError if none."""
    if ref in CATALOGUE:
        return ref
    if is_file_ref(ref):
        p = Path(ref)
        if base is not None and not p.is_absolute():
            p = Path(base) / p
        try:
            return import_cached(p, options, library, log).name
        except ObjectImportError:
            raise
    if find_imported(ref, library) is not None:
        return ref
    raise LibraryError(f"unknown object {ref!r}: not a catalogue object ({', '.join(CATALOGUE)}), not an entry of the "
                       f"object library {_root(library)} (`drake-grasp object list`), not a mesh or model file "
                       f"({', '.join(FILE_SUFFIXES)})")


def resolve_all(refs, library=None, log=None) -> list[str]:
    return [resolve(r, library=library, log=log) for r in refs]


def object_hashes(names) -> dict:
    """{name: content sha256} of the imported objects among `names` (catalogue objects have none):
    what a campaign config records, so a changed object cannot resume into an old campaign."""
    from drake_grasp.core.objects import get_object

    out = {}
    for n in names:
        if n not in CATALOGUE:
            out[n] = get_object(n).sha256
    return out


def check_object_hashes(expected: dict) -> None:
    """LibraryError when an object here (this machine's library, e.g. a cluster node's) has another
    content hash than `expected` {name: sha256}, the driver's: it would make other scenes."""
    import socket

    from drake_grasp.core.objects import get_object

    for name, sha in expected.items():
        got = get_object(name).sha256
        if got != sha:
            raise LibraryError(f"object {name!r} on {socket.gethostname()} has content hash {got[:12]}, the driver's "
                               f"is {sha[:12]}; install the same object library on every node")
