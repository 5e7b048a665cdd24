"""The glTF JSON decoder (:mod:`meshprep.io.gltf_json`) gives the document pygltflib's own
decoding gives, field by field and type by type: on every sample file, on JSON of odd
types, and on the fuzz suite's JSON mutants of the glTF seeds."""

from __future__ import annotations

import dataclasses
import json
import random
import warnings

import pygltflib
import pytest
from fuzz import mutate

from meshprep.io import gltf_json
from meshprep.io.gltf_checks import check_glb


def same(a: object, b: object, where: str = "document") -> None:
    """Assert ``a`` and ``b`` equal in value and in the type of every part."""
    assert type(a) is type(b), f"{where}: {type(a).__name__} {a!r}, {type(b).__name__} {b!r}"
    if dataclasses.is_dataclass(a):
        for f in dataclasses.fields(a):
            same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, pygltflib.Attributes):
        same(vars(a), vars(b), f"{where}.attributes")
    elif isinstance(a, dict):
        assert list(a) == list(b), where
        for key in a:
            same(a[key], b[key], f"{where}[{key!r}]")
    elif isinstance(a, list):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            same(x, y, f"{where}[{i}]")
    else:
        assert a == b or (a != a and b != b), f"{where}: {a!r} != {b!r}"


def decoded_alike(text: str) -> None:
    """Both decoders raise the same exception type on ``text``, or give the same document."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            expected = pygltflib.GLTF2.gltf_from_json(text)
    except Exception as error:  # noqa: BLE001 (the type is what is compared)
        with pytest.raises(type(error)):
            gltf_json.document(gltf_json.parse(text))
        return
    same(gltf_json.document(gltf_json.parse(text)), expected)


def test_every_sample_decodes_as_pygltflib_decodes_it(shared_meshes):
    files = sorted(p for p in shared_meshes.rglob("*") if p.suffix.lower() in (".gltf", ".glb"))
    assert len(files) >= 10
    for path in files:
        data = path.read_bytes()
        decoded_alike((check_glb(data)[0] if path.suffix.lower() == ".glb" else data).decode())


def test_odd_json_types_are_converted_as_pygltflib_converts_them():
    """Numbers of the other kind, strings for names, null items, unknown keys, booleans
    where integers go, attributes left empty, extensions shared by value."""
    decoded_alike(json.dumps({
        "asset": {"version": 2, "generator": None}, "scene": "0", "extra key": [1],
        "nodes": [{"translation": [1, 2, 3], "scale": [True, 1, 2.5], "name": 5,
                   "children": [1.0, True], "extensions": {"X": {"a": [1]}}}, {}, None],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "_X": "1"},
                                    "targets": [{"NORMAL": 1}], "mode": 4.0},
                                   {"attributes": {}}, None], "weights": [0, 1]}],
        "accessors": [{"count": "3", "componentType": 5126.0, "type": "VEC3", "max": [1, 2],
                       "sparse": {"count": 1, "indices": {"bufferView": 0}, "values": None}}],
        "materials": [{"pbrMetallicRoughness": {"baseColorFactor": [1, 0, 0, 1]},
                       "emissiveFactor": None, "doubleSided": 1}],
        "animations": [{"channels": [{"sampler": 0, "target": {"path": "scale"}}],
                        "samplers": [{"input": 0, "output": 1}]}],
        "cameras": [{"perspective": {"yfov": 1, "znear": 0}, "type": "perspective"}]}))


@pytest.mark.parametrize("bad", ['{"nodes": [{"scale": [1, "x", 3]}]}', '{"nodes": {"a": 1}}',
                                 '{"nodes": [3]}', '{"meshes": [{"primitives": [{"attributes": [1]}]}]}',
                                 '{"extensions": [1]}', '{"asset": 1}', '{"scenes": [{"nodes": 1}]}'])
def test_what_pygltflib_cannot_decode_fails_alike(bad: str):
    decoded_alike(bad)


def test_the_fuzz_suites_json_mutants_decode_alike():
    rng = random.Random(19)
    seeds = [s for s in mutate.SEEDS if s.endswith((".gltf", ".glb"))]
    for _ in range(300):
        seed = rng.choice(seeds)
        document = mutate.read_json(mutate.seed_path(seed))
        path, _ = rng.choice(list(mutate._fields(document, [])))
        if not path:
            continue
        parent = document
        for key in path[:-1]:
            parent = parent[key]
        if rng.random() < 0.25:
            del parent[path[-1]]
        else:
            parent[path[-1]] = mutate._value_for(rng, path, parent[path[-1]], document)
        decoded_alike(json.dumps(document))


@pytest.mark.parametrize("text", ['[18446744073709551615, 18446744073709551616]',
                                  '{"a": -9223372036854775809, "b": 100000000000000000000}',
                                  '[NaN, Infinity, -Infinity, 1e400]', '["\\ud800"]',
                                  '[0.12345678901234567890123, 1.5, -0.0, 3]', '{"a": {"a": 2}}'])
def test_parse_reads_json_as_the_standard_library_does(text: str):
    expected = json.loads(text)
    parsed = gltf_json.parse(text.encode())
    assert repr(parsed) == repr(expected)  # ints stay ints, of any size; NaN and -0.0 kept


@pytest.mark.parametrize("text", [b"\xef\xbb\xbf{}", b"{", b"[1,]", b"\xff{}", b"{'a': 1}"])
def test_parse_refuses_what_the_loader_refused(text: bytes):
    with pytest.raises(ValueError):
        gltf_json.parse(text)
