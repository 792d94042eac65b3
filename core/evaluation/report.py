"""The run report: per-frame plots (the paper's Figs. 4 and 5), renders, Markdown and HTML.

Plots and renders are drawn with matplotlib's Agg canvas directly (no pyplot, no
GUI backend), so this module is safe to use from the engine and from a GUI process.
Renders are a flat-shaded orthographic projection drawn back to front (painter's
algorithm with back faces culled): enough to see the stretch map and the quad
layout on a few frames without a 3D viewer.
"""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np

from ..io.meshio import atomic_path

OURS_COLOUR = "#1f77b4"
BASE_COLOUR = "#d62728"


def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: Path) -> None:
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", dpi=100)


def plot_per_frame(series: dict[str, list[dict]], path: str | Path) -> Path:
    """Per-frame Hausdorff distance and corner-angle deviation, one curve per mesh.

    Parameters
    ----------
    series : dict
        Label -> list of per-frame dicts with ``frame``, ``hausdorff_rel`` and
        ``angle_dev_deg`` (the ``frames`` lists of report.json).
    path : str or Path
        PNG written.
    """
    path = Path(path)
    fig = _figure(9, 3.4)
    ax1, ax2 = fig.subplots(1, 2)
    colours = [OURS_COLOUR, BASE_COLOUR, "#2ca02c", "#9467bd", "#8c564b"]
    for (label, frames), col in zip(series.items(), colours):
        f = [r["frame"] for r in frames]
        ax1.plot(f, [100 * r["hausdorff_rel"] for r in frames], color=col, label=label, lw=1.5)
        ax2.plot(f, [r["angle_dev_deg"] for r in frames], color=col, label=label, lw=1.5)
    ax1.set_title("Hausdorff distance (% of bbox diagonal)")
    ax2.set_title("mean |corner angle - 90°| (degrees)")
    for ax in (ax1, ax2):
        ax.set_xlabel("frame")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)
    return path


def view_rotation(V: np.ndarray) -> np.ndarray:
    """A 3/4 view: the two principal axes of largest spread across the picture."""
    c = V - V.mean(0)
    _, _, Vt = np.linalg.svd(c[:: max(1, len(c) // 5000)], full_matrices=False)
    R = Vt.copy()
    if np.linalg.det(R) < 0:
        R[2] *= -1
    a = np.radians(25.0)  # turn a little about the vertical axis, then tilt
    ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    return ry @ R


def render(
    V: np.ndarray,
    F: np.ndarray,
    path: str | Path,
    face_values: np.ndarray | None = None,
    quads: tuple[np.ndarray, np.ndarray] | None = None,
    title: str = "",
    rotation: np.ndarray | None = None,
    cmap: str = "viridis",
    vmax: float | None = None,
) -> Path:
    """Render a triangle mesh, optionally coloured per face, optionally with a quad
    mesh's edges drawn over it, to PNG.

    Parameters
    ----------
    V : (n, 3) float, F : (m, 3) int
        The surface.
    face_values : (m,) float, optional
        Colour-mapped per face (with a colour bar); grey shading otherwise.
    quads : ((q, 3) float, (f, 4) int), optional
        A quad mesh on the same surface, drawn as its faces' outlines.
    rotation : (3, 3) float, optional
        View rotation (default from the shape); pass one to keep views equal.
    """
    from matplotlib import colormaps
    from matplotlib.collections import PolyCollection

    path = Path(path)
    R = view_rotation(V) if rotation is None else rotation
    P = (V - V.mean(0)) @ R.T
    tri = P[F]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    front = n[:, 2] > 0
    nn = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    light = np.array([0.3, 0.4, 0.87])
    shade = 0.35 + 0.65 * np.clip(nn @ (light / np.linalg.norm(light)), 0, 1)
    order = np.nonzero(front)[0]
    order = order[np.argsort(tri[order, :, 2].mean(1))]
    if face_values is not None:
        vals = np.asarray(face_values, float)
        top = vmax if vmax is not None else float(np.percentile(vals, 98)) or 1.0
        base = colormaps[cmap](np.clip(vals / top, 0, 1))[:, :3]
    else:
        base = np.tile([0.78, 0.78, 0.8], (F.shape[0], 1))
    col = np.clip(base * shade[:, None], 0, 1)
    fig = _figure(5, 5)
    ax = fig.add_axes([0.02, 0.02, 0.96, 0.9] if face_values is None else [0.02, 0.02, 0.8, 0.9])
    ax.add_collection(PolyCollection(tri[order, :, :2], facecolors=col[order], edgecolors="none", antialiaseds=False))
    if quads is not None:
        QV, Q = quads
        QP = (QV - V.mean(0)) @ R.T
        poly = QP[Q]
        qn = np.cross(poly[:, 2] - poly[:, 0], poly[:, 3] - poly[:, 1])
        vis = qn[:, 2] > 0
        ax.add_collection(PolyCollection(poly[vis, :, :2], facecolors="none", edgecolors="#111111", linewidths=0.35))
    lo, hi = P[:, :2].min(0), P[:, :2].max(0)
    pad = 0.03 * (hi - lo).max()
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.axis("off")
    if title:
        fig.suptitle(title, fontsize=10)
    if face_values is not None:
        from matplotlib.cm import ScalarMappable
        from matplotlib.colors import Normalize

        cax = fig.add_axes([0.85, 0.15, 0.03, 0.65])
        fig.colorbar(ScalarMappable(Normalize(0, top), cmap), cax=cax)
    _save(fig, path)
    return path


def _table_rows(results: dict[str, dict]) -> list[list[str]]:
    rows = []
    for label, r in results.items():
        s = r["summary"]
        rows.append(
            [
                label,
                str(s["quads"]),
                f"{100 * s['hausdorff_rel_mean']:.3f}%",
                f"{100 * s['hausdorff_rel_max']:.3f}%",
                f"{100 * s['mean_dist_rel_mean']:.4f}%",
                f"{s['angle_dev_deg_reference']:.2f}",
                f"{s['angle_dev_growth_deg']:+.2f}",
                f"{s['angle_dev_deg_mean']:.2f}",
                f"{s['min_scaled_jacobian']:.2f}",
            ]
        )
    return rows


TABLE_HEAD = [
    "mesh",
    "quads",
    "Hausdorff mean",
    "Hausdorff max",
    "mean distance",
    "angle dev. ref. (°)",
    "growth (°)",
    "angle dev. mean (°)",
    "min scaled Jacobian",
]


def write_report(out_dir: str | Path, report: dict, images: dict[str, str]) -> tuple[Path, Path]:
    """Write ``report.md`` and ``report.html`` beside the PNGs.

    Parameters
    ----------
    out_dir : str or Path
    report : dict
        The content of report.json (``input``, ``parameters``, ``timings``,
        ``quads``, and ``evaluation`` label -> {summary, frames} when measured).
    images : dict
        Caption -> PNG file name (relative to ``out_dir``).
    """
    out = Path(out_dir)
    ev = report.get("evaluation", {})
    lines = [
        f"# aaquad report: {report['input']}",
        "",
        f"{report['frames']} frames, {report['faces']} faces; aaquad {report['version']}.",
        "",
    ]
    q = report["quads"]
    lines += [
        f"Quad mesh: {q['quads']} quads, {q['vertices']} vertices, {q['irregular_vertices']} irregular, "
        f"{q['non_manifold_edges']} non-manifold edges, {q['squares_missing']} squares not extracted; "
        f"UV: {report['parametrization']['flipped']} flipped triangles.",
        "",
    ]
    if ev:
        lines += ["## Over the animation", "", "| " + " | ".join(TABLE_HEAD) + " |", "|" + "---|" * len(TABLE_HEAD)]
        lines += ["| " + " | ".join(r) + " |" for r in _table_rows(ev)]
        lines += [
            "",
            "Hausdorff and mean distance are sampled (Metro-style) and relative to the reference "
            "frame's bounding-box diagonal; the angle deviation is the mean |corner angle - 90°| on the "
            "reference frame, then its growth over the animation.",
            "",
        ]
    lines += ["## Time per stage (s)", "", "| stage | seconds |", "|---|---|"]
    lines += [f"| {k} | {v:.2f} |" for k, v in report["timings"].items()]
    lines += [""]
    for cap, name in images.items():
        lines += [f"## {cap}", "", f"![{cap}]({name})", ""]
    lines += ["## Parameters", "", "```json", _json(report["parameters"]), "```", ""]
    md = "\n".join(lines)
    md_path = out / "report.md"
    with atomic_path(md_path, suffix=".md") as tmp:
        Path(tmp).write_text(md, encoding="utf-8")
    html_path = out / "report.html"
    with atomic_path(html_path, suffix=".html") as tmp:
        Path(tmp).write_text(_html(report, ev, images), encoding="utf-8")
    return md_path, html_path


def _json(d) -> str:
    import json

    return json.dumps(d, indent=2)


def _html(report: dict, ev: dict, images: dict[str, str]) -> str:
    e = html.escape
    q = report["quads"]
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'><title>aaquad report</title>",
        "<style>body{font-family:sans-serif;max-width:1000px;margin:2em auto;color:#222}"
        "table{border-collapse:collapse}td,th{border:1px solid #bbb;padding:3px 8px;text-align:right}"
        "th{background:#eee}td:first-child{text-align:left}img{max-width:100%}</style></head><body>",
        f"<h1>aaquad report</h1><p>{e(report['input'])}: {report['frames']} frames, {report['faces']} faces; "
        f"aaquad {e(report['version'])}.</p>",
        f"<p>Quad mesh: {q['quads']} quads, {q['vertices']} vertices, {q['irregular_vertices']} irregular, "
        f"{q['non_manifold_edges']} non-manifold edges, {q['squares_missing']} squares not extracted; UV: "
        f"{report['parametrization']['flipped']} flipped triangles.</p>",
    ]
    if ev:
        parts.append(
            "<h2>Over the animation</h2><table><tr>" + "".join(f"<th>{e(h)}</th>" for h in TABLE_HEAD) + "</tr>"
        )
        for r in _table_rows(ev):
            parts.append("<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>")
        parts.append("</table>")
    parts.append(
        "<h2>Time per stage</h2><table><tr><th>stage</th><th>seconds</th></tr>"
        + "".join(f"<tr><td>{e(k)}</td><td>{v:.2f}</td></tr>" for k, v in report["timings"].items())
        + "</table>"
    )
    for cap, name in images.items():
        parts.append(f"<h2>{e(cap)}</h2><img src='{e(name)}' alt='{e(cap)}'>")
    parts.append(f"<h2>Parameters</h2><pre>{e(_json(report['parameters']))}</pre></body></html>")
    return "\n".join(parts)
