"""Cross-field smoothing with soft constraints (paper Sec. 3.2, energy (1)).

    E = (1 - alpha) * sum_e w_e (theta_t + kappa_tt' + p_tt' pi/2 - theta_t')^2
        + alpha * soft_scale / A * sum_t A_t c_t (theta_t - theta_bar_t)^2

w_e = 1.5 |e|^2 / (A_t + A_t') discretises the Dirichlet energy (scale-free) and the
soft term is area-weighted and divided by the total area A, so alpha means the same
balance at any resolution. The soft weight c_t in [0, 1] of a face is its stretch
s_t, times its directional consistency^power, times a ramp that discounts stretch
below a quantile of the sequence's stretch, normalised by the 95th percentile (see
:func:`deformation_weights`). Where that weight is low, a second soft target pulls
towards principal curvature directions that are anisotropic and stable in all poses.

Two solvers:

* ``relaxed``: the 4th-power representation u_t = exp(4 i theta_t), in which the
  period jumps vanish: one sparse Hermitian solve of
  ((1 - alpha) L + alpha D) u = alpha D u_bar, then u / |u|. With no soft weight at
  all (alpha = 0, no hard constraint) it is the smoothest field, the eigenvector of
  the connection Laplacian with the smallest eigenvalue (inverse iteration).
* ``miq``: mixed-integer rounding as in Bommes, Zimmer, Kobbelt 2009. Period jumps on
  a spanning tree of the dual graph are fixed to 0 without loss of generality (the
  angles are combed along the tree from the relaxed solution); the soft and hard
  targets' own pi/2 ambiguity is resolved by taking each target's representative
  nearest to the current angle. The remaining jumps are integer unknowns. "Greedy"
  here: starting from the relaxed solution, every jump within 0.1 of an integer is
  rounded in a first batch, the angles are re-solved (a sparse SPD solve with all
  fixed jumps), and then the remaining jumps are rounded in batches of the closest
  ones (at least one, at most 25 % of those left) with a re-solve after each batch.
  Rounding one at a time is what made MIQ slow; batches of near-integers change the
  result little because those jumps would be rounded the same way anyway.

After a solve, +1/4 / -1/4 singularity pairs closer than ``pair_radius`` times the
square root of the surface area (so, independent of the resolution) are cancelled:
the period jumps along a path between the two are shifted by one quarter turn
(:func:`cancel_pairs`), then the angles are re-solved with the soft targets released
within two rings of the path (at most three rounds). Such pairs come from noise in
the target, not from the deformation's structure.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numba
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import breadth_first_order

from ..analysis.curvature import CurvatureResult
from ..analysis.deformation import AnalysisResult
from ..errors import ParameterError, StageError
from ..linalg import solve_hermitian, solve_spd
from ..params import FieldParams
from ..progress import Progress, as_progress
from .connection import (
    HALF_PI,
    FaceConnection,
    boundary_tangent_angles,
    dual_graph,
    edge_residual,
    period_jumps,
    vertex_indices,
    wrap_angle,
)
from .pairs import apply_path, cancel_pairs, ring_faces, vertex_faces

# ----------------------------------------------------------------------------- constraints


@dataclass(frozen=True)
class FieldConstraints:
    """Soft targets and hard constraints of energy (1).

    Attributes
    ----------
    targets : list of (weight (m,), angle (m,)) pairs
        Soft targets; ``weight`` already includes soft_scale * A_t / A.
    hard_faces : (h,) int64
    hard_angle : (h,) float64
    hard_source : (h,) int8
        1 boundary alignment, 2 curvature.
    deformation_weight : (m,) float64
        c_t in [0, 1] (before scaling), for display.
    curvature_weight : (m,) float64
        Weight of the curvature fallback in [0, 1] (before scaling).
    live : (m,) bool
        Faces with meaningful theta_bar (not flagged by the analysis).
    theta_bar : (m,) float64
    """

    targets: list
    hard_faces: np.ndarray
    hard_angle: np.ndarray
    hard_source: np.ndarray
    deformation_weight: np.ndarray
    curvature_weight: np.ndarray
    live: np.ndarray
    theta_bar: np.ndarray

    def soft_total(self) -> np.ndarray:
        out = np.zeros_like(self.theta_bar)
        for w, _ in self.targets:
            out = out + w
        return out

    def with_released(self, faces: np.ndarray) -> FieldConstraints:
        """A copy whose soft weights are zero on ``faces``."""
        targets = []
        for w, a in self.targets:
            w2 = w.copy()
            w2[faces] = 0.0
            targets.append((w2, a))
        return FieldConstraints(
            targets,
            self.hard_faces,
            self.hard_angle,
            self.hard_source,
            self.deformation_weight,
            self.curvature_weight,
            self.live,
            self.theta_bar,
        )


def deformation_weights(analysis: AnalysisResult, params: FieldParams) -> np.ndarray:
    """Soft weight c_t in [0, 1] of each face (see the module docstring), (m,) float64."""
    s = analysis.stretch
    live = ~analysis.flagged
    w = np.where(live, s, 0.0)
    if params.consistency_power > 0:
        w = w * analysis.consistency**params.consistency_power
    if params.significance > 0 and live.any():
        tau = float(np.quantile(s[live], params.significance))
        if tau > 0:
            w = w * np.minimum(1.0, s / tau) ** 2
    pos = w[w > 0]
    if pos.size == 0:
        return np.zeros_like(s)
    top = float(np.quantile(pos, 0.95))
    return np.clip(w / top, 0.0, 1.0) if top > 0 else np.zeros_like(s)


def build_constraints(
    conn: FaceConnection, analysis: AnalysisResult, params: FieldParams, curvature: CurvatureResult | None = None
) -> FieldConstraints:
    """Assemble the soft targets and hard constraints for :func:`solve_field`."""
    m = conn.n_faces
    if analysis.theta_bar.shape != (m,):
        raise ParameterError(f"analysis has {analysis.theta_bar.shape[0]} faces, the mesh has {m}")
    scale = params.soft_scale * conn.area / max(conn.total_area, 1e-300)
    wdef = deformation_weights(analysis, params)
    # the analysis and the curvature give angles in the reference bases; an averaged-metric
    # connection has its own (identical without a metric)
    theta_bar = conn.from_reference_angles(analysis.theta_bar)
    targets = [(scale * wdef, theta_bar)]
    wcurv = np.zeros(m)
    if curvature is not None and params.curvature_weight > 0:
        wcurv = params.curvature_weight * curvature.anisotropy_min * curvature.stability * (1.0 - wdef)
        targets.append((scale * wcurv, conn.from_reference_angles(curvature.angle)))
    hard_f, hard_a, hard_s = [], [], []
    if params.hard_constraints:
        if curvature is None:
            raise ParameterError("hard curvature constraints need the curvature of the poses")
        sel = np.nonzero(curvature.anisotropy_min > params.anisotropy_threshold)[0]
        hard_f.append(sel)
        hard_a.append(conn.from_reference_angles(curvature.angle[sel], sel))
        hard_s.append(np.full(sel.size, 2, np.int8))
    if params.boundary_alignment and conn.boundary_edges.size:
        faces, ang = boundary_tangent_angles(conn)
        # a face with two boundary edges keeps the longer one
        lens = np.linalg.norm(
            conn.V[conn.topo.edges[conn.boundary_edges, 1]] - conn.V[conn.topo.edges[conn.boundary_edges, 0]], axis=1
        )
        order = np.lexsort((-lens, faces))
        faces, ang = faces[order], ang[order]
        first = np.ones(faces.size, bool)
        first[1:] = faces[1:] != faces[:-1]
        hard_f.append(faces[first])
        hard_a.append(ang[first])
        hard_s.append(np.full(int(first.sum()), 1, np.int8))
    if hard_f:
        hf = np.concatenate(hard_f)
        ha = np.concatenate(hard_a)
        hs = np.concatenate(hard_s)
        # boundary alignment wins over curvature on faces that have both (it comes last)
        rev = np.arange(hf.size)[::-1]
        _, keep = np.unique(hf[rev], return_index=True)
        keep = rev[keep]
        hf, ha, hs = hf[keep], ha[keep], hs[keep]
    else:
        hf, ha, hs = np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.int8)
    return FieldConstraints(targets, hf.astype(np.int64), ha, hs, wdef, wcurv, ~analysis.flagged, theta_bar.copy())


# ----------------------------------------------------------------------------- energy


def field_energy(
    conn: FaceConnection, cons: FieldConstraints, alpha: float, theta: np.ndarray, p: np.ndarray
) -> tuple[float, float]:
    """The two terms of energy (1), (E_smooth, E_soft), each before its (1 - alpha) / alpha factor.

    The soft term takes each target's nearest representative modulo pi/2.
    """
    r = edge_residual(conn, theta, p)
    e_smooth = float(np.sum(conn.omega * r * r))
    e_soft = 0.0
    for w, a in cons.targets:
        d = wrap_angle(theta - a, HALF_PI)
        e_soft += float(np.sum(w * d * d))
    return e_smooth, e_soft


# ----------------------------------------------------------------------------- relaxed solver


def _connection_laplacian(conn: FaceConnection) -> sp.csr_matrix:
    """Hermitian L with u^H L u = sum_e w_e |u_t1 - exp(4 i kappa) u_t0|^2."""
    m = conn.n_faces
    t0, t1 = conn.e_faces[:, 0], conn.e_faces[:, 1]
    w = conn.omega
    r = np.exp(4j * conn.kappa)
    rows = np.concatenate([t0, t1, t1, t0])
    cols = np.concatenate([t0, t1, t0, t1])
    vals = np.concatenate([w.astype(complex), w.astype(complex), -w * r, -w * np.conj(r)])
    return sp.csr_matrix((vals, (rows, cols)), shape=(m, m))


def _face_components(conn: FaceConnection) -> tuple[int, np.ndarray]:
    _, n, labels = dual_graph(conn)
    return n, labels


def _smallest_eigvec(L: sp.spmatrix, mass: np.ndarray, iters: int = 60) -> np.ndarray:
    """Eigenvector of L u = lambda M u with the smallest eigenvalue (inverse iteration)."""
    m = L.shape[0]
    if m == 1:
        return np.ones(1, complex)
    shift = 1e-8 * float(np.abs(L.diagonal()).mean() or 1.0)
    lu = spla.splu((L + shift * sp.diags(mass)).tocsc())
    rng = np.random.default_rng(12345)  # deterministic start
    u = rng.normal(size=m) + 1j * rng.normal(size=m)
    prev = None
    for _ in range(iters):
        u = lu.solve(mass * u)
        u /= np.sqrt(np.real(np.vdot(u, mass * u)))
        ray = np.real(np.vdot(u, L @ u))
        if prev is not None and abs(ray - prev) <= 1e-12 * max(abs(ray), 1e-300):
            break
        prev = ray
    return u


def solve_relaxed(conn: FaceConnection, cons: FieldConstraints, alpha: float) -> np.ndarray:
    """The relaxed (4th-power) field; returns angles theta (m,) in [-pi/4, pi/4)."""
    m = conn.n_faces
    if alpha >= 1.0:
        # alpha = 1 returns theta_bar wherever it is defined; the rest is filled smoothly
        fixed = np.zeros(m, bool)
        fixed[cons.live] = True
        val = np.exp(4j * cons.theta_bar)
        fixed[cons.hard_faces] = True
        val[cons.hard_faces] = np.exp(4j * cons.hard_angle)
        return _dirichlet_fill(conn, fixed, val)
    L = _connection_laplacian(conn)
    d = np.zeros(m)
    b = np.zeros(m, complex)
    for w, a in cons.targets:
        d += w
        b += w * np.exp(4j * a)
    K = ((1.0 - alpha) * L + alpha * sp.diags(d)).tocsr()
    rhs = alpha * b
    fixed = np.zeros(m, bool)
    fixed[cons.hard_faces] = True
    uh = np.zeros(m, complex)
    uh[cons.hard_faces] = np.exp(4j * cons.hard_angle)
    ncomp, labels = _face_components(conn)
    u = np.zeros(m, complex)
    # components that no soft or hard constraint touches get the smoothest field
    comp_soft = np.bincount(labels, weights=alpha * d, minlength=ncomp)
    comp_hard = np.bincount(labels, weights=fixed.astype(float), minlength=ncomp)
    dmax = float(d.max()) if d.size else 0.0
    free_comp = (comp_hard == 0) & (comp_soft <= 1e-9 * max(dmax, 1e-300) * max(alpha, 1e-300) + 1e-300)
    solve_mask = ~free_comp[labels]
    for c in np.nonzero(free_comp)[0]:
        idx = np.nonzero(labels == c)[0]
        u[idx] = _smallest_eigvec(L[idx][:, idx], conn.area[idx] / max(conn.area[idx].mean(), 1e-300))
    free = solve_mask & ~fixed
    if free.any():
        Kff = K[free][:, free]
        r = rhs[free] - K[free][:, fixed] @ uh[fixed]
        u[free] = solve_hermitian(Kff, r, "field smoothing")
    u[fixed] = uh[fixed]
    if not np.all(np.isfinite(u)):
        raise StageError("field smoothing", "the relaxed solve produced non-finite values")
    return 0.25 * np.angle(u)


def _dirichlet_fill(conn: FaceConnection, fixed: np.ndarray, val: np.ndarray) -> np.ndarray:
    u = val.copy()
    if not fixed.any():
        return 0.25 * np.angle(_smallest_eigvec(_connection_laplacian(conn), conn.area / conn.area.mean()))
    free = ~fixed
    if free.any():
        L = _connection_laplacian(conn)
        ncomp, labels = _face_components(conn)
        has_fixed = np.bincount(labels, weights=fixed.astype(float), minlength=ncomp) > 0
        solvable = free & has_fixed[labels]
        if solvable.any():
            u[solvable] = solve_hermitian(
                L[solvable][:, solvable], -L[solvable][:, fixed] @ val[fixed], "field smoothing"
            )
        for c in np.nonzero(~has_fixed)[0]:
            idx = np.nonzero(labels == c)[0]
            u[idx] = _smallest_eigvec(L[idx][:, idx], conn.area[idx] / conn.area[idx].mean())
    return 0.25 * np.angle(u)


# ----------------------------------------------------------------------------- mixed-integer solver


@numba.njit(cache=True)
def _comb_tree(order, pred, theta, kappa_to, out):
    """Comb angles along a BFS tree: out[t] = out[parent] + kappa + the nearest pi/2 step to theta[t]."""
    h = 0.5 * np.pi
    for k in range(order.shape[0]):
        t = order[k]
        par = pred[t]
        if par < 0:
            out[t] = theta[t]
        else:
            base = out[par] + kappa_to[t]
            d = theta[t] - base
            out[t] = base + d - h * np.floor(d / h + 0.5)


def _spanning_tree(conn: FaceConnection, start: np.ndarray | None = None):
    """BFS trees of the dual graph, one per component.

    Returns
    -------
    order : (m,) int64 faces in BFS order; pred : (m,) parent face (-1 at roots);
    tree_edge : (ei,) bool, interior edges of the tree; kappa_to : (m,) transport
    angle from the parent to each face.
    """
    m = conn.n_faces
    t0 = conn.e_faces[:, 0]
    g, ncomp, labels = dual_graph(conn)
    order_all, pred_all = [], np.full(m, -1, np.int64)
    roots = []
    for c in range(ncomp):
        faces = np.nonzero(labels == c)[0]
        root = faces[0] if start is None else faces[np.argmax(start[faces])]
        roots.append(root)
        order, pred = breadth_first_order(g, root, directed=False, return_predecessors=True)
        order_all.append(order)
        sel = pred[order] >= 0
        pred_all[order[sel]] = pred[order][sel]
    order = np.concatenate(order_all).astype(np.int64)
    child = np.nonzero(pred_all >= 0)[0]
    par = pred_all[child]
    e = np.asarray(g[par, child]).ravel().astype(np.int64) - 1
    tree_edge = np.zeros(t0.size, bool)
    tree_edge[e] = True
    kappa_to = np.zeros(m)
    # edge e goes t0 -> t1 with kappa; from parent to child it is +kappa if parent is t0
    kappa_to[child] = np.where(t0[e] == par, conn.kappa[e], -conn.kappa[e])
    return order, pred_all, tree_edge, kappa_to, labels, np.array(roots, np.int64)


def _solve_angles(conn, cons, alpha, fixed_e, c_e, reps, hard_vals, pinned, reuse=None):
    """Minimise the quadratic energy in theta for fixed jumps (edges ``fixed_e``);
    ``reuse``: see :func:`~core.linalg.solve_spd`."""
    m = conn.n_faces
    t0, t1 = conn.e_faces[fixed_e, 0], conn.e_faces[fixed_e, 1]
    w = (1.0 - alpha) * conn.omega[fixed_e]
    rows = np.concatenate([t0, t1, t0, t1])
    cols = np.concatenate([t0, t1, t1, t0])
    vals = np.concatenate([w, w, -w, -w])
    A = sp.csr_matrix((vals, (rows, cols)), shape=(m, m))
    b = np.bincount(t1, weights=w * c_e, minlength=m) - np.bincount(t0, weights=w * c_e, minlength=m)
    d = np.zeros(m)
    for (wt, _), g in zip(cons.targets, reps):
        d += alpha * wt
        b += alpha * wt * g
    A = A + sp.diags(d)
    fixed = np.zeros(m, bool)
    fixed[cons.hard_faces] = True
    fixed[pinned] = True
    x = hard_vals.copy()
    free = ~fixed
    if free.any():
        r = b[free] - A[free][:, fixed] @ x[fixed]
        x[free] = solve_spd(A[free][:, free], r, "field smoothing", reuse)
    if not np.all(np.isfinite(x)):
        raise StageError("field smoothing", "the mixed-integer solve produced non-finite values")
    return x


def solve_miq(
    conn: FaceConnection,
    cons: FieldConstraints,
    alpha: float,
    theta0: np.ndarray,
    progress: Progress | None = None,
    batch_tol: float = 0.1,
    max_rounds: int = 60,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Greedy mixed-integer smoothing from an initial field (see the module docstring).

    Returns
    -------
    theta : (m,) float64
        Angles consistent with ``p`` (not wrapped).
    p : (ei,) int64
        Period jumps of the interior edges.
    rounds : int
        Number of re-solves.
    """
    prog = as_progress(progress)
    m = conn.n_faces
    if alpha >= 1.0:
        th = np.asarray(theta0, float).copy()
        return th, period_jumps(conn, th), 0
    order, pred, tree_edge, kappa_to, labels, roots = _spanning_tree(conn, cons.soft_total())
    theta = np.empty(m)
    _comb_tree(order, pred, np.asarray(theta0, float), kappa_to, theta)

    def representatives(th):
        reps = []
        for _, a in cons.targets:
            reps.append(th - wrap_angle(th - a, HALF_PI))
        hv = th.copy()
        hv[cons.hard_faces] = th[cons.hard_faces] - wrap_angle(th[cons.hard_faces] - cons.hard_angle, HALF_PI)
        return reps, hv

    ncomp = roots.size
    has_anchor = np.bincount(labels, weights=cons.soft_total() * alpha, minlength=ncomp) > 0
    has_anchor |= np.bincount(labels[cons.hard_faces], minlength=ncomp) > 0 if cons.hard_faces.size else False
    pinned = roots[~has_anchor]
    t0, t1 = conn.e_faces[:, 0], conn.e_faces[:, 1]
    p = np.zeros(t0.size, np.int64)
    fixed = tree_edge.copy()
    free = np.nonzero(~fixed)[0]
    rounds = 0
    total_free = max(free.size, 1)
    reps, hv = representatives(theta)
    while free.size:
        prog.update("field: integer rounding", 1.0 - free.size / total_free)
        pt = (theta[t1[free]] - theta[t0[free]] - conn.kappa[free]) / HALF_PI
        dist = np.abs(pt - np.rint(pt))
        pick = dist < batch_tol if rounds < max_rounds else np.ones(free.size, bool)
        if rounds > 0:
            # later batches: the closest third of what is left as well
            k = min(free.size, max(1, -(-free.size // 3)))
            pick[np.argpartition(dist, k - 1)[:k]] = True
        p[free[pick]] = np.rint(pt[pick]).astype(np.int64)
        fixed[free[pick]] = True
        free = free[~pick]
        fe = np.nonzero(fixed)[0]
        theta = _solve_angles(conn, cons, alpha, fe, conn.kappa[fe] + p[fe] * HALF_PI, reps, hv, pinned)
        reps, hv = representatives(theta)
        rounds += 1
    # a last solve with every representative settled
    fe = np.nonzero(fixed)[0]
    theta = _solve_angles(conn, cons, alpha, fe, conn.kappa[fe] + p[fe] * HALF_PI, reps, hv, pinned)
    prog.update("field: integer rounding", 1.0)
    return theta, p, rounds + 1


def resolve_angles(
    conn: FaceConnection,
    cons: FieldConstraints,
    alpha: float,
    theta: np.ndarray,
    p: np.ndarray,
    reuse: dict | None = None,
) -> np.ndarray:
    """Minimise energy (1) over the angles with every period jump fixed to ``p``.

    ``reuse``: a dict kept across calls on one mesh whose constraints differ only in
    their soft weights (released faces): the system's sparsity pattern is then the
    same, and its ordering is computed once (see :func:`~core.linalg.solve_spd`)."""
    ncomp, labels = _face_components(conn)
    anchored = np.bincount(labels, weights=cons.soft_total() * alpha, minlength=ncomp) > 0
    if cons.hard_faces.size:
        anchored |= np.bincount(labels[cons.hard_faces], minlength=ncomp) > 0
    roots = np.array([np.nonzero(labels == c)[0][0] for c in np.nonzero(~anchored)[0]], np.int64)
    reps = [theta - wrap_angle(theta - a, HALF_PI) for _, a in cons.targets]
    hv = np.asarray(theta, float).copy()
    hv[cons.hard_faces] = theta[cons.hard_faces] - wrap_angle(theta[cons.hard_faces] - cons.hard_angle, HALF_PI)
    fe = np.arange(conn.inner.size)
    return _solve_angles(conn, cons, alpha, fe, conn.kappa + p * HALF_PI, reps, hv, roots, reuse)


# ----------------------------------------------------------------------------- singularities


def singularities(
    conn: FaceConnection, theta: np.ndarray, p: np.ndarray, smooth_boundary: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Singular vertices and their indices in quarter turns (+1: valence 3, -1: valence 5).

    Returns
    -------
    interior, interior_index : (s,) int64
        Singularities at interior vertices.
    boundary, boundary_index : (c,) int64
        Boundary vertices whose index is not 0 (corners), measured against the
        boundary's smoothed tangent when ``smooth_boundary``.
    """
    tangent = boundary_tangent_angles(conn)[1] if (smooth_boundary and conn.boundary_edges.size) else None
    idx = vertex_indices(conn, theta, p, tangent)
    sv = np.nonzero(idx != 0)[0]
    b = conn.boundary_vertex[sv]
    return sv[~b].astype(np.int64), idx[sv[~b]], sv[b].astype(np.int64), idx[sv[b]]


# ----------------------------------------------------------------------------- driver


def _constrained_directions(conn: FaceConnection, cons: FieldConstraints) -> np.ndarray:
    full = np.zeros(conn.n_faces)
    full[cons.hard_faces] = cons.hard_angle
    return conn.to_3d(full)[cons.hard_faces]


@dataclass(frozen=True)
class FieldResult:
    """A smoothed cross field on the reference mesh.

    Attributes
    ----------
    theta : (m,) float64
        Angle of the cross per face, in the connection's bases (the faces' tangent
        bases; metric coordinates with the averaged metric) (consistent with
        ``period_jumps``; reduce modulo pi/2 for display).
    direction, direction2 : (m, 3) float64
        The cross's two arms as unit vectors in the faces' planes.
    period_jumps : (ei,) int64
        p of each interior edge (``conn.inner`` order): theta_t1 = theta_t0 + kappa + p pi/2 + r.
    edge_ids : (ei,) int64
        The interior edges (indices into the mesh's edge list).
    singular_vertices : (s,) int64
        Interior singular vertices.
    singular_index : (s,) int64
        Quarter turns: +1 valence 3, -1 valence 5.
    boundary_singular_vertices, boundary_singular_index : (c,) int64
        Boundary vertices with a non-zero index (measured against the boundary's
        smoothed tangent): +1 a convex corner of the quad layout, -1 a concave one.
    energy_smooth, energy_soft : float
        The terms of energy (1) before their (1 - alpha) / alpha factors.
    energy : float
        (1 - alpha) energy_smooth + alpha energy_soft.
    constrained_faces : (h,) int64
    constrained_angle : (h,) float64
    constraint_source : (h,) int8
        1 boundary alignment, 2 curvature.
    constrained_direction : (h, 3) float64
        The constrained directions as unit vectors (for display).
    metric : (m, 2, 2) float64 or None
        The averaged metric M the field was computed in, in the reference faces'
        bases, scaled to the reference's total area (None: the reference pose's
        metric). The two arms are perpendicular in it.
    soft_weight : (m,) float64
        The deformation weight c_t in [0, 1].
    curvature_weight : (m,) float64
    solver : str
    rounds : int
        Re-solves of the mixed-integer solver (1 for relaxed).
    cancelled_pairs : int
    seconds : float
    params : FieldParams
    """

    theta: np.ndarray
    direction: np.ndarray
    direction2: np.ndarray
    period_jumps: np.ndarray
    edge_ids: np.ndarray
    singular_vertices: np.ndarray
    singular_index: np.ndarray
    boundary_singular_vertices: np.ndarray
    boundary_singular_index: np.ndarray
    energy_smooth: float
    energy_soft: float
    energy: float
    constrained_faces: np.ndarray
    constrained_angle: np.ndarray
    constraint_source: np.ndarray
    constrained_direction: np.ndarray
    soft_weight: np.ndarray
    curvature_weight: np.ndarray
    solver: str
    rounds: int
    cancelled_pairs: int
    seconds: float
    params: FieldParams = field(default_factory=FieldParams)
    metric: np.ndarray | None = None

    @property
    def n_singularities(self) -> int:
        return int(self.singular_vertices.size)

    def counts(self) -> tuple[int, int]:
        """(valence-3 count, valence-5 count), counting |index| > 1 as several."""
        return int(self.singular_index[self.singular_index > 0].sum()), int(
            -self.singular_index[self.singular_index < 0].sum()
        )


def _cancel_rounds(conn, cons, params, theta, p, prog, max_rounds: int = 3):
    """Cancel close pairs (:func:`cancel_pairs`), release the soft targets around each
    path (two rings of faces around its vertices) so the field can unwind there, and
    re-solve. A cancellation that still leaves an edge turning by more than pi/4
    (the pair was a real feature of the targets, not noise) is undone."""
    radius = params.pair_radius * np.sqrt(conn.total_area)
    edge_len = float(np.linalg.norm(conn.V[conn.topo.edges[:, 1]] - conn.V[conn.topo.edges[:, 0]], axis=1).mean())
    hops = int(np.ceil(2.0 * radius / max(edge_len, 1e-300)))
    vf_ptr, vf_idx = vertex_faces(conn)
    cancelled = 0
    solves = 0
    rejected: set[tuple[int, int]] = set()
    reuse: dict = {}  # every re-solve has all jumps fixed: one pattern
    for _ in range(max_rounds):
        prog.check()
        p_new, paths, pedges = cancel_pairs(conn, theta, p, hops, cons.hard_faces, max_distance=radius)
        keep = [i for i, pa in enumerate(paths) if (int(pa[0]), int(pa[-1])) not in rejected]
        if not keep:
            break
        if len(keep) < len(paths):  # redo the jumps with only the pairs not rejected before
            p_new = p.copy()
            for i in keep:
                apply_path(conn, p_new, paths[i], pedges[i])
            paths = [paths[i] for i in keep]
            pedges = [pedges[i] for i in keep]
        released = [ring_faces(vf_ptr, vf_idx, conn.F, pa) for pa in paths]
        trial_cons = cons.with_released(np.concatenate(released))
        trial = resolve_angles(conn, trial_cons, params.alpha, theta, p_new, reuse)
        solves += 1
        bad_edges = np.abs(edge_residual(conn, trial, p_new)) > 0.25 * np.pi + 1e-9
        good = []
        for i, fs in enumerate(released):
            mask = np.zeros(conn.n_faces, bool)
            mask[fs] = True
            touch = bad_edges & (mask[conn.e_faces[:, 0]] | mask[conn.e_faces[:, 1]])
            if touch.any():
                rejected.add((int(paths[i][0]), int(paths[i][-1])))
            else:
                good.append(i)
        if len(good) < len(paths):
            p_new = p.copy()
            for i in good:
                apply_path(conn, p_new, paths[i], pedges[i])
            if not good:
                continue
            trial_cons = cons.with_released(np.concatenate([released[i] for i in good]))
            trial = resolve_angles(conn, trial_cons, params.alpha, theta, p_new, reuse)
            solves += 1
        theta, p, cons = trial, p_new, trial_cons
        cancelled += len(good)
    return theta, p, cons, cancelled, solves


def solve_field(
    conn: FaceConnection, cons: FieldConstraints, params: FieldParams, progress: Progress | None = None
) -> tuple[np.ndarray, np.ndarray, int]:
    """One solve with the chosen solver: (theta, p, rounds)."""
    theta = solve_relaxed(conn, cons, params.alpha)
    if params.solver == "relaxed":
        return theta, period_jumps(conn, theta), 1
    return solve_miq(conn, cons, params.alpha, theta, progress)


def smooth_field(
    conn: FaceConnection,
    analysis: AnalysisResult,
    params: FieldParams | None = None,
    curvature: CurvatureResult | None = None,
    progress: Progress | None = None,
) -> FieldResult:
    """Smooth the analysis' cross field on the reference mesh (energy (1)).

    Parameters
    ----------
    conn : FaceConnection
        Of the reference frame.
    analysis : AnalysisResult
        theta_bar, s_t, consistency per face.
    params : FieldParams, optional
    curvature : CurvatureResult, optional
        Needed for the curvature fallback (``curvature_weight > 0``) and for hard
        curvature constraints.
    progress : Progress, optional

    Returns
    -------
    FieldResult
    """
    params = params or FieldParams()
    prog = as_progress(progress)
    t_start = time.perf_counter()
    prog.update("field", 0.0)
    cons = build_constraints(conn, analysis, params, curvature)
    theta = solve_relaxed(conn, cons, params.alpha)
    if params.solver == "miq":
        theta, p, rounds = solve_miq(conn, cons, params.alpha, theta, prog)
    else:
        p, rounds = period_jumps(conn, theta), 1
    cancelled = 0
    if params.cancel_pairs and params.pair_radius > 0 and params.alpha < 1.0:
        theta, p, cons, cancelled, extra = _cancel_rounds(conn, cons, params, theta, p, prog)
        rounds += extra
    sv, si, bv, bi = singularities(conn, theta, p)
    es, ef = field_energy(conn, cons, params.alpha, theta, p)
    prog.update("field", 1.0)
    return FieldResult(
        theta=theta,
        direction=conn.to_3d(theta),
        direction2=conn.to_3d(theta + HALF_PI),
        period_jumps=p,
        edge_ids=conn.inner.copy(),
        singular_vertices=sv,
        singular_index=si,
        boundary_singular_vertices=bv,
        boundary_singular_index=bi,
        energy_smooth=es,
        energy_soft=ef,
        energy=(1 - params.alpha) * es + params.alpha * ef,
        constrained_faces=cons.hard_faces,
        constrained_angle=cons.hard_angle,
        constraint_source=cons.hard_source,
        constrained_direction=_constrained_directions(conn, cons),
        soft_weight=cons.deformation_weight,
        curvature_weight=cons.curvature_weight,
        solver=params.solver,
        rounds=rounds,
        cancelled_pairs=cancelled,
        seconds=time.perf_counter() - t_start,
        params=params,
        metric=None if conn.metric is None else np.einsum("tij,tjk->tik", conn.metric, conn.metric),
    )
