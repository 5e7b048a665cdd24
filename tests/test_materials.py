"""OBJ materials kept (issue 22): ``.mtl`` → glTF PBR with the images embedded (GLB) or
beside a ``.gltf``; OBJ → OBJ writes its ``.mtl`` and textures beside the output; no
output refers back into the input's folder; texture coordinates turned to glTF's."""

from __future__ import annotations

import json

import numpy as np
import pygltflib
import pytest
from PIL import Image
from test_export import validate_gltf

from meshprep import io

OBJ = ("mtllib look.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0.25 0.1\nvt 1 0\nvt 1 1\nvt 0 1\n"
       "vn 0 0 1\nusemtl painted\nf 1/1/1 2/2/1 3/3/1\nusemtl plain\nf 1/1/1 3/3/1 4/4/1\n")
MTL = ("newmtl painted\nKd 0.8 0.2 0.1\nKs 0.5 0.5 0.5\nNs 98\nd 0.5\nmap_Kd maps/wood grain.png\n"
       "map_Bump -bm 0.5 maps/bump.png\nnewmtl plain\nKd 0.1 0.2 0.3\nTr 0.25\n")


@pytest.fixture
def source(tmp_path):
    folder = tmp_path / "input"
    (folder / "maps").mkdir(parents=True)
    for name, color in (("wood grain.png", (200, 120, 40)), ("bump.png", (128, 128, 255))):
        Image.new("RGB", (4, 4), color).save(folder / "maps" / name)
    (folder / "look.mtl").write_text(MTL)
    (folder / "quad.obj").write_text(OBJ)
    return folder / "quad.obj"


def _png(source, name):
    return (source.parent / "maps" / name).read_bytes()


def test_obj_to_glb_gets_pbr_materials_with_embedded_images(source, tmp_path):
    out = tmp_path / "out" / "quad.glb"
    out.parent.mkdir()
    io.save(io.load(source), out)
    document = pygltflib.GLTF2().load(str(out))
    painted, plain = document.materials
    assert painted.name == "painted" and plain.name == "plain"
    assert painted.pbrMetallicRoughness.baseColorFactor == [0.8, 0.2, 0.1, 0.5]
    assert painted.alphaMode == "BLEND" and painted.pbrMetallicRoughness.metallicFactor == 0
    assert painted.pbrMetallicRoughness.roughnessFactor == pytest.approx((2 / 100) ** 0.25)
    assert plain.pbrMetallicRoughness.baseColorFactor == [0.1, 0.2, 0.3, 0.75]  # d = 1 - Tr
    blob = document.binary_blob()

    def image_bytes(texture_index):
        image = document.images[document.textures[texture_index].source]
        view = document.bufferViews[image.bufferView]
        assert image.uri is None and image.mimeType == "image/png"
        return blob[view.byteOffset:view.byteOffset + view.byteLength]

    assert image_bytes(painted.pbrMetallicRoughness.baseColorTexture.index) == _png(source, "wood grain.png")
    assert image_bytes(painted.normalTexture.index) == _png(source, "bump.png")
    (issues,) = validate_gltf(out)
    assert issues["numErrors"] == 0, issues["messages"]
    # OBJ's v runs up from the image's bottom, glTF's down from its top
    uv = io.load(out).meshes[0].attributes["uv"]
    assert [0.25, 0.9] in np.round(uv, 6).tolist()


def test_gltf_and_obj_outputs_carry_their_textures_beside_them(source, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    io.save(io.load(source), out / "quad.gltf")
    document = json.loads((out / "quad.gltf").read_text())
    uris = [image["uri"] for image in document["images"]]
    assert sorted(uris) == ["bump.png", "wood%20grain.png"]
    assert (out / "wood grain.png").read_bytes() == _png(source, "wood grain.png")
    # and a .gltf written from that .gltf elsewhere takes its images along again
    again = tmp_path / "again"
    again.mkdir()
    io.save(io.load(out / "quad.gltf"), again / "copy.gltf")
    assert "../" not in (again / "copy.gltf").read_text()
    assert (again / "bump.png").read_bytes() == _png(source, "bump.png")
    io.save(io.load(source), out / "quad.obj")
    text = (out / "quad.obj").read_text()
    assert "mtllib quad.mtl" in text and "../" not in text
    mtl = (out / "quad.mtl").read_text()
    assert "map_Kd wood grain.png" in mtl and "map_Bump -bm 0.5 bump.png" in mtl
    assert "Kd 0.8 0.2 0.1" in mtl and "newmtl plain" in mtl
    back = io.load(out / "quad.obj")
    assert back.meshes[0].group_names == ["painted", "plain"]


def test_an_output_beside_the_input_refers_to_its_textures_in_place(source):
    io.save(io.load(source), source.with_name("copy.obj"))
    mtl = source.with_name("copy.mtl").read_text()
    assert "map_Kd maps/wood grain.png" in mtl  # inside the output's folder: not copied
    assert sorted(p.name for p in source.parent.iterdir()) == [
        "copy.mtl", "copy.obj", "look.mtl", "maps", "quad.obj"]
