"""Draw resources/aaquad.png (256x256): a bent quad grid, the tool's subject.

.venv/bin/python packaging/make_icon.py
"""

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure


def main() -> None:
    fig = Figure(figsize=(2.56, 2.56), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_axes([0, 0, 1, 1])
    ax.set_xlim(-1.1, 1.1)
    ax.set_ylim(-1.1, 1.1)
    ax.axis("off")
    ax.add_patch(
        __import__("matplotlib.patches", fromlist=["FancyBboxPatch"]).FancyBboxPatch(
            (-1.0, -1.0), 2.0, 2.0, boxstyle="round,pad=0.0,rounding_size=0.35", color="#1f3b63"
        )
    )
    n = 7
    u, v = np.meshgrid(np.linspace(0, 1, n + 1), np.linspace(0, 1, n + 1), indexing="ij")
    # an elbow: the grid follows a bend, quads stretch on the outside of it
    ang = 0.5 * np.pi * u
    r = 0.35 + 0.5 * v
    x = -0.62 + r * np.cos(ang) * 1.45
    y = -0.62 + r * np.sin(ang) * 1.45
    polys, cols = [], []
    for i in range(n):
        for j in range(n):
            polys.append(
                [
                    (x[i, j], y[i, j]),
                    (x[i + 1, j], y[i + 1, j]),
                    (x[i + 1, j + 1], y[i + 1, j + 1]),
                    (x[i, j + 1], y[i, j + 1]),
                ]
            )
            t = (j + 0.5) / n
            cols.append((0.98, 0.6 + 0.3 * (1 - t), 0.2 + 0.6 * (1 - t)))
    ax.add_collection(PolyCollection(polys, facecolors=cols, edgecolors="#10223a", linewidths=1.4))
    out = Path(__file__).resolve().parents[1] / "resources" / "aaquad.png"
    fig.savefig(out, dpi=100, transparent=True)
    print(out)


if __name__ == "__main__":
    main()
