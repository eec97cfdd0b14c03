"""Self-collision along a trajectory: coarse checks with a travel bound, then refinement.

The check answers one question exactly at every output sample: is any
candidate pair of bodies (see :mod:`mscript.validate.geometry`) closer than
``margin`` metres? It does so without computing every pair at every sample:

1. **Pruning by motion.** A pair whose kinematic path (the joints between its
   two bodies) holds still over the whole trajectory cannot change its
   distance; it is tested once, on the meshes, at the first sample.
2. **Coarse checks** every ``rate / check_rate`` samples (25 Hz by default).
   First a bounding sphere per shape gives, from one forward kinematics, a
   lower bound of every moving pair's distance (``|c_a - c_b| - r_a - r_b``);
   where that bound does not already prove step 3's test, the distance
   between the two convex hulls is computed (a lower bound of the mesh
   distance, about 2 us a pair with GJK).
3. **A travel bound** says which intervals between two checks are safe. Over
   an interval, a point of either body moves relative to the other by at
   most ``M = sum_j lever[j] * TV_j`` (``TV_j``: total variation of joint j
   over the interval's samples; ``lever[j]``: the farthest point joint j
   carries, a bound valid in every posture). With hull distances ``d0`` and
   ``d1`` at the interval's ends, every sample inside is at least
   ``(d0 + d1 - M) / 2`` apart: the interval is safe when that exceeds
   ``margin``.
4. **Refinement.** For the pairs of an unsafe interval, every output sample
   of it is checked: hull distance first, and where that is within
   ``margin``, the exact mesh test (coal's BVH collision, with the margin as
   its security margin).

Pairs whose hulls already overlap at standing (their meshes do not) skip
step 2's hulls and use mesh distances directly.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from mscript.validate.geometry import CollisionModel

__all__ = ["CollisionHit", "CollisionCheck", "check_collisions"]


@dataclass(frozen=True)
class CollisionHit:
    """One run of consecutive output samples where two bodies are too close.

    Attributes:
        bodies: the two link names.
        index: sample index of the closest approach in the run.
        first, last: sample indices of the run (inclusive).
        distance: metres at the closest approach; negative is penetration
            depth (coal's contact estimate), 0 touching.
    """

    bodies: tuple[str, str]
    index: int
    first: int
    last: int
    distance: float


@dataclass(frozen=True)
class CollisionCheck:
    """What the self-collision check found and what it cost.

    Attributes:
        hits: the runs of samples closer than ``margin``, in time order.
        min_distance: metres, the smallest distance computed (hull distance,
            a lower bound of the true one, except where the meshes were
            tested); ``inf`` when no pair was checked.
        min_bodies: the pair at ``min_distance`` (or None).
        min_index: sample index of ``min_distance`` (or None).
        margin: metres, the clearance asked for.
        check_rate: Hz, the coarse check rate actually used.
        n_candidates: candidate pairs of the robot.
        n_moving: pairs whose kinematic path moves (checked along the motion).
        n_checks: coarse check samples.
        n_refined_samples: output samples checked during refinement.
        n_hull_queries, n_mesh_queries: pair queries made on hulls / meshes.
        max_travel: metres, the largest travel bound ``M`` of any interval
            and pair.
        seconds: wall time of the check.
    """

    hits: tuple[CollisionHit, ...]
    min_distance: float
    min_bodies: tuple[str, str] | None
    min_index: int | None
    margin: float
    check_rate: float
    n_candidates: int
    n_moving: int
    n_checks: int
    n_refined_samples: int
    n_hull_queries: int
    n_mesh_queries: int
    max_travel: float
    seconds: float


class _Checker:
    """Mutable scratch state for one check (placements, data); not exported."""

    def __init__(self, cm: CollisionModel, model: pin.Model, margin: float) -> None:
        self.cm, self.model, self.margin = cm, model, margin
        self.data = model.createData()
        self.hd = pin.GeometryData(cm.hull)
        self._md = None  # the exact meshes are loaded only if a refinement needs them
        self.n_hull = 0
        self.n_mesh = 0

    @property
    def md(self) -> pin.GeometryData:
        if self._md is None:
            md = pin.GeometryData(self.cm.mesh)
            for req in md.collisionRequests:
                req.security_margin = self.margin
                req.enable_contact = True
                req.num_max_contacts = 1
            self._md = md
        return self._md

    def place(self, q: np.ndarray, mesh: bool) -> None:
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateGeometryPlacements(self.model, self.data, self.cm.hull, self.hd)
        if mesh:
            pin.updateGeometryPlacements(self.model, self.data, self.cm.mesh, self.md)

    def hull_distance(self, k: int) -> float:
        self.n_hull += 1
        return float(pin.computeDistance(self.cm.hull, self.hd, int(k)).min_distance)

    def mesh_distance(self, k: int) -> float:
        self.n_mesh += 1
        return float(pin.computeDistance(self.cm.mesh, self.md, int(k)).min_distance)

    def mesh_collision(self, k: int) -> float | None:
        """Signed distance if the pair is within ``margin`` (meshes), else None."""
        self.n_mesh += 1
        k = int(k)
        if not pin.computeCollision(self.cm.mesh, self.md, k):
            return None
        res = self.md.collisionResults[k]
        if res.numContacts():
            # coal reports a signed distance here: negative when penetrating.
            return min(float(res.getContact(0).penetration_depth), self.margin)
        return min(0.0, self.margin)


def check_collisions(cm: CollisionModel, model: pin.Model, q: np.ndarray, rate: float, *,
                     margin: float = 0.0, check_rate: float = 25.0, spheres: bool = True) -> CollisionCheck:
    """Check a sampled motion for self-collision.

    Args:
        cm: the robot's collision model.
        model: the robot's Pinocchio model (``cm`` was built from it).
        q: ``(n_samples, model.nq)`` configurations, rad, at ``rate``.
        rate: Hz, the output rate of ``q``.
        margin: metres; two bodies closer than this count as colliding.
        check_rate: Hz of the coarse checks (at most ``rate``).
        spheres: screen pairs with bounding spheres before the hulls (same
            result, faster; off only to measure the difference).
    """
    t0 = _time.perf_counter()
    q = np.asarray(q, dtype=float)
    n = len(q)
    ck = _Checker(cm, model, margin)
    n_pairs = cm.n_pairs
    hits: list[tuple[int, int, float]] = []  # (pair, sample, distance)
    best = [np.inf, None, None]  # distance, pair, sample

    def seen(d: float, k: int, s: int) -> None:
        if d < best[0]:
            best[0], best[1], best[2] = d, k, s

    if n == 0 or n_pairs == 0:
        return _result(cm, hits, best, margin, check_rate, 0, 0, 0, ck, 0.0, t0)

    moving_joints = np.ptp(q, axis=0) > 1e-12
    moving = cm.pair_joints[:, moving_joints].any(axis=1)
    # Still pairs: one exact test at the first sample holds for all samples.
    ck.place(q[0], mesh=True)
    still_clear = []
    for k in np.where(~moving)[0]:
        k = int(k)
        d = ck.mesh_distance(k) if cm.hull_overlaps_at_standing[k] else ck.hull_distance(k)
        if d <= margin:
            hit = ck.mesh_collision(k)
            if hit is not None:
                hits.extend((k, s, hit) for s in range(n))
                seen(hit, k, 0)
                continue
            d = ck.mesh_distance(k)
        still_clear.append((d, k))
    if still_clear:
        d, k = min(still_clear)
        seen(d, k, 0)

    act = np.where(moving)[0]
    step = max(1, int(round(rate / max(check_rate, 1e-9))))
    idx = np.arange(0, n, step)
    if idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    if act.size == 0:
        return _result(cm, hits, best, margin, rate / step, int(moving.sum()), len(idx), 0, ck, 0.0, t0)

    direct = cm.hull_overlaps_at_standing[act]
    ga, gb = cm.pairs[act, 0], cm.pairs[act, 1]
    rsum = cm.sphere_radii[ga] + cm.sphere_radii[gb]
    # the hull model has the mesh model's geometry objects, in the same order
    gjoint = np.array([g.parentJoint for g in cm.hull.geometryObjects], dtype=int)

    # Step 3's travel bound per interval and pair, metres (n_intervals, n_active).
    cum = np.vstack([np.zeros((1, q.shape[1])), np.cumsum(np.abs(np.diff(q, axis=0)), axis=0)])
    tv = cum[idx[1:]] - cum[idx[:-1]]                                    # (n_intervals, nq)
    M = (tv * cm.lever[None, :]) @ cm.pair_joints[act].T.astype(float)

    def unsafe_of(D: np.ndarray) -> np.ndarray:
        bad = (D[:-1] + D[1:] - M) <= 2 * margin
        bad |= D[:-1] <= margin
        bad |= D[1:] <= margin
        return bad

    # Step 2a: bounding spheres give a lower bound of every pair's distance
    # at every check, from one forward kinematics per check.
    if spheres:
        D = np.empty((len(idx), len(act)))
        for c, s in enumerate(idx):
            pin.forwardKinematics(model, ck.data, q[s])
            oMi = ck.data.oMi
            R = np.array([oMi[int(j)].rotation for j in range(model.njoints)])
            t = np.array([oMi[int(j)].translation for j in range(model.njoints)])
            centres = np.einsum("gij,gj->gi", R[gjoint], cm.sphere_centres) + t[gjoint]
            D[c] = np.linalg.norm(centres[ga] - centres[gb], axis=1) - rsum
        exact = np.zeros(D.shape, dtype=bool)
        bad = unsafe_of(D)
        need = np.zeros(D.shape, dtype=bool)
        need[:-1] |= bad
        need[1:] |= bad
    else:
        D = np.full((len(idx), len(act)), -np.inf)
        exact = np.zeros(D.shape, dtype=bool)
        need = np.ones(D.shape, dtype=bool)

    # Step 2b: exact hull (or mesh) distances where the spheres do not settle it.
    def fill(mask: np.ndarray) -> None:
        for c in np.where(mask.any(axis=1))[0]:
            ck.place(q[idx[c]], mesh=bool(direct[mask[c]].any()))
            for a in np.where(mask[c])[0]:
                k = int(act[a])
                D[c, a] = ck.mesh_distance(k) if direct[a] else ck.hull_distance(k)
            exact[c, mask[c]] = True

    fill(need & ~exact)
    # The smallest distance must be exact: settle any bound below it.
    floor = D[exact].min() if exact.any() else np.inf
    fill((D < floor) & ~exact)
    unsafe = unsafe_of(D)
    coarse_ok = exact.copy()  # exact coarse values not superseded by refinement

    # Step 4: refine unsafe intervals at every output sample.
    todo: dict[int, set[int]] = {}
    for c, a in zip(*np.nonzero(unsafe)):
        for s in range(idx[c], idx[c + 1] + 1):
            todo.setdefault(int(s), set()).add(int(a))
        coarse_ok[c, a] = coarse_ok[c + 1, a] = False
    for s in sorted(todo):
        ck.place(q[s], mesh=True)
        for a in sorted(todo[s]):
            k = int(act[a])
            d = ck.mesh_distance(k) if direct[a] else ck.hull_distance(k)
            if d <= margin:
                hit = ck.mesh_collision(k)
                if hit is not None:
                    hits.append((k, s, hit))
                    d = hit
                elif hits:
                    continue  # clear (> margin): cannot be the minimum once a hit exists
                elif not direct[a]:
                    d = ck.mesh_distance(k)
            seen(d, k, s)
    # Coarse values that refinement did not revisit.
    if coarse_ok.any():
        Dm = np.where(coarse_ok, D, np.inf)
        c, a = np.unravel_index(int(np.argmin(Dm)), Dm.shape)
        seen(float(Dm[c, a]), int(act[a]), int(idx[c]))
    return _result(cm, hits, best, margin, rate / step, int(moving.sum()), len(idx), len(todo), ck,
                   float(M.max()) if M.size else 0.0, t0)


def _result(cm, hits, best, margin, check_rate, n_moving, n_checks, n_refined, ck, max_travel, t0):
    by_bodies: dict[tuple[str, str], dict[int, float]] = {}
    for k, s, d in hits:
        names = tuple(sorted(cm.pair_names(k)))
        cur = by_bodies.setdefault(names, {})
        cur[s] = min(cur.get(s, np.inf), d)
    out: list[CollisionHit] = []
    for names, samples in by_bodies.items():
        ss = sorted(samples)
        start = 0
        for i in range(1, len(ss) + 1):
            if i == len(ss) or ss[i] != ss[i - 1] + 1:
                run = ss[start:i]
                worst = min(run, key=lambda s: (samples[s], s))
                out.append(CollisionHit(names, worst, run[0], run[-1], float(samples[worst])))
                start = i
    out.sort(key=lambda h: (h.first, h.bodies))
    d, k, s = best
    return CollisionCheck(
        hits=tuple(out), min_distance=float(d),
        min_bodies=tuple(cm.pair_names(k)) if k is not None else None,
        min_index=s, margin=margin, check_rate=float(check_rate), n_candidates=cm.n_pairs,
        n_moving=n_moving, n_checks=n_checks, n_refined_samples=n_refined,
        n_hull_queries=ck.n_hull, n_mesh_queries=ck.n_mesh, max_travel=max_travel,
        seconds=_time.perf_counter() - t0,
    )
