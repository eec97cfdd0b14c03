"""``validate(trajectory, robot) -> Report``: the last stage before any output."""

from __future__ import annotations

import time as _time

import numpy as np

from mscript.errors import Diagnostic, RobotError, did_you_mean
from mscript.robots import Robot
from mscript.timing.trajectory import Trajectory
from mscript.validate.balance import check_balance, support_polygon
from mscript.validate.collision import check_collisions
from mscript.validate.geometry import collision_model
from mscript.validate.limits import check_limits
from mscript.validate.report import Report, Violation

__all__ = ["validate", "full_configurations"]


def full_configurations(trajectory: Trajectory, robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    """``(n_samples, robot.n_joints)`` configurations (rad) for the robot's
    model: the trajectory's joints where it has them, standing elsewhere;
    and the ``(n_traj_joints,)`` robot index of each trajectory joint.

    Raises :class:`RobotError` for a joint the robot lacks.
    """
    idx = []
    for name in trajectory.joint_names:
        if name not in robot.joint_names:
            raise RobotError(f"trajectory joint '{name}' is not a joint of robot '{robot.name}'",
                             hint=did_you_mean(name, robot.joint_names))
        idx.append(robot.joint_names.index(name))
    idx = np.array(idx, dtype=int)
    q = np.tile(np.asarray(robot.standing_q, dtype=float), (trajectory.n_samples, 1))
    if idx.size:
        q[:, idx] = np.asarray(trajectory.q, dtype=float)
    return q, idx


def validate(trajectory: Trajectory, robot: Robot, *, collision: bool = True, balance: bool = True,
             margin: float = 0.0, support_margin: float = 0.0, check_rate: float = 25.0,
             rtol: float = 1e-6) -> Report:
    """Check a trajectory before it is written or played.

    Args:
        trajectory: the timed motion (joints a subset of the robot's; the
            others hold the standing posture).
        robot: the robot it is for.
        collision: check self-collision (see :mod:`mscript.validate.collision`).
        balance: check static balance (see :mod:`mscript.validate.balance`).
        margin: metres; two bodies closer than this collide (0: touching).
        support_margin: metres; the centre of mass must stay this far inside
            the support polygon.
        check_rate: Hz of the coarse collision checks (refined to every
            sample near contact).
        rtol: relative tolerance of the limit checks (see
            :mod:`mscript.validate.limits`).

    Returns a :class:`Report`; ``report.ok`` says whether it is safe, and
    ``report.raise_if_failed()`` raises a :class:`ValidationError` with one
    diagnostic per violation.
    """
    t_all = _time.perf_counter()
    seconds: dict[str, float] = {}
    q_full, idx = full_configurations(trajectory, robot)
    times = np.asarray(trajectory.times, dtype=float)
    n = trajectory.n_samples
    warnings: list[Diagnostic] = []
    if trajectory.robot != robot.name:
        warnings.append(Diagnostic(f"the trajectory was made for '{trajectory.robot}', validated on '{robot.name}'",
                                   severity="warning"))

    def time_of(i: int) -> float:
        return float(times[i])

    violations: list[Violation] = []
    t0 = _time.perf_counter()
    lim = check_limits(tuple(trajectory.joint_names), times, np.asarray(trajectory.q, dtype=float),
                       np.asarray(trajectory.qd, dtype=float), np.asarray(trajectory.qdd, dtype=float),
                       trajectory.rate, robot.lower[idx], robot.upper[idx], robot.velocity[idx],
                       robot.acceleration[idx], robot.jerk[idx], rtol=rtol)
    for h in lim.hits:
        t = time_of(h.index)
        violations.append(Violation(h.kind, (trajectory.joint_names[h.joint],), t, h.value, h.limit,
                                    trajectory.source_at(t), time_of(h.first), time_of(h.last)))
    seconds["limits"] = _time.perf_counter() - t0

    coll = None
    cm = None
    if collision or balance:
        cm = collision_model(robot)
    if collision and n:
        t0 = _time.perf_counter()
        coll = check_collisions(cm, robot.model, q_full, trajectory.rate, margin=margin, check_rate=check_rate)
        for h in coll.hits:
            t = time_of(h.index)
            violations.append(Violation("collision", h.bodies, t, h.distance, margin, trajectory.source_at(t),
                                        time_of(h.first), time_of(h.last)))
        seconds["collision"] = _time.perf_counter() - t0

    bal = None
    polygon = None
    if balance and n:
        t0 = _time.perf_counter()
        polygon = support_polygon(robot, cm)
        bal = check_balance(robot, polygon, q_full)
        bad = bal.margins < support_margin
        if bad.any():
            m = np.concatenate([[False], bad, [False]]).astype(np.int8)
            d = np.diff(m)
            for first, last in zip(np.where(d == 1)[0], np.where(d == -1)[0] - 1):
                k = int(first + np.argmin(bal.margins[first:last + 1]))
                t = time_of(k)
                violations.append(Violation("balance", ("centre of mass",), t, float(bal.margins[k]), support_margin,
                                            trajectory.source_at(t), time_of(int(first)), time_of(int(last))))
        if bal.legs_move > 1e-6:
            warnings.append(Diagnostic(
                f"the legs move up to {bal.legs_move:.3g} rad from standing; balance is checked against "
                "the standing feet's support polygon", severity="warning"))
        seconds["balance"] = _time.perf_counter() - t0

    order = {"position": 0, "velocity": 1, "acceleration": 2, "jerk": 3, "collision": 4, "balance": 5}
    violations.sort(key=lambda v: (v.start, v.time, order[v.kind], v.subject))
    seconds["total"] = _time.perf_counter() - t_all
    times_ro = times.copy()
    times_ro.setflags(write=False)
    return Report(robot=robot.name, duration=trajectory.duration, rate=float(trajectory.rate),
                  margins=lim.margins, violations=tuple(violations), collision=coll, balance=bal,
                  support=polygon, warnings=tuple(warnings), seconds=dict(seconds), times=times_ro,
                  sources=tuple(trajectory.source_map))
