"""Animated mesh sequences: many frames, one connectivity.

:func:`open_sequence` reads a folder of frames (OBJ/PLY/OFF/STL), a ``.npz`` with
``V`` (k, n, 3) and ``F`` (m, 3), a USD file with time-sampled points, or a PC2/MDD
point cache with a base mesh. The result, a :class:`MeshSequence`, holds the faces
and reads frames on demand, so a long animation is never in memory whole.

Frame 0 of the (selected) sequence is validated fully when it is opened; every frame
read later is checked for vertex count, connectivity and finite coordinates, and a
problem is raised as an :class:`~core.errors.InputError` naming the file and frame.
"""

from __future__ import annotations

import glob as _glob
import re
import threading
import warnings
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

import numpy as np
from numpy.typing import DTypeLike

from ..errors import InputError, InputWarning, MeshValidationError, SequenceMismatchError, UnsupportedFormatError
from ..progress import Progress, as_progress
from .caches import read_mdd, read_pc2
from .meshio import MESH_EXTENSIONS, read_mesh, read_positions, triangulate_polygons
from .repair import repair_topology
from .usdio import read_usd, tf_reason
from .validation import MeshInfo, check_finite, check_mesh

CACHE_EXTENSIONS = (".pc2", ".mdd")
#: Largest coordinate magnitude accepted: beyond it products of squared lengths (the
#: analysis' Gram determinants) overflow double precision and the float32 caches
#: (PC2, MDD, USD) cannot hold the positions.
MAX_COORDINATE = 1e38
SEQUENCE_KINDS = ("folder", "npz", "usd", "pc2", "mdd", "mesh", "arrays")
#: Frames read from files are kept in memory up to this many bytes per sequence
#: (48 frames of an 85K-face mesh take 16 MB)
FRAME_CACHE_BYTES = 512 * 2**20


def natural_key(name: str) -> list:
    """Sort key putting ``2.obj`` before ``10.obj``."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


def parse_frame_range(text: str | None) -> slice | None:
    """Parse ``START:STOP[:STEP]`` (Python slice syntax, any part may be empty).

    ``"5"`` alone selects the single frame 5.
    """
    if text is None or text == "":
        return None
    parts = text.split(":")
    if len(parts) > 3:
        raise InputError(f"frame range {text!r}: expected START:STOP[:STEP]")
    try:
        nums = [int(p) if p.strip() else None for p in parts]
    except ValueError:
        raise InputError(f"frame range {text!r}: START, STOP and STEP must be integers") from None
    if len(nums) == 1:
        if nums[0] is None:
            return None
        return slice(nums[0], nums[0] + 1 if nums[0] != -1 else None)
    if len(nums) == 3 and nums[2] is not None and nums[2] <= 0:
        raise InputError(f"frame range {text!r}: STEP must be positive")
    return slice(*nums)


class MeshSequence:
    """Frames of an animated triangle mesh with one connectivity.

    Use :func:`open_sequence` or :meth:`from_arrays` to make one.

    Attributes
    ----------
    faces : (m, 3) int64
        Triangles (input polygons fan-triangulated).
    face_map : (m,) int64
        Input polygon of each triangle.
    n_polygons : int
        Faces in the input.
    frame_names : list of str
    source : str
        What the sequence was read from.
    kind : str
        One of ``SEQUENCE_KINDS``.
    fps : float
        Frame rate (from USD, else 24).
    input_paths : list of str
        The files and folders the sequence is read from (empty for generated ones):
        outputs must not overwrite, delete or mix with them.
    n_vertices : int
        Vertices of every frame: the input's, plus one per extra fan of faces at a
        non-manifold vertex (:mod:`core.io.repair`; the copies move with it).
    repair : str
        The connectivity repairs made on reading (:mod:`core.io.repair`), in words;
        empty when none was needed.
    """

    def __init__(
        self,
        faces: np.ndarray,
        frame_names: list[str],
        read_frame: Callable[[int], np.ndarray],
        n_vertices: int,
        *,
        source: str,
        kind: str,
        face_map: np.ndarray | None = None,
        n_polygons: int | None = None,
        frame_paths: list[str] | None = None,
        fps: float = 24.0,
        first_frame: np.ndarray | None = None,
        input_paths: list[str] | None = None,
        checked: bool = False,
        cache: bool = True,
    ):
        self.faces = np.ascontiguousarray(faces, dtype=np.int64)
        self.faces.setflags(write=False)
        self.face_map = (
            np.arange(self.faces.shape[0], dtype=np.int64) if face_map is None else np.asarray(face_map, dtype=np.int64)
        )
        self.n_polygons = int(self.faces.shape[0] if n_polygons is None else n_polygons)
        self.frame_names = list(frame_names)
        self.frame_paths = frame_paths
        self.source = source
        self.kind = kind
        self.fps = float(fps)
        self._n_read = int(n_vertices)  # vertices of a frame as read
        self._vertex_map: np.ndarray | None = None
        self.repair = ""
        if not checked:
            # connectivity defects with a fix that is the same on every frame
            fix = repair_topology(self.faces, self._n_read)
            if fix is not None:
                self.faces = np.ascontiguousarray(fix.faces, dtype=np.int64)
                self.faces.setflags(write=False)
                self.face_map = self.face_map[fix.kept]
                self._vertex_map = fix.vertex_map if fix.split else None
                self.repair = fix.describe()
                warnings.warn(f"{source}: {self.repair}", InputWarning, stacklevel=3)
        self.n_vertices = self._n_read if self._vertex_map is None else int(self._vertex_map.size)
        self._read = read_frame
        self._first = None if first_frame is None else np.array(first_frame, dtype=np.float64)
        self._info: MeshInfo | None = None
        self.input_paths = list(input_paths or [])
        # a selection reads through its parent, which has checked the frame already
        self._checked = checked
        self._collapse_warned: set[int] = set()
        self._values_checked: set[int] = set()
        # frames read so far, kept while they fit in FRAME_CACHE_BYTES: the stages
        # stream the frames several times (analysis, curvature, metric, optimisation)
        self._cache: dict[int, np.ndarray] = {}
        self._cached_bytes = 0
        self._cache_limit = FRAME_CACHE_BYTES if cache else 0
        # stages read frames from two threads at once (the metric and the curvature);
        # a reader may keep one open file between frames
        self._read_lock = threading.RLock()

    # -------------------------------------------------------------- basic facts
    @property
    def n_frames(self) -> int:
        return len(self.frame_names)

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    def __len__(self) -> int:
        return self.n_frames

    def __repr__(self) -> str:
        return (
            f"MeshSequence({self.source!r}, kind={self.kind}, frames={self.n_frames}, "
            f"vertices={self.n_vertices}, faces={self.n_faces})"
        )

    def _where(self, i: int) -> str:
        if self.frame_paths is not None:
            return self.frame_paths[i]
        return self.source

    # -------------------------------------------------------------- frames
    def frame(self, i: int) -> np.ndarray:
        """Vertex positions of frame ``i``, a new (n, 3) float64 array.

        Raises
        ------
        InputError
            When the frame cannot be read, has another vertex count or connectivity,
            or holds NaN/inf coordinates.
        """
        k = self.n_frames
        if not -k <= i < k:
            raise IndexError(f"frame {i} out of range (sequence has {k} frames)")
        i %= k
        hit = self._cache.get(i)
        if hit is not None:
            return hit.copy()
        with self._read_lock:
            return self._read_frame(i)

    def _read_frame(self, i: int) -> np.ndarray:
        """:meth:`frame` for a frame not in the cache (under the read lock)."""
        hit = self._cache.get(i)  # read meanwhile by another thread
        if hit is not None:
            return hit.copy()
        if i == 0 and self._first is not None:
            V = self._first.copy()
        else:
            V = np.array(self._read(i), dtype=np.float64)
            if V.ndim != 2 or V.shape != (self._n_read, 3):
                raise SequenceMismatchError(
                    f"has {V.size // 3 if V.ndim else 0} vertices, frame 0 has {self._n_read}", self._where(i), i
                )
        if self._vertex_map is not None:
            V = V[self._vertex_map]  # the split vertices' copies
        if not self._checked and i not in self._values_checked:
            self._check_values(V, i)
            if self.kind == "arrays":  # read-only copies: read again, they are the same
                self._values_checked.add(i)
        if i not in self._cache and self._cached_bytes + V.nbytes <= self._cache_limit:
            kept = V.copy()
            kept.setflags(write=False)
            self._cache[i] = kept
            self._cached_bytes += kept.nbytes
        return V

    def _check_values(self, V: np.ndarray, i: int) -> None:
        """NaN/inf and coordinates too large to compute with: errors; a frame collapsed to a point: a warning."""
        check_finite(V, self._where(i), i)
        if V.size == 0:
            return
        mag = np.abs(V)
        big = float(mag.max())
        if big > MAX_COORDINATE:
            row = int(np.argmax(mag.max(axis=1)))
            raise MeshValidationError(
                f"vertex {row} has a coordinate of {big:.3g}: beyond +-{MAX_COORDINATE:.0e} squared lengths and "
                "their products overflow (and float32 caches cannot hold it); rescale the model",
                self._where(i),
                i,
            )
        if i not in self._collapse_warned and float(np.ptp(V, axis=0).max()) <= 1e-9 * big:
            self._collapse_warned.add(i)
            warnings.warn(
                f"{self._where(i)}, frame {i}: all {V.shape[0]} vertices collapse to a single point; "
                "every face is degenerate there (its stretch is clamped to the singular value bounds)",
                InputWarning,
                stacklevel=3,
            )

    @property
    def rest(self) -> np.ndarray:
        """Positions of frame 0, (n, 3) float64."""
        return self.frame(0)

    def iter_frames(
        self, indices: Iterable[int] | None = None, progress: Progress | None = None
    ) -> Iterator[tuple[int, np.ndarray]]:
        """Yield ``(i, V)`` for the given frame indices (default: all), one at a time."""
        prog = as_progress(progress)
        idx = range(self.n_frames) if indices is None else list(indices)
        total = max(len(idx), 1)
        for j, i in enumerate(idx):
            prog.update("reading frames", j / total)
            yield i, self.frame(i)
        prog.update("reading frames", 1.0)

    def load_all(self, progress: Progress | None = None, dtype: DTypeLike = np.float64) -> np.ndarray:
        """All frames as one (k, n, 3) array (for display; the engine streams)."""
        out = np.empty((self.n_frames, self.n_vertices, 3), dtype=dtype)
        for i, V in self.iter_frames(progress=progress):
            out[i] = V
        return out

    def select(self, frames: slice | None) -> MeshSequence:
        """A sequence of a subset of the frames (``slice`` over frame indices)."""
        if frames is None:
            return self
        idx = list(range(self.n_frames))[frames]
        if not idx:
            raise InputError(f"frame selection {_slice_text(frames)} selects no frame of {self.n_frames}", self.source)
        parent = self
        return MeshSequence(
            self.faces,
            [self.frame_names[i] for i in idx],
            lambda j: parent.frame(idx[j]),
            self.n_vertices,
            source=self.source,
            kind=self.kind,
            face_map=self.face_map,
            n_polygons=self.n_polygons,
            frame_paths=None if self.frame_paths is None else [self.frame_paths[i] for i in idx],
            fps=self.fps,
            input_paths=self.input_paths,
            checked=True,
            cache=False,  # the parent keeps the frames
        )

    # -------------------------------------------------------------- validation
    def info(self) -> MeshInfo:
        """Topology and validity of frame 0 (cached; warnings issued once)."""
        if self._info is None:
            self._info = check_mesh(self.frame(0), self.faces, self._where(0), 0)
        return self._info

    def validate_all(self, progress: Progress | None = None) -> None:
        """Read every frame once: raises on the first bad frame."""
        for _ in self.iter_frames(progress=progress):
            pass

    # -------------------------------------------------------------- constructors
    @classmethod
    def from_arrays(
        cls,
        V: np.ndarray,
        F: np.ndarray,
        frame_names: list[str] | None = None,
        source: str = "<arrays>",
        fps: float = 24.0,
        validate: bool = True,
    ) -> MeshSequence:
        """A sequence from in-memory arrays ``V`` (k, n, 3) and ``F`` (m, 3) (copied)."""
        V = np.array(V, dtype=np.float64)
        if V.ndim == 2:
            V = V[None]
        if V.ndim != 3 or V.shape[2] != 3 or V.shape[0] == 0:
            raise InputError(f"vertex array has shape {V.shape}, expected (frames, n, 3)", source)
        F = _as_faces(F, source)
        names = frame_names or [f"frame {i}" for i in range(V.shape[0])]
        if len(names) != V.shape[0]:
            raise InputError(f"{len(names)} frame names for {V.shape[0]} frames", source)
        V.setflags(write=False)
        seq = cls(F, names, lambda i: V[i], V.shape[1], source=source, kind="arrays", fps=fps, cache=False)
        if validate:
            seq.info()
        return seq


def _slice_text(s: slice) -> str:
    return ":".join("" if x is None else str(x) for x in (s.start, s.stop, s.step))


def _as_faces(F, source) -> np.ndarray:
    F = np.asarray(F)
    if F.ndim != 2 or F.shape[1] != 3 or F.shape[0] == 0:
        raise InputError(f"face array has shape {F.shape}, expected (m, 3)", source)
    if not np.issubdtype(F.dtype, np.integer):
        if not np.all(np.mod(F, 1) == 0):
            raise InputError("face array holds non-integer indices", source)
    return F.astype(np.int64)


# ----------------------------------------------------------------------------- loaders


def open_sequence(
    path: str | Path,
    *,
    pattern: str | None = None,
    frames: slice | str | None = None,
    base: str | Path | None = None,
    prim: str | None = None,
    validate: bool = True,
) -> MeshSequence:
    """Open an animated mesh.

    Parameters
    ----------
    path : str or Path
        A folder of frame files, a ``.npz``, a ``.usd``/``.usda``/``.usdc``, a
        ``.pc2``/``.mdd`` cache (with ``base``), or a single mesh file (one frame).
    pattern : str, optional
        Glob pattern selecting the frame files in a folder (default: every file with
        a mesh extension; the folder must then hold one format only).
    frames : slice or str, optional
        Frame selection, e.g. ``"0:48:2"``.
    base : str or Path, optional
        Mesh giving the faces of a point cache; default: a mesh file of the same
        name beside the cache (``anim.pc2`` -> ``anim.obj``).
    prim : str, optional
        USD prim path of the mesh (default: the first animated mesh).
    validate : bool
        Validate frame 0's mesh now (errors raised, warnings issued).

    Returns
    -------
    MeshSequence
    """
    p = Path(path)
    if isinstance(frames, str):
        frames = parse_frame_range(frames)
    if not p.exists():
        raise InputError("no such file or folder", p)
    suffix = p.suffix.lower()
    if p.is_dir():
        seq = _open_folder(p, pattern, frames)
        frames = None  # applied while listing files
    elif suffix == ".npz":
        seq = _open_npz(p)
    elif suffix in (".usd", ".usda", ".usdc"):
        seq = _open_usd(p, prim)
    elif suffix in CACHE_EXTENSIONS:
        seq = _open_cache(p, base)
    elif suffix in MESH_EXTENSIONS:
        raw = read_mesh(p)
        seq = MeshSequence(
            raw.F,
            [p.name],
            lambda i: raw.V,
            raw.V.shape[0],
            source=str(p),
            kind="mesh",
            face_map=raw.face_map,
            n_polygons=raw.n_polygons,
            frame_paths=[str(p)],
        )
    else:
        raise UnsupportedFormatError(
            f"unsupported extension {p.suffix!r}: expected a folder of {'/'.join(MESH_EXTENSIONS)} frames, "
            ".npz, .usd/.usda/.usdc, or .pc2/.mdd with a base mesh",
            p,
        )
    seq.input_paths = [str(p), *seq.input_paths]  # a cache's base mesh is an input too
    seq = seq.select(frames)
    if validate:
        seq.info()
    return seq


def _open_folder(folder: Path, pattern: str | None, frames: slice | None) -> MeshSequence:
    if pattern:
        files = [Path(f) for f in _glob.glob(str(folder / pattern)) if Path(f).is_file()]
        if not files:
            raise InputError(f"no file matches the pattern {pattern!r}", folder)
    else:
        # hidden files are not frames: editors' backups, macOS resource forks ('._0001.obj')
        files = [
            f
            for f in folder.iterdir()
            if f.is_file() and f.suffix.lower() in MESH_EXTENSIONS and not f.name.startswith(".")
        ]
        if not files:
            raise InputError(f"folder holds no mesh frames ({', '.join(MESH_EXTENSIONS)})", folder)
        exts = sorted({f.suffix.lower() for f in files})
        if len(exts) > 1:
            counts = ", ".join(f"{e}: {sum(f.suffix.lower() == e for f in files)}" for e in exts)
            raise InputError(
                f"folder holds frames of several formats ({counts}); choose one with a pattern such as '*.obj'", folder
            )
    bad = [f for f in files if f.suffix.lower() not in MESH_EXTENSIONS]
    if bad:
        raise UnsupportedFormatError(f"unsupported frame file extension {bad[0].suffix!r}", bad[0])
    files.sort(key=lambda f: natural_key(f.name))
    if frames is not None:
        files = files[frames]
        if not files:
            raise InputError(f"frame selection {_slice_text(frames)} selects no frame", folder)
    raw0 = read_mesh(files[0])

    def read(i: int) -> np.ndarray:
        return read_positions(files[i], raw0, frame=i)

    return MeshSequence(
        raw0.F,
        [f.stem for f in files],
        read,
        raw0.V.shape[0],
        source=str(folder),
        kind="folder",
        face_map=raw0.face_map,
        n_polygons=raw0.n_polygons,
        frame_paths=[str(f) for f in files],
        first_frame=raw0.V,
    )


def _npz_array(data, key: str, path: Path) -> np.ndarray:
    """One array of an open .npz, with its dtype checked for numbers."""
    try:
        arr = data[key]
    except ValueError as exc:
        if "allow_pickle" in str(exc):
            raise InputError(
                f"array {key} holds Python objects (dtype object), expected numbers: save plain numeric arrays", path
            ) from None
        raise InputError(f"array {key} cannot be read ({exc})", path) from None
    except Exception as exc:  # a damaged archive: zipfile, zlib or EOF errors
        raise InputError(f"array {key} cannot be read (damaged archive: {exc})", path) from None
    kind = arr.dtype.kind
    if kind in "iuf":
        return arr
    what = {
        "c": "complex numbers",
        "U": "text",
        "S": "bytes",
        "b": "booleans",
        "O": "Python objects",
        "M": "dates",
        "m": "time spans",
    }.get(kind, "values that are not numbers")
    raise InputError(f"array {key} holds {what} (dtype {arr.dtype}), expected real numbers", path)


def _open_npz(path: Path) -> MeshSequence:
    try:
        with open(path, "rb") as fh:
            magic = fh.read(6)
    except OSError as exc:
        raise InputError(f"cannot be read ({exc.strerror or exc})", path) from None
    if not magic:
        raise InputError("file is empty", path)
    if magic.startswith(b"\x93NUMPY"):
        raise InputError(
            "cannot be read as .npz: it is a single .npy array; save V and F together with numpy.savez(path, V=V, F=F)",
            path,
        )
    if not magic.startswith(b"PK"):
        raise InputError(
            "cannot be read as .npz: not a zip archive (expected numpy.savez output with the arrays "
            "V (frames, n, 3) and F (m, 3))",
            path,
        )
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as exc:  # zipfile errors have many types
        raise InputError(f"cannot be read as .npz ({exc})", path) from None
    with data:
        missing = [k for k in ("V", "F") if k not in data.files]
        if missing:
            raise InputError(
                f"lacks the array(s) {', '.join(missing)} (expected V (k, n, 3) and F (m, 3); "
                f"has {', '.join(data.files) or 'none'})",
                path,
            )
        V = np.asarray(_npz_array(data, "V", path), dtype=np.float64)
        F = _npz_array(data, "F", path)
        try:
            names = [str(x) for x in data["names"].reshape(-1)] if "names" in data.files else None
        except Exception:  # names are only labels: unreadable ones fall back to numbers
            names = None
    if V.ndim == 2:
        V = V[None]
    if V.ndim != 3 or V.shape[2] != 3 or V.shape[0] == 0:
        raise InputError(f"array V has shape {V.shape}, expected (frames, n, 3)", path)
    if V.shape[1] == 0:
        raise InputError(f"array V has no vertices (shape {V.shape})", path)
    if F.ndim != 2 or F.shape[1] < 3:
        raise InputError(f"array F has shape {F.shape}, expected (m, 3)", path)
    if F.shape[0] == 0:
        raise InputError(f"array F has no faces (shape {F.shape}; a point cloud is not a mesh)", path)
    if F.dtype.kind == "f":
        frac = ~np.isfinite(F) | (F != np.round(F))
        if frac.any():
            row = int(np.nonzero(frac.any(axis=1))[0][0])
            raise InputError(f"array F holds non-integer vertex indices (first: face {row}, {F[row].tolist()})", path)
    n_polygons = F.shape[0]
    F, fmap = triangulate_polygons(F.astype(np.int64))
    if F.min() < 0 or F.max() >= V.shape[1]:
        row = int(fmap[np.nonzero(((F < 0) | (F >= V.shape[1])).any(axis=1))[0][0]])
        raise InputError(f"array F refers to vertices outside 0..{V.shape[1] - 1} (first: face {row})", path)
    names = names if names and len(names) == V.shape[0] else [f"{i}" for i in range(V.shape[0])]
    V.setflags(write=False)
    return MeshSequence(
        F, names, lambda i: V[i], V.shape[1], source=str(path), kind="npz", face_map=fmap, n_polygons=n_polygons
    )


def _open_usd(path: Path, prim: str | None) -> MeshSequence:
    try:
        anim = read_usd(path, prim)
        V0 = anim.positions(0)
    except InputError:
        raise
    except Exception as exc:  # pxr raises Tf errors of its own types
        raise InputError(f"cannot be read as USD ({tf_reason(exc)})", path) from None
    F, fmap = triangulate_polygons(anim.polygons)
    if F.size and (F.min() < 0 or F.max() >= V0.shape[0]):
        raise InputError(f"mesh {anim.prim_path} has face indices outside its {V0.shape[0]} points", path)
    names = [f"t={t:g}" for t in anim.times]
    return MeshSequence(
        F,
        names,
        anim.positions,
        V0.shape[0],
        source=str(path),
        kind="usd",
        face_map=fmap,
        n_polygons=len(anim.polygons),
        fps=anim.fps,
        first_frame=V0,
    )


def _open_cache(path: Path, base: str | Path | None) -> MeshSequence:
    if base is None:
        cands = [path.with_suffix(e) for e in MESH_EXTENSIONS if path.with_suffix(e).exists()]
        if not cands:
            raise InputError(
                f"a {path.suffix} cache holds no faces: give the base mesh (--base FILE), "
                f"or put {path.stem}.obj beside it",
                path,
            )
        base = cands[0]
    raw = read_mesh(base)
    cache = read_pc2(path) if path.suffix.lower() == ".pc2" else read_mdd(path)
    k, n, _ = cache.positions.shape
    if n != raw.V.shape[0]:
        raise SequenceMismatchError(
            f"cache has {n} points, the base mesh {Path(base).name} has {raw.V.shape[0]} vertices", path
        )
    names = [f"{t:g}" for t in cache.times]
    return MeshSequence(
        raw.F,
        names,
        lambda i: cache.positions[i],
        n,
        source=str(path),
        kind=path.suffix[1:].lower(),
        face_map=raw.face_map,
        n_polygons=raw.n_polygons,
        input_paths=[str(base)],
    )
