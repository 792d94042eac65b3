import struct

import numpy as np
import pytest

from core.errors import InputError, UnsupportedFormatError
from core.io.meshio import format_obj, read_mesh, read_positions, triangulate_polygons, write_obj


def test_obj_polygons_slashes_negative_indices_and_comments(tmp_path):
    p = tmp_path / "m.obj"
    p.write_text(
        "# a comment\nmtllib x.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0 1.0\nvt 0 0\nvn 0 0 1\n"
        "usemtl a\nf 1/1/1 2/1/1 3/1/1 4/1/1\nf -4 -2 -1\n"
    )
    m = read_mesh(p)
    assert m.V.shape == (4, 3)
    np.testing.assert_array_equal(m.F, [[0, 1, 2], [0, 2, 3], [0, 2, 3]])
    np.testing.assert_array_equal(m.face_map, [0, 0, 1])
    assert m.n_polygons == 2


def test_obj_fast_parser_matches_python_floats(tmp_path):
    rng = np.random.default_rng(1)
    V = rng.normal(size=(500, 3)) * 10.0 ** rng.integers(-8, 8, size=(500, 1))
    p = tmp_path / "r.obj"
    p.write_text("".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in V.tolist()) + "f 1 2 3\n")
    m = read_mesh(p)
    np.testing.assert_allclose(m.V, V, rtol=4e-16, atol=0)


def test_obj_nan_falls_back_to_exact_parser(tmp_path):
    p = tmp_path / "n.obj"
    p.write_text("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n")
    m = read_mesh(p)
    assert np.isnan(m.V[1, 0])


def test_off_ply_stl_read_the_same_mesh(tmp_path):
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.5]], dtype=float)
    F = np.array([[0, 1, 2], [0, 2, 3]])
    (tmp_path / "m.off").write_text("OFF\n4 2 0\n" + "".join(f"{a} {b} {c}\n" for a, b, c in V) + "3 0 1 2\n3 0 2 3\n")
    (tmp_path / "a.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
        "property float z\nelement face 2\nproperty list uchar int vertex_indices\n"
        "end_header\n" + "".join(f"{a} {b} {c}\n" for a, b, c in V) + "3 0 1 2\n3 0 2 3\n"
    )
    head = (
        b"ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty double x\nproperty double y\n"
        b"property double z\nproperty uchar red\nelement face 2\nproperty list uchar int vertex_indices\n"
        b"end_header\n"
    )
    body = b"".join(struct.pack("<dddB", *v, 7) for v in V) + b"".join(struct.pack("<Biii", 3, *f) for f in F)
    (tmp_path / "b.ply").write_bytes(head + body)
    tri = V[F]
    stl = (
        b"\0" * 80
        + struct.pack("<I", 2)
        + b"".join(struct.pack("<3f", 0, 0, 1) + t.astype("<f4").tobytes() + b"\0\0" for t in tri)
    )
    (tmp_path / "m.stl").write_bytes(stl)
    (tmp_path / "t.stl").write_text(
        "solid t\n"
        + "".join(
            "facet normal 0 0 1\nouter loop\n"
            + "".join(f"vertex {a} {b} {c}\n" for a, b, c in t)
            + "endloop\nendfacet\n"
            for t in tri
        )
        + "endsolid t\n"
    )
    for name in ("m.off", "a.ply", "b.ply", "m.stl", "t.stl"):
        m = read_mesh(tmp_path / name)
        np.testing.assert_allclose(m.V[m.F], V[F], err_msg=name)


def test_obj_round_trip_with_quads(tmp_path):
    V = np.random.default_rng(0).random((6, 3))
    quads = np.array([[0, 1, 2, 3], [2, 3, 4, 5]])
    write_obj(tmp_path / "q.obj", V, quads)
    m = read_mesh(tmp_path / "q.obj")
    np.testing.assert_allclose(m.V, V, rtol=1e-8)
    assert m.n_polygons == 2 and m.F.shape == (4, 3)
    assert format_obj(V, quads).count(b"\nf ") == 2


def test_triangulate_mixed_polygons():
    F, fmap = triangulate_polygons([[0, 1, 2], [0, 2, 3, 4]])
    np.testing.assert_array_equal(F, [[0, 1, 2], [0, 2, 3], [0, 3, 4]])
    np.testing.assert_array_equal(fmap, [0, 1, 1])


@pytest.mark.parametrize(
    "content, message",
    [
        ("", "empty"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\n", "no faces"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 5\n", "does not exist"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n", "unreadable vertex index"),
        ("v 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "fewer than 3 coordinates"),
    ],
)
def test_bad_obj_gives_clear_error_naming_the_file(tmp_path, content, message):
    p = tmp_path / "bad.obj"
    p.write_text(content)
    with pytest.raises(InputError) as ei:
        read_mesh(p)
    assert message in str(ei.value) and "bad.obj" in str(ei.value)


def test_unsupported_extension_and_missing_file(tmp_path):
    (tmp_path / "x.fbx").write_text("x")
    with pytest.raises(UnsupportedFormatError, match="unsupported mesh extension '.fbx'"):
        read_mesh(tmp_path / "x.fbx")
    with pytest.raises(InputError, match="file not found"):
        read_mesh(tmp_path / "none.obj")


def test_read_positions_fast_path_and_mismatch(tmp_path):
    V = np.random.default_rng(2).random((4, 3))
    F = np.array([[0, 1, 2], [0, 2, 3]])
    write_obj(tmp_path / "0.obj", V, F)
    write_obj(tmp_path / "1.obj", V + 1, F)
    write_obj(tmp_path / "2.obj", V, F[:, ::-1])
    ref = read_mesh(tmp_path / "0.obj")
    np.testing.assert_allclose(read_positions(tmp_path / "1.obj", ref), V + 1, rtol=1e-8)
    with pytest.raises(InputError, match="face list differs"):
        read_positions(tmp_path / "2.obj", ref, frame=2)
