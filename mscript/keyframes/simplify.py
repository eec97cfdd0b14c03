r"""Curve simplification of one joint-angle trajectory (paper 4.1): Lowe's method, and Douglas-Peucker.

A trajectory is a planar curve: time on one axis, angle on the other. The two
axes must share a unit for distances to mean anything, so time is scaled by
a *reference angular speed*: ``x = t * angular_speed`` (degrees), ``y =
angle`` (degrees). With the default 90 deg/s, one second counts as much as
90 degrees. Deviations are perpendicular distances in that plane: for a
slow part of the motion (slope << 1) they are nearly the angle error, for a
fast swing nearly the timing error times the speed. The result does not
depend on the frame rate.

**Lowe (1987)**, segmentation of curves. A segment is split at its point
of greatest deviation from the chord, recursively, down to segments with no
interior points. The *significance* of a segment's chord is
``length / max deviation`` (the deviation floored at ``floor``, the noise
level, since deviations below the noise do not mean anything). On the way
back up, a chord *replaces* its two subdivisions only when it is more
significant than each of them (than the best significance found in their
subtrees); otherwise the subdivisions stay, and their best significance is
passed up. So a straight line gives its two ends, a corner is kept however
small the segment, and noise on a long line is dropped: halving the segment
halves its length but hardly reduces the noise deviation. ``floor`` is what
bounds the error of smooth curves: a chord whose deviation is under about
``2 floor`` always beats its halves. ``max_deviation`` (optional) is a hard
cap: a chord deviating more is never kept.

**Douglas-Peucker**, for comparison: split at the greatest deviation while
it exceeds a fixed tolerance.

Both return the kept indices, sorted, first and last included.
:func:`lowe_columns` runs Lowe's method on many curves that share ``x`` (the
joints of one clip) at once: the subdivision tree is built level by level,
every segment of every curve of a level in one array operation, so the cost
is a few numpy calls per tree level (no recursion, no Python loop over
segments). :func:`lowe` is its one-curve case.
"""

from __future__ import annotations

import numpy as np

__all__ = ["as_curve", "max_deviation", "lowe", "lowe_columns", "douglas_peucker"]


def as_curve(times: np.ndarray, angles: np.ndarray, angular_speed: float = 90.0) -> tuple[np.ndarray, np.ndarray]:
    """``(x, y)``, both ``(n,)`` degrees: ``x = times (s) * angular_speed (deg/s)``, ``y = angles (rad)`` in degrees."""
    return np.asarray(times, dtype=float) * float(angular_speed), np.degrees(np.asarray(angles, dtype=float))


def max_deviation(x: np.ndarray, y: np.ndarray, i: int, j: int) -> tuple[float, int]:
    """Greatest perpendicular distance of points ``i+1 .. j-1`` from the chord ``i -> j``, and where.

    Returns ``(0.0, i)`` when there are no interior points.
    """
    if j - i < 2:
        return 0.0, i
    dx, dy = x[j] - x[i], y[j] - y[i]
    length = np.hypot(dx, dy)
    px, py = x[i + 1:j] - x[i], y[i + 1:j] - y[i]
    if length > 0:
        d = np.abs(dx * py - dy * px) / length
    else:
        d = np.hypot(px, py)
    k = int(np.argmax(d))
    return float(d[k]), i + 1 + k


def lowe(x: np.ndarray, y: np.ndarray, floor: float = 1.0, max_dev: float | None = None,
         ratio: float = 1.0) -> np.ndarray:
    """Indices kept by Lowe's significance-based simplification of the curve ``(x, y)``.

    Args:
        x, y: ``(n,)`` coordinates in one unit (see :func:`as_curve`).
        floor: the smallest deviation that counts (noise level), same unit; > 0.
        max_dev: if given, no chord deviating more than this is kept.
        ratio: a chord replaces its subdivisions when ``significance(chord) *
            ratio >= best significance below``; 1 is Lowe's rule, larger
            values keep fewer points.

    >>> t = np.linspace(0, 1, 11)
    >>> lowe(t * 90, 10 * t).tolist()                        # a straight line: its two ends
    [0, 10]
    >>> lowe(t * 90, 40 * (1 - abs(2 * t - 1))).tolist()     # a triangle keeps its apex
    [0, 5, 10]
    """
    y = np.asarray(y, dtype=float)
    return lowe_columns(x, y[:, None], floor, max_dev, ratio)[0]


def lowe_columns(x: np.ndarray, y: np.ndarray, floor: float = 1.0, max_dev: float | None = None,
                 ratio: float = 1.0) -> list[np.ndarray]:
    """:func:`lowe` on every column of ``y`` ``(n, c)`` against the shared ``x`` ``(n,)``: a list of ``c``
    index arrays (sorted, ends included). The same result as ``lowe(x, y[:, j])`` for each ``j``.

    The subdivision tree of all columns is built breadth first. A level's
    segments are laid end to end in one flat array of their interior points,
    so the chord deviations of the whole level are one array expression; the
    greatest deviation of each segment is a ``maximum.reduceat``, ties going
    to the first point as in :func:`max_deviation`. The significances are
    then combined bottom-up, level by level, and the kept split points read
    top-down.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if y.ndim != 2 or y.shape[0] != x.shape[0]:
        raise ValueError("lowe_columns needs x (n,) and y (n, c)")
    n, c = y.shape
    if n <= 2:
        return [np.arange(n) for _ in range(c)]
    if not floor > 0:
        raise ValueError("floor must be positive")
    # each level: (col, i, j, k, dev, is_internal); internal nodes' children are the next level's
    # nodes 2p (left, i..k) and 2p+1 (right, k..j), p the internal node's rank in its level
    # a constant column is a straight line: its chord always wins (and it would make a tree n deep)
    col = np.flatnonzero(np.ptp(y, axis=0) > 0)
    lo = np.zeros(len(col), dtype=np.intp)
    hi = np.full(len(col), n - 1, dtype=np.intp)
    flat = np.ascontiguousarray(y.T).ravel()                 # column j's point i at j * n + i
    levels = []
    while len(col):
        internal = hi - lo >= 2
        k = lo.copy()
        dev = np.zeros(len(col))
        ic, ii, ij = col[internal], lo[internal], hi[internal]
        if len(ic):
            m = ij - ii - 1                                   # interior points per segment
            ends = np.cumsum(m)
            starts = ends - m
            seg = np.repeat(np.arange(len(ic)), m)
            pts = np.arange(int(ends[-1])) - (starts - ii - 1)[seg]
            base = ic * n
            xa, ya = x[ii], flat[base + ii]
            dx, dy = x[ij] - xa, flat[base + ij] - ya
            length = np.hypot(dx, dy)
            # |chord x (point - start)|: the distance from the chord times its length
            cross = np.abs(dx[seg] * flat[base[seg] + pts] - dy[seg] * x[pts] - (dx * ya - dy * xa)[seg])
            if np.all(length > 0):
                dmax_num = np.maximum.reduceat(cross, starts)
                d, dmax = cross, dmax_num
                dev[internal] = dmax_num / length
            else:                                             # a zero chord: the distance to its point
                with np.errstate(invalid="ignore", divide="ignore"):
                    d = np.where(length[seg] > 0, cross / length[seg],
                                 np.hypot(x[pts] - xa[seg], flat[base[seg] + pts] - ya[seg]))
                dmax = np.maximum.reduceat(d, starts)
                dev[internal] = dmax
            # the first point reaching the maximum: the largest (size - position) among them
            size = len(d)
            back = np.where(d == dmax[seg], size - np.arange(size), 0)
            k[internal] = pts[size - np.maximum.reduceat(back, starts)]
        levels.append((col, lo, hi, k, dev, internal))
        col = np.repeat(ic, 2)
        nlo = np.empty(2 * len(ic), dtype=np.intp)
        nhi = np.empty(2 * len(ic), dtype=np.intp)
        nlo[0::2], nhi[0::2] = ii, k[internal]
        nlo[1::2], nhi[1::2] = k[internal], ij
        lo, hi = nlo, nhi
    # bottom-up: the significance each node passes up, and whether its chord replaces its subdivisions
    value_below = None
    replaced_levels = []
    for col, lo, hi, k, dev, internal in reversed(levels):
        length = np.hypot(x[hi] - x[lo], flat[col * n + hi] - flat[col * n + lo])
        value = length / floor
        replaced = ~internal
        if internal.any():
            below = np.maximum(value_below[0::2], value_below[1::2])
            sig = length[internal] / np.maximum(dev[internal], floor)
            rep = sig * ratio >= below
            if max_dev is not None:
                rep &= dev[internal] <= max_dev
            value[internal] = np.where(rep, sig, below)
            replaced[internal] = rep
        value_below = value
        replaced_levels.append(replaced)
    replaced_levels.reverse()
    # top-down: a split point is kept when its node is reached and not replaced
    kept = [[0, n - 1] for _ in range(c)]
    active = np.ones(len(levels[0][0]) if levels else 0, dtype=bool)
    for (col, lo, hi, k, dev, internal), replaced in zip(levels, replaced_levels):
        keep = active & ~replaced
        for j, kk in zip(col[keep].tolist(), k[keep].tolist()):
            kept[j].append(kk)
        active = np.repeat(keep[internal], 2)
    return [np.array(sorted(v), dtype=int) for v in kept]


def douglas_peucker(x: np.ndarray, y: np.ndarray, tolerance: float) -> np.ndarray:
    """Indices kept by Douglas-Peucker: split while the greatest deviation exceeds ``tolerance``.

    >>> t = np.linspace(0, 1, 11)
    >>> douglas_peucker(t * 90, 40 * (1 - abs(2 * t - 1)), 1.0).tolist()
    [0, 5, 10]
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    n = len(x)
    if n <= 2:
        return np.arange(n)
    keep = np.zeros(n, dtype=bool)
    keep[[0, n - 1]] = True
    stack = [(0, n - 1)]
    while stack:
        i, j = stack.pop()
        dev, k = max_deviation(x, y, i, j)
        if dev > tolerance:
            keep[k] = True
            stack.append((i, k))
            stack.append((k, j))
    return np.flatnonzero(keep)
