"""Loading and saving meshes faithfully: OBJ, PLY (ASCII and binary), STL, OFF, glTF and GLB.

The authored vertex normals are the data meshprep is about, so loading never merges
vertices that differ in normal, UV or colour: a vertex is one distinct corner record of
the file (an OBJ ``v/vt/vn`` triple, a PLY/glTF vertex). Polygons are fan-triangulated in
file order. After loading, every mesh's normals are unit length (see
:func:`meshprep.normals.repair_normals`) and ``Mesh.info`` says what was done:

- ``normals_source``: ``"file"`` or ``"computed"`` (angle-weighted, over vertices merged
  by position so that UV seams do not crease the shading)
- ``normals_renormalized``: normals present but not unit length, now normalized
- ``normals_repaired``: zero-length or non-finite normals, replaced by the area-weighted
  face normal of the faces around that position
- ``polygons_triangulated``: face records with more than three corners

One module per format (:mod:`.obj`, :mod:`.ply`, :mod:`.stl`, :mod:`.off`, :mod:`.gltf`),
each with ``read(path, data) -> Scene`` and ``write(scene, path) -> bytes`` (and
``write_files`` where an output has companion files, see :func:`payloads`); this module
picks one by the file's suffix and imports it only then, so a command pays only for the
formats it touches. Writes are atomic (a temporary file in the target folder, then a
rename) and never replace an existing file unless asked to.
"""

from __future__ import annotations

import importlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from meshprep.errors import MeshprepError
from meshprep.io.common import SIDECAR_FORMATS, concatenate, file_tags, sidecar_path
from meshprep.mesh import Mesh, Scene
from meshprep.normals import repair_normals

__all__ = ["FORMATS", "load", "save", "payloads", "format_of", "write_atomic", "sidecar_path", "concatenate"]

#: File suffix -> format name.
FORMATS = {
    ".obj": "obj",
    ".ply": "ply",
    ".stl": "stl",
    ".off": "off",
    ".gltf": "gltf",
    ".glb": "glb",
}

#: Format name -> the module (in this package) that reads and writes it.
_MODULES = {"obj": "obj", "ply": "ply", "stl": "stl", "off": "off", "gltf": "gltf", "glb": "gltf"}


def _module(fmt: str):
    return importlib.import_module(f"meshprep.io.{_MODULES[fmt]}")


def load(path: str | os.PathLike) -> Scene:
    """Load a mesh file into a :class:`~meshprep.mesh.Scene`.

    Raises :class:`MeshprepError` naming the file for every problem: missing, unreadable,
    truncated, unknown format, no faces, non-finite positions, indices out of range.
    """
    path = Path(path)
    fmt = format_of(path)
    if path.is_symlink() and not path.exists():
        raise MeshprepError(f"{path}: cannot read: broken symbolic link to {os.readlink(path)}")
    if not path.is_file():
        raise MeshprepError(f"{path}: no such file")
    try:
        data = path.read_bytes()
    except OSError as error:
        raise MeshprepError(f"{path}: cannot read: {error.strerror or error}") from error
    if not data.strip():
        raise MeshprepError(f"{path}: file is empty")
    try:
        scene = _module(fmt).read(path, data)
    except MeshprepError:
        raise
    except Exception as error:  # a parser's own failure means a malformed file
        raise MeshprepError(f"{path}: not a readable {fmt.upper()} file ({error})") from error
    if not scene.meshes:
        raise MeshprepError(f"{path}: contains no triangle mesh")
    for mesh in scene.meshes:
        _validate(path, mesh)
        repair_normals(mesh)
    return scene


def save(scene: Scene, path: str | os.PathLike, force: bool = False) -> None:
    """Write ``scene`` in the format ``path``'s suffix names, atomically.

    An existing ``path`` is replaced only with ``force``; the scene's own source file is
    never replaced.
    """
    path = Path(path)
    fmt = format_of(path)
    if scene.source and path.exists() and Path(scene.source).exists():
        if os.path.samefile(scene.source, path):
            raise MeshprepError(f"{path}: is the input file; write the output elsewhere")
    if path.exists() and not force:
        raise MeshprepError(f"{path}: already exists (use --force to overwrite)")
    if not path.parent.is_dir():
        raise MeshprepError(f"{path}: folder {path.parent} does not exist")
    files = payloads(scene, path)
    if fmt in SIDECAR_FORMATS and file_tags(scene):
        files.append((sidecar_path(path), (json.dumps(file_tags(scene), indent=2) + "\n").encode()))
    for companion, _ in files[1:]:
        if companion.exists() and not force:
            raise MeshprepError(f"{companion}: already exists (use --force to overwrite)")
    for file, payload in files[1:] + files[:1]:  # the output last: it names the others
        write_atomic(file, payload)


def payloads(scene: Scene, path: Path) -> list[tuple[Path, bytes]]:
    """The files an output ``path`` consists of, ``path`` first, then its companions (a
    ``.gltf``'s ``OUT.bin``): a format module's ``write_files`` if it has one, else its
    ``write``."""
    module = _module(format_of(path))
    if hasattr(module, "write_files"):
        return module.write_files(scene, path)
    return [(path, module.write(scene, path))]


def format_of(path: str | os.PathLike) -> str:
    """The format name for ``path``'s suffix, or a :class:`MeshprepError`."""
    path = Path(path)
    fmt = FORMATS.get(path.suffix.lower())
    if fmt is None:
        known = ", ".join(sorted(FORMATS))
        raise MeshprepError(f"{path}: unknown format {path.suffix or '(no suffix)'!r}; "
                            f"known: {known}")
    return fmt


def write_atomic(path: Path, payload: bytes) -> None:
    """Write ``payload`` to a temporary file beside ``path``, then rename it over ``path``."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        # mkstemp makes the file private (0600); give it the mode a plain open() would.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        with os.fdopen(fd, "wb") as handle:
            handle.write(payload)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _validate(path: Path, mesh: Mesh) -> None:
    label = f"{path}" + (f" (mesh {mesh.name!r})" if mesh.name else "")
    if mesh.vertex_count == 0:
        raise MeshprepError(f"{label}: mesh has no vertices")
    if mesh.face_count == 0:
        raise MeshprepError(f"{label}: mesh has no faces")
    if not np.isfinite(mesh.positions).all():
        bad = int((~np.isfinite(mesh.positions).all(axis=1)).sum())
        raise MeshprepError(f"{label}: {bad} vertex positions are NaN or infinite")
    low, high = int(mesh.faces.min()), int(mesh.faces.max())
    if low < 0 or high >= mesh.vertex_count:
        raise MeshprepError(
            f"{label}: face index {high if high >= mesh.vertex_count else low} out of range "
            f"(mesh has {mesh.vertex_count} vertices)"
        )
    for key, values in mesh.attributes.items():
        if not np.isfinite(values).all():
            raise MeshprepError(f"{label}: vertex attribute {key!r} has NaN or infinite values")
