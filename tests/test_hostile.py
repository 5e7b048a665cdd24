"""Hostile and unlucky input (issue 19): files the input reads are never written over,
nothing outside the input's folder tree is read, every number from a file is checked
against the bytes that exist, and every failure is one line naming the file."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner
from hostile_files import TRI_BLOB, glb_bytes, tri_document, write_gltf
from meshprep_cli.commands import main

from meshprep import io
from meshprep.io import common


def cli(*args: str) -> tuple[int, str]:
    """``meshprep ARGS`` in this process: (exit status, stderr)."""
    common._INPUTS.clear()  # a fresh process's state: no file loaded yet
    result = CliRunner().invoke(main, list(args))
    return result.exit_code, result.stderr


def one_line_naming(err: str, name: str) -> bool:
    lines = err.strip().splitlines()
    return len(lines) == 1 and lines[0].startswith("meshprep: error: ") and name in lines[0]


# --- files the input reads are inputs ------------------------------------------------------

@pytest.mark.parametrize(("buffer", "command"), [
    ("o.obj.meshprep.json", ["refine", "{in}", "{dir}/o.obj", "--theta", "0.5", "--force"]),
    ("o.glb.glsl", ["refine", "{in}", "{dir}/o.glb", "--theta", "0.5", "--shader", "glsl",
                    "--force"]),
    ("o.bin", ["refine", "{in}", "{dir}/o.gltf", "--theta", "0.5", "--force"]),
    ("plot.png", ["inspect", "{in}", "--theta", "0.5", "--plot", "{dir}/plot.png", "--force"]),
    ("r.html", ["report", "{in}", "{dir}/r.html", "--theta", "0.5", "--force"]),
])
def test_a_file_the_input_reads_is_never_overwritten(tmp_path: Path, buffer: str,
                                                     command: list[str]) -> None:
    source = write_gltf(tmp_path, "in.gltf", buffer=buffer)
    args = [a.format(**{"in": source, "dir": tmp_path}) for a in command]
    code, err = cli(*args)
    assert code == 1 and one_line_naming(err, buffer), err
    assert (tmp_path / buffer).read_bytes() == TRI_BLOB
    assert io.load(source).meshes[0].face_count == 1


def test_batch_never_overwrites_a_buffer_of_its_input(tmp_path: Path) -> None:
    (tmp_path / "in").mkdir()
    write_gltf(tmp_path / "in", "m.gltf", buffer="out/m.gltf.glsl")
    code, err = cli("batch", str(tmp_path / "in"), "--out", str(tmp_path / "in" / "out"),
                    "--theta", "0.5", "--shader", "glsl", "--force", "--workers", "1")
    assert (tmp_path / "in" / "out" / "m.gltf.glsl").read_bytes() == TRI_BLOB
    assert code == 1 and "m.gltf.glsl" in err


def test_the_sidecar_the_input_reads_is_an_input(tmp_path: Path) -> None:
    source = tmp_path / "a.obj"
    source.write_bytes(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    (tmp_path / "a.obj.meshprep.json").write_text("{}")
    common._INPUTS.clear()
    io.load(source)
    assert common.is_input(tmp_path / "a.obj.meshprep.json")


# --- nothing outside the input's folder tree ------------------------------------------------

@pytest.mark.parametrize("where", ["../secret.bin", "{abs}", "sub/../../secret.bin"])
def test_a_buffer_outside_the_input_folder_is_refused(tmp_path: Path, where: str) -> None:
    (tmp_path / "secret.bin").write_bytes(TRI_BLOB)
    (tmp_path / "in" / "sub").mkdir(parents=True)
    uri = where.format(abs=tmp_path / "secret.bin")
    (tmp_path / "in" / "m.gltf").write_text(json.dumps(tri_document(uri)))
    code, err = cli("inspect", str(tmp_path / "in" / "m.gltf"), "--theta", "0.5")
    assert code == 1 and one_line_naming(err, "outside the input's folder"), err
    code, err = cli("--allow-outside-uris", "inspect", str(tmp_path / "in" / "m.gltf"),
                    "--theta", "0.5")
    assert code == 0, err


def test_an_image_outside_the_input_folder_is_never_embedded(tmp_path: Path) -> None:
    (tmp_path / "in").mkdir()
    secret = tmp_path / "passwd"
    secret.write_bytes(b"root:x:0:0:root:/root:/bin/sh\n")
    document = tri_document("m.bin")
    document["images"] = [{"uri": "../passwd"}]
    source = write_gltf(tmp_path / "in", "m.gltf", document, buffer="m.bin")
    code, err = cli("refine", str(source), str(tmp_path / "o.glb"), "--theta", "0.5")
    assert code == 1 and one_line_naming(err, "../passwd"), err
    assert not (tmp_path / "o.glb").exists()


def test_a_link_inside_the_tree_to_a_file_outside_is_refused(tmp_path: Path) -> None:
    (tmp_path / "in").mkdir()
    (tmp_path / "secret.bin").write_bytes(TRI_BLOB)
    (tmp_path / "in" / "m.bin").symlink_to(tmp_path / "secret.bin")
    (tmp_path / "in" / "m.gltf").write_text(json.dumps(tri_document("m.bin")))
    code, err = cli("inspect", str(tmp_path / "in" / "m.gltf"), "--theta", "0.5")
    assert code == 1 and one_line_naming(err, "outside"), err


def test_only_the_declared_bytes_of_a_buffer_are_read(tmp_path: Path) -> None:
    source = write_gltf(tmp_path, "m.gltf", buffer="m.bin")
    with open(tmp_path / "m.bin", "r+b") as handle:  # 3 GiB, sparse: reading it all is a blow-up
        handle.truncate(3 << 30)
    assert io.load(source).document["buffers"][0] == TRI_BLOB


def test_a_fifo_as_a_buffer_is_refused_not_waited_on(tmp_path: Path) -> None:
    import os

    os.mkfifo(tmp_path / "m.bin")
    (tmp_path / "m.gltf").write_text(json.dumps(tri_document("m.bin")))
    code, err = cli("inspect", str(tmp_path / "m.gltf"), "--theta", "0.5")
    assert code == 1 and one_line_naming(err, "m.bin"), err


def test_glb_fixture_reads(tmp_path: Path) -> None:
    (tmp_path / "t.glb").write_bytes(glb_bytes(tri_document(None)))
    assert io.load(tmp_path / "t.glb").meshes[0].face_count == 1
