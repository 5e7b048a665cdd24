"""A structured mutator over real meshes (issue 19).

A mutant is described by a small JSON-able dict, so that a failing case can be kept as a
regression test that does not depend on the random generator: :func:`random_mutation`
draws one, :func:`apply` writes the mutant input from it.

Kinds:

- ``json``: a glTF's JSON field (found by walking the document) set to a value chosen by
  the field's type and role: negative, zero, at the integer limits, of another JSON type,
  an index pointing at its own item, a URI naming a file outside the input's folder;
- ``delete``: a glTF JSON field removed;
- ``flip``: one bit of the file (or of a glTF's first buffer file) flipped;
- ``int32``: four bytes of it overwritten with an integer at a limit;
- ``truncate``: the file cut short;
- ``token``: a number of a text format (OBJ, PLY, OFF, ASCII STL) replaced;
- ``line``: a line of a text format deleted or repeated;
- ``draco``: one count of a Draco stream's header (edgebreaker: encoded vertices, faces,
  attribute data, symbols, split symbols) set to an integer at a limit, the stream
  rewritten at the end of the GLB's buffer.
"""

from __future__ import annotations

import json
import random
import shutil
import struct
from pathlib import Path

SHARED = Path(__file__).resolve().parents[3] / "shared" / "meshes"
SEEDS_DIR = Path(__file__).resolve().parent / "seeds"

#: Seed files (:func:`seed_path`): small ones, so that thousands of mutants run in minutes.
SEEDS = [
    "cube.obj",
    "boxtextured.glb",
    "gltf-samples/BoxInterleaved/glTF-Binary/BoxInterleaved.glb",
    "gltf-samples/MeshPrimitiveModes/glTF/MeshPrimitiveModes.gltf",
    "gltf-samples/SimpleMorph/glTF/SimpleMorph.gltf",
    "gltf-samples/SimpleSkin/glTF/SimpleSkin.gltf",
    "gltf-samples/SimpleSparseAccessor/glTF/SimpleSparseAccessor.gltf",
    "gltf-samples/SimpleInstancing/glTF-Binary/SimpleInstancing.glb",
    "gltf-samples/RiggedSimple/glTF-Binary/RiggedSimple.glb",
    "seeds/tetra.obj",
    "seeds/tetra.off",
    "seeds/tetra_ascii.ply",
    "seeds/tetra_binary.ply",
    "seeds/tetra_ascii.stl",
    "seeds/tetra_binary.stl",
    "compressed/rigged_draco.glb",
    "compressed/rigged_gltfpack_cc.glb",
]

#: Integers at the limits a reader might overflow or wrap at.
LIMITS = [-1, 0, 1, 2, 3, 4, 7, 255, 256, 65535, 65536, 2**31 - 1, 2**31, -2**31, 2**32 - 1,
          2**32, 2**53, 2**63 - 1, 2**63, -2**63, 2**64, 10**30]
#: Values of another JSON type.
ODD = [True, False, None, "0", "", [], {}, [0], {"a": 1}, 1.5, -0.0, 1e308, float("nan"),
       float("inf")]
#: URIs outside the input's folder (``outside/`` beside the mutant's ``in/`` holds a canary).
OUTSIDE = ["../outside/canary.bin", "../../../../../../etc/passwd", "/etc/passwd",
           "sub/../../outside/canary.bin", "%2e%2e/outside/canary.bin", "data:,", "data:x;base64,@@",
           "http://example.invalid/x.bin"]
#: Text-format number replacements.
TOKENS = ["-1", "0", "-2", "4294967296", "4000000000", "2147483648", "-2147483649", "1e309",
          "1e300", "1e39",  # finite, beyond float32: what glTF, STL and shaders hold
          "nan", "inf", "-inf", "1e-320", "99999999999999999999", "3.5", "0x10", "", "a"]
TEXT_SUFFIXES = {".obj", ".off", ".ply", ".stl"}


def seed_path(seed: str) -> Path:
    """A seed's file: ``seeds/…`` the suite's own, ``compressed/…`` the codec fixtures
    (tests/data/compressed), else a shared mesh."""
    if seed.startswith("seeds/"):
        return SEEDS_DIR / seed.removeprefix("seeds/")
    if seed.startswith("compressed/"):
        return SEEDS_DIR.parents[1] / "data" / seed
    return SHARED / seed


def is_text(path: Path) -> bool:
    data = path.read_bytes()[:512]
    return path.suffix.lower() in TEXT_SUFFIXES and (
        b"format ascii" in data or path.suffix.lower() in (".obj", ".off")
        or (path.suffix.lower() == ".stl" and data.startswith(b"solid") and b"facet" in data))


def random_mutation(rng: random.Random) -> dict:
    """One mutant's description, drawn from ``rng``."""
    seed = rng.choice(SEEDS)
    path = seed_path(seed)
    suffix = path.suffix.lower()
    kinds = ["flip", "int32", "truncate"]
    if suffix in (".gltf", ".glb"):
        kinds += ["json"] * 6 + ["delete"] * 2
    if "draco" in seed:
        kinds += ["draco"] * 4
    elif is_text(path):
        kinds += ["token"] * 5 + ["line"] * 2
    kind = rng.choice(kinds)
    mutation: dict = {"seed": seed, "kind": kind}
    if kind in ("json", "delete"):
        document = read_json(path)
        fields = list(_fields(document, []))
        field_path, value = rng.choice(fields)
        mutation["path"] = field_path
        if kind == "json":
            mutation["value"] = _value_for(rng, field_path, value, document)
    elif kind == "draco":
        mutation.update(field=rng.randrange(len(DRACO_FIELDS)),
                        value=rng.choice([v for v in LIMITS if 0 <= v < 2**35] + [2**28]))
    elif kind in ("flip", "int32", "truncate"):
        target = _binary_target(path, rng)
        size = len(target[1])
        mutation["target"] = target[0]
        if kind == "flip":
            mutation.update(offset=rng.randrange(size), bit=rng.randrange(8))
        elif kind == "int32":
            mutation.update(offset=rng.randrange(max(1, size - 3)), value=rng.choice(LIMITS))
        else:
            mutation["size"] = rng.randrange(size)
    else:
        lines = path.read_text().splitlines()
        mutation["line"] = rng.randrange(len(lines))
        if kind == "token":
            words = lines[mutation["line"]].split() or [""]
            mutation["token"] = rng.randrange(len(words))
            mutation["value"] = rng.choice(TOKENS)
        else:
            mutation["op"] = rng.choice(["delete", "repeat"])
    return mutation


def apply(mutation: dict, folder: Path) -> Path:
    """Write the mutant into ``folder/in/`` (with the seed's companion files) and a canary
    into ``folder/outside/``; the mutant's path."""
    source = seed_path(mutation["seed"])
    inside, outside = folder / "in", folder / "outside"
    inside.mkdir(parents=True)
    outside.mkdir()
    (inside / "sub").mkdir()
    (outside / "canary.bin").write_bytes(CANARY)
    if source.suffix.lower() == ".gltf":  # its buffers and images
        for companion in source.parent.iterdir():
            shutil.copyfile(companion, inside / companion.name)
    target = inside / source.name
    shutil.copyfile(source, target)
    kind = mutation["kind"]
    if kind in ("json", "delete"):
        document = read_json(source)
        *parents, last = mutation["path"]
        node = document
        for key in parents:
            node = node[key]
        if kind == "delete":
            del node[last]
        else:
            node[last] = mutation["value"]
        write_json(target, document, source)
    elif kind == "draco":
        _set_draco_count(source, target, mutation["field"], mutation["value"])
    elif kind in ("flip", "int32", "truncate"):
        file = inside / mutation["target"]
        data = bytearray(file.read_bytes())
        if kind == "flip":
            data[mutation["offset"]] ^= 1 << mutation["bit"]
        elif kind == "int32":
            value = mutation["value"] & 0xFFFFFFFF  # the low 32 bits, as a file would hold them
            data[mutation["offset"]:mutation["offset"] + 4] = struct.pack("<I", value)
        else:
            del data[mutation["size"]:]
        file.write_bytes(bytes(data))
    else:
        lines = source.read_text().splitlines(keepends=True)
        line = mutation["line"]
        if kind == "token":
            words = lines[line].split() or [""]
            words[mutation["token"]] = mutation["value"]
            lines[line] = " ".join(words) + "\n"
        elif mutation["op"] == "delete":
            del lines[line]
        else:
            lines.insert(line, lines[line])
        target.write_text("".join(lines))
    return target


#: The header counts of a Draco 2.2 edgebreaker stream after its 12 bytes of header and
#: traversal type, in order (each a varint but the attribute data's byte).
DRACO_FIELDS = ("vertices", "faces", "attribute data", "symbols", "split symbols")


def varint(value: int) -> bytes:
    """``value`` as Draco writes a varint (7 bits a byte, low first)."""
    out = bytearray()
    while True:
        out.append(value & 0x7F | (0x80 if value > 0x7F else 0))
        value >>= 7
        if not value:
            return bytes(out)


def _set_draco_count(source: Path, target: Path, field: int, value: int) -> None:
    """``source`` (a GLB) with header count ``field`` of its first Draco stream set to
    ``value`` (the attribute data's byte to its low 8 bits), the stream appended to the
    buffer and its bufferView moved there."""
    data = source.read_bytes()
    length = struct.unpack_from("<I", data, 12)[0]
    document = json.loads(data[20:20 + length])
    blob = bytearray(data[28 + length:28 + length + struct.unpack_from("<I", data, 20 + length)[0]])
    primitive = document["meshes"][0]["primitives"][0]
    view = document["bufferViews"][primitive["extensions"]["KHR_draco_mesh_compression"]["bufferView"]]
    start = view.get("byteOffset", 0)
    stream = bytes(blob[start:start + view["byteLength"]])
    at, fields = 12, []
    for index in range(len(DRACO_FIELDS)):  # each field's (start, end) in the stream
        end = at + 1
        if index != 2:
            while stream[end - 1] & 0x80:
                end += 1
        fields.append((at, end))
        at = end
    first, end = fields[field]
    encoded = bytes([value & 0xFF]) if field == 2 else varint(value)
    stream = stream[:first] + encoded + stream[end:]
    blob += b"\0" * (-len(blob) % 4)
    view.update(byteOffset=len(blob), byteLength=len(stream))
    blob += stream + b"\0" * (-len(stream) % 4)
    document["buffers"][0]["byteLength"] = len(blob)
    text = json.dumps(document).encode()
    text += b" " * (-len(text) % 4)
    body = struct.pack("<I4s", len(text), b"JSON") + text \
        + struct.pack("<I4s", len(blob), b"BIN\0") + bytes(blob)
    target.write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body)


#: What ``outside/canary.bin`` holds: a file nothing may read.
CANARY = b"MESHPREP-FUZZ-CANARY " * 40


def read_json(path: Path) -> dict:
    data = path.read_bytes()
    if path.suffix.lower() == ".glb":
        length = struct.unpack_from("<I", data, 12)[0]
        data = data[20:20 + length]
    return json.loads(data)


#: ``{DEEP: n}`` in a mutation stands for objects nested ``n`` deep (too deep to encode).
DEEP = "$nested"


def write_json(target: Path, document: object, source: Path) -> None:
    text = json.dumps(document)  # NaN and Infinity as Python writes them
    for depth in (70, 500, 5000):
        text = text.replace(json.dumps({DEEP: depth}), '{"x": ' * depth + "{}" + "}" * depth)
    text = text.encode()
    if source.suffix.lower() != ".glb":
        target.write_bytes(text)
        return
    data = source.read_bytes()
    length = struct.unpack_from("<I", data, 12)[0]
    rest = data[20 + length:]
    text += b" " * (-len(text) % 4)
    body = struct.pack("<I4s", len(text), b"JSON") + text + rest
    target.write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body)


def _fields(node: object, path: list):
    """(path, value) of every field of a JSON tree (containers too)."""
    if isinstance(node, dict):
        items = node.items()
    elif isinstance(node, list):
        items = enumerate(node)
    else:
        return
    for key, value in items:
        if isinstance(value, dict | list) and len(json.dumps(value)) > 20000:
            continue  # a huge data: URI or array: mutate inside it, not its whole
        yield path + [key], value
        yield from _fields(value, path + [key])


def _value_for(rng: random.Random, path: list, value: object, document: dict) -> object:
    """A replacement for ``value`` at ``path``: by its type, its role, or anything odd."""
    key = path[-1]
    choice = rng.random()
    if key == "uri" or (isinstance(value, str) and choice < 0.3):
        return rng.choice(OUTSIDE)
    if isinstance(value, int) and not isinstance(value, bool):
        if choice < 0.2 and len(path) >= 2 and isinstance(path[-2], int):
            return path[-2]  # an index at its own item: a node its own child, ...
        if choice < 0.6:
            return rng.choice(LIMITS)
        if choice < 0.8:
            return value + rng.choice([-1, 1, -value - 1, value])
    if isinstance(value, list) and value and choice < 0.5:
        return value + value if choice < 0.25 else value[: rng.randrange(len(value))]
    if isinstance(value, float) and choice < 0.5:
        return rng.choice([0.0, -value, value * 1e300, float("nan"), 1e-320])
    if choice < 0.1:  # deep nesting, spelled out by write_json
        return {DEEP: rng.choice([70, 500, 5000])}
    return rng.choice(ODD + LIMITS)


def _binary_target(path: Path, rng: random.Random) -> tuple[str, bytes]:
    """The file a byte mutation edits: the input itself, or a .gltf's first buffer file."""
    if path.suffix.lower() == ".gltf" and rng.random() < 0.7:
        buffers = [b.get("uri", "") for b in read_json(path).get("buffers", [])]
        names = [u for u in buffers if u and not u.startswith("data:")]
        if names:
            return names[0], (path.parent / names[0]).read_bytes()
    return path.name, path.read_bytes()
