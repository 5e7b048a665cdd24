"""Compressed glTF read as its clients decode it (tests/data/compressed/README.md).

Each fixture was compressed by glTF-Transform or gltfpack; its ``.copy.glb`` twin is the
same file decoded by glTF-Transform (meshoptimizer's WebAssembly decoder, Google's Draco)
and written plain. meshprep's decoding must give the twin's data bit for bit.
"""

from __future__ import annotations

import json
import shutil
import struct
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from fuzz.mutate import varint
from gltf_reference import Gltf
from hypothesis import given, settings
from hypothesis import strategies as st
from meshprep_cli.commands import main as cli
from test_export import error_codes, validate_gltf

from meshprep import io
from meshprep.errors import MeshprepError
from meshprep.io import gltf, gltf_codecs

DATA = Path(__file__).parent / "data" / "compressed"
COMPRESSED = ["spot_meshopt", "spot_draco", "spot_gltfpack_cc", "spot_gltfpack_cf",
              "rigged_gltfpack_cc", "rigged_draco"]


def _stored(scene, index: int) -> np.ndarray:
    """Accessor ``index`` of a loaded scene as stored (component type, unscaled)."""
    state = scene.document
    return gltf._stored_values(Path(""), state["gltf"], state["buffers"], index)


def _accessor_pairs(scene, twin) -> list[tuple[int, int]]:
    """(accessor in ``scene``, the same one in ``twin``): every primitive attribute,
    index, skin and animation accessor, matched by where the documents use them."""
    a, b = scene.document["gltf"], twin.document["gltf"]
    pairs = []
    for ma, mb in zip(a.meshes, b.meshes):
        for pa, pb in zip(ma.primitives, mb.primitives):
            for key, index in vars(pa.attributes).items():
                if index is not None:
                    pairs.append((index, getattr(pb.attributes, key)))
            pairs.append((pa.indices, pb.indices))
    for sa, sb in zip(a.skins, b.skins):
        pairs.append((sa.inverseBindMatrices, sb.inverseBindMatrices))
    for aa, ab in zip(a.animations, b.animations):
        for ca, cb in zip(aa.samplers, ab.samplers):
            pairs += [(ca.input, cb.input), (ca.output, cb.output)]
    return pairs


@pytest.mark.parametrize("name", COMPRESSED)
def test_decoded_data_is_what_gltf_transform_decodes(name):
    scene, twin = io.load(DATA / f"{name}.glb"), io.load(DATA / f"{name}.copy.glb")
    pairs = _accessor_pairs(scene, twin)
    assert len(pairs) >= 3
    for mine, theirs in pairs:
        a, b = _stored(scene, mine), _stored(twin, theirs)
        if scene.document["gltf"].meshes[0].primitives[0].indices == mine and "draco" in name:
            continue  # indices: compared below through the faces (Draco's order is its own)
        assert a.dtype == b.dtype and np.array_equal(a, b), (name, mine)
    for m, t in zip(scene.meshes, twin.meshes):
        assert np.array_equal(m.positions[m.faces], t.positions[t.faces])
        assert np.array_equal(m.normals[m.faces], t.normals[t.faces])


def test_decoded_files_say_nothing_of_compression():
    scene = io.load(DATA / "spot_meshopt.glb")
    document = scene.document["json"]
    assert "EXT_meshopt_compression" not in document.get("extensionsUsed", [])
    assert not any("extensions" in view for view in document["bufferViews"])
    normal_view = scene.document["gltf"].accessors[
        scene.document["gltf"].meshes[0].primitives[0].attributes.NORMAL].bufferView
    assert scene.document["codecs"] == {"meshopt": "EXT_meshopt_compression", "draco": False,
                                        "filters": {normal_view: ("OCTAHEDRAL", 8)}}
    assert io.load(DATA / "spot.glb").document["codecs"] is None


def test_octahedral_filter_is_the_clients_decoder():
    """A unit vector's octahedral code decodes to it within the integer grid, and the
    decoding is the WebAssembly decoder's (the fixtures above compare it bit for bit)."""
    rng = np.random.default_rng(5)
    v = rng.normal(size=(2000, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    for dtype, bits in ((np.int8, 8), (np.int16, 16)):
        limit = (1 << (bits - 1)) - 1
        p = v[:, :2] / np.abs(v).sum(axis=1, keepdims=True)
        under = v[:, 2] < 0
        p[under] = (1 - np.abs(p[under][:, ::-1])) * np.where(p[under] >= 0, 1, -1)
        code = np.zeros((len(v), 4), dtype)
        code[:, :2] = np.rint(p * limit)
        code[:, 2] = limit
        decoded = gltf_codecs.octahedral(code)[:, :3] / limit
        assert np.abs(decoded - v).max() < 4.0 / limit
        assert np.array_equal(gltf_codecs.octahedral(code)[:, 3], code[:, 3])


def test_indices_mode_decodes(tmp_path):
    """The INDICES mode (an index sequence), made with meshoptimizer's own encoder from
    the TRIANGLES fixture: the same faces come back."""
    import meshopt
    source = Gltf(DATA / "spot_meshopt.copy.glb")
    faces = source.accessor(source.json["meshes"][0]["primitives"][0]["indices"]).reshape(-1)
    encoded = meshopt.encode_gltf_buffer(faces.astype(np.uint32), "INDICES")
    path = _rewritten(DATA / "spot_meshopt.glb", tmp_path / "indices.glb",
                      lambda d, blob: _replace_triangles(d, blob, encoded, len(faces)))
    scene, twin = io.load(path), io.load(DATA / "spot_meshopt.copy.glb")
    assert np.array_equal(scene.meshes[0].faces, twin.meshes[0].faces)


def _glb_parts(path: Path) -> tuple[dict, bytes]:
    data = path.read_bytes()
    length = struct.unpack_from("<I", data, 12)[0]
    document = json.loads(data[20:20 + length])
    rest = 20 + length
    blob = data[rest + 8:rest + 8 + struct.unpack_from("<I", data, rest)[0]] if rest < len(data) else b""
    return document, blob


def _rewritten(source: Path, target: Path, edit) -> Path:
    """``source`` GLB with ``edit(document, blob) -> blob`` applied, written to ``target``."""
    document, blob = _glb_parts(source)
    blob = edit(document, bytearray(blob))
    document["buffers"][0]["byteLength"] = len(blob)
    target.write_bytes(gltf._glb_bytes(document, bytes(blob)))
    return target


def _replace_triangles(document: dict, blob: bytearray, encoded: bytes, count: int) -> bytearray:
    for view in document["bufferViews"]:
        spec = view.get("extensions", {}).get("EXT_meshopt_compression")
        if spec and spec["mode"] == "TRIANGLES":
            spec.update({"mode": "INDICES", "byteOffset": len(blob), "byteLength": len(encoded),
                         "byteStride": 4, "count": count})
            view["byteLength"] = 4 * count
    for accessor in document["accessors"]:  # the sequence was encoded as 32-bit indices
        if accessor["componentType"] == 5123 and accessor["type"] == "SCALAR":
            accessor["componentType"] = 5125
    return blob + encoded + b"\0" * ((-len(encoded)) % 4)


def _hide(monkeypatch, module: str) -> None:
    monkeypatch.setitem(sys.modules, module, None)  # import raises ImportError


def test_optional_meshopt_reads_the_fallback_without_the_decoder(monkeypatch, tmp_path):
    """Issue 22: EXT_meshopt_compression not required, the fallback buffer holding the
    plain data: read, from the fallback when meshopt is not installed."""
    _hide(monkeypatch, "meshopt")
    scene, twin = io.load(DATA / "spot_gltfpack_cf.glb"), io.load(DATA / "spot_gltfpack_cf.copy.glb")
    pairs = _accessor_pairs(scene, twin)
    for mine, theirs in pairs[:-1]:
        assert np.array_equal(_stored(scene, mine), _stored(twin, theirs))
    # the fallback keeps the authored corner order; the TRIANGLES codec may rotate a face
    assert np.array_equal(_rotated(scene.meshes[0].faces), _rotated(twin.meshes[0].faces))


def _rotated(faces: np.ndarray) -> np.ndarray:
    """Each face rotated to start at its smallest index (orientation kept)."""
    shift = np.argmin(faces, axis=1)[:, None]
    return np.take_along_axis(faces, (np.arange(3) + shift) % 3, axis=1)


@pytest.mark.parametrize("name, module, extension", [
    ("spot_meshopt", "meshopt", "EXT_meshopt_compression"),
    ("spot_draco", "DracoPy", "KHR_draco_mesh_compression")])
def test_a_missing_decoder_is_one_line_naming_extension_and_extra(monkeypatch, name, module,
                                                                   extension):
    _hide(monkeypatch, module)
    with pytest.raises(MeshprepError) as error:
        io.load(DATA / f"{name}.glb")
    message = str(error.value)
    assert extension in message and "meshprep[compressed]" in message and "\n" not in message


def _corrupt_meshopt(document: dict, blob: bytearray) -> bytearray:
    for view in document["bufferViews"]:
        spec = view.get("extensions", {}).get("EXT_meshopt_compression")
        if spec and spec.get("filter") == "OCTAHEDRAL":
            blob[spec.get("byteOffset", 0)] = 0x55  # not a vertex codec header
    return blob


def _corrupt_draco(document: dict, blob: bytearray) -> bytearray:
    view = document["bufferViews"][document["meshes"][0]["primitives"][0]["extensions"][
        "KHR_draco_mesh_compression"]["bufferView"]]
    start = view.get("byteOffset", 0)
    blob[start + 8:start + view["byteLength"]] = b"\xff" * (view["byteLength"] - 8)
    return blob


@pytest.mark.parametrize("name, corrupt, extension", [
    ("spot_meshopt", _corrupt_meshopt, "EXT_meshopt_compression"),
    ("spot_draco", _corrupt_draco, "KHR_draco_mesh_compression")])
def test_a_corrupt_buffer_is_one_line_exit_1_nothing_written(tmp_path, name, corrupt, extension):
    path = _rewritten(DATA / f"{name}.glb", tmp_path / "bad.glb", corrupt)
    out = tmp_path / "out.glb"
    result = CliRunner().invoke(cli, ["refine", str(path), str(out), "--theta", "0.9"])
    assert result.exit_code == 1
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and "'spot'" in lines[0] and extension in lines[0]
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["bad.glb"]


def _draco_counts_set(faces: int):
    """An edit giving the Draco stream of the first primitive new header counts (version
    2.2 edgebreaker: vertices, faces, attribute data, symbols, split symbols) that
    Draco's own sanity checks accept: ``faces`` triangles, 3/4 as many symbols."""
    def edit(document: dict, blob: bytearray) -> bytearray:
        view = document["bufferViews"][document["meshes"][0]["primitives"][0]["extensions"][
            "KHR_draco_mesh_compression"]["bufferView"]]
        start, length = view.get("byteOffset", 0), view["byteLength"]
        stream = bytes(blob[start:start + length])
        assert stream[:11] == b"DRACO\x02\x02\x01\x01\x00\x00"
        at = 12
        for _ in range(2):  # past the vertex and face varints
            while stream[at] & 0x80:
                at += 1
            at += 1
        patched = stream[:12] + varint(faces) + varint(faces) + stream[at:at + 1] \
            + varint(faces * 3 // 4) + stream[at + 3:]  # (spot's symbol count: 2 bytes)
        view["byteOffset"], view["byteLength"] = len(blob), len(patched)
        return blob + patched + b"\0" * (-len(patched) % 4)
    return edit


def test_a_draco_header_declaring_more_triangles_than_its_accessor_is_refused_undecoded(
        tmp_path, monkeypatch):
    """A 3 KB edgebreaker stream whose header declares 200 M triangles made DracoPy touch
    4.8 GB before failing (9.6 GB for 400 M): the count is read from the header and
    compared with the indices accessor first."""
    import DracoPy

    path = _rewritten(DATA / "spot_draco.glb", tmp_path / "bomb.glb", _draco_counts_set(200_000_000))
    monkeypatch.setattr(DracoPy, "decode", lambda blob: pytest.fail("decoded"))
    out = tmp_path / "out.glb"
    result = CliRunner().invoke(cli, ["refine", str(path), str(out), "--theta", "0.9"])
    lines = result.output.strip().splitlines()
    assert result.exit_code == 1 and len(lines) == 1 and str(path) in lines[0], result.output
    assert "declares 200,000,000 triangles, its indices accessor 2106 indices" in lines[0]
    assert not out.exists()


def test_a_draco_stream_needing_more_memory_than_there_is_is_refused_undecoded(
        tmp_path, monkeypatch):
    import DracoPy

    from meshprep.refine import limits

    path = DATA / "spot_draco.glb"
    monkeypatch.setattr(limits, "available_memory", lambda *args: 10_000)
    monkeypatch.setattr(DracoPy, "decode", lambda blob: pytest.fail("decoded"))
    result = CliRunner().invoke(cli, ["inspect", str(path)])
    lines = result.output.strip().splitlines()
    assert result.exit_code == 1 and len(lines) == 1 and str(path) in lines[0], result.output
    assert "declares 702 triangles, more than the 0.00 GiB" in lines[0]


def test_the_draco_header_count_is_the_decoders_with_and_without_metadata():
    """The header parse agrees with DracoPy on every fixture's streams, and on one given
    nested metadata (attribute and file metadata, sub-elements), which DracoPy decodes."""
    import DracoPy

    streams = []
    for name in ("spot_draco", "rigged_draco"):
        document, blob = _glb_parts(DATA / f"{name}.glb")
        for mesh in document["meshes"]:
            for primitive in mesh["primitives"]:
                view = document["bufferViews"][
                    primitive["extensions"]["KHR_draco_mesh_compression"]["bufferView"]]
                start = view.get("byteOffset", 0)
                streams.append(bytes(blob[start:start + view["byteLength"]]))

    def named(text: bytes) -> bytes:
        return bytes([len(text)]) + text

    def element(entries: list, children: list) -> bytes:
        return bytes([len(entries)]) + b"".join(named(k) + bytes([len(v)]) + v for k, v in entries) \
            + bytes([len(children)]) + b"".join(named(k) + c for k, c in children)

    deep = element([(b"k", b"vv")], [(b"deeper", element([(b"x", b"y")], []))])
    metadata = bytes([1, 0]) + element([(b"name", b"abc")], [(b"sub", deep), (b"sib", element([], []))]) \
        + element([(b"file", b"meta")], [(b"c", element([(b"q", b"r")], []))])
    first = streams[0]
    streams.append(first[:9] + (0x8000).to_bytes(2, "little") + metadata + first[11:])
    for stream in streams:
        assert gltf_codecs._draco_edgebreaker_faces(stream) == len(DracoPy.decode(stream).faces)
    assert gltf_codecs._draco_edgebreaker_faces(first[:13]) is None  # cut short: the decoder's to say


@settings(max_examples=300, deadline=None)
@given(version=st.sampled_from([b"\x01\x02", b"\x01\x03", b"\x02\x00", b"\x02\x01", b"\x02\x02"]),
       flags=st.sampled_from([b"\x00\x00", b"\x00\x80"]), rest=st.binary(max_size=64))
def test_any_bytes_after_a_draco_header_give_a_count_or_none(version, flags, rest):
    """Hostile bytes never make the header parse raise or loop: a count, or None (and the
    decoder then says what is wrong)."""
    found = gltf_codecs._draco_edgebreaker_faces(b"DRACO" + version + b"\x01\x01" + flags + rest)
    assert found is None or (isinstance(found, int) and found >= 0)


def test_a_view_whose_size_disagrees_with_its_count_is_refused(tmp_path):
    def edit(document, blob):
        for view in document["bufferViews"]:
            if "extensions" in view:
                view["byteLength"] += 4
                break
        return blob
    path = _rewritten(DATA / "spot_meshopt.glb", tmp_path / "bad.glb", edit)
    with pytest.raises(MeshprepError, match="EXT_meshopt_compression.*declares"):
        io.load(path)


@pytest.mark.parametrize("name", ["spot_meshopt", "spot_draco", "rigged_gltfpack_cc"])
def test_refining_a_compressed_input_writes_a_valid_file(tmp_path, name):
    source = tmp_path / f"{name}.glb"
    shutil.copy(DATA / f"{name}.glb", source)
    before = source.read_bytes()
    out = tmp_path / "out.glb"
    result = CliRunner().invoke(cli, ["refine", str(source), str(out), "--theta", "0.9"])
    assert result.exit_code == 0, result.output
    assert source.read_bytes() == before
    issues = validate_gltf(out)[0]
    assert not error_codes(issues), issues["messages"][:5]


# --- writing: what ships, true ----------------------------------------------------------


def _refined(tmp_path, name: str, *options: str, theta: str = "0.9") -> Path:
    out = tmp_path / f"{name}-{'-'.join(o.strip('-') for o in options) or 'default'}.glb"
    result = CliRunner().invoke(cli, ["refine", str(DATA / f"{name}.glb"), str(out),
                                      "--theta", theta, *options])
    assert result.exit_code == 0, result.output
    return out


def _normal_view(path: Path) -> tuple[dict, dict]:
    document, _ = _glb_parts(path)
    accessor = document["accessors"][document["meshes"][0]["primitives"][0]["attributes"]["NORMAL"]]
    return accessor, document["bufferViews"][accessor["bufferView"]]


def _stored_min_cos_phi(path: Path) -> float:
    """min cos φ of the file's normals as its reader sees them: decoded (meshprep's
    decoder, compared with the clients' above), dequantized, scaled to unit length."""
    from gltf_reference import min_cos_phi
    scene = io.load(path)
    document = scene.document["gltf"]
    primitive = document.meshes[0].primitives[0]
    normals = gltf.read_accessor(path, document, scene.document["buffers"],
                                 primitive.attributes.NORMAL)
    faces = gltf.read_accessor(path, document, scene.document["buffers"],
                               primitive.indices).reshape(-1, 3)
    return min_cos_phi(normals, faces)


def _native_min_cos_phi(path: Path) -> float:
    """min cos φ of the NORMAL stream decoded by meshoptimizer's native decoder (the
    ``meshopt`` package's, which differs from the clients' WebAssembly one on some
    octahedral normals): a native engine's reader."""
    import meshopt
    from gltf_reference import min_cos_phi
    document, blob = _glb_parts(path)
    accessor, view = _normal_view(path)
    spec = view["extensions"]["EXT_meshopt_compression"]
    data = blob[spec.get("byteOffset", 0):spec.get("byteOffset", 0) + spec["byteLength"]]
    rows = meshopt.decode_gltf_buffer(data, spec["count"], spec["byteStride"], spec["mode"],
                                      spec.get("filter"))
    dtype = np.int8 if accessor["componentType"] == 5120 else np.int16
    normals = np.ascontiguousarray(rows).view(dtype).reshape(spec["count"], -1)[:, :3]
    return min_cos_phi(normals.astype(float), io.load(path).meshes[0].faces)


def test_a_meshopt_input_with_octahedral_8_bit_normals_ships_the_same_encoding(tmp_path):
    out = _refined(tmp_path, "spot_meshopt")
    document, _ = _glb_parts(out)
    assert "EXT_meshopt_compression" in document["extensionsRequired"]
    accessor, view = _normal_view(out)
    extension = view["extensions"]["EXT_meshopt_compression"]
    assert (accessor["componentType"], extension["filter"], extension["byteStride"]) == \
        (5120, "OCTAHEDRAL", 4)
    tags = io.load(out).meshes[0].tags
    assert _stored_min_cos_phi(out) >= tags["theta"] >= 0.9  # true for the stored integers
    assert _native_min_cos_phi(out) >= tags["theta"]  # and for a native decoder's
    assert not error_codes(validate_gltf(out)[0])


@pytest.mark.parametrize("compress", ["none", "meshopt"])
@pytest.mark.parametrize("bits", ["8", "10", "12", "16", "32"])
def test_normal_bits_choose_the_stored_normals_and_the_tag_holds_for_them(tmp_path, compress, bits):
    out = _refined(tmp_path, "spot", "--compress", compress, "--normal-bits", bits)
    accessor, view = _normal_view(out)
    assert accessor["componentType"] == {"8": 5120, "32": 5126}.get(bits, 5122)
    filtered = view.get("extensions", {}).get("EXT_meshopt_compression", {}).get("filter")
    assert filtered == ("OCTAHEDRAL" if compress == "meshopt" and bits != "32" else None)
    tags = io.load(out).meshes[0].tags
    assert _stored_min_cos_phi(out) >= tags["theta"] >= 0.9
    if filtered:
        assert _native_min_cos_phi(out) >= tags["theta"]
    assert not error_codes(validate_gltf(out)[0])


def test_a_draco_input_ships_draco(tmp_path):
    out = _refined(tmp_path, "spot_draco")
    document, _ = _glb_parts(out)
    assert document["extensionsRequired"] == ["KHR_draco_mesh_compression"]
    tags = io.load(out).meshes[0].tags
    assert _stored_min_cos_phi(out) >= tags["theta"] >= 0.9
    assert not error_codes(validate_gltf(out)[0])


def test_compress_none_writes_plain_data(tmp_path):
    out = _refined(tmp_path, "spot_meshopt", "--compress", "none")
    document, _ = _glb_parts(out)
    assert "EXT_meshopt_compression" not in document.get("extensionsUsed", [])
    assert not any("extensions" in view for view in document["bufferViews"])


def test_compression_settings_are_in_the_batch_key():
    from meshprep.batch import settings_key
    from meshprep.pipeline import RefineSettings
    keys = {settings_key(RefineSettings(theta=0.9, compress=c, normal_bits=b), ".glb")
            for c in (None, "none", "meshopt") for b in (None, 8, 32)}
    assert len(keys) == 9


def test_khr_meshopt_compression_decodes_as_its_ext_twin():
    """gltfpack's KHR_meshopt_compression file (``-ce khr``) holds the data of its
    EXT_meshopt_compression file of the same options (checked against glTF-Transform)."""
    scene, twin = io.load(DATA / "spot_gltfpack_khr.glb"), io.load(DATA / "spot_gltfpack_cc.copy.glb")
    assert scene.document["codecs"]["meshopt"] == "KHR_meshopt_compression"
    for mine, theirs in _accessor_pairs(scene, twin):
        assert np.array_equal(_stored(scene, mine), _stored(twin, theirs))


def test_octahedral_tags_hold_for_the_native_decoder_too(shared_meshes, tmp_path):
    """spot at 31/32 with 8-bit octahedral normals: measured on the WebAssembly decoder's
    integers only, the tag (0.96876) was false for meshoptimizer's native decoder
    (0.96755 on some triangle); both readers are modelled."""
    out = tmp_path / "spot.glb"
    result = CliRunner().invoke(cli, ["refine", str(shared_meshes / "spot.obj"), str(out),
                                      "--theta", "0.96875", "--compress", "meshopt",
                                      "--normal-bits", "8"])
    assert result.exit_code == 0, result.output
    tags = io.load(out).meshes[0].tags
    assert min(_native_min_cos_phi(out), _stored_min_cos_phi(out)) >= tags["theta"] >= 0.96875


def test_keeping_meshopt_without_the_encoder_is_refused_before_the_work(monkeypatch, tmp_path):
    """The optional-extension file reads without meshopt; keeping its compression needs
    the encoder: one line naming the extension and the extra, nothing written."""
    _hide(monkeypatch, "meshopt")
    out = tmp_path / "out.glb"
    result = CliRunner().invoke(cli, ["refine", str(DATA / "spot_gltfpack_cf.glb"), str(out),
                                      "--theta", "0.9"])
    assert result.exit_code == 1
    assert "EXT_meshopt_compression" in result.output and "meshprep[compressed]" in result.output
    assert not out.exists()
    result = CliRunner().invoke(cli, ["refine", str(DATA / "spot_gltfpack_cf.glb"), str(out),
                                      "--theta", "0.9", "--compress", "none"])
    assert result.exit_code == 0, result.output
