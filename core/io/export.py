"""Writing the engine's results to files (always atomically: temporary file, then rename)."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import OutputError, ParameterError
from ..geometry import carry, edge_topology
from ..progress import as_progress
from .caches import write_mdd, write_pc2
from .meshio import atomic_path, atomic_write_bytes, current_umask, write_obj
from .usdio import write_usd

TANGENT_BASIS_DOC = (
    "Per-face tangent basis: x = (b - a) / |b - a| with (a, b, c) the face's corners in the "
    "reference frame, n = unit normal of (b - a) x (c - a), y = n x x. An angle theta is the "
    "direction cos(theta) x + sin(theta) y; cross angles are defined modulo pi/2."
)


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
        theta_bar=res.theta_bar,
        direction=res.direction,
        stretch=res.stretch,
        weight=res.weight,
        consistency=res.consistency,
        flagged=res.flagged,
        degenerate=res.degenerate,
        basis_x=res.basis.x,
        basis_y=res.basis.y,
        normal=res.basis.n,
        reference=np.int64(res.reference),
        n_frames=np.int64(res.n_frames),
        s_min=np.float64(res.params.s_min),
        s_max=np.float64(res.params.s_max),
        tangent_basis=np.str_(TANGENT_BASIS_DOC),
        version=np.str_(__version__),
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
    With the averaged metric (``animation_metric``), also ``metric`` (m, 2, 2), the
    mean over the frames of J^T J in each face's basis (scaled to the reference's
    total area): the two arms are perpendicular
    in it, not necessarily on the reference; ``theta`` and ``constrained_angle`` are
    then the first arm's and the constraint's angles in the reference basis.
    """
    arrays = dict(
        direction=res.direction,
        direction2=res.direction2,
        theta=res.theta,
        singular_vertices=res.singular_vertices,
        singular_index=res.singular_index,
        boundary_singular_vertices=res.boundary_singular_vertices,
        boundary_singular_index=res.boundary_singular_index,
        constrained_faces=res.constrained_faces,
        constrained_angle=res.constrained_angle,
        constraint_source=res.constraint_source,
        period_jumps=res.period_jumps,
        soft_weight=res.soft_weight,
        curvature_weight=res.curvature_weight,
        energy=np.float64(res.energy),
        energy_smooth=np.float64(res.energy_smooth),
        energy_soft=np.float64(res.energy_soft),
        solver=np.str_(res.solver),
        params=np.str_(json.dumps(res.params.to_dict())),
        tangent_basis=np.str_(TANGENT_BASIS_DOC),
        version=np.str_(__version__),
    )
    if res.metric is not None:
        arrays["metric"] = res.metric
        if analysis is not None:  # the documented basis' angles (the solver's are metric ones)
            b, hf = analysis.basis, res.constrained_faces
            arrays["theta"] = b.angle_of(res.direction)
            d = res.constrained_direction
            arrays["constrained_angle"] = np.arctan2((d * b.y[hf]).sum(1), (d * b.x[hf]).sum(1))
    if analysis is not None:
        arrays.update(
            theta_bar=analysis.theta_bar,
            stretch=analysis.stretch,
            basis_x=analysis.basis.x,
            basis_y=analysis.basis.y,
            normal=analysis.basis.n,
        )
    if seq is not None:
        arrays["faces"] = seq.faces
        arrays["jump_edges"] = edge_topology(seq.faces).edges[res.edge_ids]
        arrays["source"] = np.str_(seq.source)
    save_npz(path, **arrays)


def save_param(path: str | Path, res, seq=None) -> None:
    """Write a :class:`~core.param.parametrization.ParamResult` to ``.npz``.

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
        uv=res.uv,
        singular_vertices=res.singular_vertices,
        flipped=np.int64(res.report.flipped),
        degenerate=np.int64(res.report.degenerate),
        integer_residual=np.float64(res.report.integer_residual),
        quads_estimate=np.float64(res.report.quads_estimate),
        h=np.float64(res.h),
        cut_faces=res.cut.Fc,
        cut_vertex_of=res.cut.vertex_of,
        theta=res.cut.theta,
        seam_rotation=np.array([a.rotation for a in arcs], np.int64),
        seam_translation=np.asarray(res.translations, np.float64).reshape(-1, 2),
        seam_edges=np.concatenate(seam_edges) if seam_edges else np.zeros((0, 2), np.int64),
        seam_arc=np.concatenate([np.full(len(a.edges), i) for i, a in enumerate(arcs)])
        if arcs
        else np.zeros(0, np.int64),
        params=np.str_(json.dumps(res.params.to_dict())),
        report=np.str_(json.dumps(dataclasses.asdict(res.report))),
        version=np.str_(__version__),
    )
    if seq is not None:
        arrays["faces"] = seq.faces
        arrays["source"] = np.str_(seq.source)
    save_npz(path, **arrays)


EXPORT_FORMATS = ("obj", "usd", "pc2", "mdd")


def export_animation(out_dir: str | Path, seq, qm, formats=EXPORT_FORMATS, progress=None) -> list[Path]:
    """Write the quad mesh carried over every frame.

    Files in ``out_dir``: ``quads/frame_XXXX.obj`` (4-vertex faces, one per frame);
    ``quads.usd`` (one UsdGeom.Mesh, topology once, points time-sampled, frame rate
    set); ``quads.pc2`` and ``quads.mdd`` point caches with ``quads_base.obj`` for
    Blender's Mesh Cache modifier. Frames are streamed; every file is written
    atomically.

    Returns
    -------
    list of Path
        The files written.
    """
    prog = as_progress(progress)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    unknown = sorted(set(formats) - set(EXPORT_FORMATS))
    if unknown:
        raise ParameterError(f"unknown export format(s) {', '.join(unknown)} (choose from {', '.join(EXPORT_FORMATS)})")
    F = seq.faces
    k = seq.n_frames
    q = qm.V.shape[0]
    written = []

    def frames():
        for i, V in seq.iter_frames():
            prog.update("export", i / max(k, 1))
            yield carry(V, F, qm.face, qm.bary)

    if "obj" in formats:
        for i, P in enumerate(frames()):
            p = out / "quads" / f"frame_{i + 1:04d}.obj"
            write_obj(p, P, qm.Q, header=f"aaquad quad mesh, frame {i + 1} of {k} ({seq.frame_names[i]})")
            written.append(p)
    if "pc2" in formats or "mdd" in formats:
        base = out / "quads_base.obj"
        write_obj(base, qm.V, qm.Q, header="aaquad quad mesh on the reference frame (base for the point caches)")
        written.append(base)
    if "pc2" in formats:
        write_pc2(out / "quads.pc2", frames(), q, k, start=1.0, rate=1.0)
        written.append(out / "quads.pc2")
    if "mdd" in formats:
        write_mdd(out / "quads.mdd", frames(), q, np.arange(k) / max(seq.fps, 1e-9))
        written.append(out / "quads.mdd")
    if "usd" in formats:
        write_usd(out / "quads.usd", frames(), qm.Q, k, fps=seq.fps)
        written.append(out / "quads.usd")
    prog.update("export", 1.0)
    return written


def save_json(path: str | Path, data: dict) -> None:
    """Write JSON atomically (numpy scalars and arrays converted)."""

    def conv(o):
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, Path):
            return str(o)
        raise TypeError(f"not JSON serialisable: {type(o)}")

    atomic_write_bytes(path, json.dumps(data, indent=2, default=conv).encode())


# ----------------------------------------------------------------------------- output locations

#: What :func:`export_animation` writes in its folder (besides the folder ``baseline``
#: that ``run --baseline`` adds).
EXPORT_NAMES = ("quads", "quads_base.obj", "quads.usd", "quads.pc2", "quads.mdd")


def _inside(a: Path, b: Path) -> bool:
    """Whether resolved path ``a`` is ``b`` or lies below it."""
    return a == b or b in a.parents


def _nearest_existing(p: Path) -> Path:
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _check_writable_in(folder: Path, path: Path) -> None:
    """Refuse, before any computation, a location where no file can be created."""
    if not folder.is_dir():
        raise OutputError(f"cannot be created: {folder} is a file, not a folder", path)
    try:  # the only reliable test: permissions, read-only mounts, /proc, ... (os.access lies to root)
        fd, probe = tempfile.mkstemp(prefix=".aaquad-probe-", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(
            f"cannot be written: no file can be created in {folder} ({exc.strerror or exc})", path
        ) from None


def check_output_file(path: str | Path, inputs: Iterable[str | Path] = ()) -> Path:
    """Check that a file can be written at ``path`` without touching the input.

    Refused (as :class:`~core.errors.OutputError` naming the path): a folder, a path
    below a file, a place where no file can be created, an input file, or a path
    inside an input folder.

    Parameters
    ----------
    path : str or Path
    inputs : iterable of str or Path
        The files and folders the input is read from (``MeshSequence.input_paths``).

    Returns
    -------
    Path
        ``path``, as given.
    """
    path = Path(path)
    r = path.resolve()
    for inp in inputs:
        ri = Path(inp).resolve()
        if ri.is_dir() and _inside(r, ri):
            raise OutputError(f"is inside the input folder {inp}: outputs must not mix with the input", path)
        if r == ri:
            raise OutputError("is an input file: writing it would overwrite the input", path)
    if r.is_dir():
        raise OutputError("is a folder, expected a file name", path)
    _check_writable_in(_nearest_existing(r.parent), path)
    return path


def check_output_folder(
    path: str | Path, inputs: Iterable[str | Path] = (), overwrite: bool = False, replace: bool = True
) -> Path:
    """Check that an output folder can be written without touching the input.

    Refused (as :class:`~core.errors.OutputError` naming the folder): a file, a path
    below a file, a place where nothing can be created, the input folder or a folder
    inside it, and a folder holding an input (``replace``: writing the folder replaces
    it whole, so the input would be deleted; otherwise only inputs in the places
    :data:`EXPORT_NAMES` would overwrite). With ``replace``, an existing non-empty
    folder needs ``overwrite``.

    Returns
    -------
    Path
        ``path``, as given.
    """
    path = Path(path)
    r = path.resolve()
    for inp in inputs:
        ri = Path(inp).resolve()
        if ri.is_dir() and _inside(r, ri):
            where = "the input folder" if r == ri else f"inside the input folder {inp}"
            raise OutputError(
                f"is {where}: outputs must not mix with the input (they would be read as frames); "
                "choose a folder outside it",
                path,
            )
        if replace and _inside(ri, r):
            fate = "--overwrite would delete" if overwrite else "must not be overwritten"
            raise OutputError(f"holds the input {inp}, which {fate}; choose another folder", path)
        if not replace and any(_inside(ri, r / name) for name in EXPORT_NAMES):
            raise OutputError(f"holds the input {inp}, which the export would overwrite; choose another folder", path)
    if r.exists() and not r.is_dir():
        raise OutputError("exists and is not a folder", path)
    if replace and _inside(Path.cwd().resolve(), r):
        # the folder is put in place by a rename: the shell's current folder would vanish under it
        raise OutputError("is (or holds) the current folder; give a new folder's name", path)
    if replace and r.is_dir() and not overwrite and any(r.iterdir()):
        raise OutputError("output folder exists and is not empty (use --overwrite to replace it)", path)
    _check_writable_in(_nearest_existing(r if not replace else r.parent), path)
    return path


class StagedFolder:
    """An output folder written in a temporary folder beside it and put in place whole.

    ``with StagedFolder(out) as tmp:`` yields the temporary folder (hidden, in ``out``'s
    parent, or the nearest existing ancestor when the parent is still to be created);
    :meth:`commit` renames it onto ``out``, replacing an existing ``out`` only then.
    Leaving the block without committing (an error, Ctrl-C) removes the temporary
    folder, so no partial output is ever seen under ``out``.
    """

    def __init__(self, target: str | Path):
        self.target = Path(target)
        self.tmp: Path | None = None
        self.committed = False

    def __enter__(self) -> Path:
        where = _nearest_existing(self.target.resolve().parent)
        self.tmp = Path(tempfile.mkdtemp(prefix=f".{self.target.name}.aaquad-", dir=where))
        return self.tmp

    def commit(self) -> None:
        """Put the finished folder in place (an existing ``target`` is replaced)."""
        assert self.tmp is not None
        os.chmod(self.tmp, 0o777 & ~current_umask())  # mkdtemp made it 0700
        target = self.target.resolve()
        target.parent.mkdir(parents=True, exist_ok=True)
        old = None
        if target.is_dir() and any(target.iterdir()):
            # move the old folder aside first, so it can come back if the rename fails
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
            os.replace(target, old)
        try:
            os.replace(self.tmp, target)
        except BaseException:
            if old is not None:
                os.replace(old, target)
            raise
        self.committed = True
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)

    def __exit__(self, exc_type, exc, tb) -> None:
        if not self.committed and self.tmp is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
