import warnings

import numpy as np
import pytest
from conftest import tree_digest, write_frames

from core.errors import InputError, InputWarning, MeshValidationError, SequenceMismatchError
from core.io import demo
from core.io.caches import write_mdd, write_pc2
from core.io.meshio import write_obj
from core.io.sequence import MeshSequence, natural_key, open_sequence, parse_frame_range
from core.io.usdio import write_usd
from core.io.validation import check_mesh


def test_natural_sort_and_frame_selection(tmp_path, tube):
    V = tube.load_all()
    write_frames(tmp_path / "s", V, tube.faces, names=["2", "10", "1", "3", "20", "11"])
    seq = open_sequence(tmp_path / "s")
    assert seq.frame_names == ["1", "2", "3", "10", "11", "20"]
    np.testing.assert_allclose(seq.frame(1), V[0], rtol=1e-8)  # "2" held frame 0
    sub = open_sequence(tmp_path / "s", frames="1:6:2")
    assert sub.frame_names == ["2", "10", "20"]
    assert open_sequence(tmp_path / "s", pattern="1*.obj").frame_names == ["1", "10", "11"]
    assert sorted(["b10", "b2", "a"], key=natural_key) == ["a", "b2", "b10"]


def test_parse_frame_range():
    assert parse_frame_range("0:10:2") == slice(0, 10, 2)
    assert parse_frame_range(":5") == slice(None, 5)
    assert parse_frame_range("3") == slice(3, 4)
    with pytest.raises(InputError):
        parse_frame_range("a:b")
    with pytest.raises(InputError):
        parse_frame_range("0:4:0")


def test_folder_frames_round_trip_and_streaming(tube_folder, tube):
    seq = open_sequence(tube_folder)
    assert seq.n_frames == tube.n_frames and seq.n_vertices == tube.n_vertices
    np.testing.assert_array_equal(seq.faces, tube.faces)
    for (_, V), W in zip(seq.iter_frames(), tube.load_all()):
        np.testing.assert_allclose(V, W, rtol=1e-8, atol=1e-9)


def test_every_format_reads_the_same_animation(tmp_path, tube):
    V = tube.load_all()
    F = tube.faces
    np.savez(tmp_path / "a.npz", V=V, F=F)
    write_usd(tmp_path / "a.usda", iter(V), F, len(V), fps=30)
    write_usd(tmp_path / "b.usd", iter(V), F, len(V))
    write_obj(tmp_path / "base.obj", V[0], F)
    write_pc2(tmp_path / "a.pc2", iter(V), V.shape[1], len(V))
    write_mdd(tmp_path / "a.mdd", iter(V), V.shape[1], np.arange(len(V)) / 24.0)
    cases = [
        ("a.npz", {}),
        ("a.usda", {}),
        ("b.usd", {}),
        ("a.pc2", {"base": tmp_path / "base.obj"}),
        ("a.mdd", {"base": tmp_path / "base.obj"}),
    ]
    for name, kw in cases:
        seq = open_sequence(tmp_path / name, **kw)
        assert seq.n_frames == len(V), name
        np.testing.assert_array_equal(seq.faces, F, err_msg=name)
        tol = 1e-6 if name.endswith((".pc2", ".mdd", ".usda", ".usd")) else 0
        np.testing.assert_allclose(seq.frame(len(V) - 1), V[-1], atol=tol, err_msg=name)
    assert open_sequence(tmp_path / "a.usda").fps == 30


def test_cache_finds_its_base_mesh_beside_it(tmp_path, tube):
    V = tube.load_all()
    write_pc2(tmp_path / "anim.pc2", iter(V), V.shape[1], len(V))
    with pytest.raises(InputError, match="holds no faces"):
        open_sequence(tmp_path / "anim.pc2")
    write_obj(tmp_path / "anim.obj", V[0], tube.faces)
    assert open_sequence(tmp_path / "anim.pc2").n_frames == len(V)


def test_mismatched_vertex_count_names_file_and_frame(tmp_path, tube):
    V = tube.load_all()
    paths = write_frames(tmp_path / "s", V, tube.faces)
    # frame 3 loses its last vertex (and the faces that used it)
    keep = ~np.any(tube.faces == tube.n_vertices - 1, axis=1)
    write_obj(paths[3], V[3][:-1], tube.faces[keep])
    seq = open_sequence(tmp_path / "s")
    with pytest.raises(SequenceMismatchError) as ei:
        seq.load_all()
    msg = str(ei.value)
    assert "3.obj" in msg and "frame 3" in msg and "vertices" in msg


def test_changed_faces_and_nan_frames_are_reported(tmp_path, tube):
    V = tube.load_all()
    paths = write_frames(tmp_path / "s", V, tube.faces)
    F2 = tube.faces.copy()
    F2[5] = F2[5][[1, 2, 0]]
    F2[5] = F2[5][::-1]
    write_obj(paths[2], V[2], F2)
    bad = V[4].copy()
    bad[7, 1] = np.nan
    paths[4].write_text(paths[4].read_text().replace(paths[4].read_text().splitlines()[7], "v 0 nan 0"))
    seq = open_sequence(tmp_path / "s")
    with pytest.raises(SequenceMismatchError, match=r"2\.obj, frame 2: face list differs .*triangle 5"):
        seq.frame(2)
    with pytest.raises(MeshValidationError, match=r"4\.obj, frame 4: 1 vertex\(ices\) with NaN"):
        seq.frame(4)


def test_invalid_meshes_are_rejected_with_reasons(tmp_path):
    V, F = demo.grid(3, 3)
    # a fin: a third face on an interior edge
    from core.geometry import edge_topology

    topo = edge_topology(F)
    e = topo.edges[np.nonzero(topo.edge_count == 2)[0][0]]
    V2 = np.vstack([V, [[0.1, 0.1, 1.0]]])
    F2 = np.vstack([F, [[e[1], e[0], len(V)]]])
    # the reading parts it (test_edges_of_more_than_two_faces_are_parted); the check names it
    with pytest.raises(MeshValidationError, match="1 non-manifold edge"):
        check_mesh(V2, F2)
    # a Moebius strip: no orientation makes its faces agree
    k = 8
    a = 2 * np.pi * np.arange(k) / k
    mid = np.column_stack([np.cos(a), np.sin(a), np.zeros(k)])
    half = 0.3 * np.column_stack([np.cos(a / 2) * np.cos(a), np.cos(a / 2) * np.sin(a), np.sin(a / 2)])
    Vm = np.vstack([mid + half, mid - half])  # top i, then bottom k + i
    i = np.arange(k - 1)
    Fm = np.vstack([np.column_stack([i, k + i, k + i + 1]), np.column_stack([i, k + i + 1, i + 1])])
    Fm = np.vstack([Fm, [[k - 1, 2 * k - 1, 0], [k - 1, 0, k]]])  # the ends joined with a half twist
    with pytest.raises(MeshValidationError, match="not orientable"):
        MeshSequence.from_arrays(Vm, Fm)
    # ... where an orientable surface's faces only disagree, check_mesh (which repairs
    # nothing) tells that instead
    Fo = np.vstack([np.column_stack([i, k + i, k + i + 1]), np.column_stack([i, k + i + 1, i + 1])])
    Fo[0] = Fo[0, [0, 2, 1]]
    with pytest.raises(MeshValidationError, match="oriented inconsistently"):
        check_mesh(Vm, Fo)
    with pytest.raises(MeshValidationError, match="repeat a vertex"):
        MeshSequence.from_arrays(V, np.array([[0, 0, 1], [2, 3, 3]]))  # no face left to keep
    Vn = V.copy()
    Vn[3] = np.inf
    with pytest.raises(MeshValidationError, match="NaN or infinite"):
        MeshSequence.from_arrays(Vn, F)


def test_degenerate_faces_and_unreferenced_vertices_warn(tmp_path):
    V, F = demo.grid(4, 4)
    V = V.copy()
    a, b, c = F[0]
    V[c] = 0.5 * (V[a] + V[b])  # collapse face 0 onto its first edge
    V = np.vstack([V, [[5.0, 5.0, 5.0]]])
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        seq = MeshSequence.from_arrays(V, F)
    texts = [str(w.message) for w in rec if issubclass(w.category, InputWarning)]
    assert any("degenerate" in t for t in texts) and any("unreferenced" in t for t in texts)
    assert seq.info().n_degenerate_faces >= 1 and seq.info().n_unreferenced_vertices == 1


def test_bad_files_and_folders(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        open_sequence(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="holds no mesh frames"):
        open_sequence(tmp_path / "empty")
    (tmp_path / "x.abc").write_text("?")
    with pytest.raises(InputError, match="unsupported extension"):
        open_sequence(tmp_path / "x.abc")
    np.savez(tmp_path / "bad.npz", X=np.zeros(3))
    with pytest.raises(InputError, match="lacks the array"):
        open_sequence(tmp_path / "bad.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="cannot be read as .npz"):
        open_sequence(tmp_path / "junk.npz")
    (tmp_path / "short.pc2").write_bytes(b"POINTCACHE2\0" + b"\1\0\0\0")
    (tmp_path / "short.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(InputError, match="too short"):
        open_sequence(tmp_path / "short.pc2")
    (tmp_path / "mixed").mkdir()
    (tmp_path / "mixed" / "1.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    (tmp_path / "mixed" / "2.off").write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    with pytest.raises(InputError, match="several formats"):
        open_sequence(tmp_path / "mixed")


def test_reading_never_changes_input_files(tube_folder):
    before = tree_digest(tube_folder)
    seq = open_sequence(tube_folder)
    seq.load_all()
    seq.info()
    assert tree_digest(tube_folder) == before
    assert sorted(p.name for p in tube_folder.iterdir()) == sorted(before)


def test_polygon_input_is_triangulated_consistently(tmp_path):
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0]], float)
    quads = [[0, 1, 2, 3], [1, 4, 5, 2]]
    for i in range(3):
        write_obj(tmp_path / "q" / f"{i}.obj", V * (1 + 0.1 * i), quads)
    seq = open_sequence(tmp_path / "q")
    assert seq.n_polygons == 2 and seq.n_faces == 4
    np.testing.assert_array_equal(seq.face_map, [0, 0, 1, 1])
    np.testing.assert_allclose(seq.frame(2), V * 1.2, rtol=1e-8)


def test_frames_are_read_once_and_handed_out_as_copies(tube):
    reads = []
    frames = tube.load_all()

    def read(i):
        reads.append(i)
        return frames[i].copy()

    seq = MeshSequence(tube.faces, list(tube.frame_names), read, tube.n_vertices, source="test", kind="folder")
    sub = seq.select(slice(0, None, 2))
    for _ in range(3):
        for i, V in seq.iter_frames():
            np.testing.assert_array_equal(V, frames[i])
        for _, V in sub.iter_frames():
            V[:] = 0.0  # the caller's copy: the sequence's frames stay as read
    assert sorted(reads) == list(range(tube.n_frames))
    np.testing.assert_array_equal(seq.frame(2), frames[2])
    assert seq._cached_bytes == frames.nbytes and sub._cached_bytes == 0


def test_frames_read_from_two_threads_are_the_right_ones(tmp_path, tube):
    from concurrent.futures import ThreadPoolExecutor

    V = tube.load_all()
    write_obj(tmp_path / "base.obj", V[0], tube.faces)
    write_pc2(tmp_path / "a.pc2", iter(V), V.shape[1], len(V))
    write_frames(tmp_path / "s", V, tube.faces)
    for seq in (open_sequence(tmp_path / "a.pc2", base=tmp_path / "base.obj"), open_sequence(tmp_path / "s")):
        order = [i % len(V) for i in range(4 * len(V))]
        with ThreadPoolExecutor(2) as pool:
            got = list(pool.map(seq.frame, order))
        for i, X in zip(order, got, strict=True):
            np.testing.assert_allclose(X, V[i], atol=1e-6)


@pytest.mark.filterwarnings("ignore:.*unreferenced vertex")
def test_bow_ties_and_reversed_faces_are_repaired_on_every_frame(tmp_path, tube):
    V = tube.load_all()
    F = np.array(tube.faces)
    n = V.shape[1]
    # a second copy of the tube touching the first at one vertex (a bow tie), one face reversed
    far = V[:, :, :] + np.array([3.0, 0.0, 0.0])
    shared = int(np.argmax(V[0, :, 0]))  # the first tube's vertex nearest the second
    other = int(np.argmin(V[0, :, 0]))
    far = far - (far[:, other] - V[:, shared])[:, None, :]  # the second's touches it on every frame
    F2 = F + n
    F2[F2 == other + n] = shared
    Vall = np.concatenate([V, far], axis=1)
    Fall = np.vstack([F, F2])
    Fall[7] = Fall[7, ::-1]
    write_frames(tmp_path / "s", Vall, Fall)
    with pytest.warns(InputWarning, match="1 face\\(s\\) re-oriented.*1 non-manifold vertex") as rec:
        seq = open_sequence(tmp_path / "s")
    assert str(tmp_path / "s") in str(rec[0].message)
    assert seq.n_vertices == 2 * n + 1 and seq.repair
    check_mesh(seq.frame(0), seq.faces)  # manifold and consistently oriented now
    last = seq.frame(seq.n_frames - 1)
    np.testing.assert_allclose(last[: 2 * n], Vall[-1], atol=1e-6)
    np.testing.assert_allclose(last[2 * n], Vall[-1, shared], atol=1e-6)  # the copy follows its vertex
    assert seq.info().n_components == 2
    # a frame selection reads the repaired frames as they are
    sub = seq.select(slice(1, None))
    assert sub.n_vertices == seq.n_vertices and not sub.repair
    np.testing.assert_array_equal(sub.frame(0), seq.frame(1))


def test_faces_repeating_a_vertex_or_a_face_are_removed():
    V, F = demo.grid(3, 3)
    # a face written twice (once reversed: its edges seem to have three faces) and a
    # face on two vertices, between the others
    F2 = np.vstack([F[:4], [[0, 0, 1]], F[4:], F[2:3, ::-1], F[5:6]])
    with pytest.warns(InputWarning, match="1 face\\(s\\) repeating a vertex removed; 2 face\\(s\\) repeating"):
        seq = MeshSequence.from_arrays(V[None], F2)
    np.testing.assert_array_equal(seq.faces, F)
    np.testing.assert_array_equal(seq.face_map, np.r_[0:4, 5 : 5 + F.shape[0] - 4])
    assert seq.info().n_components == 1 and seq.n_vertices == V.shape[0]
    # beside a defect with no repair (a Moebius strip beside the grid), that defect is the one named
    k = 8
    a = 2 * np.pi * np.arange(k) / k
    mid = np.column_stack([np.cos(a), np.sin(a), np.zeros(k)])
    half = 0.3 * np.column_stack([np.cos(a / 2) * np.cos(a), np.cos(a / 2) * np.sin(a), np.sin(a / 2)])
    n = V.shape[0]
    i = np.arange(k - 1)
    Fm = np.vstack([np.column_stack([i, k + i, k + i + 1]), np.column_stack([i, k + i + 1, i + 1])])
    Fm = np.vstack([Fm, [[k - 1, 2 * k - 1, 0], [k - 1, 0, k]]]) + n
    Vm = np.vstack([V, mid + half + 3.0, mid - half + 3.0])
    with pytest.warns(InputWarning, match="repeating"), pytest.raises(MeshValidationError, match="not orientable"):
        MeshSequence.from_arrays(Vm[None], np.vstack([F2, Fm]))


def test_edges_of_more_than_two_faces_are_parted():
    from core.geometry import edge_topology
    from core.io.repair import repair_topology

    # a fin on an interior edge of a grid: the grid stays whole, the fin is parted from it
    V, F = demo.grid(3, 3)
    topo = edge_topology(F)
    e = topo.edges[np.nonzero(topo.edge_count == 2)[0][0]]
    V2 = np.vstack([V, [[0.1, 0.1, 1.0]]])
    F2 = np.vstack([F, [[e[1], e[0], len(V)]]])
    with pytest.warns(InputWarning, match="1 edge\\(s\\) shared by more than two faces parted"):
        seq = MeshSequence.from_arrays(V2, F2)
    info = seq.info()
    assert info.n_components == 2 and sorted(info.boundary_loop_lengths) == [3, 12]
    np.testing.assert_array_equal(seq.faces[: F.shape[0]], F)  # the grid's faces as they were
    fin = seq.faces[-1]
    np.testing.assert_array_equal(seq.frame(0)[fin], V2[F2[-1]])  # the fin's copies stand where it was
    # two closed spheres sharing an edge: each keeps its own two faces there
    Vs, Fs = demo.icosphere(2)
    n = Vs.shape[0]
    ts = edge_topology(Fs)
    (a, b), (c, d) = ts.edges[0], ts.edges[7]
    FB = Fs + n
    FB = np.where(FB == c + n, a, np.where(FB == d + n, b, FB))
    keep = np.ones(2 * n, bool)
    keep[[c + n, d + n]] = False
    remap = np.cumsum(keep) - 1
    Vall, Fall = np.vstack([Vs, Vs + [3.0, 0.0, 0.0]])[keep], remap[np.vstack([Fs, FB])]
    assert (edge_topology(Fall).edge_count == 4).sum() == 1
    fix = repair_topology(Fall, Vall.shape[0])
    assert fix is not None and fix.crowded == 1 and fix.split == 2
    np.testing.assert_array_equal(fix.vertex_map[Vall.shape[0] :], np.sort(remap[[a, b]]))
    info = check_mesh(Vall[fix.vertex_map], fix.faces)  # manifold and oriented
    assert info.n_components == 2 and info.euler_characteristic == 4 and not info.boundary_loop_lengths


def test_reversed_faces_of_a_large_mesh_are_turned_back():
    # more faces than int32 face-pair keys hold (m * m > 2^31)
    from core.io.repair import repair_topology

    V, F = demo.icosphere(6)
    assert F.shape[0] ** 2 > 2**31
    rng = np.random.default_rng(4)
    idx = rng.choice(F.shape[0], 300, replace=False)
    F2 = F.copy()
    F2[idx] = F2[idx, ::-1]
    fix = repair_topology(F2, V.shape[0])
    assert fix is not None and fix.reoriented == 300 and fix.split == 0

    def cyclic(G):  # each face from its smallest vertex on, orientation kept
        r = np.argmin(G, axis=1)
        return np.stack([G[np.arange(len(G)), (r + k) % 3] for k in range(3)], 1)

    np.testing.assert_array_equal(cyclic(fix.faces), cyclic(F))
