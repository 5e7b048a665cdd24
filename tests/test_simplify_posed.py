"""``simplify`` in poses tags the Θ asked: its collapse checks read posed normals as a tag
does (float32 and unit forms near Θ, less the float32 normalizations' spread).

Before, simplifying gltfpack's RiggedSimple (51 poses) to Θ = 0.99 printed "Θ = 0.99 holds
(min cos φ ≥ 0.989999)" and tagged 0.9899993: the posed collapses were accepted on the
float64 and float32 values alone."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner
from conftest import SHARED_MESHES
from meshprep_cli.commands import main as cli

import meshprep

INPUTS = [Path(__file__).parent / "data" / "compressed" / "rigged_gltfpack_cc.glb",
          SHARED_MESHES / "gltf-samples" / "RiggedSimple" / "glTF-Binary" / "RiggedSimple.glb"]


@pytest.mark.parametrize("source", INPUTS, ids=lambda path: path.stem)
def test_a_skinned_mesh_simplified_in_every_pose_is_tagged_the_theta_asked(tmp_path, source):
    out = tmp_path / "out.glb"
    result = CliRunner().invoke(cli, ["simplify", str(source), str(out), "--theta", "0.99",
                                      "--max-distance", "1%"])
    assert result.exit_code == 0, result.output
    (mesh,) = meshprep.load(out).meshes
    assert mesh.tags["poses"]["count"] > 1 and mesh.tags["theta"] >= 0.99
    assert meshprep.check(out)["ok"]
