"""Static balance: the centre of mass over the support polygon of the standing feet.

The robot stands; content playback moves the upper body only. The support
polygon is the convex hull, on the ground, of the foot soles' collision
geometry in the standing posture:

* the feet are the collision shapes of the links named as ``left_foot`` /
  ``right_foot`` frames in the profile when it names them, else every
  shape that reaches within ``FOOT_TOLERANCE`` of the lowest point of the
  robot at standing (the soles);
* the ground is the horizontal plane (normal: the root link's z axis) through
  that lowest point; the contact points are the foot shapes' points within
  ``CONTACT_TOLERANCE`` of it.

The centre of mass (Pinocchio ``centerOfMass``, every link's inertia in the
URDF) at each sample is projected along z on the ground; its margin is the
signed distance to the polygon's boundary, positive inside (metres).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from mscript.robots import Robot
from mscript.validate.geometry import CollisionModel, geometry_points

__all__ = ["SupportPolygon", "BalanceCheck", "support_polygon", "check_balance", "signed_distance",
           "FOOT_TOLERANCE", "CONTACT_TOLERANCE"]

#: metres: a collision shape reaching this close to the lowest point is a foot.
FOOT_TOLERANCE = 0.01
#: metres: foot points this close to the ground are in contact with it.
CONTACT_TOLERANCE = 0.005


@dataclass(frozen=True, eq=False)
class SupportPolygon:
    """The standing feet's support polygon.

    Attributes:
        vertices: ``(m, 2)`` counter-clockwise polygon vertices, metres, x/y
            in the root link frame.
        ground: metres, the ground's height (z) in the root link frame.
        feet: the link names whose shapes touch the ground.
        leg_joints: indices (``robot.joint_names``) of the joints that move a
            foot; the polygon holds while they stay at standing.
    """

    vertices: np.ndarray
    ground: float
    feet: tuple[str, ...]
    leg_joints: tuple[int, ...]


@dataclass(frozen=True)
class BalanceCheck:
    """The balance check's result.

    Attributes:
        margins: ``(n_samples,)`` metres, signed distance of the projected
            centre of mass to the polygon boundary (positive inside).
        min_margin: metres, the smallest of ``margins``.
        min_index: sample index of ``min_margin``.
        com: ``(3,)`` metres, the centre of mass at ``min_index`` (root frame).
        legs_move: largest deviation of a leg joint from standing, rad.
    """

    margins: np.ndarray
    min_margin: float
    min_index: int
    com: np.ndarray
    legs_move: float


def _cross(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def _convex_hull_2d(points: np.ndarray) -> np.ndarray:
    """``(m, 2)`` counter-clockwise hull of ``(n, 2)`` points (monotone chain)."""
    pts = np.unique(np.round(points, 9), axis=0)
    if len(pts) < 3:
        return pts
    pts = pts[np.lexsort((pts[:, 1], pts[:, 0]))]

    def half(seq):
        out: list[np.ndarray] = []
        for p in seq:
            while len(out) >= 2 and _cross(out[-1] - out[-2], p - out[-2]) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def signed_distance(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """``(n,)`` signed distance (metres, positive inside) of ``(n, 2)`` points
    to the boundary of a convex counter-clockwise ``(m, 2)`` polygon."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    a = polygon
    b = np.roll(polygon, -1, axis=0)
    e = b - a                                                   # (m, 2)
    L = np.linalg.norm(e, axis=1)
    # Distance to each segment (n, m).
    ap = p[:, None, :] - a[None, :, :]
    t = np.clip(np.einsum("nmk,mk->nm", ap, e) / (L ** 2)[None, :], 0.0, 1.0)
    closest = a[None] + t[..., None] * e[None]
    dist = np.linalg.norm(p[:, None, :] - closest, axis=2).min(axis=1)
    # Inside when left of every edge.
    cross = e[None, :, 0] * ap[..., 1] - e[None, :, 1] * ap[..., 0]
    inside = np.all(cross >= 0, axis=1)
    return np.where(inside, dist, -dist)


_POLYGONS: dict[tuple[str, int], "SupportPolygon"] = {}


def support_polygon(robot: Robot, cm: CollisionModel) -> SupportPolygon:
    """The support polygon of ``robot`` standing (see the module docstring);
    computed once per collision model and process."""
    key = (robot.name, id(cm))
    if key not in _POLYGONS:
        _POLYGONS[key] = _support_polygon(robot, cm)
    return _POLYGONS[key]


def _support_polygon(robot: Robot, cm: CollisionModel) -> SupportPolygon:
    model = robot.model
    data = model.createData()
    gd = pin.GeometryData(cm.mesh)
    pin.updateGeometryPlacements(model, data, cm.mesh, gd, np.asarray(robot.standing_q, dtype=float))
    world = []
    for i, g in enumerate(cm.mesh.geometryObjects):
        M = gd.oMg[i]
        pts = geometry_points(g.geometry)
        world.append(pts @ np.asarray(M.rotation).T + np.asarray(M.translation))
    named = [robot.frame_names.get(f"{s}_foot") for s in ("left", "right")]
    if all(named):
        joints = {model.frames[model.getFrameId(n)].parentJoint for n in named}
        feet_idx = [i for i, g in enumerate(cm.mesh.geometryObjects) if g.parentJoint in joints]
        ground = min(float(world[i][:, 2].min()) for i in feet_idx)
    else:
        ground = min(float(w[:, 2].min()) for w in world)
        feet_idx = [i for i, w in enumerate(world) if w[:, 2].min() <= ground + FOOT_TOLERANCE]
    contact = np.vstack([world[i][world[i][:, 2] <= ground + CONTACT_TOLERANCE, :2] for i in feet_idx])
    vertices = _convex_hull_2d(contact)
    vertices.setflags(write=False)
    foot_joints = {cm.mesh.geometryObjects[i].parentJoint for i in feet_idx}
    legs: set[int] = set()
    for j in foot_joints:
        while j > 0:
            legs.add(j)
            j = model.parents[j]
    leg_idx = tuple(i for i, n in enumerate(robot.joint_names) if model.getJointId(n) in legs)
    feet = tuple(dict.fromkeys(cm.body_names[i] for i in feet_idx))
    return SupportPolygon(vertices=vertices, ground=ground, feet=feet, leg_joints=leg_idx)


def check_balance(robot: Robot, polygon: SupportPolygon, q: np.ndarray) -> BalanceCheck:
    """Centre-of-mass margins of ``(n_samples, nq)`` configurations ``q`` (rad)."""
    model = robot.model
    data = model.createData()
    q = np.asarray(q, dtype=float)
    com = np.empty((len(q), 3))
    for s in range(len(q)):
        com[s] = pin.centerOfMass(model, data, q[s], False)
    margins = signed_distance(com[:, :2], polygon.vertices) if len(q) else np.zeros(0)
    margins.setflags(write=False)
    k = int(np.argmin(margins)) if len(q) else 0
    legs = list(polygon.leg_joints)
    legs_move = float(np.max(np.abs(q[:, legs] - np.asarray(robot.standing_q)[legs]))) if legs and len(q) else 0.0
    c = com[k].copy() if len(q) else np.zeros(3)
    c.setflags(write=False)
    return BalanceCheck(margins=margins, min_margin=float(margins[k]) if len(q) else np.inf,
                        min_index=k, com=c, legs_move=legs_move)
