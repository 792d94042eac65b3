"""What the rounding (:mod:`core.param.rounding`) needs from the map's linear system.

The parametrization's ``_System`` (the unknowns and which of them are integer) and
``_Solver`` (the energy's KKT system) provide these members; rounding is written
against these protocols rather than against those private classes.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
import scipy.sparse as sp


@runtime_checkable
class IntegerSystem(Protocol):
    """The unknowns of an integer-grid map and which of them are integer.

    Attributes
    ----------
    nvar : int
        Number of unknowns.
    integer : (k,) int64
        The integer unknowns.
    t_var : (a,) int64
        The first of the two translation unknowns of each seam arc.
    s_var : (s,) int64
        The first of the two coordinates of each singular vertex.
    sing_pairs : (p, 2) int64
        Indices into ``s_var`` of singular vertices rounded together.
    separated : list of (int, int)
        Indices into ``s_var`` of singular vertices that must not land on one grid point.
    D : (c, nvar) sparse
        The seam constraints D y = 0 (coefficients +-1 and the transitions' rotations).
    """

    nvar: int
    integer: np.ndarray
    t_var: np.ndarray
    s_var: np.ndarray
    sing_pairs: np.ndarray
    separated: list
    D: sp.spmatrix


@runtime_checkable
class ReducedSolver(Protocol):
    """The map's KKT system with some unknowns eliminated."""

    @property
    def sys(self) -> IntegerSystem: ...

    def reduced(
        self, h: float, weights: np.ndarray, fixed_idx: np.ndarray, fixed_val: np.ndarray
    ) -> tuple[np.ndarray, sp.spmatrix, sp.spmatrix, np.ndarray]:
        """``(fi, Hff, Df, rhs)``: the free unknowns (f,), the energy's Hessian (f, f) on
        them, the seam constraints (c, f) on them and the right-hand side (f + c,), for
        grid scale ``h``, per-face ``weights`` (m,) and ``fixed_idx`` fixed at ``fixed_val``."""
        ...
