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
the path nearest the ideal one in the wrist/elbow residual linearized there
(``J^T J`` per frame, with the Jacobians the ideal path's last steps used)
subject to the joint limits and to ``|q[t+1] - q[t]| <= velocity limit x
frame time`` per joint: a banded convex QP over the whole clip, solved by an
interior-point method on windows around the steps the ideal path cannot take.
Unlike a causal rate limiter it does not lag: it starts moving early and
spreads the unavoidable error over both sides of a fast stroke.

Head and torso follow the demonstrator's orientation by a linear map: the
rotation vector of the relative rotation is projected onto the joint axes
(least squares), clipped to the limits, then made step-bounded the same way
(plain least squares per joint).

Forward kinematics of the result gives the per-frame tracking errors.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from types import MappingProxyType
from typing import Callable, Mapping, Sequence

import numpy as np
import pinocchio as pin

from mscript.errors import MscriptError, RobotError, did_you_mean
from mscript.retarget.bounded import best_bounded_path
from mscript.retarget.normalize import LimbTargets
from mscript.robots.model import Robot
from mscript.robots.profile import LIMBS

__all__ = ["RetargetOptions", "JointPath", "ArmProblem", "arm_problem", "solve", "BOUND_POSITION", "BOUND_VELOCITY"]

#: Codes in :attr:`JointPath.bound`.
BOUND_FREE, BOUND_POSITION, BOUND_VELOCITY = 0, 1, 2

Progress = Callable[[int, int], None]

#: ``mu`` in the bounded path's metric ``J^T J + mu I`` (see :func:`solve_arm`): how much a
#: joint's deviation from the ideal path costs beyond what it does to the wrist and elbow.
BOUND_REGULARIZATION = 1e-3

#: Gauss-Newton rounds of the bounded path re-linearized at itself (true forward kinematics).
RELINEARIZE = 1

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


@dataclass(frozen=True, eq=False)
class JointPath:
    """Dense robot joint angles for a retargeted demonstration.

    Attributes:
        robot: the robot's name.
        times: ``(n_frames,)`` seconds from 0 (the demo's frame times).
        joint_names: ``(n_joints,)`` every actuated URDF joint, in the robot's order.
        q: ``(n_frames, n_joints)`` rad; joints no limb drives stay at standing.
        limbs: the limbs that were driven.
        wrist_error: side -> ``(n_frames,)`` distance between the robot's wrist
            (forward kinematics of ``q``) and its target, as a fraction of the
            robot's arm length; only for driven arms.
        elbow_error: side -> ``(n_frames,)`` angle between the robot's and the
            target's shoulder -> elbow directions, degrees.
        bound: ``(n_frames, n_joints)`` int8: 0 free, 1 at a position limit,
            2 at the per-frame step bound (velocity limit x frame time), for
            driven joints.
    """

    robot: str
    times: np.ndarray
    joint_names: tuple[str, ...]
    q: np.ndarray
    limbs: tuple[str, ...]
    wrist_error: Mapping[str, np.ndarray]
    elbow_error: Mapping[str, np.ndarray]
    bound: np.ndarray

    @property
    def n_frames(self) -> int:
        return int(self.times.shape[0])

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0]) if self.n_frames else 0.0

    @property
    def frame_rate(self) -> float:
        return (self.n_frames - 1) / self.duration if self.n_frames > 1 and self.duration > 0 else 0.0

    @property
    def bound_frames(self) -> tuple[int, ...]:
        """Frames where a position limit or the step bound held some joint."""
        return tuple(int(i) for i in np.where(np.any(self.bound != BOUND_FREE, axis=1))[0])

    def column(self, joint: str) -> np.ndarray:
        """``(n_frames,)`` angles of one joint, rad."""
        try:
            return self.q[:, self.joint_names.index(joint)]
        except ValueError:
            raise RobotError(f"no joint '{joint}' in this path", hint=did_you_mean(joint, self.joint_names)) from None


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


#: In-process cache of reduced arm models: (urdf, profile bytes, side, standing/limits) -> ArmProblem.
_ARM_CACHE: dict[tuple[str, bytes, str, bytes], ArmProblem] = {}


def arm_problem(robot: Robot, side: str) -> ArmProblem:
    """The reduced model for one arm of ``robot`` (built once per process).

    The returned problem's ``data`` is a shared workspace: do not solve the
    same robot from two threads at once.
    """
    key = (str(robot.urdf_path), robot.profile.text, side,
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
    return ArmProblem(
        side=side, joints=tuple(arm), model=reduced, data=reduced.createData(), frames=tuple(frames),
        lower=ro(robot.lower[arm]), upper=ro(robot.upper[arm]), velocity=ro(robot.velocity[arm]),
        shoulder=ro(robot.shoulders[side]), axes=ro(robot.body_axes), length=robot.arm_length(side),
        upper_length=robot.arm_lengths[side][0], standing=ro(robot.standing_q[arm]),
    )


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
            options: RetargetOptions, iterations: int) -> tuple[np.ndarray, float]:
    """Levenberg-Marquardt with accept/reject from ``q``, clipped to the limits; returns (q, cost)."""
    lo, hi = problem.lower, problem.upper
    lam = options.damping
    w = options.elbow_weight
    r, J = problem.residual_and_jacobian(q, wrist, elbow_point, w)
    cost = float(r @ r)
    eye = np.eye(len(q))
    for _ in range(iterations):
        cand = (q + np.linalg.solve(J.T @ J + lam * eye, J.T @ r)).clip(lo, hi)
        r2, J2 = problem.residual_and_jacobian(cand, wrist, elbow_point, w)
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


def _global(problem: ArmProblem, starts: np.ndarray, wrist: np.ndarray, elbow_point: np.ndarray,
            options: RetargetOptions, iterations: int) -> tuple[np.ndarray, float]:
    """Best of :func:`_polish` from every start ``(m, k)``."""
    best, best_cost = starts[0], np.inf
    for q0 in starts:
        q, cost = _polish(problem, np.array(q0), wrist, elbow_point, options, iterations)
        if cost < best_cost - 1e-12:
            best, best_cost = q, cost
    return best, best_cost


def solve_arm(problem: ArmProblem, wrist: np.ndarray, elbow: np.ndarray, times: np.ndarray,
              options: RetargetOptions, progress: Callable[[int], None] | None = None) -> np.ndarray:
    """``(n, k)`` arm angles tracking ``(n, 3)`` wrist targets and ``(n, 3)`` unit elbow directions.

    First the *ideal* path follows the targets within the position limits
    only: damped least-squares steps warm-started from its previous frame
    (constant-velocity prediction). When its error grows large (stuck
    against a limit, or on a poor branch) a multi-start search looks for a
    better posture and the ideal path may jump there. The *output* is the
    best path that never moves a joint more than ``velocity x velocity_scale
    x dt`` per frame and stays in the limits: the minimizer of the
    linearized residual ``sum_t |r_t - J_t (q_t - ideal_t)|^2 + damping |q_t -
    ideal_t|^2`` under those bounds (:func:`~mscript.retarget.bounded.best_bounded_path`).
    """
    ideal, J, r = _ideal_arm(problem, wrist, elbow, times, options, progress)
    n = len(times)
    if n < 2:
        return ideal
    steps = np.outer(np.diff(times), problem.velocity * options.velocity_scale)
    mu = BOUND_REGULARIZATION * np.eye(len(problem.joints))
    stuck = np.einsum("tr,tr->t", r, r) > _STUCK

    def hessian(idx: np.ndarray) -> np.ndarray:
        Ji = J[idx]
        return np.einsum("tri,trj->tij", Ji, Ji) + mu

    # Gauss-Newton about the ideal path: minimize |r - J d|^2 + mu |d|^2, d = q - ideal
    gradient = np.einsum("tri,tr->ti", J, r)
    q = best_bounded_path(ideal, problem.lower, problem.upper, steps, hessian, gradient, also=stuck)
    elbow_pts = problem.elbow_points(elbow)
    for _ in range(RELINEARIZE):
        # once more, linearized (true forward kinematics) where the bounded path left the ideal one
        moved = np.flatnonzero(np.any(q != ideal, axis=1))
        if not moved.size:
            break
        for t in moved:
            r[t], J[t] = problem.residual_and_jacobian(q[t], wrist[t], elbow_pts[t], options.elbow_weight)
        gradient = np.einsum("tri,tr->ti", J, r + np.einsum("tri,ti->tr", J, q - ideal))
        q = best_bounded_path(ideal, problem.lower, problem.upper, steps, hessian, gradient, also=stuck)
    return q


def _ideal_arm(problem: ArmProblem, wrist: np.ndarray, elbow: np.ndarray, times: np.ndarray,
               options: RetargetOptions, progress: Callable[[int], None] | None = None,
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ideal (position-limited, not step-bounded) path ``(n, k)``, with per frame the
    Jacobian ``(n, 6, k)`` of its last step and the residual ``(n, 6)`` that step predicts."""
    n = len(times)
    k = len(problem.joints)
    out = np.empty((n, k))
    Js = np.empty((n, 6, k))
    rs = np.empty((n, 6))
    if n == 0:
        return out, Js, rs
    elbow_pts = problem.elbow_points(elbow)
    m, d = problem.model, problem.data
    _, fe, fw = problem.frames
    lower, upper = problem.lower, problem.upper
    w = options.elbow_weight
    inv_len = 1.0 / problem.length
    we = w / problem.upper_length
    lam_eye = np.eye(k) * options.damping
    iterations = options.iterations
    tol = options.tolerance
    LWA = pin.LOCAL_WORLD_ALIGNED
    cJJ, uFP, gFJ = pin.computeJointJacobians, pin.updateFramePlacements, pin.getFrameJacobian
    oMf = d.oMf
    J = np.empty((6, k))
    r = np.empty(6)
    dot = np.dot
    try:
        from scipy.linalg.lapack import dposv
    except ImportError:  # pragma: no cover
        dposv = None

    starts = np.vstack([problem.standing[None], _starts(problem, options.first_frame_starts, options.seed)])
    recover_starts = starts[: 1 + min(options.first_frame_starts, 2)]
    ideal, _ = _global(problem, starts, wrist[0], elbow_pts[0], options, options.first_frame_iterations)
    out[0] = ideal
    rs[0], Js[0] = problem.residual_and_jacobian(ideal, wrist[0], elbow_pts[0], w)
    ideal_prev = ideal
    threshold = 0.05 ** 2        # residual cost that triggers a search: ~5% of arm length or ~10 deg
    cooldown, next_search = 8, 0
    for t in range(1, n):
        qi = (ideal + ideal - ideal_prev).clip(lower, upper)
        pt, et = wrist[t], elbow_pts[t]
        cost = 0.0
        q0 = qi
        for _ in range(iterations):
            q0 = qi
            cJJ(m, d, qi)
            uFP(m, d)
            J[:3] = gFJ(m, d, fw, LWA)[:3]
            J[3:] = gFJ(m, d, fe, LWA)[:3]
            J[:3] *= inv_len
            J[3:] *= we
            r[:3] = pt - oMf[fw].translation
            r[3:] = et - oMf[fe].translation
            r[:3] *= inv_len
            r[3:] *= we
            cost = dot(r, r)
            Jt = J.T
            if dposv is not None:
                dq = dposv(dot(Jt, J) + lam_eye, dot(Jt, r))[1]
            else:  # pragma: no cover
                dq = np.linalg.solve(dot(Jt, J) + lam_eye, dot(Jt, r))
            qi = (qi + dq).clip(lower, upper)
            if abs(dq).max() < tol:
                break
        Js[t] = J
        rs[t] = r - dot(J, qi - q0)      # the residual the last (clipped) step predicts at qi
        if cost > threshold and t >= next_search:
            cand, c2 = _global(problem, np.vstack([qi[None], recover_starts]), pt, et, options, 10)
            if c2 < 0.5 * cost:
                qi, ideal = cand, cand       # jump the ideal path; reset its velocity
                rs[t], Js[t] = problem.residual_and_jacobian(qi, pt, et, w)
                cooldown = 8
            else:
                cooldown = min(cooldown * 2, 64)
            next_search = t + cooldown
        ideal_prev, ideal = ideal, qi
        out[t] = qi
        if progress is not None and not t % 64:
            progress(t)
    return out, Js, rs


def _arm_errors(problem: ArmProblem, q: np.ndarray, wrist: np.ndarray, elbow: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame wrist error (fraction of arm length) and elbow direction error (degrees), by FK."""
    n = len(q)
    pts = np.empty((n, 3, 3))
    m, d = problem.model, problem.data
    oMf = d.oMf
    fs, fe, fw = problem.frames
    fk = pin.framesForwardKinematics
    for t in range(n):
        fk(m, d, q[t])
        pts[t, 0] = oMf[fs].translation
        pts[t, 1] = oMf[fe].translation
        pts[t, 2] = oMf[fw].translation
    werr = np.linalg.norm(pts[:, 2] - wrist, axis=1) / problem.length
    u = pts[:, 1] - pts[:, 0]
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    cosang = np.clip(np.sum(u * elbow, axis=1), -1.0, 1.0)
    return werr, np.degrees(np.arccos(cosang))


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

    for a, limb in enumerate(arms):
        side = limb[: -len("_arm")]
        problem = arm_problem(robot, side)
        wrist, elbow = problem.targets(targets)
        cb = None
        if progress is not None:
            cb = lambda t, base=a * n: progress(base + t, total)  # noqa: E731
        qa = solve_arm(problem, wrist, elbow, times, options, cb)
        q[:, list(problem.joints)] = qa
        werr, eerr = _arm_errors(problem, qa, wrist, elbow)
        wrist_err[side], elbow_err[side] = _ro(werr), _ro(eerr)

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
