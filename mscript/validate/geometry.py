"""The robot's collision geometry, built once per robot and cached in-process.

:func:`collision_model` loads the URDF's ``<collision>`` shapes with
Pinocchio (coal underneath), chooses the pairs worth checking, and builds a
convex hull of every mesh. Pairs are every two bodies on different joints,
minus, in this order:

1. the pairs the robot's SRDF disables (``<disable_collisions>``), where the
   robot ships a usable one (:func:`find_srdf`);
2. adjacent bodies: one body's joint is the parent of the other's (they meet
   at that joint, and their meshes always touch there);
3. bodies already touching or overlapping in the standing posture (meshes,
   exact test): they touch by construction, not by motion.

What was removed, and why, is kept in :class:`CollisionModel` so reports and
the benchmark can show it.

A profile may say ``[collision] collada_up_axis = "ignore"``: COLLADA meshes
that declare ``<up_axis>Y_UP</up_axis>`` are then read with their coordinates
as written in the link frame (the loader, assimp, would rotate them by 90
degrees about x to make Z up). example-robot-data's iCub collision meshes
need it (see ``docs/robots.md``).

This module (with the rest of ``mscript.validate``) may import pinocchio.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Mapping

import numpy as np
import pinocchio as pin

try:  # coal ships with Pinocchio >= 3; its classes tell shapes apart.
    import coal
except ImportError:  # pragma: no cover - pin 4 always has coal
    coal = None

from mscript.errors import RobotError
from mscript.robots import Robot

__all__ = ["CollisionModel", "collision_model", "find_srdf", "geometry_points", "bounding_radius"]


@dataclass(frozen=True, eq=False)
class CollisionModel:
    """A robot's collision geometry and the pairs to check.

    Geometry arrays are indexed by geometry object (``mesh.geometryObjects``);
    pair arrays by candidate pair (the order of ``mesh.collisionPairs``, which
    ``hull.collisionPairs`` repeats).

    Attributes:
        robot: the robot's name.
        mesh: Pinocchio geometry model with the URDF's collision shapes; its
            collision pairs are the candidates.
        hull: the same objects with every mesh replaced by its convex hull
            (primitives kept); same pairs, same order.
        body_names: ``(n_geoms,)`` the link each geometry object belongs to.
        pairs: ``(n_pairs, 2)`` geometry indices of the candidate pairs.
        pair_joints: ``(n_pairs, n_joints)`` bool; True where robot joint
            ``j`` (``robot.joint_names`` order) lies on the kinematic path
            between the pair's two bodies, i.e. moving it moves one body
            relative to the other.
        lever: ``(n_joints,)`` metres; an upper bound, valid in every
            posture, of the distance from joint ``j``'s origin to any point of
            any collision shape it carries. A rotation of the joint by
            ``dq`` rad moves no such point by more than ``lever[j] * |dq|``.
        sphere_centres: ``(n_geoms, 3)`` metres, the centre of a sphere
            enclosing each shape, in its parent joint's frame.
        sphere_radii: ``(n_geoms,)`` metres, that sphere's radius. Two
            shapes are at least ``|c_a - c_b| - r_a - r_b`` apart.
        hull_overlaps_at_standing: ``(n_pairs,)`` bool; the convex hulls
            overlap at standing (the meshes do not): these pairs are checked
            on meshes directly, because their hull distance says nothing.
        n_all_pairs: pairs of bodies on different joints, before removal.
        removed: reason (``"srdf"``, ``"adjacent"``, ``"standing"``) ->
            the link-name pairs removed for that reason.
        srdf_path: the SRDF used, or None.
    """

    robot: str
    mesh: pin.GeometryModel
    hull: pin.GeometryModel
    body_names: tuple[str, ...]
    pairs: np.ndarray
    pair_joints: np.ndarray
    lever: np.ndarray
    hull_overlaps_at_standing: np.ndarray
    sphere_centres: np.ndarray
    sphere_radii: np.ndarray
    n_all_pairs: int
    removed: Mapping[str, tuple[tuple[str, str], ...]]
    srdf_path: Path | None

    @property
    def n_pairs(self) -> int:
        return int(len(self.pairs))

    def pair_names(self, k: int) -> tuple[str, str]:
        """The two link names of candidate pair ``k``."""
        a, b = self.pairs[k]
        return self.body_names[a], self.body_names[b]

    @property
    def standing_contacts(self) -> tuple[tuple[str, str], ...]:
        """Non-adjacent link pairs that touch in the standing posture and that
        the SRDF (if any) does not already disable."""
        return self.removed.get("standing", ())


#: The in-process cache: robot key -> CollisionModel.
_CACHE: dict[tuple, CollisionModel] = {}


def _robot_key(robot: Robot, srdf: Path | None) -> tuple:
    st = robot.urdf_path.stat()
    return (str(robot.urdf_path), st.st_mtime_ns, st.st_size, str(robot.package_dir),
            str(srdf) if srdf else None, robot.standing_q.tobytes(),
            tuple(sorted(getattr(robot.profile, "collision", {}).items())))


#: assimp turns a Y_UP COLLADA file Z-up with (x, y, z) -> (x, -z, y); this undoes it.
_UNDO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]).T
_UP_AXIS = re.compile(rb"<up_axis>\s*([XYZ])_UP\s*</up_axis>")


def _collada_up_axis(path: str) -> str | None:
    """The ``<up_axis>`` letter a COLLADA file declares in its header, or None."""
    if not path.lower().endswith(".dae"):
        return None
    try:
        with open(path, "rb") as f:
            head = f.read(8192)
    except OSError:
        return None
    m = _UP_AXIS.search(head)
    return m.group(1).decode() if m else None


def _ignore_collada_up_axis(gm: pin.GeometryModel) -> int:
    """Re-place every Y_UP COLLADA mesh so its file coordinates are link-frame
    coordinates (undo assimp's up-axis rotation); returns how many were moved."""
    fix = pin.SE3(_UNDO_Y_UP, np.zeros(3))
    n = 0
    for g in gm.geometryObjects:
        axis = _collada_up_axis(str(g.meshPath))
        if axis == "Y":
            scale = np.asarray(g.meshScale, dtype=float)
            if not np.allclose(scale, scale[0]):
                raise RobotError(f"collada_up_axis = \"ignore\" needs a uniform mesh scale ({g.meshPath})")
            g.placement = g.placement * fix
            n += 1
        elif axis == "X":
            raise RobotError(f"collada_up_axis = \"ignore\" does not handle X_UP meshes ({g.meshPath})")
    return n


def find_srdf(robot: Robot) -> Path | None:
    """The SRDF that ships with a robot's URDF, if it has a usable one.

    Looks in the ``srdf`` folder beside the URDF's folder (example-robot-data's
    layout: ``talos_data/robots/talos_reduced.urdf`` ->
    ``talos_data/srdf/talos.srdf``) for the file whose stem is the longest
    prefix of the URDF's stem. An SRDF whose ``disable_collisions`` name no
    link of this URDF (iCub's ships one copied from a quadruped) is not
    usable: None.
    """
    folder = robot.urdf_path.parent.parent / "srdf"
    if not folder.is_dir():
        return None
    stem = robot.urdf_path.stem
    cands = [p for p in folder.glob("*.srdf") if stem.startswith(p.stem)]
    if not cands:
        return None
    best = max(cands, key=lambda p: (len(p.stem), -len(p.name)))
    text = best.read_text(encoding="utf-8", errors="replace")
    links = {f.name for f in robot.model.frames if f.type == pin.FrameType.BODY}
    used = re.findall(r'<disable_collisions\s+link1="([^"]+)"\s+link2="([^"]+)"', text)
    if not any(a in links and b in links for a, b in used):
        return None
    return best


def geometry_points(geom) -> np.ndarray:
    """``(n, 3)`` points (metres, in the shape's own frame) whose convex hull
    is the shape or, for round primitives, a close inner approximation
    (spheres: 98 points; cylinders and capsules: rings of 32 points)."""
    if coal is not None and isinstance(geom, coal.BVHModelBase):
        return np.asarray(geom.vertices(), dtype=float).reshape(-1, 3)
    if coal is not None and isinstance(geom, coal.ConvexBase):
        return np.asarray(geom.points(), dtype=float).reshape(-1, 3)
    if coal is not None and isinstance(geom, coal.Box):
        h = np.asarray(geom.halfSide, dtype=float)
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
        return signs * h
    ring = np.linspace(0.0, 2 * np.pi, 32, endpoint=False)
    circle = np.column_stack([np.cos(ring), np.sin(ring), np.zeros_like(ring)])
    if coal is not None and isinstance(geom, coal.Sphere):
        return _sphere_points(float(geom.radius))
    if coal is not None and isinstance(geom, coal.Cylinder):
        r, h = float(geom.radius), float(geom.halfLength)
        return np.vstack([circle * r + [0, 0, -h], circle * r + [0, 0, h]])
    if coal is not None and isinstance(geom, coal.Capsule):
        r, h = float(geom.radius), float(geom.halfLength)
        s = _sphere_points(r)
        return np.vstack([s + [0, 0, -h], s + [0, 0, h]])
    raise RobotError(f"unsupported collision shape {type(geom).__name__}")


def _sphere_points(r: float, n: int = 98) -> np.ndarray:
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    theta = np.pi * (1 + 5 ** 0.5) * i
    pts = np.column_stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)])
    return np.vstack([pts, [[0, 0, -1], [0, 0, 1]]]) * r


def bounding_radius(geom, placement: pin.SE3) -> float:
    """An upper bound (metres) of the distance from the parent joint's origin
    to any point of a shape placed at ``placement`` in the joint frame."""
    c = np.asarray(placement.translation, dtype=float)
    if coal is not None and isinstance(geom, coal.Sphere):
        return float(np.linalg.norm(c) + geom.radius)
    if coal is not None and isinstance(geom, coal.Cylinder):
        return float(np.linalg.norm(c) + np.hypot(geom.radius, geom.halfLength))
    if coal is not None and isinstance(geom, coal.Capsule):
        return float(np.linalg.norm(c) + geom.radius + geom.halfLength)
    pts = geometry_points(geom) @ np.asarray(placement.rotation).T + c
    return float(np.max(np.linalg.norm(pts, axis=1))) if len(pts) else float(np.linalg.norm(c))


def _joint_ids(robot: Robot) -> np.ndarray:
    return np.array([int(robot.model.getJointId(n)) for n in robot.joint_names], dtype=int)


def _ancestors(model: pin.Model, j: int) -> set[int]:
    out = set()
    while j > 0:
        out.add(j)
        j = model.parents[j]
    return out


def _lever_arms(robot: Robot, mesh: pin.GeometryModel, hull: pin.GeometryModel) -> np.ndarray:
    """Per robot joint, metres: see :attr:`CollisionModel.lever`."""
    model = robot.model
    # Distance from a joint's origin to a descendant joint's origin is at most
    # the sum of the joint placements' translations along the chain.
    seg = np.array([np.linalg.norm(model.jointPlacements[j].translation) for j in range(model.njoints)])
    radius: dict[int, float] = {}
    for gm in (mesh, hull):
        for g in gm.geometryObjects:
            radius[g.parentJoint] = max(radius.get(g.parentJoint, 0.0), bounding_radius(g.geometry, g.placement))
    lever = np.zeros(model.njoints)
    for k, rk in radius.items():
        chain = 0.0
        j = k
        while j > 0:
            lever[j] = max(lever[j], chain + rk)
            chain += seg[j]
            j = model.parents[j]
    out = lever[_joint_ids(robot)]
    # Prismatic joints move every carried point by exactly |dq|.
    for i, jid in enumerate(_joint_ids(robot)):
        if model.joints[int(jid)].shortname().startswith("JointModelP"):
            out[i] = max(out[i], 1.0)
    return out


def _bounding_spheres(gm: pin.GeometryModel) -> tuple[np.ndarray, np.ndarray]:
    """Per shape, an enclosing sphere in the parent joint's frame (centre: the
    middle of the shape's box; radius: its farthest point, or exact for
    round primitives)."""
    centres = np.zeros((gm.ngeoms, 3))
    radii = np.zeros(gm.ngeoms)
    for i, g in enumerate(gm.geometryObjects):
        geo, M = g.geometry, g.placement
        R, t = np.asarray(M.rotation), np.asarray(M.translation)
        if coal is not None and isinstance(geo, (coal.Sphere, coal.Cylinder, coal.Capsule)):
            centres[i] = t
            radii[i] = bounding_radius(geo, pin.SE3.Identity())
            continue
        pts = geometry_points(geo)
        c = (pts.min(axis=0) + pts.max(axis=0)) / 2
        centres[i] = R @ c + t
        radii[i] = float(np.max(np.linalg.norm(pts - c, axis=1))) if len(pts) else 0.0
    return centres, radii


def _build_hull_model(mesh: pin.GeometryModel) -> pin.GeometryModel:
    hull = mesh.copy()
    for g in hull.geometryObjects:
        geo = g.geometry
        if coal is not None and isinstance(geo, coal.BVHModelBase):
            if geo.convex is None:
                geo.buildConvexHull(True, "Qt")
            g.geometry = geo.convex
    return hull


def _standing_collisions(robot: Robot, gm: pin.GeometryModel) -> np.ndarray:
    """``(n_pairs,)`` bool: pair k touches or overlaps at standing."""
    gd = pin.GeometryData(gm)
    data = robot.model.createData()
    pin.computeCollisions(robot.model, data, gm, gd, np.asarray(robot.standing_q, dtype=float), False)
    return np.array([gd.collisionResults[k].isCollision() for k in range(len(gm.collisionPairs))], dtype=bool)


def collision_model(robot: Robot) -> CollisionModel:
    """The robot's :class:`CollisionModel`, built once per process.

    Raises :class:`RobotError` if the URDF's collision meshes cannot be loaded.
    """
    srdf = find_srdf(robot)
    key = _robot_key(robot, srdf)
    cached = _CACHE.get(key)
    if cached is not None:
        return cached
    model = robot.model
    dirs = [str(robot.package_dir)] if robot.package_dir is not None else []
    try:
        mesh = pin.buildGeomFromUrdf(model, str(robot.urdf_path), pin.GeometryType.COLLISION, package_dirs=dirs)
    except (RuntimeError, ValueError) as exc:
        raise RobotError(f"cannot load the collision geometry of {robot.urdf_path.name}: {exc}") from None
    if getattr(robot.profile, "collision", {}).get("collada_up_axis") == "ignore":
        _ignore_collada_up_axis(mesh)
    body = tuple(model.frames[g.parentFrame].name for g in mesh.geometryObjects)

    def names(gm: pin.GeometryModel) -> set[tuple[int, int]]:
        return {(cp.first, cp.second) for cp in gm.collisionPairs}

    mesh.addAllCollisionPairs()
    n_all = len(mesh.collisionPairs)
    removed: dict[str, list[tuple[str, str]]] = {"srdf": [], "adjacent": [], "standing": []}
    if srdf is not None:
        before = names(mesh)
        pin.removeCollisionPairs(model, mesh, str(srdf))
        gone = sorted(before - names(mesh))
        removed["srdf"] = [(body[a], body[b]) for a, b in gone]

    keep = []
    for cp in mesh.collisionPairs:
        ja, jb = mesh.geometryObjects[cp.first].parentJoint, mesh.geometryObjects[cp.second].parentJoint
        if model.parents[ja] == jb or model.parents[jb] == ja:
            removed["adjacent"].append((body[cp.first], body[cp.second]))
        else:
            keep.append((cp.first, cp.second))
    mesh.removeAllCollisionPairs()
    for a, b in keep:
        mesh.addCollisionPair(pin.CollisionPair(a, b))

    touching = _standing_collisions(robot, mesh)
    keep = [p for p, t in zip(keep, touching) if not t]
    removed["standing"] = [(body[a], body[b]) for (a, b), t in zip(
        [(cp.first, cp.second) for cp in mesh.collisionPairs], touching) if t]
    mesh.removeAllCollisionPairs()
    for a, b in keep:
        mesh.addCollisionPair(pin.CollisionPair(a, b))

    hull = _build_hull_model(mesh)
    hull_overlap = _standing_collisions(robot, hull)

    jids = _joint_ids(robot)
    pair_joints = np.zeros((len(keep), len(jids)), dtype=bool)
    for k, (a, b) in enumerate(keep):
        ja, jb = mesh.geometryObjects[a].parentJoint, mesh.geometryObjects[b].parentJoint
        path = _ancestors(model, ja) ^ _ancestors(model, jb)
        pair_joints[k] = np.isin(jids, list(path))
    lever = _lever_arms(robot, mesh, hull)
    centres, radii = _bounding_spheres(hull)
    for a in (pair_joints, lever, hull_overlap, centres, radii):
        a.setflags(write=False)
    pairs = np.array(keep, dtype=int).reshape(-1, 2)
    pairs.setflags(write=False)
    cm = CollisionModel(
        robot=robot.name, mesh=mesh, hull=hull, body_names=body, pairs=pairs,
        pair_joints=pair_joints, lever=lever, hull_overlaps_at_standing=hull_overlap,
        sphere_centres=centres, sphere_radii=radii,
        n_all_pairs=n_all, removed=MappingProxyType({k: tuple(v) for k, v in removed.items()}),
        srdf_path=srdf,
    )
    _CACHE[key] = cm
    return cm
