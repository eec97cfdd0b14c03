"""Robot profiles: the small TOML file that says how to use a URDF.

A profile names the URDF, the frames that play shoulder, elbow, wrist (per
side), head and torso, the joints of each limb, a standing posture, and the
limits a URDF lacks (acceleration, jerk) or states too high for playback
near people (velocity), optional content position ranges that narrow the
URDF's, and optional collision-geometry settings. The format is documented
in ``docs/robots.md``.

This module only parses and checks the file's shape; checking names against
the URDF happens in :mod:`mscript.robots.model`.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Mapping

from mscript.errors import RobotError

__all__ = ["Profile", "LIMBS", "SIDES", "ARM_ROLES", "FOOT_ROLE", "COLLISION_KEYS", "KeepoutVolume",
           "ControlPoint", "KeepoutSpec", "parse_profile"]

#: The limbs a profile defines, in this order.
LIMBS: tuple[str, ...] = ("left_arm", "right_arm", "head", "torso")
SIDES: tuple[str, ...] = ("left", "right")
ARM_ROLES: tuple[str, ...] = ("shoulder", "elbow", "wrist")
#: The optional per-side frame key naming the foot's sole link (``left_foot``, ``right_foot``).
FOOT_ROLE = "foot"
_LIMIT_TABLES = ("velocity", "acceleration", "jerk")
#: Keys of the optional ``[collision]`` table and their allowed values (first: the default).
COLLISION_KEYS: Mapping[str, tuple[str, ...]] = MappingProxyType({
    # "ignore": undo the rotation a COLLADA mesh's <up_axis>Y_UP</up_axis> makes
    # the mesh loader (assimp) apply, i.e. read the mesh's coordinates as written
    # in the link frame, as the URDF author meant (see docs/robots.md, iCub).
    "collada_up_axis": ("apply", "ignore"),
})


@dataclass(frozen=True)
class KeepoutVolume:
    """One keep-out volume of ``[keepout.volumes]``: a capsule (segment ``a``-``b``
    swept by a sphere of ``radius``) or a sphere (``b == a``), in the frame of ``link``, metres."""

    name: str
    link: str
    a: tuple[float, float, float]
    b: tuple[float, float, float]
    radius: float

    @property
    def is_sphere(self) -> bool:
        return self.a == self.b


@dataclass(frozen=True)
class ControlPoint:
    """One arm control point of ``[keepout.left]``/``[keepout.right]``: a sphere of
    ``radius`` centred at ``at`` in the frame of ``link`` (a link the arm carries), metres."""

    name: str
    link: str
    at: tuple[float, float, float]
    radius: float


@dataclass(frozen=True)
class KeepoutSpec:
    """The ``[keepout]`` table: volumes on the body, control points on the arms.

    Every control point sphere must stay ``margin`` metres outside every volume.
    """

    margin: float
    volumes: tuple[KeepoutVolume, ...]
    points: Mapping[str, tuple[ControlPoint, ...]]


@dataclass(frozen=True)
class Profile:
    """A parsed robot profile (names and numbers only, nothing checked against a URDF).

    Attributes:
        path: the TOML file, or None for a profile built in memory.
        text: the TOML bytes (part of cache keys).
        name: robot name.
        urdf: the URDF as written in the profile (relative to
            example-robot-data's ``robots/`` folder, or to the profile's
            folder, or absolute).
        frames: role -> frame name; roles are ``torso``, ``head``,
            ``left_shoulder`` ... ``right_wrist``, and, when the profile names
            them, ``left_foot``/``right_foot`` (the sole links).
        limbs: limb -> joint names (URDF), for every limb in :data:`LIMBS`.
        standing: joint -> angle, rad (joints not listed stand at 0).
        velocity, acceleration, jerk: key -> limit (rad/s, rad/s^2, rad/s^3);
            a key is a joint name, a limb name or ``default``; joints
            override limbs, limbs override the default.
        position: key -> ``(lower, upper)`` rad, content-playback ranges that
            narrow the URDF's (the loader intersects them); a key is a joint
            or a limb name (joints override limbs); empty when absent.
        collision: ``[collision]`` settings, key -> value (see
            :data:`COLLISION_KEYS`); empty when absent.
        keepout: the ``[keepout]`` table (:class:`KeepoutSpec`), or None when absent.
    """

    path: Path | None
    text: bytes
    name: str
    urdf: str
    frames: Mapping[str, str]
    limbs: Mapping[str, tuple[str, ...]]
    standing: Mapping[str, float]
    velocity: Mapping[str, float]
    acceleration: Mapping[str, float]
    jerk: Mapping[str, float]
    position: Mapping[str, tuple[float, float]] = field(default_factory=lambda: MappingProxyType({}))
    collision: Mapping[str, str] = field(default_factory=lambda: MappingProxyType({}))
    keepout: KeepoutSpec | None = None


def _fail(where: str, message: str, hint: str | None = None) -> RobotError:
    return RobotError(f"{where}: {message}", hint=hint)


def parse_profile(text: bytes, path: Path | None = None) -> Profile:
    """Parse profile TOML bytes; raise :class:`RobotError` on a malformed file."""
    where = str(path) if path is not None else "<profile>"
    try:
        data = tomllib.loads(text.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise _fail(where, f"not valid TOML ({exc})") from None

    known = {"name", "urdf", "frames", "limbs", "standing", "position", "collision", "keepout", *_LIMIT_TABLES}
    for key in data:
        if key not in known:
            from mscript.errors import did_you_mean
            raise _fail(where, f"unknown key '{key}'", did_you_mean(key, known))

    name = data.get("name") or (path.stem if path is not None else "robot")
    urdf = data.get("urdf")
    if not isinstance(urdf, str) or not urdf:
        raise _fail(where, "missing 'urdf = \"...\"' (path relative to example-robot-data's robots/ folder)")

    frames_tbl = data.get("frames")
    if not isinstance(frames_tbl, dict):
        raise _fail(where, "missing [frames] table (torso, head, and [frames.left]/[frames.right] with shoulder, elbow, wrist)")
    frames: dict[str, str] = {}
    for role in ("torso", "head"):
        value = frames_tbl.get(role)
        if not isinstance(value, str):
            raise _fail(where, f"[frames] needs '{role} = \"<frame name>\"'")
        frames[role] = value
    for side in SIDES:
        tbl = frames_tbl.get(side)
        if not isinstance(tbl, dict):
            raise _fail(where, f"missing [frames.{side}] with shoulder, elbow, wrist")
        for role in ARM_ROLES:
            value = tbl.get(role)
            if not isinstance(value, str):
                raise _fail(where, f"[frames.{side}] needs '{role} = \"<frame name>\"'")
            frames[f"{side}_{role}"] = value
        foot = tbl.get(FOOT_ROLE)
        if foot is not None:
            if not isinstance(foot, str) or not foot:
                raise _fail(where, f"[frames.{side}] {FOOT_ROLE} must be a frame name (the foot's sole link)")
            frames[f"{side}_{FOOT_ROLE}"] = foot
        for key in tbl:
            if key not in (*ARM_ROLES, FOOT_ROLE):
                from mscript.errors import did_you_mean
                raise _fail(where, f"unknown key '{key}' in [frames.{side}]",
                            did_you_mean(key, (*ARM_ROLES, FOOT_ROLE)))
    for side in SIDES:
        if (f"{side}_{FOOT_ROLE}" in frames) != (f"{SIDES[0]}_{FOOT_ROLE}" in frames):
            raise _fail(where, f"[frames.left] and [frames.right] must both name a {FOOT_ROLE}, or neither")

    limbs_tbl = data.get("limbs")
    if not isinstance(limbs_tbl, dict):
        raise _fail(where, f"missing [limbs] table ({', '.join(LIMBS)})")
    limbs: dict[str, tuple[str, ...]] = {}
    for limb in LIMBS:
        value = limbs_tbl.get(limb, [])
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise _fail(where, f"[limbs] {limb} must be a list of joint names")
        limbs[limb] = tuple(value)
    for key in limbs_tbl:
        if key not in LIMBS:
            from mscript.errors import did_you_mean
            raise _fail(where, f"unknown limb '{key}' in [limbs]", did_you_mean(key, LIMBS))
    for limb in ("left_arm", "right_arm"):
        if not limbs[limb]:
            raise _fail(where, f"[limbs] {limb} needs at least one joint")

    def numbers(table: str) -> dict[str, float]:
        tbl = data.get(table, {})
        if not isinstance(tbl, dict):
            raise _fail(where, f"[{table}] must be a table of name = number")
        out = {}
        for key, value in tbl.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise _fail(where, f"[{table}] {key} must be a number, got {value!r}")
            out[key] = float(value)
        return out

    standing = numbers("standing")
    limits = {t: numbers(t) for t in _LIMIT_TABLES}
    for table in _LIMIT_TABLES:
        for key, value in limits[table].items():
            if not value > 0:
                raise _fail(where, f"[{table}] {key} must be positive, got {value}")
    for table in ("acceleration", "jerk"):
        if not limits[table]:
            raise _fail(where, f"missing [{table}] table: the URDF has no {table} limits")

    pos_tbl = data.get("position", {})
    if not isinstance(pos_tbl, dict):
        raise _fail(where, "[position] must be a table of name = [lower, upper] (rad)")
    position: dict[str, tuple[float, float]] = {}
    for key, value in pos_tbl.items():
        if (not isinstance(value, list) or len(value) != 2
                or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)):
            raise _fail(where, f"[position] {key} must be [lower, upper] in rad, got {value!r}")
        lo, hi = float(value[0]), float(value[1])
        if not lo <= hi:
            raise RobotError(f"{where}: [position] {key} = [{lo:g}, {hi:g}] is empty (lower > upper)")
        position[key] = (lo, hi)

    col_tbl = data.get("collision", {})
    if not isinstance(col_tbl, dict):
        raise _fail(where, "[collision] must be a table")
    collision: dict[str, str] = {}
    for key, value in col_tbl.items():
        if key not in COLLISION_KEYS:
            from mscript.errors import did_you_mean
            raise _fail(where, f"unknown key '{key}' in [collision]", did_you_mean(key, COLLISION_KEYS))
        if value not in COLLISION_KEYS[key]:
            raise _fail(where, f"[collision] {key} must be one of {', '.join(map(repr, COLLISION_KEYS[key]))}, "
                               f"got {value!r}")
        collision[key] = value

    keepout = _parse_keepout(data.get("keepout"), where)

    ro = MappingProxyType
    return Profile(
        path=path, text=text, name=str(name), urdf=urdf, frames=ro(frames),
        limbs=ro(limbs), standing=ro(standing), velocity=ro(limits["velocity"]),
        acceleration=ro(limits["acceleration"]), jerk=ro(limits["jerk"]),
        position=ro(position), collision=ro(collision), keepout=keepout,
    )


def _vec3(value, where: str, what: str) -> tuple[float, float, float]:
    if (not isinstance(value, list) or len(value) != 3
            or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)):
        raise _fail(where, f"{what} must be [x, y, z] in metres, got {value!r}")
    return (float(value[0]), float(value[1]), float(value[2]))


def _radius(value, where: str, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise _fail(where, f"{what} radius must be a positive number of metres, got {value!r}")
    return float(value)


def _entry(value, where: str, what: str, allowed: tuple[str, ...], required: tuple[str, ...]) -> dict:
    if not isinstance(value, dict):
        raise _fail(where, f"{what} must be an inline table {{ {', '.join(f'{k} = ...' for k in required)} }}")
    for key in value:
        if key not in allowed:
            from mscript.errors import did_you_mean
            raise _fail(where, f"unknown key '{key}' in {what}", did_you_mean(key, allowed))
    for key in required:
        if key not in value:
            raise _fail(where, f"{what} needs '{key}'")
    if not isinstance(value["link"], str) or not value["link"]:
        raise _fail(where, f"{what} link must be a link name")
    return value


def _parse_keepout(tbl, where: str) -> KeepoutSpec | None:
    """``[keepout]``: ``margin``, ``[keepout.volumes]`` (name = { link, a, b, radius } capsules
    or { link, center, radius } spheres), ``[keepout.left]``/``[keepout.right]`` (name = { link, at, radius })."""
    if tbl is None:
        return None
    if not isinstance(tbl, dict):
        raise _fail(where, "[keepout] must be a table (margin, [keepout.volumes], [keepout.left], [keepout.right])")
    allowed = ("margin", "volumes", *SIDES)
    for key in tbl:
        if key not in allowed:
            from mscript.errors import did_you_mean
            raise _fail(where, f"unknown key '{key}' in [keepout]", did_you_mean(key, allowed))
    margin = tbl.get("margin", 0.02)
    if isinstance(margin, bool) or not isinstance(margin, (int, float)) or not margin >= 0:
        raise _fail(where, f"[keepout] margin must be a non-negative number of metres, got {margin!r}")
    vol_tbl = tbl.get("volumes")
    if not isinstance(vol_tbl, dict) or not vol_tbl:
        raise _fail(where, "[keepout] needs a [keepout.volumes] table with at least one volume")
    volumes = []
    for name, value in vol_tbl.items():
        what = f"[keepout.volumes] {name}"
        if isinstance(value, dict) and "center" in value:
            v = _entry(value, where, what, ("link", "center", "radius"), ("link", "center", "radius"))
            a = b = _vec3(v["center"], where, f"{what} center")
        else:
            v = _entry(value, where, what, ("link", "a", "b", "radius"), ("link", "a", "b", "radius"))
            a, b = _vec3(v["a"], where, f"{what} a"), _vec3(v["b"], where, f"{what} b")
        volumes.append(KeepoutVolume(str(name), v["link"], a, b, _radius(v["radius"], where, what)))
    points: dict[str, tuple[ControlPoint, ...]] = {}
    for side in SIDES:
        pts_tbl = tbl.get(side)
        if not isinstance(pts_tbl, dict) or not pts_tbl:
            raise _fail(where, f"[keepout] needs a [keepout.{side}] table of control points "
                               "(name = { link = \"...\", at = [x, y, z], radius = r })")
        pts = []
        for name, value in pts_tbl.items():
            what = f"[keepout.{side}] {name}"
            v = _entry(value, where, what, ("link", "at", "radius"), ("link", "at", "radius"))
            pts.append(ControlPoint(str(name), v["link"], _vec3(v["at"], where, f"{what} at"),
                                    _radius(v["radius"], where, what)))
        points[side] = tuple(pts)
    return KeepoutSpec(float(margin), tuple(volumes), MappingProxyType(points))
