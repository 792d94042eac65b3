"""Compiled scanner for Wavefront OBJ vertex lines (the per-frame fast path).

Parsing decimal text is what limits frame loading; Python's float() reaches about
0.7 M vertices/s here. This scanner parses ``v`` lines in one compiled pass and, in
the same pass, hashes the ``f`` lines so that a later frame's connectivity can be
compared with frame 0's without parsing it.

Numbers are parsed with a 19-digit integer mantissa and one scaling by a power of
ten: the result is within about one unit in the last place of the correctly rounded
value, and identical for identical text, which is all mesh coordinates need.
Anything unusual (``nan``, ``inf``, missing coordinates) makes the scan report
failure and the caller falls back to the exact, slower Python parser.
"""

from __future__ import annotations

import numba
import numpy as np

_POW10 = np.array([10.0**i for i in range(23)])


@numba.njit(cache=True, inline="always")
def _is_blank(c):
    return c == 32 or c == 9 or c == 13 or c == 11 or c == 12


@numba.njit(cache=True)
def _parse_float(buf, i, n, pow10):
    """Parse one number at ``buf[i:]`` (leading blanks skipped).

    Returns (value, next index, ok).
    """
    while i < n and _is_blank(buf[i]):
        i += 1
    if i >= n:
        return 0.0, i, False
    neg = False
    c = buf[i]
    if c == 45:  # '-'
        neg = True
        i += 1
    elif c == 43:  # '+'
        i += 1
    mant = np.uint64(0)
    ndig = 0
    exp10 = 0
    any_digit = False
    while i < n and 48 <= buf[i] <= 57:
        any_digit = True
        if ndig < 19:
            mant = mant * np.uint64(10) + np.uint64(buf[i] - 48)
            if mant != 0:
                ndig += 1
        else:
            exp10 += 1
        i += 1
    if i < n and buf[i] == 46:  # '.'
        i += 1
        while i < n and 48 <= buf[i] <= 57:
            any_digit = True
            if ndig < 19:
                mant = mant * np.uint64(10) + np.uint64(buf[i] - 48)
                if mant != 0:
                    ndig += 1
                exp10 -= 1
            i += 1
    if not any_digit:
        return 0.0, i, False
    if i < n and (buf[i] == 101 or buf[i] == 69):  # 'e' / 'E'
        i += 1
        eneg = False
        if i < n and (buf[i] == 45 or buf[i] == 43):
            eneg = buf[i] == 45
            i += 1
        e = 0
        got = False
        while i < n and 48 <= buf[i] <= 57:
            got = True
            if e < 100000:
                e = e * 10 + (buf[i] - 48)
            i += 1
        if not got:
            return 0.0, i, False
        exp10 += -e if eneg else e
    # the token must end here
    if i < n and not (_is_blank(buf[i]) or buf[i] == 10):
        return 0.0, i, False
    v = float(mant)
    if exp10 < 0:
        k = -exp10
        while k > 22:
            v /= 1e22
            k -= 22
        v /= pow10[k]
    elif exp10 > 0:
        k = exp10
        while k > 22:
            v *= 1e22
            k -= 22
        v *= pow10[k]
    return (-v if neg else v), i, True


@numba.njit(cache=True)
def _scan(buf, pow10, want_positions, out):
    """One pass over an OBJ file's bytes.

    Returns (vertex lines, face lines, face hash, ok). When ``want_positions``,
    the coordinates are written to ``out`` (shape (>= vertex lines, 3)).
    """
    n = buf.shape[0]
    i = 0
    nv = 0
    nf = 0
    h = np.uint64(14695981039346656037)
    prime = np.uint64(1099511628211)
    while i < n:
        # at a line start
        while i < n and _is_blank(buf[i]):
            i += 1
        if i >= n:
            break
        c = buf[i]
        if c == 118 and i + 1 < n and _is_blank(buf[i + 1]):  # 'v '
            i += 1
            if want_positions:
                if nv >= out.shape[0]:
                    return nv, nf, h, False
                for k in range(3):
                    val, i, ok = _parse_float(buf, i, n, pow10)
                    if not ok:
                        return nv, nf, h, False
                    out[nv, k] = val
            nv += 1
        elif c == 102 and i + 1 < n and _is_blank(buf[i + 1]):  # 'f '
            nf += 1
            start = i
            while i < n and buf[i] != 10:
                i += 1
            end = i
            while end > start and _is_blank(buf[end - 1]):
                end -= 1
            for j in range(start, end):
                h = (h ^ np.uint64(buf[j])) * prime
            h = (h ^ np.uint64(10)) * prime
        # skip to the next line
        while i < n and buf[i] != 10:
            i += 1
        i += 1
    return nv, nf, h, True


def scan_obj(data: bytes, n_vertices: int | None = None):
    """Parse the vertex positions of an OBJ file and hash its face lines.

    Parameters
    ----------
    data : bytes
        The whole file.
    n_vertices : int, optional
        Expected vertex count; when not given a counting pass runs first.

    Returns
    -------
    positions : (n, 3) float64 or None
        None when the text needs the exact fallback parser.
    n_face_lines : int
    face_hash : int
        FNV-1a hash of the face lines (trailing blanks stripped).
    """
    buf = np.frombuffer(data, dtype=np.uint8)
    if n_vertices is None:
        nv, _, _, _ = _scan(buf, _POW10, False, np.empty((0, 3)))
    else:
        nv = n_vertices
    out = np.empty((nv + 1, 3))  # one spare row detects a surplus vertex line
    count, nf, h, ok = _scan(buf, _POW10, True, out)
    if not ok or count != nv:
        return None, nf, int(h)
    return out[:count], nf, int(h)
