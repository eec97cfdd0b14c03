r"""Magnitude scaling (paper section 4.3, eqs. 10-11): a motion made bigger or smaller in its plane.

Per arm:

1. **Motion plane** (eq. 10, :math:`\omega_1 x + \omega_2 y + \omega_3 z +
   \omega_4 = 0`) fitted to the wrist positions by minimising the *sum* of
   the point-plane distances (eq. 11, an L1 fit, robust to the few frames
   where the hand leaves the plane, e.g. when it is raised and lowered), see
   :func:`fit_plane`.
2. Every wrist position is split into its projection onto the plane and its
   signed offset ``h`` from it.
3. The **centroid** of the projected shape is the arc-length-weighted centre
   of the projected wrist path (the centroid of the curve as a wire), so it
   does not depend on how long the hand dwells anywhere; it falls back to the
   plain mean when the hand does not move.
4. Distances from the centroid are multiplied by ``factor``, in the plane.
5. **Back projection**: each scaled point gets its own offset ``h`` back, so
   the part of the motion across the plane is kept and the plane's normal
   is unchanged.
6. **Reach**: a scaled wrist farther from the shoulder than ``reach`` (0.98)
   of the arm length (of the shorter of the nominal length 1 and that
   frame's own upper + lower arm) is pulled back along its direction to that
   distance (never nearer than it was before scaling), and reported. A wrist
   nearer to the shoulder than ``|upper - forearm|`` (a scale < 1 towards a
   centroid near the shoulder) is pushed out to it, and reported.
7. **Elbow.** The paper sets the wrist direction to the direction of the new
   wrist position relative to the elbow *when the wrist is at the centroid*:
   the forearm pivots about that elbow (``elbow="paper"``:
   :math:`e' = w' - f\,\widehat{(w' - e_c)}`, ``f`` the frame's forearm
   length, ``e_c`` the elbow of the frame whose wrist is nearest the
   centroid). That moves the elbow even at ``factor`` 1, so the default
   (``elbow="swivel"``) keeps both segment lengths of the frame and the
   elbow's swivel about the shoulder-wrist line: the elbow's offset from
   that line is carried by the smallest rotation taking the old wrist
   direction to the new one, then placed on the circle of points at upper-arm
   length from the shoulder and forearm length from the wrist. The elbow
   stays on the side the demonstrator's was, ``factor`` 1 is the identity,
   and ``factor`` k then 1/k returns the original (wherever nothing was
   clamped). Where the arm is straight (no swivel defined) the side comes
   from the elbow at the centroid frame, as in the paper.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from mscript.errors import MscriptError, Span
from mscript.edit._common import ARM_LIMBS, Edited, check_limbs, describe_runs, frame_runs, warning, with_arms
from mscript.retarget.normalize import LimbTargets

__all__ = ["MotionPlane", "fit_plane", "shape_centroid", "scale"]


@dataclass(frozen=True)
class MotionPlane:
    """A plane ``normal . x + offset = 0`` (paper eq. 10 with ``|normal| = 1``).

    Attributes:
        normal: ``(3,)`` unit normal (body frame), oriented away from the
            shoulder (``normal . centre >= 0``) so the sign is stable.
        offset: ``omega_4``, same unit as the points (arm lengths).
        cost: the fitted sum of point-plane distances (eq. 11).
        iterations: reweighting steps taken (all starts).
    """

    normal: np.ndarray
    offset: float
    cost: float
    iterations: int

    def distances(self, points: np.ndarray) -> np.ndarray:
        """``(n,)`` signed distances of ``(n, 3)`` points from the plane."""
        return points @ self.normal + self.offset

    def project(self, points: np.ndarray) -> np.ndarray:
        """``(n, 3)`` orthogonal projections of ``(n, 3)`` points onto the plane."""
        return points - np.outer(self.distances(points), self.normal)


def _plane_cost(points: np.ndarray, normal: np.ndarray) -> tuple[float, float]:
    """(sum of distances, best offset) for a unit ``normal``: the L1-optimal offset is ``-median(p . n)``."""
    s = points @ normal
    offset = -float(np.median(s))
    return float(np.abs(s + offset).sum()), offset


def _smallest_axis(points: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted least-squares plane: (unit normal, weighted centre)."""
    w = weights / weights.sum()
    centre = w @ points
    X = points - centre
    C = (X * w[:, None]).T @ X
    _, vecs = np.linalg.eigh(C)
    return vecs[:, 0], centre


def _vertex_polish(P: np.ndarray, best: tuple[float, np.ndarray, float], near: int = 8,
                   rounds: int = 20) -> tuple[float, np.ndarray, float]:
    """Move an IRLS plane onto the exact L1 optimum nearby.

    An L1-optimal plane passes through (at least) three of the points, where
    IRLS only creeps towards it. Planes through every triple of the ``near``
    points closest to the current plane are tried (all at once, as arrays);
    the best one is kept if it lowers the cost, and the search repeats around it.
    """
    from itertools import combinations

    m = min(near, len(P))
    if m < 3:
        return best
    triples = np.array(list(combinations(range(m), 3)))
    for _ in range(rounds):
        cost, normal, offset = best
        idx = np.argsort(np.abs(P @ normal + offset))[:m]
        A, B, C = (P[idx[triples[:, i]]] for i in range(3))
        N = np.cross(B - A, C - A)
        norm = np.linalg.norm(N, axis=1)
        ok = norm > 1e-12 * max(1.0, float(np.abs(P).max())) ** 2
        if not ok.any():
            return best
        N = N[ok] / norm[ok, None]
        d = -np.sum(N * A[ok], axis=1)
        costs = np.abs(P @ N.T + d).sum(axis=0)
        k = int(np.argmin(costs))
        if not costs[k] < cost * (1 - 1e-14):
            return best
        best = (float(costs[k]), N[k], float(d[k]))
    return best


def fit_plane(points: np.ndarray, *, iterations: int = 200, tol: float = 1e-13) -> MotionPlane:
    r"""The plane minimising the sum of distances to ``(n, 3)`` points (paper eq. 11).

    Method: iteratively reweighted least squares, a majorise-minimise scheme
    for the L1 objective. Start from the least-squares (PCA) plane: normal =
    eigenvector of the smallest eigenvalue of the covariance. Then repeat:
    weights :math:`1/\max(|d_i|, \epsilon)` from the current distances,
    weighted centre and weighted covariance, its smallest eigenvector as the
    new normal. Each step minimises the quadratic majoriser
    :math:`\sum d_i^2 / (2|d_i^{(k)}|)` of :math:`\sum |d_i|` exactly, so the
    (epsilon-smoothed) cost never increases; for each normal the offset is
    then set to the L1-optimal ``-median(p . n)``. The best plane seen is
    kept (so the result is never worse than the PCA plane), and iteration
    stops when the relative cost change falls below ``tol``. The L1 cost is
    not convex in the normal (outliers can make the PCA normal lie *in* the
    true plane, and IRLS would stay in that basin), so the same refinement is
    also started from the other two principal axes and the four diagonals of
    the principal frame, and the best of the seven results is kept. Last, a
    vertex polish: an L1-optimal plane passes through three of the points, so
    planes through triples of the points nearest the result are tried and
    the best taken while it lowers the cost; this lands on the exact vertex
    optimum (IRLS alone only approaches it), which also makes refits of a
    scaled motion find the same plane to rounding error. ``epsilon`` is
    ``1e-9`` of the point cloud's size (it only keeps weights finite for
    points lying on the plane).

    Fewer than three distinct points, or collinear ones, have no unique plane:
    the PCA answer (any plane through the line) is returned, which is all
    :func:`scale` needs (in-plane scaling about a point on the line is the
    same for every such plane).

    >>> rng = np.random.default_rng(0)
    >>> p = np.c_[rng.normal(size=(200, 2)), np.zeros(200)]
    >>> p[:10, 2] = 5.0                                     # ten outliers off the z = 0 plane
    >>> plane = fit_plane(p)
    >>> np.abs(plane.normal).round(6).tolist(), round(plane.offset, 9) == 0
    ([0.0, 0.0, 1.0], True)
    """
    P = np.asarray(points, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) == 0:
        raise MscriptError(f"a motion plane needs (n, 3) points, got shape {P.shape}")
    size = float(np.linalg.norm(P - P.mean(axis=0), axis=1).max())
    X = P - P.mean(axis=0)
    _, axes = np.linalg.eigh(X.T @ X)
    normal = axes[:, 0]
    cost, offset = _plane_cost(P, normal)
    best = (cost, normal, offset)
    done = 0
    if size > 1e-12 and len(P) >= 3:
        eps = 1e-9 * size
        # The objective is not convex in the normal: refine from the PCA normal and from the
        # other principal axes and their diagonals, keep the best (deterministic, 7 starts).
        signs = np.array([[1, 1, 1], [1, 1, -1], [1, -1, 1], [1, -1, -1]]) / np.sqrt(3.0)
        starts = np.vstack([axes.T, signs @ axes.T])
        for start in starts:
            normal = start
            cost, offset = _plane_cost(P, normal)
            if cost < best[0]:
                best = (cost, normal, offset)
            current = cost
            for it in range(1, iterations + 1):
                done += 1
                r = np.abs(P @ normal + offset)
                normal, _ = _smallest_axis(P, 1.0 / np.maximum(r, eps))
                cost, offset = _plane_cost(P, normal)
                if cost < best[0]:
                    best = (cost, normal, offset)
                if current - cost <= tol * max(current, 1e-300):
                    break
                current = cost
        best = _vertex_polish(P, best)
    cost, normal, offset = best
    centre = P.mean(axis=0)
    s = float(normal @ centre)
    if abs(s) < 1e-9:
        s = float(normal[np.argmax(np.abs(normal))])
    if s < 0:
        normal, offset = -normal, -offset
    normal = normal.copy()
    normal.setflags(write=False)
    return MotionPlane(normal=normal, offset=float(offset), cost=float(cost), iterations=done)


def shape_centroid(points: np.ndarray) -> np.ndarray:
    """``(3,)`` arc-length-weighted centroid of the polyline through ``(n, 3)`` points.

    Each segment counts with its length at its midpoint; a path that does not
    move (total length ~0) gives the mean.
    """
    P = np.asarray(points, dtype=float)
    if len(P) < 2:
        return P.mean(axis=0)
    seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
    total = seg.sum()
    if total <= 1e-12 * max(1.0, float(np.abs(P).max())):
        return P.mean(axis=0)
    mid = 0.5 * (P[1:] + P[:-1])
    return (seg / total) @ mid


def _unit(v: np.ndarray, eps: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, eps), n[..., 0]


def _carry(v: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(n, 3)`` vectors ``v`` turned by the smallest rotation taking unit ``a`` to unit ``b`` (rows).

    Rodrigues with the unnormalised axis ``s = a x b``: ``Q v = c v + s x v +
    (s . v) s / (1 + c)``, ``c = a . b``. For ``c`` near -1 (opposite
    directions) ``v`` is kept: any half turn is as small, and for ``v``
    perpendicular to ``a`` the one about ``v`` leaves it unchanged.
    """
    c = np.sum(a * b, axis=1)
    s = np.cross(a, b)
    safe = 1.0 + c > 1e-9
    k = np.where(safe, 1.0 / np.where(safe, 1.0 + c, 1.0), 0.0)
    out = c[:, None] * v + np.cross(s, v) + (np.sum(s * v, axis=1) * k)[:, None] * s
    return np.where(safe[:, None], out, v)


def _elbows_swivel(wrist: np.ndarray, elbow: np.ndarray, new_wrist: np.ndarray,
                   fallback: np.ndarray) -> np.ndarray:
    """Elbows for ``new_wrist`` keeping each frame's segment lengths and swivel (module docstring, 7)."""
    a, d = _unit(wrist)
    b, d2 = _unit(new_wrist)
    b = np.where(d2[:, None] > 1e-12, b, a)
    upper = np.linalg.norm(elbow, axis=1)
    fore = np.linalg.norm(wrist - elbow, axis=1)
    perp = elbow - np.sum(elbow * a, axis=1)[:, None] * a
    # a straight (or degenerate) arm has no swivel: take the side of the elbow at the centroid
    weak = np.linalg.norm(perp, axis=1) < 1e-9
    if weak.any():
        fb = fallback - np.sum(fallback * a, axis=1)[:, None] * a
        perp = np.where(weak[:, None], fb, perp)
    p, _ = _unit(_carry(perp, a, b))
    p = p - np.sum(p * b, axis=1)[:, None] * b          # re-orthogonalise against rounding
    p, _ = _unit(p)
    safe_d = np.maximum(d2, 1e-12)
    along = (upper ** 2 - fore ** 2 + d2 ** 2) / (2.0 * safe_d)
    along = np.clip(along, -upper, upper)
    radius = np.sqrt(np.maximum(upper ** 2 - along ** 2, 0.0))
    return along[:, None] * b + radius[:, None] * p


def scale(targets: LimbTargets, factor: float, limbs: Sequence[str] = ARM_LIMBS, *,
          reach: float = 0.98, elbow: str = "swivel", quiet_below: float = 0.005,
          span: Span | None = None) -> Edited:
    """Magnitude scaling (paper eqs. 10-11) of each named arm; see the module docstring.

    Args:
        targets: the normalized demonstration (not modified).
        factor: > 0; distances from the centroid in the motion plane are
            multiplied by it (``scale 150%`` is 1.5).
        limbs: arms to scale. ``head`` and ``torso`` may be named (so a
            ``using upper body`` action can pass its limbs through) and are
            left unchanged: magnitude scaling is defined on wrist paths.
        reach: fraction of the arm length a scaled wrist may reach (see step 6).
        elbow: ``"swivel"`` (default) or ``"paper"`` (see step 7).
        quiet_below: corrections smaller than this fraction of the arm
            length (0.5 %, under 2 mm on a G1) are made without a warning;
            0 reports every clamp.
        span: where the transform is written; every warning carries it.

    Returns:
        :class:`~mscript.edit.Edited` ``(targets, warnings)``: one warning per
        arm whose wrist had to be pulled back into reach (or pushed away from
        the shoulder), with the times and the largest correction.

    >>> from mscript.edit._doc import example_targets
    >>> t = example_targets()
    >>> s, warnings = scale(t, 2.0)                  # nothing moves: the wrists stand still
    >>> bool(np.allclose(s.arms["left"].wrist, t.arms["left"].wrist)), warnings
    (True, ())
    """
    factor = float(factor)
    if not (np.isfinite(factor) and factor > 0):
        raise MscriptError(f"scale needs a positive factor, got {factor:g}", span,
                           hint="use mirror or rotate 180deg to turn a motion round")
    if not (0 < reach <= 1):
        raise MscriptError(f"reach must be in (0, 1], got {reach}", span)
    if elbow not in ("swivel", "paper"):
        raise MscriptError(f"unknown elbow rule '{elbow}' (expected 'swivel' or 'paper')", span)
    limbs = check_limbs(limbs, span=span)
    times = np.asarray(targets.times, dtype=float)
    arms = {}
    warnings = []
    for limb in limbs:
        if not limb.endswith("_arm"):
            continue
        side = limb[: -len("_arm")]
        arm = targets.arms[side]
        W, E = np.asarray(arm.wrist, dtype=float), np.asarray(arm.elbow, dtype=float)
        if len(W) == 0:
            continue
        plane = fit_plane(W)
        h = plane.distances(W)
        proj = W - np.outer(h, plane.normal)
        c = shape_centroid(proj)
        new = c + factor * (proj - c) + np.outer(h, plane.normal)

        # reach (step 6)
        dist_old = np.linalg.norm(W, axis=1)
        dist_new = np.linalg.norm(new, axis=1)
        upper = np.linalg.norm(E, axis=1)
        fore = np.linalg.norm(W - E, axis=1)
        far = np.maximum(dist_old, reach * np.minimum(1.0, upper + fore))
        near = np.minimum(dist_old, np.abs(upper - fore))
        # a rounding-level excess (factor 1 on a wrist already beyond reach) is not a clamp
        too_far = dist_new > far + 1e-12
        too_near = dist_new < near - 1e-12
        moved = too_far | too_near
        if moved.any():
            target_dist = np.where(too_far, far, np.where(too_near, near, dist_new))
            u, _ = _unit(new)
            new = np.where(moved[:, None], u * target_dist[:, None], new)
            for kind, mask, excess in (
                    ("out of reach", too_far, dist_new - far),
                    ("too close to the shoulder", too_near, near - dist_new)):
                runs = frame_runs(mask)
                if not runs:
                    continue
                worst = int(np.argmax(np.where(mask, excess, -np.inf)))
                if excess[worst] < quiet_below:
                    continue
                where = ("pulled back to " f"{reach:.0%} of the arm length" if kind == "out of reach"
                         else "pushed out to where the elbow is fully bent")
                warnings.append(warning(
                    f"scale {factor:g}: the {side} wrist would be {kind} {describe_runs(times, runs)}, "
                    f"by up to {excess[worst]:.0%} of the arm length (at {times[worst]:.2f} s); {where}",
                    span, hint="use a smaller scale" if kind == "out of reach" else "use a larger scale"))

        # elbow (step 7)
        at_centroid = int(np.argmin(np.linalg.norm(proj - c, axis=1)))
        if elbow == "paper":
            fwd, _ = _unit(new - E[at_centroid])
            new_elbow = new - fore[:, None] * fwd
        else:
            new_elbow = _elbows_swivel(W, E, new, np.broadcast_to(E[at_centroid], E.shape))
        arms[side] = (new, new_elbow)
    return Edited(with_arms(targets, arms), tuple(warnings))
