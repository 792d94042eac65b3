"""Blender point caches: PC2 (little-endian) and MDD (big-endian).

PC2: ``b"POINTCACHE2\\0"``, int32 version (1), int32 points, float32 start frame,
float32 sample rate, int32 samples, then float32 xyz per point per sample.
MDD: int32 frames, int32 points, float32 time per frame, then float32 xyz per point
per frame, all big-endian.

Readers memory-map the file, so frames are read on demand and a long cache is never
held in memory whole.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from .meshio import atomic_path

PC2_MAGIC = b"POINTCACHE2\0"


@dataclass(frozen=True)
class PointCache:
    """A memory-mapped point cache.

    Attributes
    ----------
    positions : (k, n, 3) float32 memmap
    times : (k,) float64
        Frame times (MDD, seconds) or frame numbers (PC2: start + i * sample rate).
    """

    positions: np.ndarray
    times: np.ndarray


def _size(path: Path) -> int:
    try:
        if path.is_dir():
            raise InputError("is a folder, expected a point cache file", path)
        return path.stat().st_size
    except FileNotFoundError:
        raise InputError("file not found", path) from None
    except OSError as exc:
        raise InputError(f"cannot be read ({exc.strerror or exc})", path) from None


def _head(path: Path, n: int) -> bytes:
    try:
        with open(path, "rb") as fh:
            return fh.read(n)
    except OSError as exc:
        raise InputError(f"cannot be read ({exc.strerror or exc})", path) from None


def _looks_like_mdd(head: bytes, size: int) -> bool:
    """Whether a big-endian frames/points header accounts for the file's size exactly."""
    if len(head) < 8:
        return False
    k, n = struct.unpack(">ii", head[:8])
    return k > 0 and n > 0 and 8 + 4 * k + 12 * n * k == size


def read_pc2(path: str | Path) -> PointCache:
    """Open a PC2 cache; see the module docstring for the layout."""
    path = Path(path)
    size = _size(path)
    if size < 32:
        raise InputError("too short for a PC2 header", path)
    head = _head(path, 32)
    if head[:12] != PC2_MAGIC:
        hint = (
            ": it holds MDD data (big-endian frame and point counts); name it .mdd"
            if _looks_like_mdd(head, size)
            else ""
        )
        raise InputError(f"not a PC2 file (missing 'POINTCACHE2' magic){hint}", path)
    version, n, start, rate, k = struct.unpack("<iiffi", head[12:32])
    if version != 1:
        raise InputError(f"unsupported PC2 version {version} (expected 1)", path)
    if n <= 0 or k <= 0:
        raise InputError(f"PC2 header announces {n} points and {k} samples", path)
    need = 32 + 12 * n * k
    if size < need:
        raise InputError(f"PC2 file is truncated: {n} points x {k} samples need {need} bytes, file has {size}", path)
    pos = np.memmap(path, dtype="<f4", mode="r", offset=32, shape=(k, n, 3))
    rate = rate if rate > 0 else 1.0
    return PointCache(positions=pos, times=start + np.arange(k) * rate)


def read_mdd(path: str | Path) -> PointCache:
    """Open an MDD cache; see the module docstring for the layout."""
    path = Path(path)
    size = _size(path)
    if size < 8:
        raise InputError("too short for an MDD header", path)
    head = _head(path, 12)
    if head.startswith(PC2_MAGIC):
        raise InputError("not an MDD file: it holds PC2 data ('POINTCACHE2' header); name it .pc2", path)
    k, n = struct.unpack(">ii", head[:8])
    if n <= 0 or k <= 0:
        raise InputError(f"not an MDD file: its header announces {k} frames and {n} points", path)
    need = 8 + 4 * k + 12 * n * k
    if size < need:
        # MDD has no magic: a header that asks for far more than the file holds is not MDD at all
        what = "MDD file is truncated" if need <= 2 * size else "not an MDD file, or a truncated one"
        raise InputError(
            f"{what}: its header announces {k} frames x {n} points ({need} bytes), the file has {size} bytes", path
        )
    times = np.fromfile(path, dtype=">f4", count=k, offset=8).astype(np.float64)
    pos = np.memmap(path, dtype=">f4", mode="r", offset=8 + 4 * k, shape=(k, n, 3))
    return PointCache(positions=pos, times=times)


def write_pc2(
    path: str | Path, frames: Iterable[np.ndarray], n_points: int, n_frames: int, start: float = 0.0, rate: float = 1.0
) -> None:
    """Write a PC2 cache atomically.

    Parameters
    ----------
    path : str or Path
    frames : iterable of (n, 3) float arrays
        Exactly ``n_frames`` frames, streamed (never held together).
    n_points, n_frames : int
    start, rate : float
        Start frame and sample rate stored in the header.
    """
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(PC2_MAGIC + struct.pack("<iiffi", 1, n_points, start, rate, n_frames))
        count = 0
        for V in frames:
            fh.write(np.ascontiguousarray(V, dtype="<f4").reshape(n_points, 3).tobytes())
            count += 1
        if count != n_frames:
            raise ValueError(f"write_pc2: got {count} frames, announced {n_frames}")


def write_mdd(path: str | Path, frames: Iterable[np.ndarray], n_points: int, times: np.ndarray) -> None:
    """Write an MDD cache atomically; ``times`` (k,) gives one time per frame (seconds)."""
    times = np.asarray(times, dtype=np.float64)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(struct.pack(">ii", times.size, n_points))
        fh.write(times.astype(">f4").tobytes())
        count = 0
        for V in frames:
            fh.write(np.ascontiguousarray(V, dtype=">f4").reshape(n_points, 3).tobytes())
            count += 1
        if count != times.size:
            raise ValueError(f"write_mdd: got {count} frames, announced {times.size}")
