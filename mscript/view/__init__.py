"""The 3-D viewer: a trajectory on the robot's real meshes, in one HTML file.

>>> import mscript                                                  # doctest: +SKIP
>>> from mscript.robots import load_robot                           # doctest: +SKIP
>>> from mscript.view import render_html                            # doctest: +SKIP
>>> traj = mscript.run_file("stdlib_motions/welcome.motion")        # doctest: +SKIP
>>> page = render_html(traj, load_robot("g1"))                      # doctest: +SKIP

The page plays the motion with Meshcat's viewer (three.js), inlined with
the robot's meshes, so it opens offline in any browser; it has play/pause,
a time scrubber, a speed menu, and shows the script line (``file:line
label``) of the motion at the current time. See ``docs/viewer.md``.

Needs the optional ``meshcat`` package (``pip install 'mscript[view]'``),
imported only when a page is made.
"""

from __future__ import annotations

import os
from pathlib import Path

from mscript.errors import MscriptError

from .scene import DEFAULT_FPS, DEFAULT_MESH_RESOLUTION, Scene, build_scene, import_meshcat

__all__ = ["render_html", "build_scene", "Scene", "source_lines", "trajectory_of_path"]


def _line_text(file: str | None, line: int | None, cache: dict) -> str:
    if not file or not line:
        return ""
    if file not in cache:
        try:
            cache[file] = Path(file).read_text(encoding="utf-8", errors="replace").splitlines()
        except OSError:
            try:
                from mscript.errors import _SOURCE_CACHE  # texts given to the checker

                cache[file] = list(_SOURCE_CACHE.get(file, []))
            except ImportError:  # pragma: no cover
                cache[file] = []
    lines = cache[file]
    return lines[line - 1].strip() if 0 < line <= len(lines) else ""


def source_lines(traj) -> list[dict]:
    """The trajectory's source map as the overlay shows it: ``start``,
    ``end`` (s), ``file`` (base name, or None for an inserted transition),
    ``line``, ``label``, and ``text`` (the script line, stripped)."""
    cache: dict = {}
    out = []
    for iv in traj.source_map:
        span = iv.span
        file = span.file if span is not None else None
        out.append({
            "start": float(iv.start), "end": float(iv.end), "label": iv.label,
            "file": os.path.basename(file) if file else None,
            "line": int(span.line) if span is not None else None,
            "text": _line_text(file, span.line if span is not None else None, cache),
        })
    return out


def render_html(trajectory, robot, *, demo=None, title: str | None = None, demo_offset: float = 0.0,
                fps: float = DEFAULT_FPS, mesh_resolution: float = DEFAULT_MESH_RESOLUTION) -> str:
    """A self-contained HTML page that plays ``trajectory`` on ``robot``.

    Args:
        trajectory: a :class:`~mscript.timing.Trajectory` (its joint names
            must be the robot's).
        robot: the :class:`~mscript.robots.Robot` it was made for.
        demo: a :class:`~mscript.demos.Demo` whose canonical skeleton is
            shown beside the robot, its time ``t`` at animation time
            ``t + demo_offset``.
        title: the page's title (default: the robot's name).
        fps: animation frames per second (the trajectory is sub-sampled).
        mesh_resolution: metres; mesh vertices closer than this are merged.

    Raises:
        MscriptError: meshcat is not installed, or the robot's meshes cannot
            be loaded.
    """
    from .page import page_html

    import_meshcat()
    missing = [n for n in trajectory.joint_names if n not in robot.joint_names]
    if missing:
        raise MscriptError(f"the trajectory is for '{trajectory.robot}', not '{robot.name}': "
                           f"{robot.name} has no joint '{missing[0]}'")
    scene = build_scene(trajectory, robot, demo=demo, demo_offset=demo_offset, fps=fps,
                        mesh_resolution=mesh_resolution)
    title = title or f"{trajectory.robot}"
    report = trajectory.meta.get("report") if isinstance(trajectory.meta, dict) else None
    warning = ""
    if isinstance(report, dict) and report.get("ok") is False:
        n = len(report.get("violations", []))
        warning = f"NOT SAFE: {n} violation{'s' if n != 1 else ''} (written with --allow-unsafe)"
    info = {"title": title, "robot": robot.name, "intervals": source_lines(trajectory), "warning": warning,
            "skeleton": demo is not None}
    return page_html(scene, info, title)


def trajectory_of_path(path, robot):
    """A retargeted :class:`~mscript.retarget.ik.JointPath` as a
    :class:`~mscript.timing.Trajectory` (for viewing a demonstration
    directly; not timed or validated)."""
    import numpy as np

    from mscript.timing.trajectory import SourceInterval, Trajectory

    times = np.asarray(path.times, dtype=float) - float(path.times[0])
    q = np.asarray(path.q, dtype=float)
    qd = np.gradient(q, times, axis=0) if len(times) > 1 else np.zeros_like(q)
    rate = float((len(times) - 1) / times[-1]) if len(times) > 1 and times[-1] > 0 else 1.0
    label = f"retargeted demonstration ({', '.join(path.limbs)})"
    return Trajectory(robot=robot.name, joint_names=tuple(path.joint_names), times=times, q=q, qd=qd,
                      qdd=np.zeros_like(q), rate=rate,
                      source_map=(SourceInterval(0.0, float(times[-1]) if len(times) else 0.0, label),))
