"""Loading and saving meshes faithfully: OBJ, PLY (ASCII and binary), STL, OFF, glTF and GLB.

The authored vertex normals are the data meshprep is about, so loading never merges
vertices that differ in normal, UV or colour: a vertex is one distinct corner record of
the file (an OBJ ``v/vt/vn`` triple, a PLY/glTF vertex). Polygons are fan-triangulated in
file order. After loading, every mesh's normals are unit length (see
:func:`meshprep.normals.repair_normals`) and ``Mesh.info`` says what was done:

- ``normals_source``: ``"file"`` or ``"computed"`` (angle-weighted, over vertices merged
  by position so that UV seams do not crease the shading), with ``normals_mode`` saying
  how (``smooth``, ``flat``, ``angle:30``: :func:`meshprep.normals.with_computed_normals`)
- ``normals_renormalized``: normals present but not unit length, now normalized
- ``normals_repaired``: zero-length or non-finite normals, replaced by the area-weighted
  face normal of the faces around that position
- ``polygons_triangulated``: face records with more than three corners
- ``normals_decoded``: the file's normals as decoded, before that repair (only where it
  changed them), and ``normals_encoding``: ``"snorm8"`` or ``"snorm16"`` for normals
  stored as normalized integers (glTF): what :mod:`meshprep.check` measures

One module per format (:mod:`.obj`, :mod:`.ply`, :mod:`.stl`, :mod:`.off`, :mod:`.gltf`; and
:mod:`.meshlab` reads COLLADA, 3DS, X3D, VRML and more through MeshLab, with the
``[meshlab]`` extra),
each with ``read(path, data) -> Scene`` and ``write(scene, path) -> bytes`` (a mapping
path -> bytes, and ``companion_paths(path)``, where an output has companion files); this module
picks one by the file's suffix and imports it only then, so a command pays only for the
formats it touches. An output and its companions (sidecar, snippet, a glTF's buffers) are
written as one unit (:func:`write_atomic_group`: temporary files beside the targets, then
renames, all or none); an existing file is replaced only when asked to, and a file this
process loaded never is.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import os
import re
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

from meshprep.errors import MeshprepError, about, out_of_memory
from meshprep.io.common import (
    MESHLAB_FORMATS,
    SIDECAR_FORMATS,
    allow_outside_uris,
    concatenate,
    file_tags,
    is_input,
    outside_uris_allowed,
    protect,
    sidecar_path,
)
from meshprep.mesh import Mesh, Scene
from meshprep.normals import repair_normals

__all__ = ["FORMATS", "load", "accept", "save", "encode", "output_paths", "format_of", "write_atomic",
           "write_atomic_group", "digests", "check_targets", "stage", "commit", "discard", "protect",
           "sidecar_path", "concatenate", "allow_outside_uris",
           "outside_uris_allowed"]

#: File suffix -> format name.
FORMATS = {
    ".obj": "obj",
    ".ply": "ply",
    ".stl": "stl",
    ".off": "off",
    ".gltf": "gltf",
    ".glb": "glb",
    **{f".{fmt}": fmt for fmt in MESHLAB_FORMATS},
}

#: Format name -> the module (in this package) that reads and writes it.
_MODULES = {"obj": "obj", "ply": "ply", "stl": "stl", "off": "off", "gltf": "gltf", "glb": "gltf",
            **{fmt: "meshlab" for fmt in MESHLAB_FORMATS}}


def _module(fmt: str):
    return importlib.import_module(f"meshprep.io.{_MODULES[fmt]}")


def load(path: str | os.PathLike, normals: str | None = None) -> Scene:
    """Load a mesh file into a :class:`~meshprep.mesh.Scene`.

    ``normals``: how a mesh without normals gets them (``smooth``, ``flat`` or
    ``angle:DEGREES``; :data:`meshprep.normals.DEFAULT_NORMALS` where None), see
    :func:`meshprep.normals.with_computed_normals`.

    Raises :class:`MeshprepError` naming the file for every problem: missing, unreadable,
    truncated, unknown format, no faces, non-finite positions, indices out of range.
    """
    path = Path(path)
    fmt = format_of(path)
    if path.is_symlink() and not path.exists():
        raise MeshprepError(f"{path}: cannot read: broken symbolic link to {os.readlink(path)}")
    if not path.is_file():  # a FIFO or device would block the read
        special = path.exists() and not path.is_dir()
        what = "not a regular file" if special else "no such file" + (" (a folder)" * path.is_dir())
        raise MeshprepError(f"{path}: {what}")
    try:
        data = path.read_bytes()
    except OSError as error:
        raise MeshprepError(f"{path}: cannot read: {error.strerror or error}") from error
    protect(path)
    if data.isspace() or not data:  # (isspace stops at the first byte that is not)
        raise MeshprepError(f"{path}: file is empty")
    try:
        scene = _module(fmt).read(path, data)
    except MeshprepError as error:
        raise about(path, error) from error
    except MemoryError:  # (a compressed file can hold more than memory: not malformed)
        raise out_of_memory(path) from None
    except Exception as error:  # a parser's own failure means a malformed file
        # A lookup or import failure deep in a parser says nothing about the file.
        detail = ("malformed or truncated data" if isinstance(
            error, (LookupError, ImportError, AttributeError, TypeError)) else str(error))
        raise MeshprepError(f"{path}: not a readable {fmt.upper()} file ({detail})") from error
    return accept(path, scene, normals)


def accept(label: object, scene: Scene, normals: str | None = None) -> Scene:
    """``scene`` checked as every loaded file is, its normals made unit length in place
    (:func:`~meshprep.normals.repair_normals`, computed as ``normals`` says where a mesh
    has none); a tag with NaN or infinite values dropped.

    For files, ``label`` is the path; for meshes given in memory, their kind
    (:mod:`meshprep.interop`). Raises :class:`MeshprepError` naming ``label``: no meshes,
    no vertices or faces, non-finite positions or attributes, indices out of range.
    """
    if not scene.meshes:
        raise MeshprepError(f"{label}: contains no triangle mesh")
    for index, mesh in enumerate(scene.meshes):
        # a name from an undecodable file name is a label: writers need it as text
        mesh.name = mesh.name and mesh.name.encode("utf-8", "surrogateescape").decode("utf-8", "replace")
        _validate(label, mesh)
        decoded = mesh.normals.copy() if len(mesh.normals) == mesh.vertex_count else None
        scene.meshes[index] = mesh = repair_normals(mesh, normals)
        if decoded is not None and decoded.shape == mesh.normals.shape \
                and not np.array_equal(decoded, mesh.normals):
            mesh.info["normals_decoded"] = decoded  # what a reader of the file gets
        if mesh.tags is not None and not _all_finite(mesh.tags):  # a tag no bound can come from
            mesh.tags = None
            mesh.info["tag_rejected"] = "it has NaN or infinite values"
    return scene


def _all_finite(value: object) -> bool:
    """Whether every number in a JSON-like value is finite."""
    if isinstance(value, dict):
        return all(map(_all_finite, value.values()))
    if isinstance(value, list | tuple):
        return all(map(_all_finite, value))
    return not isinstance(value, float) or np.isfinite(value)


def save(scene: Scene, path: str | os.PathLike, force: bool = False,
         companions: Mapping[Path, bytes] | None = None) -> dict[Path, str]:
    """Write ``scene`` in the format ``path``'s suffix names, with its companions, as one unit.

    The unit is the output, its sidecar (OBJ, OFF, STL), any file the format writes
    beside it, and ``companions`` (e.g. a shader snippet): every target is checked
    first (:func:`check_targets`), then all are written or none (:func:`write_atomic_group`).
    An existing target is replaced only with ``force``; a file this process loaded
    (an input) never is.

    Returns
    -------
    the SHA-256 (hex) of every file written, by path
    """
    return write_atomic_group(encode(scene, path, companions), force=force)


def encode(scene: Scene, path: str | os.PathLike,
           companions: Mapping[Path, bytes] | None = None) -> dict[Path, bytes]:
    """Every file :func:`save` would write for ``scene`` at ``path``: path -> bytes.

    A format module's ``write`` returns the output's bytes, or a mapping path -> bytes
    when it writes companion files (the output's own path among them). A tag goes out
    only if it was measured on the data written (:func:`meshprep.export.seal`) or is
    true for it (:func:`meshprep.check.true_tags_only`); any other is dropped.
    """
    path = Path(path)
    fmt = format_of(path)
    check_targets(output_paths(path), force=True)  # no work for an unwritable target
    if any(m.tags is not None for m in scene.meshes):
        from meshprep.check import true_tags_only

        scene = true_tags_only(scene)  # never a tag that was not measured on this data
    if scene.format == "ply" and fmt != "ply":  # its face data, as the output holds it
        from meshprep.io.ply import faces_as_vertex_data

        scene = faces_as_vertex_data(scene)
    written = _module(fmt).write(scene, path)
    files = dict(written) if isinstance(written, Mapping) else {path: written}
    tags = file_tags(scene)
    if fmt in SIDECAR_FORMATS and tags:
        files[sidecar_path(path)] = (json.dumps(tags, indent=2, allow_nan=False) + "\n").encode()
    files.update(companions or {})
    return files


def output_paths(path: str | os.PathLike) -> list[Path]:
    """The files a tagged output at ``path`` consists of: itself and its companions.

    A format module may name its own companions with ``companion_paths(path)``.
    """
    path = Path(path)
    fmt = format_of(path)
    paths = [path] + ([sidecar_path(path)] if fmt in SIDECAR_FORMATS else [])
    named = getattr(_module(fmt), "companion_paths", None)
    return paths + (list(named(path)) if named else [])


def format_of(path: str | os.PathLike) -> str:
    """The format name for ``path``'s suffix, or a :class:`MeshprepError`."""
    path = Path(path)
    fmt = FORMATS.get(path.suffix.lower())
    if fmt is None:
        known = ", ".join(sorted(FORMATS))
        raise MeshprepError(f"{path}: unknown format {path.suffix or '(no suffix)'!r}; "
                            f"known: {known}")
    return fmt


#: How :func:`write_atomic_group` names its temporary files: ``.NAME.XXXXXXXX.tmp`` beside
#: ``NAME`` (``XXXXXXXX`` as :func:`tempfile.mkstemp` makes it).
TEMP_PATTERN = re.compile(r"^\..+\.[a-z0-9_]{8}\.tmp$")


def write_atomic(path: str | os.PathLike, payload: bytes) -> str:
    """Write ``payload`` to ``path`` atomically, replacing it (never an input); its SHA-256."""
    path = Path(path)
    return write_atomic_group({path: payload}, force=True)[path]


def write_atomic_group(files: Mapping[Path, bytes], force: bool = False) -> dict[Path, str]:
    """Write several files as one unit: all of them, or none.

    Every target is checked first (:func:`check_targets`); then every payload goes to a
    temporary file beside its target, and only when all are written are they renamed
    over their targets. If a rename fails, the targets already renamed get their old
    content back (or are removed), so a failure leaves every target as it was. An
    interruption (Ctrl-C, SIGTERM, which the CLI turns into an exception) removes the
    temporary files; those of a SIGKILL match :data:`TEMP_PATTERN`. OS errors are
    :class:`MeshprepError` naming the target.

    Returns
    -------
    the SHA-256 (hex) of every file, by path
    """
    files = {Path(p): data for p, data in files.items()}
    check_targets(files, force=force)
    found: dict[Path, str] = {}
    commit(stage(files, found))
    return found


def digests(files: Mapping[Path, bytes]) -> dict[Path, str]:
    """The SHA-256 (hex) of every payload, by path: what a manifest records of an output."""
    return {Path(path): _sha256(data) for path, data in files.items()}


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def check_targets(paths: Iterable[Path], force: bool = False) -> None:
    """Refuse, before any work, a set of targets that cannot all be written.

    A target that is an input (a file this process loaded, compared by device and inode,
    so links count), a folder, in a folder that is missing or not writable, or that exists
    (without ``force``) is a :class:`MeshprepError` naming it.
    """
    for path in map(Path, paths):
        _check_name_length(path)
        if os.path.lexists(path):
            if is_input(path):
                raise MeshprepError(f"{path}: is an input file; write the output elsewhere")
            if path.is_dir():
                raise MeshprepError(f"{path}: is a folder; cannot write a file there")
            if not force:
                raise MeshprepError(f"{path}: already exists (use --force to overwrite)")
        folder = path.parent
        if not folder.is_dir():
            state = "is not a folder" if folder.exists() else "does not exist"
            raise MeshprepError(f"{path}: cannot write: {folder} {state}")
        if not os.access(folder, os.W_OK | os.X_OK):
            raise MeshprepError(f"{path}: cannot write: folder {folder} is not writable")


#: Bytes a temporary file's name adds to its target's (``.NAME.XXXXXXXX.tmp``).
_TEMP_EXTRA = len("..12345678.tmp")


def _check_name_length(path: Path) -> None:
    """A target whose temporary file's name is too long for its folder would fail only at
    the end, after the work: refuse it first."""
    try:
        limit = os.pathconf(path.parent if path.parent.is_dir() else ".", "PC_NAME_MAX")
    except (OSError, ValueError):
        return
    size = len(os.fsencode(path.name))
    if size + _TEMP_EXTRA > limit:
        raise MeshprepError(f"{path}: file name too long ({size} bytes; at most "
                            f"{limit - _TEMP_EXTRA} here, to leave room for its temporary file)")


def stage(files: Mapping[Path, bytes], digests: dict[Path, str] | None = None) -> dict[Path, Path]:
    """Write every payload to a temporary file beside its target, on disk (``fsync``:
    a power cut after the rename leaves the new content, not an empty file); target ->
    temporary file. ``digests``, where given, is filled with the SHA-256 of every payload
    (as :func:`digests`).

    On any failure the temporary files written so far are removed. (The ``fsync`` stays in
    the calling thread: a batch's Ctrl-C lands there, and a join it interrupts can hang.)
    """
    staged: dict[Path, Path] = {}
    try:
        for path, payload in files.items():
            staged[path] = _temp_beside(path)
            with open(staged[path], "wb") as handle:
                handle.write(payload)
                handle.flush()
                os.fsync(handle.fileno())
            if digests is not None:
                digests[path] = _sha256(payload)
    except BaseException as error:
        discard(staged)
        if isinstance(error, OSError):
            raise MeshprepError(f"{path}: cannot write: {error.strerror or error}") from error
        raise
    return staged


def commit(staged: Mapping[Path, Path]) -> None:
    """Rename staged temporary files over their targets, all or none, then sync their
    folders."""
    backups: dict[Path, Path] = {}
    renamed: list[Path] = []
    try:
        for path in staged:
            if os.path.lexists(path):  # a hard link keeps the old content for a rollback
                backups[path] = _temp_beside(path, create=False)
                os.link(path, backups[path], follow_symlinks=False)
        for path, temp in staged.items():
            os.replace(temp, path)
            renamed.append(path)
    except BaseException as error:
        for path in reversed(renamed):
            if path in backups:
                os.replace(backups.pop(path), path)
            else:
                path.unlink(missing_ok=True)
        discard(staged)
        if isinstance(error, OSError):
            where = error.filename and Path(error.filename)
            target = next((p for p, t in staged.items() if where in (p, t)), path)
            raise MeshprepError(f"{target}: cannot write: {error.strerror or error}") from error
        raise
    finally:
        discard(backups)
    for folder in dict.fromkeys(path.parent for path in staged):
        _sync_folder(folder)


def _sync_folder(folder: Path) -> None:
    """Put a folder's renames on disk, so that after a power cut its outputs are the new
    files (the files themselves were synced before the renames). Best effort: the outputs
    are in place already, and some file systems cannot sync a folder."""
    try:
        handle = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(handle)
    except OSError:
        pass
    finally:
        os.close(handle)


def discard(staged: Mapping[Path, Path]) -> None:
    """Remove the temporary files of :func:`stage` (those that exist)."""
    for temp in staged.values():
        Path(temp).unlink(missing_ok=True)


def _temp_beside(path: Path, create: bool = True) -> Path:
    """A new temporary file name beside ``path`` matching :data:`TEMP_PATTERN`."""
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    if create:
        # mkstemp makes the file private (0600); give it the mode a plain open() would.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(name, 0o666 & ~umask)
    else:
        os.unlink(name)
    return Path(name)


#: The coordinates a mesh may have: those float32 holds as normal numbers, as glTF, STL and
#: every shader store positions. Within it, the products the analysis forms (squared
#: lengths, cross products, quadrics: up to fourth powers) stay normal in float64 too.
FLOAT32_EXTENT = (float(np.finfo(np.float32).tiny), float(np.finfo(np.float32).max))


def _check_extent(label: str, extent: float) -> None:
    """Refuse a mesh whose largest coordinate magnitude ``extent`` float32 cannot hold
    (beyond its range, or so small that float32 rounding collapses the mesh); an
    all-zero mesh (``extent`` 0) is only degenerate and passes."""
    low, high = FLOAT32_EXTENT
    if extent > high or 0 < extent < low:
        raise MeshprepError(
            f"{label}: coordinates reach {extent:.3g}, outside the {low:.3g} to {high:.3g} "
            "that float32 positions (glTF, STL, shaders) hold; scale the mesh")


def _validate(path: object, mesh: Mesh) -> None:
    label = f"{path}" + (f" (mesh {mesh.name!r})" if mesh.name else "")
    if mesh.vertex_count == 0:
        raise MeshprepError(f"{label}: mesh has no vertices")
    if mesh.face_count == 0:
        raise MeshprepError(f"{label}: mesh has no faces")
    if not np.isfinite(mesh.positions).all():
        bad = int((~np.isfinite(mesh.positions).all(axis=1)).sum())
        raise MeshprepError(f"{label}: {bad} vertex positions are NaN or infinite")
    _check_extent(label, float(np.abs(mesh.positions).max()))
    low, high = int(mesh.faces.min()), int(mesh.faces.max())
    if low < 0 or high >= mesh.vertex_count:
        raise MeshprepError(
            f"{label}: face index {high if high >= mesh.vertex_count else low} out of range "
            f"(mesh has {mesh.vertex_count} vertices)"
        )
    for key, values in mesh.attributes.items():
        if not np.isfinite(values).all():
            raise MeshprepError(f"{label}: vertex attribute {key!r} has NaN or infinite values")
        reach = float(np.abs(values).max(initial=0.0))
        if reach > FLOAT32_EXTENT[1]:  # a glTF output would store it as infinity
            raise MeshprepError(f"{label}: vertex attribute {key!r} reaches {reach:.3g}, beyond "
                                f"the {FLOAT32_EXTENT[1]:.3g} that float32 (glTF) holds")
