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

Both return the kept indices, sorted, first and last included. The
per-segment greatest deviation is one array operation; only the recursion
over segments is a Python loop (an explicit stack, so long clips cannot hit
the recursion limit).
"""

from __future__ import annotations

import numpy as np

__all__ = ["as_curve", "max_deviation", "lowe", "douglas_peucker"]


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
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    n = len(x)
    if n <= 2:
        return np.arange(n)
    if not floor > 0:
        raise ValueError("floor must be positive")
    # Post-order traversal with an explicit stack. Each node: (i, j); results: (significance, kept interior).
    result: dict[tuple[int, int], tuple[float, list[int]]] = {}
    split: dict[tuple[int, int], tuple[int, float]] = {}
    stack = [(0, n - 1, False)]
    while stack:
        i, j, expanded = stack.pop()
        if j - i < 2:
            result[(i, j)] = (np.hypot(x[j] - x[i], y[j] - y[i]) / floor, [])
            continue
        if not expanded:
            dev, k = max_deviation(x, y, i, j)
            split[(i, j)] = (k, dev)
            stack.append((i, j, True))
            stack.append((k, j, False))
            stack.append((i, k, False))
            continue
        k, dev = split.pop((i, j))
        s1, b1 = result.pop((i, k))
        s2, b2 = result.pop((k, j))
        sig = np.hypot(x[j] - x[i], y[j] - y[i]) / max(dev, floor)
        below = max(s1, s2)
        if sig * ratio >= below and (max_dev is None or dev <= max_dev):
            result[(i, j)] = (sig, [])
        else:
            result[(i, j)] = (below, b1 + [k] + b2)
    return np.array([0] + result[(0, n - 1)][1] + [n - 1], dtype=int)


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
