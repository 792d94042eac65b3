"""Reading and writing single triangle/polygon meshes: OBJ, OFF, PLY, STL.

Readers return a :class:`RawMesh` whose polygons are fan-triangulated, with the
triangle -> polygon mapping kept so that exports can reproduce the user's faces.
Every failure is raised as :class:`~core.errors.InputError` naming the file.

For sequences, :func:`read_positions` is the per-frame fast path: it parses only
vertex positions (for OBJ, with a compiled scanner) and checks that the frame's
connectivity equals the reference frame's through a hash of its face lines.
"""

from __future__ import annotations

import os
import struct
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError, SequenceMismatchError, UnsupportedFormatError
from ._objscan import scan_obj

MESH_EXTENSIONS = (".obj", ".off", ".ply", ".stl")


@dataclass(frozen=True)
class RawMesh:
    """A mesh as read from a file.

    Attributes
    ----------
    V : (n, 3) float64
        Vertex positions.
    F : (m, 3) int64
        Triangles (polygons fan-triangulated).
    face_map : (m,) int64
        Index of the input polygon each triangle comes from.
    n_polygons : int
        Number of faces in the file.
    layout : dict
        Format-specific facts used by :func:`read_positions` for later frames.
    """

    V: np.ndarray
    F: np.ndarray
    face_map: np.ndarray
    n_polygons: int
    layout: dict = field(default_factory=dict, compare=False)


# ----------------------------------------------------------------------------- helpers


def _read_bytes(path: Path) -> bytes:
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputError("file not found", path) from None
    except IsADirectoryError:
        raise InputError("is a folder, expected a mesh file", path) from None
    except OSError as exc:
        raise InputError(f"cannot be read ({exc.strerror or exc})", path) from None
    if not data.strip():
        raise InputError("file is empty", path)
    return data


def triangulate_polygons(polygons: list[list[int]] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fan-triangulate polygons, keeping which polygon each triangle comes from.

    Parameters
    ----------
    polygons : list of int lists, or (p, k) int array
        Vertex indices of each polygon (k >= 3).

    Returns
    -------
    F : (m, 3) int64
    face_map : (m,) int64
    """
    if isinstance(polygons, np.ndarray) and polygons.ndim == 2:
        p, k = polygons.shape
        if k == 3:
            return polygons.astype(np.int64, copy=True), np.arange(p, dtype=np.int64)
        fans = [np.stack([polygons[:, 0], polygons[:, j], polygons[:, j + 1]], axis=1) for j in range(1, k - 1)]
        F = np.stack(fans, axis=1).reshape(-1, 3)
        return F.astype(np.int64), np.repeat(np.arange(p, dtype=np.int64), k - 2)
    tris: list[tuple[int, int, int]] = []
    fmap: list[int] = []
    for pi, poly in enumerate(polygons):
        for j in range(1, len(poly) - 1):
            tris.append((poly[0], poly[j], poly[j + 1]))
            fmap.append(pi)
    F = np.array(tris, dtype=np.int64).reshape(-1, 3)
    return F, np.array(fmap, dtype=np.int64)


def _finish(path: Path, V: np.ndarray, polygons, layout: dict) -> RawMesh:
    V = np.ascontiguousarray(V, dtype=np.float64).reshape(-1, 3)
    if isinstance(polygons, np.ndarray):
        n_poly = polygons.shape[0]
    else:
        n_poly = len(polygons)
        bad = [i for i, p in enumerate(polygons) if len(p) < 3]
        if bad:
            raise InputError(f"{len(bad)} face(s) with fewer than 3 vertices (first: face {bad[0]})", path)
    F, fmap = triangulate_polygons(polygons)
    if V.shape[0] == 0:
        raise InputError("no vertices", path)
    if F.shape[0] == 0:
        raise InputError("no faces (a point cloud is not a mesh)", path)
    if F.min() < 0 or F.max() >= V.shape[0]:
        first = int(np.nonzero((F < 0) | (F >= V.shape[0]))[0][0])
        raise InputError(
            f"face {int(fmap[first])} refers to a vertex that does not exist "
            f"(indices must be in 1..{V.shape[0]} for OBJ, 0..{V.shape[0] - 1} otherwise)",
            path,
        )
    return RawMesh(V=V, F=F, face_map=fmap, n_polygons=n_poly, layout=layout)


# ----------------------------------------------------------------------------- OBJ


def _parse_obj_faces(lines: list[bytes], vertices_before: np.ndarray, path: Path):
    """Faces of an OBJ file: 'f a b c', 'f a/t/n ...', negative (relative) indices.

    A negative index counts back from the vertices defined *before* its face line (as
    the OBJ format defines it), so ``vertices_before[i]`` is the number of ``v`` lines
    above face line ``i``.
    """
    if not lines:
        return []
    simple = all(b"/" not in ln for ln in lines[:64]) and all(b"/" not in ln for ln in lines[-64:])
    if simple:
        try:
            toks = [ln.split() for ln in lines]
            if all(len(t) == 4 for t in toks):
                arr = np.array([t[1:] for t in toks], dtype=np.int64)
                if not (arr == 0).any():
                    return np.where(arr < 0, arr + vertices_before[:, None], arr - 1)
        except ValueError:
            pass
    polys: list[list[int]] = []
    for li, ln in enumerate(lines):
        idx = []
        before = int(vertices_before[li])
        for tok in ln.split()[1:]:
            head = tok.split(b"/", 1)[0]
            try:
                k = int(head)
            except ValueError:
                raise InputError(
                    f"face line {li + 1} has an unreadable vertex index {tok.decode(errors='replace')!r}", path
                ) from None
            if k == 0:
                raise InputError(f"face line {li + 1} uses index 0 (OBJ indices start at 1)", path)
            idx.append(k - 1 if k > 0 else before + k)
        polys.append(idx)
    return polys


def _parse_obj_vertices_exact(lines: list[bytes], path: Path) -> np.ndarray:
    out = np.empty((len(lines), 3))
    for i, ln in enumerate(lines):
        toks = ln.split()
        if len(toks) < 4:
            raise InputError(f"vertex {i + 1} has fewer than 3 coordinates", path)
        try:
            out[i] = [float(toks[1]), float(toks[2]), float(toks[3])]
        except ValueError:
            raise InputError(
                f"vertex {i + 1} has an unreadable coordinate in {ln.decode(errors='replace').strip()!r}", path
            ) from None
    return out


def read_obj(path: str | Path) -> RawMesh:
    """Read a Wavefront OBJ file (``v`` and ``f`` lines; the rest is ignored)."""
    path = Path(path)
    data = _read_bytes(path)
    V, n_face_lines, face_hash = scan_obj(data)
    lines = data.split(b"\n")
    flines, vlines, before = [], [], []
    for ln in lines:
        key = ln.lstrip()[:2]
        if key in (b"v ", b"v\t"):
            vlines.append(ln)
        elif key in (b"f ", b"f\t"):
            flines.append(ln.strip())
            before.append(len(vlines))
    if V is None:
        V = _parse_obj_vertices_exact(vlines, path)
    polys = _parse_obj_faces(flines, np.array(before, dtype=np.int64), path)
    layout = {"format": "obj", "n_vertices": V.shape[0], "n_face_lines": n_face_lines, "face_hash": face_hash}
    return _finish(path, V, polys, layout)


# ----------------------------------------------------------------------------- OFF


def read_off(path: str | Path) -> RawMesh:
    """Read an OFF file (also COFF/NOFF/CNOFF: extra per-vertex columns ignored)."""
    path = Path(path)
    data = _read_bytes(path)
    lines = [ln.split(b"#", 1)[0].strip() for ln in data.split(b"\n")]
    lines = [ln for ln in lines if ln]
    if not lines or not lines[0].split()[0].endswith(b"OFF"):
        raise InputError("not an OFF file (missing 'OFF' header)", path)
    head = lines[0].split()[1:]
    body = lines[1:]
    if len(head) < 2:
        if not body:
            raise InputError("OFF header has no vertex and face counts", path)
        head = body[0].split()
        body = body[1:]
    try:
        nv, nf = int(head[0]), int(head[1])
    except (ValueError, IndexError):
        raise InputError("OFF header counts are unreadable", path) from None
    if len(body) < nv + nf:
        raise InputError(
            f"OFF file is truncated: header announces {nv} vertices and {nf} faces, found {len(body)} data lines", path
        )
    try:
        V = np.array([ln.split()[:3] for ln in body[:nv]], dtype=np.float64)
    except ValueError:
        raise InputError("OFF vertex lines are unreadable", path) from None
    if V.shape != (nv, 3):
        raise InputError("an OFF vertex line has fewer than 3 coordinates", path)
    polys = []
    for li, ln in enumerate(body[nv : nv + nf]):
        toks = ln.split()
        try:
            k = int(toks[0])
            idx = [int(t) for t in toks[1 : 1 + k]]
        except (ValueError, IndexError):
            raise InputError(f"OFF face {li} is unreadable", path) from None
        if len(idx) != k:
            raise InputError(f"OFF face {li} announces {k} vertices but lists {len(idx)}", path)
        polys.append(idx)
    return _finish(path, V, polys, {"format": "off", "n_vertices": nv})


# ----------------------------------------------------------------------------- PLY

_PLY_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}


def _ply_header(data: bytes, path: Path) -> tuple[str, list[dict], int]:
    """Format, elements (name, count, properties) and body offset of a PLY file."""
    if not data.startswith(b"ply"):
        raise InputError("not a PLY file (missing 'ply' magic)", path)
    end = data.find(b"end_header")
    if end < 0:
        raise InputError("PLY header has no 'end_header'", path)
    nl = data.find(b"\n", end)
    body_start = len(data) if nl < 0 else nl + 1
    header = data[:end].decode("ascii", errors="replace").splitlines()
    fmt = None
    elements: list[dict] = []
    for li, ln in enumerate(header[1:], start=2):
        toks = ln.split()
        if not toks or toks[0] in ("comment", "obj_info"):
            continue
        if toks[0] == "format":
            fmt = toks[1] if len(toks) > 1 else None
        elif toks[0] == "element":
            if len(toks) != 3:
                raise InputError(f"PLY header line {li} {ln.strip()!r}: expected 'element NAME COUNT'", path)
            try:
                count = int(toks[2])
            except ValueError:
                raise InputError(
                    f"PLY header line {li}: element {toks[1]!r} has a count {toks[2]!r} that is not an integer", path
                ) from None
            if count < 0:
                raise InputError(f"PLY header line {li}: element {toks[1]!r} has a negative count {count}", path)
            elements.append({"name": toks[1], "count": count, "props": []})
        elif toks[0] == "property":
            if not elements:
                raise InputError(f"PLY header line {li}: a property before any element", path)
            if len(toks) >= 2 and toks[1] == "list":
                if len(toks) != 5:
                    raise InputError(
                        f"PLY header line {li} {ln.strip()!r}: expected 'property list COUNT_TYPE INDEX_TYPE NAME'",
                        path,
                    )
                elements[-1]["props"].append(("list", toks[4], _PLY_TYPES.get(toks[2]), _PLY_TYPES.get(toks[3])))
            else:
                if len(toks) != 3:
                    raise InputError(f"PLY header line {li} {ln.strip()!r}: expected 'property TYPE NAME'", path)
                elements[-1]["props"].append(("scalar", toks[2], _PLY_TYPES.get(toks[1]), None))
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise InputError(f"unsupported PLY format {fmt!r}", path)
    for el in elements:
        for kind, name, t1, t2 in el["props"]:
            if t1 is None or (kind == "list" and t2 is None):
                raise InputError(f"PLY property {name!r} of element {el['name']!r} has an unknown type", path)
            if kind == "list" and (t1[0] == "f" or t2[0] == "f"):
                raise InputError(f"PLY list property {name!r} of element {el['name']!r} has a non-integer type", path)
    return fmt, elements, body_start


def _ply_ascii(tokens: list[bytes], elements: list[dict], path: Path):
    V = polys = None
    pos = 0

    def take(k: int, el: dict) -> list[bytes]:
        nonlocal pos
        if pos + k > len(tokens):
            raise InputError(
                f"PLY file is truncated in element {el['name']!r} (the header announces {el['count']})", path
            )
        out = tokens[pos : pos + k]
        pos += k
        return out

    def count_of(tok: bytes, el: dict) -> int:
        try:
            k = int(tok)
        except ValueError:
            raise InputError(f"PLY element {el['name']!r} has an unreadable list length {tok[:20]!r}", path) from None
        if k < 0:
            raise InputError(f"PLY element {el['name']!r} has a negative list length {k}", path)
        return k

    for el in elements:
        if el["name"] == "vertex":
            names = [p[1] for p in el["props"]]
            if any(p[0] == "list" for p in el["props"]):
                raise InputError("PLY vertex element with list properties is not supported", path)
            w = len(names)
            try:
                block = np.array(take(w * el["count"], el), dtype=np.float64).reshape(el["count"], w)
            except ValueError:
                raise InputError("PLY vertex values are unreadable (not numbers)", path) from None
            try:
                V = block[:, [names.index("x"), names.index("y"), names.index("z")]]
            except ValueError:
                raise InputError("PLY vertex element lacks x, y or z", path) from None
            continue
        is_face = el["name"] == "face"
        faces = []
        for fi in range(el["count"]):
            face = None
            for kind, name, _, _ in el["props"]:
                if kind == "list":
                    vals = take(count_of(take(1, el)[0], el), el)
                    if is_face and name in ("vertex_indices", "vertex_index"):
                        try:
                            face = [int(t) for t in vals]
                        except ValueError:
                            raise InputError(f"PLY face {fi} has an unreadable vertex index", path) from None
                else:
                    take(1, el)
            faces.append(face or [])
        if is_face:
            polys = faces
    return V, polys


def _ply_binary(buf: memoryview, elements: list[dict], endian: str, path: Path):
    V = polys = None
    off = 0

    def truncated(el: dict) -> InputError:
        return InputError(
            f"PLY file is truncated in element {el['name']!r} (the header announces {el['count']}; "
            f"the data ends after {len(buf)} bytes)",
            path,
        )

    for el in elements:
        props = el["props"]
        if all(p[0] == "scalar" for p in props):
            dt = np.dtype([(p[1], endian + p[2]) for p in props])
            size = dt.itemsize * el["count"]
            if off + size > len(buf):
                raise truncated(el)
            arr = np.frombuffer(buf[off : off + size], dtype=dt)
            off += size
            if el["name"] == "vertex":
                try:
                    V = np.stack([arr["x"], arr["y"], arr["z"]], axis=1).astype(np.float64)
                except ValueError:
                    raise InputError("PLY vertex element lacks x, y or z", path) from None
            continue
        if el["name"] != "face":
            raise InputError(f"PLY element {el['name']!r} with list properties is not supported", path)
        polys = []
        for fi in range(el["count"]):
            face = None
            for kind, name, t1, t2 in props:
                cdt = np.dtype(endian + t1)
                if off + cdt.itemsize > len(buf):
                    raise truncated(el)
                if kind != "list":
                    off += cdt.itemsize
                    continue
                k = int(np.frombuffer(buf[off : off + cdt.itemsize], dtype=cdt)[0])
                off += cdt.itemsize
                if k < 0:
                    raise InputError(f"PLY face {fi} has a negative vertex count {k}", path)
                idt = np.dtype(endian + t2)
                if off + k * idt.itemsize > len(buf):
                    raise truncated(el)
                vals = np.frombuffer(buf[off : off + k * idt.itemsize], dtype=idt)
                off += k * idt.itemsize
                if name in ("vertex_indices", "vertex_index"):
                    face = vals.tolist()
            polys.append(face or [])
    return V, polys


def read_ply(path: str | Path) -> RawMesh:
    """Read a PLY file, ASCII or binary (either endianness)."""
    path = Path(path)
    data = _read_bytes(path)
    fmt, elements, body_start = _ply_header(data, path)
    if fmt == "ascii":
        V, polys = _ply_ascii(data[body_start:].split(), elements, path)
    else:
        endian = "<" if fmt == "binary_little_endian" else ">"
        V, polys = _ply_binary(memoryview(data)[body_start:], elements, endian, path)
    if V is None:
        raise InputError("PLY file has no vertex element", path)
    if polys is None:
        raise InputError("PLY file has no face element (a point cloud is not a mesh)", path)
    return _finish(path, V, polys, {"format": "ply", "n_vertices": V.shape[0]})


# ----------------------------------------------------------------------------- STL


def _stl_soup(path: Path) -> np.ndarray:
    """Corner positions (3 m, 3) of a binary or ASCII STL file."""
    data = _read_bytes(path)
    if len(data) >= 84:
        (count,) = struct.unpack("<I", data[80:84])
        if 84 + 50 * count == len(data):
            rec = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
            return np.frombuffer(data, dtype=rec, count=count, offset=84)["v"].reshape(-1, 3).astype(np.float64)
    if not data.lstrip().startswith(b"solid"):
        if len(data) >= 84:
            (count,) = struct.unpack("<I", data[80:84])
            if 84 + 50 * count > len(data):
                raise InputError(
                    f"not an STL file, or a truncated binary one: its header announces {count} "
                    f"triangles ({84 + 50 * count} bytes), the file has {len(data)} bytes",
                    path,
                )
        raise InputError("not an STL file (neither binary nor ASCII 'solid')", path)
    vals = [ln.split()[1:4] for ln in data.split(b"\n") if ln.strip().startswith(b"vertex")]
    try:
        soup = np.array(vals, dtype=np.float64).reshape(-1, 3)
    except ValueError:
        raise InputError("ASCII STL vertex lines are unreadable", path) from None
    if soup.shape[0] % 3:
        raise InputError("ASCII STL facets do not all have 3 vertices", path)
    return soup


def read_stl(path: str | Path) -> RawMesh:
    """Read an STL file (binary or ASCII); corners at equal positions are merged."""
    path = Path(path)
    soup = _stl_soup(path)
    if soup.shape[0] == 0:
        raise InputError("STL file has no facets", path)
    # STL stores triangle soups: merge exactly equal corners. Frame 0 decides the
    # topology; later frames reuse its merge map (see read_positions).
    _, first, inverse = np.unique(soup, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    V = soup[first[order]]
    F = rank[inverse.reshape(-1)].reshape(-1, 3)
    return _finish(path, V, F, {"format": "stl", "n_vertices": V.shape[0], "corner_source": first[order]})


# ----------------------------------------------------------------------------- dispatch

_READERS = {".obj": read_obj, ".off": read_off, ".ply": read_ply, ".stl": read_stl}


def read_mesh(path: str | Path) -> RawMesh:
    """Read a mesh file of any supported format (by extension).

    Parameters
    ----------
    path : str or Path
        ``.obj``, ``.off``, ``.ply`` or ``.stl``.

    Returns
    -------
    RawMesh
    """
    path = Path(path)
    reader = _READERS.get(path.suffix.lower())
    if reader is None:
        raise UnsupportedFormatError(
            f"unsupported mesh extension {path.suffix!r} (supported: {', '.join(MESH_EXTENSIONS)})", path
        )
    try:
        return reader(path)
    except InputError:
        raise
    except (ValueError, IndexError, struct.error, UnicodeDecodeError) as exc:
        raise InputError(f"cannot be parsed as {path.suffix.lstrip('.').upper()} ({exc})", path) from None


def read_positions(path: str | Path, reference: RawMesh, frame: int | None = None) -> np.ndarray:
    """Vertex positions of a later frame whose connectivity must equal ``reference``'s.

    Parameters
    ----------
    path : str or Path
        The frame's file, of the same format as the reference frame.
    reference : RawMesh
        The reference frame as returned by :func:`read_mesh`.
    frame : int, optional
        Frame index, for error messages.

    Returns
    -------
    V : (n, 3) float64

    Raises
    ------
    SequenceMismatchError
        When the vertex count or the face list differs from the reference frame's.
    """
    try:
        return _read_positions(Path(path), reference, frame)
    except InputError as exc:
        if exc.frame is None and frame is not None:  # a reader's error: name the frame too
            raise type(exc)(exc.problem, exc.path, frame) from None
        raise


def _read_positions(path: Path, reference: RawMesh, frame: int | None) -> np.ndarray:
    lay = reference.layout
    n = reference.V.shape[0]
    if lay.get("format") == "obj" and path.suffix.lower() == ".obj":
        data = _read_bytes(path)
        V, nfl, h = scan_obj(data, n)
        if V is not None and nfl == lay["n_face_lines"] and h == lay["face_hash"]:
            return V
        # Slow path: parse fully, then say precisely what differs.
    if lay.get("format") == "stl" and path.suffix.lower() == ".stl":
        soup = _stl_soup(path)
        if soup.shape[0] != reference.F.shape[0] * 3:
            raise SequenceMismatchError(
                f"has {soup.shape[0] // 3} triangles, the reference frame has {reference.F.shape[0]}", path, frame
            )
        V = soup[lay["corner_source"]]
        # STL repeats each vertex in every triangle using it: the frame's corners must
        # fall where frame 0's merge map puts them, else its triangles are in another
        # order (or are other triangles) and the positions would be scrambled
        same = np.all(soup == V[reference.F.reshape(-1)], axis=1)
        if not same.all() and np.isfinite(soup).all():  # NaN is reported as such by the caller
            bad = int(np.argmin(same)) // 3
            raise SequenceMismatchError(
                f"its triangles are not those of the reference frame in the same order (first difference at "
                f"triangle {bad}): STL frames must list the same triangles in the same order",
                path,
                frame,
            )
        return V
    mesh = read_mesh(path)
    if mesh.V.shape[0] != n:
        raise SequenceMismatchError(
            f"has {mesh.V.shape[0]} vertices, the reference frame has {n} (every frame must share vertices and faces)",
            path,
            frame,
        )
    if mesh.F.shape != reference.F.shape or not np.array_equal(mesh.F, reference.F):
        if mesh.F.shape != reference.F.shape:
            what = f"has {mesh.F.shape[0]} triangles, the reference frame has {reference.F.shape[0]}"
        else:
            first = int(np.nonzero(np.any(mesh.F != reference.F, axis=1))[0][0])
            what = f"face list differs from the reference frame's (first at triangle {first})"
        raise SequenceMismatchError(what, path, frame)
    return mesh.V


# ----------------------------------------------------------------------------- writing


def current_umask() -> int:
    """The process's umask, read without changing it where the system allows."""
    try:  # Linux: os.umask would have to set it to read it, racing other threads' file creation
        with open("/proc/self/status", "rb") as fh:
            for ln in fh:
                if ln.startswith(b"Umask:"):
                    return int(ln.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def default_file_mode() -> int:
    """Mode of a new file under the current umask (``0o666 & ~umask``).

    Temporary files are created 0600; outputs get this mode before they are renamed
    into place, so that they are as readable as any other file the user creates.
    """
    return 0o666 & ~current_umask()


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename.

    A reader never sees a half-written file, an existing file is replaced only once
    the new content is complete, and the file gets the umask's default mode.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), default_file_mode())
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


class atomic_path:
    """Context manager yielding a temporary path that is renamed onto ``path`` on success.

    For writers that insist on a file name (numpy's savez, usd-core). The file gets
    the umask's default mode; on failure (or Ctrl-C) the temporary file is removed.
    """

    def __init__(self, path: str | Path, suffix: str | None = None):
        self.path = Path(path)
        self.suffix = suffix if suffix is not None else self.path.suffix

    def __enter__(self) -> Path:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.stem}.", suffix=".tmp" + self.suffix, dir=self.path.parent)
        os.close(fd)
        self.tmp = Path(tmp)
        return self.tmp

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None:
                # the writer may have replaced the file (usd-core does): set the mode last
                os.chmod(self.tmp, default_file_mode())
                os.replace(self.tmp, self.path)
        finally:
            if self.tmp.exists():
                self.tmp.unlink()


def format_obj(V: np.ndarray, faces: np.ndarray | list, header: str = "") -> bytes:
    """OBJ text of a mesh.

    Parameters
    ----------
    V : (n, 3) float
    faces : (m, k) int array or list of int lists (0-based; any polygon size)
    header : str
        Comment written at the top.
    """
    parts = []
    if header:
        parts.append("".join(f"# {ln}\n" for ln in header.splitlines()))
    V = np.asarray(V, dtype=np.float64)
    parts.append("".join(f"v {x:.9g} {y:.9g} {z:.9g}\n" for x, y, z in V))
    if isinstance(faces, np.ndarray):
        fa = faces + 1
        fmt = "f" + " %d" * fa.shape[1]
        parts.append("\n".join(fmt % tuple(r) for r in fa.tolist()) + "\n")
    else:
        parts.append("".join("f " + " ".join(str(i + 1) for i in f) + "\n" for f in faces))
    return "".join(parts).encode()


def write_obj(path: str | Path, V: np.ndarray, faces: np.ndarray | list, header: str = "") -> None:
    """Write an OBJ file atomically (see :func:`format_obj`)."""
    atomic_write_bytes(path, format_obj(V, faces, header))
