"""Quantized normals in poses: ``--normal-bits`` (or a quantized input's own encoding) on a
skinned, morphed or node-transformed mesh is written as asked, and its tag holds for what
a reader poses: the dequantized normals, skinned or morphed, then normalized.

Before, any mesh drawn in more than one pose was written with float normals whatever was
asked (the tag measured its poses on float normals only)."""

from __future__ import annotations

import json
import struct
import subprocess
from pathlib import Path

import pytest
from click.testing import CliRunner
from conftest import SHARED_MESHES
from meshprep_cli.commands import main as cli
from test_export import error_codes, validate_gltf
from test_poses import reference_worst

import meshprep

SAMPLES = SHARED_MESHES / "gltf-samples"
POSED = {"RiggedSimple": SAMPLES / "RiggedSimple/glTF-Binary/RiggedSimple.glb",  # skin
         "AnimatedMorphSphere": SAMPLES / "AnimatedMorphSphere/glTF-Binary/AnimatedMorphSphere.glb"}  # morphs
COMPONENT = {8: 5120, 16: 5122}


def _document(path) -> dict:
    data = path.read_bytes()
    return json.loads(data[20:20 + struct.unpack_from("<I", data, 12)[0]])


def _refined(tmp_path, name: str, theta: str, *options: str):
    out = tmp_path / f"{name}.glb"
    result = CliRunner().invoke(cli, ["refine", str(POSED[name]), str(out), "--theta", theta,
                                      *options])
    assert result.exit_code == 0, result.output
    return out


@pytest.mark.parametrize("bits", [8, 16])
@pytest.mark.parametrize("name", sorted(POSED))
def test_posed_meshes_keep_the_normal_bits_asked_and_a_true_tag(tmp_path, name, bits):
    out = _refined(tmp_path, name, "0.9", "--normal-bits", str(bits), "--compress", "none")
    document = _document(out)
    for primitive in document["meshes"][0]["primitives"]:
        accessor = document["accessors"][primitive["attributes"]["NORMAL"]]
        assert (accessor["componentType"], accessor.get("normalized")) == (COMPONENT[bits], True)
    tags = meshprep.load(out).meshes[0].tags
    assert tags["poses"]["count"] > 1 and tags["theta"] >= 0.9
    assert reference_worst(out, tags["poses"]["mode"]) >= tags["theta"]  # the tests' own reader
    assert meshprep.check(out)["ok"]
    assert not error_codes(validate_gltf(out)[0])


def test_octahedral_normals_of_a_skinned_mesh_stay_octahedral_and_true(tmp_path):
    """meshopt's octahedral filter on a skin: both modelled decoders (WebAssembly, native)
    posed; ``check`` decodes the stream and poses it."""
    out = _refined(tmp_path, "RiggedSimple", "0.9", "--normal-bits", "8", "--compress", "meshopt")
    document = _document(out)
    accessor = document["accessors"][document["meshes"][0]["primitives"][0]["attributes"]["NORMAL"]]
    view = document["bufferViews"][accessor["bufferView"]]
    assert view["extensions"]["EXT_meshopt_compression"]["filter"] == "OCTAHEDRAL"
    assert meshprep.check(out)["ok"]
    assert not error_codes(validate_gltf(out)[0])


def test_a_quantized_skinned_input_keeps_its_encoding(tmp_path):
    """A file already written with int16 normals (the input's own encoding is kept) is
    refined again without options: its normals stay int16, the tag true in every pose."""
    first = _refined(tmp_path, "RiggedSimple", "0.9", "--normal-bits", "16", "--compress", "none")
    again = tmp_path / "again.glb"
    result = CliRunner().invoke(cli, ["refine", str(first), str(again), "--theta", "0.95"])
    assert result.exit_code == 0, result.output
    document = _document(again)
    accessor = document["accessors"][document["meshes"][0]["primitives"][0]["attributes"]["NORMAL"]]
    assert accessor["componentType"] == COMPONENT[16]
    tags = meshprep.load(again).meshes[0].tags
    assert tags["theta"] >= 0.95 and reference_worst(again, tags["poses"]["mode"]) >= tags["theta"]
    assert meshprep.check(again)["ok"]


def test_gltfpack_s_skinned_output_refined_keeps_its_octahedral_normals(tmp_path):
    """``gltfpack -cc`` of RiggedSimple (meshopt, 8-bit octahedral normals, a skin): refined
    with no options, its normals stay as gltfpack stored them and the tag holds."""
    source = Path(__file__).parent / "data" / "compressed" / "rigged_gltfpack_cc.glb"
    out = tmp_path / "out.glb"
    result = CliRunner().invoke(cli, ["refine", str(source), str(out), "--theta", "0.95"])
    assert result.exit_code == 0, result.output
    document = _document(out)
    primitive = document["meshes"][0]["primitives"][0]
    view = document["bufferViews"][document["accessors"][primitive["attributes"]["NORMAL"]]["bufferView"]]
    assert view["extensions"]["EXT_meshopt_compression"]["filter"] == "OCTAHEDRAL"
    tags = meshprep.load(out).meshes[0].tags
    assert tags["poses"]["count"] > 1 and tags["theta"] >= 0.95
    assert meshprep.check(out)["ok"]


def test_check_and_the_independent_reader_agree_on_quantized_normals_in_a_pose(tmp_path):
    """The squashed sphere refined to 0.999 with float normals, then quantized to 8 bits by
    glTF-Transform (the tag kept in extras): ``check`` measures the stored integers posed by
    the 5:1 node as the independent reader does (the lowest cos φ over mesh space and the
    pose within the reader models' float32 spread), and finds the tag false."""
    from test_posed_tag import _sphere_glb
    from test_shipping import tool, truth

    from meshprep.export import READER_SPREAD
    from meshprep.pipeline import RefineSettings, refine_file

    source = _sphere_glb(tmp_path / "squashed.glb", {"squashed": 5.0})
    refined = tmp_path / "refined.glb"
    refine_file(source, refined, RefineSettings(theta=0.999))
    quantized = tmp_path / "int8.glb"
    subprocess.run([tool("gltf-transform"), "quantize", str(refined), str(quantized),
                    "--quantize-normal", "8"], check=True, capture_output=True, timeout=300)
    document = _document(quantized)
    normal = document["accessors"][document["meshes"][0]["primitives"][0]["attributes"]["NORMAL"]]
    assert normal["componentType"] == 5120
    tag, low = truth(quantized, tmp_path)
    (checked,) = meshprep.check(quantized)["meshes"]
    assert checked["status"] == "false" and tag["theta"] >= 0.999 > low
    assert low - 2 * READER_SPREAD <= checked["measured"] <= low
