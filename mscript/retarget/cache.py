"""On-disk cache of retargeted demonstrations.

A :class:`~mscript.retarget.path.JointPath` is stored as ``<key>.npz`` where the
key is a SHA-256 over everything the result depends on: the demonstration's
content (its arrays, which is what the IK reads; this also covers demos
edited in memory or built by hand), the profile TOML bytes, the URDF bytes,
the limbs, the options and the code version. Files are written atomically
(temporary file + ``os.replace``); a file that cannot be read back is ignored
and rewritten.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Sequence

import numpy as np

from mscript.fileio import save_npz_atomic

from mscript import __version__
from mscript.retarget.path import JointPath

if TYPE_CHECKING:  # pragma: no cover - annotations only: a cache hit needs no solver
    from mscript.demos.types import Demo
    from mscript.retarget.ik import RetargetOptions
    from mscript.robots.model import Robot

__all__ = ["Cache", "cache_key", "default_cache_dir", "save_path", "load_path"]

#: Bump when the retargeting maths changes, so old cache entries are not reused.
ALGORITHM_VERSION = "retarget-13"


def default_cache_dir() -> Path:
    """``$MSCRIPT_CACHE`` or ``~/.cache/mscript``."""
    env = os.environ.get("MSCRIPT_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "mscript"


def _hash_array(h, a: np.ndarray | None) -> None:
    if a is None:
        h.update(b"none")
        return
    a = np.ascontiguousarray(a)
    h.update(f"{a.dtype.str}{a.shape}".encode())
    h.update(a.tobytes())


def cache_key(demo: Demo, robot: Robot, limbs: Sequence[str], options: RetargetOptions) -> str:
    """Hex SHA-256 of everything a retargeting result depends on."""
    h = hashlib.sha256()
    for part in (ALGORITHM_VERSION, __version__, options.key(), ",".join(limbs)):
        h.update(part.encode())
        h.update(b"\0")
    _hash_array(h, demo.times)
    _hash_array(h, demo.positions)
    _hash_array(h, demo.orientations)
    h.update(repr(sorted((k, tuple(v)) for k, v in (demo.arm_lengths or {}).items())).encode())
    h.update(robot.profile.text)
    h.update(b"\0")
    h.update(robot.urdf_path.read_bytes())
    return h.hexdigest()


def save_path(path: JointPath, file: Path) -> None:
    """Write ``path`` to ``file`` (``.npz``) atomically."""
    arrays = {
        "robot": np.array(path.robot), "times": path.times, "q": path.q, "bound": path.bound,
        "joint_names": np.array(path.joint_names), "limbs": np.array(path.limbs, dtype=str),
        "sides": np.array(sorted(path.wrist_error), dtype=str),
    }
    for side in path.wrist_error:
        arrays[f"wrist_error_{side}"] = path.wrist_error[side]
        arrays[f"elbow_error_{side}"] = path.elbow_error[side]
    save_npz_atomic(file, **arrays)


def load_path(file: Path) -> JointPath:
    """Read a :class:`JointPath` written by :func:`save_path`; raises on any damage."""
    with np.load(file, allow_pickle=False) as z:
        sides = [str(s) for s in z["sides"]]
        times, q, bound = z["times"], z["q"], z["bound"]
        names = tuple(str(s) for s in z["joint_names"])
        n = times.shape[0]
        if q.shape != (n, len(names)) or bound.shape != q.shape:
            raise ValueError("inconsistent shapes")
        werr = {s: z[f"wrist_error_{s}"] for s in sides}
        eerr = {s: z[f"elbow_error_{s}"] for s in sides}
        robot = str(z["robot"])
        limbs = tuple(str(s) for s in z["limbs"])
    for a in (times, q, bound, *werr.values(), *eerr.values()):
        if a.shape[0] != n:
            raise ValueError("inconsistent frame counts")
        a.setflags(write=False)
    return JointPath(robot=robot, times=times, joint_names=names, q=q, limbs=limbs,
                     wrist_error=MappingProxyType(werr), elbow_error=MappingProxyType(eerr), bound=bound)


@dataclass(frozen=True)
class Cache:
    """A folder of cached retargeting results (``<folder>/retarget/<key>.npz``)."""

    folder: Path

    @classmethod
    def default(cls) -> "Cache":
        return cls(default_cache_dir())

    def file(self, key: str) -> Path:
        return self.folder / "retarget" / f"{key}.npz"

    def get(self, key: str) -> JointPath | None:
        """The cached result, or None when absent or unreadable (a damaged file is removed)."""
        file = self.file(key)
        if not file.is_file():
            return None
        try:
            return load_path(file)
        except Exception:  # noqa: BLE001 - any damage means "not cached"
            try:
                file.unlink()
            except OSError:
                pass
            return None

    def put(self, key: str, path: JointPath) -> None:
        """Store a result; a cache that cannot be written is silently skipped."""
        try:
            save_path(path, self.file(key))
        except OSError:
            pass
