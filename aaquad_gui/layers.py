"""What the 3D view draws, one class per layer.

Each layer turns the session's data on the current frame (a :class:`Frame`) into the
view's geometry with one method, ``draw(view, frame)``; the layers that keep data per
result (the stretch colours, the faces that get a cross, the quad edges) compute it in
``restyle``. :class:`Scene` holds them all and draws them in order.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from core.geometry import vertex_normals

from . import scene
from .view import LEFT, RIGHT, SINGLE

SURFACE = (0.82, 0.82, 0.8)  # the light shaded surface under the quads
EDGE = [0.06, 0.07, 0.09]  # quad edges: crisp and dark
# highlights in cold colours: the quality scale is warm (light, yellow, red, purple)
WORST_COLOUR = [0.0, 0.9, 1.0]
PICK_COLOUR = [0.15, 0.4, 1.0]
BASELINE_RED = [0.85, 0.1, 0.1]
WIRE_GREY = [0.45, 0.45, 0.45]
HARD_PURPLE = [0.55, 0.0, 0.75]
VALENCE3, VALENCE5 = [[0.1, 0.75, 0.2]], [[0.9, 0.1, 0.1]]


def mean_edge(V: np.ndarray, E: np.ndarray) -> float:
    return float(np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1).mean()) if E.size else 0.0


def singularity_colours(field) -> np.ndarray:
    """Green for valence 3 (index > 0), red for valence 5."""
    return np.where(field.singular_index[:, None] > 0, VALENCE3, VALENCE5)


def _pairs(pts: np.ndarray) -> np.ndarray:
    return np.arange(pts.shape[0]).reshape(-1, 2)


class Frame:
    """The session's data on the current frame, with the Layers dock's choices, as the layers read it."""

    def __init__(self, session, wireframe: bool = False, stretch_mode: int = 0, quad_style: int = 0):
        s = session
        self.session = s
        self.index = s.frame
        self.V = s.frames[s.frame]
        self.F = s.seq.faces
        self.V0 = s.reference
        self.split = s.split
        self.layers = s.layers
        self.measure = s.measure
        self.analysis, self.field, self.quads = s.stages["analysis"], s.stages["field"], s.stages["quads"]
        self.baseline = s.baseline.quads if s.baseline is not None else None
        self.baseline_field = s.baseline_field
        self.P, self.Pb = s.quad_positions, s.baseline_positions
        self.quality, self.summary = s.quality_values, s.quality_summary
        self.wireframe, self.stretch_mode, self.quad_style = wireframe, stretch_mode, quad_style
        self.ours = {LEFT} if self.split else {SINGLE}
        self.quality_on = self.layers["quality"]
        self.show_quads = self.layers["quads"]
        # which panes the quads cover with a filled surface (the input is hidden there)
        self.fill_ours = self.P is not None and self.show_quads and (self.quality_on or quad_style == 1)
        self.fill_base = self.Pb is not None and self.split and self.show_quads and self.quality_on

    @cached_property
    def Vn(self) -> np.ndarray:  # noqa: N802
        return vertex_normals(self.V, self.F)


class StretchMap:
    """The input coloured by the stretch: averaged over the frames, or this frame's."""

    def __init__(self) -> None:
        self.vmax = None
        self.vertex_colours = None

    def restyle(self, an, F: np.ndarray, n_vertices: int) -> None:
        colours, self.vmax = scene.stretch_colors(an.stretch)
        self.vertex_colours = scene.face_to_vertex(F, n_vertices, colours)

    def colours(self, fr: Frame) -> tuple[np.ndarray | None, dict | None]:
        """Per-vertex colours of the input and their colour bar (None, None when off)."""
        an = fr.analysis
        if not (fr.layers["stretch"] and an is not None):
            return None, None
        if fr.stretch_mode == 1 and an.frame_stretch is not None:
            fc, vmax = scene.stretch_colors(an.frame_stretch[fr.index], self.vmax)
            cols = scene.face_to_vertex(fr.F, fr.V.shape[0], fc)
            return cols, {"title": "stretch", "top": f"{vmax:.2g}", "bottom": "0", "stops": scene.STRETCH_STOPS}
        vmax = self.vmax
        return self.vertex_colours, {"title": "s_t", "top": f"{vmax:.2g}", "bottom": "0", "stops": scene.STRETCH_STOPS}


class InputMesh:
    """The input surface (stretch colours or light grey) and its wireframe, in the panes no quads cover."""

    def __init__(self, stretch: StretchMap) -> None:
        self.stretch = stretch
        self._tri_edges = None

    def reset(self) -> None:
        self._tri_edges = None

    def draw(self, view, fr: Frame) -> dict | None:
        """Returns the stretch map's colour bar (None when it is off)."""
        cols, legend = self.stretch.colours(fr)
        panes = set()
        if fr.split:
            panes |= ({LEFT} if not fr.fill_ours else set()) | ({RIGHT} if not fr.fill_base else set())
        elif not fr.fill_ours:
            panes.add(SINGLE)
        on = fr.layers["mesh"]
        view.set_mesh("mesh", fr.V, fr.F, cols, on, panes, normals=fr.Vn, base_color=SURFACE)
        if fr.wireframe and on:
            if self._tri_edges is None or self._tri_edges[0] is not fr.F:
                self._tri_edges = (fr.F, scene.quad_edges(fr.F))  # the same for any polygon size
            view.set_lines("wire", fr.V, self._tri_edges[1], WIRE_GREY, 1.0, True, panes)
        else:
            view.remove("wire")
        return legend


class CrossSampling:
    """The faces that get a cross, the crosses' size and how far they float over the surface."""

    def __init__(self) -> None:
        self.faces = None
        self.count = None
        self.scale = self.lift = 0.0

    def restyle(self, V0: np.ndarray, F: np.ndarray, count: int, bbox_diagonal: float) -> None:
        self.count = count
        self.faces = scene.subsample_faces(V0, F, count)
        spacing = np.sqrt(scene.surface_area(V0, F) / max(min(count, F.shape[0]), 1))
        self.scale = 0.3 * spacing  # arm length: crosses a third of their spacing apart
        self.lift = 0.25 * min(self.scale, bbox_diagonal / np.sqrt(F.shape[0]))

    def ready(self, fr: Frame) -> bool:
        return fr.field is not None and fr.analysis is not None and self.faces is not None


class CrossField:
    """A cross per sampled face, carried onto the frame: the initial one (from the
    deformation, ``"field0"``) or the smoothed one (``"field"``). Ours only."""

    def __init__(self, key: str, sampling: CrossSampling) -> None:
        self.key, self.sampling = key, sampling
        self.colour = [0.15, 0.35, 0.95] if key == "field0" else [0.05, 0.2, 0.3]

    def draw(self, view, fr: Frame) -> None:
        smp = self.sampling
        if not smp.ready(fr) or not fr.layers[self.key]:
            view.remove(self.key)  # rebuilt when shown: uploads cost the renderer, hidden or not
            return
        an, field, F, faces = fr.analysis, fr.field, fr.F, smp.faces
        d1, d2 = (an.direction, None) if self.key == "field0" else (field.direction, field.direction2)
        Fs = F[faces]  # only the faces that get a cross are carried
        d1t = scene.transport_directions(fr.V0, fr.V, Fs, d1[faces])
        d2t = scene.transport_directions(fr.V0, fr.V, Fs, (d2 if d2 is not None else np.cross(an.basis.n, d1))[faces])
        seg = scene.cross_segments(fr.V, Fs, d1t, d2t, np.arange(faces.size), smp.scale)
        fn = scene.surface_normals(fr.Vn, F, faces)
        pts = scene.lift(seg, np.tile(fn, (2, 1)), smp.lift).reshape(-1, 3)
        view.set_lines(self.key, pts, _pairs(pts), self.colour, 1.5, True, fr.ours)


class HardConstraints:
    """The faces whose direction is held fixed (boundary, curvature), a bar each."""

    def __init__(self, sampling: CrossSampling) -> None:
        self.sampling = sampling
        self.faces = self.directions = None

    def restyle(self, an, field) -> None:
        self.faces = field.constrained_faces
        self.directions = field.constrained_direction

    def draw(self, view, fr: Frame) -> None:
        hf, smp = self.faces, self.sampling
        if not smp.ready(fr) or not (hf.size and fr.layers["hard"]):
            view.remove("hard")
            return
        dt = scene.transport_directions(fr.V0, fr.V, fr.F[hf], self.directions)
        seg = scene.lift(
            scene.constraint_segments(fr.V, fr.F, hf, dt, 1.6 * smp.scale),
            scene.surface_normals(fr.Vn, fr.F, hf),
            smp.lift,
        ).reshape(-1, 3)
        view.set_lines("hard", seg, _pairs(seg), HARD_PURPLE, 2.0, True, fr.ours)


class Singularities:
    """Our field's singular vertices (green valence 3, red valence 5), and in the split
    view the baseline's in its pane."""

    def __init__(self, sampling: CrossSampling) -> None:
        self.sampling = sampling
        self.vertices = self.colours = None

    def restyle(self, field) -> None:
        self.vertices, self.colours = field.singular_vertices, singularity_colours(field)

    def draw(self, view, fr: Frame) -> None:
        if self.sampling.ready(fr) and self.vertices.size:
            view.set_points("sing", fr.V[self.vertices], self.colours, 11.0, fr.layers["sing"], fr.ours)
        else:
            view.remove("sing")
        bf = fr.baseline_field
        if fr.split and bf is not None and bf.singular_vertices.size and fr.layers["sing"]:
            view.set_points("baseline_sing", fr.V[bf.singular_vertices], singularity_colours(bf), 11.0, True, {RIGHT})
        else:
            view.remove("baseline_sing")


class QuadEdges:
    """A quad mesh's edges and how far they float over the surface (per result)."""

    def __init__(self) -> None:
        self.edges = None
        self.lift = 0.0

    def restyle(self, qm) -> None:
        self.edges = scene.quad_edges(qm.Q)
        self.lift = 0.12 * mean_edge(qm.V, self.edges)


class OurQuads:
    """Our quad mesh: dark edges over the input, or filled (its quality colours, or
    shaded), and the worst quads outlined in cyan."""

    def __init__(self) -> None:
        self.style = QuadEdges()

    def draw(self, view, fr: Frame) -> None:
        qm, P = fr.quads, fr.P
        if P is None:
            for key in ("quads", "quads_fill", "worst"):
                view.remove(key)
            return
        Pn = scene.surface_normals(fr.Vn, fr.F, qm.face, qm.bary)
        lift = self.style.lift
        view.set_lines("quads", scene.lift(P, Pn, lift), self.style.edges, EDGE, 1.5, fr.show_quads, fr.ours)
        if fr.fill_ours:
            qcols = scene.quality_colors(fr.quality["ours"], fr.measure) if fr.quality_on else None
            V4, T, C4 = scene.flat_quads(P, qm.Q, qcols)
            view.set_mesh("quads_fill", V4, T, C4, True, fr.ours, normals=Pn[qm.Q].reshape(-1, 3), base_color=SURFACE)
        else:
            view.remove("quads_fill")
        if fr.session.worst_on:
            seg = scene.quad_outline_segments(scene.lift(P, Pn, 1.5 * lift), qm.Q, fr.session.worst)
            view.set_lines(
                "worst",
                seg.reshape(-1, 3),
                np.arange(2 * seg.shape[0]).reshape(-1, 2),
                WORST_COLOUR,
                3.0,
                True,
                fr.ours,
            )
        else:
            view.remove("worst")


class BaselineQuads:
    """Plain MIQ's quads: red over ours in the single view; in the split view in their own
    pane, dark edges over the input or filled with their quality colours."""

    def __init__(self) -> None:
        self.style = QuadEdges()

    def draw(self, view, fr: Frame) -> None:
        b, Pb = fr.baseline, fr.Pb
        if Pb is None:
            for key in ("baseline", "baseline_quads", "baseline_fill"):
                view.remove(key)
            return
        Pbn = scene.surface_normals(fr.Vn, fr.F, b.face, b.bary)
        Lb = scene.lift(Pb, Pbn, self.style.lift)
        if fr.split:
            view.remove("baseline")
            view.set_lines("baseline_quads", Lb, self.style.edges, EDGE, 1.5, fr.show_quads, {RIGHT})
            if fr.fill_base:
                bcols = scene.quality_colors(fr.quality["baseline"], fr.measure)
                V4, T, C4 = scene.flat_quads(Pb, b.Q, bcols)
                view.set_mesh("baseline_fill", V4, T, C4, True, {RIGHT}, normals=Pbn[b.Q].reshape(-1, 3))
            else:
                view.remove("baseline_fill")
        else:
            view.set_lines("baseline", Lb, self.style.edges, BASELINE_RED, 1.2, True, {SINGLE})
            view.remove("baseline_quads")
            view.remove("baseline_fill")


class PickMarker:
    """The last click: the picked quad outlined in blue, or a blue point."""

    def __init__(self, quads: OurQuads) -> None:
        self.quads = quads

    def draw(self, view, fr: Frame) -> None:
        s = fr.session
        pt = s.pick_point
        pane = {s.pick_pane or SINGLE}
        if pt is None:
            return
        if s.pick_quad is not None:
            key, q = s.pick_quad
            qm, P = s.mesh(key), s.positions(key)
            if qm is not None and P is not None and q < qm.Q.shape[0]:
                seg = scene.quad_outline_segments(P, qm.Q, [q]).reshape(-1, 3)
                n = scene.quad_normals(P, qm.Q[q : q + 1])
                seg = seg + 1.5 * self.quads.style.lift * n
                view.set_lines("pick_quad", seg, _pairs(seg), PICK_COLOUR, 3.0, True, pane)
                view.remove("pick")
                return
        view.remove("pick_quad")
        view.set_points("pick", np.asarray(pt)[None], [PICK_COLOUR], 12.0, True, pane)


class Overlays:
    """The colour bars (stretch, quality) and, in the split view, each pane's title and figures."""

    def draw(self, view, fr: Frame, legend: list) -> None:
        measure = fr.measure
        if fr.quality_on and fr.quality:
            good, bad = scene.QUALITY_RANGE[measure]
            legend.append(
                {
                    "title": "angle dev." if measure == "angle" else "scaled Jac.",
                    "top": f"{bad:g}°+" if measure == "angle" else f"≤{bad:g}",
                    "bottom": f"{good:g}°" if measure == "angle" else f"{good:g}",
                    "stops": scene.QUALITY_STOPS,
                }
            )
        view.legends = legend
        if not fr.split:
            return
        unit = "°" if measure == "angle" else ""
        for pane, key, name, mesh in ((LEFT, "ours", "ours", fr.quads), (RIGHT, "baseline", "plain MIQ", fr.baseline)):
            sm = fr.summary.get(key)
            t = name + (f" · {mesh.Q.shape[0]} quads" if mesh is not None else "")
            if sm is not None:
                t += (
                    f"\n{'angle dev.' if measure == 'angle' else 'scaled Jacobian'} mean {sm.mean:.2f}{unit}, "
                    f"worst {sm.worst:.1f}{unit}"
                )
            view.pane_titles[pane] = t


class Scene:
    """Every layer, drawn in order: the input, the crosses, the singularities, the
    quads, the baseline, the pick, the overlays."""

    def __init__(self) -> None:
        self.stretch = StretchMap()
        self.mesh = InputMesh(self.stretch)
        self.crosses = CrossSampling()
        self.field0 = CrossField("field0", self.crosses)
        self.field = CrossField("field", self.crosses)
        self.hard = HardConstraints(self.crosses)
        self.sing = Singularities(self.crosses)
        self.quads = OurQuads()
        self.baseline = BaselineQuads()
        self.pick = PickMarker(self.quads)
        self.overlays = Overlays()

    def restyle_analysis(self, session) -> None:
        an = session.stages["analysis"]
        if an is not None:
            self.stretch.restyle(an, session.seq.faces, session.frames[0].shape[0])

    def restyle_field(self, session, count: int) -> None:
        an, field = session.stages["analysis"], session.stages["field"]
        if field is None or an is None:
            return
        seq = session.seq
        self.crosses.restyle(session.reference, seq.faces, count, seq.info().bbox_diagonal)
        self.sing.restyle(field)
        self.hard.restyle(an, field)

    def restyle_quads(self, session) -> None:
        qm = session.stages["quads"]
        if qm is not None:
            self.quads.style.restyle(qm)

    def restyle_baseline(self, session) -> None:
        self.baseline.style.restyle(session.baseline.quads)

    def draw(self, view, fr: Frame) -> None:
        legend = []
        stretch_legend = self.mesh.draw(view, fr)
        if stretch_legend is not None:
            legend.append(stretch_legend)
        for layer in (self.field0, self.field, self.hard, self.sing, self.quads, self.baseline, self.pick):
            layer.draw(view, fr)
        self.overlays.draw(view, fr, legend)
