"""Writing the engine's results to files (always atomically: temporary file, then rename)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import __version__
from .meshio import atomic_path

TANGENT_BASIS_DOC = ("Per-face tangent basis: x = (b - a) / |b - a| with (a, b, c) the face's corners in the "
                     "reference frame, n = unit normal of (b - a) x (c - a), y = n x x. An angle theta is the "
                     "direction cos(theta) x + sin(theta) y; cross angles are defined modulo pi/2.")


def save_npz(path: str | Path, **arrays) -> None:
    """``np.savez_compressed`` through a temporary file and a rename."""
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez_compressed(tmp, **arrays)


def save_analysis(path: str | Path, res, seq=None) -> None:
    """Write an :class:`~core.analysis.AnalysisResult` to ``.npz``.

    Arrays: ``theta_bar`` (m,), ``direction`` (m, 3), ``stretch`` (m,) = s_t,
    ``weight`` (m,) = sum of s, ``consistency`` (m,), ``flagged`` (m,),
    ``degenerate`` (m,), ``basis_x``/``basis_y``/``normal`` (m, 3), ``faces`` (m, 3),
    ``frame_stretch`` (k, m) float32 when kept; scalars ``reference``, ``n_frames``,
    ``s_min``, ``s_max``; text ``tangent_basis``, ``source``, ``version``.
    """
    arrays = dict(
        theta_bar=res.theta_bar, direction=res.direction, stretch=res.stretch, weight=res.weight,
        consistency=res.consistency, flagged=res.flagged, degenerate=res.degenerate,
        basis_x=res.basis.x, basis_y=res.basis.y, normal=res.basis.n,
        reference=np.int64(res.reference), n_frames=np.int64(res.n_frames),
        s_min=np.float64(res.params.s_min), s_max=np.float64(res.params.s_max),
        tangent_basis=np.str_(TANGENT_BASIS_DOC), version=np.str_(__version__),
    )
    if seq is not None:
        arrays["faces"] = seq.faces
        arrays["source"] = np.str_(seq.source)
    if res.frame_stretch is not None:
        arrays["frame_stretch"] = res.frame_stretch
    save_npz(path, **arrays)
