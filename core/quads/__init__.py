"""The quad mesh: extracted from the map, holes closed, optimised over the animation."""

from .animation import carry_sequence, embed_points
from .check import check_quad_mesh
from .extraction import QuadMesh, quad_mesh_report
from .fill import WIDE_TUBE_RADIUS_QUAD_EDGES, map_and_quads, quad_mesh_from_map
from .optimize import optimize_quad_mesh

__all__ = [
    "WIDE_TUBE_RADIUS_QUAD_EDGES",
    "QuadMesh",
    "carry_sequence",
    "check_quad_mesh",
    "embed_points",
    "map_and_quads",
    "optimize_quad_mesh",
    "quad_mesh_from_map",
    "quad_mesh_report",
]
