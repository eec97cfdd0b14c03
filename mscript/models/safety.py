"""Self-collision clearance for generated key postures and the moves between them.

:class:`Clearance` answers, for one robot, the questions generation asks
(:func:`mscript.models.stochastic.generate_motion`, ``clearance=``):

* :meth:`Clearance.distances` -- a lower bound, metres, of the distance
  between the two bodies of every candidate pair that the model's joints can
  move, in one posture (the validator's collision model,
  :func:`mscript.validate.geometry.collision_model`): a bounding sphere per
  shape first (one forward kinematics), then, for the pairs the spheres do
  not settle (closer than :data:`EXACT_BELOW`), the distance between their
  convex hulls (meshes for the pairs whose hulls overlap at standing);
* :meth:`Clearance.chord_clear` -- is the straight joint-space move from one
  posture to another clear by ``margin``? With distances ``d0``, ``d1`` at
  the ends and the validator's travel bound ``M = sum_j lever_j |dq_j|``
  (no point of either body moves relative to the other by more), the move
  is clear where ``(d0 + d1 - M) / 2 > margin``; elsewhere it is bisected
  (at most :data:`CHORD_DEPTH` levels; at the last level the sample
  postures must be clear);
* :meth:`Clearance.path_clear` -- the same along the curve the timing stage
  will really play: the clamped C2 spline through the key postures
  (:class:`mscript.timing.pathtime.QuinticPath`, kept inside the limits like
  :func:`mscript.timing.time_segment` keeps it), sampled
  :data:`PATH_SAMPLES` times per interval; returns the intervals that are not
  clear.

Pairs whose kinematic path holds no joint the model moves keep the distance
they have in the sources' fixed posture; they are not checked.

This module imports pinocchio (through :mod:`mscript.validate`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["Clearance", "KEY_MARGIN", "CHORD_MARGIN", "PATH_MARGIN"]

#: metres: every generated key posture keeps at least this between any two bodies.
KEY_MARGIN = 0.02
#: metres: the straight joint-space move between consecutive key postures keeps this.
CHORD_MARGIN = 0.01
#: metres: the timed spline through the key postures keeps this (checked after generation).
PATH_MARGIN = 0.004
#: metres: pairs whose sphere bound is at least this far apart are not measured on hulls.
EXACT_BELOW = 0.04
#: Bisection levels of a chord whose travel bound does not prove it clear.
CHORD_DEPTH = 3
#: Samples per key interval along the spline.
PATH_SAMPLES = 16
#: metres: demonstrated distances below this do not lower a pair's margins (that posture is not clear).
MIN_REFERENCE = 0.002
#: Demonstrated postures :meth:`Clearance.for_model` calibrates on, at most.
CALIBRATION_POSTURES = 64
#: A pair's margin is at most this share of its reference distance (see :meth:`Clearance.calibrate`).
REFERENCE_SHARE = {"key": 0.5, "chord": 0.35, "path": 0.25}


class Clearance:
    """Collision distances of one robot, for postures of ``(robot.n_joints,)`` rad.

    Args:
        robot: a :class:`mscript.robots.Robot`.
        joints: ``(n_joints,)`` bool, the joints that may move (default all);
            pairs no such joint moves are not checked.
        key_margin, chord_margin, path_margin: metres, see the module constants.
    """

    def __init__(self, robot, joints: np.ndarray | None = None, *, key_margin: float = KEY_MARGIN,
                 chord_margin: float = CHORD_MARGIN, path_margin: float = PATH_MARGIN) -> None:
        import pinocchio as pin

        from mscript.timing import Limits
        from mscript.validate.geometry import collision_model

        self._pin = pin
        self.robot = robot
        cm = collision_model(robot)
        self.cm = cm
        self.model = robot.model
        self.data = self.model.createData()
        n = int(robot.n_joints)
        joints = np.ones(n, bool) if joints is None else np.asarray(joints, bool)
        sel = np.flatnonzero(cm.pair_joints[:, joints].any(axis=1)) if cm.n_pairs else np.zeros(0, int)
        self.pairs = sel
        self.ga, self.gb = cm.pairs[sel, 0], cm.pairs[sel, 1]
        self.rsum = cm.sphere_radii[self.ga] + cm.sphere_radii[self.gb]
        self.direct = cm.hull_overlaps_at_standing[sel]
        self.gjoint = np.array([g.parentJoint for g in cm.hull.geometryObjects], dtype=int)
        self.centres = np.asarray(cm.sphere_centres)
        # Travel bound per pair: lever of every joint on the pair's path.
        self.lever_pairs = (cm.pair_joints[sel].astype(float) * np.asarray(cm.lever)[None, :])
        self.hd = pin.GeometryData(cm.hull)
        self.md = pin.GeometryData(cm.mesh) if self.direct.any() else None
        self.key_margin, self.chord_margin, self.path_margin = float(key_margin), float(chord_margin), \
            float(path_margin)
        limits = Limits.from_robot(robot)
        self.q_min, self.q_max = np.asarray(limits.q_min), np.asarray(limits.q_max)
        self.n_queries = 0  # postures measured
        # The standing posture is clear by construction (pairs touching there are not candidates).
        self.reference = np.full(len(sel), np.inf)
        self.reference = np.maximum(self.distances(np.asarray(robot.standing_q, float)), 0.0)
        self.calibrate([])

    def calibrate(self, postures) -> None:
        """Lower each pair's reference distance to its smallest in ``postures`` (known-good ones: standing,
        demonstrated key postures) and set the per-pair margins from it: a pair that the robot's own
        design or the demonstration keeps a few millimetres apart (a head on its neck, a hand near
        the torso) is held to a share of that distance (:data:`REFERENCE_SHARE`), not to the full margin."""
        for q in postures:
            d = self.distances(q)
            # A posture that already (nearly) touches says nothing about a safe distance: ignored for that pair.
            self.reference = np.where(d >= MIN_REFERENCE, np.minimum(self.reference, d), self.reference)
        ref = np.maximum(self.reference, 0.0)
        self.margins = {level: np.minimum(m, share * ref) for level, m, share in (
            ("key", self.key_margin, REFERENCE_SHARE["key"]), ("chord", self.chord_margin, REFERENCE_SHARE["chord"]),
            ("path", self.path_margin, REFERENCE_SHARE["path"]))}

    @classmethod
    def for_model(cls, robot, model, joints: np.ndarray | None = None, **margins) -> "Clearance":
        """A clearance for generating from ``model`` (a :class:`~mscript.models.StochasticModel` on
        ``robot``): the joints it moves (and ``joints``) checked, calibrated on standing and on every
        demonstrated visit's first and last key posture."""
        moving = np.asarray(model.active, bool) if joints is None else np.asarray(joints, bool) | model.active
        out = cls(robot, moving, **margins)
        demo = [e for c in range(model.k) for e in model.entries[c]]
        demo += [e + m for c in range(model.k) for e, m in zip(model.entries[c], model.moves[c])]
        if len(demo) > CALIBRATION_POSTURES:
            demo = [demo[i] for i in np.linspace(0, len(demo) - 1, CALIBRATION_POSTURES).round().astype(int)]
        out.calibrate(demo)
        return out

    @property
    def n_pairs(self) -> int:
        return int(len(self.pairs))

    def distances(self, q: np.ndarray, idx: np.ndarray | None = None) -> np.ndarray:
        """``(n_pairs,)`` metres, a lower bound of each checked pair's distance in posture ``q``
        (or ``(len(idx),)``: of the checked pairs ``idx`` only)."""
        pin = self._pin
        self.n_queries += 1
        ga, gb, rsum = (self.ga, self.gb, self.rsum) if idx is None else (self.ga[idx], self.gb[idx], self.rsum[idx])
        if not len(ga):
            return np.full(0, np.inf)
        q = np.asarray(q, dtype=float)
        pin.forwardKinematics(self.model, self.data, q)
        H = np.array([m.homogeneous for m in self.data.oMi])[self.gjoint]          # (n_geoms, 4, 4)
        c = np.einsum("gij,gj->gi", H[:, :3, :3], self.centres) + H[:, :3, 3]
        diff = c[ga] - c[gb]
        d = np.sqrt(np.einsum("ij,ij->i", diff, diff)) - rsum
        near = np.flatnonzero(d < EXACT_BELOW)
        if len(near):
            pairs = self.pairs if idx is None else self.pairs[idx]
            direct = self.direct if idx is None else self.direct[idx]
            hull, mesh = self.cm.hull, self.cm.mesh
            pin.updateGeometryPlacements(self.model, self.data, hull, self.hd)
            if self.md is not None and direct[near].any():
                pin.updateGeometryPlacements(self.model, self.data, mesh, self.md)
            dist = pin.computeDistance
            for a, k, dr in zip(near.tolist(), pairs[near].tolist(), direct[near].tolist()):
                d[a] = dist(mesh, self.md, k).min_distance if dr else dist(hull, self.hd, k).min_distance
        return d

    def posture_clear(self, q: np.ndarray, level: str = "key") -> tuple[bool, np.ndarray]:
        """``(clear, distances)``: every pair farther apart than its ``level`` margin."""
        d = self.distances(q)
        return bool(d.size == 0 or np.all(d > self.margins[level])), d

    def chord_clear(self, q0: np.ndarray, d0: np.ndarray, q1: np.ndarray, d1: np.ndarray,
                    level: str = "chord", depth: int = CHORD_DEPTH, idx: np.ndarray | None = None) -> bool:
        """Whether the straight move ``q0 -> q1`` keeps every pair farther apart than its ``level``
        margin, given the end distances ``d0``, ``d1`` (from :meth:`distances`; of the pairs ``idx``
        when given). Only the pairs the travel bound leaves open are measured at the midpoints."""
        if idx is None:
            idx = np.arange(self.n_pairs)
        if not len(idx):
            return True
        m = self.margins[level][idx]
        if np.any(d0 <= m) or np.any(d1 <= m):
            return False
        travel = self.lever_pairs[idx] @ np.abs(np.asarray(q1) - np.asarray(q0))
        open_ = d0 + d1 - travel <= 2 * m
        if not open_.any():
            return True
        if depth <= 0:
            return True  # the ends (and every sample above) are clear; the interval is short
        sub = idx[open_]
        qm = 0.5 * (np.asarray(q0) + np.asarray(q1))
        dm = self.distances(qm, sub)
        return (self.chord_clear(q0, d0[open_], qm, dm, level, depth - 1, sub)
                and self.chord_clear(qm, dm, q1, d1[open_], level, depth - 1, sub))

    def _spline_clear(self, seg, cum, a: int, b: int, da: np.ndarray, db: np.ndarray, idx: np.ndarray) -> bool:
        """Samples ``a..b`` of one interval's spline samples ``seg`` (``cum``: cumulative joint travel):
        clear by the travel bound between the measured ends (distances ``da``, ``db`` of the pairs
        ``idx``), else bisected on the samples, measuring only the pairs left open; between adjacent
        samples, as a chord."""
        m = self.margins["path"][idx]
        if np.any(da <= m) or np.any(db <= m):
            return False
        travel = self.lever_pairs[idx] @ (cum[b] - cum[a])
        open_ = da + db - travel <= 2 * m
        if not open_.any():
            return True
        sub = idx[open_]
        if b - a <= 1:
            return self.chord_clear(seg[a], da[open_], seg[b], db[open_], "path", depth=2, idx=sub)
        c = (a + b) // 2
        dc = self.distances(seg[c], sub)
        return (self._spline_clear(seg, cum, a, c, da[open_], dc, sub)
                and self._spline_clear(seg, cum, c, b, dc, db[open_], sub))

    def path_clear(self, times: np.ndarray, postures: np.ndarray,
                   key_distances: list[np.ndarray] | None = None, only: np.ndarray | None = None) -> np.ndarray:
        """``(m,)`` int, the key intervals ``i`` (from key frame ``i`` to ``i + 1``) along which the spline
        the timing stage plays through ``postures`` at ``times`` comes closer than ``margin``
        (each pair's path margin); ``only``: check just these intervals."""
        from mscript.timing.pathtime import QuinticPath

        m = self.margins["path"]
        times = np.asarray(times, float)
        q = np.asarray(postures, float)
        if len(times) < 2 or not len(self.pairs):
            return np.zeros(0, dtype=np.int64)
        path = QuinticPath(times - times[0], np.clip(q, self.q_min, self.q_max), self.q_min, self.q_max)
        h = np.diff(times)
        u = np.linspace(0.0, 1.0, PATH_SAMPLES + 1)
        s = (times[:-1, None] - times[0] + h[:, None] * u[None, :])          # (N, S+1)
        vals = np.asarray(path(s.ravel(), 0)).reshape(len(h), len(u), -1)      # (N, S+1, n)
        if key_distances is None:
            key_distances = [self.distances(x) for x in q]
        bad = []
        every = np.arange(self.n_pairs)
        for i in (range(len(h)) if only is None else np.unique(np.clip(only, 0, len(h) - 1)).tolist()):
            seg = vals[i]
            cum = np.vstack([np.zeros((1, seg.shape[1])), np.cumsum(np.abs(np.diff(seg, axis=0)), axis=0)])
            if not self._spline_clear(seg, cum, 0, len(u) - 1, key_distances[i], key_distances[i + 1], every):
                bad.append(i)
        return np.asarray(bad, dtype=np.int64)
