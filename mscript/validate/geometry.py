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

**Disk cache.** Building this takes about a second on g1 (assimp loading
170,000 triangles, building their BVHs, mesh tests at standing, Qhull), so
what it derives is kept in ``$MSCRIPT_CACHE/geometry`` (default
``~/.cache/mscript/geometry``), keyed by a SHA-256 of the URDF bytes, the
profile text, the SRDF bytes, the mesh files' sizes and times, the standing
posture, the Pinocchio and coal versions and :data:`GEOMETRY_VERSION`: an
``.npz`` (the pairs kept and removed, lever arms, bounding spheres, standing
overlaps, the hull vertices), the hull model as Pinocchio's own binary
serialization (``.hull.bin``: the coal convex objects exactly as built, with
their vertex order, faces, normals and neighbours, so every GJK query gives
the same bits) and the exact meshes likewise (``.mesh.bin``, with their
BVHs). Files are written atomically and checked (size, CRC-32, consistency
with the ``.npz``) when read; a damaged or stale file is ignored and the
model is rebuilt. :attr:`CollisionModel.mesh` is loaded on first use only.

A profile may say ``[collision] collada_up_axis = "ignore"``: COLLADA meshes
that declare ``<up_axis>Y_UP</up_axis>`` are then read with their coordinates
as written in the link frame (the loader, assimp, would rotate them by 90
degrees about x to make Z up). example-robot-data's iCub collision meshes
need it (see ``docs/robots.md``).

This module (with the rest of ``mscript.validate``) may import pinocchio.
"""

from __future__ import annotations

import hashlib
import mmap
import os
import re
import threading
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Callable, Mapping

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
            collision pairs are the candidates. Loaded on first use (from
            the disk cache when it has it, else from the URDF).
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
    #: Makes :attr:`mesh` (called once, on first use).
    mesh_loader: Callable[[], pin.GeometryModel] = field(repr=False)
    _loaded: dict = field(default_factory=dict, repr=False)

    @property
    def mesh(self) -> pin.GeometryModel:
        mesh = self._loaded.get("mesh")
        if mesh is None:
            with _MESH_LOCK:
                mesh = self._loaded.get("mesh")
                if mesh is None:
                    mesh = self._loaded["mesh"] = self.mesh_loader()
        return mesh

    @property
    def mesh_loaded(self) -> bool:
        """Whether :attr:`mesh` has been loaded yet."""
        return "mesh" in self._loaded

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
_MESH_LOCK = threading.RLock()

#: Bump when what :func:`collision_model` derives changes, so old disk entries are not reused.
GEOMETRY_VERSION = "collision-geometry-1"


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


def collision_model(robot: Robot, *, disk_cache: bool = True) -> CollisionModel:
    """The robot's :class:`CollisionModel`, built once per process.

    With ``disk_cache`` (the default) it is read from, or written to, the
    disk cache (see the module documentation); the result is the same.

    Raises :class:`RobotError` if the URDF's collision meshes cannot be loaded.
    """
    srdf = find_srdf(robot)
    key = _robot_key(robot, srdf)
    cached = _CACHE.get(key)
    if cached is not None:
        return cached
    folder = _disk_folder() if disk_cache else None
    cm = None
    if folder is not None:
        dkey = disk_key(robot, srdf)
        cm = _load(folder, dkey, robot, srdf)
    if cm is None:
        cm = _build(robot, srdf)
        if folder is not None:
            _store(folder, dkey, cm)
    _CACHE[key] = cm
    return cm


def _load_urdf_meshes(robot: Robot) -> pin.GeometryModel:
    """The URDF's collision shapes (no collision pairs)."""
    dirs = [str(robot.package_dir)] if robot.package_dir is not None else []
    try:
        mesh = pin.buildGeomFromUrdf(robot.model, str(robot.urdf_path), pin.GeometryType.COLLISION,
                                     package_dirs=dirs)
    except (RuntimeError, ValueError) as exc:
        raise RobotError(f"cannot load the collision geometry of {robot.urdf_path.name}: {exc}") from None
    if getattr(robot.profile, "collision", {}).get("collada_up_axis") == "ignore":
        _ignore_collada_up_axis(mesh)
    return mesh


def _build(robot: Robot, srdf: Path | None) -> CollisionModel:
    """Build the collision model from the URDF (the slow path)."""
    model = robot.model
    mesh = _load_urdf_meshes(robot)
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
        robot=robot.name, hull=hull, body_names=body, pairs=pairs,
        pair_joints=pair_joints, lever=lever, hull_overlaps_at_standing=hull_overlap,
        sphere_centres=centres, sphere_radii=radii,
        n_all_pairs=n_all, removed=MappingProxyType({k: tuple(v) for k, v in removed.items()}),
        srdf_path=srdf, mesh_loader=lambda: mesh,
    )
    cm.mesh  # noqa: B018 - built here: load it now
    return cm



# ------------------------------------------------------------------ the disk cache

def _disk_folder() -> Path:
    """``$MSCRIPT_CACHE/geometry`` (default ``~/.cache/mscript/geometry``)."""
    env = os.environ.get("MSCRIPT_CACHE")
    return (Path(env).expanduser() if env else Path.home() / ".cache" / "mscript") / "geometry"


_MESH_REF = re.compile(rb'filename\s*=\s*"([^"]+)"')


def _mesh_files(robot: Robot, urdf: bytes) -> list[str]:
    """``path size mtime`` of every file the URDF names (the meshes), as found
    on disk the way the loader looks for them (``package://`` in the package
    directory, relative paths beside the URDF)."""
    out = []
    for ref in sorted(set(_MESH_REF.findall(urdf))):
        name = ref.decode("utf-8", "replace")
        if name.startswith("package://"):
            cands = [Path(robot.package_dir) / name[len("package://"):]] if robot.package_dir is not None else []
        elif name.startswith("file://"):
            cands = [Path(name[len("file://"):])]
        else:
            cands = [Path(name) if os.path.isabs(name) else robot.urdf_path.parent / name]
        stat = "missing"
        for c in cands:
            try:
                st = c.stat()
            except OSError:
                continue
            stat = f"{c} {st.st_size} {st.st_mtime_ns}"
            break
        out.append(f"{name} -> {stat}")
    return out


def disk_key(robot: Robot, srdf: Path | None) -> str:
    """Hex SHA-256 of everything :func:`collision_model` derives its result from."""
    h = hashlib.sha256()

    def part(b: bytes | str) -> None:
        h.update(b if isinstance(b, bytes) else b.encode())
        h.update(b"\0")

    urdf = robot.urdf_path.read_bytes()
    text = robot.profile.text
    part(GEOMETRY_VERSION)
    part(getattr(pin, "__version__", "?"))
    part(str(getattr(coal, "__version__", "?")))
    part(robot.name)
    part(urdf)
    part(text if isinstance(text, bytes) else str(text))
    part(srdf.read_bytes() if srdf is not None else b"no srdf")
    part(str(robot.package_dir))
    part(np.asarray(robot.standing_q, dtype=float).tobytes())
    part(repr(tuple(robot.joint_names)))
    part(repr(sorted(getattr(robot.profile, "collision", {}).items())))
    for line in _mesh_files(robot, urdf):
        part(line)
    return h.hexdigest()


def _files(folder: Path, robot_name: str, key: str) -> tuple[Path, Path, Path]:
    stem = re.sub(r"[^A-Za-z0-9_.-]", "_", robot_name) + "-" + key
    return folder / f"{stem}.npz", folder / f"{stem}.hull.bin", folder / f"{stem}.mesh.bin"


def _crc(file: Path) -> tuple[int, int]:
    """(size, CRC-32) of a file."""
    with open(file, "rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        if size == 0:
            return 0, 0
        with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
            return size, zlib.crc32(mm)


def _replace_atomically(folder: Path, target: Path, write: Callable[[str], None]) -> None:
    from mscript.fileio import replace_atomically

    replace_atomically(target, write)


def _pairs_of(gm: pin.GeometryModel) -> np.ndarray:
    return np.array([(cp.first, cp.second) for cp in gm.collisionPairs], dtype=int).reshape(-1, 2)


def _convex_points(hull: pin.GeometryModel) -> tuple[np.ndarray, np.ndarray]:
    """Per geometry object: its convex hull's vertices (none for primitives);
    ``(points (p, 3), counts (n_geoms,))``."""
    pts, counts = [], []
    for g in hull.geometryObjects:
        geo = g.geometry
        if coal is not None and isinstance(geo, coal.ConvexBase):
            p = np.asarray(geo.points(), dtype=float).reshape(-1, 3)
        else:
            p = np.zeros((0, 3))
        pts.append(p)
        counts.append(len(p))
    return (np.vstack(pts) if pts else np.zeros((0, 3))), np.array(counts, dtype=np.int64)


def _names_array(pairs) -> np.ndarray:
    return np.array([list(p) for p in pairs], dtype=str).reshape(-1, 2)


def _store(folder: Path, key: str, cm: CollisionModel) -> None:
    """Write ``cm`` to the disk cache; a cache that cannot be written is skipped."""
    npz, hull_file, mesh_file = _files(folder, cm.robot, key)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        _replace_atomically(folder, mesh_file, cm.mesh.saveToBinary)
        _replace_atomically(folder, hull_file, cm.hull.saveToBinary)
        mesh_size, mesh_crc = _crc(mesh_file)
        hull_size, hull_crc = _crc(hull_file)
        points, counts = _convex_points(cm.hull)
        arrays = {
            "version": np.array(GEOMETRY_VERSION), "key": np.array(key), "robot": np.array(cm.robot),
            "body_names": np.array(cm.body_names, dtype=str), "pairs": np.asarray(cm.pairs),
            "pair_joints": np.asarray(cm.pair_joints), "lever": np.asarray(cm.lever),
            "hull_overlaps_at_standing": np.asarray(cm.hull_overlaps_at_standing),
            "sphere_centres": np.asarray(cm.sphere_centres), "sphere_radii": np.asarray(cm.sphere_radii),
            "n_all_pairs": np.array(cm.n_all_pairs), "srdf_path": np.array(str(cm.srdf_path or "")),
            "removed_reasons": np.array(list(cm.removed), dtype=str),
            "hull_points": points, "hull_point_counts": counts,
            "files": np.array([hull_file.name, mesh_file.name]),
            "sizes": np.array([hull_size, mesh_size], dtype=np.int64),
            "crcs": np.array([hull_crc, mesh_crc], dtype=np.int64),
        }
        for reason, pairs in cm.removed.items():
            arrays[f"removed_{reason}"] = _names_array(pairs)

        def write(tmp: str) -> None:
            with open(tmp, "wb") as fh:
                np.savez(fh, **arrays)

        _replace_atomically(folder, npz, write)
        _prune(folder, npz)
    except (OSError, RuntimeError, ValueError):
        pass


#: Entries kept per robot name (the meshes of g1 take 93 MB): older ones, for
#: URDFs or profiles since changed, are removed when a new one is written.
KEEP_PER_ROBOT = 2


def _prune(folder: Path, newest: Path) -> None:
    prefix = newest.name.rsplit("-", 1)[0] + "-"
    entries = []
    for f in folder.glob(prefix + "*.npz"):
        if len(f.name) - len(prefix) != 64 + len(".npz"):  # another robot whose name starts alike
            continue
        try:
            entries.append((f.stat().st_mtime_ns, f))
        except OSError:
            pass
    entries.sort(reverse=True)
    for _, f in entries[KEEP_PER_ROBOT:]:
        if f == newest:
            continue
        stem = f.name[: -len(".npz")]
        for g in (f, folder / f"{stem}.hull.bin", folder / f"{stem}.mesh.bin"):
            try:
                g.unlink()
            except OSError:
                pass


def _read_binary(file: Path, size: int, crc: int) -> pin.GeometryModel:
    """A GeometryModel saved by :func:`_store`; raises if the file is not the one written."""
    if _crc(file) != (size, crc):
        raise ValueError(f"{file.name} is damaged")
    gm = pin.GeometryModel()
    gm.loadFromBinary(str(file))
    return gm


def _load(folder: Path, key: str, robot: Robot, srdf: Path | None) -> CollisionModel | None:
    """The cached model, or None when absent or unusable (damaged files are removed)."""
    npz, hull_file, mesh_file = _files(folder, robot.name, key)
    if not npz.is_file():
        return None
    try:
        with np.load(npz, allow_pickle=False) as z:
            a = {k: z[k] for k in z.files}
        if str(a["version"]) != GEOMETRY_VERSION or str(a["key"]) != key:
            raise ValueError("another version")
        names = tuple(str(x) for x in a["files"])
        if names != (hull_file.name, mesh_file.name):
            raise ValueError("other files")
        sizes, crcs = [int(x) for x in a["sizes"]], [int(x) for x in a["crcs"]]
        body = tuple(str(x) for x in a["body_names"])
        pairs = np.asarray(a["pairs"], dtype=int).reshape(-1, 2)
        n_geoms = len(body)
        n_pairs = len(pairs)
        hull = _read_binary(hull_file, sizes[0], crcs[0])
        points, counts = _convex_points(hull)
        if (hull.ngeoms != n_geoms or not np.array_equal(_pairs_of(hull), pairs)
                or not np.array_equal(counts, a["hull_point_counts"]) or not np.array_equal(points, a["hull_points"])
                or a["pair_joints"].shape != (n_pairs, robot.n_joints) or a["lever"].shape != (robot.n_joints,)
                or a["hull_overlaps_at_standing"].shape != (n_pairs,)
                or a["sphere_centres"].shape != (n_geoms, 3) or a["sphere_radii"].shape != (n_geoms,)):
            raise ValueError("inconsistent")
        removed = {str(r): tuple((str(x), str(y)) for x, y in a[f"removed_{r}"]) for r in a["removed_reasons"]}
        stored_srdf = str(a["srdf_path"])
        if stored_srdf != str(srdf or ""):
            raise ValueError("another SRDF")
    except Exception:  # noqa: BLE001 - any damage means "not cached"
        for f in (npz, hull_file):
            try:
                f.unlink()
            except OSError:
                pass
        return None

    def ro(x, dtype):
        x = np.array(x, dtype=dtype)
        x.setflags(write=False)
        return x

    def load_mesh() -> pin.GeometryModel:
        try:
            mesh = _read_binary(mesh_file, sizes[1], crcs[1])
            if mesh.ngeoms == n_geoms and np.array_equal(_pairs_of(mesh), pairs):
                return mesh
        except Exception:  # noqa: BLE001 - damaged: load the URDF's meshes instead
            pass
        try:
            mesh_file.unlink()
        except OSError:
            pass
        mesh = _load_urdf_meshes(robot)
        for ga, gb in pairs:
            mesh.addCollisionPair(pin.CollisionPair(int(ga), int(gb)))
        return mesh

    return CollisionModel(
        robot=robot.name, hull=hull, body_names=body, pairs=ro(pairs, int),
        pair_joints=ro(a["pair_joints"], bool), lever=ro(a["lever"], float),
        hull_overlaps_at_standing=ro(a["hull_overlaps_at_standing"], bool),
        sphere_centres=ro(a["sphere_centres"], float), sphere_radii=ro(a["sphere_radii"], float),
        n_all_pairs=int(a["n_all_pairs"]), removed=MappingProxyType(removed), srdf_path=srdf,
        mesh_loader=load_mesh,
    )
