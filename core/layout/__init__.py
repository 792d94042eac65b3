"""The field laid out for the grid: singularities split, cancelled and spread for a given quad size,
and the sizing field that varies that size over the surface."""

from .simplify import simplify_for_grid, split_high_index, spread_clusters
from .sizing import sizing_density

__all__ = ["simplify_for_grid", "sizing_density", "split_high_index", "spread_clusters"]
