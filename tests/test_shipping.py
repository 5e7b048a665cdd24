"""The shipping chain with the real tools: glTF-Transform and gltfpack after meshprep.

Each step of the issue's table runs on spot refined to Θ = 7/8. ``meshprep check`` must
report every tag the step made false (the truth is measured independently: the step's
output decompressed by ``gltf-transform copy``, read by :mod:`gltf_reference`), and
``meshprep refine`` of the step's output must give a file whose tag is true again, and
that keeps the step's compression and quantization.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest
from click.testing import CliRunner
from gltf_reference import Gltf
from meshprep_cli.commands import main
from test_corpus import gltf_meshes, pose_cos_phi
from test_export import error_codes, validate_gltf

from meshprep.pipeline import RefineSettings, refine_file

BIN = Path(__file__).parent / "js" / "node_modules" / ".bin"
THETA = 0.875

#: step name -> the command after ``tool IN OUT`` (glTF-Transform) or ``-i IN -o OUT``.
GLTF_TRANSFORM = {
    "optimize": ["optimize"],
    "optimize-quantize": ["optimize", "--compress", "quantize"],
    "quantize": ["quantize"],
    "meshopt": ["meshopt"],
    "draco": ["draco"],
    "simplify": ["simplify", "--ratio", "0.5", "--error", "0.001"],
    "weld": ["weld"],
}
GLTFPACK = {"gltfpack": [], "gltfpack-c": ["-c"], "gltfpack-cc": ["-cc"],
            "gltfpack-kn-ke": ["-kn", "-ke"], "gltfpack-si": ["-si", "0.5"]}
STEPS = [*GLTF_TRANSFORM, *GLTFPACK]


def tool(name: str) -> str:
    path = BIN / name
    assert path.exists(), f"{path} is missing: run `npm ci --prefix tests/js` (.ci/run does)"
    return str(path)


def shipped(step: str, source: Path, out: Path) -> Path:
    if step in GLTF_TRANSFORM:
        command = [tool("gltf-transform"), GLTF_TRANSFORM[step][0], str(source), str(out),
                   *GLTF_TRANSFORM[step][1:]]
    else:
        command = [tool("gltfpack"), "-i", str(source), "-o", str(out), *GLTFPACK[step]]
    subprocess.run(command, check=True, capture_output=True, timeout=300)
    return out


def truth(path: Path, work: Path) -> tuple[dict | None, float]:
    """The tag of ``path``'s mesh and its min cos φ in every pose the tag names, read
    independently of meshprep from the file decompressed by glTF-Transform."""
    plain = work / f"{path.stem}.plain.glb"
    subprocess.run([tool("gltf-transform"), "copy", str(path), str(plain)], check=True,
                   capture_output=True, timeout=300)
    (mesh,) = gltf_meshes(Gltf(plain))
    tag = mesh["tag"]
    mesh["tag"] = tag or {}  # untagged: mesh space and the rest poses
    return tag, min(low for _, low in pose_cos_phi(mesh))


def extensions(path: Path) -> set[str]:
    return set(Gltf(path).json.get("extensionsUsed", []))


@pytest.fixture(scope="module")
def chain(shared_meshes, tmp_path_factory) -> dict[str, Path]:
    work = tmp_path_factory.mktemp("chain")
    source = work / "spot.glb"
    refine_file(shared_meshes / "spot.obj", source, RefineSettings(theta=THETA))
    return {"source": source, "work": work,
            **{step: shipped(step, source, work / f"{step}.glb") for step in STEPS}}


def run(*args):
    return CliRunner().invoke(main, list(map(str, args)))


@pytest.mark.parametrize("step", STEPS)
def test_check_reports_the_tag_each_step_breaks(chain, step):
    tag, low = truth(chain[step], chain["work"])
    result = run("check", chain[step], "--json")
    (entry,) = json.loads(result.output)["files"][0]["meshes"]
    if tag is None:  # gltfpack drops extras: the tag is lost
        assert step.startswith("gltfpack") and entry["status"] == "untagged"
        assert result.exit_code == 0
        assert run("check", chain[step], "--require-tag").exit_code == 1
        return
    assert entry["measured"] <= low + 1e-12  # check sees at least what a float64 reader does
    if low < tag["theta"]:
        assert entry["status"] == "false" and result.exit_code == 1, step
        text = run("check", chain[step]).output
        assert f"mesh {entry['mesh']!r}: tag Θ = " in text and "triangles below" in text
    elif low >= tag["theta"] + 1e-5:
        assert entry["status"] == "true" and result.exit_code == 0, step


def test_the_issues_false_tags_are_false(chain):
    """The issue's table: every step but weld makes the 7/8 tag false or loses it."""
    verdicts = {}
    for step in STEPS:
        (entry,) = json.loads(run("check", chain[step], "--json").output)["files"][0]["meshes"]
        verdicts[step] = entry["status"]
    assert verdicts == {**{s: "false" for s in GLTF_TRANSFORM if s != "weld"}, "weld": "true",
                        **{s: "untagged" for s in GLTFPACK}}


@pytest.mark.parametrize("step", STEPS)
def test_refine_after_the_step_makes_the_tag_true_again(chain, step):
    out = chain["work"] / f"{step}.refined.glb"
    result = run("refine", chain[step], out, "--theta", THETA)
    assert result.exit_code == 0, result.output
    assert run("check", out, "--require-tag").exit_code == 0
    tag, low = truth(out, chain["work"])
    assert low >= tag["theta"] >= THETA - 2.0**-19
    kept = {"KHR_mesh_quantization", "EXT_meshopt_compression", "KHR_draco_mesh_compression"}
    assert extensions(out) & kept == extensions(chain[step]) & kept  # the step's compression


def test_the_tools_are_the_pinned_ones():
    """The versions the table in docs/shipping.md was measured with."""
    pinned = json.loads((BIN.parents[1] / "package.json").read_text())["dependencies"]
    for name in ("@gltf-transform/cli", "gltfpack"):
        installed = json.loads((BIN.parent / name / "package.json").read_text())["version"]
        assert installed == pinned[name]
    assert shutil.which("node")


def test_a_gltfpack_output_refined_is_tagged_true_for_a_float32_reader(shared_meshes, tmp_path):
    """The issue's item 8 on a real file: gltfpack's int8 normals of block-coin, refined to
    7/8. The former Θ (float64 and float32 scaled to unit in float64, less 4·2⁻⁵³) is above
    what int8 → float32 → normalize in float32 gives; the tag now is not."""
    import numpy as np

    from meshprep import io
    from meshprep.analysis import face_cos_phi
    from meshprep.normals import as_float32, unit_length

    packed = tmp_path / "coin.glb"
    subprocess.run([tool("gltfpack"), "-i", str(shared_meshes / "block-coin.glb"), "-o",
                    str(packed)], check=True, capture_output=True, timeout=300)
    out = tmp_path / "coin.refined.glb"
    refine_file(packed, out, RefineSettings(theta=THETA))
    stored = Gltf(out)
    (primitive,) = stored.json["meshes"][0]["primitives"]
    normal = stored.json["accessors"][primitive["attributes"]["NORMAL"]]
    assert normal["componentType"] == 5120  # int8, kept
    ints = stored.accessor(primitive["attributes"]["NORMAL"], decode=False)
    faces = stored.triangles(primitive)
    values = np.maximum(ints.astype(np.float32) / np.float32(127), np.float32(-1))
    length = np.sqrt((values[:, 0] * values[:, 0] + values[:, 1] * values[:, 1])
                     + values[:, 2] * values[:, 2])
    reader = float(face_cos_phi((values / length[:, None]).astype(np.float64), faces)[0].min())
    decoded = np.maximum(ints / 127.0, -1.0)
    former = min(float(face_cos_phi(unit_length(n), faces)[0].min())
                 for n in (decoded, as_float32(decoded))) - 4 * 2.0**-53
    tag = io.load(out).meshes[0].tags["theta"]
    assert former > reader >= tag >= THETA


def test_a_draco_input_written_uncompressed_has_the_bounds_of_its_decoded_data(shared_meshes, tmp_path):
    """glTF-Transform's Draco keeps POSITION's bounds from before its quantization; Draco
    holds no morph targets, so refining AnimatedMorphSphere writes that primitive
    uncompressed, and its accessors must bound what they now hold (the validator's
    ACCESSOR_MAX_MISMATCH otherwise): valid wherever the input was."""
    source = shared_meshes / "gltf-samples/AnimatedMorphSphere/glTF-Binary/AnimatedMorphSphere.glb"
    compressed = shipped("draco", source, tmp_path / "draco.glb")
    out = tmp_path / "refined.glb"
    result = run("refine", compressed, out, "--theta", "0.99")
    assert result.exit_code == 0, result.output
    before, after = map(error_codes, validate_gltf(compressed, out))
    assert after <= before, (before, after)
