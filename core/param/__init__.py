"""The seamless integer-grid map of the reference mesh (MIQ): cut, solve, round, untangle."""

from .parametrization import ParamReport, ParamResult, check_integer_grid, parametrize
from .untangle import fold_region

__all__ = [
    "ParamReport",
    "ParamResult",
    "check_integer_grid",
    "fold_region",
    "parametrize",
]
