"""Kinematic analysis (paper section 3.2): normalized targets to robot joint angles.

Each arm is solved on its own reduced Pinocchio model (only that arm's joints;
everything else locked at the standing posture), so forward kinematics and
Jacobians are cheap. Per frame the targets are

* the wrist position, paper eq. 4: the robot's shoulder (at standing) plus the
  normalized wrist times the robot's arm length, with body-frame axes mapped
  onto the robot's body frame (forward, left, up) at standing;
* the elbow direction, the unit vector shoulder -> elbow.

A damped least-squares (Levenberg-Marquardt) step on the stacked residual
``[(p* - p) / L ; w (u* - u)]`` is iterated a few times, warm-started from the
previous frame, every iterate clipped to the joint limits: the *ideal* path,
which ignores the robot's velocity limits. The first frame, which has no
previous one, is solved carefully from several starts.

The output is the *best step-bounded path* (:mod:`mscript.retarget.bounded`):
the path minimizing the wrist/elbow (and keep-out) residual plus a small pull
to the ideal path and a smoothness penalty on its second differences, subject
to the joint limits and to ``|q[t+1] - q[t]| <= velocity limit x frame time``
per joint: Levenberg-Marquardt over the whole clip, each round a banded convex
QP solved by an interior-point method on windows around the frames that need
it (see :func:`_solve_arm`). Unlike a causal rate limiter it does not lag: it
starts moving early and spreads the unavoidable error over both sides of a
fast stroke.

Head and torso follow the demonstrator's orientation by a linear map: the
rotation vector of the relative rotation is projected onto the joint axes
(least squares), clipped to the limits, then made step-bounded the same way
(plain least squares per joint).

Forward kinematics of the result gives the per-frame tracking errors.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from types import MappingProxyType
from typing import Callable, Mapping, Sequence

import numpy as np
import pinocchio as pin

from mscript.errors import MscriptError, RobotError, did_you_mean
from mscript.retarget.bounded import MARGIN, _runs, best_bounded_path, bounded_windows
from mscript.retarget.normalize import LimbTargets
from mscript.robots.model import Robot, clearances
from mscript.robots.profile import LIMBS

__all__ = ["RetargetOptions", "JointPath", "ArmProblem", "arm_problem", "solve", "BOUND_POSITION", "BOUND_VELOCITY",
           "keepout_volumes", "keepout_clearance", "KeepoutWarning", "KEEPOUT_WEIGHT"]

#: Codes in :attr:`JointPath.bound`.
BOUND_FREE, BOUND_POSITION, BOUND_VELOCITY = 0, 1, 2

Progress = Callable[[int, int], None]

#: ``mu`` in the bounded path's metric ``J^T J + mu I`` (see :func:`solve_arm`): how much a
#: joint's deviation from the ideal path costs beyond what it does to the wrist and elbow.
BOUND_REGULARIZATION = 1e-3

#: Weight of a keep-out row (see :meth:`ArmProblem.augmented`): a control point ``x`` metres
#: too close to a keep-out volume costs like a wrist ``KEEPOUT_WEIGHT * x`` off target (both
#: as fractions of the arm length), so the equilibrium against a target pull of ``e`` is about
#: ``e / KEEPOUT_WEIGHT^2`` arm lengths inside the margin (0.3 -> 0.3 mm on a 0.4 m arm).
KEEPOUT_WEIGHT = 30.0

#: The ideal path is re-solved with the keep-out rows on frames where a control point is
#: closer than margin + this (metres) to a volume.
KEEPOUT_BUFFER = 0.0

#: Entering a run of frames near a volume, the re-solve from the frame's own posture
#: replaces the one continued from the previous frame only below this cost ratio.
KEEPOUT_SWITCH = 0.5

#: Metres outside the margin within which a point's keep-out row enters the bounded path's
#: linearization (a point resting against a volume has a zero one-sided row).
KEEPOUT_NEAR = 0.005

#: The ideal path's per-frame steps are damped toward the previous frame with this weight
#: (as ``|q - q_prev|^2`` against the residual's ``|r|^2``).
PREVIOUS_WEIGHT = 1e-3

#: ... and toward the standing posture with this weight: where the targets leave a joint
#: free (the upper-arm yaw of a straight arm), it tends to standing's value, not to a limit.
POSTURE_WEIGHT = 1e-3

#: Ideal-path residual cost (``|r|^2``) above which a frame is optimized even if its steps are
#: within the bound (the ideal path is stuck there: ~5% of the arm length or ~10 deg).
_STUCK = 0.05 ** 2


@dataclass(frozen=True)
class RetargetOptions:
    """How the IK trades accuracy for speed. Part of the cache key.

    Attributes:
        elbow_weight: weight of the elbow-direction residual (unit vector,
            about radians) against the wrist residual (fraction of arm length).
        damping: Levenberg-Marquardt damping added to ``J^T J`` (dimensionless).
        iterations: most damped least-squares steps per frame.
        tolerance: stop a frame's iterations when the step is below this, rad.
        first_frame_iterations: steps per start on the first frame.
        first_frame_starts: random starts on the first frame (besides standing).
        velocity_scale: fraction of each joint's velocity limit a frame may use.
        seed: for the first frame's random starts.
    """

    elbow_weight: float = 0.3
    damping: float = 1e-3
    iterations: int = 3
    tolerance: float = 3e-3
    first_frame_iterations: int = 30
    first_frame_starts: int = 8
    velocity_scale: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not (self.elbow_weight >= 0 and self.damping > 0 and self.iterations >= 1
                and 0 < self.velocity_scale <= 1 and self.first_frame_iterations >= 1
                and self.first_frame_starts >= 0):
            raise MscriptError(f"invalid retarget options: {self}")

    def key(self) -> str:
        """A stable text form for cache keys."""
        return repr(sorted(dataclasses.asdict(self).items()))


# JointPath (the result type) lives in mscript.retarget.path, so that loading a cached
# path does not import the solver; re-exported here.
from mscript.retarget.path import JointPath  # noqa: E402,F401


# --------------------------------------------------------------------------- arms


@dataclass(frozen=True, eq=False)
class ArmProblem:
    """One arm as a small IK problem on a reduced model.

    The residual of arm angles ``q`` against a wrist target ``p*`` and an
    elbow direction ``u*`` is ``[(p* - p(q)) / L ; w (e* - e(q)) / L_u]``
    where ``e* = shoulder + u* L_u`` is the elbow point the direction implies
    (L: arm length, L_u: upper arm length); its second half is about
    ``w`` times the elbow direction error in radians.

    Attributes:
        side: ``"left"`` or ``"right"``.
        joints: ``(k,)`` indices into the robot's joints, in reduced-model order.
        model, data: the reduced Pinocchio model (only this arm's joints) and
            its workspace (mutated by solving: not shared between threads).
        frames: Pinocchio frame ids of shoulder, elbow, wrist in ``model``.
        lower, upper, velocity: ``(k,)`` rad, rad, rad/s.
        shoulder: ``(3,)`` shoulder position at standing, base frame, metres.
        axes: ``(3, 3)`` robot body frame at standing (columns forward, left, up).
        length: upper + lower arm length, metres.
        upper_length: upper arm length, metres.
        standing: ``(k,)`` standing angles, rad.
        cp_frames: Pinocchio frame ids in ``model`` of the arm's keep-out control
            points (frames added at the profile's points); empty without ``[keepout]``.
        cp_radius: ``(P,)`` their radii, metres.
        vol_a, vol_b: ``(V, 3)`` keep-out capsule end points at standing, base frame, metres.
        vol_radius: ``(V,)`` metres.
        margin: metres a control point sphere keeps from every volume.
    """

    side: str
    joints: tuple[int, ...]
    model: pin.Model
    data: pin.Data
    frames: tuple[int, int, int]
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    shoulder: np.ndarray
    axes: np.ndarray
    length: float
    upper_length: float
    standing: np.ndarray
    cp_frames: tuple[int, ...] = ()
    cp_radius: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    vol_a: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    vol_b: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    vol_radius: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    margin: float = 0.0

    @property
    def n_rows(self) -> int:
        """Residual rows: wrist (3), elbow (3), one per control point."""
        return 6 + len(self.cp_frames)

    def control_points(self, q: np.ndarray) -> np.ndarray:
        """``(P, 3)`` control point centres (base frame, m) for arm angles ``q``."""
        pin.framesForwardKinematics(self.model, self.data, q)
        oMf = self.data.oMf
        return np.array([oMf[f].translation for f in self.cp_frames]).reshape(-1, 3)

    def clearance(self, points: np.ndarray, vol_a: np.ndarray | None = None,
                  vol_b: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(..., P, V)`` distance between control point and volume surfaces, minus the margin
        (negative: too close), and the unit directions that increase it."""
        va = self.vol_a if vol_a is None else vol_a
        vb = self.vol_b if vol_b is None else vol_b
        c, nrm = clearances(points, self.cp_radius, va, vb, self.vol_radius)
        return c - self.margin, nrm

    def augmented(self, q: np.ndarray, wrist: np.ndarray, elbow_point: np.ndarray, weight: float,
                  vol_a: np.ndarray | None = None, vol_b: np.ndarray | None = None,
                  force: np.ndarray | None = None, within: float = 0.0,
                  segments: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`residual_and_jacobian` plus one keep-out row per control point:
        ``(n_rows,)``, ``(n_rows, k)``.

        A control point's row is ``KEEPOUT_WEIGHT / L`` times how far it is inside the
        margin of its nearest volume (0 when it is clear: a one-sided residual); its
        Jacobian is that volume's outward direction times the point's frame Jacobian.
        ``force`` ``(P,)`` bool: rows kept for those points even when clear (then the row
        is negative: the bounded path's Gauss-Newton rounds keep a row once it was
        needed, so that it does not switch on and off from round to round); ``within``:
        rows also for points less than that many metres outside the margin (a linearization
        for the bounded path must see the volume a point rests against). ``segments``:
        :meth:`segments` of ``vol_a``, ``vol_b``, when the caller has them.
        """
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, q)
        uf, gFJ, LWA = pin.updateFramePlacement, pin.getFrameJacobian, pin.LOCAL_WORLD_ALIGNED
        _, fe, fw = self.frames
        we = weight / self.upper_length
        length = self.length
        n_rows = self.n_rows
        r = np.zeros(n_rows)
        J = np.zeros((n_rows, len(q)))
        r[:3] = (wrist - uf(m, d, fw).translation) / length
        r[3:6] = (elbow_point - uf(m, d, fe).translation) * we
        J[:3] = gFJ(m, d, fw, LWA)[:3] / length
        J[3:6] = gFJ(m, d, fe, LWA)[:3] * we
        cps = self.cp_frames
        if cps:
            va, ab, den = self.segments(vol_a, vol_b) if segments is None else segments
            pts = np.array([uf(m, d, f).translation for f in cps])
            # nearest point of every segment to every control point, (P, V)
            ap = pts[:, None, :] - va
            sc = ((ap * ab).sum(axis=2) / den).clip(0.0, 1.0)
            diff = ap - sc[:, :, None] * ab
            dist = np.sqrt((diff * diff).sum(axis=2))
            c = dist - self.vol_radius - self._cp_offset[:, None]
            j = c.argmin(axis=1)
            ci = c[self._cp_range, j]
            on = ci < within if force is None else (ci < within) | force
            if on.any():
                wk = KEEPOUT_WEIGHT / length
                for i in np.flatnonzero(on):
                    ji = j[i]
                    nrm = diff[i, ji] / max(dist[i, ji], 1e-12)
                    r[6 + i] = -wk * ci[i]
                    J[6 + i] = wk * (nrm @ gFJ(m, d, cps[i], LWA)[:3])
        return r, J

    def segments(self, vol_a: np.ndarray | None = None,
                 vol_b: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Keep-out segments ``(V, 3)`` from ``vol_a`` to ``vol_b`` (None: the standing ones):
        start points, segment vectors and ``(V,)`` squared lengths (at least 1e-18)."""
        if vol_a is None and vol_b is None:
            return self._segments
        va = self.vol_a if vol_a is None else vol_a
        ab = (self.vol_b if vol_b is None else vol_b) - va
        return va, ab, np.maximum((ab * ab).sum(axis=1), 1e-18)

    @functools.cached_property
    def _segments(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The standing volumes' start points, segment vectors and squared lengths."""
        ab = self.vol_b - self.vol_a
        return self.vol_a, ab, np.maximum((ab * ab).sum(axis=1), 1e-18)

    @functools.cached_property
    def _cp_offset(self) -> np.ndarray:
        return self.cp_radius + self.margin

    @functools.cached_property
    def _cp_vol_offset(self) -> np.ndarray:
        """``(P, V)`` what a centre-to-segment distance loses to the radii and the margin."""
        return self.vol_radius[None, :] + self._cp_offset[:, None]

    @functools.cached_property
    def _cp_range(self) -> np.ndarray:
        return np.arange(len(self.cp_frames))

    @functools.cached_property
    def _jit_ko(self) -> tuple:
        """The keep-out constants of the compiled kernels (:mod:`mscript.retarget._jit`):
        ``(P,)`` control point radius + margin, ``(V,)`` volume radii, the row weight."""
        # (writable copies: a read-only array is another type to numba, another compilation)
        return (np.array(self._cp_offset, dtype=float), np.array(self.vol_radius, dtype=float),
                KEEPOUT_WEIGHT / self.length)

    @functools.cached_property
    def _jit_segs(self) -> tuple:
        """The standing segments as the kernels take them: ``(1, V, 3)`` x 2, ``(1, V)``."""
        va, ab, den = self._segments
        return (np.ascontiguousarray(va, dtype=float)[None], np.ascontiguousarray(ab, dtype=float)[None],
                np.ascontiguousarray(den, dtype=float)[None])

    def _segs_of(self, volumes, rows=None) -> tuple[tuple, bool]:
        """Keep-out segments for the kernels: the standing ones (``volumes`` None), else those of
        per-frame end points ``volumes`` ``(n, V, 3)`` x 2 at ``rows`` (None: all ``n``, the
        result then kept for the next call with the same ``volumes``); and whether per frame."""
        if volumes is None or not self.cp_frames:
            return self._jit_segs, False
        if rows is None:
            hit = _SEGS_MEMO.get("last")
            if hit is not None and hit[0] is volumes:
                return hit[1], True
        va, vb = volumes
        if rows is not None:
            va, vb = va[rows], vb[rows]
        va = np.ascontiguousarray(va, dtype=float)
        ab = np.ascontiguousarray(vb - va)
        segs = (va, ab, np.maximum(_dot3(ab, ab), 1e-18))
        if rows is None:
            _SEGS_MEMO["last"] = (volumes, segs)
        return segs, True

    @functools.cached_property
    def chain(self) -> "_Chain":
        """The reduced model as arrays, for kinematics vectorized over frames."""
        return _chain(self)

    def targets(self, targets: LimbTargets) -> tuple[np.ndarray, np.ndarray]:
        """Paper eq. 4: ``(n, 3)`` wrist positions (base frame, m) and ``(n, 3)`` unit elbow directions."""
        arm = targets.arms[self.side]
        wrist = self.shoulder + (arm.wrist * self.length) @ self.axes.T
        elbow = arm.elbow_direction @ self.axes.T
        return wrist, elbow

    def elbow_points(self, elbow: np.ndarray) -> np.ndarray:
        """``(..., 3)`` elbow target points (base frame, m) for unit directions ``elbow``."""
        return self.shoulder + elbow * self.upper_length

    def points(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Shoulder, elbow, wrist positions (base frame, m) for arm angles ``q`` ``(k,)``."""
        pin.framesForwardKinematics(self.model, self.data, q)
        oMf = self.data.oMf
        return tuple(oMf[f].translation.copy() for f in self.frames)  # type: ignore[return-value]

    def residual(self, q: np.ndarray, wrist: np.ndarray, elbow_point: np.ndarray, weight: float) -> np.ndarray:
        """``(6,)`` residual for one frame (see the class docstring)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        oMf = self.data.oMf
        return np.concatenate(((wrist - oMf[self.frames[2]].translation) / self.length,
                               (elbow_point - oMf[self.frames[1]].translation) * (weight / self.upper_length)))

    def residual_and_jacobian(self, q: np.ndarray, wrist: np.ndarray, elbow_point: np.ndarray,
                              weight: float) -> tuple[np.ndarray, np.ndarray]:
        """``(6,)`` residual and ``(6, k)`` Jacobian of the *modelled* points (``d(-residual)/dq``)."""
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        oMf = d.oMf
        _, fe, fw = self.frames
        we = weight / self.upper_length
        r = np.concatenate(((wrist - oMf[fw].translation) / self.length, (elbow_point - oMf[fe].translation) * we))
        J = np.vstack((pin.getFrameJacobian(m, d, fw, pin.LOCAL_WORLD_ALIGNED)[:3] / self.length,
                       pin.getFrameJacobian(m, d, fe, pin.LOCAL_WORLD_ALIGNED)[:3] * we))
        return r, J


#: The last per-frame keep-out segments :meth:`ArmProblem._segs_of` computed, with the
#: ``volumes`` tuple they came from (one entry: a solve uses one ``volumes`` for both arms).
_SEGS_MEMO: dict[str, tuple] = {}

#: In-process cache of reduced arm models: (urdf, profile bytes, side, standing/limits) -> ArmProblem.
_ARM_CACHE: dict[tuple[str, bytes, str, bytes], ArmProblem] = {}


def arm_problem(robot: Robot, side: str) -> ArmProblem:
    """The reduced model for one arm of ``robot`` (built once per process).

    The returned problem's ``data`` is a shared workspace: do not solve the
    same robot from two threads at once.
    """
    key = (str(robot.urdf_path), robot.profile.text + (b"" if robot.keepout is not None else b"#no keepout"), side,
           b"".join(np.asarray(a).tobytes() for a in (robot.standing_q, robot.lower, robot.upper, robot.velocity)))
    problem = _ARM_CACHE.get(key)
    if problem is None:
        problem = _ARM_CACHE[key] = _build_arm_problem(robot, side)
    return problem


def _build_arm_problem(robot: Robot, side: str) -> ArmProblem:
    model = robot.model
    limb = f"{side}_arm"
    arm = sorted(robot.limbs[limb])
    keep_names = {robot.joint_names[i] for i in arm}
    lock = [j for j in range(1, model.njoints) if model.names[j] not in keep_names]
    reduced = pin.buildReducedModel(model, lock, np.asarray(robot.standing_q))
    frames = []
    for role in ("shoulder", "elbow", "wrist"):
        name = robot.frame_names[f"{side}_{role}"]
        frames.append(reduced.getFrameId(name))
    ro = lambda a: _ro(np.array(a, dtype=float))  # noqa: E731
    keep: dict = {}
    ko = robot.keepout
    if ko is not None:
        cps = []
        for name, fid, at in zip(ko.point_names[side], ko.point_frames[side], ko.point_at[side]):
            rf = reduced.getFrameId(model.frames[int(fid)].name)
            fr = reduced.frames[rf]
            placement = fr.placement * pin.SE3(np.eye(3), np.asarray(at, dtype=float))
            cps.append(reduced.addFrame(pin.Frame(f"keepout_{side}_{name}", fr.parentJoint, rf, placement,
                                                  pin.FrameType.OP_FRAME)))
        va, vb = _volumes_at(robot, np.asarray(robot.standing_q, dtype=float))
        keep = dict(cp_frames=tuple(int(f) for f in cps), cp_radius=ro(ko.point_radius[side]),
                    vol_a=ro(va), vol_b=ro(vb), vol_radius=ro(ko.volume_radius), margin=float(ko.margin))
    return ArmProblem(
        side=side, joints=tuple(arm), model=reduced, data=reduced.createData(), frames=tuple(frames),
        lower=ro(robot.lower[arm]), upper=ro(robot.upper[arm]), velocity=ro(robot.velocity[arm]),
        shoulder=ro(robot.shoulders[side]), axes=ro(robot.body_axes), length=robot.arm_length(side),
        upper_length=robot.arm_lengths[side][0], standing=ro(robot.standing_q[arm]), **keep,
    )


def _volumes_at(robot: Robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(V, 3)`` keep-out segment end points (base frame) for the full configuration ``q``."""
    model = robot.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    return robot.keepout.volumes_world(model, data)


def _arm_root(robot: Robot) -> int:
    """The joint the arms hang from (parent of the first arm joint)."""
    model = robot.model
    first = min(model.getJointId(robot.joint_names[i]) for i in robot.limbs["left_arm"])
    return int(model.parents[first])


def keepout_volumes(robot: Robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Per frame keep-out segment end points ``(n, V, 3)`` in the arms' reduced-model frame
    (the base frame with the arms' root link at standing), for full configurations ``q``
    ``(n, nq)`` in which head and torso may move (arm joints are ignored); None if every
    frame gives the standing volumes (then :attr:`ArmProblem.vol_a` / ``vol_b`` hold).

    The arm models lock everything but the arm at standing, so a volume on a link that
    moves relative to the arms' root (torso joints move the pelvis and thighs relative to
    the chest, head joints move the head) is brought into that frame:
    ``T_root(standing) T_root(q)^-1 oMf(q)``.
    """
    ko = robot.keepout
    model = robot.model
    arms = list(robot.limbs["left_arm"]) + list(robot.limbs["right_arm"])
    other = np.ones(robot.n_joints, dtype=bool)
    other[arms] = False
    q = np.asarray(q, dtype=float)
    std = np.asarray(robot.standing_q, dtype=float)
    if ko is None or not len(q) or np.all(q[:, other] == std[other]):
        return None
    data = model.createData()
    root = _arm_root(robot)
    pin.forwardKinematics(model, data, std)
    T0 = data.oMi[root].copy()
    joints = sorted({int(model.frames[int(f)].parentJoint) for f in ko.volume_frames})
    # volume end points in their parent joints' frames
    local_a = np.empty_like(ko.volume_a)
    local_b = np.empty_like(ko.volume_b)
    vj = np.empty(len(ko.volume_frames), dtype=int)
    for v, f in enumerate(ko.volume_frames):
        fr = model.frames[int(f)]
        local_a[v] = fr.placement.act(ko.volume_a[v])
        local_b[v] = fr.placement.act(ko.volume_b[v])
        vj[v] = joints.index(int(fr.parentJoint))
    n = len(q)
    js = [root, *joints]
    qf = np.where(other, q, std)                                      # arm joints at standing
    placed = _joint_placements(model, qf, js)
    if placed is not None:
        R, t = placed
    else:                                                             # a joint type the arrays lack
        R = np.empty((n, len(js), 3, 3))
        t = np.empty((n, len(js), 3))
        key = q[:, other]
        qi = std.copy()
        oMi = data.oMi
        for i in range(n):
            if i and np.array_equal(key[i], key[i - 1]):
                R[i], t[i] = R[i - 1], t[i - 1]
                continue
            qi[other] = key[i]
            pin.forwardKinematics(model, data, qi)
            for c, j in enumerate(js):
                M = oMi[j]
                R[i, c], t[i, c] = M.rotation, M.translation
    # T0 T_root^-1 T_j per frame (compiled: a few 3x3 products per frame and volume)
    a = np.empty((n, len(vj), 3))
    b = np.empty((n, len(vj), 3))
    c = np.ascontiguousarray
    _jit().volume_points(c(T0.rotation), c(T0.translation), c(R[:, 0]), c(t[:, 0]), c(R[:, 1:]), c(t[:, 1:]),
                         vj.astype(np.intp), c(local_a, dtype=float), c(local_b, dtype=float), a, b)
    return a, b


_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}


def _joint_placements(model: pin.Model, q: np.ndarray, joints: Sequence[int]) -> tuple[np.ndarray, np.ndarray] | None:
    """World rotations ``(n, J, 3, 3)`` and origins ``(n, J, 3)`` of ``joints`` for ``(n, nq)``
    configurations ``q``: :func:`pinocchio.forwardKinematics`, vectorized over the
    configurations (the joints' ancestors must be 1-DoF revolute joints; otherwise None)."""
    need: set[int] = set()
    for j in joints:
        while j > 0:
            need.add(int(j))
            j = int(model.parents[j])
    n = len(q)
    R: dict[int, np.ndarray] = {0: np.broadcast_to(np.eye(3), (n, 3, 3))}
    P: dict[int, np.ndarray] = {0: np.zeros((n, 3))}
    for j in sorted(need):                                           # parents come first
        jm = model.joints[j]
        kind = jm.shortname()
        if kind in _AXES:
            a = np.array(_AXES[kind])
        elif kind == "JointModelRevoluteUnaligned":
            a = np.asarray(jm.extract().axis, dtype=float)
        else:
            return None
        if jm.nq != 1:
            return None
        M = model.jointPlacements[j]
        pj = int(model.parents[j])
        K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
        r0 = M.rotation
        x = q[:, jm.idx_q]
        local = r0 + np.sin(x)[:, None, None] * (r0 @ K) + (1.0 - np.cos(x))[:, None, None] * (r0 @ K @ K)
        R[j] = R[pj] @ local
        P[j] = P[pj] + R[pj] @ M.translation
    return (np.stack([R[int(j)] for j in joints], axis=1), np.stack([P[int(j)] for j in joints], axis=1))


def _ro(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _starts(problem: ArmProblem, count: int, seed: int) -> np.ndarray:
    """``(count, k)`` spread-out starting postures inside the limits (seeded)."""
    rng = np.random.default_rng(seed)
    lo, hi = problem.lower, problem.upper
    # stay a little inside the limits: corners are poor starts
    return lo + (hi - lo) * (0.1 + 0.8 * rng.random((count, len(lo))))


def _polish(problem: ArmProblem, q: np.ndarray, wrist: np.ndarray, elbow_point: np.ndarray,
            options: RetargetOptions, iterations: int, vol_a: np.ndarray | None = None,
            vol_b: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Levenberg-Marquardt with accept/reject from ``q``, clipped to the limits, on the
    residual with the keep-out rows (:meth:`ArmProblem.augmented`); returns (q, cost).
    Pinocchio and numpy, one posture: the reference that the compiled
    :func:`_polish_batch` (what the solver uses) is tested against."""
    lo, hi = problem.lower, problem.upper
    lam = options.damping
    w = options.elbow_weight
    aug = problem.augmented
    seg = problem.segments(vol_a, vol_b) if problem.cp_frames else None
    r, J = aug(q, wrist, elbow_point, w, vol_a, vol_b, segments=seg)
    cost = float(r @ r)
    eye = np.eye(len(q))
    dot = np.dot
    for _ in range(iterations):
        Jt = J.T
        cand = np.minimum(np.maximum(q + _spd_solve(dot(Jt, J) + lam * eye, dot(Jt, r)), lo), hi)
        r2, J2 = aug(cand, wrist, elbow_point, w, vol_a, vol_b, segments=seg)
        c2 = float(r2 @ r2)
        if c2 < cost:
            done = cost - c2 < 1e-10
            q, r, J, cost = cand, r2, J2, c2
            lam = max(lam * 0.3, 1e-7)
            if done:
                break
        else:
            lam *= 10.0
            if lam > 1e3:
                break
    return q, cost


try:
    from scipy.linalg.lapack import dposv as _dposv
except ImportError:  # pragma: no cover
    _dposv = None


def _spd_solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``A^-1 b`` for a small symmetric positive definite ``A`` (LAPACK dposv)."""
    if _dposv is not None:
        x, info = _dposv(A, b)[1:]
        if info == 0:
            return x
    return np.linalg.solve(A, b)


def _polish_batch(problem: ArmProblem, q: np.ndarray, wrist: np.ndarray, elbow_pts: np.ndarray,
                  options: RetargetOptions, iterations: int,
                  volumes: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_polish` for ``m`` independent problems: starts ``q`` ``(m, k)``, targets
    ``wrist`` and ``elbow_pts`` ``(m, 3)``, keep-out end points ``volumes`` ``(m, V, 3)`` each
    (None: the standing ones); returns ``(m, k)`` postures and ``(m,)`` costs.

    Each row runs the same Levenberg-Marquardt iteration (accept/reject, its own damping,
    its own stop) as :func:`_polish`, compiled (:func:`mscript.retarget._jit.polish_rows`; the
    kinematics of :class:`_Chain`, equal to Pinocchio's to round-off)."""
    q = np.array(q, dtype=float, order="C")
    m, k = q.shape
    out = np.empty((m, k))
    cost = np.empty(m)
    if not m:
        return out, cost
    segs, per_frame = problem._segs_of(volumes, None)
    _jit().polish_rows(problem.chain.arrays, q, np.ascontiguousarray(wrist, dtype=float),
                       np.ascontiguousarray(elbow_pts, dtype=float), float(problem.length),
                       float(options.elbow_weight / problem.upper_length), problem._jit_ko, segs, per_frame,
                       problem.lower, problem.upper, float(options.damping), int(iterations), out, cost)
    return out, cost


def _global(problem: ArmProblem, starts: np.ndarray, wrist: np.ndarray, elbow_point: np.ndarray,
            options: RetargetOptions, iterations: int, vol_a: np.ndarray | None = None,
            vol_b: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Best of :func:`_polish` from every start ``(m, k)`` (all at once: :func:`_polish_batch`)."""
    starts = np.asarray(starts, dtype=float)
    m = len(starts)
    volumes = None
    if vol_a is not None or vol_b is not None:
        va = problem.vol_a if vol_a is None else vol_a
        vb = problem.vol_b if vol_b is None else vol_b
        volumes = (np.broadcast_to(va, (m,) + va.shape), np.broadcast_to(vb, (m,) + vb.shape))
    qs, costs = _polish_batch(problem, starts, np.broadcast_to(wrist, (m, 3)),
                              np.broadcast_to(elbow_point, (m, 3)), options, iterations, volumes)
    best, best_cost = starts[0], np.inf
    for q, cost in zip(qs, costs):
        if cost < best_cost - 1e-12:
            best, best_cost = q, float(cost)
    return best, best_cost


def _volumes_of(problem: ArmProblem, volumes, t: int) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Frame ``t``'s keep-out end points (None: the standing ones)."""
    if volumes is None:
        return None, None
    return volumes[0][t], volumes[1][t]


@dataclass(frozen=True, eq=False)
class _Chain:
    """An arm's reduced model as plain arrays, for forward kinematics and point Jacobians
    vectorized over frames (numpy instead of one Pinocchio call per frame).

    Attributes:
        parent: ``(k + 1,)`` parent joint of each joint (index 0: the base).
        rot0, pos0: ``(k + 1, 3, 3)``, ``(k + 1, 3)`` each joint's placement in its parent.
        axis: ``(k + 1, 3)`` unit rotation axis of each joint, in its own frame.
        frame_joint: ``(F,)`` parent joint of each frame of interest (shoulder, elbow,
            wrist, control points: the :func:`_fk_points` order).
        frame_pos: ``(F, 3)`` each frame's origin in its joint's frame.
        supports: ``(F, k + 1)`` bool: joint ``i`` moves frame ``f``.
    """

    parent: np.ndarray
    rot0: np.ndarray
    pos0: np.ndarray
    axis: np.ndarray
    frame_joint: np.ndarray
    frame_pos: np.ndarray
    supports: np.ndarray

    def kinematics(self, q: np.ndarray, jacobians: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """``(m, F, 3)`` frame positions (base frame, m) for ``(m, k)`` angles ``q`` and,
        with ``jacobians``, ``(m, F, 3, k)`` their linear Jacobians (LOCAL_WORLD_ALIGNED)."""
        pos, W, O = self.placements(q)
        if not jacobians:
            return pos, None
        return pos, self.jacobians(W, O, pos, np.arange(len(self.frame_joint)))

    def placements(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(m, F, 3)`` frame positions for ``(m, k)`` angles ``q``, and the joints' world axes
        and origins ``(3, m, k)`` each (coordinate first), for :meth:`jacobians`."""
        m, k = q.shape
        R = np.empty((k + 1, m, 3, 3))
        P = np.empty((k + 1, m, 3))
        W = np.empty((k + 1, m, 3))
        R[0] = np.eye(3)
        P[0] = 0.0
        W[0] = 0.0
        c, s = np.cos(q), np.sin(q)
        c = 1.0 - c
        consts = self._consts
        for j in range(1, k + 1):
            pj = self.parent[j]
            rot0, rk, rkk, pa = consts[j]
            # R_j = R_p rot0 (I + s K + (1 - c) K^2); its origin and axis from R_p
            local = rot0 + s[:, j - 1, None, None] * rk + c[:, j - 1, None, None] * rkk
            np.matmul(R[pj], local, out=R[j])
            both = R[pj] @ pa                                            # (m, 3, 2)
            np.add(P[pj], both[:, :, 0], out=P[j])
            W[j] = both[:, :, 1]
        pos = np.empty((m, len(self.frame_joint), 3))
        for j, fs, fp in self._frames_by_joint:                          # frames on joint j at once
            pos[:, fs] = (P[j][:, :, None] + R[j] @ fp).transpose(0, 2, 1)
        return pos, np.ascontiguousarray(W[1:].transpose(2, 1, 0)), np.ascontiguousarray(P[1:].transpose(2, 1, 0))

    def jacobians(self, W: np.ndarray, O: np.ndarray, pos: np.ndarray, which: np.ndarray) -> np.ndarray:
        """``(m, len(which), 3, k)`` linear Jacobians of frames ``which`` from :meth:`placements`'
        output (``W``, ``O`` ``(3, m, k)``, ``pos`` ``(m, F, 3)``; any subset of its ``m`` rows)."""
        m = pos.shape[0]
        k = W.shape[2]
        # column i of frame f: w_i x (p_f - o_i) where joint i supports f; one coordinate at a
        # time (contiguous (m, F, k) arrays)
        Wc = W[:, :, None, :]                                            # (3, m, 1, k)
        Oc = O[:, :, None, :]
        pc = np.ascontiguousarray(pos[:, which].transpose(2, 0, 1))[:, :, :, None]   # (3, m, F', 1)
        rel = [pc[i] - Oc[i] for i in range(3)]                          # (m, F', k) each
        cols = np.empty((m, len(which), 3, k))                            # (m, F', 3, k)
        for i in range(3):
            a, b = (i + 1) % 3, (i + 2) % 3
            np.subtract(Wc[a] * rel[b], Wc[b] * rel[a], out=cols[:, :, i])
        sup = self.supports[which, 1:]
        for f in np.flatnonzero(~sup.all(axis=1)):
            cols[:, f][..., ~sup[f]] = 0.0
        return cols

    @functools.cached_property
    def arrays(self) -> tuple:
        """The chain as the compiled kernels take it (:mod:`mscript.retarget._jit`):
        ``(parent, rot0, rot0 K, rot0 K^2, [pos0, rot0 axis], frame_joint, frame_pos, supports)``."""
        c = self._consts
        k1 = len(self.parent)
        rk = np.zeros((k1, 3, 3))
        rkk = np.zeros((k1, 3, 3))
        pa = np.zeros((k1, 3, 2))
        for j in range(1, k1):
            _, rk[j], rkk[j], pa[j] = c[j]
        return (np.ascontiguousarray(self.parent, dtype=np.int64), np.ascontiguousarray(self.rot0, dtype=float),
                rk, rkk, pa, np.ascontiguousarray(self.frame_joint, dtype=np.int64),
                np.ascontiguousarray(self.frame_pos, dtype=float), np.ascontiguousarray(self.supports))

    @functools.cached_property
    def _frames_by_joint(self) -> list:
        """``(joint, frame indices, (3, n) their positions in the joint)`` per joint with frames."""
        out = []
        for j in np.unique(self.frame_joint):
            fs = np.flatnonzero(self.frame_joint == j)
            out.append((int(j), fs, np.ascontiguousarray(self.frame_pos[fs].T)))
        return out

    @functools.cached_property
    def _consts(self) -> list:
        """Per joint ``rot0``, ``rot0 K``, ``rot0 K^2`` (``K``: the axis' cross-product matrix)
        and ``(3, 2)`` ``[pos0, rot0 axis]``."""
        out: list = [None]
        for j in range(1, len(self.parent)):
            a = self.axis[j]
            K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
            r0 = self.rot0[j]
            out.append((r0, r0 @ K, r0 @ K @ K, np.stack((self.pos0[j], r0 @ a), axis=1)))
        return out


def _chain(problem: "ArmProblem") -> _Chain:
    model = problem.model
    k = model.njoints - 1
    parent = np.array([0] + [int(model.parents[j]) for j in range(1, k + 1)])
    rot0 = np.empty((k + 1, 3, 3))
    pos0 = np.zeros((k + 1, 3))
    axis = np.zeros((k + 1, 3))
    rot0[0] = np.eye(3)
    names = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}
    for j in range(1, k + 1):
        jm = model.joints[j]
        M = model.jointPlacements[j]
        rot0[j], pos0[j] = M.rotation, M.translation
        kind = jm.shortname()
        if kind in names:
            axis[j] = names[kind]
        elif kind == "JointModelRevoluteUnaligned":
            axis[j] = np.asarray(jm.extract().axis, dtype=float)
        else:
            raise RobotError(f"arm joint {model.names[j]}: unsupported joint type {kind} (revolute expected)")
        if jm.idx_q != j - 1 or jm.nq != 1:
            raise RobotError(f"arm joint {model.names[j]}: unexpected configuration layout")
    ids = (*problem.frames, *problem.cp_frames)
    frame_joint = np.array([int(model.frames[f].parentJoint) for f in ids])
    frame_pos = np.array([model.frames[f].placement.translation for f in ids]).reshape(-1, 3)
    supports = np.zeros((len(ids), k + 1), dtype=bool)
    for f, j in enumerate(frame_joint):
        while j > 0:
            supports[f, j] = True
            j = parent[j]
    return _Chain(parent=parent, rot0=rot0, pos0=pos0, axis=axis, frame_joint=frame_joint,
                  frame_pos=frame_pos, supports=supports)


def _fk_points(problem: ArmProblem, q: np.ndarray, frames: np.ndarray | None = None,
               out: np.ndarray | None = None) -> np.ndarray:
    """``(n, 3 + P, 3)`` shoulder, elbow, wrist and control point positions (base frame, m)
    by forward kinematics of ``q`` ``(n, k)``; only ``frames`` (into ``out``) if given.
    Compiled (:func:`mscript.retarget._jit.kinematics`), the same as :meth:`_Chain.kinematics`."""
    q = np.asarray(q, dtype=float)
    q = np.ascontiguousarray(q.reshape(len(q), -1))
    F = 3 + len(problem.cp_frames)
    if frames is None:
        pos = np.empty((len(q), F, 3))
        _jit().kinematics(problem.chain.arrays, q, pos)
        if out is None:
            return pos
        out[:] = pos
        return out
    frames = np.asarray(frames, dtype=np.intp)
    if out is None:
        out = np.empty((len(q), F, 3))
    if frames.size:
        pos = np.empty((len(frames), F, 3))
        _jit().kinematics(problem.chain.arrays, q[frames], pos)
        out[frames] = pos
    return out


def _jit():
    """:mod:`mscript.retarget._jit` (numba), imported on first use: a cached run never solves."""
    from mscript.retarget import _jit as module
    return module


def _min_clearance(problem: ArmProblem, pts: np.ndarray, volumes, frames: np.ndarray | None = None) -> np.ndarray:
    """Per frame the smallest control point clearance (metres, margin subtracted) for points
    ``pts`` from :func:`_fk_points` (only ``frames`` if given); compiled
    (:func:`mscript.retarget._jit.min_clearance`), the arithmetic of :meth:`ArmProblem.augmented`."""
    idx = np.arange(len(pts)) if frames is None else np.asarray(frames, dtype=np.intp)
    out = np.empty(len(idx))
    segs, per_frame = problem._segs_of(volumes)
    _jit().min_clearance(np.ascontiguousarray(pts, dtype=float), idx, problem._jit_ko, segs, per_frame, out)
    return out


def _dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot products over a last axis of length 3 (faster than ``(a * b).sum(-1)``)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _linearize(problem: ArmProblem, q: np.ndarray, frames: np.ndarray, wrist: np.ndarray,
               elbow_pts: np.ndarray, weight: float, volumes, r: np.ndarray, J: np.ndarray,
               force: np.ndarray | None = None, within: float = 0.0,
               pts: np.ndarray | None = None, known: np.ndarray | None = None) -> None:
    """:meth:`ArmProblem.augmented` for many ``frames`` of ``q`` ``(n, k)`` at once, into
    ``r`` ``(n, R)`` and ``J`` ``(n, R, k)`` (and their :func:`_fk_points` into ``pts``;
    ``known``: those points already computed for ``q``, not recomputed).

    Everything is vectorized over frames: forward kinematics and point Jacobians
    (:class:`_Chain`), keep-out distances, nearest volumes and rows. The same as
    :meth:`ArmProblem.augmented` per frame, to round-off.
    ``force`` ``(n, P)``.
    """
    frames = np.asarray(frames, dtype=np.intp)
    if not len(frames):
        return
    segs, per_frame = problem._segs_of(volumes)
    F = 3 + len(problem.cp_frames)
    use_force = force is not None
    fo = np.ascontiguousarray(force, dtype=bool) if use_force else np.zeros((1, F - 3), dtype=bool)
    kn = np.zeros((1, F, 3)) if known is None else known
    pt = np.zeros((1, F, 3)) if pts is None else pts
    _jit().linearize_rows(problem.chain.arrays, np.ascontiguousarray(q, dtype=float), frames,
                          np.ascontiguousarray(wrist, dtype=float), np.ascontiguousarray(elbow_pts, dtype=float),
                          float(problem.length), float(weight / problem.upper_length), problem._jit_ko, segs,
                          per_frame, float(within), fo, use_force, r, J, pt, pts is not None, kn, known is not None)


def _has_row(J: np.ndarray) -> np.ndarray:
    """``(n, P)`` bool: which keep-out rows of ``J`` ``(n, 6 + P, k)`` are not all zero
    (``J[:, 6:].any(axis=2)``, compiled: numpy's reduction over a 4-long axis is slow)."""
    out = np.empty((J.shape[0], J.shape[1] - 6), dtype=bool)
    _jit().rows_on(np.ascontiguousarray(J), out)
    return out


def _keepout_fix(problem: ArmProblem, ideal: np.ndarray, Js: np.ndarray, rs: np.ndarray, pts: np.ndarray,
                 wrist: np.ndarray, elbow_pts: np.ndarray, volumes, options: RetargetOptions,
                 clear: np.ndarray | None = None) -> np.ndarray:
    """Re-solve, in time order, the ideal path's frames where a control point comes within
    ``margin + KEEPOUT_BUFFER`` of a volume, with the keep-out rows (in place); returns those frames.

    Each such frame is polished from the previous frame's (already re-solved) posture, so
    the arm slides along the volume's surface instead of through it; entering a run, also
    from its own (unconstrained) posture, which wins only below :data:`KEEPOUT_SWITCH`
    times the cost (hysteresis: no flip between two similar solutions)."""
    if clear is None:
        clear = _min_clearance(problem, pts, volumes)
    close = clear < KEEPOUT_BUFFER
    near = np.flatnonzero(close)
    if not near.size:
        return near
    iters = options.iterations + 1
    # the runs are independent (the frame before a run is not re-solved): frame j of every
    # run at once, in time order within each run
    runs = _runs(close)
    lens = runs[:, 1] - runs[:, 0]
    for j in range(int(lens.max())):
        t = runs[lens > j, 0] + j
        if j == 0:
            # entering a run: continue from the previous frame unless the frame's own posture
            # is much better (the first frame of the clip: its own posture only)
            two = t[t > 0]
            frames = np.concatenate((t, two))
            q0 = np.concatenate((ideal[np.maximum(t - 1, 0)], ideal[two]))
        else:
            frames = t
            q0 = ideal[t - 1]
        vols = None if volumes is None else (volumes[0][frames], volumes[1][frames])
        q, c = _polish_batch(problem, q0, wrist[frames], elbow_pts[frames], options, iters, vols)
        qt = q[: len(t)]
        if j == 0 and two.size:
            pos = np.flatnonzero(t > 0)
            switch = c[len(t):] < KEEPOUT_SWITCH * c[pos]
            qt[pos[switch]] = q[len(t):][switch]
        ideal[t] = qt
    # their linearizations (with the rows of the points near a volume) and points, in one pass
    _linearize(problem, ideal, near, wrist, elbow_pts, options.elbow_weight, volumes, rs, Js,
               within=KEEPOUT_NEAR, pts=pts)
    return near


def solve_arm(problem: ArmProblem, wrist: np.ndarray, elbow: np.ndarray, times: np.ndarray,
              options: RetargetOptions, progress: Callable[[int], None] | None = None) -> np.ndarray:
    """``(n, k)`` arm angles tracking ``(n, 3)`` wrist targets and ``(n, 3)`` unit elbow directions.

    First the *ideal* path follows the targets within the position limits
    only: damped least-squares steps warm-started from its previous frame
    (constant-velocity prediction). When its error grows large (stuck
    against a limit, or on a poor branch) a multi-start search looks for a
    better posture and the ideal path may jump there. The *output* is the
    best path that never moves a joint more than ``velocity x velocity_scale
    x dt`` per frame and stays in the limits: the minimizer of the residual,
    a small pull to the ideal path and a smoothness penalty under those bounds
    (see :func:`_solve_arm`).
    """
    return _solve_arm(problem, wrist, elbow, times, options, progress)[0]


def _solve_arm(problem: ArmProblem, wrist: np.ndarray, elbow: np.ndarray, times: np.ndarray,
               options: RetargetOptions, progress: Callable[[int], None] | None = None,
               volumes: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`solve_arm`, also returning the output's :func:`_fk_points` ``(n, 3 + P, 3)``.

    ``volumes``: per-frame keep-out end points (:func:`keepout_volumes`), or None for the
    standing ones. The output minimizes, over the frames that need it (windows around
    the steps the ideal path cannot take, frames where it is stuck or rough
    (:func:`_rough`), frames where a control point is near a volume),

        1/2 sum_t |r_t(q_t)|^2 + mu |q_t - ideal_t|^2 + s |q_{t-1} - 2 q_t + q_{t+1}|^2

    (``r_t``: wrist, elbow and one-sided keep-out rows; ``s``: :func:`smoothing_weights`)
    under the position limits and the step bound, by Levenberg-Marquardt over the whole
    clip: each round linearizes ``r`` at the current path (true forward kinematics) and
    solves one banded QP (:func:`~mscript.retarget.bounded.best_bounded_path`), within a
    trust region. Each window is an independent problem (fixed frames between them): a
    window's round must lower its objective, at the full step or a fraction of it
    (:data:`BACKTRACK`), else it is re-solved with more damping, so the rounds cannot
    chatter; windows where a control point stays more than :data:`KEEPOUT_TOLERANCE`
    inside the margin get up to :data:`KEEPOUT_EXTRA` more rounds. Keep-out: the ideal
    path is first re-solved with
    the keep-out rows where a point is inside the margin (:func:`_keepout_fix`); in the
    QPs a control point with a row may not come closer than it is (inside) or than the
    margin (clear), to first order (hard linear constraints), and a point's hinge-squared
    penalty row is in the QP where the point is inside the margin or the QP's solution
    predicts it there (an active set, re-solved until it settles, at most
    :data:`KEEPOUT_ACTIVE` times).

    The ideal path's frames are converged to their own optima by :func:`_refine`: on an arm
    without keep-out all of them, before the QPs; on one with keep-out only, at the end, the
    frames no window touched and clear of every volume (:func:`_refine_fixed`).
    """
    elbow_pts = problem.elbow_points(elbow)
    ideal, J, r = _ideal_arm(problem, wrist, elbow, times, options, progress, volumes)
    n = len(times)
    if n < 2:
        return ideal, _fk_points(problem, ideal)
    k = len(problem.joints)
    w = options.elbow_weight
    keepout = bool(problem.cp_frames)
    steps = np.outer(np.diff(times), problem.velocity * options.velocity_scale)
    smooth = smoothing_weights(times, k)
    lower, upper = problem.lower, problem.upper
    pts = _fk_points(problem, ideal)
    if keepout:
        clear = _min_clearance(problem, pts, volumes)
        near = _keepout_fix(problem, ideal, J, r, pts, wrist, elbow_pts, volumes, options, clear)
        if near.size:                                        # only those frames moved
            clear[near] = _min_clearance(problem, pts, volumes, near)
        # rows (for the first QP's hard keep-out constraints) also where a point is within
        # FIRST_NEAR: where the bounded path must leave the ideal one it may come closer
        close = np.flatnonzero(clear < FIRST_NEAR)
        if close.size:
            _linearize(problem, ideal, close, wrist, elbow_pts, w, volumes, r, J, within=FIRST_NEAR, known=pts)
    elif REFINE_ITERATIONS:
        # without keep-out the whole ideal path converges first, so that the QPs linearize
        # there (with keep-out only the frames outside the windows do, at the end: refining
        # before changed where the long keep-out windows' rounds stop, e.g. G1's dance wrist
        # error 4.8 -> 5.9%)
        _refine(problem, ideal, np.arange(n), wrist, elbow_pts, options, volumes, r, J, pts)
    also = np.einsum("tr,tr->t", r[:, :6], r[:, :6]) > _STUCK
    also |= _rough(ideal, steps)
    if keepout:
        also |= np.any(r[:, 6:] > -KEEPOUT_WEIGHT / problem.length * KEEPOUT_NEAR, axis=1) & J[:, 6:].any(axis=(1, 2))

    def qp(q_lin, r_lin, J_lin, lam, mask=None):
        """One round's QP about the linearization at ``q_lin`` (``lam``: ``(n,)`` or scalar
        Levenberg-Marquardt damping toward it); returns (x, mask). The first (``mask``
        None) finds the windows; later ones keep them and stay within
        :data:`TRUST_REGION` of ``q_lin``."""
        keepout_ = keepout
        active = r_lin[:, 6:] > 0.0 if keepout_ else None
        lo, hi, start, cons = lower, upper, None, None
        delta = q_lin - ideal
        if mask is not None:
            lo = np.maximum(lower, q_lin - TRUST_REGION)
            hi = np.minimum(upper, q_lin + TRUST_REGION)
            start = q_lin
        if keepout_:
            # hard: no control point with a row gets closer than it is (if inside) or than
            # the margin (if clear), to first order: -a.(x - q) <= max(c, 0), in row units.
            # In the first QP (about the ideal path, which is not step-feasible) only for the
            # points within KEEPOUT_NEAR: the farther rows (FIRST_NEAR) act as penalties only,
            # where the solution is predicted inside (constraints from far linearizations
            # and the step bound can conflict)
            Jr = J_lin[:, 6:]
            on = has_row = _has_row(J_lin)
            if mask is None:
                on = on & (r_lin[:, 6:] > -KEEPOUT_WEIGHT / problem.length * KEEPOUT_NEAR)
                Jr = Jr * on[:, :, None]
            b = np.where(on, np.maximum(-r_lin[:, 6:], 0.0) - np.einsum("tpi,ti->tp", Jr, delta), 1.0)
            cons = (-Jr, b)
        resolve = None
        lam_t = np.ascontiguousarray(np.broadcast_to(np.asarray(lam, dtype=float), (n,)))
        diag = BOUND_REGULARIZATION + lam_t
        J_c = np.ascontiguousarray(J_lin)
        for _ in range(KEEPOUT_ACTIVE if keepout_ else 1):
            # the keep-out rows count where active (the compiled kernels skip the others)
            act_rows = active if keepout_ else np.zeros((n, 1), dtype=bool)
            grad = np.empty((n, k))
            _jit().gn_gradient(J_c, r_lin, delta, lam_t, act_rows, keepout_, grad)

            def hessian(idx, act_rows=act_rows):
                out = np.empty((len(idx), k, k))
                _jit().gn_hessian(J_c, act_rows, keepout_, diag, np.asarray(idx, dtype=np.intp), out)
                return out

            if mask is None:
                x, mask = bounded_windows(ideal, lower, upper, steps, hessian, grad, also=also, smooth=smooth,
                                          rows=cons)
            elif resolve is None:
                x = best_bounded_path(ideal, lo, hi, steps, hessian, grad, mask=mask, smooth=smooth,
                                      start=start, rows=cons, tol=ROUND_TOL)
            else:
                # an active-set re-solve: only the windows whose active rows changed (the
                # windows are independent problems; the others keep their solution)
                x = best_bounded_path(ideal, lo, hi, steps, hessian, grad, mask=resolve, smooth=smooth,
                                      start=x, rows=cons, tol=ROUND_TOL)
            if not keepout_:
                break
            # hinge rows: on where the solution is predicted inside the margin
            pred = r_lin[:, 6:] - np.einsum("tpi,ti->tp", J_lin[:, 6:], x - q_lin)
            now = active | ((pred > 0.0) & has_row)
            changed = np.any(now != active, axis=1)
            if not changed.any():
                break
            active = now
            resolve = _windows_touching(mask, changed)
        return x, mask

    q, mask = qp(ideal, r, J, 0.0)
    frames = np.flatnonzero(mask)
    if not frames.size:
        return _refine_fixed(problem, q, pts, mask, steps, wrist, elbow_pts, options, volumes), pts
    # The windows are independent problems (fixed frames between them): each is accepted or
    # rejected on its own objective, with its own damping.
    runs = _runs(mask)
    run_of = np.full(n, -1)
    for i, (r0, r1) in enumerate(runs):
        run_of[r0:r1] = i
    mid = run_of[1:-1].copy()                               # a triple belongs to its middle frame's run,
    for side in (run_of[:-2], run_of[2:]):                  # or to the run of a frame it touches
        mid = np.where(mid < 0, side, mid)
    n_runs = len(runs)
    in_run = run_of >= 0
    run_idx = np.maximum(run_of, 0)

    def run_objective(x, r_x):
        """``(n_runs,)`` each window's true objective (with the smoothing across its ends)."""
        out = np.empty(n_runs)
        _jit().run_objective(x, r_x, ideal, frames, run_of, mid, smooth_c, r_x.shape[1] if keepout else 6,
                             BOUND_REGULARIZATION, out)
        return out

    smooth_c = np.ascontiguousarray(smooth, dtype=float)
    # the first QP's path is feasible: from here on, a window's round must lower its objective
    rq, Jq = r.copy(), J.copy()
    _linearize(problem, q, frames, wrist, elbow_pts, w, volumes, rq, Jq, within=KEEPOUT_NEAR, pts=pts)
    best = run_objective(q, rq)
    lam = np.zeros(n_runs)
    live = np.ones(n_runs, dtype=bool)
    rounds = GN_ROUNDS + (KEEPOUT_ROUNDS if keepout else 0)
    for rnd in range(rounds + (KEEPOUT_EXTRA if keepout else 0)):
        if rnd >= rounds:
            # more rounds only for windows that still let a point well into the margin
            deep = np.any(rq[frames, 6:] > KEEPOUT_WEIGHT / problem.length * KEEPOUT_TOLERANCE, axis=1)
            live &= np.bincount(run_of[frames], weights=deep, minlength=n_runs) > 0
            if not live.any():
                break
        sub = in_run & live[run_idx]
        x, _ = qp(q, rq, Jq, np.where(in_run, lam[run_idx], 0.0), sub)
        moved = np.abs(x - q).max(axis=1)
        live &= np.bincount(run_of[frames], weights=moved[frames] >= GN_TOLERANCE, minlength=n_runs) > 0
        fr = np.flatnonzero(in_run & live[run_idx])
        if not fr.size:
            break
        # the full step, else (backtracking) a shorter one: q + a (x - q) is feasible too
        # (limits, step bound and trust region are convex)
        better = np.zeros(n_runs, dtype=bool)
        f_new = best.copy()
        step_x = x - q
        q = q.copy()
        # the trials' linearizations (one copy per round: each trial rewrites the rows of the
        # windows it tries, and only those rows are read: a window already accepted keeps its
        # rows in rq, Jq, pts)
        rx, Jx, px = rq.copy(), Jq.copy(), pts.copy()
        for a in BACKTRACK:
            fr = np.flatnonzero(in_run & (live & ~better)[run_idx])
            if not fr.size:
                break
            xa = q + a * step_x
            _linearize(problem, xa, fr, wrist, elbow_pts, w, volumes, rx, Jx, within=KEEPOUT_NEAR, pts=px)
            f = run_objective(xa, rx)
            ok = (f < best) & live & ~better
            take = np.flatnonzero(in_run & ok[run_idx])
            q[take], rq[take], Jq[take], pts[take] = xa[take], rx[take], Jx[take], px[take]
            f_new = np.where(ok, f, f_new)
            better |= ok
        live &= ~(better & (best - f_new < GN_RELATIVE * best))
        best = np.where(better, f_new, best)
        lam = np.where(better, lam * 0.3, np.maximum(10.0 * lam, LM_DAMPING))
        if not live.any():
            break
    return _refine_fixed(problem, q, pts, mask, steps, wrist, elbow_pts, options, volumes), pts


def _refine_fixed(problem: ArmProblem, q: np.ndarray, pts: np.ndarray, mask: np.ndarray, steps: np.ndarray,
                  wrist: np.ndarray, elbow_pts: np.ndarray, options: RetargetOptions, volumes) -> np.ndarray:
    """On arms with keep-out: the bounded path ``q`` with its frames that no QP window
    touched (more than :data:`REFINE_GAP` frames from ``mask``'s, and more than
    :data:`FIRST_NEAR` clear of every volume: there ``q`` is the ideal path) converged to
    their own optima by :func:`_refine` (``pts`` updated in place). The correction fades in
    over :data:`REFINE_TAPER` frames from every frame that keeps its value, and a frame keeps
    its value where the result would step beyond the bound or raise a second difference by
    more than :data:`REFINE_ROUGH` (repeated until none does), so the result is as feasible
    as ``q`` and hardly rougher."""
    if not REFINE_ITERATIONS or not problem.cp_frames:      # without keep-out: refined before the QPs
        return q
    n = len(q)
    cand = ~_grow(mask, REFINE_GAP) & (_min_clearance(problem, pts, volumes) > FIRST_NEAR)
    frames = np.flatnonzero(cand)
    if not frames.size:
        return q
    x = q.copy()
    r = np.zeros((n, problem.n_rows))
    J = np.zeros((n, problem.n_rows, q.shape[1]))
    _refine(problem, x, frames, wrist, elbow_pts, options, volumes, r, J, pts.copy())
    d = x - q
    changed = np.any(d != 0.0, axis=1)
    curv0 = np.abs(q[:-2] - 2.0 * q[1:-1] + q[2:])
    inner = steps * (1.0 - MARGIN)
    idx = np.arange(n)
    while True:
        # the correction fades in over REFINE_TAPER frames from every frame that keeps q
        last = np.maximum.accumulate(np.where(changed, -n, idx))
        nxt = np.minimum.accumulate(np.where(changed, 2 * n, idx)[::-1])[::-1]
        wgt = np.clip(np.minimum(idx - last, nxt - idx) / REFINE_TAPER, 0.0, 1.0)
        x = q + wgt[:, None] * d
        bad = np.any(np.abs(np.diff(x, axis=0)) > inner, axis=1)
        back = np.zeros(n, dtype=bool)
        back[:-1] |= bad
        back[1:] |= bad
        if n > 2:
            rough = np.any(np.abs(x[:-2] - 2.0 * x[1:-1] + x[2:]) > curv0 + REFINE_ROUGH, axis=1)
            for o in range(3):
                back[o:n - 2 + o] |= rough
        back &= changed
        if not back.any():
            break
        changed &= ~back
        d[back] = 0.0
    moved = np.flatnonzero(changed)
    if moved.size:
        _fk_points(problem, x, moved, out=pts)
    return x


#: Frames next to a QP window (the window's pinned ends and a margin) that :func:`_refine_fixed`
#: leaves alone.
REFINE_GAP = 3

#: :func:`_refine_fixed`'s correction fades in over this many frames from a frame it leaves.
REFINE_TAPER = 4

#: ... and a frame keeps its value where the correction would raise a second difference of the
#: path by more than this (rad).
REFINE_ROUGH = 0.01


def _windows_touching(mask: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """``(n,)`` bool: the runs of ``mask`` that contain a True frame of ``frames`` ``(n,)``
    (all of ``mask`` if such a frame lies outside it)."""
    if np.any(frames & ~mask):
        return mask
    runs = _runs(mask)
    cum = np.concatenate(([0], np.cumsum(frames)))
    hit = cum[runs[:, 1]] - cum[runs[:, 0]] > 0
    out = np.zeros_like(mask)
    for r0, r1 in runs[hit]:
        out[r0:r1] = True
    return out


def _grow(mask: np.ndarray, by: int) -> np.ndarray:
    """``mask`` ``(n,)`` dilated by ``by`` frames on each side."""
    out = mask.copy()
    for s in range(1, min(by, len(mask)) + 1):
        out[s:] |= mask[:-s]
        out[:-s] |= mask[s:]
    return out


#: Metres outside the margin within which a control point of the ideal path gets a
#: keep-out constraint in the first QP (where the bounded path leaves the ideal one, a
#: point that was clear may come closer).
FIRST_NEAR = 0.05

#: Interior-point tolerance of the rounds' QPs (each is checked on the true objective).
ROUND_TOL = 1e-7

#: Relative time-smoothness: the output's second differences cost like a residual of
#: ``(SMOOTHING / dt)^2 x`` the joint acceleration times ``dt^2`` (see :func:`smoothing_weights`), s.
SMOOTHING = 0.015

#: Most a joint may move in one Gauss-Newton round after the first (rad): the
#: linearization (keep-out normals above all) is trusted that far.
TRUST_REGION = 0.2

#: Gauss-Newton (Levenberg-Marquardt) rounds after the first QP, without keep-out rows.
GN_ROUNDS = 2

#: More rounds for arms with keep-out rows.
KEEPOUT_ROUNDS = 3

#: Rounds beyond those for the windows where a control point is still more than
#: :data:`KEEPOUT_TOLERANCE` inside the margin.
KEEPOUT_EXTRA = 6

#: Metres inside the margin that earn a window the extra rounds.
KEEPOUT_TOLERANCE = 0.003

#: Times a round's QP is re-solved while its set of active keep-out rows changes.
KEEPOUT_ACTIVE = 3

#: Stop the rounds when no joint moves more than this (rad), or the objective falls by less
#: than this fraction.
GN_TOLERANCE = 1e-4
GN_RELATIVE = 1e-3

#: Step fractions tried in turn on a window whose round does not lower its objective.
BACKTRACK = (1.0, 0.5, 0.25)

#: Levenberg-Marquardt damping after a rejected round (grows x10 per rejection).
LM_DAMPING = 1e-2


def smoothing_weights(times: np.ndarray, k: int) -> np.ndarray:
    """``(k,)`` weights of the output's squared second differences (rad^-2, per joint).

    ``s = (SMOOTHING / dt)^4`` with ``dt`` the median frame time: the penalty on a joint's
    acceleration ``a`` is then ``(SMOOTHING^2 a)^2`` per frame, the same whatever the frame
    rate. Against a wrist residual whose curvature per joint is ``c`` (~0.2 per rad^2) it is
    a low-pass of cut-off about ``c^(1/4) / SMOOTHING`` rad/s (~4 Hz): it removes chatter
    at the frame rate and, where a joint hardly moves the wrist or elbow (the upper-arm yaw
    of a straight arm: ``c`` ~ ``mu``), it holds that joint steady instead of letting it
    wander.
    """
    if len(times) < 3:
        return np.zeros(k)
    dt = float(np.median(np.diff(times)))
    return np.full(k, (SMOOTHING / dt) ** 4)


def _rough(ideal: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """``(n,)`` frames where the ideal path's second difference exceeds half a step bound on
    some joint (a branch change or a joint the targets hardly determine): optimized too."""
    out = np.zeros(len(ideal), dtype=bool)
    if len(ideal) > 2:
        out[1:-1] = np.any(np.abs(ideal[:-2] - 2.0 * ideal[1:-1] + ideal[2:]) > ROUGH * steps[1:], axis=1)
    return out


#: A frame whose ideal second difference exceeds this fraction of the step bound is optimized.
ROUGH = 0.5


def _ideal_arm(problem: ArmProblem, wrist: np.ndarray, elbow: np.ndarray, times: np.ndarray,
               options: RetargetOptions, progress: Callable[[int], None] | None = None,
               volumes: tuple[np.ndarray, np.ndarray] | None = None,
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ideal (position-limited, not step-bounded) path ``(n, k)``, with per frame the
    Jacobian ``(n, R, k)`` of its last step and the residual ``(n, R)`` that step predicts
    (``R = problem.n_rows``; the keep-out rows are zero here except on the first frame and
    where a search jumped: the searches use them, the per-frame steps do not; see
    :func:`_keepout_fix`)."""
    n = len(times)
    k = len(problem.joints)
    out = np.empty((n, k))
    Js = np.zeros((n, problem.n_rows, k))
    rs = np.zeros((n, problem.n_rows))
    if n == 0:
        return out, Js, rs
    elbow_pts = np.ascontiguousarray(problem.elbow_points(elbow), dtype=float)
    wrist = np.ascontiguousarray(wrist, dtype=float)
    w = options.elbow_weight
    starts = np.vstack([problem.standing[None], _starts(problem, options.first_frame_starts, options.seed)])
    recover_starts = starts[: 1 + min(options.first_frame_starts, 2)]
    ideal, _ = _global(problem, starts, wrist[0], elbow_pts[0], options, options.first_frame_iterations,
                       *_volumes_of(problem, volumes, 0))
    out[0] = ideal
    rs[0], Js[0] = problem.augmented(ideal, wrist[0], elbow_pts[0], w, *_volumes_of(problem, volumes, 0))
    # the per-frame damped least-squares steps, compiled (mscript.retarget._jit.ideal_run): damped
    # toward the constant-velocity prediction, toward the previous frame (PREVIOUS_WEIGHT: a
    # joint the targets hardly determine, the upper-arm yaw of a straight arm, then stays put
    # instead of carrying on at the predicted velocity) and toward standing (POSTURE_WEIGHT),
    # clipped to the limits; Js/rs get the last step's Jacobian and the residual it predicts.
    # The run stops where the cost calls for a multi-start search, done here.
    run = _jit().ideal_run
    arrays = problem.chain.arrays
    ideal = np.array(ideal, dtype=float)
    ideal_prev = ideal.copy()
    threshold = 0.05 ** 2        # residual cost that triggers a search: ~5% of arm length or ~10 deg
    cooldown, next_search = 8, 0
    args = (float(1.0 / problem.length), float(w / problem.upper_length), PREVIOUS_WEIGHT, POSTURE_WEIGHT,
            float(options.damping), int(options.iterations), float(options.tolerance), threshold)
    t = 1
    while t < n:
        stop = n if progress is None else min(n, (t // 64 + 1) * 64)
        t, cost = run(arrays, wrist, elbow_pts, problem.lower, problem.upper, problem.standing, *args, t, stop,
                      next_search, ideal, ideal_prev, out, Js, rs)
        if t == stop:
            if progress is not None and not t % 64 and t < n:
                progress(t)
            continue
        # a search from the frame's posture and a few of the first frame's starts
        qi = out[t].copy()
        pt, et = wrist[t], elbow_pts[t]
        vab = _volumes_of(problem, volumes, t)
        cand, c2 = _global(problem, np.vstack([qi[None], recover_starts]), pt, et, options, 10, *vab)
        if c2 < 0.5 * cost:
            qi = cand                    # jump the ideal path; reset its velocity
            ideal[:] = cand
            rs[t], Js[t] = problem.augmented(qi, pt, et, w, *vab)
            cooldown = 8
        else:
            cooldown = min(cooldown * 2, 64)
        next_search = t + cooldown
        ideal_prev[:] = ideal
        ideal[:] = qi
        out[t] = qi
        if progress is not None and not t % 64:
            progress(t)
        t += 1
    return out, Js, rs


#: Levenberg-Marquardt iterations of :func:`_refine` (all frames at once).
REFINE_ITERATIONS = 5

#: Its smallest damping (against ``J^T J``): directions the targets determine converge in one or
#: two iterations, directions they hardly determine (``J^T J`` eigenvalue well below it: the
#: yaw of a straight arm) stay where the per-frame steps put them.
REFINE_DAMPING = 1e-4

#: Most a joint moves in one :func:`_refine` iteration (rad).
REFINE_STEP = 0.1


def _refine(problem: ArmProblem, q: np.ndarray, frames: np.ndarray, wrist: np.ndarray, elbow_pts: np.ndarray,
            options: RetargetOptions, volumes, rs: np.ndarray, Js: np.ndarray, pts: np.ndarray) -> None:
    """Converge the ideal path ``q`` ``(n, k)`` on ``frames`` to those frames' own least-squares
    optima of the wrist and elbow residual, all at once (in place; ``rs``/``Js``/``pts`` get
    their final residuals, Jacobians and :func:`_fk_points`): :data:`REFINE_ITERATIONS`
    Levenberg-Marquardt steps (damping from :data:`REFINE_DAMPING`, x10 after a rejected
    step, back down x0.3 to it after an accepted one), each at most
    :data:`REFINE_STEP` per joint, a joint at a limit that its step would push beyond held
    there, a frame taking a step only if it lowers that frame's cost and stopping once its
    step is below :data:`GN_TOLERANCE`.

    The per-frame steps of :func:`_ideal_arm` are damped toward the previous frame and the
    standing posture (:data:`PREVIOUS_WEIGHT`, :data:`POSTURE_WEIGHT`), clip their steps at
    the limits and stop at ``options.tolerance``: that chooses the branch and holds the
    joints the targets leave free, but leaves a frame ~0.01 rad from its optimum (toward
    standing, or stuck where a clipped step is no descent: Talos's lift and twist rest on
    their narrowed limits). On Talos, whose reachable clips the reference follows to 2 mm,
    that was half the wrist error."""
    frames = np.asarray(frames, dtype=np.intp)
    if not frames.size:
        return
    k = q.shape[1]
    lo, hi = problem.lower, problem.upper
    w = options.elbow_weight
    # keep-out rows off (within -inf): the caller leaves out frames near a volume
    _linearize(problem, q, frames, wrist, elbow_pts, w, volumes, rs, Js, within=-np.inf, pts=pts)
    cost = np.einsum("tr,tr->t", rs, rs)
    lam = np.full(len(q), REFINE_DAMPING)
    eye = np.eye(k)
    live = frames
    r2, J2, p2 = rs.copy(), Js.copy(), pts.copy()
    for _ in range(REFINE_ITERATIONS):
        Ji, ri = Js[live], rs[live]
        Jt = Ji.transpose(0, 2, 1)
        g = (Jt @ ri[:, :, None])[:, :, 0]
        # a joint at a limit that the step would push beyond it is held there (a clipped
        # full step is often no descent)
        ql = q[live]
        free = ~(((ql <= lo + 1e-9) & (g < 0.0)) | ((ql >= hi - 1e-9) & (g > 0.0)))
        fm = free[:, :, None] & free[:, None, :]
        A = np.where(fm, Jt @ Ji, 0.0) + (lam[live, None, None] + np.where(free, 0.0, 1.0)[:, :, None]) * eye
        dq = np.linalg.solve(A, np.where(free, g, 0.0)[:, :, None])[:, :, 0]
        # a short step only: a local correction, never a jump along a direction the targets
        # hardly determine (a straight arm's yaw)
        dq *= np.minimum(1.0, REFINE_STEP / np.maximum(np.abs(dq).max(axis=1), 1e-300))[:, None]
        cand = q.copy()
        cand[live] = (ql + dq).clip(lo, hi)
        _linearize(problem, cand, live, wrist, elbow_pts, w, volumes, r2, J2, within=-np.inf, pts=p2)
        c2 = np.einsum("tr,tr->t", r2[live], r2[live])
        ok = c2 < cost[live]
        acc = live[ok]
        moved = np.abs(cand[acc] - q[acc]).max(axis=1)
        q[acc], rs[acc], Js[acc], pts[acc], cost[acc] = cand[acc], r2[acc], J2[acc], p2[acc], c2[ok]
        lam[acc] = np.maximum(lam[acc] * 0.3, REFINE_DAMPING)
        rej = live[~ok]
        lam[rej] *= 10.0
        live = np.concatenate((acc[moved > GN_TOLERANCE], rej[lam[rej] < 1.0]))
        if not live.size:
            break


def _arm_errors(problem: ArmProblem, q: np.ndarray, wrist: np.ndarray, elbow: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame wrist error (fraction of arm length) and elbow direction error (degrees), by FK."""
    return _errors_of_points(problem, _fk_points(problem, q), wrist, elbow)


def _errors_of_points(problem: ArmProblem, pts: np.ndarray, wrist: np.ndarray,
                      elbow: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_arm_errors` from :func:`_fk_points`' output."""
    werr = np.linalg.norm(pts[:, 2] - wrist, axis=1) / problem.length
    u = pts[:, 1] - pts[:, 0]
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    cosang = np.clip(np.sum(u * elbow, axis=1), -1.0, 1.0)
    return werr, np.degrees(np.arccos(cosang))


class KeepoutWarning(UserWarning):
    """A retargeted arm's control point ended inside a keep-out volume."""


def keepout_clearance(path: JointPath, robot: Robot) -> dict[str, np.ndarray]:
    """Per driven arm, ``(n_frames,)`` the smallest distance (metres) between any of its
    control point spheres and any keep-out volume, by forward kinematics of ``path.q``
    (head and torso as in the path); negative: inside. Empty without ``[keepout]``."""
    out: dict[str, np.ndarray] = {}
    if robot.keepout is None:
        return out
    volumes = keepout_volumes(robot, path.q)
    for limb in path.limbs:
        if not limb.endswith("_arm"):
            continue
        side = limb[: -len("_arm")]
        problem = arm_problem(robot, side)
        pts = _fk_points(problem, np.asarray(path.q)[:, list(problem.joints)])
        out[side] = _min_clearance(problem, pts, volumes) + problem.margin
    return out


# ------------------------------------------------------------------ head and torso


def _joint_axes(robot: Robot, joints: Sequence[int]) -> np.ndarray:
    """``(3, k)`` rotation axes of ``joints`` at standing, in robot body coordinates (zero for prismatic)."""
    model = robot.model
    data = model.createData()
    q = np.asarray(robot.standing_q)
    pin.computeJointJacobians(model, data, q)
    axes = np.zeros((3, len(joints)))
    for c, i in enumerate(joints):
        jid = model.getJointId(robot.joint_names[i])
        J = pin.getJointJacobian(model, data, jid, pin.WORLD)
        axes[:, c] = J[3:, model.joints[jid].idx_v]
    return robot.body_axes.T @ axes


def _rotation_vectors(R: np.ndarray) -> np.ndarray:
    """``(n, 3)`` rotation vectors (axis x angle, rad) of ``(n, 3, 3)`` rotations."""
    from scipy.spatial.transform import Rotation
    return Rotation.from_matrix(R).as_rotvec()


def _orientation_angles(robot: Robot, joints: Sequence[int], R: np.ndarray) -> np.ndarray:
    """``(n, k)`` joint angles that best reproduce rotations ``R`` (body coords), before any bounds."""
    A = _joint_axes(robot, joints)
    w = _rotation_vectors(R)
    return np.asarray(robot.standing_q)[list(joints)] + w @ np.linalg.pinv(A).T


def _bounded(target: np.ndarray, lower: np.ndarray, upper: np.ndarray, step: np.ndarray) -> np.ndarray:
    """The path nearest ``(n, k)`` targets (least squares per joint) in the limits with
    ``|q[t] - q[t-1]| <= step[t-1]`` ``(n-1, k)``."""
    target = np.clip(target, lower, upper)
    if len(target) < 2:
        return target
    return best_bounded_path(target, lower, upper, step)


# --------------------------------------------------------------------------- solve


def solve(targets: LimbTargets, robot: Robot, limbs: Sequence[str] = LIMBS,
          options: RetargetOptions | None = None, progress: Progress | None = None) -> JointPath:
    """Joint angles for ``robot`` that follow ``targets`` with the given limbs.

    Joints of limbs not driven stay at the standing posture. ``progress``
    is called as ``progress(done, total)`` with frames x limbs.
    """
    options = options or RetargetOptions()
    for limb in limbs:
        if limb not in LIMBS:
            raise MscriptError(f"unknown limb '{limb}'", hint=did_you_mean(limb, LIMBS))
    limbs = tuple(l for l in LIMBS if l in limbs)
    times = np.asarray(targets.times, dtype=float)
    n = len(times)
    if n > 1 and np.any(np.diff(times) <= 0):
        raise MscriptError(f"{targets.source}: frame times must be strictly increasing")
    q = np.tile(np.asarray(robot.standing_q, dtype=float), (n, 1))
    bound = np.zeros(q.shape, dtype=np.int8)
    arms = [l for l in limbs if l.endswith("_arm")]
    total = max(n * len(arms), 1)
    wrist_err: dict[str, np.ndarray] = {}
    elbow_err: dict[str, np.ndarray] = {}
    dts = np.diff(times)

    # head and torso first: they move the keep-out volumes the arms must avoid
    oriented = []
    if "torso" in limbs and robot.limbs["torso"]:
        oriented.append((robot.limbs["torso"], targets.torso))
    if "head" in limbs and robot.limbs["head"]:
        oriented.append((robot.limbs["head"], targets.head_in_torso))
    for joints, R in oriented:
        idx = list(joints)
        raw = _orientation_angles(robot, joints, R)
        step = np.outer(dts, robot.velocity[idx] * options.velocity_scale)
        q[:, idx] = _bounded(raw, robot.lower[idx], robot.upper[idx], step)

    volumes = keepout_volumes(robot, q) if arms and robot.keepout is not None else None
    for a, limb in enumerate(arms):
        side = limb[: -len("_arm")]
        problem = arm_problem(robot, side)
        wrist, elbow = problem.targets(targets)
        cb = None
        if progress is not None:
            cb = lambda t, base=a * n: progress(base + t, total)  # noqa: E731
        qa, pts = _solve_arm(problem, wrist, elbow, times, options, cb, volumes)
        q[:, list(problem.joints)] = qa
        werr, eerr = _errors_of_points(problem, pts, wrist, elbow)
        wrist_err[side], elbow_err[side] = _ro(werr), _ro(eerr)
        if problem.cp_frames and n:
            inside = np.flatnonzero(_min_clearance(problem, pts, volumes) + problem.margin < 0.0)
            if inside.size:
                import warnings
                warnings.warn(f"{targets.source}: {robot.name} {side} arm: a keep-out control point is inside "
                              f"a keep-out volume on {inside.size} frame(s), first {int(inside[0])}",
                              KeepoutWarning, stacklevel=2)

    driven = sorted(i for l in limbs for i in robot.limbs[l])
    if driven and n:
        qd = q[:, driven]
        lo, hi = robot.lower[driven], robot.upper[driven]
        at_pos = (qd <= lo + 1e-7) | (qd >= hi - 1e-7)     # the QP stops ~1e-9 short of a bound
        at_vel = np.zeros_like(at_pos)
        if n > 1:
            step = np.outer(dts, robot.velocity[driven] * options.velocity_scale)
            at_vel[1:] = np.abs(np.diff(qd, axis=0)) >= step * (1 - 1e-6)
        bound[:, driven] = np.where(at_pos, BOUND_POSITION, np.where(at_vel, BOUND_VELOCITY, BOUND_FREE))
    if progress is not None:
        progress(total, total)
    for a in (q, bound):
        a.setflags(write=False)
    times = times.copy()
    times.setflags(write=False)
    return JointPath(
        robot=robot.name, times=times, joint_names=robot.joint_names, q=q, limbs=limbs,
        wrist_error=MappingProxyType(wrist_err), elbow_error=MappingProxyType(elbow_err), bound=bound,
    )
