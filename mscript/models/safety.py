"""Self-collision clearance and static balance for generated key postures and the moves between them.

:class:`Clearance` answers, for one robot, the questions generation asks
(:func:`mscript.models.stochastic.generate_motion`, ``clearance=``). Every
answer is about *columns*: one per checked pair of bodies (the validator's
collision model, :func:`mscript.validate.geometry.collision_model`) and a
last one for balance:

* a pair's column is a lower bound, metres, of the distance between its two
  bodies: a bounding sphere per shape (one batched forward kinematics for
  many postures at once, :class:`Kinematics`), where the spheres are closer
  than :data:`EXACT_BELOW` raised by a *slab bound* (the distance from one
  shape's sphere to the other's 26-DOP, a bounding polytope of its hull with
  fixed face normals; :meth:`Clearance._slab_bounds`, vectorized, no hull
  query), refined to the distance between their convex hulls (meshes for the
  pairs whose hulls overlap at standing) only where that decides nothing: a
  test it fails and the spheres are closer than :data:`EXACT_BELOW` (on the
  60 s dance, 2.5 times fewer hull queries than on the spheres alone, the
  same verdicts; no faster by itself: computing the bound costs about what
  the saved queries did);
* the balance column is the validator's balance criterion
  (:mod:`mscript.validate.balance`: the centre of mass projected on the
  ground, its signed distance to the standing feet's support polygon,
  positive inside, metres; :func:`~mscript.validate.balance.support_polygon`
  and :func:`~mscript.validate.balance.signed_distance` themselves).

Each column has a margin per *level*: ``key`` (a key posture), ``chord``
(the straight joint-space move between consecutive key postures) and
``path`` (the curve the timing stage really plays). Checks:

* :meth:`Clearance.check_keys` -- every column of every key posture above its key margin;
* :meth:`Clearance.check_chords` -- straight moves ``q0 -> q1``: with values
  ``d0``, ``d1`` at the ends and the travel bound ``M = sum_j lever_j |dq_j|``
  (no point of either body moves relative to the other by more, and the
  centre of mass moves by at most ``sum_j com_lever_j |dq_j|``), a column is
  clear along the move where ``(d0 + d1 - M) / 2 > margin``; elsewhere the
  move is bisected (:data:`CHORD_DEPTH` levels); below them, every segment
  must be proven free of contact (``(d0 + d1 - M) / 2 > 0``, every sample
  keeping the margin), bisected at most :data:`CHORD_CONTACT_DEPTH` more
  levels, else the move is not clear. All moves of a visit are bisected
  together, level by level, one batched forward kinematics per level (the
  margin levels' samples in one batch);
* :meth:`Clearance.path_clear` -- the same along the curve the timing stage
  will play: the clamped C2 spline through the key postures
  (:class:`mscript.timing.pathtime.QuinticPath`, kept inside the limits like
  :func:`mscript.timing.time_segment` keeps it), sampled
  :data:`PATH_SAMPLES` times per interval. First, with no forward kinematics
  and no samples, every column an interval provably keeps is *certified*:
  along the chord between its key
  postures a column is at least ``L = (v_i + v_i+1 - travel) / 2``; the spline is within ``dev_j`` of the chord per
  joint at the same parameter (:func:`spline_deviation`: the Bernstein hull of
  spline minus chord, a true bound, not a sample maximum); and a posture
  ``dq`` away changes a column by at most ``lever . |dq|``. So ``L - lever .
  dev > path margin`` proves the column along the whole interval. Intervals
  with every column proven are clear; on the others only the unproven
  columns are sampled and bisected (between adjacent samples as chords, 2
  levels). Returns the intervals that are not clear.

**Proof of the certificate.** For a straight move ``c(u) = q_i + u (q_i+1 - q_i)``
and a column ``f`` (a pair's distance, or the balance margin), ``|f(x) - f(y)|
<= sum_j lever_j |x_j - y_j|`` for any two postures (the travel bound: each
joint's rotation moves a body's points relative to the other's by at most its
lever times the angle, in every posture; the balance margin is 1-Lipschitz in
the centre of mass, which moves by at most its lever times the angle). So
``f(c(u)) >= v_i - u T`` and ``>= v_i+1 - (1 - u) T`` (``T = lever . |q_i+1 -
q_i|``, ``v``: lower bounds at the keys), hence ``>= (v_i + v_i+1 - T) / 2``;
a bisection segment closed on ``(v_a + v_b - travel) / 2`` bounds it the same
way on its part. And ``f(s(u)) >= f(c(u)) - lever . |s(u) - c(u)| >= L - lever
. dev`` for the played spline ``s``. ``dev`` is exact: on an interval ``s - c``
is a polynomial of degree at most 5, recovered from 6 values inside the
interval; on each of :data:`DEVIATION_PIECES` pieces it lies in the range of
its Bernstein coefficients (convex hull property), so their largest magnitude
bounds it (plus :data:`DEVIATION_ROUNDING`).

**The levers** (:meth:`Clearance._pair_levers`, fixed per robot). A rotation by ``dq`` moves a
point by ``|dq|`` times its distance from the axis; in the frame of the link where a pair's two
chains meet, joint ``j`` of one side moves only that side's shape, so ``lever[p, j]`` must bound the
distance of that shape's points from ``j``'s axis in every posture. For the shape's own joint it is
that distance itself (constant: :meth:`Clearance._shape_reach`, on the shape's hull vertices, or
centre(s) plus radius for the round primitives); for a joint ``k`` above it, ``dist(o_c, axis_k) +
|o_c - o_j0| + reach`` (``c``: the next joint down, its origin fixed in ``k``'s frame; ``|o_c - o_j0|``
at most the placements' lengths down to the shape's joint ``j0``; ``reach``: the shape's largest
distance from ``o_j0``), by the triangle inequality (the distance from a line is 1-Lipschitz). Both
are at most the bounding sphere's bounds used before (:data:`EXACT_REACH`).

Pairs whose kinematic path holds no joint the model moves keep the distance
they have in the sources' fixed posture; they are not checked.

This module imports pinocchio (through :mod:`mscript.validate`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

try:  # np.clip's ufunc, without its Python wrapper (the same values)
    from numpy._core.umath import clip as _clip
except ImportError:  # pragma: no cover - numpy < 2
    _clip = np.clip

__all__ = ["Clearance", "Kinematics", "KeyCheck", "spline_deviation", "KEY_MARGIN", "CHORD_MARGIN", "PATH_MARGIN",
           "BALANCE_MARGINS"]

#: metres: every generated key posture keeps at least this between any two bodies.
KEY_MARGIN = 0.02
#: metres: the straight joint-space move between consecutive key postures keeps this.
CHORD_MARGIN = 0.01
#: metres: the timed spline through the key postures keeps this (checked after generation).
PATH_MARGIN = 0.004
#: metres, per level: the centre of mass stays this far inside the support polygon (at most; see
#: :data:`REFERENCE_SHARE`).
BALANCE_MARGINS = {"key": 0.01, "chord": 0.005, "path": 0.0025}
#: metres: pairs whose sphere bound is at least this far apart are not measured on hulls.
EXACT_BELOW = 0.04
#: Bisection levels of a chord whose travel bound does not prove it clear.
CHORD_DEPTH = 3
#: Further bisection levels of a chord below :data:`CHORD_DEPTH`, where it must be proven clear of contact.
CHORD_CONTACT_DEPTH = 4
#: Samples per key interval along the spline.
PATH_SAMPLES = 16
#: Bisection levels between adjacent spline samples (as chords).
PATH_SUBDEPTH = 2
#: metres: demonstrated distances below this do not lower a pair's margins (that posture is not clear).
MIN_REFERENCE = 0.002
#: Demonstrated postures :meth:`Clearance.for_model` calibrates on, at most.
CALIBRATION_POSTURES = 64
#: A column's margin is at most this share of its reference value (see :meth:`Clearance.calibrate`).
REFERENCE_SHARE = {"key": 0.5, "chord": 0.35, "path": 0.25}
#: Levels, in the order of the margins.
LEVELS = ("key", "chord", "path")
#: metres: shapes with a bounding sphere at least this large get slab bounds (:meth:`Clearance._slab_bounds`).
SLAB_MIN_RADIUS = 0.05
#: Whether the levers use the shapes' exact reach (:meth:`Clearance._shape_reach`), not their bounding spheres'.
EXACT_REACH = True
#: metres added to every exact reach and axis offset for floating-point rounding (the arithmetic errs by
#: ~1e-16 m).
RHO_ROUNDING = 1e-9


def _slab_directions() -> np.ndarray:
    """The 26 unit directions of a cube's faces, edges and corners (a 26-DOP)."""
    d = np.array([(x, y, z) for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1) if (x, y, z) != (0, 0, 0)],
                 dtype=float)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


#: ``(26, 3)`` unit directions of the slab bounds.
SLAB_DIRECTIONS = _slab_directions()
#: metres taken off every slab bound for floating-point rounding (the arithmetic errs by ~1e-16 m).
SLAB_ROUNDING = 1e-9
#: ``(1, 3)`` offsets of a slab frame's three axis points from its origin point (:meth:`Clearance._slab_bounds`).
_AXIS_POINTS = np.arange(1, 4)[None, :]

#: Batches of at least this many postures place the slab frames' points without products
#: (:meth:`Kinematics.columns`; below it the indexing costs more than the products).
FRAME_POINTS_FROM = 16

_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}


def _as_slice(idx: np.ndarray):
    """``idx`` as a slice where it is a contiguous increasing run (indexing then gives views), else itself."""
    idx = np.asarray(idx, dtype=np.int64)
    if len(idx) and np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))):
        return slice(int(idx[0]), int(idx[0]) + len(idx))
    return idx


class Kinematics:
    """Batched forward kinematics (numpy) of a fixed-base robot with revolute joints: the world
    centre of every collision shape's bounding sphere and the centre of mass, for ``(N, nq)``
    postures at once.

    Joints are processed level by level of the kinematic tree (all joints at one depth in one
    array operation). Joints that carry no ``moving`` joint on their path from the root keep one
    placement for a whole batch when the batch agrees on their values (computed once per such
    value with pinocchio, cached); otherwise every joint is computed per posture. A model with
    other joint types (prismatic, free-flyer, ...) is evaluated posture by posture with pinocchio.

    Args:
        model: a pinocchio model (``nq`` = the robot's joints).
        geom_joints: ``(G,)`` parent joint of each shape; ``centres`` ``(G, 3)`` m, sphere centres in it.
        moving: ``(nq,)`` bool, the joints that vary from posture to posture.
    """

    def __init__(self, model, geom_joints: np.ndarray, centres: np.ndarray, moving: np.ndarray) -> None:
        import pinocchio as pin

        self._pin = pin
        self.model = model
        self.data = model.createData()
        nj = model.njoints
        self.nj = nj
        par = np.array([int(p) for p in model.parents])
        self.parents = par
        self.qidx = np.zeros(nj, dtype=np.int64)
        axes = np.zeros((nj, 3))
        self.vectorized = True
        for j in range(1, nj):
            jm = model.joints[j]
            name = jm.shortname()
            self.qidx[j] = jm.idx_q
            if name in _AXES:
                axes[j] = _AXES[name]
            elif name == "JointModelRevoluteUnaligned":
                axes[j] = np.asarray(jm.extract().axis, float)
            else:
                self.vectorized = False
        R0 = np.array([np.asarray(model.jointPlacements[j].rotation) for j in range(nj)])
        K = np.zeros((nj, 3, 3))
        K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -axes[:, 2], axes[:, 1], -axes[:, 0]
        K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = axes[:, 2], -axes[:, 1], axes[:, 0]
        # Rodrigues: R0 @ rot(axis, q) = A + sin(q) B + (1 - cos(q)) C, every array (nj, 3, 3).
        self.A, self.B, self.C = R0, R0 @ K, R0 @ K @ K
        self.t0 = np.array([np.asarray(model.jointPlacements[j].translation) for j in range(nj)])
        # As pinocchio's centerOfMass (the validator's): the universe's inertia (a fixed base's root
        # link) is not counted.
        self.mass = np.array([0.0] + [float(model.inertias[j].mass) for j in range(1, nj)])
        self.lever = np.array([np.asarray(model.inertias[j].lever) for j in range(nj)])
        self.total_mass = float(self.mass.sum())
        self.gjoint = np.asarray(geom_joints, dtype=np.int64)
        self.centres = np.asarray(centres, float)
        # Per point: 3 at its joint's origin, 0-2 a unit step along that joint-frame axis, -1 elsewhere.
        unit = np.all(self.centres[:, None, :] == np.eye(3)[None], axis=2)           # (G, 3)
        self._kind = np.where(unit.any(axis=1), unit.argmax(axis=1), -1)
        self._kind[np.all(self.centres == 0.0, axis=1)] = 3
        moving = np.asarray(moving, bool)
        # dynamic[j]: joint j or one of its ancestors moves.
        dyn = np.zeros(nj, bool)
        for j in range(1, nj):
            dyn[j] = bool(moving[self.qidx[j]]) or dyn[par[j]]
        self._static_q = np.array(sorted({int(self.qidx[j]) for j in range(1, nj) if not dyn[j]}), dtype=np.int64)
        self._dyn = dyn
        self._static_cache: dict[tuple, tuple] = {}
        depth = np.zeros(nj, dtype=np.int64)
        for j in range(1, nj):
            depth[j] = depth[par[j]] + 1
        self._depth = depth
        self._plans: dict[bool, tuple] = {}
        self.n_postures = 0

    def _plan(self, all_dynamic: bool) -> tuple:
        """Levels of the joints computed per posture, and the shapes and bodies split by that.

        Computed joints get slots level by level, each level's joints in the order of their parents'
        slots, so a level (and, in chains, its parents) is a contiguous block: a slice, not a gather."""
        if all_dynamic not in self._plans:
            dyn = np.ones(self.nj, bool) if all_dynamic else self._dyn.copy()
            dyn[0] = False
            slot = np.full(self.nj, -1, dtype=np.int64)
            order: list[int] = []
            by_level = []
            for d in range(1, int(self._depth.max()) + 1):
                J = np.flatnonzero(dyn & (self._depth == d))
                if not len(J):
                    continue
                J = J[np.argsort(slot[self.parents[J]], kind="stable")]
                slot[J] = np.arange(len(order), len(order) + len(J))
                order.extend(J.tolist())
                by_level.append(J)
            need = np.array(order, dtype=np.int64)
            levels = []
            for J in by_level:
                P = self.parents[J]
                sp = slot[P]
                moving_parent = sp >= 0
                # per level: slots, the parents' slots (computed ones) or joint ids (fixed ones), the local
                # translations as (len(J), 1, 3, 1); contiguous slots as slices
                levels.append((_as_slice(slot[J]), np.flatnonzero(moving_parent), _as_slice(sp[moving_parent]),
                               np.flatnonzero(~moving_parent), P[~moving_parent], self.t0[J][:, None, :, None]))
            # The centre of mass sums the joints in joint order (as before the slots were reordered).
            com_order = slot[np.flatnonzero(dyn)]
            self._plans[all_dynamic] = (dyn, levels, need, slot, com_order)
        return self._plans[all_dynamic]

    def _static(self, q: np.ndarray, dyn: np.ndarray) -> tuple:
        """Placements of every joint at ``q`` (pinocchio), the sphere centres of the shapes on
        non-computed joints and those joints' mass moment (cached by the static values)."""
        key = (bool(dyn[1:].all()), q[self._static_q].tobytes())
        hit = self._static_cache.get(key)
        if hit is None:
            pin = self._pin
            pin.forwardKinematics(self.model, self.data, q)
            R = np.array([np.asarray(m.rotation) for m in self.data.oMi])
            t = np.array([np.asarray(m.translation) for m in self.data.oMi])
            fixed_g = ~dyn[self.gjoint]
            cg = np.einsum("gij,gj->gi", R[self.gjoint], self.centres) + t[self.gjoint]
            fixed_j = ~dyn
            moment = (self.mass[fixed_j, None] * (np.einsum("jik,jk->ji", R[fixed_j], self.lever[fixed_j])
                                                   + t[fixed_j])).sum(axis=0)
            hit = (R, t, np.where(fixed_g[:, None], cg, 0.0), moment)
            if len(self._static_cache) > 64:
                self._static_cache.clear()
            self._static_cache[key] = hit
        return hit

    def _prepared(self, all_dynamic: bool) -> tuple:
        """The plan's arrays laid out for :meth:`__call__` (indexed once, not per call)."""
        key = ("prepared", all_dynamic)
        if key not in self._plans:
            dyn, levels, need, slot, com_order = self._plan(all_dynamic)
            gd = np.flatnonzero(dyn[self.gjoint])
            self._plans[key] = (
                self.A[need][:, None], self.B[need][:, None], self.C[need][:, None], self.qidx[need],
                gd, slot[self.gjoint[gd]], self.centres[gd][:, None, :, None],
                self.lever[need][:, None, :, None], self.mass[need][:, None, None],
                None if np.array_equal(com_order, np.arange(len(need))) else com_order)
        return self._plans[key]

    def __call__(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(centres (N, G, 3) m, com (N, 3) m)`` of ``(N, nq)`` postures (world = root frame)."""
        Q = np.asarray(Q, dtype=float).reshape(-1, self.model.nq)
        if not self.vectorized:
            self.n_postures += len(Q)
            return self._loop(Q)
        centres, com = self.columns(Q)
        return centres.transpose(2, 0, 1), com

    def columns(self, Q: np.ndarray, with_com: bool = True,
                points: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """``(centres (G, 3, N) m, com (N, 3) m)``: :meth:`__call__` with the postures on the last axis of
        the centres (the layout the pair distances are computed in); ``with_com=False``: com None
        (not computed). ``points``: ``(G,)`` bool, the centres wanted (the others' values are left
        unspecified; the wanted ones are the same, bit for bit)."""
        Q = np.asarray(Q, dtype=float).reshape(-1, self.model.nq)
        N = len(Q)
        if not self.vectorized:
            self.n_postures += N
            centres, com = self._loop(Q)
            return np.ascontiguousarray(centres.transpose(1, 2, 0)), com
        self.n_postures += N
        same = bool(np.all(Q[:, self._static_q] == Q[0, self._static_q])) if len(self._static_q) else True
        dyn, levels, need, slot, _ = self._plan(not same)
        An, Bn, Cn, qn, gd, sg, cgd, lev, m, com_order = self._prepared(not same)
        Rs, ts, cg_fixed, moment = self._static(Q[0], dyn)
        q = Q[:, qn].T                                                 # (n_need, N)
        s, c1 = np.sin(q)[:, :, None, None], (1.0 - np.cos(q))[:, :, None, None]
        local = An + s * Bn + c1 * Cn                                  # (n_need, N, 3, 3)
        R = np.empty((len(need), N, 3, 3))
        t = np.empty((len(need), N, 3, 1))
        for sj, at_moving, sp, at_fixed, pf, t0 in levels:
            if not len(at_fixed):
                Rp, tp = R[sp], t[sp]                 # views where the parents' slots are contiguous
            elif not len(at_moving):
                # Parents fixed for the whole batch: one placement, broadcast over the postures.
                Rp, tp = Rs[pf][:, None], ts[pf][:, None, :, None]
            else:
                Rp = np.empty((len(t0), N, 3, 3))
                tp = np.empty((len(t0), N, 3, 1))
                Rp[at_moving], tp[at_moving] = R[sp], t[sp]
                Rp[at_fixed] = Rs[pf][:, None]
                tp[at_fixed] = ts[pf][:, None, :, None]
            if isinstance(sj, slice):  # products written in place (the same values, no temporaries)
                np.matmul(Rp, local[sj], out=R[sj])
                ts_ = np.matmul(Rp, t0, out=t[sj])
                ts_ += tp
            else:
                R[sj] = Rp @ local[sj]
                t[sj] = Rp @ t0 + tp
        centres = np.empty(cg_fixed.shape + (N,))                    # (G, 3, N)
        centres[...] = cg_fixed[..., None]
        if points is not None and len(gd):
            use = np.flatnonzero(points[gd])
            if len(use) < len(gd):
                gd, sg, cgd = gd[use], sg[use], cgd[use]
        kind = self._kind[gd]
        if N < FRAME_POINTS_FROM or np.all(kind < 0):
            if len(gd):
                centres[gd] = (R[sg] @ cgd + t[sg])[..., 0].transpose(0, 2, 1)   # (g, 3, N)
        else:
            # Points at their joint's origin or a unit step along one of its axes (the slab frames) are
            # that origin, or that column of the rotation plus it: what the product gives (a product
            # with 0 and 1 entries rounds nothing), without it.
            gen, at, ax = np.flatnonzero(kind < 0), np.flatnonzero(kind == 3), np.flatnonzero(kind < 3)
            ax = ax[kind[ax] >= 0]
            if len(gen):
                centres[gd[gen]] = (R[sg[gen]] @ cgd[gen] + t[sg[gen]])[..., 0].transpose(0, 2, 1)
            centres[gd[at]] = t[sg[at], ..., 0].transpose(0, 2, 1)
            centres[gd[ax]] = (R[sg[ax], :, :, kind[ax]] + t[sg[ax], ..., 0]).transpose(0, 2, 1)
        if not with_com:
            return centres, None
        com_dyn = (R @ lev + t)[..., 0] * m                            # (n_need, N, 3)
        if com_order is not None:
            com_dyn = com_dyn[com_order]
        com = com_dyn.sum(axis=0) + moment[None, :]
        com /= self.total_mass
        return centres, com

    def _loop(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pin = self._pin
        centres = np.empty((len(Q), len(self.gjoint), 3))
        com = np.empty((len(Q), 3))
        for i, q in enumerate(Q):
            pin.forwardKinematics(self.model, self.data, q)
            H = np.array([m.homogeneous for m in self.data.oMi])[self.gjoint]
            centres[i] = np.einsum("gij,gj->gi", H[:, :3, :3], self.centres) + H[:, :3, 3]
            com[i] = pin.centerOfMass(self.model, self.data, q, False)
        return centres, com

    def com_levers(self) -> np.ndarray:
        """``(nq,)`` metres: rotating joint ``j`` by ``dq`` moves the centre of mass by at most
        ``com_levers[j] * |dq|``: the mass it carries over the total, times the largest distance
        from its origin to the centre of mass of any body it carries (the placements' translations
        along the chain plus that body's centre-of-mass offset), an upper bound in every posture."""
        model = self.model
        nj = self.nj
        seg = np.linalg.norm(self.t0, axis=1)
        reach = np.zeros(nj)
        carried = np.zeros(nj)
        for i in range(1, nj):
            chain, j = 0.0, i
            r = float(np.linalg.norm(self.lever[i]))
            while j > 0:
                reach[j] = max(reach[j], chain + r)
                carried[j] += self.mass[i]
                chain += seg[j]
                j = int(self.parents[j])
        out = np.zeros(model.nq)
        for j in range(1, nj):
            out[self.qidx[j]] = carried[j] / self.total_mass * reach[j] if self.total_mass > 0 else 0.0
            if not (model.joints[j].shortname() in _AXES or model.joints[j].shortname() == "JointModelRevoluteUnaligned"):
                out[self.qidx[j]] = max(out[self.qidx[j]], carried[j] / max(self.total_mass, 1e-12))
        return out


@dataclass(frozen=True, eq=False)
class KeyCheck:
    """What :meth:`Clearance.check_visit` found for a visit's key postures that passed.

    Attributes:
        values: ``(m, n_columns)`` lower bounds at the key postures (pairs: metres of distance;
            last column: the centre of mass's margin, metres).
        exact: ``(m, n_columns)`` bool, entries already as good as they get (hull distances,
            pairs the spheres keep :data:`EXACT_BELOW` apart, the balance column).
        proven: ``(m,)`` bool, the chord *into* each key posture (from the previous visit's last,
            or from the previous key posture) proven clear by travel bounds at every level
            (not only accepted at its last-level samples); entry 0 is False when there was none.
    """

    values: np.ndarray
    exact: np.ndarray
    proven: np.ndarray


class _Table:
    """Postures and their column values, refined lazily: rows are added in batches (one forward
    kinematics each), a pair's value starts as its sphere bound and becomes the hull distance
    when a test asks for it.

    ``capacity``: rows to reserve (the arrays grow by doubling past it; rows not added yet are never
    read, so the arrays are not initialised: memory a table does not reach costs nothing)."""

    def __init__(self, cl: "Clearance", Q: np.ndarray | None = None, capacity: int = 0) -> None:
        self.cl = cl
        self.n = 0
        cap = max(int(capacity), 0)
        self._Q = np.empty((cap, cl.robot_nq))
        self._V = np.empty((cap, cl.n_columns))
        self._E = np.empty((cap, cl.n_columns), bool)
        if Q is not None:
            self.add(Q)

    # Views of the rows added so far (the arrays grow by doubling).
    Q = property(lambda self: self._Q[:self.n])
    V = property(lambda self: self._V[:self.n])
    E = property(lambda self: self._E[:self.n])

    def add(self, Q: np.ndarray, V: np.ndarray | None = None, E: np.ndarray | None = None,
            cols: np.ndarray | None = None) -> np.ndarray:
        """Append postures (with known values, or measured: only the columns ``cols``, ``(n_columns,)``
        or per posture ``(N, n_columns)`` bool, when given; the other pairs are measured on hulls if a
        test ever asks); their row indices."""
        Q = np.asarray(Q, float).reshape(-1, self.cl.robot_nq)
        first, last = self.n, self.n + len(Q)
        if last > len(self._Q):
            cap = max(2 * len(self._Q), last, 16)
            for name in ("_Q", "_V", "_E"):
                old = getattr(self, name)
                new = np.empty((cap,) + old.shape[1:], dtype=old.dtype)
                new[:first] = old[:first]
                setattr(self, name, new)
        self._Q[first:last] = Q
        if V is None:  # measured straight into the table's rows
            self.cl._bounds(Q, cols, out=(self._V[first:last], self._E[first:last]))
        else:
            self._V[first:last], self._E[first:last] = V, E
        self.n = last
        return np.arange(first, last)

    def refine_entries(self, rows: np.ndarray, cols: np.ndarray) -> bool:
        """Measure on hulls the entries ``(rows[i], cols[i])`` not yet exact, in that order (as
        :meth:`refine` measures a mask's entries: row by row, columns increasing); whether any was."""
        todo = ~self._E[rows, cols]
        if not todo.any():
            return False
        rr, cc = rows[todo], cols[todo]
        V, E = self._V, self._E
        if self.cl.md is None:  # hulls only: every entry in one pass
            V[rr, cc] = self.cl._hull_distances(self._Q, rr, cc)
            E[rr, cc] = True
            return True
        cuts = np.flatnonzero(np.diff(rr)) + 1
        for r_run, c_run in zip(np.split(rr, cuts), np.split(cc, cuts)):
            row = int(r_run[0])
            V[row, c_run] = self.cl._exact(self._Q[row], c_run)
            E[row, c_run] = True
        return True

    def refine(self, rows: np.ndarray, want: np.ndarray, cidx: np.ndarray | None = None) -> bool:
        """Measure on hulls the entries ``want`` ``(len(rows), n_columns)`` of ``rows`` not yet exact
        (``cidx``: ``want`` holds only these columns); whether any was measured."""
        todo = want & ~(self.E[rows] if cidx is None else self.E[rows][:, cidx])
        if not todo.any():
            return False
        exact, V, E, Q = self.cl._exact, self._V, self._E, self._Q
        if self.cl.md is None:  # hulls only: every entry in one pass (rows in order, each placed once)
            r_idx, c_idx = np.nonzero(todo)
            rr, cc = rows[r_idx], (c_idx if cidx is None else cidx[c_idx])
            V[rr, cc] = self.cl._hull_distances(Q, rr, cc)
            E[rr, cc] = True
            return True
        for r in np.flatnonzero(todo.any(axis=1)).tolist():
            cols = np.flatnonzero(todo[r]) if cidx is None else cidx[todo[r]]
            row = int(rows[r])
            V[row, cols] = exact(Q[row], cols)
            E[row, cols] = True
        return True


class Clearance:
    """Collision distances and balance of one robot, for postures of ``(robot.n_joints,)`` rad.

    Args:
        robot: a :class:`mscript.robots.Robot`.
        joints: ``(n_joints,)`` bool, the joints that may move (default all);
            pairs no such joint moves are not checked.
        key_margin, chord_margin, path_margin: metres, see the module constants.
        balance: check the balance column (default True).
    """

    def __init__(self, robot, joints: np.ndarray | None = None, *, key_margin: float = KEY_MARGIN,
                 chord_margin: float = CHORD_MARGIN, path_margin: float = PATH_MARGIN,
                 balance: bool = True) -> None:
        import pinocchio as pin

        from mscript.timing import Limits
        from mscript.validate.balance import support_polygon
        from mscript.validate.geometry import collision_model

        self._pin = pin
        self.robot = robot
        cm = collision_model(robot)
        self.cm = cm
        self.model = robot.model
        self.data = self.model.createData()
        n = int(robot.n_joints)
        self.robot_nq = n
        joints = np.ones(n, bool) if joints is None else np.asarray(joints, bool)
        sel = np.flatnonzero(cm.pair_joints[:, joints].any(axis=1)) if cm.n_pairs else np.zeros(0, int)
        self.pairs = sel
        self.ga, self.gb = cm.pairs[sel, 0], cm.pairs[sel, 1]
        self.rsum = cm.sphere_radii[self.ga] + cm.sphere_radii[self.gb]
        self.direct = cm.hull_overlaps_at_standing[sel]
        self.gjoint = np.array([g.parentJoint for g in cm.hull.geometryObjects], dtype=int)
        self._slabs_setup(cm)
        # Travel bound per column: lever of every joint on the pair's path; the centre of mass's last.
        lever_pairs = self._pair_levers(robot, cm, sel)
        self.kin = Kinematics(self.model, np.r_[self.gjoint, self._frame_joints],
                              np.vstack([np.asarray(cm.sphere_centres), self._frame_points]),
                              joints)
        self.balance = bool(balance)
        self.polygon = support_polygon(robot, cm).vertices if self.balance else None
        self._edges = None
        com_lever = self.kin.com_levers() if self.balance else np.zeros(n)
        self.lever_pairs = lever_pairs
        self.levers = np.vstack([lever_pairs, com_lever[None, :]])          # (n_columns, n)
        self.hd = pin.GeometryData(cm.hull)
        self.md = pin.GeometryData(cm.mesh) if self.direct.any() else None
        # Only the distance is read: coal need not compute the nearest points (~20% of a hull query on
        # g1; the distances agree to ~1e-12 m). The flag is deprecated in coal 3 (still honoured there);
        # where it is gone, nothing changes.
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            for gdata in (self.hd, self.md):
                for req in (gdata.distanceRequests if gdata is not None else ()):
                    try:
                        req.enable_nearest_points = False
                    except AttributeError:  # pragma: no cover - a coal without the flag
                        break
        self.key_margin, self.chord_margin, self.path_margin = float(key_margin), float(chord_margin), \
            float(path_margin)
        limits = Limits.from_robot(robot)
        self.q_min, self.q_max = np.asarray(limits.q_min), np.asarray(limits.q_max)
        self.n_queries = 0  # postures measured
        self.n_exact = 0    # hull (or mesh) distances computed
        self._placed, self._mesh_placed = b"", False  # the posture the geometry data is placed at
        self._last_spline = None  # (key, QuinticPath): the last path_clear's spline (:meth:`_spline`)
        # The standing posture is clear by construction (pairs touching there are not candidates).
        self.reference = np.full(self.n_columns, np.inf)
        self.reference = np.maximum(self.values(np.asarray(robot.standing_q, float)), 0.0)
        self.calibrate([])

    def _slabs_setup(self, cm) -> None:
        """Slab bounds (see :meth:`_slab_bounds`): for every shape whose points are its exact convex hull
        (meshes, convex hulls, boxes; not the round primitives, whose points lie inside them) and whose
        bounding sphere is at least :data:`SLAB_MIN_RADIUS`, the supports ``b_i = max_v u_i . v`` of its
        points, in its parent joint's frame, in the :data:`SLAB_DIRECTIONS` unit directions ``u_i``: the
        shape lies inside every slab ``u_i . x <= b_i``. Per such joint, four points (its origin and unit
        offsets along its axes) added to the forward kinematics give its world rotation."""
        from mscript.validate.geometry import coal, geometry_points

        shapes = cm.hull.geometryObjects
        G = len(shapes)
        self._slab_b = np.full((G, len(SLAB_DIRECTIONS)), np.nan)
        exact_types = tuple(t for t in (getattr(coal, "BVHModelBase", None), getattr(coal, "ConvexBase", None),
                                        getattr(coal, "Box", None)) if t is not None)
        radii = np.asarray(cm.sphere_radii)
        for g, obj in enumerate(shapes):
            if radii[g] < SLAB_MIN_RADIUS or not isinstance(obj.geometry, exact_types):
                continue
            pts = geometry_points(obj.geometry)
            if not len(pts):
                continue
            R, t = np.asarray(obj.placement.rotation), np.asarray(obj.placement.translation)
            self._slab_b[g] = ((pts @ R.T + t) @ SLAB_DIRECTIONS.T).max(axis=0)
        self._has_slabs = ~np.isnan(self._slab_b[:, 0])
        joints = sorted({int(self.gjoint[g]) for g in np.flatnonzero(self._has_slabs)})
        # frame point index of each shape's joint origin (its axes follow): G + 4 * slot
        self._frame_of = np.full(G, -1, dtype=np.int64)
        for slot, j in enumerate(joints):
            self._frame_of[(self.gjoint == j) & self._has_slabs] = G + 4 * slot
        self._frame_joints = np.repeat(np.array(joints, dtype=np.int64), 4)
        self._frame_points = np.tile(np.vstack([np.zeros(3), np.eye(3)]), (len(joints), 1))
        # Per checked pair: which sides have slabs.
        self.slabs = bool(self._has_slabs.any())
        self._slab_a = self._has_slabs[self.ga]
        self._slab_b_side = self._has_slabs[self.gb]
        self._slab_pair = self._slab_a | self._slab_b_side
        # Per side, per checked pair (indexed once here, not per call): the slab shape's frame point, the
        # other shape, the slab shape's supports and the other's sphere radius.
        radii = np.asarray(cm.sphere_radii, float)
        self._slab_sides = tuple((has, self._frame_of[own], other, self._slab_b[own], radii[other])
                                 for has, own, other in ((self._slab_a, self.ga, self.gb),
                                                         (self._slab_b_side, self.gb, self.ga)))
        # Per checked pair, the forward kinematics' points its bounds read ((P, G + frame points) bool):
        # its two shapes' centres and, per side with slabs, that side's frame points.
        uses = np.zeros((len(self.ga), G + len(self._frame_joints)), bool)
        p = np.arange(len(self.ga))
        uses[p, self.ga] = uses[p, self.gb] = True
        for has, frame, *_ in self._slab_sides:
            for off in range(4):
                uses[p[has], frame[has] + off] = True
        self._pair_points = uses

    def _slab_bounds(self, centres: np.ndarray, n_idx: np.ndarray, p_idx: np.ndarray) -> np.ndarray:
        """``(len(n_idx),)`` metres, a lower bound of pair column ``p_idx[i]``'s distance at posture
        ``n_idx[i]`` (``centres`` ``(G', 3, N)``: the forward kinematics' points, :meth:`Kinematics.columns`), ``-inf``
        where neither shape has slabs: for a shape A with slabs and the other's bounding sphere (centre
        ``c``, radius ``r``), ``max_i (u_i . c_A - b_i) - r`` (less :data:`SLAB_ROUNDING`), ``c_A`` the
        centre in A's joint frame; the larger of the two where both have slabs. Sound: every point ``x``
        of A's hull has ``u_i . x <= b_i`` (``b_i`` is the largest ``u_i . v`` over its vertices ``v``), so
        ``|c - x| >= u_i . (c_A - x) >= u_i . c_A - b_i`` for each unit ``u_i``, and every point of B
        lies within ``r`` of ``c``; B's mesh lies inside its hull. The bound is the distance from the
        sphere to A's 26-DOP (the hull's bounding polytope with those face normals) where the nearest
        point is on a face, less elsewhere: on g1 it lifts the sphere bound of the torso against the
        arms by centimetres (the torso's sphere has a 0.18 m radius)."""
        out = np.full(len(n_idx), -np.inf)
        for side_has, frame, other, supports, radius in self._slab_sides:
            use = side_has[p_idx]
            if not use.any():
                continue
            ni, pi = n_idx[use], p_idx[use]
            f = frame[pi]
            o = centres[f, :, ni]                                          # (M, 3) joint origin, world
            axes = centres[f[:, None] + _AXIS_POINTS, :, ni[:, None]] - o[:, None, :]  # (M, 3, 3)
            rel = centres[other[pi], :, ni] - o
            local = np.einsum("mkj,mj->mk", axes, rel)                    # rows of axes: the joint's unit axes
            gap = (local @ SLAB_DIRECTIONS.T - supports[pi]).max(axis=1) - radius[pi] - SLAB_ROUNDING
            out[use] = np.maximum(out[use], gap)
        return out

    @staticmethod
    def _shape_reach(cm, model) -> tuple[np.ndarray, np.ndarray]:
        """``(origin (G,), axis (G,))`` metres, per shape, in every posture: the largest distance of a point
        of the shape from its parent joint's origin, and from that joint's axis (revolute joints; else
        the origin's). Exact for meshes, convex hulls and boxes (their vertices, placed in the joint's
        frame), spheres, capsules (centres of the end caps plus the radius) and cylinders (as the
        capsule around them, a superset); both at most the bounding sphere's ``|centre| + radius``.
        A convex function (the distance from a point or a line) takes its largest value on a convex
        set at a vertex, and on a set thickened by ``r`` at most ``r`` more."""
        from mscript.validate.geometry import coal, geometry_points

        shapes = cm.hull.geometryObjects
        sphere = np.linalg.norm(np.asarray(cm.sphere_centres), axis=1) + np.asarray(cm.sphere_radii)
        origin, axis_r = sphere.copy(), sphere.copy()
        if coal is None:  # pragma: no cover - the validator needs coal
            return origin, axis_r
        exact_types = tuple(t for t in (getattr(coal, "BVHModelBase", None), getattr(coal, "ConvexBase", None),
                                        getattr(coal, "Box", None)) if t is not None)
        for g, obj in enumerate(shapes):
            geom = obj.geometry
            if exact_types and isinstance(geom, exact_types):
                pts, r = geometry_points(geom), 0.0
            elif isinstance(geom, coal.Sphere):
                pts, r = np.zeros((1, 3)), float(geom.radius)
            elif isinstance(geom, (coal.Capsule, coal.Cylinder)):
                h = float(geom.halfLength)
                pts, r = np.array([[0.0, 0.0, -h], [0.0, 0.0, h]]), float(geom.radius)
            else:
                continue
            if not len(pts):
                continue
            R, t = np.asarray(obj.placement.rotation), np.asarray(obj.placement.translation)
            x = pts @ R.T + t
            origin[g] = min(origin[g], float(np.linalg.norm(x, axis=1).max()) + r + RHO_ROUNDING)
            jm = model.joints[int(obj.parentJoint)]
            name = jm.shortname()
            ax = _AXES.get(name) if name in _AXES else (np.asarray(jm.extract().axis, float)
                                                         if name == "JointModelRevoluteUnaligned" else None)
            if ax is None:
                axis_r[g] = origin[g]
                continue
            ax = np.asarray(ax, float) / np.linalg.norm(ax)
            off = np.linalg.norm(x - (x @ ax)[:, None] * ax[None, :], axis=1).max()
            axis_r[g] = min(origin[g], float(off) + r + RHO_ROUNDING)
        return origin, axis_r

    @staticmethod
    def _pair_levers(robot, cm, sel: np.ndarray) -> np.ndarray:
        """``(len(sel), n_joints)`` metres: moving joint ``j`` by ``dq`` moves one body of pair ``p``
        relative to the other by at most ``lever[p, j] * |dq|`` (0 off the pair's kinematic path).

        The validator's lever (:attr:`~mscript.validate.geometry.CollisionModel.lever`) bounds the
        reach of everything the joint carries (a shoulder's: the whole arm); a pair needs only the
        body on the joint's side: the placements' translations along the chain from the joint down to
        that body's joint, plus the shape's largest distance from that joint's origin
        (:meth:`_shape_reach`); for the body's own joint, the shape's largest distance from its axis
        (a rotation by ``dq`` moves a point by at most ``|dq|`` times its distance from the axis).
        Revolute joints; others keep the validator's lever."""
        model = robot.model
        jids = np.array([int(model.getJointId(n)) for n in robot.joint_names])
        col = {int(j): i for i, j in enumerate(jids)}
        seg = np.array([np.linalg.norm(np.asarray(model.jointPlacements[j].translation)) for j in range(model.njoints)])
        revolute = np.array([model.joints[j].shortname() in _AXES or model.joints[j].shortname() == "JointModelRevoluteUnaligned"
                             for j in range(model.njoints)])
        gjoint = [g.parentJoint for g in cm.hull.geometryObjects]
        if EXACT_REACH:
            reach_g, axis_g = Clearance._shape_reach(cm, model)
        else:
            reach_g = np.linalg.norm(np.asarray(cm.sphere_centres), axis=1) + np.asarray(cm.sphere_radii)
            axis_g = reach_g
        # off[c]: the distance of joint c's origin from its parent's axis (in the parent's frame, constant)
        off = seg.copy()
        if EXACT_REACH:
            for c in range(1, model.njoints):
                p = int(model.parents[c])
                name = model.joints[p].shortname() if p > 0 else ""
                ax = _AXES.get(name) if name in _AXES else (np.asarray(model.joints[p].extract().axis, float)
                                                             if name == "JointModelRevoluteUnaligned" else None)
                if ax is not None:
                    ax = np.asarray(ax, float) / np.linalg.norm(ax)
                    t0 = np.asarray(model.jointPlacements[c].translation, float)
                    off[c] = min(seg[c], float(np.linalg.norm(t0 - (t0 @ ax) * ax)) + RHO_ROUNDING)
        base = np.asarray(cm.lever, float)
        # per shape and joint column: the lever through that shape's own chain (inf off it); a pair takes,
        # per joint on its path, the smaller of its two shapes' values (the one off the chain is inf)
        used = sorted({int(g) for k in sel.tolist() for g in cm.pairs[k]})
        shape_lever = np.full((len(gjoint), len(jids)), np.inf)
        for g in used:
            chain, j, child = 0.0, int(gjoint[g]), -1
            while j > 0:
                c = col.get(j)
                if c is not None and revolute[j]:
                    # own joint: the shape's distance from its axis; above: from the child joint's
                    # origin (the chain below it plus the shape's reach) plus that origin's from the axis
                    shape_lever[g, c] = float(axis_g[g]) if child < 0 else chain - seg[child] + off[child] + float(reach_g[g])
                chain += seg[j]
                child, j = j, int(model.parents[j])
        pj = cm.pair_joints[sel]
        out = pj.astype(float) * base[None, :]
        if len(sel):
            ga, gb = np.asarray([cm.pairs[k] for k in sel.tolist()], dtype=np.intp).T
            both = np.minimum(out, np.minimum(shape_lever[ga], shape_lever[gb]))
            out = np.where(pj, both, out)
        return out

    @property
    def n_pairs(self) -> int:
        return int(len(self.pairs))

    @property
    def n_columns(self) -> int:
        """Checked pairs plus the balance column."""
        return int(len(self.pairs)) + 1

    # --- measuring ---------------------------------------------------------

    def _bounds(self, Q: np.ndarray, cols: np.ndarray | tuple | None = None,
                out: tuple[np.ndarray, np.ndarray] | None = None) -> tuple:
        """``(values (N, n_columns), exact (N, n_columns))`` of ``(N, n)`` postures: sphere bounds of the
        pairs (exact where the spheres are :data:`EXACT_BELOW` apart or more) and the balance margin.
        ``cols``: ``(n_columns,)`` bool, the columns wanted for every posture, or ``(N, n_columns)``,
        per posture, or ``(mask (N, c), cidx (c,) increasing)``: per posture, of the columns ``cidx``,
        or ``(posture (E,), k (E,), cidx)``: the entries ``(posture[i], cidx[k[i]])`` (row-major).
        The others: ``-inf``, pairs not exact (a test that asks for one measures it on hulls); the
        balance column, when no posture wants it, ``-inf`` (it would fail, never pass). The wanted
        entries' values are the same, bit for bit, whichever others are computed with them. ``out``:
        ``(values, exact)`` arrays of those shapes to write them into (and returned)."""
        Q = np.asarray(Q, float).reshape(-1, self.robot_nq)
        self.n_queries += len(Q)
        P = self.n_pairs
        if isinstance(cols, tuple) and len(cols) == 3:
            # entries (posture (E,), index into cidx (E,), cidx (c,) increasing), in row-major order
            es, ej, cidx = cols
            ce = cidx[ej]
            pair = ce < P
            entries = (es[pair], ce[pair])
            want_bal = not pair.all()
            cols = "entries"
        elif isinstance(cols, tuple):
            # (mask (N, c), cidx (c,) increasing, or None: every column): per posture, columns cidx only
            mask, cidx = cols
            if cidx is None:
                cols = np.asarray(mask, bool)
            else:
                mask = np.asarray(mask, bool)
                if len(cidx) and cidx[-1] >= P:  # cidx increasing: the balance column, if asked, is last
                    r, k = np.nonzero(mask[:, :-1])
                    entries = (r, cidx[k])
                    want_bal = bool(mask[:, -1].any())
                else:
                    r, k = np.nonzero(mask)
                    entries = (r, cidx[k])
                    want_bal = False
                cols = "entries"
        if cols is None or isinstance(cols, str):
            want_com = self.balance and (cols is None or want_bal)
        else:
            cols = np.asarray(cols, bool)
            want_com = self.balance and bool(cols[..., -1].any())
        N = len(Q)
        r = None
        if isinstance(cols, str) or (cols is not None and cols.ndim == 2):
            r, c = entries if isinstance(cols, str) else np.nonzero(cols[:, :P])
        # Entries: only the points their pairs' bounds read.
        points = None if r is None else self._pair_points[np.unique(c)].any(axis=0)
        centres, com = self.kin.columns(Q, with_com=want_com, points=points)  # (G, 3, N)
        V, E = (np.empty((N, P + 1)), np.empty((N, P + 1), bool)) if out is None else out
        if r is not None:
            # Per posture: only its entries (the bisection asks each new posture for its own segment's
            # open columns; a batch's union is ~6 times as many on the path check).
            V[:, :P] = -np.inf
            if len(r):
                diff = centres[self.ga[c], :, r] - centres[self.gb[c], :, r]   # (M, 3)
                diff *= diff
                V[r, c] = np.sqrt(diff.sum(axis=1)) - self.rsum[c]
        elif cols is None:
            diff = centres[self.ga] - centres[self.gb]                  # (P, 3, N)
            diff *= diff
            V[:, :P] = (np.sqrt(diff.sum(axis=1)) - self.rsum[:, None]).T
        else:
            sel = np.flatnonzero(cols[:-1])
            diff = centres[self.ga[sel]] - centres[self.gb[sel]]
            diff *= diff
            V[:, :P] = -np.inf
            V[:, sel] = (np.sqrt(diff.sum(axis=1)) - self.rsum[sel, None]).T
        if not self.balance:
            V[:, P] = np.inf
        elif want_com:
            V[:, P] = self._balance(com[:, :2])
        else:
            V[:, P] = -np.inf
        np.greater_equal(V, EXACT_BELOW, out=E)                          # -inf: not exact
        E[:, P] = True
        if P and self.slabs:
            # Slab bounds where the spheres are close (what is refined on hulls stays as the spheres say:
            # E above, so a test refines exactly the entries it did; it needs fewer of them).
            if r is None:
                near = (V[:, :P] < EXACT_BELOW) & (V[:, :P] > -np.inf) & self._slab_pair[None, :]
                n_idx, p_idx = np.nonzero(near)
            else:  # the same entries, in the same (row-major) order: the others are -inf
                v = V[r, c]
                near = (v < EXACT_BELOW) & (v > -np.inf) & self._slab_pair[c]
                n_idx, p_idx = r[near], c[near]
            if len(n_idx):
                V[n_idx, p_idx] = np.maximum(V[n_idx, p_idx],
                                             self._slab_bounds(centres, n_idx, p_idx))
        return V, E

    def _balance(self, p: np.ndarray) -> np.ndarray:
        """:func:`mscript.validate.balance.signed_distance` of ``(N, 2)`` points to the support polygon
        (the same arithmetic; the polygon's edges prepared once)."""
        if self._edges is None:
            a = np.asarray(self.polygon, float)
            e = np.roll(a, -1, axis=0) - a
            self._edges = (a, e, (np.linalg.norm(e, axis=1) ** 2)[None, :], a[None], e[None],
                           np.ascontiguousarray(e[None, :, 0]), np.ascontiguousarray(e[None, :, 1]))
        a, e, L2, a1, e1, ex, ey = self._edges
        p1 = p[:, None, :]
        ap = p1 - a1
        t = _clip(np.einsum("nmk,mk->nm", ap, e) / L2, 0.0, 1.0)
        closest = a1 + t[..., None] * e1
        d = p1 - closest
        d *= d
        # |d| as np.linalg.norm computes it (sqrt of the sum of squares); the least of the square roots
        # is the square root of the least (sqrt is monotone and correctly rounded)
        dist = np.sqrt(d.sum(axis=2).min(axis=1))
        cross = ex * ap[..., 1] - ey * ap[..., 0]
        inside = (cross >= 0).all(axis=1)
        return np.where(inside, dist, -dist)

    def _hull_distances(self, Q: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """``(len(rows),)`` metres: the hull distance of pair column ``cols[i]`` at posture ``Q[rows[i]]``
        (rows grouped: the hulls are placed once per run of equal rows). As :meth:`_exact` on hulls."""
        pin = self._pin
        dist, fk, place = pin.computeDistance, pin.forwardKinematics, pin.updateGeometryPlacements
        model, data, hull, hd = self.model, self.data, self.cm.hull, self.hd
        if not len(rows):
            return np.zeros(0)
        out = []
        extend = out.extend
        ks = self.pairs[cols].tolist()
        cuts = [0] + (np.flatnonzero(np.diff(rows)) + 1).tolist() + [len(rows)]
        for i0, i1 in zip(cuts[:-1], cuts[1:]):
            q = Q[rows[i0]]
            key = q.tobytes()
            if key != self._placed:
                fk(model, data, q)
                place(model, data, hull, hd)
                self._placed, self._mesh_placed = key, False
            extend([dist(hull, hd, k).min_distance for k in ks[i0:i1]])
        self.n_exact += len(out)
        return np.array(out)

    def _exact(self, q: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Hull (mesh, for pairs whose hulls overlap at standing) distances of the pair columns ``cols``
        at ``q``, metres."""
        pin = self._pin
        q = np.asarray(q, float)
        key = q.tobytes()
        if key != self._placed:  # the hulls (and meshes, when asked) placed at q once
            pin.forwardKinematics(self.model, self.data, q)
            pin.updateGeometryPlacements(self.model, self.data, self.cm.hull, self.hd)
            self._placed, self._mesh_placed = key, False
        dist = pin.computeDistance
        if self.md is None:  # every pair on hulls
            hull, hd = self.cm.hull, self.hd
            self.n_exact += len(cols)
            return np.array([dist(hull, hd, k).min_distance for k in self.pairs[cols].tolist()])
        direct = self.direct[cols]
        if direct.any() and not self._mesh_placed:
            pin.updateGeometryPlacements(self.model, self.data, self.cm.mesh, self.md)
            self._mesh_placed = True
        hull, mesh, hd, md = self.cm.hull, self.cm.mesh, self.hd, self.md
        out = np.empty(len(cols))
        for i, (k, dr) in enumerate(zip(self.pairs[cols].tolist(), direct.tolist())):
            out[i] = dist(mesh, md, k).min_distance if dr else dist(hull, hd, k).min_distance
        self.n_exact += len(cols)
        return out

    def values(self, q: np.ndarray) -> np.ndarray:
        """``(n_columns,)``: :meth:`distances` of ``q`` and its balance margin (metres)."""
        t = _Table(self, np.asarray(q, float)[None])
        t.refine(np.array([0]), ~t.E[[0]] & (t.V[[0]] < EXACT_BELOW))
        return t.V[0].copy()

    def measure(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(values (n_columns,), exact (n_columns,) bool)`` of one posture, as :class:`KeyCheck` holds them."""
        v = self.values(q)
        return v, np.ones(len(v), bool)

    def distances(self, q: np.ndarray, idx: np.ndarray | None = None) -> np.ndarray:
        """``(n_pairs,)`` metres, a lower bound of each checked pair's distance in posture ``q``
        (hull distances where the spheres are closer than :data:`EXACT_BELOW`), or ``(len(idx),)``:
        of the checked pairs ``idx`` only."""
        d = self.values(q)[:-1]
        return d if idx is None else d[np.asarray(idx)]

    def com_margin(self, q: np.ndarray) -> float:
        """The balance column of ``q``: metres from the centre of mass (on the ground) to the support
        polygon's boundary, positive inside (the validator's criterion)."""
        return float(self._bounds(np.asarray(q, float)[None])[0][0, -1])

    # --- margins -----------------------------------------------------------

    def calibrate(self, postures) -> None:
        """Lower each column's reference value to its smallest in ``postures`` (known-good ones: standing,
        demonstrated key postures) and set the per-column margins from it: a pair that the robot's own
        design or the demonstration keeps a few millimetres apart (a head on its neck, a hand near
        the torso), or a demonstration whose centre of mass comes near the support polygon's edge, is
        held to a share of that value (:data:`REFERENCE_SHARE`), not to the full margin."""
        postures = [np.asarray(q, float) for q in postures]
        if postures:
            t = _Table(self, np.array(postures))
            rows = np.arange(len(postures))
            t.refine(rows, t.V < EXACT_BELOW)
            for v in t.V:
                # A posture that already (nearly) touches says nothing about a safe value: ignored there.
                self.reference = np.where(v >= MIN_REFERENCE, np.minimum(self.reference, v), self.reference)
        ref = np.maximum(self.reference, 0.0)
        full = {"key": self.key_margin, "chord": self.chord_margin, "path": self.path_margin}
        self.margins = {}
        for level in LEVELS:
            m = np.minimum(np.r_[np.full(self.n_pairs, full[level]), BALANCE_MARGINS[level]],
                           REFERENCE_SHARE[level] * ref)
            if not self.balance:
                m[-1] = -np.inf
            self.margins[level] = m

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

    # --- checks ------------------------------------------------------------

    def _above(self, t: _Table, rows: np.ndarray, level: str, mask: np.ndarray | tuple | None = None,
               fail_fast: bool = False, cidx: np.ndarray | None = None) -> np.ndarray:
        """``(len(rows),)`` bool: every (masked) column of each row above its ``level`` margin
        (entries that fail on their sphere bound are measured on hulls first). ``cidx``: ``mask``
        holds only these columns. ``fail_fast``: only whether all rows are is asked: rows are
        measured in order and the first that fails ends the check (it is False; rows after it are
        not measured and reported True). ``mask`` may also be entries ``(seg (E,), col (E,))``: the
        columns ``col[i]`` of row ``rows[seg[i]]``, row-major (:meth:`_above_entries`)."""
        m = self.margins[level]
        if isinstance(mask, tuple):
            seg, col = mask
            return self._above_entries(t, rows, seg, col, m[col], fail_fast)
        if cidx is None:
            mask = np.ones((len(rows), self.n_columns), bool) if mask is None else mask
            values = lambda: t.V[rows]                                       # noqa: E731
        else:
            m = m[cidx]
            values = lambda: t._V[rows[:, None], cidx[None, :]]              # noqa: E731
        low = mask & (values() <= m)
        if not low.any():
            return np.ones(len(rows), bool)
        if not fail_fast:
            if t.refine(rows, low, cidx):
                low = mask & (values() <= m)
            return ~low.any(axis=1)
        out = np.ones(len(rows), bool)
        for r in np.flatnonzero(low.any(axis=1)).tolist():
            t.refine(rows[r:r + 1], low[r:r + 1], cidx)
            v = t.V[rows[r]] if cidx is None else t._V[rows[r], cidx]
            if np.any(low[r] & (v <= m)):
                out[r] = False
                break
        return out

    def _above_entries(self, t: _Table, rows: np.ndarray, seg: np.ndarray, col: np.ndarray, m: np.ndarray,
                       fail_fast: bool = False) -> np.ndarray:
        """``(len(rows),)`` bool: :meth:`_above` for the entries ``(rows[seg[i]], col[i])`` (row-major:
        ``seg`` increasing, columns increasing within a row) against the margins ``m`` ``(E,)``."""
        out = np.ones(len(rows), bool)
        r = rows[seg]
        low = t._V[r, col] <= m
        if not low.any():
            return out
        li = np.flatnonzero(low)
        if not fail_fast:
            if t.refine_entries(r[li], col[li]):
                low[li] = t._V[r[li], col[li]] <= m[li]
            out[seg[low]] = False
            return out
        # Row by row, in order, until one fails.
        cuts = np.flatnonzero(np.diff(seg[li])) + 1
        for part in np.split(li, cuts):
            t.refine_entries(r[part], col[part])
            if np.any(t._V[r[part], col[part]] <= m[part]):
                out[seg[part[0]]] = False
                break
        return out

    def _segments(self, t: _Table, items: np.ndarray, a: np.ndarray, b: np.ndarray, pa: np.ndarray,
                  pb: np.ndarray, level: str, point, n_items: int, travel_of=None, proof_from: int = 0,
                  fail_at_end: bool = False, fail_fast: bool = False,
                  mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Bisect moves level by level: segment ``s`` of item ``items[s]`` runs from table row ``a[s]``
        (position ``pa[s]``) to ``b[s]`` (``pb[s]``, integer positions, ``pb - pa`` a power of 2);
        ``point(items, positions, (seg (E,), k (E,), cidx (c,))) -> (M,)`` table rows of the postures at
        positions in between (only the open columns need measuring: the entries ``(seg[i], cidx[k[i]])``,
        row-major, as :meth:`_bounds` takes them). A segment is clear
        where the travel bound proves every column; the others are split at their middle, each half
        checked for the columns left open; a segment of length 1 left open is accepted when its ends
        are clear. ``travel_of(items, pa, pb) -> (S, n)``: each joint's travel along a segment (default:
        ``|q_b - q_a|``, a straight move). Segments of length ``proof_from`` or less (whose ends keep the
        margin) are also accepted where the travel bound proves them clear of contact (margin 0), and
        with ``fail_at_end`` a segment of length 1 left open fails instead of being accepted.
        ``mask``: ``(len(items), n_columns)`` bool, the columns checked (default: all; the caller has
        the others proven). ``fail_fast``: only whether every item is clear is asked: the first item
        found not clear ends the check (at least one item is then False; the others' answers are
        unfinished).

        Returns ``(clear (n_items,), proven (n_items,))``: proven, every segment proven at the margin
        (not only accepted at its ends). Sound: at a point of a segment a column is at least ``v_a - T_a``
        and at least ``v_b - T_b`` (``T_a``, ``T_b``: the travel bounds from either end, ``T_a + T_b <=
        travel``; ``v``: lower bounds at the ends, hull distances or sphere/slab bounds), so at least
        ``(v_a + v_b - travel) / 2``.

        The open columns are kept as entries (segment, column), not as a ``(segments, columns)`` mask:
        below the first levels a few percent of the mask is set. The arithmetic (the travel bounds as
        one ``(S, n) @ (n, c)`` product per level), the postures measured and the hull queries (and
        their order) are those of the mask form."""
        m_all = self.margins[level]
        clear = np.ones(n_items, bool)
        proven = np.ones(n_items, bool)
        C = self.n_columns
        if mask is None:
            seg = np.repeat(np.arange(len(items)), C)
            col = np.tile(np.arange(C), len(items))
        else:
            seg, col = np.nonzero(np.asarray(mask, bool))
        # The ends keep the margin (each row is checked once: the ends here, then each new middle for
        # the columns its segment left open).
        ends_ok = self._above(t, a, level, (seg, col), fail_fast)
        if not fail_fast or ends_ok.all():
            ends_ok &= self._above(t, b, level, (seg, col), fail_fast)
        clear[items[~ends_ok]] = False
        if fail_fast and not clear.all():
            return clear, proven & clear

        # Open entries: segment ``seg`` (increasing), column ``cidx[k]``; ``cidx``, the columns still open
        # somewhere (a column closed for every segment never opens again: each level's entries are a
        # subset of the last's).
        def narrow(cidx: np.ndarray, k: np.ndarray, lev: np.ndarray) -> tuple:
            """Drop the columns no segment has open any more (``lev``: their levers)."""
            alive = np.bincount(k, minlength=len(cidx)) > 0
            if alive.all():
                return cidx, k, lev
            cidx = cidx[alive]
            return cidx, (np.cumsum(alive) - 1)[k], self.levers[cidx]

        def any_of(flags: np.ndarray, n: int) -> np.ndarray:
            """Per segment, whether any of its entries is flagged."""
            out = np.zeros(n, bool)
            out[seg[flags]] = True
            return out

        cidx, k, lev = narrow(np.arange(C), col, self.levers)
        cat = np.concatenate
        while len(items):
            S = len(items)
            TQ, TV = t._Q, t._V                              # the table's arrays (rows a, b < t.n)
            dq = np.abs(TQ[b] - TQ[a]) if travel_of is None else travel_of(items, pa, pb)
            travel = (dq @ lev.T)[seg, k]                                                 # (E,)
            ce = cidx[k]
            ra, rb = a[seg], b[seg]
            m2 = 2 * m_all[ce]
            Va, Vb = TV[ra, ce], TV[rb, ce]
            open_ = Va + Vb - travel <= m2
            if open_.any():
                # Sphere bounds at the ends leave these open: measure them on hulls, then decide again.
                wa, wb = open_ & (Va < EXACT_BELOW), open_ & (Vb < EXACT_BELOW)
                changed = t.refine_entries(ra[wa], ce[wa])
                changed |= t.refine_entries(rb[wb], ce[wb])
                if changed:
                    Va, Vb = TV[ra, ce], TV[rb, ce]
                    open_ = Va + Vb - travel <= m2
            short = (pb - pa) <= proof_from
            if short.any():
                # Short segments: the margin holds at their (measured) ends; between them, no contact.
                at_zero = open_ & (Va + Vb - travel <= 0.0)
                loose = short & any_of(open_, S) & ~any_of(at_zero, S)
                proven[items[loose]] = False
                open_ = np.where(short[seg], at_zero, open_)
            keep = any_of(open_, S) & clear[items]
            last = keep & (pb - pa <= 1)
            if not keep.any():
                break
            if fail_at_end:
                clear[items[last]] = False
                if fail_fast and last.any():
                    return clear, proven & clear
            proven[items[last]] = False
            keep &= ~last & clear[items]
            if not keep.any():
                break
            stay = open_ & keep[seg]
            seg, k = (np.cumsum(keep) - 1)[seg[stay]], k[stay]
            items, a, b, pa, pb = items[keep], a[keep], b[keep], pa[keep], pb[keep]
            cidx, k, lev = narrow(cidx, k, lev)
            pm = (pa + pb) // 2
            mid = point(items, pm, (seg, k, cidx))
            clear[items[~self._above(t, mid, level, (seg, cidx[k]), fail_fast)]] = False
            if fail_fast and not clear.all():
                return clear, proven & clear
            S = len(items)
            items = cat((items, items))
            a, b = cat((a, mid)), cat((mid, b))
            pa, pb = cat((pa, pm)), cat((pm, pb))
            seg, k = cat((seg, seg + S)), cat((k, k))
        return clear, proven & clear

    def check_chords(self, t: _Table, a: np.ndarray, b: np.ndarray, level: str = "chord",
                     depth: int = CHORD_DEPTH, fail_fast: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Straight moves between table rows ``a[i]`` and ``b[i]``: ``(clear, proven)`` per move
        (:meth:`_segments`).

        ``depth`` levels of bisection at the margin; below them (segments of ``2**-depth`` of the move),
        a segment whose ends keep the margin must be proven clear of contact by the travel bound,
        bisected for at most :data:`CHORD_CONTACT_DEPTH` more levels, else the move is not clear."""
        a, b = np.asarray(a, np.int64), np.asarray(b, np.int64)
        q0, q1 = t.Q[a].copy(), t.Q[b].copy()
        full = 2 ** (int(depth) + CHORD_CONTACT_DEPTH)
        coarse = 2 ** CHORD_CONTACT_DEPTH                    # grid step of the margin levels
        # Moves the travel bound alone does not prove need their samples: all of them, in one batch.
        dq0 = np.abs(q1 - q0)
        travel = dq0 @ self.levers.T
        m = self.margins[level]
        open0 = t.V[a] + t.V[b] - travel <= 2 * m
        needs = np.flatnonzero(open0.any(axis=1))
        grid = np.full((len(a), full + 1), -1, dtype=np.int64)
        grid[:, 0], grid[:, full] = a, b
        if len(needs) and full > coarse:
            pos = np.arange(coarse, full, coarse)
            u = pos / full
            pts = q0[needs, None, :] + u[None, :, None] * (q1 - q0)[needs, None, :]
            # Only the columns these moves leave open can be open in their bisection (the ends' values
            # only grow, a segment's open columns are its parent's): the others are not computed.
            grid[np.ix_(needs, pos)] = t.add(pts.reshape(-1, q0.shape[1]),
                                             cols=np.repeat(open0[needs], len(pos), axis=0)
                                             ).reshape(len(needs), len(pos))

        def point(items, pos, entries):
            rows = grid[items, pos]
            if np.any(rows < 0):  # not sampled in advance (below the margin levels): now, the open columns
                miss = rows < 0
                u = (pos[miss] / full)[:, None]
                it = items[miss]
                seg, k, cidx = entries
                sel = miss[seg]
                rows[miss] = t.add(q0[it] + u * (q1[it] - q0[it]),
                                   cols=((np.cumsum(miss) - 1)[seg[sel]], k[sel], cidx))
                grid[it, pos[miss]] = rows[miss]
            return rows

        n = len(a)
        return self._segments(t, np.arange(n), a, b, np.zeros(n, np.int64), np.full(n, full, np.int64),
                              level, point, n, proof_from=coarse, fail_at_end=True, fail_fast=fail_fast)

    def check_visit(self, q: np.ndarray, prev: tuple | None, key_level: str = "key") -> KeyCheck | None:
        """A visit's key postures ``q`` ``(m, n)``: every one above the ``key_level`` margins, every
        move between consecutive ones and from ``prev`` (``(posture (n,), values, exact)`` of the key
        posture before, or None) clear at the chord margins. A :class:`KeyCheck`, or None when not."""
        q = np.asarray(q, float)
        t = _Table(self, q)
        keys = np.arange(len(q))
        if not self._above(t, keys, key_level, fail_fast=True).all():
            return None
        a, b = list(keys[:-1]), list(keys[1:])
        if prev is not None:
            p = t.add(np.asarray(prev[0], float)[None], np.asarray(prev[1])[None], np.asarray(prev[2])[None])
            a, b = [int(p[0])] + a, [0] + b
        if a:
            clear, proven = self.check_chords(t, np.array(a), np.array(b), fail_fast=True)
            if not clear.all():
                return None
        else:
            proven = np.zeros(0, bool)
        into = np.zeros(len(q), bool)
        into[len(q) - len(proven):] = proven
        return KeyCheck(values=t.V[keys].copy(), exact=t.E[keys].copy(), proven=into)

    def moves_clear(self, q0: np.ndarray, v0: np.ndarray, e0: np.ndarray, q1: np.ndarray, v1: np.ndarray,
                    e1: np.ndarray, level: str = "chord") -> np.ndarray:
        """``(m,)`` bool: the straight moves ``q0[i] -> q1[i]`` (``(m, n)`` postures with their values and
        exact flags already known, as :class:`KeyCheck` holds them) keep the ``level`` margins
        (:meth:`check_chords`)."""
        t = _Table(self)
        a = t.add(q0, v0, e0)
        b = t.add(q1, v1, e1)
        return self.check_chords(t, a, b, level)[0]

    # --- compatibility: one posture, one chord -------------------------------

    def posture_clear(self, q: np.ndarray, level: str = "key") -> tuple[bool, np.ndarray]:
        """``(clear, distances)``: every pair (and the balance margin) above its ``level`` margin."""
        v = self.values(q)
        return bool(np.all(v > self.margins[level])), v[:-1]

    def chord_clear(self, q0: np.ndarray, d0: np.ndarray | None, q1: np.ndarray, d1: np.ndarray | None,
                    level: str = "chord", depth: int = CHORD_DEPTH) -> bool:
        """Whether the straight move ``q0 -> q1`` keeps every column above its ``level`` margin
        (``d0``, ``d1``: ignored, the ends are measured)."""
        t = _Table(self, np.array([q0, q1], float))
        return bool(self.check_chords(t, np.array([0]), np.array([1]), level, depth, fail_fast=True)[0][0])

    # --- the played curve ----------------------------------------------------

    def _spline(self, s: np.ndarray, qc: np.ndarray, mv: np.ndarray):
        """The :class:`~mscript.timing.pathtime.QuinticPath` of the moving joints ``mv`` through ``qc``
        ``(m, n)`` rad (inside the limits) at ``s`` ``(m,)`` s from 0, within the limits, as
        :meth:`path_clear` checks it. The last one is kept: generation's insertion rounds first check
        again, on the same key frames, the intervals the redraw rounds left them (the same path)."""
        from mscript.timing.pathtime import QuinticPath

        y = qc[:, mv]
        key = (s.tobytes(), y.tobytes(), mv.tobytes(), y.shape)
        last = self._last_spline
        if last is not None and last[0] == key:
            return last[1]
        path = QuinticPath(s, y, self.q_min[mv], self.q_max[mv])
        self._last_spline = (key, path)
        return path

    def path_clear(self, times: np.ndarray, postures: np.ndarray, keys: KeyCheck | None = None,
                   only: np.ndarray | None = None) -> np.ndarray:
        """``(m,)`` int, the key intervals ``i`` (from key frame ``i`` to ``i + 1``) along which the spline
        the timing stage plays through ``postures`` at ``times`` comes closer than the path margins
        (a pair's, or the balance margin); ``only``: check just these intervals. ``keys``: the key
        postures' values (:class:`KeyCheck`), for all ``postures``; None: measured, nothing certified.

        **Certified columns** (no forward kinematics; proof in the module docs): along the chord
        between key postures ``i`` and ``i + 1`` each column is at least ``L_c = (v_i + v_i+1 -
        travel_c) / 2`` (``v``: the keys' values in ``keys``). The spline differs from the chord at the same
        parameter by at most ``dev_j`` per joint (:func:`spline_deviation`, plus how far clipping to
        the limits moved the interval's end postures), and moving a posture by ``dq`` changes a column
        by at most ``lever[c] . |dq|``. So the spline keeps column ``c`` above ``L_c - lever[c] . dev``:
        where that exceeds the path margin the column is proven along the whole interval. Intervals
        with every column proven are clear; the others are sampled (:data:`PATH_SAMPLES` points) and
        bisected for their unproven columns only (a proven column cannot fail there: its hull
        distance at any point of the curve is above the bound). On the 60 s dance this proves ~70% of
        the columns but rarely a whole interval (~1%): for the near pairs (the torso against the arm
        links) ``lever . dev`` is ~7 cm, against chord bounds of ~2 cm."""
        times = np.asarray(times, float)
        q = np.asarray(postures, float)
        if len(times) < 2:
            return np.zeros(0, dtype=np.int64)
        qc = np.clip(q, self.q_min, self.q_max)
        # The spline of a joint that holds still is that constant (exactly): only the others are splined.
        mv = np.flatnonzero(np.ptp(qc, axis=0) > 0)
        path = self._spline(times - times[0], qc, mv)
        h = np.diff(times)
        idx = np.arange(len(h)) if only is None else np.unique(np.clip(np.asarray(only, np.int64), 0, len(h) - 1))
        if keys is not None and len(idx):
            # Along the straight move between the (unclipped) key postures every column is at least
            # (v_i + v_i+1 - travel) / 2 (the travel bound from either end); the clipped keys' chord is
            # within the larger clip of its ends of it.
            v = np.asarray(keys.values, float)
            cert = 0.5 * (v[idx] + v[idx + 1] - np.abs(q[idx + 1] - q[idx]) @ self.levers.T)
            moved = np.abs(qc - q)
            dev = np.maximum(moved[idx], moved[idx + 1])
            dev[:, mv] += spline_deviation(path, times[idx] - times[0], h[idx], qc[idx][:, mv], qc[idx + 1][:, mv])
            done = cert - dev @ self.levers.T > self.margins["path"][None, :]          # (I, C)
        else:
            done = np.zeros((len(idx), self.n_columns), bool)
        easy = done.all(axis=1)
        hard = idx[~easy]
        if not len(hard):
            return np.zeros(0, dtype=np.int64)
        # Room for the key postures and, per interval checked, its samples (the bisection rarely needs
        # more: ~9 per interval on the 60 s dance).
        t = _Table(self, capacity=len(qc) + PATH_SAMPLES * len(hard))
        rows = t.add(qc) if keys is None else t.add(qc, keys.values, keys.exact)
        u = np.linspace(0.0, 1.0, PATH_SAMPLES + 1)
        s = times[hard, None] - times[0] + h[hard, None] * u[None, :]               # (H, S+1)
        hv = np.broadcast_to(qc[0], (len(hard), len(u), qc.shape[1])).copy()         # (H, S+1, n)
        hv[:, :, mv] = np.asarray(path(s.ravel(), 0)).reshape(len(hard), len(u), len(mv))
        sub = 2 ** PATH_SUBDEPTH
        full = PATH_SAMPLES * sub

        def point(items, pos, entries):
            k, r = pos // sub, (pos % sub) / sub
            lo = hv[items, k]
            hi = hv[items, np.minimum(k + 1, PATH_SAMPLES)]
            return t.add(lo + r[:, None] * (hi - lo), cols=entries)

        # Each joint's travel along the sampled curve (the polyline through the samples), per position.
        step = np.abs(np.diff(hv, axis=1))                                           # (H, S, n)
        cum = np.concatenate([np.zeros((len(hv), 1, hv.shape[2])), np.cumsum(step, axis=1)], axis=1)

        def travel_of(items, pa, pb):
            def at(pos):
                k, r = pos // sub, (pos % sub) / sub
                kk = np.minimum(k, PATH_SAMPLES - 1)
                return cum[items, k] + np.where(k < PATH_SAMPLES, r, 0.0)[:, None] * step[items, kk]
            return at(pb) - at(pa)

        n = len(hard)
        clear, _ = self._segments(t, np.arange(n), rows[hard], rows[hard + 1], np.zeros(n, np.int64),
                                     np.full(n, full, np.int64), "path", point, n, travel_of,
                                     mask=~done[~easy])
        return np.asarray(hard[~clear], dtype=np.int64)


#: Pieces per key interval on which :func:`spline_deviation` takes the Bernstein hull.
DEVIATION_PIECES = 8
#: rad added to every deviation bound for floating-point rounding (the arithmetic errs by ~1e-13 rad).
DEVIATION_ROUNDING = 1e-9


def _deviation_matrices(pieces: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(nodes (6,), W (pieces, 6, 6), U (pieces, 6))``: a quintic ``f`` on ``[0, 1]`` with values ``y``
    at ``nodes`` (Chebyshev points, inside the interval) has, on piece ``p`` (``[p/P, (p+1)/P]``),
    Bernstein coefficients ``W[p] @ y``; a line ``a + u (b - a)`` has ``a + U[p, r] (b - a)``."""
    from math import comb

    k = np.arange(6)
    nodes = 0.5 * (1.0 - np.cos((2 * k + 1) * np.pi / 12))
    Vinv = np.linalg.inv(nodes[:, None] ** k[None, :])                       # values -> power coefficients
    B = np.array([[comb(r, i) / comb(5, i) if i <= r else 0.0 for i in range(6)] for r in range(6)])
    W = np.empty((pieces, 6, 6))
    for p in range(pieces):
        # g(w) = f((p + w) / P): power coefficients of g from those of f
        G = np.array([[comb(j, i) * float(p) ** (j - i) / float(pieces) ** j if i <= j else 0.0 for j in range(6)]
                      for i in range(6)])
        W[p] = B @ G @ Vinv
    U = (np.arange(pieces)[:, None] + k[None, :] / 5.0) / pieces
    return nodes, W, U


_DEVIATION = _deviation_matrices(DEVIATION_PIECES)


def spline_deviation(path, s0: np.ndarray, h: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(I, n)`` rad: per interval and joint, an upper bound of ``max_u |path(s0 + u h) - (a + u (b - a))|``
    over ``u`` in ``[0, 1]``: how far the played curve leaves the chord from ``a`` to ``b`` ``(I, n)``
    (at the same parameter). ``path``: a :class:`mscript.timing.pathtime.QuinticPath` (a polynomial of
    degree at most 5 on each interval ``[s0, s0 + h]`` of its knots); ``s0``, ``h`` ``(I,)``.

    Exact, not sampled: the difference of the interval's quintic and the line is a quintic; it is
    recovered from the path's values at 6 points inside the interval (interpolation of a quintic at
    6 points is exact), written in the Bernstein basis on :data:`DEVIATION_PIECES` equal pieces,
    and on each piece the curve lies in the range of its Bernstein coefficients (convex hull
    property), so the largest coefficient magnitude bounds it (the bound's excess over the true
    maximum falls with the square of the piece width). Plus :data:`DEVIATION_ROUNDING`."""
    nodes, W, U = _DEVIATION
    s0, h = np.asarray(s0, float), np.asarray(h, float)
    a, b = np.asarray(a, float), np.asarray(b, float)
    if not len(s0):
        return np.zeros((0, a.shape[1] if a.ndim == 2 else 0))
    s = s0[:, None] + h[:, None] * nodes[None, :]                                 # (I, 6)
    y = np.asarray(path(s.ravel(), 0)).reshape(len(s0), 6, -1)                   # (I, 6, n)
    coef = np.matmul(W.reshape(-1, 6), y)                                         # (I, P * 6, n)
    coef -= a[:, None, :]
    coef -= U.reshape(-1)[None, :, None] * (b - a)[:, None, :]
    return np.abs(coef).max(axis=1) + DEVIATION_ROUNDING
