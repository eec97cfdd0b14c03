"""The 3-D scene of a trajectory as Meshcat commands.

The robot's visual geometry is loaded from its URDF with Pinocchio
(``pin.buildGeomFromUrdf(..., VISUAL)``), so the viewer shows the meshes and
placements Pinocchio itself uses. Every mesh becomes one Meshcat
``TriangularMeshGeometry`` (the triangles Pinocchio loaded, with vertices
closer than ``mesh_resolution`` merged), sent once; the motion is a Meshcat
animation of the bodies' transforms only (position and quaternion tracks,
sub-sampled to ``fps``), so a long motion costs little.

Nothing here starts a server: the commands go to a recording "window"
handed to ``meshcat.Visualizer(window=...)``, which packs them the way
Meshcat's own server does (msgpack), and :mod:`mscript.view.page` inlines
them, with Meshcat's viewer, into one HTML file.

Scene layout (Meshcat paths, Z up, metres): ``/meshcat/robot`` is the
robot, lifted so its lowest point at the first sample stands on the grid
(z = 0); ``/meshcat/robot/visuals/<geometry name>`` one node per visual
geometry; ``/meshcat/skeleton/...`` the demonstrator's joints and bones when
a demo is given, beside the robot on its left.
"""

from __future__ import annotations

import base64
import hashlib
import os
import re
import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mscript.errors import MscriptError

__all__ = ["Scene", "build_scene", "static_scene", "import_meshcat", "DEFAULT_FPS", "DEFAULT_MESH_RESOLUTION"]

#: Animation frames per second (the trajectory is sub-sampled to this).
DEFAULT_FPS = 25.0
#: Vertices of one mesh closer than this (metres) are merged (0: exact only).
DEFAULT_MESH_RESOLUTION = 0.001
#: Bones of the canonical skeleton (pairs of :data:`mscript.demos.JOINTS`).
BONES = (
    ("pelvis", "chest"), ("chest", "neck"), ("neck", "head"),
    ("neck", "l_shoulder"), ("l_shoulder", "l_elbow"), ("l_elbow", "l_wrist"), ("l_wrist", "l_hand"),
    ("neck", "r_shoulder"), ("r_shoulder", "r_elbow"), ("r_elbow", "r_wrist"), ("r_wrist", "r_hand"),
)


def import_meshcat():
    """The ``meshcat`` module, or a :class:`MscriptError` saying how to get it."""
    import warnings

    try:
        with warnings.catch_warnings():  # meshcat's server module imports a deprecated zmq loop
            warnings.simplefilter("ignore", DeprecationWarning)
            import meshcat  # noqa: F401
            import meshcat.geometry  # noqa: F401
            import umsgpack  # noqa: F401  (a dependency of meshcat)
    except ImportError as exc:
        raise MscriptError(f"the viewer needs the 'meshcat' package, which is not installed ({exc})",
                           hint="pip install 'mscript[view]'") from None
    return meshcat


@dataclass
class Scene:
    """What the page needs: packed Meshcat commands and how to frame them.

    Attributes:
        commands: msgpack-packed Meshcat commands, in the order to apply them.
        duration: seconds of animation.
        fps: animation frames per second.
        target: ``(3,)`` the point the camera looks at (world, Z up).
        camera: ``(3,)`` where the camera starts (world, Z up).
        n_meshes: visual geometries drawn.
        n_animated: nodes with an animation track.
        mesh_bytes: packed size of the geometry commands.
        animation_bytes: packed size of the animation command.
    """

    commands: list[bytes] = field(default_factory=list)
    duration: float = 0.0
    fps: float = DEFAULT_FPS
    target: np.ndarray = field(default_factory=lambda: np.zeros(3))
    camera: np.ndarray = field(default_factory=lambda: np.array([2.0, 0.0, 1.0]))
    n_meshes: int = 0
    n_animated: int = 0
    mesh_bytes: int = 0
    animation_bytes: int = 0
    #: command index -> its base64 text, for commands that were encoded before
    #: (the robot's meshes, from :func:`static_scene`); the page reuses them.
    encoded: dict[int, str] = field(default_factory=dict)


class _Recorder:
    """A Meshcat "window" that packs commands instead of sending them to a server."""

    def __init__(self) -> None:
        import umsgpack

        self._pack = umsgpack.packb
        self.commands: list[bytes] = []

    def send(self, command) -> None:
        self.send_lowered(command.lower())

    def send_lowered(self, data: dict) -> int:
        blob = self._pack(data)
        self.commands.append(blob)
        return len(blob)


def _f32_ext(a: np.ndarray):
    """A Float32Array for Meshcat's msgpack decoder (extension type 0x17)."""
    import umsgpack

    return umsgpack.Ext(0x17, np.ascontiguousarray(a, dtype="<f4").tobytes())


def _weld(vertices: np.ndarray, faces: np.ndarray, resolution: float) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices closer than ``resolution`` (metres; 0: identical only),
    drop the triangles that collapse and the duplicates."""
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(v) == 0 or len(f) == 0:
        return v.astype(np.float32), f.astype(np.uint32)
    if resolution > 0:
        key = np.floor(v / resolution + 0.5).astype(np.int64)
    else:
        key = v.astype(np.float32).view(np.int32).reshape(-1, 3).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inv = inv.ravel()
    sums = np.zeros((len(first), 3))
    np.add.at(sums, inv, v)
    merged = sums / np.bincount(inv, minlength=len(first))[:, None]
    f2 = inv[f]
    ok = (f2[:, 0] != f2[:, 1]) & (f2[:, 1] != f2[:, 2]) & (f2[:, 0] != f2[:, 2])
    f2 = f2[ok]
    _, keep = np.unique(np.sort(f2, axis=1), axis=0, return_index=True)
    f2 = f2[np.sort(keep)]
    used = np.unique(f2)
    remap = np.full(len(merged), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return merged[used].astype(np.float32), remap[f2].astype(np.uint32)


def _mesh_arrays(geom) -> tuple[np.ndarray, np.ndarray] | None:
    """Vertices (already scaled by the URDF's ``scale``) and triangles of a
    coal BVH mesh, or None if ``geom`` is not one."""
    try:
        import coal
    except ImportError:  # pragma: no cover - pinocchio >= 3 ships coal
        return None
    if not isinstance(geom, coal.BVHModelBase) or geom.num_tris == 0:
        return None
    verts = np.asarray(geom.vertices(), dtype=np.float64).reshape(-1, 3)
    tri = geom.tri_indices
    faces = np.array([[t[0], t[1], t[2]] for t in map(tri, range(geom.num_tris))], dtype=np.int64)
    return verts, faces


def _color(rgba) -> tuple[int, float]:
    rgba = np.clip(np.asarray(rgba, dtype=float).ravel(), 0.0, 1.0)
    if len(rgba) < 3:
        return 0xB4B4B4, 1.0
    rgb = (rgba[:3] * 255).astype(int)
    return int(rgb[0]) * 65536 + int(rgb[1]) * 256 + int(rgb[2]), float(rgba[3]) if len(rgba) > 3 else 1.0


def visual_model(robot):
    """The robot's visual :class:`pinocchio.GeometryModel` (URDF ``<visual>``)."""
    import pinocchio as pin

    dirs = [str(robot.package_dir)] if robot.package_dir is not None else []
    try:
        gm = pin.buildGeomFromUrdf(robot.model, str(robot.urdf_path), pin.GeometryType.VISUAL, package_dirs=dirs)
    except (RuntimeError, ValueError) as exc:
        raise MscriptError(f"cannot load the visual meshes of {robot.urdf_path.name}: {exc}") from None
    if getattr(robot.profile, "collision", {}).get("collada_up_axis") == "ignore":
        # The same COLLADA convention as the collision meshes (see validate.geometry).
        from mscript.validate.geometry import _ignore_collada_up_axis

        _ignore_collada_up_axis(gm)
    return gm


# ------------------------------------------------------------------ the robot's static part

#: Bump when the static part of a scene (the meshes' commands) changes.
SCENE_VERSION = "view-static-1"


@dataclass(frozen=True)
class _StaticItem:
    """One drawn visual geometry: its packed ``set_object`` command(s)."""

    index: int                      # in the visual GeometryModel
    name: str
    blobs: tuple[bytes, ...]        # msgpack-packed Meshcat commands
    encoded: tuple[str, ...]        # the same, base64
    points: np.ndarray | None       # (p, 3) local points for the bounds, or None


@dataclass(frozen=True)
class _StaticScene:
    """What a scene of a robot has whatever the motion: the meshes, packed,
    and a light model of the visual geometries' placements (no meshes)."""

    placements: object              # pin.GeometryModel, tiny placeholder shapes
    items: tuple[_StaticItem, ...]


_STATIC: dict[tuple, _StaticScene] = {}
_STATIC_LOCK = threading.Lock()


def _light_model(gm):
    """A GeometryModel with ``gm``'s objects (names, joints, frames,
    placements) and a tiny sphere for every shape: what
    ``updateGeometryPlacements`` needs, without the meshes."""
    import coal
    import pinocchio as pin

    light = pin.GeometryModel()
    for obj in gm.geometryObjects:
        light.addGeometryObject(pin.GeometryObject(obj.name, int(obj.parentJoint), int(obj.parentFrame),
                                                   pin.SE3(obj.placement), coal.Sphere(1e-3)))
    return light


def _build_static(robot, mesh_resolution: float) -> _StaticScene:
    meshcat = import_meshcat()
    import meshcat.geometry as mg

    rec = _Recorder()
    vis = meshcat.Visualizer(window=rec)
    gm = visual_model(robot)
    items = []
    for g, obj in enumerate(gm.geometryObjects):
        geom = None
        pts = None
        arrays = _mesh_arrays(obj.geometry)
        if arrays is not None:
            verts, faces = _weld(*arrays, mesh_resolution)
            if np.linalg.det(np.diag(np.asarray(obj.meshScale, dtype=float))) < 0:
                faces = faces[:, ::-1].copy()  # a mirrored mesh: keep the faces outward
            if len(faces):
                geom = mg.TriangularMeshGeometry(verts, faces)
                pts = verts
        if geom is None:
            try:
                from pinocchio.visualize.meshcat_visualizer import loadPrimitive

                geom = loadPrimitive(obj)
            except Exception:  # noqa: BLE001 - an unsupported shape is skipped, not fatal
                geom = None
            pts = None
            if geom is not None:
                try:
                    from mscript.validate.geometry import geometry_points

                    pts = geometry_points(obj.geometry)
                except Exception:  # noqa: BLE001
                    pts = None
        if geom is None:
            continue
        color, opacity = _color(obj.meshColor)
        material = mg.MeshPhongMaterial(color=color, shininess=30.0)
        if opacity < 1.0:
            material.transparent = True
            material.opacity = opacity
        before = len(rec.commands)
        vis[f"robot/visuals/{obj.name}"].set_object(geom, material)
        blobs = tuple(rec.commands[before:])
        items.append(_StaticItem(g, obj.name, blobs, tuple(base64.b64encode(b).decode("ascii") for b in blobs),
                                 None if pts is None else np.asarray(pts, dtype=float)))
    return _StaticScene(_light_model(gm), tuple(items))


def _cache_folder() -> Path:
    env = os.environ.get("MSCRIPT_CACHE")
    return (Path(env).expanduser() if env else Path.home() / ".cache" / "mscript") / "view"


def _disk_key(robot, mesh_resolution: float) -> str:
    import meshcat  # noqa: F401
    import pinocchio as pin
    import umsgpack

    from mscript.validate.geometry import _mesh_files

    urdf = Path(robot.urdf_path).read_bytes()
    h = hashlib.sha256()
    for part in (SCENE_VERSION, getattr(pin, "__version__", "?"), repr(getattr(umsgpack, "version", "?")),
                 _meshcat_version(), robot.name, repr(float(mesh_resolution)), str(robot.package_dir),
                 repr(sorted(getattr(robot.profile, "collision", {}).items())), *_mesh_files(robot, urdf)):
        h.update(part.encode())
        h.update(b"\0")
    h.update(urdf)
    return h.hexdigest()


def _meshcat_version() -> str:
    try:
        import importlib.metadata

        return importlib.metadata.version("meshcat")
    except Exception:  # noqa: BLE001
        return "?"


def _store_static(file: Path, key: str, st: _StaticScene) -> None:
    """Write the static part to ``file`` (npz) atomically; skipped if it cannot be written."""
    gm = st.placements
    blobs = [b for it in st.items for b in it.blobs]
    pts = [it.points for it in st.items if it.points is not None]
    arrays = {
        "version": np.array(SCENE_VERSION), "key": np.array(key),
        "geom_names": np.array([o.name for o in gm.geometryObjects], dtype=str),
        "geom_joints": np.array([int(o.parentJoint) for o in gm.geometryObjects], dtype=np.int64),
        "geom_frames": np.array([int(o.parentFrame) for o in gm.geometryObjects], dtype=np.int64),
        "geom_placements": np.array([np.asarray(o.placement.homogeneous) for o in gm.geometryObjects]).reshape(-1, 4, 4),
        "item_index": np.array([it.index for it in st.items], dtype=np.int64),
        "item_blobs": np.array([len(it.blobs) for it in st.items], dtype=np.int64),
        "blob_sizes": np.array([len(b) for b in blobs], dtype=np.int64),
        "blobs": np.frombuffer(b"".join(blobs), dtype=np.uint8),
        "item_points": np.array([-1 if it.points is None else len(it.points) for it in st.items], dtype=np.int64),
        "points": np.vstack(pts) if pts else np.zeros((0, 3)),
    }
    try:
        from mscript.fileio import save_npz_atomic

        save_npz_atomic(file, **arrays)
    except OSError:
        pass


def _load_static(file: Path, key: str) -> _StaticScene | None:
    """The static part written by :func:`_store_static`, or None (a damaged file is removed)."""
    if not file.is_file():
        return None
    try:
        import coal
        import pinocchio as pin

        with np.load(file, allow_pickle=False) as z:
            a = {k: z[k] for k in z.files}
        if str(a["version"]) != SCENE_VERSION or str(a["key"]) != key:
            raise ValueError("another version")
        light = pin.GeometryModel()
        for name, j, f, M in zip(a["geom_names"], a["geom_joints"], a["geom_frames"], a["geom_placements"]):
            light.addGeometryObject(pin.GeometryObject(str(name), int(j), int(f), pin.SE3(np.asarray(M, dtype=float)),
                                                       coal.Sphere(1e-3)))
        raw = a["blobs"].tobytes()
        sizes = a["blob_sizes"].tolist()
        if sum(sizes) != len(raw) or sum(a["item_blobs"].tolist()) != len(sizes):
            raise ValueError("inconsistent")
        offsets = np.concatenate([[0], np.cumsum(sizes)]).tolist()
        all_blobs = [raw[offsets[i]:offsets[i + 1]] for i in range(len(sizes))]
        points = a["points"]
        items, b, p = [], 0, 0
        for index, nb, npts in zip(a["item_index"].tolist(), a["item_blobs"].tolist(), a["item_points"].tolist()):
            blobs = tuple(all_blobs[b:b + nb])
            b += nb
            pts = None
            if npts >= 0:
                pts = points[p:p + npts]
                p += npts
            items.append(_StaticItem(int(index), str(a["geom_names"][index]), blobs,
                                     tuple(base64.b64encode(x).decode("ascii") for x in blobs), pts))
        if p != len(points):
            raise ValueError("inconsistent")
        return _StaticScene(light, tuple(items))
    except Exception:  # noqa: BLE001 - any damage means "not cached"
        try:
            file.unlink()
        except OSError:
            pass
        return None


def static_scene(robot, mesh_resolution: float = DEFAULT_MESH_RESOLUTION, *, disk_cache: bool = True) -> _StaticScene:
    """The part of a robot's scene that does not depend on the motion (its
    meshes as packed Meshcat commands), built once per process and robot and
    kept on disk (``$MSCRIPT_CACHE/view``, keyed by the URDF, its meshes'
    sizes and times, the resolution and the versions)."""
    st = Path(robot.urdf_path).stat()
    key = (str(robot.urdf_path), st.st_mtime_ns, st.st_size, str(robot.package_dir), robot.name,
           repr(sorted(getattr(robot.profile, "collision", {}).items())), float(mesh_resolution), disk_cache)
    cached = _STATIC.get(key)
    if cached is not None:
        return cached
    with _STATIC_LOCK:
        cached = _STATIC.get(key)
        if cached is not None:
            return cached
        static = None
        file = None
        if disk_cache:
            dkey = _disk_key(robot, mesh_resolution)
            file = _cache_folder() / f"{re.sub(r'[^A-Za-z0-9_.-]', '_', robot.name)}-{dkey}.npz"
            static = _load_static(file, dkey)
        if static is None:
            static = _build_static(robot, mesh_resolution)
            if file is not None:
                _store_static(file, dkey, static)
        _STATIC[key] = static
        return static


def _full_q(traj, robot, q_traj: np.ndarray) -> np.ndarray:
    """Trajectory joint columns -> the robot model's configuration vectors
    (joints the trajectory lacks stay at the standing posture)."""
    import pinocchio as pin

    model = robot.model
    col = {n: i for i, n in enumerate(traj.joint_names)}
    out = np.tile(pin.neutral(model), (len(q_traj), 1))
    for j, name in enumerate(robot.joint_names):
        iq = model.joints[model.getJointId(name)].idx_q
        out[:, iq] = q_traj[:, col[name]] if name in col else robot.standing_q[j]
    return out


def _frame_times(duration: float, fps: float) -> np.ndarray:
    n = max(2, int(np.ceil(duration * fps - 1e-9)) + 1)
    times = np.arange(n) / fps
    times[-1] = min(times[-1], duration) if duration > 0 else times[-1]
    return np.minimum(times, max(duration, 0.0))


def _quat_xyzw(R: np.ndarray) -> np.ndarray:
    import pinocchio as pin

    return np.asarray(pin.Quaternion(np.asarray(R, dtype=float)).coeffs(), dtype=float)  # x, y, z, w


def _continuous(quats: np.ndarray) -> np.ndarray:
    """Flip signs so consecutive quaternions stay on one hemisphere."""
    q = quats.copy()
    for i in range(1, len(q)):
        if np.dot(q[i], q[i - 1]) < 0:
            q[i] = -q[i]
    return q


def _track(name: str, kind: str, times: np.ndarray, values: np.ndarray) -> dict:
    return {"name": "." + name, "type": kind, "times": _f32_ext(times),
            "values": _f32_ext(np.asarray(values, dtype=float).ravel())}


def build_scene(traj, robot, *, demo=None, demo_offset: float = 0.0, fps: float = DEFAULT_FPS,
                mesh_resolution: float = DEFAULT_MESH_RESOLUTION) -> Scene:
    """The Meshcat commands that draw ``robot`` and animate ``traj`` on it.

    ``demo`` (a :class:`~mscript.demos.Demo`) adds the demonstrator's
    skeleton beside the robot, its frame ``t`` shown at animation time
    ``t + demo_offset``.
    """
    meshcat = import_meshcat()
    import pinocchio as pin

    if not fps > 0:
        raise MscriptError(f"the viewer's frame rate must be more than 0, not {fps}")
    static = static_scene(robot, mesh_resolution)
    rec = _Recorder()
    vis = meshcat.Visualizer(window=rec)
    scene = Scene(fps=float(fps))

    gm = static.placements
    model = robot.model
    data = model.createData()
    gdata = pin.GeometryData(gm)

    times = _frame_times(traj.duration, fps)
    q_samples = np.array([traj.at_time(float(t))[0] for t in times]) if traj.n_samples else \
        np.tile(robot.standing_q, (len(times), 1))
    qs = _full_q(traj, robot, q_samples)
    scene.duration = float(times[-1])

    # Placements of every visual geometry at every frame.
    n_g = gm.ngeoms
    pos = np.zeros((len(times), n_g, 3))
    rot = np.zeros((len(times), n_g, 3, 3))
    for k, q in enumerate(qs):
        pin.forwardKinematics(model, data, q)
        pin.updateGeometryPlacements(model, data, gm, gdata)
        for g in range(n_g):
            M = gdata.oMg[g]
            pos[k, g] = M.translation
            rot[k, g] = M.rotation

    vis["/Axes"].set_property("visible", False)
    root = "robot"
    lows, highs = [], []
    drawn: list[int] = []
    mesh_bytes = 0
    for item in static.items:
        g = item.index
        for blob, text in zip(item.blobs, item.encoded):
            scene.encoded[len(rec.commands)] = text
            rec.commands.append(blob)
            mesh_bytes += len(blob)
        node = vis[f"{root}/visuals/{item.name}"]
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = rot[0, g], pos[0, g]
        node.set_transform(T)
        if item.points is not None and len(item.points):
            world = np.asarray(item.points) @ rot[0, g].T + pos[0, g]
            lows.append(world.min(axis=0))
            highs.append(world.max(axis=0))
        drawn.append(g)
    if not drawn:
        raise MscriptError(f"robot '{robot.name}' has no visual geometry the viewer can draw")
    scene.n_meshes = len(drawn)
    scene.mesh_bytes = mesh_bytes
    lo = np.min(lows, axis=0) if lows else np.array([-0.3, -0.3, -1.0])
    hi = np.max(highs, axis=0) if highs else np.array([0.3, 0.3, 0.5])
    lift = -float(lo[2])
    T = np.eye(4)
    T[2, 3] = lift
    vis[root].set_transform(T)

    animations = []
    tracks_t = times.astype(float)
    n_anim = 0
    for g in drawn:
        p, R = pos[:, g], rot[:, g]
        if np.ptp(p, axis=0).max() < 1e-6 and np.abs(R - R[0]).max() < 1e-6:
            continue  # this body does not move: no track
        quats = _continuous(np.array([_quat_xyzw(r) for r in R]))
        name = gm.geometryObjects[g].name
        animations.append({
            "path": vis[f"{root}/visuals/{name}"].path.lower(),
            "clip": {"fps": 1.0, "name": "default", "tracks": [
                _track("position", "vector3", tracks_t, p),
                _track("quaternion", "quaternion", tracks_t, quats),
            ]},
        })
        n_anim += 1

    # Framing: the robot's front, from a little above.
    fwd = np.asarray(robot.body_axes, dtype=float)[:, 0]
    left = np.asarray(robot.body_axes, dtype=float)[:, 1]
    fwd = fwd - fwd[2] * np.array([0, 0, 1.0])
    fwd = fwd / (np.linalg.norm(fwd) or 1.0)
    left = np.cross(np.array([0, 0, 1.0]), fwd)
    lo_w, hi_w = lo + [0, 0, lift], hi + [0, 0, lift]
    height = float(hi_w[2] - lo_w[2])
    centre = (lo_w + hi_w) / 2
    width = float(np.ptp(np.array([lo_w, hi_w]) @ left))

    if demo is not None:
        sk, sk_width = _skeleton(vis, demo, demo_offset, times, fwd, left, centre, width, height,
                                 animations)
        n_anim += len(BONES) + 12
        centre = centre + left * (sk / 2)
        width = width + sk_width
    # Vertical field of view 75 degrees (Meshcat's camera); fit the height with
    # a margin, and the width for a 4:3 page.
    half_v = np.tan(np.radians(75.0) / 2)
    # Room is left at the bottom for the overlay's bar (the target sits a
    # little below the middle of the body).
    dist = max(0.78 * height / half_v, 0.7 * width / (half_v * 4 / 3), 0.8)
    scene.target = centre - np.array([0, 0, 0.06 * height])
    # From the front, turned 20 degrees towards the robot's left (depth reads
    # better than head-on), and from a little above.
    view_dir = np.cos(np.radians(20)) * fwd + np.sin(np.radians(20)) * left
    scene.camera = scene.target + view_dir * dist + np.array([0, 0, 0.36 * dist])
    scene.n_animated = n_anim
    if animations:
        scene.animation_bytes = rec.send_lowered({
            "type": "set_animation", "path": "", "animations": animations,
            "options": {"play": False, "repetitions": 1},
        })
    scene.commands = rec.commands
    return scene


def _skeleton(vis, demo, offset, times, fwd, left, robot_centre, robot_width, robot_height,
              animations) -> tuple[float, float]:
    """Add the demonstrator's canonical skeleton, facing like the robot, on
    its left; returns (shift of the view centre, extra width)."""
    import meshcat.geometry as mg

    from mscript.demos import JOINT_INDEX, JOINTS

    P = np.asarray(demo.positions, dtype=float)
    if P.ndim != 3 or P.shape[0] == 0:
        raise MscriptError(f"the demonstration {demo.source} has no frames to show")
    dt = np.asarray(demo.times, dtype=float) - float(demo.times[0])
    # Demo frame at each animation time (held before and after).
    local = np.clip(times - offset, 0.0, dt[-1] if len(dt) else 0.0)
    frames = np.empty((len(times), P.shape[1], 3))
    for j in range(P.shape[1]):
        for a in range(3):
            col = P[:, j, a]
            good = np.isfinite(col)
            frames[:, j, a] = np.interp(local, dt[good], col[good]) if good.any() else 0.0
    # Heading: the demonstrator's forward at the first frame (left x up).
    l_sh, r_sh = frames[0, JOINT_INDEX["l_shoulder"]], frames[0, JOINT_INDEX["r_shoulder"]]
    d_left = l_sh - r_sh
    d_left[2] = 0.0
    if np.linalg.norm(d_left) < 1e-6:
        d_left = np.array([0.0, 1.0, 0.0])
    d_left /= np.linalg.norm(d_left)
    d_fwd = np.cross(d_left, [0.0, 0.0, 1.0])
    # Rotation taking the demo's (fwd, left, up) to the robot's.
    A = np.column_stack([d_fwd, d_left, [0, 0, 1.0]])
    B = np.column_stack([fwd, left, [0, 0, 1.0]])
    R = B @ A.T
    pelvis0 = frames[0, JOINT_INDEX["pelvis"]].copy()
    placed = (frames - pelvis0) @ R.T
    # Stand it on the grid: the canonical skeleton has no feet, so the pelvis
    # goes at its height in the recording if the floor is at z = 0, else 0.95 m;
    # then scale it to the robot's height (head top ~ 0.1 m above the head joint).
    z0 = float(pelvis0[2]) if 0.6 < pelvis0[2] < 1.3 else 0.95
    human_height = z0 + float(placed[0, JOINT_INDEX["head"], 2]) + 0.1
    scale = robot_height / human_height if human_height > 0.3 else 1.0
    placed = (placed + np.array([0, 0, z0])) * scale
    sk_width = float(np.ptp(placed.reshape(-1, 3) @ left)) if placed.size else 0.5
    gap = robot_width / 2 + 0.2 + sk_width / 2
    base = np.array([robot_centre[0], robot_centre[1], 0.0]) + left * gap
    placed = placed + base
    t = times.astype(float)
    joint_mat = mg.MeshPhongMaterial(color=0xE07020, shininess=20.0)
    bone_mat = mg.MeshPhongMaterial(color=0x3070D0, shininess=20.0)
    for j, name in enumerate(JOINTS):
        node = vis[f"skeleton/joints/{name}"]
        node.set_object(mg.Sphere(0.045 if name == "head" else 0.02), joint_mat)
        T = np.eye(4)
        T[:3, 3] = placed[0, j]
        node.set_transform(T)
        animations.append({"path": node.path.lower(), "clip": {"fps": 1.0, "name": "default", "tracks": [
            _track("position", "vector3", t, placed[:, j])]}})
    for a, b in BONES:
        pa, pb = placed[:, JOINT_INDEX[a]], placed[:, JOINT_INDEX[b]]
        vec = pb - pa
        length = np.linalg.norm(vec, axis=1)
        quats = np.array([_y_to(v) for v in vec])
        node = vis[f"skeleton/bones/{a}-{b}"]
        node.set_object(mg.Cylinder(1.0, 0.01), bone_mat)  # unit length along y, scaled per frame
        T = np.eye(4)
        node.set_transform(T)
        animations.append({"path": node.path.lower(), "clip": {"fps": 1.0, "name": "default", "tracks": [
            _track("position", "vector3", t, (pa + pb) / 2),
            _track("quaternion", "quaternion", t, _continuous(quats)),
            _track("scale", "vector3", t, np.column_stack([np.ones_like(length), np.maximum(length, 1e-4),
                                                          np.ones_like(length)])),
        ]}})
    return gap, sk_width + 0.2


def _y_to(v: np.ndarray) -> np.ndarray:
    """Quaternion (x, y, z, w) turning the y axis onto ``v``."""
    n = np.linalg.norm(v)
    if n < 1e-9:
        return np.array([0.0, 0.0, 0.0, 1.0])
    u = v / n
    y = np.array([0.0, 1.0, 0.0])
    c = float(np.dot(y, u))
    if c < -1 + 1e-9:
        return np.array([1.0, 0.0, 0.0, 0.0])
    axis = np.cross(y, u)
    q = np.array([axis[0], axis[1], axis[2], 1.0 + c])
    return q / np.linalg.norm(q)
