"""The seamless integer-grid map of the reference mesh (MIQ): cut, solve, round, untangle."""

from .parametrization import ParamReport, ParamResult, check_integer_grid, parametrize
from .untangle import FOLD_MARGIN, fold_region, folded_triangles

__all__ = [
    "FOLD_MARGIN",
    "ParamReport",
    "ParamResult",
    "check_integer_grid",
    "fold_region",
    "folded_triangles",
    "parametrize",
]
