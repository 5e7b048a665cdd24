"""The refiner's limits: faces refused before the work, memory as a container or an
address-space limit has it (issue 19: a 327k-face sphere at Θ = 0.999999)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from test_refine_properties import meshes, modes, thetas

from meshprep.errors import MeshprepError
from meshprep.mesh import Mesh
from meshprep.refine import Knobs, limits, refine, rounds

MIB = 2**20
#: The memory limit of the issue's reproduction.
LIMIT = 700 * MIB


def sphere(subdivisions: int) -> Mesh:
    shape = trimesh.creation.icosphere(subdivisions)
    return Mesh(shape.vertices, shape.faces, shape.vertex_normals)


def no_rounds(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make any round's cutting of edges fail the test."""
    def cut(*_: object) -> None:
        raise AssertionError("a round ran")
    monkeypatch.setattr(rounds, "_cut_edges", cut)


@settings(max_examples=150, deadline=None)
@given(mesh=meshes, theta=thetas, position=st.sampled_from(["flat", "phong", "pn"]),
       triangles=modes, odd_cuts=st.booleans(), retriangulate=st.booleans())
def test_least_faces_never_exceeds_a_refinement(mesh: Mesh, theta: float, position: str,
                                                triangles: str, odd_cuts: bool,
                                                retriangulate: bool) -> None:
    """The lower bound that refuses work at once is below what refinement really gives."""
    knobs = Knobs(odd_cuts=odd_cuts, retriangulate=retriangulate)
    out, _ = refine(mesh, theta, position=position, triangles=triangles, knobs=knobs)
    dyadic = position != "flat" or triangles == "well-shaped" or not odd_cuts
    assert limits._least_faces(mesh.normals, mesh.faces, theta, dyadic) <= out.face_count
    assert limits._least_faces_by_area(mesh.normals, mesh.faces, theta)[0] <= out.face_count


@pytest.mark.parametrize("subdivisions", [1, 2, 3])
@pytest.mark.parametrize("theta", [0.99, 0.999, 0.9995])
@pytest.mark.parametrize(("triangles", "position"), [("fewest", "flat"), ("fewest", "pn"),
                                                     ("well-shaped", "flat")])
def test_the_solid_angle_bound_holds_and_is_close_on_spheres(subdivisions: int, theta: float,
                                                             triangles: str, position: str
                                                             ) -> None:
    """Every face of a refined sphere meets Θ, so the 4π its normals span needs at least
    the bound's faces; and the bound is within 4× of what refinement gives."""
    mesh = sphere(subdivisions)
    out, _ = refine(mesh, theta, triangles=triangles, position=position)
    least, reason = limits._least_faces_by_area(mesh.normals, mesh.faces, theta)
    assert out.face_count / 4 <= least <= out.face_count
    assert reason.startswith("its normals span 12.57 sr")  # 4π: the whole sphere


def test_the_solid_angle_bound_takes_no_wide_faces() -> None:
    """Corner normals 90° apart or more may not lie in one open hemisphere: no bound."""
    wide = Mesh([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]],
                [[1.0, 0, 0], [0, 1, 0], [0, 0, 1]])
    assert limits._least_faces_by_area(wide.normals, wide.faces, 0.9) == (0, "")


@pytest.mark.parametrize("triangles", ["fewest", "well-shaped"])
def test_least_faces_is_close_on_a_sphere(triangles: str) -> None:
    """The bound is not vacuous: within 2× of the faces a sphere really ends with."""
    mesh = sphere(3)
    out, _ = refine(mesh, 0.999, triangles=triangles)
    least = limits._least_faces(mesh.normals, mesh.faces, 0.999, triangles == "well-shaped")
    assert out.face_count / 2 <= least <= out.face_count


@pytest.mark.parametrize("triangles", ["fewest", "well-shaped"])
def test_what_cannot_fit_is_refused_before_any_round(monkeypatch: pytest.MonkeyPatch,
                                                     triangles: str) -> None:
    mesh = sphere(3)
    least = max(limits._least_faces(mesh.normals, mesh.faces, 0.9999, triangles == "well-shaped"),
                limits._least_faces_by_area(mesh.normals, mesh.faces, 0.9999)[0])
    no_rounds(monkeypatch)
    with pytest.raises(MeshprepError, match=rf"limit of {least - 1:,} faces \(at least "
                                            rf"{least:,}: .* triangles still fail"):
        refine(mesh, 0.9999, triangles=triangles, max_faces=least - 1)


def test_a_tube_is_refused_by_its_edges_pieces(monkeypatch: pytest.MonkeyPatch) -> None:
    """A tube's normals lie on a circle and span no solid angle: its edges' pieces bound it."""
    angle = np.linspace(0.0, 2 * np.pi, 32, endpoint=False)
    ring = np.stack([np.cos(angle), np.sin(angle), np.zeros(32)], axis=1)
    positions = np.concatenate([ring, ring + [0.0, 0.0, 1.0]])
    a, b = np.arange(32), (np.arange(32) + 1) % 32
    tube = Mesh(positions, np.concatenate([np.stack([a, b, a + 32], 1),
                                           np.stack([b, b + 32, a + 32], 1)]),
                np.concatenate([ring, ring]))
    assert limits._least_faces_by_area(tube.normals, tube.faces, 0.9999)[0] <= 1
    least = limits._least_faces(tube.normals, tube.faces, 0.9999, False)
    no_rounds(monkeypatch)
    with pytest.raises(MeshprepError, match=rf"\(at least {least:,}: the angles between the "
                                            "normals along the edges need that many pieces"):
        refine(tube, 0.9999, max_faces=least - 1)


def test_the_issues_sphere_is_refused_at_once_well_shaped(monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    """Issue 19: 327,680 faces, Θ = 0.999999, well-shaped ran 127 s to 2.8 GB before
    refusing; the default face limit (16 × the input's) is now refused before a round."""
    mesh = sphere(7)
    no_rounds(monkeypatch)
    monkeypatch.setattr(limits, "available_memory", lambda: 2**40)
    with pytest.raises(MeshprepError, match=r"limit of 5,242,880 faces \(at least 7,"):
        refine(mesh, 0.999999, triangles="well-shaped")


def test_the_issues_sphere_is_refused_at_once_with_fewest_triangles(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Issue 19: with ``--triangles fewest`` the same sphere ran 3 rounds (13 s, 1.6 GB)
    before refusing at 19.9M faces: the edges' pieces bound only 4.3M. The solid angle
    its normals span (4π) needs more than the 5.2M of the limit: refused before a round."""
    mesh = sphere(7)
    no_rounds(monkeypatch)
    monkeypatch.setattr(limits, "available_memory", lambda: 2**40)
    with pytest.raises(MeshprepError, match=r"limit of 5,242,880 faces \(at least [\d,]+: its "
                                            r"normals span 12\.57 sr, and a triangle meeting Θ "
                                            r"at most [\d.e-]+ sr; .*triangles still fail"):
        refine(mesh, 0.999999, triangles="fewest")


def test_an_allocation_refused_is_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    def cut(*_: object) -> None:
        raise MemoryError
    monkeypatch.setattr(rounds, "_cut_edges", cut)
    with pytest.raises(MeshprepError, match=r"ran out of memory \(.* GiB available now\)"):
        refine(sphere(1), 0.99)


# -- the memory available ---------------------------------------------------------------

def fake_proc(tmp_path: Path, membership: str, host: int = 64 * 2**30) -> Path:
    proc = tmp_path / "proc"
    (proc / "self").mkdir(parents=True)
    (proc / "meminfo").write_text(f"MemTotal: 1 kB\nMemAvailable: {host // 1024} kB\n")
    (proc / "self" / "cgroup").write_text(membership)
    (proc / "self" / "statm").write_text("1000 10 0 0 0 0 0\n")
    return proc


def write(folder: Path, **files: str) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (folder / name.replace("_", ".", 1)).write_text(text)


def test_cgroup_v2_limit_less_usage_bounds_the_memory(tmp_path: Path) -> None:
    root = tmp_path / "cgroup"
    write(root, cgroup_controllers="memory cpu\n")
    write(root / "jobs", memory_max="max\n", memory_current=f"{3 * 2**30}\n")
    write(root / "jobs" / "one", memory_max=f"{LIMIT}\n", memory_current=f"{100 * MIB}\n",
          memory_stat=f"anon 1\ninactive_file {20 * MIB}\nactive_file 5\n")
    proc = fake_proc(tmp_path, "0::/jobs/one\n")
    # the inactive page cache is reclaimed before the kernel kills: not counted as used
    assert limits.cgroup_available(root, proc / "self" / "cgroup") == LIMIT - 80 * MIB
    assert limits.available_memory(root, proc) == LIMIT - 80 * MIB
    # a parent's tighter limit holds for its children
    write(root / "jobs", memory_max=f"{400 * MIB}\n", memory_current=f"{300 * MIB}\n")
    assert limits.available_memory(root, proc) == 100 * MIB
    # no limit anywhere: the host's
    write(root / "jobs", memory_max="max\n")
    write(root / "jobs" / "one", memory_max="max\n")
    assert limits.cgroup_available(root, proc / "self" / "cgroup") is None
    assert limits.available_memory(root, fake_proc(tmp_path / "b", "0::/jobs/one\n",
                                                   host=5 * 2**30)) == 5 * 2**30


def test_cgroup_v1_limit_less_usage_bounds_the_memory(tmp_path: Path) -> None:
    root = tmp_path / "cgroup"
    write(root / "memory", memory_limit_in_bytes="9223372036854771712\n",
          memory_usage_in_bytes=f"{2**30}\n")
    write(root / "memory" / "job", memory_limit_in_bytes=f"{LIMIT}\n",
          memory_usage_in_bytes=f"{200 * MIB}\n",
          memory_stat=f"cache 7\ninactive_file {MIB}\ntotal_inactive_file {50 * MIB}\n")
    proc = fake_proc(tmp_path, "9:name=systemd:/\n4:cpu,memory:/job\n1:cpu:/\n0::/\n")
    assert limits.available_memory(root, proc) == LIMIT - 150 * MIB
    # a path the mount does not show (no cgroup namespace) is read at the mount's root
    write(root / "memory", memory_limit_in_bytes=f"{LIMIT}\n",
          memory_usage_in_bytes=f"{300 * MIB}\n")
    hidden = fake_proc(tmp_path / "b", "4:memory:/elsewhere/job\n")
    assert limits.available_memory(root, hidden) == LIMIT - 300 * MIB
    # usage above the limit: nothing left
    write(root / "memory", memory_usage_in_bytes=f"{2**30}\n")
    assert limits.available_memory(root, hidden) == 0


def test_no_cgroup_files_leaves_the_host_figure(tmp_path: Path) -> None:
    proc = fake_proc(tmp_path, "garbage\n\n0::/\n", host=3 * 2**30)
    assert limits.available_memory(tmp_path / "nothing", proc) == 3 * 2**30


def run_limited(code: str, *args: str) -> subprocess.CompletedProcess:
    """``python -c code args`` with its address space limited to :data:`LIMIT`."""
    import resource

    def limit() -> None:
        _, hard = resource.getrlimit(resource.RLIMIT_AS)
        resource.setrlimit(resource.RLIMIT_AS, (LIMIT, hard))

    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True,
                          text=True, preexec_fn=limit, timeout=300)


def test_rlimit_as_bounds_the_memory() -> None:
    done = run_limited("from meshprep.refine import available_memory; print(available_memory())")
    assert done.returncode == 0, done.stderr
    assert 0 < int(done.stdout) < LIMIT


def test_the_issues_sphere_in_700_mib_is_refused_with_one_line(tmp_path: Path) -> None:
    """Issue 19: Θ = 0.999999 on a 327k-face sphere in 700 MiB was killed (or, under
    RLIMIT_AS, ended in an internal MemoryError); now one line naming the memory."""
    shape = trimesh.creation.icosphere(7)
    source, target = tmp_path / "sphere.ply", tmp_path / "out.ply"
    source.write_bytes(trimesh.exchange.ply.export_ply(shape, vertex_normal=True))
    done = run_limited("from meshprep_cli.commands import run; run()", "refine", str(source),
                       str(target), "--theta", "0.999999")
    assert done.returncode == 1
    lines = done.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"meshprep: error: {source}: ")
    assert "GiB of memory available" in lines[0] and "--max-faces" in lines[0]
    assert not target.exists()


@pytest.mark.parametrize("triangles", ["fewest", "well-shaped"])
def test_normals_no_split_brings_closer_stop_after_the_stall_rounds(triangles):
    """A pose that flips one input vertex's normal (a broken skin does) leaves its edges
    failing however often they are split: refinement stops once the worst cos φ has not
    risen in STALL_ROUNDS rounds, not after all 64 (a fuzz mutant of RiggedSimple took
    64 rounds, over 60 s on a loaded machine)."""
    from meshprep.refine.criterion import ArraySets

    mesh = sphere(1)

    def flipped(current: Mesh) -> list:
        normals = current.normals.copy()
        normals[0] = -normals[0]
        return [ArraySets([normals])]

    with pytest.raises(MeshprepError, match=f"has not risen in {rounds.STALL_ROUNDS} rounds"):
        refine(mesh, 0.9, pose_normals=flipped, triangles=triangles)
    assert rounds.STALL_ROUNDS < Knobs().max_rounds


def test_rounding_jitter_of_the_worst_cos_phi_is_no_progress():
    """A gltfpack RiggedSimple whose node matrix entry is 2⁶⁴ (a fuzz mutant) jittered
    between -0.99999 and -1 for 16 rounds, each tiny rise restarting the count, until the
    face limit: a rise counts only when the gap to Θ shrinks by STALL_GAIN, which halving
    the angles along the edges does every round."""
    best, stalled = -np.inf, 0
    for lowest in [-0.9999998, -0.9999987, -0.9999973, -0.9999786, -0.9999384, -0.9998296,
                   -0.9991241, -0.9990013, -0.9999477, -0.9999416, -0.9999999, -0.99999998,
                   -0.99999999, -0.9999999]:  # (the mutant's first rounds)
        best, stalled = rounds._progress(best, stalled, lowest, 0.9)
    assert stalled == 13
    best, stalled = -np.inf, 0
    for angle in np.pi / 2.0 ** np.arange(8):  # a split halves the angle along an edge
        best, stalled = rounds._progress(best, stalled, float(np.cos(angle)), 0.999)
        assert stalled == 0
