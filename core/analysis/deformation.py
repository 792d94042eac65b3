"""Local deformation analysis (paper Sec. 3.1).

For every triangle t and frame i, the deformation gradient J maps t's reference
shape to its shape in frame i, both in a 2D frame with origin at the first corner a
and x-axis along b - a. With J = U S V^T, the columns of V are the directions of
largest and smallest stretch on the reference triangle, the ideal cross directions.
Singular values are clamped to [s_min, s_max] and the stretch is s = s1 / s2 - 1.
Per face, over all frames:

    theta_bar = 1/4 atan2(sum s sin 4 theta_i, sum s cos 4 theta_i)   (mod pi/2)
    s_t       = sum s^2 / sum s
    consistency = |sum s exp(4 i theta_i)| / sum s                    (in [0, 1])

Every angle is measured in the faces' tangent basis (:func:`core.geometry.tangent_basis`):
x_t = (b - a) / |b - a|, y_t = n_t x x_t, n_t the unit normal; an angle theta means
cos(theta) x_t + sin(theta) y_t.

Only the metric of each deformed triangle is needed: J^T J = P^-T G P^-1 with G the
Gram matrix of the deformed edge vectors and P the reference triangle in its 2D frame,
so the kernel needs dot products, two square roots and no trigonometry per face-frame.
Frames are streamed in chunks: memory is O(n + m) whatever the number of frames.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass, field

import numba
import numpy as np

from ..errors import ParameterError
from ..geometry import DEGENERATE_RATIO, TangentBasis, tangent_basis
from ..io import MeshSequence
from ..params import AnalysisParams
from ..progress import Progress, as_progress


@dataclass(frozen=True)
class AnalysisResult:
    """Per-face result of the local analysis.

    Attributes
    ----------
    theta_bar : (m,) float64
        Stretch-weighted mean cross angle in [-pi/4, pi/4), in the faces' tangent basis.
    direction : (m, 3) float64
        The same as a unit vector in the reference face's plane (one arm of the cross).
    stretch : (m,) float64
        Average stretch s_t = sum s^2 / sum s (0 for never-stretched faces).
    weight : (m,) float64
        sum s over the frames.
    consistency : (m,) float64
        Resultant length |sum s exp(4 i theta_i)| / sum s in [0, 1]: 1 when every
        frame stretches the face along the same cross, 0 when the directions cancel.
    flagged : (m,) bool
        Never (significantly) stretched: theta_bar is meaningless there.
    degenerate : (m,) bool
        Zero-area faces of the reference frame (zero weight).
    basis : TangentBasis
        The reference faces' tangent basis.
    reference : int
        Reference frame index.
    n_frames : int
    frame_stretch : (k, m) float32 or None
        Per-frame stretch, when kept.
    seconds : float
        Time in the kernel (I/O excluded).
    """

    theta_bar: np.ndarray
    direction: np.ndarray
    stretch: np.ndarray
    weight: np.ndarray
    consistency: np.ndarray
    flagged: np.ndarray
    degenerate: np.ndarray
    basis: TangentBasis
    reference: int
    n_frames: int
    frame_stretch: np.ndarray | None = None
    seconds: float = 0.0
    params: AnalysisParams = field(default_factory=AnalysisParams)


@dataclass(frozen=True)
class ReferenceSetup:
    """Per-face quantities of the reference frame that the analysis needs.

    Attributes
    ----------
    pinv : (m, 3) float64
        Upper-triangular P^-1 packed as [p, q, r]: P = [[l1, x2], [0, y2]] holds
        b - a and c - a in the face's 2D frame, P^-1 = [[1/l1, -x2/(l1 y2)], [0, 1/y2]].
        Degenerate faces get zeros, which makes every frame's gradient zero there
        and so their stretch exactly 0.
    degenerate : (m,) bool
    basis : TangentBasis
    """

    pinv: np.ndarray
    degenerate: np.ndarray
    basis: TangentBasis


@numba.njit(parallel=True, cache=True)
def _setup_kernel(V, F, ratio, pinv, deg, bx, by, bn):
    m = F.shape[0]
    for f in numba.prange(m):
        a = F[f, 0]
        e1x = V[F[f, 1], 0] - V[a, 0]
        e1y = V[F[f, 1], 1] - V[a, 1]
        e1z = V[F[f, 1], 2] - V[a, 2]
        e2x = V[F[f, 2], 0] - V[a, 0]
        e2y = V[F[f, 2], 1] - V[a, 1]
        e2z = V[F[f, 2], 2] - V[a, 2]
        cx = e1y * e2z - e1z * e2y
        cy = e1z * e2x - e1x * e2z
        cz = e1x * e2y - e1y * e2x
        dbl = np.sqrt(cx * cx + cy * cy + cz * cz)
        l1sq = e1x * e1x + e1y * e1y + e1z * e1z
        l2sq = e2x * e2x + e2y * e2y + e2z * e2z
        l3sq = (e2x - e1x) ** 2 + (e2y - e1y) ** 2 + (e2z - e1z) ** 2
        longest2 = max(l1sq, l2sq, l3sq)
        d = not (dbl > ratio * longest2)
        deg[f] = d
        if d:
            pinv[f, 0] = 0.0
            pinv[f, 1] = 0.0
            pinv[f, 2] = 0.0
            continue
        l1 = np.sqrt(l1sq)
        x2 = (e1x * e2x + e1y * e2y + e1z * e2z) / l1
        y2 = dbl / l1
        pinv[f, 0] = 1.0 / l1
        pinv[f, 1] = -x2 / (l1 * y2)
        pinv[f, 2] = 1.0 / y2
        xx, xy, xz = e1x / l1, e1y / l1, e1z / l1
        nx, ny, nz = cx / dbl, cy / dbl, cz / dbl
        bx[f, 0], bx[f, 1], bx[f, 2] = xx, xy, xz
        bn[f, 0], bn[f, 1], bn[f, 2] = nx, ny, nz
        by[f, 0] = ny * xz - nz * xy
        by[f, 1] = nz * xx - nx * xz
        by[f, 2] = nx * xy - ny * xx


def reference_setup(V: np.ndarray, F: np.ndarray) -> ReferenceSetup:
    """Compute :class:`ReferenceSetup` in one compiled pass over the faces."""
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.array(F, dtype=np.int64)
    m = F.shape[0]
    pinv = np.empty((m, 3))
    deg = np.empty(m, dtype=np.bool_)
    x, y, n = np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 3))
    _setup_kernel(V, F, DEGENERATE_RATIO, pinv, deg, x, y, n)
    if deg.any():  # degenerate faces still get a valid (arbitrary) basis
        fb = tangent_basis(V, F[deg])
        x[deg], y[deg], n[deg] = fb.x, fb.y, fb.n
    return ReferenceSetup(pinv=pinv, degenerate=deg, basis=TangentBasis(x=x, y=y, n=n))


@numba.njit(inline="always", fastmath=True)
def _frame_stretch(frames, j, i0, i1, i2, p, q, r, s_min, s_max):
    """Stretch s and (cos 2phi, sin 2phi) of the largest-stretch direction phi of one
    face in frame j, from the deformed Gram matrix: C = J^T J = P^-T G P^-1 with
    P^-1 = [[p, q], [0, r]]."""
    ax = frames[j, i0, 0]
    ay = frames[j, i0, 1]
    az = frames[j, i0, 2]
    e1x = frames[j, i1, 0] - ax
    e1y = frames[j, i1, 1] - ay
    e1z = frames[j, i1, 2] - az
    e2x = frames[j, i2, 0] - ax
    e2y = frames[j, i2, 1] - ay
    e2z = frames[j, i2, 2] - az
    g11 = e1x * e1x + e1y * e1y + e1z * e1z
    g12 = e1x * e2x + e1y * e2y + e1z * e2z
    g22 = e2x * e2x + e2y * e2y + e2z * e2z
    t = g11 * q + g12 * r
    c00 = p * p * g11
    c01 = p * t
    c11 = q * t + r * (g12 * q + g22 * r)
    d = c00 - c11
    o = 2.0 * c01
    rr = np.sqrt(d * d + o * o)
    tr = c00 + c11
    l1 = 0.5 * (tr + rr)
    l2 = 0.5 * (tr - rr)
    s1 = min(max(np.sqrt(l1) if l1 > 0.0 else 0.0, s_min), s_max)
    s2 = min(max(np.sqrt(l2) if l2 > 0.0 else 0.0, s_min), s_max)
    if rr > 0.0:
        return s1 / s2 - 1.0, d / rr, o / rr
    return s1 / s2 - 1.0, 1.0, 0.0


@numba.njit(parallel=True, fastmath=True, cache=True)
def _accumulate(F, pinv, frames, s_min, s_max, acc, frame_stretch, fs_offset, keep):
    """Add a chunk of frames (b, n, 3) to the per-face sums acc (m, 4):
    [sum s cos4t, sum s sin4t, sum s, sum s^2]."""
    m = F.shape[0]
    b = frames.shape[0]
    for f in numba.prange(m):
        i0 = F[f, 0]
        i1 = F[f, 1]
        i2 = F[f, 2]
        p = pinv[f, 0]
        q = pinv[f, 1]
        r = pinv[f, 2]
        sc = 0.0
        ss = 0.0
        sw = 0.0
        sw2 = 0.0
        for j in range(b):
            s, c2, n2 = _frame_stretch(frames, j, i0, i1, i2, p, q, r, s_min, s_max)
            sc += s * (c2 * c2 - n2 * n2)
            ss += s * (2.0 * n2 * c2)
            sw += s
            sw2 += s * s
            if keep:
                frame_stretch[fs_offset + j, f] = s
        acc[f, 0] += sc
        acc[f, 1] += ss
        acc[f, 2] += sw
        acc[f, 3] += sw2


def accumulate_chunk(
    F: np.ndarray,
    pinv: np.ndarray,
    frames: np.ndarray,
    s_min: float,
    s_max: float,
    acc: np.ndarray,
    frame_stretch: np.ndarray | None = None,
    offset: int = 0,
) -> None:
    """Add frames (b, n, 3) to the running sums ``acc`` (m, 4) in place (the hot kernel)."""
    keep = frame_stretch is not None
    fs = frame_stretch if keep else np.empty((1, 1), dtype=np.float32)
    # one compiled specialisation: C-contiguous, writable arrays (read-only ones would
    # make numba compile another)
    _accumulate(
        _writable(F, np.int64),
        _writable(pinv, np.float64),
        _writable(frames, np.float64),
        float(s_min),
        float(s_max),
        acc,
        fs,
        offset,
        keep,
    )


def _writable(a: np.ndarray, dtype) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=dtype)
    return a if a.flags.writeable else a.copy()


def warm_up() -> None:
    """Load (or compile) the kernel now, so that timings measure computation only."""
    F = np.array([[0, 1, 2]], dtype=np.int64)
    V = np.array([[[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]])
    accumulate_chunk(F, np.ones((1, 3)), V, 0.25, 4.0, np.zeros((1, 4)))
    finish_analysis(reference_setup(V[0], F), np.zeros((1, 4)), 2, AnalysisParams())


def local_analysis(
    V_ref: np.ndarray,
    F: np.ndarray,
    frames: Iterable[np.ndarray],
    n_frames: int,
    params: AnalysisParams | None = None,
    progress: Progress | None = None,
    chunk: int = 16,
) -> AnalysisResult:
    """Run the local analysis over a stream of frames.

    Parameters
    ----------
    V_ref : (n, 3) float
        Reference frame positions.
    F : (m, 3) int
        Triangles.
    frames : iterable of (n, 3) float
        Every frame of the sequence (the reference frame may be among them: it
        contributes zero stretch), consumed once.
    n_frames : int
        Number of frames the iterable yields (for progress and per-frame storage).
    params : AnalysisParams, optional
    progress : Progress, optional
    chunk : int
        Frames processed per kernel call.

    Returns
    -------
    AnalysisResult
    """
    params = params or AnalysisParams()
    prog = as_progress(progress)
    V_ref = np.asarray(V_ref, dtype=np.float64)
    F = np.array(F, dtype=np.int64)  # a writable copy: see accumulate_chunk
    n, m = V_ref.shape[0], F.shape[0]
    setup = reference_setup(V_ref, F)
    pinv = setup.pinv
    warm_up()
    acc = np.zeros((m, 4))
    fstretch = np.zeros((n_frames, m), dtype=np.float32) if params.keep_frame_stretch else None
    chunk = max(1, min(chunk, n_frames))
    buf = np.empty((chunk, n, 3))
    seen = 0
    fill = 0
    kernel_s = 0.0

    def flush(count):
        nonlocal kernel_s
        t0 = time.perf_counter()
        accumulate_chunk(F, pinv, buf[:count], params.s_min, params.s_max, acc, fstretch, seen - count)
        kernel_s += time.perf_counter() - t0

    for V in frames:
        if seen >= n_frames:
            raise ParameterError(f"local_analysis: more frames than the announced {n_frames}")
        buf[fill] = V
        fill += 1
        seen += 1
        if fill == chunk:
            flush(fill)
            fill = 0
        prog.update("local analysis", seen / max(n_frames, 1))
    if fill:
        flush(fill)
    if seen != n_frames:
        raise ParameterError(f"local_analysis: got {seen} frames, announced {n_frames}")
    return finish_analysis(setup, acc, n_frames, params, fstretch, kernel_s)


@numba.njit(parallel=True, cache=True)
def _finish_kernel(acc, deg, floor, bx, by, theta, stretch, weight, consistency, flagged, direction):
    m = acc.shape[0]
    for f in numba.prange(m):
        sc, ss, sw, sw2 = acc[f, 0], acc[f, 1], acc[f, 2], acc[f, 3]
        fl = deg[f] or not (sw > floor)
        flagged[f] = fl
        weight[f] = 0.0 if deg[f] else sw
        if fl:
            theta[f] = 0.0
            stretch[f] = 0.0
            consistency[f] = 0.0
        else:
            theta[f] = 0.25 * np.arctan2(ss, sc)
            stretch[f] = sw2 / sw
            consistency[f] = min(max(np.sqrt(sc * sc + ss * ss) / sw, 0.0), 1.0)
        c = np.cos(theta[f])
        sn = np.sin(theta[f])
        for k in range(3):
            direction[f, k] = c * bx[f, k] + sn * by[f, k]


def finish_analysis(
    setup: ReferenceSetup,
    acc: np.ndarray,
    n_frames: int,
    params: AnalysisParams,
    frame_stretch: np.ndarray | None = None,
    seconds: float = 0.0,
) -> AnalysisResult:
    """Turn the per-face sums (m, 4) into an :class:`AnalysisResult` (one compiled pass)."""
    m = acc.shape[0]
    theta, stretch, weight, consistency = np.empty(m), np.empty(m), np.empty(m), np.empty(m)
    flagged = np.empty(m, dtype=np.bool_)
    direction = np.empty((m, 3))
    floor = params.min_stretch * max(n_frames - 1, 1)
    _finish_kernel(
        np.ascontiguousarray(acc),
        setup.degenerate,
        floor,
        setup.basis.x,
        setup.basis.y,
        theta,
        stretch,
        weight,
        consistency,
        flagged,
        direction,
    )
    return AnalysisResult(
        theta_bar=theta,
        direction=direction,
        stretch=stretch,
        weight=weight,
        consistency=consistency,
        flagged=flagged,
        degenerate=setup.degenerate,
        basis=setup.basis,
        reference=params.reference,
        n_frames=n_frames,
        frame_stretch=frame_stretch,
        seconds=seconds,
        params=params,
    )


def analyze_sequence(
    seq: MeshSequence, params: AnalysisParams | None = None, progress: Progress | None = None
) -> AnalysisResult:
    """Local analysis of a :class:`~core.io.sequence.MeshSequence`, streaming its frames.

    The reference frame is ``params.reference`` (an index into the sequence).
    """
    params = params or AnalysisParams()
    if params.reference >= seq.n_frames:
        raise ParameterError(f"Reference frame (reference) must be in [0, {seq.n_frames - 1}], got {params.reference}")
    prog = as_progress(progress)
    V_ref = seq.frame(params.reference)
    frames = (V for _, V in seq.iter_frames())
    return local_analysis(V_ref, seq.faces, frames, seq.n_frames, params, prog)


@numba.njit(parallel=True, fastmath=True, cache=True)
def _misalign(F, pinv, frames, s_min, s_max, theta, num, den):
    """Add sum_i s_i |theta - theta_i| (mod pi/2) and sum_i s_i per face for a chunk of frames."""
    m = F.shape[0]
    b = frames.shape[0]
    q = 0.5 * np.pi
    for f in numba.prange(m):
        i0 = F[f, 0]
        i1 = F[f, 1]
        i2 = F[f, 2]
        p = pinv[f, 0]
        qq = pinv[f, 1]
        r = pinv[f, 2]
        acc = 0.0
        sw = 0.0
        for j in range(b):
            s, c2, n2 = _frame_stretch(frames, j, i0, i1, i2, p, qq, r, s_min, s_max)
            if s <= 0.0:
                continue
            phi = 0.5 * np.arctan2(n2, c2)
            delta = theta[f] - phi
            delta = delta - q * np.floor(delta / q + 0.5)
            acc += s * abs(delta)
            sw += s
        num[f] += acc
        den[f] += sw


def misalignment(
    V_ref: np.ndarray,
    F: np.ndarray,
    frames: Iterable[np.ndarray],
    theta: np.ndarray,
    params: AnalysisParams | None = None,
    chunk: int = 16,
) -> tuple[float, np.ndarray, np.ndarray]:
    """Stretch-weighted mean angle between a cross field and every frame's ideal cross.

    Parameters
    ----------
    V_ref : (n, 3) float
    F : (m, 3) int
    frames : iterable of (n, 3) float
    theta : (m,) float
        Cross angles in the reference faces' tangent basis.
    params : AnalysisParams, optional
        The clamping used.

    Returns
    -------
    mean_deg : float
        sum over faces and frames of s |theta - theta_i| / sum of s, in degrees (0..45).
    per_face_deg : (m,) float64
        The same per face (0 where the face never stretches).
    per_face_weight : (m,) float64
        sum of s per face.
    """
    params = params or AnalysisParams()
    F = np.array(F, dtype=np.int64)
    setup = reference_setup(V_ref, F)
    warm_up()
    num = np.zeros(F.shape[0])
    den = np.zeros(F.shape[0])
    th = np.ascontiguousarray(theta, dtype=np.float64)
    block = []
    for V in frames:
        block.append(V)
        if len(block) == chunk:
            _misalign(F, setup.pinv, np.stack(block), params.s_min, params.s_max, th, num, den)
            block = []
    if block:
        _misalign(F, setup.pinv, np.stack(block), params.s_min, params.s_max, th, num, den)
    total = float(den.sum())
    mean = float(num.sum() / total) if total > 0 else 0.0
    per = np.where(den > 0, num / np.maximum(den, 1e-300), 0.0)
    return np.degrees(mean), np.degrees(per), den
