"""Writing the engine's results to files (always atomically: temporary file, then rename)."""
from __future__ import annotations

import json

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


def save_field(path: str | Path, res, analysis=None, seq=None) -> None:
    """Write a :class:`~core.field.FieldResult` to ``.npz``.

    Arrays: ``direction`` and ``direction2`` (m, 3) unit vectors (the cross's arms,
    in the reference faces' planes), ``theta`` (m,), ``singular_vertices`` (s,) and
    ``singular_index`` (s,) in quarter turns (+1 valence 3, -1 valence 5),
    ``boundary_singular_vertices``/``boundary_singular_index``, ``constrained_faces``
    (h,), ``constrained_angle`` (h,), ``constraint_source`` (h,) (1 boundary,
    2 curvature), ``period_jumps`` (ei,) with ``jump_edges`` (ei, 2) their vertex
    pairs, ``soft_weight`` (m,), ``energy``/``energy_smooth``/``energy_soft``,
    ``params`` (JSON text), and from the analysis ``theta_bar`` and ``stretch``.
    """
    arrays = dict(
        direction=res.direction, direction2=res.direction2, theta=res.theta,
        singular_vertices=res.singular_vertices, singular_index=res.singular_index,
        boundary_singular_vertices=res.boundary_singular_vertices,
        boundary_singular_index=res.boundary_singular_index,
        constrained_faces=res.constrained_faces, constrained_angle=res.constrained_angle,
        constraint_source=res.constraint_source, period_jumps=res.period_jumps,
        soft_weight=res.soft_weight, curvature_weight=res.curvature_weight,
        energy=np.float64(res.energy), energy_smooth=np.float64(res.energy_smooth),
        energy_soft=np.float64(res.energy_soft), solver=np.str_(res.solver),
        params=np.str_(json.dumps(res.params.to_dict())), tangent_basis=np.str_(TANGENT_BASIS_DOC),
        version=np.str_(__version__),
    )
    if analysis is not None:
        arrays.update(theta_bar=analysis.theta_bar, stretch=analysis.stretch, basis_x=analysis.basis.x,
                      basis_y=analysis.basis.y, normal=analysis.basis.n)
    if seq is not None:
        from .topology import edge_topology

        arrays["faces"] = seq.faces
        arrays["jump_edges"] = edge_topology(seq.faces).edges[res.edge_ids]
        arrays["source"] = np.str_(seq.source)
    save_npz(path, **arrays)


def save_param(path: str | Path, res, seq=None) -> None:
    """Write a :class:`~core.parametrization.ParamResult` to ``.npz``.

    Arrays: ``uv`` (m, 3, 2) per-corner coordinates on the reference mesh's faces
    (an integer-grid map: across every interior edge the two faces' coordinates
    differ by a rotation by a multiple of 90 degrees plus an integer translation),
    ``singular_vertices`` (s,), ``flipped`` and ``degenerate`` (counts),
    ``integer_residual``, ``quads_estimate``, ``h``, ``cut_faces`` (m, 3) cut-mesh
    vertex per corner with ``cut_vertex_of`` (nc,), ``seam_rotation`` (a,) and
    ``seam_translation`` (a, 2) per seam arc with ``seam_edges`` (vertex pairs of the
    arcs' edges, (e, 2)) and ``seam_arc`` (e,), the combed ``theta`` (m,), and
    ``params`` (JSON text).
    """
    import dataclasses

    arcs = res.cut.arcs
    seam_edges = [np.stack([a.vertices[:-1], a.vertices[1:]], 1) for a in arcs]
    arrays = dict(
        uv=res.uv, singular_vertices=res.singular_vertices, flipped=np.int64(res.report.flipped),
        degenerate=np.int64(res.report.degenerate), integer_residual=np.float64(res.report.integer_residual),
        quads_estimate=np.float64(res.report.quads_estimate), h=np.float64(res.h),
        cut_faces=res.cut.Fc, cut_vertex_of=res.cut.vertex_of, theta=res.cut.theta,
        seam_rotation=np.array([a.rotation for a in arcs], np.int64),
        seam_translation=np.asarray(res.translations, np.float64).reshape(-1, 2),
        seam_edges=np.concatenate(seam_edges) if seam_edges else np.zeros((0, 2), np.int64),
        seam_arc=np.concatenate([np.full(len(a.edges), i) for i, a in enumerate(arcs)]) if arcs
        else np.zeros(0, np.int64),
        params=np.str_(json.dumps(res.params.to_dict())), report=np.str_(json.dumps(dataclasses.asdict(res.report))),
        version=np.str_(__version__),
    )
    if seq is not None:
        arrays["faces"] = seq.faces
        arrays["source"] = np.str_(seq.source)
    save_npz(path, **arrays)
