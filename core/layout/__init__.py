"""The field laid out for the grid: singularities split, cancelled and spread for a given quad size."""

from .simplify import simplify_for_grid, split_high_index, spread_clusters

__all__ = ["simplify_for_grid", "split_high_index", "spread_clusters"]
