"""The HTML replay stays small: its meshes go as indexed triangle meshes, the same
triangles as the STL files in about a third of the bytes."""

import meshcat.geometry as mg
import numpy as np
import pinocchio as pin

import robots
from tune._report import _indexed_stl, write_replay_html

_RECORD = np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])


def test_indexed_meshes_are_the_stl_triangles():
    g1 = robots.load("g1")
    visual = pin.buildGeomFromUrdf(g1.model, str(g1.urdf_path), pin.GeometryType.VISUAL,
                                   package_dirs=[str(d) for d in g1.package_dirs])
    stl = indexed = 0
    for g in visual.geometryObjects:
        raw = open(g.meshPath, "rb").read()
        mesh = _indexed_stl(g.meshPath, mg)
        assert mesh is not None, g.meshPath  # G1's meshes are binary STL
        n = int(np.frombuffer(raw, "<u4", 1, 80)[0])
        triangles = np.frombuffer(raw, _RECORD, n, 84)["v"]
        np.testing.assert_array_equal(mesh.vertices[mesh.faces], triangles)
        stl += len(raw)
        indexed += mesh.vertices.nbytes + mesh.faces.nbytes
    assert indexed < 0.45 * stl, (indexed, stl)


def test_not_binary_stl_is_left_to_meshcat(tmp_path):
    ascii_stl = tmp_path / "a.stl"
    ascii_stl.write_text("solid a\nendsolid a\n")
    assert _indexed_stl(str(ascii_stl), mg) is None
    assert _indexed_stl(str(tmp_path / "b.dae"), mg) is None


def test_a_g1_replay_is_under_ten_megabytes(tmp_path):
    # 20.5 MB with the STL files embedded as they are, 8.1 MB indexed (2 s of walk).
    g1 = robots.load("g1")
    t = np.arange(0.0, 2.0, 0.001)
    q = np.tile(g1.q_standing, (len(t), 1))
    q[:, 0] = 0.3 * t
    path = write_replay_html("g1", {"t": t, "q": q}, tmp_path / "replay.html")
    size = path.stat().st_size
    assert 2e6 < size < 10e6, size
