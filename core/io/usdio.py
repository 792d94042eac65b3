"""USD animation I/O through usd-core (``pxr``), imported only when used.

Reading takes the first ``UsdGeom.Mesh`` whose ``points`` are time-sampled (or the
prim given by path); each time sample is one frame. Writing produces one mesh whose
topology is written once and whose points are time-sampled per frame.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from .meshio import atomic_path


def _pxr():
    try:
        from pxr import Gf, Sdf, Usd, UsdGeom, Vt  # noqa: F401 - checks the package is whole
    except ImportError:  # pragma: no cover - usd-core is a dependency
        raise InputError("reading USD needs the usd-core package (pip install usd-core)") from None
    import pxr

    return pxr


def tf_reason(exc: BaseException) -> str:
    """The gist of a pxr (Tf) error in one line, without C++ function names and source lines.

    usd-core's messages read ``Error in 'pxrInternal_...::Func' at line N in file F : 'reason'``,
    one per line; the first reason is kept (paths in ``@...@`` / ``<...>`` shortened).
    """
    text = str(exc).strip()
    reasons = re.findall(r":\s*'(.*)'\s*$", text, flags=re.M)
    reason = reasons[0] if reasons else (text.splitlines() or ["unknown error"])[-1].strip()
    reason = re.sub(r"[<@]([^<>@]*/)?([^<>@/]+)[>@]", r"\2", reason)
    return reason[:200]


@dataclass
class UsdAnimation:
    """An animated mesh read from a USD stage.

    Attributes
    ----------
    prim_path : str
    polygons : list of int lists
        Faces as stored (faceVertexCounts / faceVertexIndices).
    times : (k,) float64
        Time codes of the frames.
    fps : float
        The stage's time codes per second.
    static : bool
        True for a mesh without time samples (one frame).
    path : str
        The file, named in errors.
    """

    prim_path: str
    polygons: list
    times: np.ndarray
    fps: float
    _stage: object
    _attr: Any  # a pxr Usd.Attribute
    static: bool = False
    path: str = ""

    def positions(self, i: int) -> np.ndarray:
        """Positions (n, 3) float64 of frame ``i``."""
        pxr = _pxr()
        val = self._attr.Get() if self.static else self._attr.Get(pxr.Usd.TimeCode(float(self.times[i])))
        arr = None if val is None else np.asarray(val, dtype=np.float64)
        if arr is None or arr.ndim != 2 or arr.shape[1] != 3:  # a blocked sample, or not 3D points
            raise InputError(
                f"mesh {self.prim_path} has no 3D points at time {float(self.times[i]):g}", self.path or None, i
            )
        return arr


def read_usd(path: str | Path, prim_path: str | None = None) -> UsdAnimation:
    """Open a USD file holding an animated mesh.

    Parameters
    ----------
    path : str or Path
        ``.usd``, ``.usda`` or ``.usdc``.
    prim_path : str, optional
        The mesh prim; default: the first mesh with time-sampled points (or, failing
        that, the first mesh, as a one-frame sequence).
    """
    pxr = _pxr()
    path = Path(path)
    if not path.exists():
        raise InputError("file not found", path)
    if path.is_dir():
        raise InputError("is a folder, expected a USD file", path)
    try:
        if path.stat().st_size == 0:
            raise InputError("file is empty", path)
        stage = pxr.Usd.Stage.Open(str(path))
    except InputError:
        raise
    except Exception as exc:  # pxr.Tf.ErrorException, several lines of C++ context
        raise InputError(f"not a valid USD file ({tf_reason(exc)})", path) from None
    if stage is None:
        raise InputError("cannot be opened as a USD stage", path)
    meshes = [p for p in stage.Traverse() if p.IsA(pxr.UsdGeom.Mesh)]
    if prim_path is not None:
        meshes = [p for p in meshes if str(p.GetPath()) == prim_path]
        if not meshes:
            raise InputError(f"has no UsdGeom.Mesh at {prim_path!r}", path)
    if not meshes:
        raise InputError("has no UsdGeom.Mesh prim", path)
    chosen = None
    for p in meshes:
        if pxr.UsdGeom.Mesh(p).GetPointsAttr().GetNumTimeSamples() > 0:
            chosen = p
            break
    chosen = chosen or meshes[0]
    mesh = pxr.UsdGeom.Mesh(chosen)
    where = f"mesh {chosen.GetPath()}"
    counts, indices = mesh.GetFaceVertexCountsAttr().Get(), mesh.GetFaceVertexIndicesAttr().Get()
    if counts is None or len(counts) == 0:
        raise InputError(f"{where} has no faces (faceVertexCounts is missing or empty)", path)
    if indices is None or len(indices) == 0:
        raise InputError(f"{where} has no faces (faceVertexIndices is missing or empty)", path)
    counts = np.asarray(counts, dtype=np.int64)
    indices = np.asarray(indices, dtype=np.int64)
    if indices.size != counts.sum():
        raise InputError(
            f"{where} has inconsistent faceVertexCounts/faceVertexIndices ({counts.sum()} corners "
            f"announced, {indices.size} given)",
            path,
        )
    if counts.min() < 3:
        raise InputError(
            f"{where} has {int((counts < 3).sum())} face(s) with fewer than 3 vertices "
            f"(first: face {int(np.argmax(counts < 3))})",
            path,
        )
    splits = np.cumsum(counts)[:-1]
    polygons = [c.tolist() for c in np.split(indices, splits)]
    attr = mesh.GetPointsAttr()
    samples = attr.GetTimeSamples()
    # a mesh without time samples is a one-frame sequence at the default time
    times = np.asarray(samples, dtype=np.float64) if samples else np.zeros(1)
    first = attr.Get(pxr.Usd.TimeCode(float(times[0]))) if samples else attr.Get()
    if first is None or len(first) == 0:
        raise InputError(f"{where} has no points", path)
    fps = float(stage.GetTimeCodesPerSecond() or 24.0)
    return UsdAnimation(str(chosen.GetPath()), polygons, times, fps, stage, attr, static=not samples, path=str(path))


def write_usd(
    path: str | Path,
    frames: Iterable[np.ndarray],
    polygons: np.ndarray | Sequence[Sequence[int]],
    n_frames: int,
    fps: float = 24.0,
    prim_path: str = "/aaquad/mesh",
    start: float = 1.0,
) -> None:
    """Write an animated mesh to USD atomically.

    Parameters
    ----------
    path : str or Path
        ``.usd``/``.usdc`` (binary) or ``.usda`` (text).
    frames : iterable of (n, 3) float arrays
        Positions per frame, streamed.
    polygons : (p, k) int array or list of int lists
        Faces (0-based), written once.
    n_frames : int
    fps : float
        Frames (time codes) per second.
    prim_path : str
    start : float
        Time code of the first frame.
    """
    pxr = _pxr()
    Usd, UsdGeom, Vt, Gf = pxr.Usd, pxr.UsdGeom, pxr.Vt, pxr.Gf
    if isinstance(polygons, np.ndarray):
        counts = np.full(polygons.shape[0], polygons.shape[1], dtype=np.int32)
        indices = polygons.reshape(-1).astype(np.int32)
    else:
        counts = np.array([len(p) for p in polygons], dtype=np.int32)
        indices = np.array([i for p in polygons for i in p], dtype=np.int32)
    with atomic_path(path) as tmp:
        tmp.unlink()  # CreateNew refuses an existing file
        stage = Usd.Stage.CreateNew(str(tmp))
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
        UsdGeom.SetStageMetersPerUnit(stage, 1.0)
        root = prim_path.rsplit("/", 1)[0] or "/"
        if root != "/":
            stage.SetDefaultPrim(UsdGeom.Xform.Define(stage, root).GetPrim())
        mesh = UsdGeom.Mesh.Define(stage, prim_path)
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(counts))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(indices))
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        pts = mesh.CreatePointsAttr()
        extent = mesh.CreateExtentAttr()
        count = 0
        for i, V in enumerate(frames):
            V32 = np.ascontiguousarray(V, dtype=np.float32)
            t = Usd.TimeCode(start + i)
            pts.Set(Vt.Vec3fArray.FromNumpy(V32), t)
            lo, hi = V32.min(0), V32.max(0)
            extent.Set(Vt.Vec3fArray([Gf.Vec3f(*lo.tolist()), Gf.Vec3f(*hi.tolist())]), t)
            count += 1
        if count != n_frames:
            raise ValueError(f"write_usd: got {count} frames, announced {n_frames}")
        stage.SetStartTimeCode(start)
        stage.SetEndTimeCode(start + max(n_frames - 1, 0))
        stage.SetTimeCodesPerSecond(fps)
        stage.SetFramesPerSecond(fps)
        stage.GetRootLayer().Save()
        del stage
