"""Generated, license-clean meshes and animations for tests and the demo.

Every function returns new arrays; the sequences are :class:`MeshSequence` objects
built from arrays. Generation is vectorised: the default demo takes a few ms.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from ..geometry import quads_to_triangles
from .sequence import MeshSequence

# ----------------------------------------------------------------------------- static meshes


def grid(nu: int = 20, nv: int = 20, size: tuple[float, float] = (1.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """A planar triangulated grid in the xy-plane (normal +z).

    Returns
    -------
    V : ((nu + 1) (nv + 1), 3) float64
    F : (2 nu nv, 3) int64
    """
    u = np.linspace(0.0, size[0], nu + 1)
    v = np.linspace(0.0, size[1], nv + 1)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    V = np.stack([uu.ravel(), vv.ravel(), np.zeros(uu.size)], axis=1)
    return V, _grid_faces(nu, nv, wrap_u=False, wrap_v=False)


def _grid_faces(nu: int, nv: int, wrap_u: bool, wrap_v: bool) -> np.ndarray:
    """Triangles of a (nu x nv)-cell grid whose vertex (i, j) has index i * cols + j."""
    cols = nv if wrap_v else nv + 1
    rows_cells = nu
    cols_cells = nv
    ii, jj = np.meshgrid(np.arange(rows_cells), np.arange(cols_cells), indexing="ij")
    i, j = ii.reshape(-1), jj.reshape(-1)
    i1 = (i + 1) % nu if wrap_u else i + 1
    j1 = (j + 1) % nv if wrap_v else j + 1
    a = i * cols + j
    b = i1 * cols + j
    c = i1 * cols + j1
    d = i * cols + j1
    # alternate the diagonal for a less biased triangulation
    flip = ((i + j) % 2).astype(bool)
    t1 = np.where(flip[:, None], np.stack([a, b, d], 1), np.stack([a, b, c], 1))
    t2 = np.where(flip[:, None], np.stack([b, c, d], 1), np.stack([a, c, d], 1))
    return np.concatenate([t1, t2]).astype(np.int64)


def cylinder(
    n_around: int = 32, n_along: int = 40, radius: float = 0.25, length: float = 2.0
) -> tuple[np.ndarray, np.ndarray]:
    """An open tube along +z from 0 to ``length`` (two boundary loops), outward normals."""
    z = np.linspace(0.0, length, n_along + 1)
    a = np.linspace(0.0, 2 * np.pi, n_around, endpoint=False)
    zz, aa = np.meshgrid(z, a, indexing="ij")
    V = np.stack([radius * np.cos(aa).ravel(), radius * np.sin(aa).ravel(), zz.ravel()], axis=1)
    return V, _grid_faces(n_along, n_around, wrap_u=False, wrap_v=True)[:, ::-1].copy()


def annulus(
    n_around: int = 48, n_radial: int = 8, r_in: float = 0.4, r_out: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """A planar disk with a hole (two boundary loops), normal +z."""
    r = np.linspace(r_in, r_out, n_radial + 1)
    a = np.linspace(0.0, 2 * np.pi, n_around, endpoint=False)
    rr, aa = np.meshgrid(r, a, indexing="ij")
    V = np.stack([(rr * np.cos(aa)).ravel(), (rr * np.sin(aa)).ravel(), np.zeros(rr.size)], axis=1)
    return V, _grid_faces(n_radial, n_around, wrap_u=False, wrap_v=True)


def torus(n_major: int = 48, n_minor: int = 24, R: float = 1.0, r: float = 0.35) -> tuple[np.ndarray, np.ndarray]:
    """A torus around the z-axis (genus 1), outward normals."""
    u = np.linspace(0.0, 2 * np.pi, n_major, endpoint=False)
    v = np.linspace(0.0, 2 * np.pi, n_minor, endpoint=False)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    x = (R + r * np.cos(vv)) * np.cos(uu)
    y = (R + r * np.cos(vv)) * np.sin(uu)
    zc = r * np.sin(vv)
    V = np.stack([x.ravel(), y.ravel(), zc.ravel()], axis=1)
    return V, _grid_faces(n_major, n_minor, wrap_u=True, wrap_v=True)


def icosphere(subdivisions: int = 3, radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """A sphere by subdividing an icosahedron (20 * 4**subdivisions faces)."""
    t = (1.0 + 5**0.5) / 2.0
    V = np.array(
        [
            [-1, t, 0],
            [1, t, 0],
            [-1, -t, 0],
            [1, -t, 0],
            [0, -1, t],
            [0, 1, t],
            [0, -1, -t],
            [0, 1, -t],
            [t, 0, -1],
            [t, 0, 1],
            [-t, 0, -1],
            [-t, 0, 1],
        ],
        dtype=np.float64,
    )
    F = np.array(
        [
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ],
        dtype=np.int64,
    )
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    for _ in range(subdivisions):
        e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
        e.sort(axis=1)
        uniq, inv = np.unique(e, axis=0, return_inverse=True)
        mid = V[uniq].mean(axis=1)
        mid /= np.linalg.norm(mid, axis=1, keepdims=True)
        m = F.shape[0]
        idx = inv.reshape(-1) + V.shape[0]
        a, b, c = idx[:m], idx[m : 2 * m], idx[2 * m :]
        V = np.concatenate([V, mid])
        F = np.concatenate(
            [
                np.stack([F[:, 0], a, c], 1),
                np.stack([F[:, 1], b, a], 1),
                np.stack([F[:, 2], c, b], 1),
                np.stack([a, b, c], 1),
            ]
        )
    return V * radius, F


def box(
    nx: int = 6, ny: int = 6, nz: int = 24, size: tuple[float, float, float] = (0.4, 0.4, 2.0)
) -> tuple[np.ndarray, np.ndarray]:
    """A closed box surface made of regular grids on its six sides (watertight, genus 0)."""
    # Build on a lattice of the box's surface points and weld shared boundary points.
    counts = (nx, ny, nz)
    verts: list[np.ndarray] = []
    faces: list[np.ndarray] = []
    base = 0
    for axis in range(3):
        u_ax, v_ax = [a for a in range(3) if a != axis]
        for side in (0, 1):
            nu, nv = counts[u_ax], counts[v_ax]
            gu, gv = np.meshgrid(np.linspace(0, 1, nu + 1), np.linspace(0, 1, nv + 1), indexing="ij")
            P = np.zeros((gu.size, 3))
            P[:, u_ax] = gu.ravel()
            P[:, v_ax] = gv.ravel()
            P[:, axis] = side
            Fs = _grid_faces(nu, nv, False, False)
            # outward orientation: normal of (u, v) is +axis for cyclic (axis, u, v) order
            cyclic = (u_ax - axis) % 3 == 1
            if cyclic != bool(side):
                Fs = Fs[:, ::-1]
            verts.append(P)
            faces.append(Fs + base)
            base += P.shape[0]
    V = np.concatenate(verts)
    F = np.concatenate(faces)
    key = np.round(V * np.array(counts) * 2).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    V = V[first] * np.asarray(size) - np.asarray(size) * np.array([0.5, 0.5, 0.0])
    F = inv.reshape(-1)[F]
    return V, F.astype(np.int64)


def holed_plate(
    holes: int = 2, cells: int = 4, thickness: int = 2, scale: float = 0.1
) -> tuple[np.ndarray, np.ndarray]:
    """A closed plate with ``holes`` square holes through it (genus ``holes``).

    Built as the boundary of a voxel set: a row of ``holes`` blocks of (3 cells)^2
    each with a hole of ``cells`` voxels in the middle, welded; each square voxel
    face is split into two triangles. Watertight and edge-manifold.
    """
    w = 3 * cells
    nx, ny, nz = holes * w - (holes - 1) * cells, w, thickness
    solid = np.ones((nx, ny, nz), bool)
    for h in range(holes):
        x0 = h * (w - cells) + cells
        solid[x0 : x0 + cells, cells : 2 * cells, :] = False
    quads = []
    for axis in range(3):
        for step in (-1, 1):
            nb = np.zeros_like(solid)
            sl = [slice(None)] * 3
            src = [slice(None)] * 3
            if step == 1:
                sl[axis], src[axis] = slice(0, -1), slice(1, None)
            else:
                sl[axis], src[axis] = slice(1, None), slice(0, -1)
            nb[tuple(sl)] = solid[tuple(src)]
            for c in np.argwhere(solid & ~nb):
                u, v = [a for a in range(3) if a != axis]
                o = c.astype(float)
                o[axis] += 1.0 if step == 1 else 0.0
                du, dv = np.eye(3)[u], np.eye(3)[v]
                q = [o, o + du, o + du + dv, o + dv]
                # outward: (du x dv) points along +axis for cyclic (axis, u, v)
                if ((u - axis) % 3 == 1) != (step == 1):
                    q = q[::-1]
                quads.append(q)
    P = np.array(quads).reshape(-1, 3)
    key = np.round(P).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    Q = inv.reshape(-1, 4)
    return P[first] * scale, quads_to_triangles(Q)


# ----------------------------------------------------------------------------- animations


def _rotation_x(angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros(angle.shape + (3, 3))
    R[..., 0, 0] = 1.0
    R[..., 1, 1] = c
    R[..., 1, 2] = -s
    R[..., 2, 1] = s
    R[..., 2, 2] = c
    return R


def bending_tube(
    n_around: int = 32,
    n_along: int = 48,
    n_frames: int = 24,
    max_angle: float = np.pi / 2,
    radius: float = 0.25,
    length: float = 2.0,
    joint_width: float = 0.8,
    bulge: float = 0.2,
) -> MeshSequence:
    """An elbow: a tube bent at its middle by a skinned joint, with a flexing muscle.

    The lower half stays put, the upper half rotates about the x-axis through the
    joint at z = length / 2, blended smoothly over ``joint_width``, as linear blend
    skinning would do: the outside of the elbow stretches along the axis and the
    inside compresses. Above the joint a "biceps" swells by up to ``bulge`` of the
    radius as the elbow bends, stretching the surface around the tube. So the ideal
    cross follows the tube's axis and circumference. Frame 0 is the straight rest
    pose; the angle grows to ``max_angle`` and back.
    """
    V0, F = cylinder(n_around, n_along, radius, length)
    z0 = length / 2.0
    x = np.clip((V0[:, 2] - (z0 - joint_width / 2)) / joint_width, 0.0, 1.0)
    w = x * x * (3 - 2 * x)  # smoothstep skinning weight
    t = np.linspace(0.0, 1.0, n_frames)
    angles = max_angle * np.sin(np.pi * t) ** 2 if n_frames > 2 else max_angle * t
    pivot = np.array([0.0, 0.0, z0])
    frames = np.empty((n_frames, V0.shape[0], 3))
    zb = (V0[:, 2] - (z0 + 0.45 * length / 2)) / (0.25 * length)
    swell = np.exp(-(zb**2))  # muscle profile along the upper tube
    for i, a in enumerate(angles):
        R = _rotation_x(np.array(a))
        P = V0.copy()
        P[:, :2] *= (1.0 + bulge * (a / max_angle if max_angle else 0.0) * swell)[:, None]
        rotated = (P - pivot) @ R.T + pivot
        frames[i] = (1 - w)[:, None] * P + w[:, None] * rotated
    return MeshSequence.from_arrays(frames, F, [f"bend {i:02d}" for i in range(n_frames)], source="demo:bending-tube")


def twisting_bar(
    nx: int = 6,
    ny: int = 6,
    nz: int = 30,
    n_frames: int = 16,
    max_twist: float = np.pi / 2,
    size: tuple[float, float, float] = (0.4, 0.4, 2.0),
) -> MeshSequence:
    """A closed box bar twisted about its long (z) axis, the twist growing along z.

    On the long sides the deformation is a shear, so the ideal cross lies at about
    45 degrees to the bar's axis.
    """
    V0, F = box(nx, ny, nz, size)
    h = V0[:, 2] / size[2]
    frames = np.empty((n_frames, V0.shape[0], 3))
    for i, t in enumerate(np.linspace(0.0, 1.0, n_frames)):
        ang = max_twist * t * h
        c, s = np.cos(ang), np.sin(ang)
        frames[i, :, 0] = c * V0[:, 0] - s * V0[:, 1]
        frames[i, :, 1] = s * V0[:, 0] + c * V0[:, 1]
        frames[i, :, 2] = V0[:, 2]
    return MeshSequence.from_arrays(frames, F, [f"twist {i:02d}" for i in range(n_frames)], source="demo:twisting-bar")


def stretched_grid(phi: float, factors: Sequence[float] = (1.0, 2.0), n: int = 12) -> MeshSequence:
    """A planar grid stretched by each of ``factors`` along the direction at angle ``phi``."""
    V0, F = grid(n, n)
    d = np.array([np.cos(phi), np.sin(phi), 0.0])
    along = V0 @ d
    frames = np.stack([V0 + (f - 1.0) * along[:, None] * d for f in factors])
    return MeshSequence.from_arrays(frames, F, [f"x{f:g}" for f in factors], source="demo:stretched-grid")


DEMOS: dict[str, Callable[[], MeshSequence]] = {
    "bending-tube": bending_tube,
    "twisting-bar": twisting_bar,
}


def demo_sequence(name: str = "bending-tube") -> MeshSequence:
    """The bundled demo sequence used by ``--demo`` and by the GUI at start."""
    try:
        return DEMOS[name]()
    except KeyError:
        raise KeyError(f"unknown demo {name!r} (choose from {', '.join(DEMOS)})") from None
