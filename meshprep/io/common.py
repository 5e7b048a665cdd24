"""What the format modules share: the files an input reads (:func:`input_file`,
:func:`read_input`), tags in comments and sidecars, fan triangulation, joining a scene into
one mesh for one-mesh formats, and relocating relative references."""

from __future__ import annotations

import json
import os
import stat
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from meshprep import tagtext
from meshprep.errors import MeshprepError
from meshprep.mesh import Mesh, Scene, join

#: Formats whose tags also go to a JSON sidecar file.
SIDECAR_FORMATS = ("obj",)
#: Formats that store no vertex normals (the readers compute them), so they cannot carry
#: a tag: its Θ is about normals no reader of the file sees. (OFF's NOFF variant stores
#: normals, but trimesh reads only the positions of a NOFF file.)
NO_NORMAL_FORMATS = ("off", "stl")
#: Formats read through MeshLab (:mod:`meshprep.io.meshlab`, the ``[meshlab]`` extra) and
#: never written.
MESHLAB_FORMATS = ("dae", "3ds", "x3d", "x3dv", "wrl", "ctm", "ptx", "gts", "tri", "vmi")
#: What to write instead.
NORMAL_FORMATS = ".ply, .obj, .glb or .gltf"


def no_normals_error(path: str | os.PathLike) -> MeshprepError:
    """The one-line refusal to write a tag (or a refined mesh) to an OFF or STL file."""
    fmt = Path(path).suffix.lower()[1:].upper()
    return MeshprepError(f"{path}: {fmt} stores no vertex normals, so it cannot carry the "
                         f"refined normals or their tag; write {NORMAL_FORMATS} instead")


#: (device, inode, mtime) of every file this process read as (part of) an input: never a
#: target. The mtime tells a file from a later one given a deleted input's inode (a
#: long-lived process: the API, a batch, a test run).
_INPUTS: set[tuple[int, int, int]] = set()
#: Whether a file may name files outside its own folder tree (``--allow-outside-uris``).
_OUTSIDE_ALLOWED = [False]


def protect(path: str | os.PathLike) -> None:
    """Record ``path`` as an input: :func:`meshprep.io.check_targets` refuses to write over
    it, with or without ``force`` (compared by device and inode, so links count, and by
    modification time: a file written since is another)."""
    try:
        info = os.stat(path)
    except OSError:
        return
    _INPUTS.add(_identity(info))


def is_input(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a file recorded by :func:`protect`, unchanged since."""
    try:
        info = os.stat(path)
    except OSError:
        return False
    return _identity(info) in _INPUTS


def _identity(info: os.stat_result) -> tuple[int, int, int]:
    return info.st_dev, info.st_ino, info.st_mtime_ns


def allow_outside_uris(allowed: bool) -> None:
    """Let (or stop) files name buffers, images and materials outside their folder tree."""
    _OUTSIDE_ALLOWED[0] = bool(allowed)


def outside_uris_allowed() -> bool:
    """Whether :func:`allow_outside_uris` lets files name files outside their tree."""
    return _OUTSIDE_ALLOWED[0]


def input_file(source: Path, reference: str) -> Path:
    """The file that ``source`` names by the relative reference ``reference`` (a URI's
    decoded path, an ``mtllib`` name), recorded as an input (:func:`protect`).

    The one way a reader reaches a file besides the one it was given: the file must lie in
    ``source``'s folder tree (links resolved), unless :func:`allow_outside_uris`; otherwise
    a :class:`MeshprepError` naming ``source`` and the reference.
    """
    target = source.parent / reference
    if not _OUTSIDE_ALLOWED[0]:
        root = Path(os.path.realpath(source.parent))
        if Path(reference).is_absolute() or not Path(os.path.realpath(target)).is_relative_to(root):
            raise MeshprepError(f"{source}: refers to {reference!r}, outside the input's folder "
                                f"{source.parent}; refused (--allow-outside-uris reads it)")
    protect(target)
    return target


def read_input(path: Path, size: int | None = None) -> bytes:
    """The bytes of a file an input reads (from :func:`input_file`): the first ``size``
    bytes when given (a declared length: a larger file is not read further), else all."""
    with open(path, "rb") as handle:
        if not stat.S_ISREG(os.fstat(handle.fileno()).st_mode):  # a FIFO or device would block
            raise MeshprepError(f"{path}: not a regular file")
        protect(path)
        return handle.read(-1 if size is None else size)


def read_only_error(path: str | os.PathLike) -> MeshprepError:
    """The one-line refusal to write a format meshprep only reads (through MeshLab)."""
    return MeshprepError(f"{path}: meshprep reads {Path(path).suffix} files (through MeshLab) but "
                         f"does not write them; write {NORMAL_FORMATS} instead")


def sidecar_path(path: str | os.PathLike) -> Path:
    """Where OBJ outputs also keep their tags as JSON: ``OUT.meshprep.json``."""
    path = Path(path)
    return path.with_name(path.name + ".meshprep.json")


def file_tags(scene: Scene) -> dict | None:
    """The tag of a single-mesh file format: the first mesh's (all carry the file's)."""
    return scene.meshes[0].tags if scene.meshes else None


def read_tags(path: Path, comment_lines: Sequence[str]) -> dict | None:
    """Tags from a file's comment lines, else from its sidecar, else None."""
    try:
        tags = tagtext.parse_tag_lines(comment_lines)
        if tags is None and path.suffix.lower()[1:] in SIDECAR_FORMATS:
            sidecar = sidecar_path(path)
            if sidecar.is_file():
                tags = json.loads(read_input(sidecar))
    except (MeshprepError, json.JSONDecodeError) as error:
        raise MeshprepError(f"{path}: unreadable meshprep tags ({error})") from error
    return tags


def fan_triangulate(polygons: Sequence[Sequence[int]]) -> tuple[np.ndarray, int]:
    """Fan-triangulate polygons in order.

    Returns
    -------
    faces : (F, 3) int64
    triangulated : number of input polygons with more than three corners
    """
    lengths = np.fromiter((len(p) for p in polygons), dtype=np.int64, count=len(polygons))
    if len(lengths) and (lengths == 3).all():
        return np.asarray(polygons, dtype=np.int64).reshape(-1, 3), 0
    flat = np.fromiter((i for p in polygons for i in p), dtype=np.int64, count=int(lengths.sum()))
    return fan_triangulate_flat(flat, lengths)


def fan_triangulate_flat(corners: np.ndarray, lengths: np.ndarray) -> tuple[np.ndarray, int]:
    """Fan-triangulate polygons given as their (C,) corners end to end and (P,) lengths.

    Returns
    -------
    faces : (F, 3) int64
    triangulated : number of input polygons with more than three corners
    """
    if len(lengths) and (lengths < 3).any():
        raise MeshprepError(f"face {int(np.argmax(lengths < 3))} has fewer than 3 corners")
    if (lengths == 3).all():
        return np.asarray(corners, dtype=np.int64).reshape(-1, 3), 0
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    tri_counts = lengths - 2
    owner = np.repeat(np.arange(len(lengths)), tri_counts)
    within = np.arange(int(tri_counts.sum())) - np.repeat(np.cumsum(tri_counts) - tri_counts,
                                                           tri_counts)
    base = starts[owner]
    faces = np.stack([corners[base], corners[base + within + 1], corners[base + within + 2]], axis=1)
    return faces.astype(np.int64), int((lengths > 3).sum())


def run_starts(mask: np.ndarray) -> np.ndarray:
    """(n,) bool: True where a run of True in ``mask`` begins."""
    begins = np.empty_like(mask)
    begins[:1] = mask[:1]
    np.greater(mask[1:], mask[:-1], out=begins[1:])  # True after False (no temporaries)
    return begins


def per_segment(mask: np.ndarray, segment_starts: np.ndarray) -> np.ndarray:
    """How many True of ``mask`` lie in each segment ``[segment_starts[i], segment_starts[i+1])``
    (the last to the end); like ``np.add.reduceat``, but faster on sparse masks."""
    marks = np.flatnonzero(mask)
    return np.diff(np.searchsorted(marks, segment_starts), append=len(marks))


def float_lines(prefix: str, rows: np.ndarray) -> bytes:
    """``prefix`` then the row's numbers, a line per row of the (N, k) float array; each
    number is its shortest round-trip decimal (``repr``'s, so it reads back bit-exactly).

    orjson formats floats this way (Ryu-style) about ten times faster than ``repr``; it
    cannot write NaN or infinity, which fall back to ``repr``.
    """
    rows = np.ascontiguousarray(rows, dtype=np.float64)
    if not rows.size:
        return b""
    if not np.isfinite(rows).all():
        line = prefix + " ".join(["%r"] * rows.shape[1]) + "\n"
        return ((line * len(rows)) % tuple(rows.ravel().tolist())).encode()
    import orjson  # only where text numbers are written

    text = orjson.dumps(rows, option=orjson.OPT_SERIALIZE_NUMPY)
    head = prefix.encode()
    # (one join, not concatenations: each + would copy the whole text once more)
    body = text.replace(b"],[", b"\n" + head).replace(b",", b" ")
    return b"".join([head, memoryview(body)[2:-2], b"\n"])


def int_lines(layout: str, rows: np.ndarray) -> bytes:
    """A line per row of the (N, k) int array: ``layout`` with ``{}`` for each of the k
    numbers (e.g. ``"f {}/{}/{} {}/{}/{} {}/{}/{}"``).

    orjson writes the numbers (``[[1,2,3],[4,5,6]]``); numpy then puts each separator of
    ``layout`` in place of its comma (a stand-in byte for longer ones) and bytes.replace
    spells out the rest, all at C speed.
    """
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    if not rows.size:
        return b""
    import orjson  # only where text numbers are written

    prefix, *separators, suffix = [piece.encode() for piece in layout.split("{}")]
    if len(separators) != rows.shape[1] - 1:
        raise ValueError(f"int_lines: layout {layout!r} does not have {rows.shape[1]} numbers")
    stand_ins = {sep: bytes([1 + i]) for i, sep in enumerate(sorted(set(separators))) if len(sep) != 1}
    # The line ends go in at once where the commas left are then the separators' (one
    # pass over the text fewer); the brackets around the rows are cut off only by the last
    # join (a slice would copy, and so would each +).
    at_once = b"," not in prefix + suffix
    text = orjson.dumps(rows, option=orjson.OPT_SERIALIZE_NUMPY).replace(
        b"],[", suffix + b"\n" + prefix if at_once else b"\n")
    if separators:
        chars = np.frombuffer(text, dtype=np.uint8).copy()
        pattern = np.frombuffer(b"".join(stand_ins.get(sep, sep) for sep in separators), np.uint8)
        chars[chars == ord(",")] = np.tile(pattern, len(rows))
        text = chars.tobytes()
    for sep, stand_in in stand_ins.items():
        text = text.replace(stand_in, sep)
    if not at_once:
        text = text.replace(b"\n", suffix + b"\n" + prefix)
    return b"".join([prefix, memoryview(text)[2:-2], suffix, b"\n"])


def flipped_uv(attributes: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``attributes`` with every texture coordinate set (``uv``, ``uv1`` …) turned between
    glTF's convention (v down from the image's top) and OBJ's and PLY's (v up from its
    bottom): ``v -> 1 - v``; the same turn either way."""
    return {key: np.c_[values[:, 0], 1.0 - values[:, 1], values[:, 2:]]
            if key == "uv" or (key.startswith("uv") and key[2:].isdigit()) else values
            for key, values in attributes.items()}


def single_mesh(scene: Scene) -> Mesh:
    """The scene as one mesh, for formats that hold one (faces grouped by source mesh)."""
    if len(scene.meshes) == 1:
        return scene.meshes[0]
    return concatenate(scene.meshes)


def concatenate(meshes: Sequence[Mesh]) -> Mesh:
    """One mesh holding all of ``meshes`` for a one-mesh format: each source mesh becomes a
    face group named after it; attributes are kept where every mesh has them."""
    joined, width = join(meshes)
    if joined is meshes[0]:  # join hands a single mesh back as it is; don't edit the caller's
        joined = joined.copy()
    common = set.intersection(*(set(m.attributes) for m in meshes))
    joined.attributes = {k: v for k, v in joined.attributes.items() if k in common}
    joined.face_groups = joined.face_groups // width
    joined.group_names = [m.name or f"mesh{i}" for i, m in enumerate(meshes)]
    # one tag covers the whole file (pipeline.tag_scene); meshes tagged apart have none
    joined.tags = meshes[0].tags if all(m.tags == meshes[0].tags for m in meshes) else None
    return joined


def relocated(reference: str, source_dir: Path, target_dir: Path) -> str:
    """A relative file reference (texture, material library) that resolves from
    ``source_dir``, rewritten to resolve to the same file from ``target_dir``, so that it
    stays found when the output is written elsewhere; other references are kept."""
    original = source_dir / reference
    if Path(reference).is_absolute() or not original.is_file():
        return reference
    return Path(os.path.relpath(original.resolve(), target_dir.resolve())).as_posix()
