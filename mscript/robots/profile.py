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

__all__ = ["Profile", "LIMBS", "SIDES", "ARM_ROLES", "FOOT_ROLE", "COLLISION_KEYS", "parse_profile"]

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


def _fail(where: str, message: str, hint: str | None = None) -> RobotError:
    return RobotError(f"{where}: {message}", hint=hint)


def parse_profile(text: bytes, path: Path | None = None) -> Profile:
    """Parse profile TOML bytes; raise :class:`RobotError` on a malformed file."""
    where = str(path) if path is not None else "<profile>"
    try:
        data = tomllib.loads(text.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise _fail(where, f"not valid TOML ({exc})") from None

    known = {"name", "urdf", "frames", "limbs", "standing", "position", "collision", *_LIMIT_TABLES}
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

    ro = MappingProxyType
    return Profile(
        path=path, text=text, name=str(name), urdf=urdf, frames=ro(frames),
        limbs=ro(limbs), standing=ro(standing), velocity=ro(limits["velocity"]),
        acceleration=ro(limits["acceleration"]), jerk=ro(limits["jerk"]),
        position=ro(position), collision=ro(collision),
    )
