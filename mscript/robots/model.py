"""The :class:`Robot` value: a Pinocchio model plus what its profile says.

``load_robot("g1")`` reads ``library/robots/g1.toml``, finds the URDF inside
example-robot-data, builds the Pinocchio model once per process, and checks
every name the profile uses against the URDF.
"""

from __future__ import annotations

import importlib.metadata
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Mapping

import numpy as np
import pinocchio as pin

from mscript.errors import RobotError, did_you_mean
from mscript.resources import library_dir
from mscript.robots.profile import ARM_ROLES, LIMBS, SIDES, KeepoutSpec, Profile, parse_profile

__all__ = ["Robot", "Keepout", "load_robot", "known_robots", "robot_data_dir", "profile_path"]

#: The in-process model cache: (urdf path, mtime, size) -> pinocchio.Model.
_MODEL_CACHE: dict[tuple[str, int, int], pin.Model] = {}


@dataclass(frozen=True, eq=False)
class Keepout:
    """The profile's ``[keepout]`` table, checked against the URDF. Arrays are read-only.

    Attributes:
        margin: metres a control point sphere keeps from every volume.
        volume_names: ``(V,)`` the volumes' names.
        volume_frames: ``(V,)`` Pinocchio frame ids of the links the volumes are attached to.
        volume_a, volume_b: ``(V, 3)`` segment end points in the link frames, metres
            (``a == b``: a sphere).
        volume_radius: ``(V,)`` metres.
        point_names, point_frames, point_at, point_radius: side -> ``(P,)`` names,
            ``(P,)`` frame ids, ``(P, 3)`` centres in the link frames and ``(P,)`` radii
            of that arm's control points.
    """

    margin: float
    volume_names: tuple[str, ...]
    volume_frames: np.ndarray
    volume_a: np.ndarray
    volume_b: np.ndarray
    volume_radius: np.ndarray
    point_names: Mapping[str, tuple[str, ...]]
    point_frames: Mapping[str, np.ndarray]
    point_at: Mapping[str, np.ndarray]
    point_radius: Mapping[str, np.ndarray]

    def volumes_world(self, model: pin.Model, data: pin.Data) -> tuple[np.ndarray, np.ndarray]:
        """``(V, 3)`` end points a, b in the base frame, for frame placements already in ``data``."""
        a = np.empty((len(self.volume_names), 3))
        b = np.empty_like(a)
        for v, f in enumerate(self.volume_frames):
            M = data.oMf[int(f)]
            a[v] = M.rotation @ self.volume_a[v] + M.translation
            b[v] = M.rotation @ self.volume_b[v] + M.translation
        return a, b

    def points_world(self, side: str, model: pin.Model, data: pin.Data) -> np.ndarray:
        """``(P, 3)`` control point centres in the base frame, for frame placements in ``data``."""
        at = self.point_at[side]
        out = np.empty((len(at), 3))
        for i, f in enumerate(self.point_frames[side]):
            M = data.oMf[int(f)]
            out[i] = M.rotation @ at[i] + M.translation
        return out


def clearances(points: np.ndarray, point_radius: np.ndarray, a: np.ndarray, b: np.ndarray,
               volume_radius: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Surface distances between control point spheres and volumes, metres (negative: overlap).

    Args:
        points: ``(..., P, 3)`` sphere centres; point_radius: ``(P,)``.
        a, b: ``(..., V, 3)`` capsule segment end points; volume_radius: ``(V,)``.
    Returns:
        ``(..., P, V)`` distances and ``(..., P, V, 3)`` unit directions from the
        nearest point of each segment to each centre (the direction that
        increases the distance).
    """
    ab = (b - a)[..., None, :, :]                               # (..., 1, V, 3)
    ap = points[..., :, None, :] - a[..., None, :, :]           # (..., P, V, 3)
    den = np.maximum(np.einsum("...i,...i->...", ab, ab), 1e-18)
    s = np.clip(np.einsum("...i,...i->...", ap, ab) / den, 0.0, 1.0)
    diff = ap - s[..., None] * ab
    dist = np.sqrt(np.einsum("...i,...i->...", diff, diff))
    normal = diff / np.maximum(dist, 1e-12)[..., None]
    return dist - point_radius[:, None] - volume_radius, normal


@dataclass(frozen=True, eq=False)
class Robot:
    """One robot, ready for retargeting. Arrays are read-only.

    Joint arrays are indexed like ``joint_names`` (the URDF's actuated 1-DoF
    joints in Pinocchio's configuration order; ``q[i]`` is joint ``i``).

    Attributes:
        name: the profile's robot name.
        profile: the parsed profile (its ``text`` is part of cache keys).
        urdf_path: the URDF file.
        package_dir: the folder ``package://`` mesh URIs are relative to (the
            ``share`` folder of example-robot-data), or None.
        model: the Pinocchio model (fixed base at the URDF root link).
        joint_names: ``(n_joints,)`` URDF joint names.
        lower, upper: ``(n_joints,)`` content-playback position limits, rad:
            the URDF's, narrowed by the profile's ``[position]`` ranges
            (intersection). IK, timing and validation all use these.
        urdf_lower, urdf_upper: ``(n_joints,)`` the URDF's position limits, rad
            (``model.lowerPositionLimit``/``upperPositionLimit`` keep them too).
        velocity: ``(n_joints,)`` content-playback velocity limits, rad/s:
            min(URDF, profile); a URDF value of 0 counts as unspecified.
        urdf_velocity: ``(n_joints,)`` the URDF's velocity limits, rad/s.
        acceleration: ``(n_joints,)`` rad/s^2 (profile).
        jerk: ``(n_joints,)`` rad/s^3 (profile).
        limbs: limb -> joint indices, for ``left_arm``, ``right_arm``,
            ``head``, ``torso`` (a limb may be empty).
        frame_names: role -> URDF frame name (``torso``, ``head``,
            ``left_shoulder`` ... ``right_wrist``, and ``left_foot``/``right_foot``
            when the profile names the sole links).
        frame_ids: role -> Pinocchio frame id.
        keepout: the profile's ``[keepout]`` volumes and control points
            (:class:`Keepout`), or None when the profile has none.
        standing_q: ``(n_joints,)`` standing posture, rad.
        arm_lengths: side (``left``/``right``) -> (upper, lower) arm segment
            lengths in metres, measured between the profile's frames at the
            standing posture.
        shoulders: side -> ``(3,)`` shoulder frame position at standing,
            metres, in the base (root link) frame.
        body_axes: ``(3, 3)`` the robot's body frame at standing, in the base
            frame; columns are forward, left, up (left from the right to the
            left shoulder, up along the base z axis).
    """

    name: str
    profile: Profile
    urdf_path: Path
    package_dir: Path | None
    model: pin.Model
    joint_names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    urdf_velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    limbs: Mapping[str, tuple[int, ...]]
    frame_names: Mapping[str, str]
    frame_ids: Mapping[str, int]
    standing_q: np.ndarray
    arm_lengths: Mapping[str, tuple[float, float]]
    shoulders: Mapping[str, np.ndarray]
    body_axes: np.ndarray
    urdf_lower: np.ndarray | None = None
    urdf_upper: np.ndarray | None = None
    keepout: Keepout | None = None

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    def joint_index(self, name: str) -> int:
        """Index of a URDF joint name; :class:`RobotError` with a hint if unknown."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise RobotError(f"robot '{self.name}' has no joint '{name}'",
                             hint=did_you_mean(name, self.joint_names)) from None

    def arm_length(self, side: str) -> float:
        """Upper + lower arm length of one side, metres."""
        upper, lower = self.arm_lengths[side]
        return upper + lower

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, {self.n_joints} joints, urdf={self.urdf_path.name!r})"


def known_robots() -> list[str]:
    """Names of the bundled robot profiles (the TOML stems in ``library/robots``)."""
    folder = library_dir() / "robots"
    try:
        return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))
    except (FileNotFoundError, NotADirectoryError):
        return []


def profile_path(name: str) -> Path:
    """The bundled profile file for robot ``name``."""
    return Path(str(library_dir() / "robots" / f"{name}.toml"))


def robot_data_dir() -> Path:
    """example-robot-data's ``share/example-robot-data`` folder.

    Found through the installed distribution's metadata, then the ``cmeel``
    prefix next to any ``sys.path`` entry; ``$EXAMPLE_ROBOT_DATA_DIR``
    overrides both.
    """
    env = os.environ.get("EXAMPLE_ROBOT_DATA_DIR")
    candidates: list[Path] = [Path(env)] if env else []
    rel = Path("cmeel.prefix") / "share" / "example-robot-data"
    try:
        dist = importlib.metadata.distribution("example-robot-data")
        candidates.append(Path(str(dist.locate_file(rel))))
    except importlib.metadata.PackageNotFoundError:
        pass
    for entry in sys.path:
        if entry:
            candidates.append(Path(entry) / rel)
    candidates.append(Path(sys.prefix) / "share" / "example-robot-data")
    for cand in candidates:
        if (cand / "robots").is_dir():
            return cand
    raise RobotError("cannot find example-robot-data's robot models",
                     hint="install it with 'pip install example-robot-data', "
                          "or set EXAMPLE_ROBOT_DATA_DIR to its share/example-robot-data folder")


def _resolve_urdf(urdf: str, profile: Profile) -> Path:
    path = Path(urdf).expanduser()
    tried: list[Path] = []
    if path.is_absolute():
        tried.append(path)
    else:
        if profile.path is not None:
            tried.append(profile.path.parent / path)
        try:
            tried.append(robot_data_dir() / "robots" / path)
        except RobotError:
            pass
        tried.append(Path.cwd() / path)
    for cand in tried:
        if cand.is_file():
            return cand.resolve()
    raise RobotError(f"URDF '{urdf}' not found (looked in: {', '.join(str(t.parent) for t in tried)})")


def _build_model(urdf_path: Path) -> pin.Model:
    st = urdf_path.stat()
    key = (str(urdf_path), st.st_mtime_ns, st.st_size)
    model = _MODEL_CACHE.get(key)
    if model is None:
        try:
            model = pin.buildModelFromUrdf(str(urdf_path))
        except (RuntimeError, ValueError) as exc:
            raise RobotError(f"cannot build a model from URDF {urdf_path}: {exc}") from None
        _MODEL_CACHE[key] = model
    return model


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _names_list(names, limit: int = 400) -> str:
    names = list(names)
    text = ", ".join(names[:limit])
    return text + (f", ... ({len(names) - limit} more)" if len(names) > limit else "")


def load_robot(name_or_profile_path: str | os.PathLike, urdf: str | os.PathLike | None = None) -> Robot:
    """Load a bundled robot by name (``"g1"``) or any profile by path.

    ``urdf`` overrides the profile's URDF (``robot "x.urdf" profile "x.toml"``).
    Raises :class:`RobotError` for an unknown robot, a malformed profile, or a
    profile naming a frame or joint the URDF lacks (listing the valid names).
    """
    spec = str(name_or_profile_path)
    if spec in known_robots():
        path = profile_path(spec)
    else:
        path = Path(spec).expanduser()
        if not path.is_file():
            if path.suffix == ".toml" or os.sep in spec:
                raise RobotError(f"robot profile '{spec}' not found")
            raise RobotError(f"unknown robot '{spec}' (bundled robots: {', '.join(known_robots())})",
                             hint=did_you_mean(spec, known_robots()))
    path = path.resolve()
    profile = parse_profile(path.read_bytes(), path)
    urdf_path = Path(urdf).expanduser().resolve() if urdf is not None else _resolve_urdf(profile.urdf, profile)
    if not urdf_path.is_file():
        raise RobotError(f"URDF '{urdf}' not found")
    return _make_robot(profile, urdf_path)


def _make_robot(profile: Profile, urdf_path: Path) -> Robot:
    model = _build_model(urdf_path)
    where = f"profile {profile.path.name if profile.path else profile.name}"
    urdf_name = urdf_path.name

    joint_names: list[str] = []
    for j in range(1, model.njoints):
        if model.nqs[j] == 0:
            continue
        if model.nqs[j] != 1 or model.nvs[j] != 1:
            raise RobotError(f"{urdf_name}: joint '{model.names[j]}' has {model.nqs[j]} coordinates; "
                             "only 1-DoF joints (revolute, prismatic) are supported")
        joint_names.append(model.names[j])
    idx_q = [model.joints[model.getJointId(n)].idx_q for n in joint_names]
    if sorted(idx_q) != list(range(model.nq)):
        raise RobotError(f"{urdf_name}: unexpected configuration layout")
    order = np.argsort(idx_q)
    joint_names = [joint_names[i] for i in order]
    index = {n: i for i, n in enumerate(joint_names)}

    def joint(name: str, what: str) -> int:
        if name not in index:
            raise RobotError(f"{where}: {what} '{name}' is not a joint of {urdf_name} "
                             f"(valid joints: {_names_list(joint_names)})",
                             hint=did_you_mean(name, joint_names))
        return index[name]

    frame_names_all = [f.name for f in model.frames]
    frame_ids: dict[str, int] = {}
    for role, fname in profile.frames.items():
        if not model.existFrame(fname):
            bodies = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
            raise RobotError(f"{where}: frame {role} = '{fname}' is not a frame of {urdf_name} "
                             f"(valid frames: {_names_list(bodies)})",
                             hint=did_you_mean(fname, frame_names_all))
        frame_ids[role] = model.getFrameId(fname)

    limbs: dict[str, tuple[int, ...]] = {}
    owner: dict[int, str] = {}
    for limb in LIMBS:
        ids = tuple(joint(n, f"[limbs] {limb} joint") for n in profile.limbs[limb])
        for i in ids:
            if i in owner:
                raise RobotError(f"{where}: joint '{joint_names[i]}' is in both {owner[i]} and {limb}")
            owner[i] = limb
        limbs[limb] = ids

    lower = np.array(model.lowerPositionLimit, dtype=float)
    upper = np.array(model.upperPositionLimit, dtype=float)
    if np.any(~np.isfinite(lower)) or np.any(~np.isfinite(upper)) or np.any(lower > upper):
        bad = [joint_names[i] for i in np.where(~np.isfinite(lower) | ~np.isfinite(upper) | (lower > upper))[0]]
        raise RobotError(f"{urdf_name}: joints without finite position limits: {', '.join(bad)}")
    urdf_lower, urdf_upper = lower.copy(), upper.copy()
    lower, upper = _narrow_position(profile, where, urdf_name, joint_names, index, limbs, lower, upper)

    standing = np.zeros(model.nq)
    for name, value in profile.standing.items():
        standing[joint(name, "[standing] joint")] = value
    outside = np.where((standing < lower - 1e-12) | (standing > upper + 1e-12))[0]
    if outside.size:
        i = int(outside[0])
        narrowed = lower[i] != urdf_lower[i] or upper[i] != urdf_upper[i]
        raise RobotError(f"{where}: standing {joint_names[i]} = {standing[i]:g} rad is outside its limits "
                         f"[{lower[i]:g}, {upper[i]:g}]" + (" (URDF narrowed by [position])" if narrowed else "")
                         + ("" if joint_names[i] in profile.standing
                            else " (joints not listed in [standing] stand at 0)"))

    def per_joint(table: Mapping[str, float], what: str, default: float | None) -> np.ndarray:
        out = np.full(model.nq, np.nan if default is None else default)
        if "default" in table:
            out[:] = table["default"]
        for key, value in table.items():
            if key in limbs:
                out[list(limbs[key])] = value
            elif key != "default" and key not in index:
                raise RobotError(f"{where}: [{what}] '{key}' is neither a joint nor a limb of {urdf_name} "
                                 f"(limbs: {', '.join(LIMBS)}; joints: {_names_list(joint_names)})",
                                 hint=did_you_mean(key, [*joint_names, *LIMBS, "default"]))
        for key, value in table.items():
            if key in index:
                out[index[key]] = value
        missing = np.where(np.isnan(out))[0]
        if missing.size:
            raise RobotError(f"{where}: [{what}] gives no limit for {', '.join(joint_names[i] for i in missing[:8])}",
                             hint=f"add 'default = <number>' to [{what}]")
        return out

    urdf_vel = np.array(model.velocityLimit, dtype=float)
    prof_vel = per_joint(profile.velocity, "velocity", np.inf)
    known = urdf_vel > 0
    velocity = np.where(known, np.minimum(urdf_vel, prof_vel), prof_vel)
    driven = sorted(owner)
    if np.any(~np.isfinite(velocity[driven])):
        bad = [joint_names[i] for i in driven if not np.isfinite(velocity[i])]
        raise RobotError(f"{where}: no velocity limit for driven joints {', '.join(bad)} (the URDF has none)",
                         hint="add them (or a 'default') to [velocity]")
    acceleration = per_joint(profile.acceleration, "acceleration", None)
    jerk = per_joint(profile.jerk, "jerk", None)

    data = model.createData()
    pin.framesForwardKinematics(model, data, standing)
    pos = {role: data.oMf[fid].translation.copy() for role, fid in frame_ids.items()}
    arm_lengths = {}
    for side in SIDES:
        s, e, w = (pos[f"{side}_{r}"] for r in ARM_ROLES)
        up, lo = float(np.linalg.norm(e - s)), float(np.linalg.norm(w - e))
        if up < 1e-4 or lo < 1e-4:
            raise RobotError(f"{where}: the {side} shoulder, elbow and wrist frames must be distinct points "
                             f"(upper arm {up:.4f} m, lower arm {lo:.4f} m at standing)")
        arm_lengths[side] = (up, lo)
    left = pos["left_shoulder"] - pos["right_shoulder"]
    up_axis = np.array([0.0, 0.0, 1.0])
    left = left - up_axis * (left @ up_axis)
    if np.linalg.norm(left) < 1e-4:
        raise RobotError(f"{where}: the left and right shoulder frames coincide in the horizontal plane")
    left /= np.linalg.norm(left)
    forward = np.cross(left, up_axis)
    body_axes = np.column_stack([forward, left, up_axis])

    keepout = _keepout(profile.keepout, model, where, urdf_name, limbs, joint_names) if profile.keepout else None

    return Robot(
        name=profile.name, profile=profile, urdf_path=urdf_path,
        package_dir=_package_dir(urdf_path), model=model,
        joint_names=tuple(joint_names), lower=_readonly(lower), upper=_readonly(upper),
        velocity=_readonly(velocity), urdf_velocity=_readonly(urdf_vel),
        acceleration=_readonly(acceleration), jerk=_readonly(jerk),
        limbs=MappingProxyType(limbs), frame_names=profile.frames,
        frame_ids=MappingProxyType(frame_ids), standing_q=_readonly(standing),
        arm_lengths=MappingProxyType(arm_lengths),
        shoulders=MappingProxyType({s: _readonly(pos[f"{s}_shoulder"]) for s in SIDES}),
        body_axes=_readonly(body_axes),
        urdf_lower=_readonly(urdf_lower), urdf_upper=_readonly(urdf_upper), keepout=keepout,
    )


def _keepout(spec: KeepoutSpec, model: pin.Model, where: str, urdf_name: str,
             limbs: Mapping[str, tuple[int, ...]], joint_names: list[str]) -> Keepout:
    """Check ``[keepout]`` against the URDF: every link a frame of it, volumes on links no arm
    joint moves, each side's control points on links that side's arm joints move."""
    bodies = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
    frame_names_all = [f.name for f in model.frames]
    arm_joints = {side: {model.getJointId(joint_names[i]) for i in limbs[f"{side}_arm"]} for side in SIDES}

    def frame(link: str, what: str) -> int:
        if not model.existFrame(link):
            raise RobotError(f"{where}: {what} link '{link}' is not a frame of {urdf_name} "
                             f"(valid frames: {_names_list(bodies)})", hint=did_you_mean(link, frame_names_all))
        return int(model.getFrameId(link))

    def moved_by(fid: int) -> set[str]:
        sides = set()
        j = int(model.frames[fid].parentJoint)
        while j > 0:
            for side in SIDES:
                if j in arm_joints[side]:
                    sides.add(side)
            j = int(model.parents[j])
        return sides

    vframes = []
    for v in spec.volumes:
        fid = frame(v.link, f"[keepout.volumes] {v.name}")
        if moved_by(fid):
            raise RobotError(f"{where}: [keepout.volumes] {v.name} is on '{v.link}', which an arm moves; "
                             "keep-out volumes belong on the body (torso, pelvis, hips, thighs, head)")
        vframes.append(fid)
    names, frames, at, radius = {}, {}, {}, {}
    for side in SIDES:
        pts = spec.points[side]
        fids = []
        for p in pts:
            fid = frame(p.link, f"[keepout.{side}] {p.name}")
            if side not in moved_by(fid):
                raise RobotError(f"{where}: [keepout.{side}] {p.name} is on '{p.link}', which the {side} arm's "
                                 f"joints ({', '.join(joint_names[i] for i in limbs[f'{side}_arm'])}) do not move")
            fids.append(fid)
        names[side] = tuple(p.name for p in pts)
        frames[side] = _readonly_int(fids)
        at[side] = _readonly([p.at for p in pts])
        radius[side] = _readonly([p.radius for p in pts])
    ro = MappingProxyType
    return Keepout(
        margin=spec.margin, volume_names=tuple(v.name for v in spec.volumes), volume_frames=_readonly_int(vframes),
        volume_a=_readonly([v.a for v in spec.volumes]), volume_b=_readonly([v.b for v in spec.volumes]),
        volume_radius=_readonly([v.radius for v in spec.volumes]),
        point_names=ro(names), point_frames=ro(frames), point_at=ro(at), point_radius=ro(radius),
    )


def _readonly_int(a) -> np.ndarray:
    a = np.array(a, dtype=int)
    a.setflags(write=False)
    return a


def _narrow_position(profile: Profile, where: str, urdf_name: str, joint_names: list[str],
                     index: Mapping[str, int], limbs: Mapping[str, tuple[int, ...]],
                     lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The URDF's position limits intersected with the profile's ``[position]``
    ranges (a joint's own entry beats its limb's). An unknown key, or a range
    whose intersection with the URDF's is empty, is a :class:`RobotError`."""
    lower, upper = lower.copy(), upper.copy()
    chosen: dict[int, tuple[str, tuple[float, float]]] = {}
    for key, rng in profile.position.items():
        if key in limbs:
            for i in limbs[key]:
                chosen.setdefault(i, (key, rng))
        elif key not in index:
            raise RobotError(f"{where}: [position] '{key}' is neither a joint nor a limb of {urdf_name} "
                             f"(limbs: {', '.join(LIMBS)}; joints: {_names_list(joint_names)})",
                             hint=did_you_mean(key, [*joint_names, *LIMBS]))
    for key, rng in profile.position.items():
        if key in index:
            chosen[index[key]] = (key, rng)
    for i, (key, (lo, hi)) in sorted(chosen.items()):
        new_lo, new_hi = max(lower[i], lo), min(upper[i], hi)
        if not new_lo <= new_hi:
            via = "" if key == joint_names[i] else f" (from limb {key})"
            raise RobotError(f"{where}: [position] {joint_names[i]} = [{lo:g}, {hi:g}]{via} does not overlap "
                             f"its URDF range [{lower[i]:g}, {upper[i]:g}] rad in {urdf_name}")
        lower[i], upper[i] = new_lo, new_hi
    return lower, upper


def _package_dir(urdf_path: Path) -> Path | None:
    """The folder that ``package://example-robot-data/...`` resolves against."""
    for parent in urdf_path.parents:
        if parent.name == "example-robot-data":
            return parent.parent
    try:
        return robot_data_dir().parent
    except RobotError:
        return None
