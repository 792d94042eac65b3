"""Reading the evaluated shape of a mesh object over the frames.

Each frame is evaluated through the view layer's depsgraph (what the viewport shows:
armature, shape keys, Mesh Cache, simulation bakes, any modifier enabled for the
viewport), and its connectivity is compared with the first frame's: the vertex count,
every polygon's size and every corner's vertex. When it changes, :class:`TopologyChanged`
names the modifiers of the object that change topology.
"""

from __future__ import annotations

import numpy as np

#: modifier types that can make the evaluated connectivity differ from the mesh's (and,
#: for most, from one frame to the next): Blender's "Generate" modifiers and the
#: physics/cache ones that build their own geometry
TOPOLOGY_MODIFIERS = frozenset(
    {
        "ARRAY",
        "BEVEL",
        "BOOLEAN",
        "BUILD",
        "DECIMATE",
        "EDGE_SPLIT",
        "NODES",
        "MASK",
        "MIRROR",
        "MULTIRES",
        "REMESH",
        "SCREW",
        "SKIN",
        "SOLIDIFY",
        "SUBSURF",
        "TRIANGULATE",
        "VOLUME_TO_MESH",
        "WELD",
        "WIREFRAME",
        "EXPLODE",
        "FLUID",
        "OCEAN",
        "PARTICLE_INSTANCE",
        "MESH_SEQUENCE_CACHE",
        "MESH_TO_VOLUME",
    }
)


class CaptureError(Exception):
    """A frame could not be used; the message says why, for the user."""


class TopologyChanged(CaptureError):
    pass


def modifier_label(mod) -> str:
    """``Decimate modifier "Decimate.001"``."""
    try:
        kind = type(mod).bl_rna.properties["type"].enum_items[mod.type].name
    except Exception:
        kind = mod.type.title()
    return f'{kind} modifier "{mod.name}"'


def topology_modifiers(obj) -> list:
    """The object's viewport-enabled modifiers that can change topology."""
    return [m for m in obj.modifiers if m.type in TOPOLOGY_MODIFIERS and m.show_viewport]


def read_evaluated(obj, depsgraph):
    """One frame of ``obj`` as evaluated in ``depsgraph``.

    Returns
    -------
    co : (n, 3) float32
        Vertex positions in the object's space.
    totals : (p,) int32
        Corners per polygon.
    corners : (l,) int32
        Vertex of every corner (polygon by polygon).
    matrix : (4, 4) float64
        The object's world matrix on this frame.
    """
    ev = obj.evaluated_get(depsgraph)
    me = ev.to_mesh()
    try:
        n = len(me.vertices)
        co = np.empty(3 * n, np.float32)
        me.vertices.foreach_get("co", co)
        totals = np.empty(len(me.polygons), np.int32)
        me.polygons.foreach_get("loop_total", totals)
        corners = np.empty(len(me.loops), np.int32)
        me.loops.foreach_get("vertex_index", corners)
        matrix = np.array(ev.matrix_world, dtype=np.float64)
    finally:
        ev.to_mesh_clear()
    return co.reshape(n, 3), totals, corners, matrix


class FrameCapture:
    """The frames of one object, read one at a time (so that a modal operator can
    spread the reading over timer ticks).

    Parameters
    ----------
    obj : bpy.types.Object
        A mesh object.
    frames : list of int
        Scene frames to read, increasing.
    """

    def __init__(self, obj, frames: list[int]):
        if obj is None or obj.type != "MESH":
            raise CaptureError("select a mesh object")
        if not frames:
            raise CaptureError("the frame range is empty")
        self.obj = obj
        self.name = obj.name
        self.frames = list(frames)
        self.positions: list[np.ndarray] = []
        self.matrices: list[np.ndarray] = []
        self.totals: np.ndarray | None = None
        self.corners: np.ndarray | None = None

    @property
    def done(self) -> bool:
        return len(self.positions) == len(self.frames)

    @property
    def fraction(self) -> float:
        return len(self.positions) / len(self.frames)

    def read_next(self, context) -> None:
        """Set the scene to the next frame and read the object's evaluated shape."""
        i = len(self.positions)
        frame = self.frames[i]
        scene = context.scene
        scene.frame_set(frame)
        try:
            obj = self.obj
            _ = obj.name  # raises ReferenceError when the object was deleted meanwhile
        except ReferenceError:
            raise CaptureError(f'the object "{self.name}" was removed while its frames were read') from None
        co, totals, corners, matrix = read_evaluated(obj, context.evaluated_depsgraph_get())
        if i == 0:
            if totals.size == 0:
                raise CaptureError(f'"{self.name}" has no faces on frame {frame}')
            self.totals, self.corners = totals, corners
            self.n_vertices = co.shape[0]
        elif (
            co.shape[0] != self.n_vertices
            or not np.array_equal(totals, self.totals)
            or not np.array_equal(corners, self.corners)
        ):
            raise TopologyChanged(self._topology_message(frame, co.shape[0], totals))
        if not np.all(np.isfinite(co)):
            raise CaptureError(f'"{self.name}" has non-finite vertex positions on frame {frame}')
        self.positions.append(co)
        self.matrices.append(matrix)

    def _topology_message(self, frame: int, n: int, totals: np.ndarray) -> str:
        first = self.frames[0]
        what = (
            f"frame {first}: {self.n_vertices} vertices, {self.totals.size} faces; "
            f"frame {frame}: {n} vertices, {totals.size} faces"
        )
        if n == self.n_vertices and totals.size == self.totals.size:
            what = f"frames {first} and {frame} have the same counts but different faces"
        mods = topology_modifiers(self.obj)
        if mods:
            why = (
                "modifiers that change topology: "
                + ", ".join(modifier_label(m) for m in mods)
                + ": disable them in the viewport (or apply them) and run again"
            )
        else:
            why = (
                "no modifier of the object changes topology: the mesh itself changes over the frames "
                "(a script, a mesh sequence or a geometry-changing driver)"
            )
        return f'the connectivity of "{self.name}" changes over the frames ({what}); {why}'

    def arrays(self):
        """Frames (k, n, 3) float64 for the engine, the triangles, and the result's
        world matrix: positions are kept in the object's space when its world matrix
        is the same on every frame (the result gets that matrix), else they are taken
        in world space (the result gets the identity)."""
        from .engine import fan_triangles

        V = np.stack(self.positions).astype(np.float64)
        M = np.stack(self.matrices)
        F, _ = fan_triangles(self.totals, self.corners)
        if np.allclose(M, M[0], rtol=0, atol=1e-9 * max(1.0, float(np.abs(M[0]).max()))):
            return V, F, M[0], False
        Vw = np.einsum("kij,knj->kni", M[:, :3, :3], V) + M[:, None, :3, 3]
        return Vw, F, np.eye(4), True
