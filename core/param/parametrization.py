"""Seamless integer-grid parametrization guided by a cross field (MIQ).

Unknowns are (u, v) per vertex of the cut mesh (:mod:`core.param.cut`). The energy

    sum_t w_t A_t (|grad u - h X_t|^2 + |grad v - h Y_t|^2)

pulls the gradients towards the combed cross (X_t, Y_t) scaled by h. Across a seam
arc the two sides satisfy uv_right = R^r uv_left + T_arc. The right-hand copies of
vertices inside an arc are eliminated through that relation (the system stays small
and exact); at arc ends (singular, branch and boundary vertices) the relations are
kept as linear constraints of a KKT system. Integer variables: both translations of
every arc, both coordinates of every singular vertex, and, with boundary alignment,
the constant coordinate of each boundary stretch. One vertex per component is pinned
at the origin.

Greedy rounding: solve the relaxed problem, round every integer variable within
``rounding_tolerance`` of an integer (or, when none is, the closest
``batch_fraction`` of them, at least one), fix them, re-solve, repeat
(:mod:`core.param.rounding`: one factorisation, the fixed variables added through a Schur
complement). Stiffening:
faces whose Jacobian is flipped or distorted get their weight raised and the
continuous variables are re-solved, before rounding (on the relaxed map) and after.
The validity report is computed from the final corner coordinates only
(:func:`check_integer_grid`), independently of how they were built.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numba
import numpy as np
import scipy.sparse as sp

from ..errors import ParameterError, StageError
from ..field.connection import FaceConnection, boundary_tangent_angles
from ..field.smoothing import singularities
from ..geometry import ROT, uv_signed_area, vertex_face_incidence
from ..layout import simplify_for_grid
from ..linalg import solve_kkt
from ..params import ParamParams
from ..progress import Progress, as_progress
from .cut import CutMesh, cut_mesh, seam_adjacency
from .rounding import IncrementalFix, greedy_round
from .untangle import fold_region, repair_folds


@dataclass(frozen=True)
class ParamReport:
    """Validity of an integer-grid map (see :func:`check_integer_grid`).

    Distortions are measured on the triangles with positive UV area: angle
    distortion |J|^2 / (2 det J) - 1 (0 for a conformal map), its mean weighted by
    3D area with each triangle's value capped at 10, and its maximum; area distortion
    as the 95th percentile of |log(det J / h^2)|.
    """

    flipped: int
    degenerate: int
    integer_residual: float
    seam_residual: float
    singular_residual: float
    boundary_residual: float
    quads_estimate: float
    angle_distortion_mean: float
    angle_distortion_max: float
    area_distortion_p95: float


@dataclass(frozen=True)
class ParamResult:
    """A seamless integer-grid map of the reference mesh.

    Attributes
    ----------
    uv : (m, 3, 2) float64
        Per-corner coordinates.
    cut : CutMesh
        Combed field, seams and cut-mesh vertices.
    theta, period_jumps : (m,), (ei,)
        The field actually used (after cancelling pairs closer than the grid spacing).
    cancelled_pairs : int
    uv_vertices : (nc, 2) float64
        Coordinates of the cut-mesh vertices (``uv = uv_vertices[cut.Fc]``).
    translations : (a, 2) float64
        Integer translation of each seam arc (``cut.arcs`` order).
    singular_vertices : (s,) int64
    h : float
        Gradient scale (quads per unit length).
    report : ParamReport
    timings : dict
    rounds : int
    stiffening : int
    params : ParamParams
    """

    uv: np.ndarray
    cut: CutMesh
    uv_vertices: np.ndarray
    theta: np.ndarray
    period_jumps: np.ndarray
    cancelled_pairs: int
    translations: np.ndarray
    singular_vertices: np.ndarray
    h: float
    report: ParamReport
    timings: dict
    rounds: int
    stiffening: int
    params: ParamParams = field(default_factory=ParamParams)
    smoothed_vertices: int = 0


# ----------------------------------------------------------------------------- checks


def check_integer_grid(
    conn: FaceConnection, uv: np.ndarray, singular: np.ndarray, boundary_edges: np.ndarray | None = None
) -> dict:
    """Check the integer-grid property of per-corner coordinates, independently.

    Across every interior edge (a, b) between faces t and t' there must be k in 0..3
    and an integer vector T with uv_t'(x) = R^k uv_t(x) + T at x = a and x = b;
    singular vertices must sit at integer points; every edge of ``boundary_edges``
    (indices into the mesh's edges; the aligned boundary) must lie on an integer
    iso-line (u or v constant and integer).

    Returns
    -------
    dict with ``seam`` (largest mismatch of the rotated edge vectors), ``translation``
    (largest distance of T from Z^2), ``singular``, ``boundary`` residuals,
    ``rotation`` (ei,) the k per interior edge, ``flipped`` and ``degenerate``
    counts.
    """
    F = conn.F
    edges = conn.topo.edges[conn.inner]
    t0, t1 = conn.e_faces[:, 0], conn.e_faces[:, 1]

    def at(faces, verts):
        k = np.argmax(F[faces] == verts[:, None], axis=1)
        return uv[faces, k]

    a0, b0 = at(t0, edges[:, 0]), at(t0, edges[:, 1])
    a1, b1 = at(t1, edges[:, 0]), at(t1, edges[:, 1])
    d0 = b0 - a0
    d1 = b1 - a1
    errs = np.stack([np.linalg.norm(d0 @ R.T - d1, axis=1) for R in ROT], 1)
    k = np.argmin(errs, axis=1)
    seam = float(errs[np.arange(k.size), k].max()) if k.size else 0.0
    Rk = np.stack(ROT)[k]
    T = a1 - np.einsum("eij,ej->ei", Rk, a0)
    T2 = b1 - np.einsum("eij,ej->ei", Rk, b0)
    trans = float(
        max(
            np.abs(T - np.rint(T)).max(initial=0.0),
            np.abs(T2 - np.rint(T2)).max(initial=0.0),
            np.abs(T - T2).max(initial=0.0),
        )
    )
    sres = 0.0
    for v in np.asarray(singular, np.int64).tolist():
        rows, cols = np.nonzero(F == v)
        c = uv[rows, cols]
        sres = max(sres, float(np.abs(c - np.rint(c)).max(initial=0.0)))
    bres = 0.0
    if boundary_edges is not None and len(boundary_edges):
        be = np.asarray(boundary_edges, np.int64)
        ef = conn.topo.edge_faces[be]
        f = np.where(ef[:, 0] >= 0, ef[:, 0], ef[:, 1])
        ua = at(f, conn.topo.edges[be, 0])
        ub = at(f, conn.topo.edges[be, 1])
        # the constant coordinate is the one that changes least along the edge
        const = np.argmin(np.abs(ub - ua), axis=1)
        i = np.arange(be.size)
        va, vb = ua[i, const], ub[i, const]
        bres = float(max(np.abs(va - vb).max(initial=0), np.abs(va - np.rint(va)).max(initial=0)))
    area = uv_signed_area(uv)
    scale = max(float(np.median(np.abs(area))), 1e-300)
    return {
        "seam": seam,
        "translation": trans,
        "singular": sres,
        "boundary": bres,
        "rotation": k,
        "flipped": int((area < -1e-12 * scale).sum()),
        "degenerate": int((np.abs(area) <= 1e-12 * scale).sum()),
    }


# ----------------------------------------------------------------------------- assembly


def _gradient_operator(conn: FaceConnection, Fc: np.ndarray, n_cut: int) -> tuple[sp.csr_matrix, np.ndarray]:
    """G (2m, nc): rows 2t, 2t+1 give the gradient of a per-vertex function on face t
    in the face's tangent basis; also the faces' doubled areas (m,)."""
    V, F = conn.V, conn.F
    x, y = conn.basis.x, conn.basis.y
    q = np.zeros((F.shape[0], 3, 2))
    for k in range(3):
        d = V[F[:, k]] - V[F[:, 0]]
        q[:, k, 0] = (d * x).sum(1)
        q[:, k, 1] = (d * y).sum(1)
    D = q[:, 1, 0] * q[:, 2, 1] - q[:, 1, 1] * q[:, 2, 0]
    Ds = np.where(np.abs(D) > 1e-300, D, 1.0)
    rows, cols, vals = [], [], []
    m = F.shape[0]
    for k in range(3):
        e = q[:, (k + 2) % 3] - q[:, (k + 1) % 3]
        gx, gy = -e[:, 1] / Ds, e[:, 0] / Ds
        rows += [2 * np.arange(m), 2 * np.arange(m) + 1]
        cols += [Fc[:, k], Fc[:, k]]
        vals += [gx, gy]
    G = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(2 * m, n_cut))
    return G, D


class _System:
    """Reduced unknowns y, the map z = P y to the cut-mesh coordinates z = [u0, v0, u1, ...],
    constraints D y = 0, and which y are integer.

    Built in phases: the role of every cut-vertex coordinate (free, eliminated on a
    seam arc's interior, or an aligned boundary group's iso-value), the variables,
    P, the seam constraints at the arcs' ends, the integer variables and the
    (iso-value, integer) pairs that must differ."""

    def __init__(self, conn: FaceConnection, cut: CutMesh, boundary_alignment: bool, min_perimeter: float = 0.0):
        self.nc = cut.n_vertices
        # arc-interior copies on the right of a seam follow their left copy
        self.elim: dict[int, tuple[int, int]] = {}
        for ai, arc in enumerate(cut.arcs):
            for j in range(1, arc.vertices.size - 1):
                self.elim[int(arc.right[j])] = (ai, int(arc.left[j]))
        # boundary stretches: groups of boundary edges with the same constant coordinate
        self._groups: dict = {}  # (copy, coord) -> group id
        self.n_groups = 0
        self.aligned_boundary = np.zeros(0, np.int64)
        self.separated: list = []
        if boundary_alignment and conn.boundary_edges.size:
            bg = _boundary_groups(conn, cut, min_perimeter)
            self.n_groups, self._groups = bg.n_groups, bg.groups
            self.aligned_boundary, self.separated = bg.aligned, bg.separated
        self._number_variables(cut)
        self.P = self._coordinate_map(cut)
        self.D = self._seam_constraints(cut)
        self._integer_variables(conn, cut)
        self.avoid = self._avoid_pairs(conn, cut)

    def _number_variables(self, cut: CutMesh) -> None:
        """coord_var (nc, 2): the variable of each free coordinate (-1: eliminated or
        a group's); then two translations per arc (t_var) and one iso-value per group
        (s_var)."""
        nvar = 0
        coord_var = np.full((self.nc, 2), -1, np.int64)
        for c in range(self.nc):
            if c in self.elim:
                continue
            for k in range(2):
                if (c, k) in self._groups:
                    continue
                coord_var[c, k] = nvar
                nvar += 1
        self.coord_var = coord_var
        self.n_coord = nvar
        self.t_var = nvar + 2 * np.arange(len(cut.arcs))
        nvar += 2 * len(cut.arcs)
        self.s_var = nvar + np.arange(self.n_groups)
        self.nvar = nvar + self.n_groups

    def _coord_terms(self, c: int, k: int) -> list[tuple[int, float]]:
        """(var, coefficient) pairs giving z[2c + k] in terms of y (masters only)."""
        if self.coord_var[c, k] >= 0:
            return [(int(self.coord_var[c, k]), 1.0)]
        return [(int(self.s_var[self._groups[(c, k)]]), 1.0)]

    def _coordinate_map(self, cut: CutMesh) -> sp.csr_matrix:
        """P (2 nc, nvar): rows 2c + k (each row's terms in :meth:`_coord_terms`' order:
        an eliminated copy's from its left copy's coordinates, then the arc's translation)."""
        col = self.coord_var.copy()  # each master coordinate's variable
        for (c, k), g in self._groups.items():
            col[c, k] = self.s_var[g]
        elim = np.fromiter(self.elim.keys(), np.int64, len(self.elim))
        arc_of = np.fromiter((a for a, _ in self.elim.values()), np.int64, len(self.elim))
        left = np.fromiter((c for _, c in self.elim.values()), np.int64, len(self.elim))
        free = np.setdiff1d(np.arange(self.nc), elim)
        R = np.array(ROT, np.float64)[np.array([arc.rotation for arc in cut.arcs], np.int64)[arc_of]]
        rows, cols, vals = [2 * free, 2 * free + 1], [col[free, 0], col[free, 1]], [np.ones(2 * free.size)]
        for k in range(2):
            for j in range(2):
                on = R[:, k, j] != 0
                rows.append(2 * elim[on] + k)
                cols.append(col[left[on], j])
                vals.append(R[on, k, j])
            rows.append(2 * elim + k)
            cols.append(self.t_var[arc_of] + k)
            vals.append(np.ones(elim.size))
        return sp.csr_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(2 * self.nc, self.nvar)
        )

    def _seam_row(self, R: np.ndarray, L: int, Rc: int, k: int, tv: int) -> dict[int, float]:
        """Coordinate k of z_right - R z_left - T at one arc end, as {var: coefficient}."""
        row: dict[int, float] = {}
        for v, w in self._coord_terms(Rc, k) if Rc not in self.elim else []:
            row[v] = row.get(v, 0.0) + w
        for jj in range(2):
            if R[k, jj]:
                for v, w in self._coord_terms(L, jj):
                    row[v] = row.get(v, 0.0) - R[k, jj] * w
        row[tv] = row.get(tv, 0.0) - 1.0
        return {v: w for v, w in row.items() if w != 0.0}

    def _seam_constraints(self, cut: CutMesh) -> sp.csr_matrix:
        """D: z_right = R z_left + T at the arcs' ends, duplicate rows dropped."""
        drows = []
        for ai, arc in enumerate(cut.arcs):
            R = ROT[arc.rotation]
            for j in (0, arc.vertices.size - 1):
                # (at a cut's dead end, e.g. a singular vertex on one seam, L == Rc:
                # then the row reads (I - R) uv = T)
                L, Rc = int(arc.left[j]), int(arc.right[j])
                for k in range(2):
                    row = self._seam_row(R, L, Rc, k, int(self.t_var[ai] + k))
                    if row:
                        drows.append(row)
        uniq = {tuple(sorted(r.items())) for r in drows}
        r_i, c_i, v_i = [], [], []
        for i, r in enumerate(sorted(uniq)):
            for v, w in r:
                r_i.append(i)
                c_i.append(v)
                v_i.append(w)
        return sp.csr_matrix((v_i, (r_i, c_i)), shape=(len(uniq), self.nvar))

    def _integer_variables(self, conn: FaceConnection, cut: CutMesh) -> None:
        """integer: the translations, the iso-values and one copy per singular vertex
        (its other copies follow through the integer translations: rounding several
        copies independently can break the parity that the rotation about the
        singularity demands); sing_pairs: that copy's two variables."""
        ints: list = list(self.t_var) + list(self.t_var + 1) + list(self.s_var)
        sing = np.zeros(conn.V.shape[0], bool)
        sing[cut.singular] = True
        seen_v = set()
        sing_pairs = []
        coord_var = self.coord_var
        for c in np.nonzero(sing[cut.vertex_of])[0].tolist():
            v = int(cut.vertex_of[c])
            if v in seen_v or coord_var[c, 0] < 0 or coord_var[c, 1] < 0:
                continue
            seen_v.add(v)
            ints += [int(coord_var[c, 0]), int(coord_var[c, 1])]
            sing_pairs.append((int(coord_var[c, 0]), int(coord_var[c, 1])))
        self.integer = np.unique(np.array(ints, np.int64))
        self.sing_pairs = np.array(sing_pairs, np.int64).reshape(-1, 2)

    def _avoid_pairs(self, conn: FaceConnection, cut: CutMesh) -> list[tuple[int, int]]:
        """(iso-value variable, integer variable) pairs that must differ: a triangle
        with an aligned boundary edge whose third corner is a singular vertex on the
        same grid line would have zero area."""
        int_set = set(self.integer.tolist())
        avoid = set()
        if not self.aligned_boundary.size:
            return []
        ef = conn.topo.edge_faces[self.aligned_boundary]
        fb = np.where(ef[:, 0] >= 0, ef[:, 0], ef[:, 1])
        ev = conn.topo.edges[self.aligned_boundary]
        groups, coord_var = self._groups, self.coord_var
        for f, (a, b) in zip(fb.tolist(), ev.tolist()):
            corners = conn.F[f].tolist()
            ca, cb = int(cut.Fc[f, corners.index(a)]), int(cut.Fc[f, corners.index(b)])
            c3 = int(cut.Fc[f, 3 - corners.index(a) - corners.index(b)])
            for k in range(2):
                g = groups.get((ca, k))
                if g is not None and groups.get((cb, k)) == g and int(coord_var[c3, k]) in int_set:
                    avoid.add((int(self.s_var[g]), int(coord_var[c3, k])))
        return sorted(avoid)


@dataclass(frozen=True)
class _BoundaryGroups:
    """Integer iso-value groups of the aligned boundary.

    Attributes
    ----------
    n_groups : int
    groups : dict
        (cut-mesh copy, coordinate) -> group.
    aligned : (b,) int64
        The aligned boundary edges (indices into ``conn.topo.edges``).
    separated : list of (int, int)
        Pairs of groups of one coordinate on either side of a run of the other,
        which must not take equal values.
    """

    n_groups: int
    groups: dict
    aligned: np.ndarray
    separated: list


class _UnionFind:
    """Disjoint sets of hashable items (path halving)."""

    def __init__(self) -> None:
        self.parent: dict = {}

    def add(self, a) -> None:
        self.parent.setdefault(a, a)

    def find(self, a):
        parent = self.parent
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    def union(self, a, b) -> None:
        ra, rb = self.find(a), self.find(b)
        if ra != rb:
            self.parent[rb] = ra


def _cyclic_runs(order: np.ndarray, cls: np.ndarray) -> list[np.ndarray] | None:
    """The maximal runs of equal ``cls`` (k,) along a closed loop of boundary edges
    ``order`` (k,), the first starting at a change of class; None when the class
    never changes."""
    if cls.size == 0 or cls.min() == cls.max():
        return None
    start = int(np.nonzero(cls != np.roll(cls, 1))[0][0])
    seq, c = np.roll(order, -start), np.roll(cls, -start)
    return np.split(seq, np.nonzero(np.diff(c))[0] + 1)


def _boundary_groups(conn: FaceConnection, cut: CutMesh, min_perimeter: float = 0.0) -> _BoundaryGroups:
    """Boundary stretches: consecutive boundary edges (per cut-mesh copy) whose aligned
    direction is the same frame axis share one integer iso-value.

    Loops shorter than ``min_perimeter`` are left free: a hole smaller than a few
    quads cannot be outlined by grid lines, and aligning it collapses it onto a point.
    So are zig-zag edges (see :func:`~core.field.connection.boundary_tangent_angles`),
    loops that zig-zag over more than a quarter of their length, and straight runs
    shorter than two quad edges.

    Returns
    -------
    _BoundaryGroups
    """
    from ..geometry import boundary_loops

    faces, tang, jagged = boundary_tangent_angles(conn, return_jagged=True)
    be = conn.topo.edges[conn.boundary_edges]
    ef = conn.topo.edge_faces[conn.boundary_edges]
    fwd = ef[:, 0] >= 0
    src = np.where(fwd, be[:, 0], be[:, 1])
    dst = np.where(fwd, be[:, 1], be[:, 0])
    loops = boundary_loops(conn.F, conn.topo)
    pos = {int(v): i for i, v in enumerate(src.tolist())}  # boundary edge leaving each vertex
    lens = np.linalg.norm(conn.V[dst] - conn.V[src], axis=1)
    loop_edges = [np.array([pos[int(v)] for v in loop.tolist() if int(v) in pos], np.int64) for loop in loops]
    short = np.zeros(conn.V.shape[0], bool)
    for loop, order in zip(loops, loop_edges):
        # a loop that zig-zags over a quarter of its length or more cannot be traced by
        # grid lines without folding the triangles next to it: it stays free too
        jag_share = jagged[order].mean() if order.size else 0.0
        if lens[order].sum() < min_perimeter or jag_share > 0.25:
            short[loop] = True
    # along which frame axis does the boundary run? u-axis (X) -> v constant (coord 1)
    rel = np.mod(tang - cut.theta[faces], np.pi)
    along_u = (rel < np.pi / 4) | (rel > 3 * np.pi / 4)
    const = np.where(along_u, 1, 0)
    # runs shorter than half a quad edge take their neighbours' class: otherwise the two
    # corners of a short run round onto one grid point
    if min_perimeter > 0:
        for loop, order in zip(loops, loop_edges):
            if short[loop[0]]:
                continue
            for _ in range(len(order)):
                runs = _cyclic_runs(order, const[order])
                if runs is None:
                    break
                rl = [lens[r].sum() for r in runs]
                k = int(np.argmin(rl))
                if rl[k] >= 0.125 * min_perimeter or len(runs) <= 4:
                    break
                const[runs[k]] = 1 - const[runs[k][0]]
    F, Fc = conn.F, cut.Fc

    def copy_at(f, v):
        return int(Fc[f, int(np.argmax(F[f] == v))])

    sets = _UnionFind()

    # runs shorter than two quad edges stay free as well: a grid line that long
    # cannot follow a boundary that turns that often
    free_run = np.zeros(src.size, bool)
    if min_perimeter > 0:
        for loop, order in zip(loops, loop_edges):
            if short[loop[0]]:
                continue
            for run in _cyclic_runs(order, np.where(jagged[order], 2, const[order])) or []:
                if lens[run].sum() < 0.25 * min_perimeter:  # min_perimeter is 8 quad edges
                    free_run[run] = True
    # an ear (a triangle with two boundary edges along one axis) would have its three
    # corners on one grid line, i.e. zero area: its two edges stay free
    per_face = np.bincount(faces, minlength=conn.F.shape[0])
    for f in np.nonzero(per_face >= 2)[0].tolist():
        ids = np.nonzero(faces == f)[0]
        for c in (0, 1):
            same = ids[const[ids] == c]
            if same.size >= 2:
                free_run[same] = True
    keys = []
    for i in range(src.size):
        # zig-zag edges stay free: putting every zig and zag on one grid line would
        # flatten the triangles between them
        if short[src[i]] or jagged[i] or free_run[i]:
            continue
        f = int(faces[i])
        ka = (copy_at(f, int(src[i])), int(const[i]))
        kb = (copy_at(f, int(dst[i])), int(const[i]))
        sets.add(ka)
        sets.add(kb)
        sets.union(ka, kb)
        keys += [ka, kb]
    roots: dict = {}
    groups: dict = {}
    for kk in keys:
        r = sets.find(kk)
        if r not in roots:
            roots[r] = len(roots)
        groups[kk] = roots[r]
    aligned = conn.boundary_edges[~short[src] & ~jagged & ~free_run]
    # pairs of groups of one coordinate on either side of a run of the other: equal
    # values would shrink that run to a point
    sep = set()
    for loop, order in zip(loops, loop_edges):
        if short[loop[0]]:
            continue
        for run in _cyclic_runs(order, const[order]) or []:
            other = 1 - int(const[run[0]])
            a = (copy_at(int(faces[run[0]]), int(src[run[0]])), other)
            b = (copy_at(int(faces[run[-1]]), int(dst[run[-1]])), other)
            if a in groups and b in groups and groups[a] != groups[b]:
                sep.add((min(groups[a], groups[b]), max(groups[a], groups[b])))
    return _BoundaryGroups(len(roots), groups, aligned, sorted(sep))


# ----------------------------------------------------------------------------- solving


class _Inconsistent(RuntimeError):
    """Fixed integer values that violate a seam constraint (the rounding must back off).

    ``rows``: the violated rows of the seam constraints ``D``."""

    def __init__(self, rows=None):
        super().__init__("fixed integers contradict the seam constraints")
        self.rows = np.zeros(0, np.int64) if rows is None else np.asarray(rows, np.int64)


class _Solver:
    def __init__(self, conn, cut, sysm: _System, X2, Y2):
        self.conn, self.cut, self.sys = conn, cut, sysm
        self.G, self.D2 = _gradient_operator(conn, cut.Fc, cut.n_vertices)
        self.area = 0.5 * np.abs(self.D2)
        self.X2, self.Y2 = X2, Y2
        m = conn.n_faces
        nc = cut.n_vertices
        # interleave: z[2c] = u_c, z[2c+1] = v_c; gradient rows per face: (du/dx, du/dy, dv/dx, dv/dy)
        Gc = self.G.tocoo()
        r = Gc.row  # 2t + comp
        t, comp = r // 2, r % 2
        rows = np.concatenate([4 * t + comp, 4 * t + 2 + comp])
        cols = np.concatenate([2 * Gc.col, 2 * Gc.col + 1])
        vals = np.concatenate([Gc.data, Gc.data])
        self.Gz = sp.csr_matrix((vals, (rows, cols)), shape=(4 * m, 2 * nc))
        self.GzP = (self.Gz @ sysm.P).tocsr()
        self.target1 = np.stack([X2[:, 0], X2[:, 1], Y2[:, 0], Y2[:, 1]], 1).reshape(-1)
        self.factor_cache: dict = {}  # of the last solve: see core.linalg._qdldl_factor

    def reduced(self, h, weights, fixed_idx, fixed_val, target=None):
        """The KKT system with the variables ``fixed_idx`` eliminated.

        Returns ``(fi, Hff, Df, rhs)``: the free variables (f,), the energy's Hessian
        on them, the seam constraints on them (rows left without a free variable
        dropped; :class:`_Inconsistent` if such a row is violated) and the
        right-hand side (f + k,)."""
        sysm = self.sys
        w4 = np.repeat(weights * self.area, 4)
        A = self.GzP
        H = (A.T @ sp.diags(w4) @ A).tocsr()
        b = A.T @ (w4 * (h * self.target1 if target is None else target))
        free = np.ones(sysm.nvar, bool)
        free[fixed_idx] = False
        fi = np.nonzero(free)[0]
        Hff = H[fi][:, fi]
        rhs = b[fi] - H[fi][:, fixed_idx] @ fixed_val
        D = sysm.D
        if D.shape[0]:
            Df = D[:, fi]
            dr = -(D[:, fixed_idx] @ fixed_val)
            nz = np.diff(Df.tocsr().indptr) > 0
            if (~nz).any() and np.abs(dr[~nz]).max(initial=0) > 1e-6:
                raise _Inconsistent(np.nonzero(~nz & (np.abs(dr) > 1e-6))[0])
            Df, dr = Df[nz], dr[nz]
        else:
            Df, dr = sp.csr_matrix((0, fi.size)), np.zeros(0)
        return fi, Hff, Df, np.concatenate([rhs, dr])

    def solve(self, h, weights, fixed_idx, fixed_val, check: bool = True, target=None):
        """Minimise the energy in y with some y fixed; constraints D y = 0.

        ``target`` (4m,), if given, replaces h times the field's frames as the
        per-face gradient targets (du/dx, du/dy, dv/dx, dv/dy)."""
        fi, Hff, Df, r = self.reduced(h, weights, fixed_idx, fixed_val, target)
        y = np.zeros(self.sys.nvar)
        y[fixed_idx] = fixed_val
        # the factorisation is used for this solve only: later ones with the same
        # pattern (stiffening, untangling) refactor it in place
        sol = solve_kkt(Hff, Df, r, "parametrization", reuse=self.factor_cache)
        y[fi] = sol[: fi.size]
        D = self.sys.D
        if check and D.shape[0]:
            viol = np.abs(D @ y)
            tol = 1e-7 * max(1.0, np.abs(y).max())
            if viol.max() > tol:
                raise _Inconsistent(np.nonzero(viol > tol)[0])
        return y

    def uv(self, y):
        z = self.sys.P @ y
        return z.reshape(-1, 2)

    def jacobians(self, y):
        """Per-face 2x2 Jacobians of the map in the face basis, (m, 2, 2)."""
        g = (self.GzP @ y).reshape(-1, 2, 2)
        return g


def _distortion(J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
    fro2 = (J**2).sum((1, 2))
    with np.errstate(over="ignore"):  # a face of near-zero area: inf, as a fold's
        conf = np.where(det > 0, fro2 / np.maximum(2 * det, 1e-300) - 1.0, np.inf)
    return det, conf


def _stiffen(weights, J, h, rate, conn):
    """Heavier weights where the map is distorted (J (m, 2, 2) against the scale h,
    a float or (m,) per face)."""
    det, conf = _distortion(J)
    d = np.where(np.isfinite(conf), conf, 10.0)
    # area distortion too: a face shrunk towards zero area is about to flip
    ratio = det / (h * h)
    d = d + np.where(det > 0, np.abs(np.log(np.maximum(ratio, 1e-6))), 10.0)
    d = np.minimum(d, 10.0)
    w = weights * (1.0 + rate * d)
    # spread a little to neighbours so that the stiff region is not a single face
    t0, t1 = conn.e_faces[:, 0], conn.e_faces[:, 1]
    extra = np.zeros_like(w)
    np.maximum.at(extra, t0, w[t1])
    np.maximum.at(extra, t1, w[t0])
    return np.minimum(np.maximum(w, 0.5 * extra), MAX_WEIGHT)


def parametrize(
    conn: FaceConnection,
    theta: np.ndarray,
    period_jumps: np.ndarray,
    singular: np.ndarray,
    params: ParamParams | None = None,
    progress: Progress | None = None,
    hard_faces: np.ndarray | None = None,
    hard_angle: np.ndarray | None = None,
    first: ParamResult | None = None,
    density: np.ndarray | None = None,
) -> ParamResult:
    """Compute a seamless integer-grid map guided by a cross field.

    Which triangles fold after rounding depends sensitively on the rounding (on the
    same mesh, a change of the minimum singularity distance alone changes the fold
    count by an order of magnitude; see the README's figures). So when the map has folds,
    up to ``params.retries`` variants (other minimum singularity distances, stiff
    disks around the singularities, same-sign singularities spread apart, other batch
    sizes) are tried and the map with the fewest folds, then the least distortion, is
    kept; the search stops at the first fold-free map, or at the first whose folds are
    small enough to be left out and filled (:func:`_folds_are_small`). A variant that
    fails is skipped.

    Parameters
    ----------
    conn : FaceConnection
        Of the reference mesh.
    theta : (m,) float
        Field angles (e.g. ``FieldResult.theta``).
    period_jumps : (ei,) int
        Period jumps consistent with ``theta``.
    singular : (s,) int
        Interior singular vertices.
    params : ParamParams, optional
    progress : Progress, optional
    hard_faces, hard_angle : optional
        The field's hard constraints, kept when close singularity pairs are
        cancelled for the grid's resolution.
    first : ParamResult, optional
        The map at these settings without variants (``retries=0``), already
        computed: only the variants are run.
    density : (m,) float, optional
        Relative quad density per face (quad edges per unit length; see
        :func:`core.layout.sizing.sizing_density`); uniform when omitted. The last
        resort, when no map is found, is uniform.

    Returns
    -------
    ParamResult
    """
    params = params or ParamParams()
    prog = as_progress(progress)
    seen: set = set()  # simplified fields already tried: the same one gives the same map
    first_error: StageError | None = None
    best: ParamResult | None
    if first is not None:
        best = first
    else:
        try:
            best = _attempt(conn, theta, period_jumps, singular, params, prog, hard_faces, hard_angle, seen, density)
        except StageError as exc:  # the variants below are the fallback
            best, first_error = None, exc
    tried = failed = 0
    bf, stiff, spread = params.batch_fraction, params.singularity_stiffness, params.singularity_spread
    md = params.min_singularity_distance
    # first the other side of the default (cancelling far pairs can tear the field of
    # a small component), then further still
    variants = [
        (4.0 if md < 2.5 else 1.5, bf, stiff, spread),
        (6.0 if md != 6.0 else 2.5, bf, stiff, spread),
        (md, bf, 20.0, spread),
        (2.5, bf, stiff, 1.5),
        (md, 0.1, stiff, spread),
        (2.5, 0.5, stiff, spread),
    ]
    # each variant takes about as long as the first map: at most retry_time of them
    # (all of them on small meshes, where they cost little); counted, not timed, so
    # that the same input and parameters always give the same map
    budget = params.retries if conn.n_faces <= RETRY_SMALL_FACES else min(params.retries, int(params.retry_time))
    for variant in variants:
        # on large meshes, where a variant costs seconds, small folds are left to the
        # extraction (left out and filled)
        if best is not None and (
            tried >= budget
            or (not _released(best) and best.report.flipped == 0)
            or (not _released(best) and conn.n_faces > RETRY_SMALL_FACES and _folds_are_small(conn, best))
        ):
            break
        if variant == (params.min_singularity_distance, bf, stiff, spread):
            continue
        try:
            alt = _attempt(
                conn,
                theta,
                period_jumps,
                singular,
                params.replace(
                    min_singularity_distance=variant[0],
                    batch_fraction=variant[1],
                    singularity_stiffness=variant[2],
                    singularity_spread=variant[3],
                ),
                prog,
                hard_faces,
                hard_angle,
                seen,
                density,
            )
        except StageError:  # a variant that fails is one fewer to choose from, not a failed map
            tried += 1
            failed += 1
            continue
        if alt is None:  # this distance cancelled the same pairs as a variant already tried
            continue
        tried += 1
        # a map whose seams miss the grid (integers released) only when no other holds
        if best is None or (_released(alt), alt.report.flipped, alt.report.angle_distortion_mean) < (
            _released(best),
            best.report.flipped,
            best.report.angle_distortion_mean,
        ):
            best = alt
    if best is None:
        # last resort: no aligned boundaries and only well-separated singularities,
        # the settings with the fewest integer constraints to contradict each other
        try:
            best = _attempt(
                conn,
                theta,
                period_jumps,
                singular,
                params.replace(boundary_alignment=False, min_singularity_distance=4.0),
                prog,
                hard_faces,
                hard_angle,
                None,
            )
        except StageError:
            raise StageError(
                "parametrization",
                f"{first_error.problem if first_error else 'no map found'}; "
                f"tried {tried + 1} variants and a map without boundary "
                "alignment",
            ) from first_error
        assert best is not None  # no `seen` set: a map or an error
        best.timings["fallback"] = 1.0
    if tried:
        best.timings["variants tried"] = float(tried)
    if failed:
        best.timings["variants failed"] = float(failed)
    return best


def _released(pr: ParamResult) -> bool:
    """Whether some of the map's rounded integers were left to the seam constraints
    (:func:`_fewer_integers`): its seams may miss the grid."""
    return pr.timings.get("integers released", 0) > 0


#: variants are tried only while the region left out of the extraction around the
#: map's folds (and filled) exceeds this fraction of the surface area
VARIANT_AREA_FRACTION = 0.01


def _folds_are_small(conn: FaceConnection, pr: ParamResult) -> bool:
    """Whether the folds of ``pr`` cost less than another map would give back: the
    extraction leaves them out with a margin and fills the hole (see
    :func:`~core.quads.fill.quad_mesh_from_map`); below ``VARIANT_AREA_FRACTION`` of the
    area that costs a few quads, where a variant costs as much time as the first map."""
    return _fold_area_is_small(conn, pr.uv, pr.h)


def _fold_area_is_small(conn: FaceConnection, uv: np.ndarray, h: float) -> bool:
    """:func:`_folds_are_small` for a map's per-corner coordinates ``uv`` (m, 3, 2) at
    scale ``h``."""
    _, region = fold_region(conn, uv, 1.0 / h)
    return float(conn.area[region].sum()) <= VARIANT_AREA_FRACTION * float(conn.total_area)


def _attempt(*args) -> ParamResult | None:
    """:func:`_parametrize_once`, with an unexpected exception inside it turned into a
    :class:`StageError`, so that the next variant is tried instead of the pipeline
    failing (cancelling and bad parameters still stop it)."""
    from ..errors import AaquadError

    try:
        return _parametrize_once(*args)
    except AaquadError:
        raise
    except (ArithmeticError, LookupError, ValueError, TypeError, RuntimeError, np.linalg.LinAlgError) as exc:
        raise StageError("parametrization", f"internal error ({type(exc).__name__}: {exc})") from exc


@dataclass
class _Setup:
    """What the map's phases share: the cut mesh, its linear system and solver, the
    pinned variables, the energy weights and the grid scale."""

    cut: CutMesh
    sysm: _System
    solver: _Solver
    pin_idx: np.ndarray
    weights: np.ndarray
    h: float
    target: float
    skip_faces: np.ndarray
    density: np.ndarray  # (m,) relative quad density (ones: uniform)
    # rounded integers left to the seam constraints because they contradicted them
    released: int = 0


@dataclass
class _Rounded:
    """The map after rounding: its variables, the fixed ones and their values."""

    y: np.ndarray
    fixed_idx: np.ndarray
    fixed_val: np.ndarray
    rounds: int
    h: float


def _grid_field(conn, theta, period_jumps, singular, params, spacing, hard_faces, hard_angle):
    """The field simplified for this grid spacing (close pairs cancelled, clusters
    spread, high indices split): (theta, period_jumps, singular, cancelled pairs)."""

    # (also when no pairs are cancelled: singularities beyond +-1/4 are split there)
    theta2, p2, cancelled = simplify_for_grid(
        conn,
        theta,
        period_jumps,
        params.min_singularity_distance * spacing,
        hard_faces,
        hard_angle,
        max_rounds=4 if params.min_singularity_distance > 0 else 0,
        spread_distance=params.singularity_spread * spacing,
        split_distance=spacing,
    )
    if not np.array_equal(p2, period_jumps):
        theta, period_jumps = theta2, p2
        singular = singularities(conn, theta, period_jumps)[0]
    return theta, period_jumps, singular, cancelled


def _assemble(conn, theta, period_jumps, singular, params, spacing, timings, density=None) -> _Setup:
    """Cut, linear system, solver, pins and weights of one map (the field's frames
    scaled by ``density`` per face: the map's target gradients)."""
    area_total = float(conn.total_area)
    t = time.perf_counter()
    cut = cut_mesh(conn, theta, period_jumps, singular)
    timings["cut"] = time.perf_counter() - t
    t = time.perf_counter()
    sysm = _System(conn, cut, params.boundary_alignment, min_perimeter=8.0 * spacing)
    X2 = np.stack([np.cos(cut.theta), np.sin(cut.theta)], 1)
    Y2 = np.stack([-np.sin(cut.theta), np.cos(cut.theta)], 1)
    m = conn.n_faces
    rho = np.ones(m) if density is None else np.asarray(density, float)
    X2, Y2 = X2 * rho[:, None], Y2 * rho[:, None]
    solver = _Solver(conn, cut, sysm, X2, Y2)
    if area_total <= 0:
        raise StageError("parametrization", "the mesh has zero area")
    timings["assembly"] = time.perf_counter() - t
    # pin one vertex per component at the origin
    pins = _pins(conn, cut, sysm)
    weights = np.ones(m)
    degenerate = solver.area <= 1e-14 * max(float(np.median(solver.area)), 1e-300)
    weights[degenerate] = 1e-6
    weights *= long_triangle_weights(conn, spacing, params.long_triangle_weight, degenerate)
    if params.edge_length > 0:
        h = 1.0 / params.edge_length
        target = area_total * h * h
    else:
        target = float(params.target_quads)
        h = np.sqrt(target / area_total)
    skip_faces = _small_components(conn, target / area_total)
    if skip_faces.all():
        raise ParameterError(
            f"the target gives about {target:.1f} quads in all: too few for any component "
            f"(at least {MIN_COMPONENT_QUADS:g} quads' area each); choose more quads"
        )
    if skip_faces.any():
        _release_integers(sysm, cut, skip_faces)
    if target > m:
        import warnings

        from ..errors import InputWarning

        warnings.warn(
            f"{target:.0f} quads for {m} triangles: quads smaller than the triangles follow the "
            "input's facets, not a smoother surface",
            InputWarning,
            stacklevel=4,
        )
    return _Setup(cut, sysm, solver, np.array(pins, np.int64), weights, h, target, skip_faces, rho)


def _relaxed_map(conn, setup: _Setup, singular, params) -> tuple[np.ndarray, int]:
    """The map before rounding, scaled to the target and stiffened where it folds
    (up to three rounds, while each folds fewer triangles; the one with the fewest is
    kept); sets ``setup.h`` and ``setup.weights``. Returns (y, stiffening steps)."""
    solver, pin_idx, m = setup.solver, setup.pin_idx, conn.n_faces
    # nothing integer is fixed yet: what D y leaves is the solver's round-off (tiny
    # triangles), not a contradiction
    y1 = solver.solve(1.0, setup.weights, pin_idx, np.zeros(pin_idx.size), check=False)
    # the relaxed map is linear in h: choose h from its UV area
    area1 = float(uv_signed_area(solver.uv(y1)[setup.cut.Fc]).sum())
    if params.edge_length <= 0 and area1 > 0:
        setup.h = np.sqrt(setup.target / area1)
    h = setup.h
    y = h * y1
    if params.singularity_stiffness > 1.0 and len(singular):
        # disks around the singular vertices keep the relaxed shape while the rounding moves them
        disk = _disks(conn, singular, DISK_RADIUS / h)
        target1 = solver.target1.reshape(m, 4).copy()
        target1[disk] = solver.jacobians(y1).reshape(m, 4)[disk]
        solver.target1 = target1.reshape(-1)
        setup.weights = np.where(disk, setup.weights * params.singularity_stiffness, setup.weights)
    return _stiffening_rounds(
        conn, setup, y, h, min(3, params.stiffening_iterations), params, pin_idx, np.zeros(pin_idx.size)
    )


def _stiffening_rounds(conn, setup: _Setup, y, h, rounds, params, fixed_idx, fixed_val, prog=None):
    """Rounds of re-weighting folded and distorted triangles (each a solve with
    ``fixed_idx`` at ``fixed_val``) until no fold is left, ``rounds`` are taken or a
    round folds no fewer triangles: further global solves would only cost time and
    stiffen the rest (what folds then is held by the fixed variables). Sets
    ``setup.weights`` to the round with the fewest folds; returns its map and the
    rounds taken."""
    solver = setup.solver
    J = solver.jacobians(y)
    folds = int((_distortion(J)[0] <= 0).sum())
    weights, best, steps = setup.weights, (folds, y, setup.weights), 0
    for _ in range(rounds):
        if prog is not None:
            prog.update("parametrization: stiffening", 0.9)
        if folds == 0:
            break
        weights = _stiffen(weights, J, h * setup.density, params.stiffening_rate, conn)
        y = solver.solve(h, weights, fixed_idx, fixed_val, check=False)
        steps += 1
        J = solver.jacobians(y)
        folds = int((_distortion(J)[0] <= 0).sum())
        if folds >= best[0]:
            break
        best = (folds, y, weights)
    _, y, setup.weights = best
    return y, steps


def _rounded_map(setup: _Setup, params, prog) -> _Rounded:
    """Greedy rounding of the integer variables, re-scaled (up to three times) when
    the rounding moves the quad count out of the size tolerance."""
    solver, pin_idx, weights, h = setup.solver, setup.pin_idx, setup.weights, setup.h
    inc = IncrementalFix(solver, weights, pin_idx, setup.sysm.integer)
    for _ in range(3):
        setup.released = 0  # of this round's integers
        rounds, fix_i, fix_v = greedy_round(inc, setup.sysm, h, params, prog)
        fixed_idx = np.concatenate([pin_idx, fix_i])
        fixed_val = np.concatenate([np.zeros(pin_idx.size), fix_v])
        try:
            y = solver.solve(h, weights, fixed_idx, fixed_val)
        except _Inconsistent:
            # integers accepted because they looked determined contradict a seam: keep
            # only those the rounding fixed itself (the constraints decide the rest)
            fixed_idx = np.concatenate([pin_idx, np.array(inc.fixed, np.int64)])
            fixed_val = np.concatenate([np.zeros(pin_idx.size), np.array(inc.vals, float)])
            try:
                y = solver.solve(h, weights, fixed_idx, fixed_val)
            except _Inconsistent as exc:
                # still contradicted: the components where it is (a ball of a few quads
                # whose singularities cannot all sit on the grid) are given up, their
                # map left continuous and collapsed (the quads' fallback covers them)
                given_up = _contradicting_faces(setup, exc.rows) & ~setup.skip_faces
                if given_up.any() and not (setup.skip_faces | given_up).all():
                    setup.skip_faces = setup.skip_faces | given_up
                    _release_integers(setup.sysm, setup.cut, setup.skip_faces)
                    return _rounded_map(setup, params, prog)
                # nothing left to give up: fewer integers fixed, the constraints deciding
                # the rest (the seams may then miss the grid; the quads of such a map are
                # checked like any others)
                y, fixed_idx, fixed_val = _fewer_integers(setup, inc, h, weights)
                setup.released = len(inc.fixed) - (fixed_idx.size - setup.pin_idx.size)
        quads = float(uv_signed_area(solver.uv(y)[setup.cut.Fc]).sum())
        # rounding moves the quad count; re-choose the scale when it misses the target
        if params.edge_length > 0 or abs(quads / setup.target - 1.0) <= params.size_tolerance or quads <= 0:
            break
        h = h * np.sqrt(setup.target / quads)
    setup.h = h
    return _Rounded(y, fixed_idx, fixed_val, rounds, h)


def _fewer_integers(setup: _Setup, inc: IncrementalFix, h: float, weights: np.ndarray):
    """The map with only the singular vertices' rounded coordinates fixed (the
    translations left to the seam constraints), else with nothing but the pins
    fixed: (y, fixed_idx, fixed_val). The rounding's integers contradicted the seam
    constraints, which its Schur pivots had not seen (ill-conditioned systems: slivers
    of near-zero area)."""
    solver, pin_idx = setup.solver, setup.pin_idx
    sing = set(setup.sysm.s_var.tolist()) | set((setup.sysm.s_var + 1).tolist())
    keep = np.array([i for i, v in enumerate(inc.fixed) if v in sing], np.int64)
    fixed_idx = np.concatenate([pin_idx, np.array(inc.fixed, np.int64)[keep]])
    fixed_val = np.concatenate([np.zeros(pin_idx.size), np.array(inc.vals, float)[keep]])
    try:
        return solver.solve(h, weights, fixed_idx, fixed_val), fixed_idx, fixed_val
    except _Inconsistent:
        pass
    # the pins alone: the relaxed map, which the constraints always allow
    return solver.solve(h, weights, pin_idx, np.zeros(pin_idx.size), check=False), pin_idx, np.zeros(pin_idx.size)


def _stiffened(conn, setup: _Setup, r: _Rounded, params, prog) -> int:
    """:func:`_stiffening_rounds` with the integers fixed; sets ``r.y`` and
    ``setup.weights``. Returns the steps taken."""
    r.y, steps = _stiffening_rounds(
        conn, setup, r.y, r.h, params.stiffening_iterations, params, r.fixed_idx, r.fixed_val, prog
    )
    return steps


def _exact_map(conn, setup: _Setup, r: _Rounded, y: np.ndarray, fixed_set, anchors, pinned):
    """Exact integers and seams, then the local fold repairs: (uv of the cut
    vertices (nc, 2), vertices moved)."""
    sysm, cut = setup.sysm, setup.cut
    y = y.copy()
    y[r.fixed_idx] = r.fixed_val
    # integer variables left to the constraints are integers up to the solver's precision
    ints = sysm.integer
    near = np.abs(y[ints] - np.rint(y[ints])) < 1e-6
    y[ints[near]] = np.rint(y[ints[near]])
    t_arc = np.stack([y[sysm.t_var], y[sysm.t_var + 1]], 1) if sysm.t_var.size else np.zeros((0, 2))
    uvv = _snap_seams(cut, setup.solver.uv(y), t_arc, anchors)
    uvv = _snap_determined(conn, cut, sysm, uvv, pinned, t_arc)
    uvv, smoothed = _smooth_folds(conn, cut, uvv, sysm, fixed_set)
    uvv, repaired = repair_folds(cut, uvv, t_arc, pinned)
    return uvv, smoothed + repaired


def _untangled(conn, setup: _Setup, r: _Rounded, params, prog) -> tuple[np.ndarray, int]:
    """The exact map, untangled globally when the local repairs leave folds (kept
    when that leaves fewer); updates ``r.y``. Returns (uv of the cut vertices, moved)."""
    sysm, cut = setup.sysm, setup.cut
    fixed_set = np.zeros(sysm.nvar, bool)
    fixed_set[r.fixed_idx] = True
    n_fixed, n_terms = _fixed_terms(sysm, fixed_set)
    anchors = np.nonzero((n_fixed == n_terms).all(axis=1))[0]
    pinned = _pinned_coordinates(sysm, fixed_set)
    # the local repair is cheap; the global untangling only runs when folds are left,
    # and on large meshes, where each of its steps is a factorisation, only when they
    # are more than the extraction leaves out and fills at little cost
    uvv, moved = _exact_map(conn, setup, r, r.y, fixed_set, anchors, pinned)
    leave_small = not params.untangle_small_folds and conn.n_faces > RETRY_SMALL_FACES
    if (uv_signed_area(uvv[cut.Fc]) <= 0).any() and not (leave_small and _fold_area_is_small(conn, uvv[cut.Fc], r.h)):
        r.y, _ = _untangle(
            setup.solver,
            r.y,
            r.h,
            setup.weights,
            r.fixed_idx,
            r.fixed_val,
            conn,
            params.untangle_iterations,
            prog,
            setup.density,
        )
        uvv2, moved2 = _exact_map(conn, setup, r, r.y, fixed_set, anchors, pinned)
        if (uv_signed_area(uvv2[cut.Fc]) <= 0).sum() < (uv_signed_area(uvv[cut.Fc]) <= 0).sum():
            uvv, moved = uvv2, moved2
    return uvv, moved


def _param_report(conn, setup: _Setup, uvv: np.ndarray, singular, h: float) -> ParamReport:
    """Integer-grid check and distortion figures of the final map."""
    uv = uvv[setup.cut.Fc]
    chk = check_integer_grid(conn, uv, singular, setup.sysm.aligned_boundary)
    chk["degenerate"] -= int(setup.skip_faces.sum())
    J = (setup.solver.Gz @ uvv.reshape(-1)).reshape(-1, 2, 2)  # of the final map
    det, conf = _distortion(J)
    ok = det > 0
    ratio = det[ok] / (h * h)
    return ParamReport(
        flipped=chk["flipped"],
        degenerate=chk["degenerate"],
        integer_residual=max(chk["translation"], chk["singular"], chk["boundary"]),
        seam_residual=chk["seam"],
        singular_residual=chk["singular"],
        boundary_residual=chk["boundary"],
        quads_estimate=float(uv_signed_area(uv).sum()),
        # one nearly flat UV triangle has a distortion of 1e9 or more and would make the
        # mean meaningless: each counts at most 10 (the maximum is reported apart)
        angle_distortion_mean=float(
            np.average(np.minimum(conf[ok], 10.0), weights=np.maximum(setup.solver.area[ok], 1e-300))
        )
        if ok.any()
        else float("inf"),
        angle_distortion_max=float(np.max(conf[ok])) if ok.any() else float("inf"),
        area_distortion_p95=float(np.percentile(np.abs(np.log(ratio)), 95)) if ok.any() else float("inf"),
    )


def _parametrize_once(
    conn,
    theta,
    period_jumps,
    singular,
    params,
    prog,
    hard_faces,
    hard_angle,
    seen: set | None = None,
    density: np.ndarray | None = None,
) -> ParamResult | None:
    """One map at these settings; None when ``seen`` shows this simplified field and
    batch fraction were tried already (the result would be the same).

    The phases: the field simplified for the grid, the cut and system assembled, the
    relaxed map, rounding, stiffening, exact integers with local repairs and global
    untangling, and the report."""
    timings: dict[str, float] = {}
    t = time.perf_counter()
    prog.update("parametrization: cut", 0.0)
    if params.edge_length > 0:
        spacing = params.edge_length
    else:
        spacing = float(np.sqrt(float(conn.total_area) / max(params.target_quads, 1)))
    theta, period_jumps, singular, cancelled = _grid_field(
        conn, theta, period_jumps, singular, params, spacing, hard_faces, hard_angle
    )
    if seen is not None:
        key = (
            np.asarray(period_jumps).tobytes(),
            np.asarray(theta).round(12).tobytes(),
            params.batch_fraction,
            params.singularity_stiffness,
        )
        if key in seen:
            return None
        seen.add(key)
    timings["grid simplification"] = time.perf_counter() - t
    setup = _assemble(conn, theta, period_jumps, singular, params, spacing, timings, density)
    t = time.perf_counter()
    prog.update("parametrization: relaxed solve", 0.1)
    y, stiff = _relaxed_map(conn, setup, singular, params)
    timings["relaxed"] = time.perf_counter() - t
    t = time.perf_counter()
    r = _rounded_map(setup, params, prog)
    timings["rounding"] = time.perf_counter() - t
    if setup.released:
        timings["integers released"] = float(setup.released)
    t = time.perf_counter()
    stiff += _stiffened(conn, setup, r, params, prog)
    timings["stiffening"] = time.perf_counter() - t
    t = time.perf_counter()
    uvv, moved = _untangled(conn, setup, r, params, prog)
    timings["untangling"] = time.perf_counter() - t
    # components too small for a quad get none: their map is collapsed to a point
    uvv[np.unique(setup.cut.Fc[setup.skip_faces])] = 0.0
    prog.update("parametrization", 1.0)
    report = _param_report(conn, setup, uvv, singular, r.h)
    sysm, y = setup.sysm, r.y
    trans = np.stack([y[sysm.t_var], y[sysm.t_var + 1]], 1) if sysm.t_var.size else np.zeros((0, 2))
    return ParamResult(
        uv=uvv[setup.cut.Fc],
        cut=setup.cut,
        uv_vertices=uvv,
        theta=theta,
        period_jumps=period_jumps,
        cancelled_pairs=cancelled,
        translations=trans,
        singular_vertices=np.asarray(singular, np.int64),
        h=float(r.h),
        report=report,
        timings=timings,
        rounds=r.rounds,
        stiffening=stiff,
        params=params,
        smoothed_vertices=moved,
    )


#: meshes with at most this many triangles may try every variant (retries)
RETRY_SMALL_FACES = 5000
#: components with less area than this many quads get no quads (and no integer variables)
MIN_COMPONENT_QUADS = 4.0
#: components (but the largest) with less area than this many quads are not mapped
#: either: their few singularities rarely all find grid points (the rounding
#: contradicts the seams), and the quads' fallback serves them
#: (:func:`~core.quads.components.with_fallback_components`)
MAP_COMPONENT_QUADS = 24.0


def _small_components(conn: FaceConnection, quads_per_area: float) -> np.ndarray:
    """(m,) bool: the faces of components whose area holds fewer than
    ``MIN_COMPONENT_QUADS`` quads at ``quads_per_area``, or fewer than
    ``MAP_COMPONENT_QUADS`` but for the largest component."""
    from ..field.connection import dual_graph

    _, ncomp, lab = dual_graph(conn)
    quads = np.bincount(lab, weights=conn.area, minlength=ncomp) * quads_per_area
    small = quads < MAP_COMPONENT_QUADS
    small[np.argmax(quads)] = False
    return (small | (quads < MIN_COMPONENT_QUADS))[lab]


def _contradicting_faces(setup: _Setup, rows: np.ndarray) -> np.ndarray:
    """(m,) bool: the faces of the components the seam constraint ``rows`` involve."""
    from ..field.connection import dual_graph

    conn_F = setup.cut.Fc
    m = conn_F.shape[0]
    D = setup.sysm.D.tocsr()
    if rows.size == 0 or D.shape[0] == 0:
        return np.zeros(m, bool)
    var = np.unique(D[rows].indices)
    P = setup.sysm.P.tocsc()
    copies = np.unique(P[:, var].tocoo().row // 2)
    comp_of_copy = np.full(setup.cut.vertex_of.size, -1, np.int64)
    _, _, lab = dual_graph(setup.solver.conn)
    comp_of_copy[conn_F.reshape(-1)] = np.repeat(lab, 3)
    comps = np.unique(comp_of_copy[copies])
    return np.isin(lab, comps[comps >= 0])


def _release_integers(sysm: _System, cut: CutMesh, skip_faces: np.ndarray) -> None:
    """Leave the variables of skipped components continuous: nothing is extracted
    there, and a tiny piece's integers would only constrain the rounding."""
    copies = np.unique(cut.Fc[skip_faces])
    P = sysm.P.tocsr()
    rows = np.concatenate([2 * copies, 2 * copies + 1])
    their = np.unique(P[rows].indices)
    t_of = np.zeros(sysm.nvar, bool)
    t_of[their] = True
    # an arc's translations belong to the component of its vertices' copies
    sysm.integer = sysm.integer[~t_of[sysm.integer]]
    if sysm.sing_pairs.size:
        sysm.sing_pairs = sysm.sing_pairs[~t_of[sysm.sing_pairs].any(axis=1)]


#: the largest energy weight of a face: 1e4 already pins it; more only ruins the
#: conditioning (a near-zero-area sliver's strip weight reached 4.5e9, and the
#: regularised solve then collapsed the rest of the map to 1e-7 of its size)
MAX_WEIGHT = 1e4


def long_triangle_weights(
    conn: FaceConnection, spacing: float, factor: float, skip: np.ndarray | None = None
) -> np.ndarray:
    """Energy weights (m,) that make a triangle longer than two quad edges count as a
    strip ``factor`` quad edges wide along its longest edge (1 elsewhere), at most
    :data:`MAX_WEIGHT`.

    A sliver many quad edges long has almost no area, so the map could squash it
    for free and the quads across it would stretch along it (26 quad edges long
    across a face scan's mouth, before this weight).

    Parameters
    ----------
    conn : FaceConnection
    spacing : float
        Quad edge length in model units.
    factor : float
        0 turns the weighting off.
    skip : (m,) bool, optional
        Triangles left at 1 (degenerate ones).
    """
    w = np.ones(conn.n_faces)
    if factor <= 0:
        return w
    L = np.linalg.norm(conn.V[conn.F[:, [1, 2, 0]]] - conn.V[conn.F], axis=2).max(axis=1)
    long_ = L > 2.0 * spacing
    if skip is not None:
        long_ &= ~skip
    w[long_] = np.clip(factor * L[long_] * spacing / np.maximum(conn.area[long_], 1e-300), 1.0, MAX_WEIGHT)
    return w


DISK_RADIUS = 0.6  # grid units


def _disks(conn: FaceConnection, vertices: np.ndarray, radius: float) -> np.ndarray:
    """(m,) bool: the faces whose centroid lies within ``radius`` (3D distance, reached
    through the mesh) of one of ``vertices``.

    Rounding moves a singular vertex by up to half a grid spacing; with the Dirichlet
    energy the displacement of a point constraint concentrates in the few triangles
    around it (the Green's function's log), which can fold them once the triangles are
    smaller than the displacement. A stiff disk moves as a whole, and the annulus
    around it takes the shear.
    """
    F, V = conn.F, conn.V
    m, n = F.shape[0], V.shape[0]
    inc = vertex_face_incidence(F, n).T.tocsr()
    inc_t = inc.T.tocsr()
    cen = V[F].mean(axis=1)
    sel = np.zeros(m, bool)
    for v in np.asarray(vertices, np.int64).tolist():
        faces = inc_t[v].indices
        mine = np.zeros(m, bool)
        while faces.size:
            near = faces[np.linalg.norm(cen[faces] - V[v], axis=1) <= radius]
            near = near[~mine[near]]
            if near.size == 0:
                break
            mine[near] = True
            faces = np.unique(inc_t[np.unique(F[near])].indices)
        sel |= mine
    return sel


def _untangle(solver, y, h, weights, fixed_idx, fixed_val, conn, iterations, prog, density):
    """Remove remaining fold-overs with the integers fixed, by local-global steps.

    Flipped faces and their two rings of neighbours take as gradient target the
    rotation (scaled by h and the face's ``density``) closest to their current
    Jacobian with positive determinant, the others keep the field's frame (whose
    target gradients carry the density already); the targets of faces that unfold
    are kept, so the fix does not come undone. Returns (y, iterations used).
    """
    m = conn.n_faces
    base = h * solver.target1.reshape(m, 2, 2)
    target = base.copy()
    t0, t1 = conn.e_faces[:, 0], conn.e_faces[:, 1]
    w = weights.copy()
    area_norm = np.median(solver.area) / np.maximum(solver.area, 1e-300)
    used = 0
    best_count, stalled = None, 0
    for _ in range(iterations):
        J = solver.jacobians(y)
        det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
        bad = det <= 0
        if not bad.any():
            break
        count = int(bad.sum())
        # progress is a tenth fewer folds within three steps; less means the remaining
        # folds are held by fixed integers, and further solves only cost time
        if best_count is not None and count > 0.9 * best_count:
            stalled += 1
            if stalled >= 3:
                break
        else:
            best_count, stalled = count, 0
        prog.update("parametrization: untangling", 0.95)
        region = bad.copy()
        for _ in range(2):
            grow = region.copy()
            grow[t0[region[t1]]] = True
            grow[t1[region[t0]]] = True
            region = grow
        U, S, Vt = np.linalg.svd(J[region])
        d = np.sign(np.linalg.det(U @ Vt))
        U[:, :, 1] *= d[:, None]
        Rm = U @ Vt
        target[region] = (h * density[region])[:, None, None] * Rm
        # weights are per unit area: tiny triangles need a large one to count at all
        w[region] = np.maximum(w[region], area_norm[region]) * 2.0
        y = solver.solve(h, np.minimum(w, 1e6), fixed_idx, fixed_val, check=False, target=target.reshape(-1))
        used += 1
    return y, used


def _smooth_folds(conn, cut, uvv, sysm, fixed_set, iterations: int = 200):
    """Last resort against fold-overs: move free vertices near flipped triangles to the
    mean of their neighbours (Tutte-style), which preserves the integer-grid property
    because seam copies and integer-fixed vertices do not move.

    Returns (uv per cut vertex, number of vertices moved).
    """
    Fc = cut.Fc
    area = uv_signed_area(uvv[Fc])
    bad = area <= 0
    if not bad.any():
        return uvv, 0
    nc = cut.n_vertices
    n_copies = np.bincount(cut.vertex_of, minlength=conn.V.shape[0])
    n_fixed, _ = _fixed_terms(sysm, fixed_set)
    movable = (n_copies[cut.vertex_of] == 1) & ~conn.boundary_vertex[cut.vertex_of] & (n_fixed.sum(axis=1) == 0)
    # neighbour lists of the cut mesh
    e = np.concatenate([Fc[:, [0, 1]], Fc[:, [1, 2]], Fc[:, [2, 0]]])
    A = sp.coo_matrix(
        (np.ones(e.shape[0] * 2), (np.concatenate([e[:, 0], e[:, 1]]), np.concatenate([e[:, 1], e[:, 0]]))),
        shape=(nc, nc),
    ).tocsr()
    A.data[:] = 1.0
    deg = np.asarray(A.sum(1)).ravel()
    vf = vertex_face_incidence(Fc, nc)
    out = np.array(uvv, np.float64)
    moved = _jacobi_folds(
        np.ascontiguousarray(Fc, np.int64),
        A.indptr.astype(np.int64),
        A.indices.astype(np.int64),
        deg,
        vf.indptr.astype(np.int64),
        vf.indices.astype(np.int64),
        np.asarray(movable, bool),
        out,
        area.copy(),
        iterations,
    )
    # keep the change only if it did not add folds
    if (uv_signed_area(out[Fc]) <= 0).sum() > (area <= 0).sum():
        return uvv, 0
    return out, int(moved.sum())


@numba.njit(cache=True)
def _jacobi_folds(Fc, a_ptr, a_idx, deg, vf_ptr, vf_idx, movable, out, cur, iterations):  # pragma: no cover
    """:func:`_smooth_folds`' iterations on ``out`` (nc, 2) in place: each moves the
    movable vertices of the folded triangles (``cur`` (m,), their signed areas) and
    their neighbours to the mean of their neighbours (A's rows ``a_ptr``/``a_idx``,
    ``deg`` of them), all at once. Returns (nc,) bool, the vertices moved.

    Only the folded triangles and what is around them are visited: the work per
    iteration follows the folds, not the mesh."""
    nc, m = out.shape[0], Fc.shape[0]
    moved = np.zeros(nc, np.bool_)
    seed = np.zeros(nc, np.bool_)
    region = np.zeros(nc, np.bool_)
    face_seen = np.zeros(m, np.bool_)
    new = np.empty((nc, 2))
    bad = np.nonzero(cur <= 0)[0]
    seeds = np.empty(nc, np.int64)
    members = np.empty(nc, np.int64)
    touched = np.empty(m, np.int64)
    for _ in range(iterations):
        n_seed = 0
        for t in bad:
            for k in range(3):
                v = Fc[t, k]
                if not seed[v]:
                    seed[v] = True
                    seeds[n_seed] = v
                    n_seed += 1
        # the seeds and one ring more, where movable
        n_region = 0
        for q in range(n_seed):
            v = seeds[q]
            if movable[v] and not region[v]:
                region[v] = True
                members[n_region] = v
                n_region += 1
            for k in range(a_ptr[v], a_ptr[v + 1]):
                u = a_idx[k]
                if movable[u] and not region[u]:
                    region[u] = True
                    members[n_region] = u
                    n_region += 1
        for q in range(n_seed):
            seed[seeds[q]] = False
        if n_region == 0:
            break
        for q in range(n_region):
            v = members[q]
            s0 = 0.0
            s1 = 0.0
            for k in range(a_ptr[v], a_ptr[v + 1]):
                s0 += out[a_idx[k], 0]
                s1 += out[a_idx[k], 1]
            new[v, 0] = s0 / deg[v]
            new[v, 1] = s1 / deg[v]
        for q in range(n_region):
            v = members[q]
            out[v, 0], out[v, 1] = new[v, 0], new[v, 1]
            moved[v] = True
            region[v] = False
        # only the faces around moved vertices change: the folds are those still
        # folded among the earlier ones and the faces changed
        n_touched = 0
        for q in range(n_region):
            v = members[q]
            for k in range(vf_ptr[v], vf_ptr[v + 1]):
                t = vf_idx[k]
                if face_seen[t]:
                    continue
                face_seen[t] = True
                touched[n_touched] = t
                n_touched += 1
                a0, a1 = out[Fc[t, 1], 0] - out[Fc[t, 0], 0], out[Fc[t, 1], 1] - out[Fc[t, 0], 1]
                b0, b1 = out[Fc[t, 2], 0] - out[Fc[t, 0], 0], out[Fc[t, 2], 1] - out[Fc[t, 0], 1]
                cur[t] = 0.5 * (a0 * b1 - a1 * b0)
        still = np.empty(bad.size + n_touched, np.int64)
        n_bad = 0
        for t in bad:
            if not face_seen[t] and cur[t] <= 0:
                still[n_bad] = t
                n_bad += 1
        for q in range(n_touched):
            t = touched[q]
            face_seen[t] = False
            if cur[t] <= 0:
                still[n_bad] = t
                n_bad += 1
        bad = still[:n_bad]
        if n_bad == 0:
            break
    return moved


def _snap_determined(
    conn: FaceConnection, cut: CutMesh, sysm: _System, uvv: np.ndarray, pinned: np.ndarray, t_arc: np.ndarray
) -> np.ndarray:
    """Make exact the integers that the constraints, not the rounding, determine.

    Pinned coordinates (integer-fixed, aligned boundaries' iso-values) and the
    constant coordinate of every vertex of an aligned boundary edge are integers.
    Some are fixed only through constraints (the end of a seam arc on a boundary,
    which the arc's relation ties to the boundary's iso-value) and the solve leaves
    them about 1e-9 off. Each is moved onto its integer together with every copy of
    its vertex, through the seams' integer transitions, so the seams stay exact."""
    from .untangle import copy_transforms

    uvv = uvv.copy()
    must = pinned.copy()
    be = np.asarray(sysm.aligned_boundary, np.int64)
    if be.size:
        ef = conn.topo.edge_faces[be]
        f = np.where(ef[:, 0] >= 0, ef[:, 0], ef[:, 1])
        ends = conn.topo.edges[be]
        ca = cut.Fc[f, np.argmax(conn.F[f] == ends[:, :1], axis=1)]
        cb = cut.Fc[f, np.argmax(conn.F[f] == ends[:, 1:], axis=1)]
        const = np.argmin(np.abs(uvv[cb] - uvv[ca]), axis=1)
        must[ca, const] = True
        must[cb, const] = True
    off = np.rint(uvv) - uvv
    cs, ks = np.nonzero(must & (np.abs(off) < 1e-6) & (off != 0))
    if cs.size == 0:
        return uvv
    root, rot, shift = copy_transforms(cut, t_arc)
    delta: dict[int, np.ndarray] = {}
    for c, k in zip(cs.tolist(), ks.tolist()):
        d = np.zeros(2)
        d[k] = off[c, k]
        v = ROT[rot[c]].T @ d  # the same move in the root copy's chart
        cur = delta.setdefault(int(root[c]), np.zeros(2))
        j = int(np.argmax(np.abs(v)))
        cur[j] = v[j]
    moved = np.isin(root, np.array(sorted(delta), np.int64))
    for c in np.nonzero(moved)[0].tolist():
        uvv[c] = uvv[c] + ROT[rot[c]] @ delta[int(root[c])]
    return uvv


def _fixed_terms(sysm: _System, fixed_set: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per cut-vertex coordinate (nc, 2): how many of the variables it is made of are
    fixed, and how many there are."""
    P = sysm.P.tocsr()
    B = sp.csr_matrix((np.ones(P.nnz), P.indices, P.indptr), shape=P.shape)
    return (B @ fixed_set.astype(float)).reshape(-1, 2), np.diff(P.indptr).reshape(-1, 2)


def _pinned_coordinates(sysm: _System, fixed_set: np.ndarray) -> np.ndarray:
    """(nc, 2) bool: cut-vertex coordinates that are integer-fixed or an aligned
    boundary's iso-value (eliminated seam copies follow their other copy)."""
    cv = sysm.coord_var
    pinned = np.zeros(cv.shape, bool)
    own = cv >= 0
    pinned[own] = fixed_set[cv[own]]
    grouped = ~own
    if sysm.elim:
        grouped[np.array(sorted(sysm.elim), np.int64)] = False
    pinned |= grouped
    return pinned


def _snap_seams(cut: CutMesh, uvv: np.ndarray, T: np.ndarray, anchors: np.ndarray | None = None) -> np.ndarray:
    """Make every seam relation exact: each cut vertex's copies are set from one of them
    (an anchor, i.e. a copy with integer-fixed coordinates, when there is one) through
    the arcs' integer transitions, walking around the vertex."""
    uvv = uvv.copy()
    adj = seam_adjacency(cut)
    seen = set()
    starts = list(adj)
    if anchors is not None:
        first = [int(a) for a in anchors if int(a) in adj]
        starts = first + [c for c in starts if c not in set(first)]
    for start in starts:
        if start in seen:
            continue
        seen.add(start)
        stack = [start]
        while stack:
            c = stack.pop()
            for d, rot, ai, forward in adj[c]:
                if d in seen:
                    continue
                R = ROT[rot]
                uvv[d] = R @ uvv[c] + T[ai] if forward else R.T @ (uvv[c] - T[ai])
                seen.add(d)
                stack.append(d)
    return uvv


def _pins(conn, cut, sysm):
    """Two coordinate variables per component to pin at 0 (a vertex with free coordinates)."""
    from ..field.connection import dual_graph

    _, ncomp, lab = dual_graph(conn)
    pins = []
    cv = sysm.coord_var
    for c in range(ncomp):
        faces = np.nonzero(lab == c)[0]
        copies = np.unique(cut.Fc[faces])
        good = copies[(cv[copies, 0] >= 0) & (cv[copies, 1] >= 0)]
        # not a vertex whose coordinates are rounded (a singular one): pinning it
        # would fix it at the origin before the rounding could place it
        plain = good[~np.isin(cv[good], sysm.integer).any(axis=1)]
        good = plain if plain.size else good
        if good.size:
            pins += [int(cv[good[0], 0]), int(cv[good[0], 1])]
        else:  # every vertex on an aligned boundary: pin the iso-values instead
            cand = sorted(
                {int(v) for c2 in copies for v in sysm.P[2 * c2].indices}
                | {int(v) for c2 in copies for v in sysm.P[2 * c2 + 1].indices}
            )
            pins += cand[:2]
    return pins
