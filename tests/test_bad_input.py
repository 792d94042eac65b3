"""Odd and broken inputs, reader by reader: a valid result or one clear error.

Every case is a small file generated in ``tmp_path`` and is run twice: through the
engine (``open_sequence`` and reading every frame) and through the command line
(``aaquad info --all-frames``). An error must name the file, the frame when one is
concerned, and the problem, in one line, with exit code 2 and no traceback; the
input must be left byte for byte as it was. A new reader gets its own table below.
"""

from __future__ import annotations

import struct
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from conftest import tree_digest

from core.cli import main
from core.errors import InputError, InputWarning
from core.io import demo
from core.io.caches import write_mdd, write_pc2
from core.io.meshio import format_obj, write_obj
from core.io.sequence import open_sequence

V0, F0 = demo.grid(3, 3)  # 16 vertices, 18 triangles, planar
FRAMES = np.stack([V0 + [0.0, 0.0, 0.1 * k] * V0[:, :1] for k in range(3)])  # a sheet bending over 3 frames


@dataclass
class Case:
    """One input: ``make(tmp_path)`` writes it and returns the path to open (and options)."""

    id: str
    make: Callable[[Path], Path | tuple[Path, dict]]
    problem: str  # part of the message
    file: str | None = None  # the file the message names (default: the opened path's name)
    frame: int | None = None  # the frame the message names, if any
    options: dict = field(default_factory=dict)


def _write(path: Path, data: bytes | str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data.encode() if isinstance(data, str) else data)
    return path


def _frames(folder: Path, frames, ext=".obj", edit: Callable[[int, bytes], bytes] | None = None) -> Path:
    """One OBJ (or other) file per frame; ``edit(i, text)`` alters frame i's content."""
    for i, V in enumerate(frames):
        data = format_obj(V, F0)
        _write(folder / f"{i}{ext}", edit(i, data) if edit else data)
    return folder


TRI = "v 0 0 0\nv 1 0 0\nv 0 1 0\n"


def _ply(fmt: str, header_extra: str = "", body: bytes = b"", count_v=3, count_f=1, vprops="float") -> bytes:
    head = (
        f"ply\nformat {fmt} 1.0\n{header_extra}element vertex {count_v}\nproperty {vprops} x\n"
        f"property {vprops} y\nproperty {vprops} z\nelement face {count_f}\n"
        "property list uchar int vertex_indices\nend_header\n"
    )
    return head.encode() + body


def _binary_stl(tris: np.ndarray) -> bytes:
    return (
        b"\0" * 80
        + struct.pack("<I", len(tris))
        + b"".join(struct.pack("<3f", 0, 0, 1) + t.astype("<f4").tobytes() + b"\0\0" for t in tris)
    )


def _stl_frames(folder: Path, permute_frame: int | None = None, drop_frame: int | None = None) -> Path:
    for i, V in enumerate(FRAMES):
        tris = V[F0]
        if i == permute_frame:
            tris = tris[::-1]  # the same triangles, listed in another order
        if i == drop_frame:
            tris = tris[:-1]
        _write(folder / f"{i}.stl", _binary_stl(tris))
    return folder


def _usda(body: str) -> str:
    return "#usda 1.0\n" + body


def _npz(path: Path, **arrays) -> Path:
    np.savez(path, **arrays)
    return path


def _swap_first_face(frame: int) -> Callable[[int, bytes], bytes]:
    def edit(i: int, data: bytes) -> bytes:
        if i != frame:
            return data
        head, sep, rest = data.partition(b"\nf ")
        a, b, c = rest.split(b"\n", 1)[0].split()
        return head + sep + rest.replace(b"%s %s %s" % (a, b, c), b"%s %s %s" % (a, c, b), 1)

    return edit


def _big_vertex(i: int, data: bytes) -> bytes:
    return data.replace(b"v 1 0 0", b"v 1e300 0 0", 1) if i == 1 else data


OBJ_CASES = [
    Case("obj index 0", lambda d: _write(d / "bad.obj", TRI + "f 0 1 2\n"), "index 0"),
    Case(
        "obj unreadable coordinate",
        lambda d: _write(d / "bad.obj", "v 0 0 x\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"),
        "unreadable coordinate",
    ),
    Case("obj empty", lambda d: _write(d / "bad.obj", "\n\n"), "empty"),
    Case("obj random bytes", lambda d: _write(d / "bad.obj", np.random.default_rng(0).bytes(300)), "no vertices"),
    Case("obj NaN", lambda d: _write(d / "bad.obj", "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n"), "NaN", frame=0),
    Case(
        "obj vertex at 1e300",
        lambda d: _write(d / "bad.obj", "v 0 0 0\nv 1e300 0 0\nv 0 1 0\nf 1 2 3\n"),
        "vertex 1 has a coordinate of 1e+300",
        frame=0,
    ),
    Case(
        "obj frame 1 vertex at 1e300",
        lambda d: _frames(d / "seq", FRAMES, edit=_big_vertex),
        "coordinate of 1e+300",
        file="1.obj",
        frame=1,
    ),
    Case(
        "obj frame 2 other faces",
        lambda d: _frames(d / "seq", FRAMES, edit=_swap_first_face(2)),
        "face list differs",
        file="2.obj",
        frame=2,
    ),
    Case(
        "obj frame 1 one more vertex",
        lambda d: _frames(d / "seq", FRAMES, edit=lambda i, t: t + b"v 5 5 5\n" * (i == 1)),
        "has 17 vertices",
        file="1.obj",
        frame=1,
    ),
    Case(
        "obj frame 1 face index out of range",
        lambda d: _frames(d / "seq", FRAMES, edit=lambda i, t: t + b"f 1 2 99\n" * (i == 1)),
        "does not exist",
        file="1.obj",
        frame=1,
    ),
]

PLY_CASES = [
    Case(
        "ply binary truncated in vertices",
        lambda d: _write(d / "bad.ply", _ply("binary_little_endian", body=struct.pack("<5f", 0, 0, 0, 1, 0))),
        "truncated in element 'vertex'",
    ),
    Case(
        "ply binary truncated in faces",
        lambda d: _write(
            d / "bad.ply",
            _ply("binary_little_endian", body=struct.pack("<9f", *np.eye(3).ravel()) + struct.pack("<Bi", 3, 0)),
        ),
        "truncated in element 'face'",
    ),
    Case(
        "ply element count abc",
        lambda d: _write(d / "bad.ply", _ply("ascii").replace(b"vertex 3", b"vertex abc")),
        "count 'abc' that is not an integer",
    ),
    Case(
        "ply element without count",
        lambda d: _write(d / "bad.ply", _ply("ascii").replace(b"vertex 3", b"vertex")),
        "expected 'element NAME COUNT'",
    ),
    Case(
        "ply list property incomplete",
        lambda d: _write(d / "bad.ply", _ply("ascii").replace(b"list uchar int vertex_indices", b"list uchar")),
        "expected 'property list",
    ),
    Case("ply unknown type", lambda d: _write(d / "bad.ply", _ply("ascii", vprops="flaot")), "unknown type"),
    Case("ply no end_header", lambda d: _write(d / "bad.ply", _ply("ascii").replace(b"end_header", b"")), "end_header"),
    Case(
        "ply ascii truncated",
        lambda d: _write(d / "bad.ply", _ply("ascii", body=b"0 0 0\n1 0 0\n0 1 0\n3 0 1\n")),
        "truncated in element 'face'",
    ),
    Case(
        "ply ascii text in vertices",
        lambda d: _write(d / "bad.ply", _ply("ascii", body=b"0 0 0\n1 a 0\n0 1 0\n3 0 1 2\n")),
        "unreadable",
    ),
    Case(
        "ply unsupported format",
        lambda d: _write(d / "bad.ply", _ply("binary_middle_endian")),
        "unsupported PLY format",
    ),
]

STL_CASES = [
    Case(
        "stl frame 1 triangles in another order",
        lambda d: _stl_frames(d / "seq", permute_frame=1),
        "same order",
        file="1.stl",
        frame=1,
    ),
    Case(
        "stl frame 2 fewer triangles",
        lambda d: _stl_frames(d / "seq", drop_frame=2),
        "17 triangles",
        file="2.stl",
        frame=2,
    ),
    Case("stl binary truncated", lambda d: _write(d / "bad.stl", _binary_stl(V0[F0])[:-30]), "truncated binary"),
    Case("stl text garbage", lambda d: _write(d / "bad.stl", "hello\n"), "not an STL file"),
]

NPZ_CASES = [
    Case("npz fractional face indices", lambda d: _npz(d / "bad.npz", V=FRAMES, F=F0 + 0.5), "non-integer"),
    Case("npz complex V", lambda d: _npz(d / "bad.npz", V=FRAMES + 1j, F=F0), "complex"),
    Case("npz F of shape (0, 3)", lambda d: _npz(d / "bad.npz", V=FRAMES, F=np.zeros((0, 3), int)), "no faces"),
    Case(
        "npz object arrays",
        lambda d: _npz(d / "bad.npz", V=np.array([FRAMES, None], dtype=object), F=F0),
        "Python objects",
    ),
    Case("npz text in V", lambda d: _npz(d / "bad.npz", V=np.full((2, 3, 3), "x"), F=F0[:1]), "holds text"),
    Case(
        "npy named npz",
        lambda d: (np.save(d / "x.npy", FRAMES), (d / "x.npy").rename(d / "bad.npz"))[1],
        "single .npy array",
    ),
    Case("npz random bytes", lambda d: _write(d / "bad.npz", np.random.default_rng(1).bytes(500)), "not a zip archive"),
    Case("npz empty", lambda d: _write(d / "bad.npz", b""), "empty"),
    Case("npz F out of range", lambda d: _npz(d / "bad.npz", V=FRAMES, F=F0 + 1), "outside 0..15"),
    Case("npz V of 2D points", lambda d: _npz(d / "bad.npz", V=FRAMES[..., :2], F=F0), "shape"),
    Case("npz missing F", lambda d: _npz(d / "bad.npz", V=FRAMES), "lacks the array(s) F"),
    Case(
        "npz frame 2 vertex at 1e300",
        lambda d: _npz(d / "bad.npz", V=np.concatenate([FRAMES[:2], FRAMES[2:] * [1, 1e300, 1]]), F=F0),
        "coordinate of 1e+300",
        frame=2,
    ),
    Case(
        "npz frame 1 NaN",
        lambda d: _npz(d / "bad.npz", V=np.where(np.arange(3)[:, None, None] == 1, np.nan, FRAMES), F=F0),
        "NaN",
        frame=1,
    ),
]

MESH = 'def Mesh "m"\n{\n%s}\n'
POINTS = "    point3f[] points = [(0, 0, 0), (1, 0, 0), (0, 1, 0)]\n"
FACES = "    int[] faceVertexCounts = [3]\n    int[] faceVertexIndices = [0, 1, 2]\n"
USD_CASES = [
    Case("usda empty", lambda d: _write(d / "bad.usda", ""), "empty"),
    Case("usda garbage", lambda d: _write(d / "bad.usda", "hello world\n"), "not a valid USD file"),
    Case("usdc garbage", lambda d: _write(d / "bad.usdc", np.random.default_rng(2).bytes(400)), "not a valid USD file"),
    Case("usd without points", lambda d: _write(d / "bad.usda", _usda(MESH % FACES)), "mesh /m has no points"),
    Case("usd without faces", lambda d: _write(d / "bad.usda", _usda(MESH % POINTS)), "mesh /m has no faces"),
    Case(
        "usd face of 2 vertices",
        lambda d: _write(
            d / "bad.usda",
            _usda(MESH % (POINTS + "    int[] faceVertexCounts = [2]\n    int[] faceVertexIndices = [0, 1]\n")),
        ),
        "fewer than 3 vertices",
    ),
    Case("usd without a mesh", lambda d: _write(d / "bad.usda", _usda('def Xform "x"\n{\n}\n')), "no UsdGeom.Mesh"),
]


def _cache_pair(d: Path, name: str, writer: str) -> Path:
    write_obj(d / "base.obj", FRAMES[0], F0)
    if writer == "pc2":
        write_pc2(d / name, iter(FRAMES), FRAMES.shape[1], len(FRAMES))
    else:
        write_mdd(d / name, iter(FRAMES), FRAMES.shape[1], np.arange(len(FRAMES)) / 24.0)
    return d / name


CACHE_CASES = [
    Case(
        "pc2 data named mdd",
        lambda d: (_cache_pair(d, "anim.mdd", "pc2"), {"base": d / "base.obj"}),
        "not an MDD file: it holds PC2 data",
        file="anim.mdd",
    ),
    Case(
        "mdd data named pc2",
        lambda d: (_cache_pair(d, "anim.pc2", "mdd"), {"base": d / "base.obj"}),
        "it holds MDD data",
        file="anim.pc2",
    ),
    Case(
        "pc2 truncated",
        lambda d: (
            _write(d / "anim.pc2", (_cache_pair(d, "x.pc2", "pc2")).read_bytes()[:-7]),
            {"base": d / "base.obj"},
        ),
        "truncated",
        file="anim.pc2",
    ),
    Case(
        "mdd random bytes",
        lambda d: (
            _write(d / "anim.mdd", np.random.default_rng(3).bytes(400)),
            write_obj(d / "anim.obj", FRAMES[0], F0),
        )[0],
        "not an MDD file",
    ),
    Case("pc2 without base mesh", lambda d: _cache_pair(d, "anim.pc2", "pc2"), "give the base mesh"),
    Case(
        "pc2 base with other vertex count",
        lambda d: (_cache_pair(d, "anim.pc2", "pc2"), _write(d / "anim.obj", TRI + "f 1 2 3\n"))[0],
        "cache has 16 points, the base mesh anim.obj has 3",
    ),
]

FOLDER_CASES = [
    Case("folder empty", lambda d: (d / "seq").mkdir() or d / "seq", "holds no mesh frames"),
    Case(
        "folder of hidden files only",
        lambda d: (
            (_write(d / "seq" / ".0.obj", TRI + "f 1 2 3\n"), _write(d / "seq" / "._1.obj", b"\0\x05\x16\x07"))[
                0
            ].parent
        ),
        "holds no mesh frames",
    ),
    Case(
        "folder of mixed formats",
        lambda d: (
            (
                _write(d / "seq" / "0.obj", TRI + "f 1 2 3\n"),
                _write(d / "seq" / "1.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"),
            )[0].parent
        ),
        "several formats",
    ),
]

ERROR_CASES = OBJ_CASES + PLY_CASES + STL_CASES + NPZ_CASES + USD_CASES + CACHE_CASES + FOLDER_CASES


def _made(case: Case, tmp_path: Path) -> tuple[Path, dict]:
    made = case.make(tmp_path)
    path, opts = made if isinstance(made, tuple) else (made, {})
    return path, {**case.options, **opts}


def _check_message(text: str, case: Case, path: Path) -> None:
    assert case.problem in text, text
    assert (case.file or path.name) in text, text
    if case.frame is not None:
        assert f"frame {case.frame}" in text, text


@pytest.mark.parametrize("case", ERROR_CASES, ids=[c.id for c in ERROR_CASES])
def test_reader_refuses_with_a_clear_error(case, tmp_path):
    path, opts = _made(case, tmp_path)
    before = tree_digest(tmp_path)
    with pytest.raises(InputError) as ei:
        open_sequence(path, **opts).validate_all()
    _check_message(str(ei.value), case, path)
    assert "\n" not in str(ei.value)
    assert tree_digest(tmp_path) == before


@pytest.mark.parametrize("case", ERROR_CASES, ids=[c.id for c in ERROR_CASES])
def test_info_command_exits_2_with_one_line(case, tmp_path, capsys):
    path, opts = _made(case, tmp_path)
    before = tree_digest(tmp_path)
    argv = ["info", str(path), "--all-frames"] + [a for k, v in opts.items() for a in (f"--{k}", str(v))]
    assert main(argv) == 2
    captured = capsys.readouterr()
    errors = [ln for ln in captured.err.splitlines() if not ln.startswith("warning:")]
    assert len(errors) == 1 and errors[0].startswith("aaquad info: error: "), captured.err
    assert "Traceback" not in captured.err
    _check_message(errors[0], case, path)
    assert captured.out == ""
    assert tree_digest(tmp_path) == before


# ----------------------------------------------------------------------------- inputs that must work


def _interleaved_obj(d: Path) -> Path:
    # negative indices count back from the vertices defined so far (OBJ), not from the file's total
    V, F = demo.grid(2, 2)
    lines = []
    for f in F:
        for v in V[f]:
            lines.append("v {} {} {}".format(*map(float, v)))
        lines.append("f -3 -2 -1")
    return _write(d / "soup.obj", "\n".join(lines) + "\n")


def _check_interleaved(seq) -> None:
    V, F = demo.grid(2, 2)
    assert seq.n_faces == F.shape[0] and seq.n_vertices == 3 * F.shape[0]
    np.testing.assert_allclose(seq.frame(0)[seq.faces], V[F])


def _hidden_beside_frames(d: Path) -> Path:
    _frames(d / "seq", FRAMES)
    _write(d / "seq" / ".hidden.obj", TRI + "f 1 2 3\n")
    _write(d / "seq" / "._0.obj", b"\0\x05\x16\x07\0\2\0\0Mac OS X")  # a macOS resource fork
    return d / "seq"


def _equal(a, b) -> None:
    assert a == b


VALID_CASES = [
    ("obj negative indices interleaved", _interleaved_obj, _check_interleaved),
    (
        "obj negative indices after all vertices",
        lambda d: _write(d / "m.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf -4 -3 -2\nf -4 -2 -1\n"),
        lambda s: np.testing.assert_array_equal(s.faces, [[0, 1, 2], [0, 2, 3]]),
    ),
    ("hidden files are not frames", _hidden_beside_frames, lambda s: _equal(s.frame_names, ["0", "1", "2"])),
    (
        "stl frames in the same order",
        lambda d: _stl_frames(d / "seq"),
        lambda s: np.testing.assert_allclose(s.frame(2)[s.faces], FRAMES[2][F0], atol=1e-6),
    ),
    (
        "npz integral float faces",
        lambda d: _npz(d / "ok.npz", V=FRAMES, F=F0.astype(float)),
        lambda s: np.testing.assert_array_equal(s.faces, F0),
    ),
    (
        "ply ascii with comments",
        lambda d: _write(d / "ok.ply", _ply("ascii", "comment made by hand\n", b"0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")),
        lambda s: np.testing.assert_array_equal(s.faces, [[0, 1, 2]]),
    ),
]


@pytest.mark.parametrize("make, check", [c[1:] for c in VALID_CASES], ids=[c[0] for c in VALID_CASES])
def test_valid_odd_input_is_read_correctly(make, check, tmp_path, capsys):
    path = make(tmp_path)
    before = tree_digest(tmp_path)
    seq = open_sequence(path)
    seq.validate_all()
    check(seq)
    assert main(["info", str(path), "--all-frames"]) == 0
    assert "Traceback" not in capsys.readouterr().err
    assert tree_digest(tmp_path) == before


def test_frame_collapsed_to_a_point_is_warned_about(tmp_path, capsys):
    V = FRAMES.copy()
    V[1] = [0.3, 0.3, 0.3]
    path = _npz(tmp_path / "collapse.npz", V=V, F=F0)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        open_sequence(path).validate_all()
    texts = [str(w.message) for w in rec if issubclass(w.category, InputWarning)]
    assert len(texts) == 1 and "frame 1" in texts[0] and "single point" in texts[0] and "collapse.npz" in texts[0]
    assert main(["info", str(path), "--all-frames"]) == 0
    err = capsys.readouterr().err
    assert "warning:" in err and "frame 1" in err and "single point" in err
