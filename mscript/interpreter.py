"""The embedding API: run ``.motion`` scripts from a program.

>>> import mscript                                               # doctest: +SKIP
>>> traj = mscript.run_file("stdlib_motions/welcome.motion")     # doctest: +SKIP
>>> q, qd, qdd = traj.at_time(2.5)                               # doctest: +SKIP

For programs that run many scripts, an :class:`Interpreter` keeps one
context (robot, search path, cache, rate, seed, limits scaling) and the
expensive things it has built (robot models, retargeted clips)::

    interp = mscript.Interpreter(robot="talos", rate=200.0, velocity_scale=0.8)
    for path in scripts:
        traj = interp.run_file(path)

The pipeline, stage by stage: ``check`` (syntax, names, units, files) →
``lower`` (MotionIR) → ``flatten`` (clips read, edited, retargeted; the
pieces of the motion in demonstrated time) → ``fill`` (undriven joints keep
their posture) → ``timing`` (toppra + ruckig; transitions between pieces)
→ ``validate`` (limits, self-collision, balance). Nothing leaves
:meth:`Interpreter.run_file` unless validation passed, or the caller asked
for ``allow_unsafe`` — then the violations are in ``traj.meta["report"]``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from mscript.errors import Diagnostic, MscriptError

__all__ = ["Interpreter", "RunOptions", "run_file"]


@dataclass(frozen=True)
class RunOptions:
    """How a script is turned into a trajectory.

    Attributes:
        robot: a built-in robot name or a profile path; None uses the
            script's ``robot`` statement.
        rate: output samples per second, Hz.
        velocity_scale: fraction of each joint's velocity limit to use (0, 1].
        fastest: time every motion as fast as the limits allow instead of
            at the demonstrated tempo.
        allow_unsafe: write a trajectory that fails validation anyway (the
            violations are recorded in its metadata).
        collision: check self-collision (slow on long motions; on by default).
        seed: the seed of stochastic motions that give none.
        cache: use the on-disk cache of retargeted clips.
        cache_dir: where it is (default ``$MSCRIPT_CACHE`` or ``~/.cache/mscript``).
        search_path: extra library folders (like ``MSCRIPT_PATH``).
    """

    robot: str | None = None
    rate: float = 100.0
    velocity_scale: float = 1.0
    fastest: bool = False
    allow_unsafe: bool = False
    collision: bool = True
    seed: int | None = None
    cache: bool = True
    cache_dir: str | None = None
    search_path: str | None = None

    def __post_init__(self) -> None:
        if not (self.rate > 0 and np.isfinite(self.rate)):
            raise MscriptError(f"the output rate must be more than 0 Hz, not {self.rate}")
        if not (0 < self.velocity_scale <= 1):
            raise MscriptError(f"the velocity scale must be in (0, 100%], not {self.velocity_scale:g}")


class Interpreter:
    """Runs scripts with one context; see the module documentation."""

    def __init__(self, options: RunOptions | None = None, **kw) -> None:
        self.options = options or RunOptions(**kw)
        self._robots: dict[str, object] = {}
        self._cache = None
        self.warnings: list[Diagnostic] = []
        self.progress: Callable[[str], None] | None = None
        self.last_report = None

    # -- the context
    def robot(self, name: str | None = None, decl=None):
        """The robot for a run: ``name``, else the option, else the script's
        ``robot`` statement ``decl``."""
        from mscript.robots import load_robot

        name = name or self.options.robot
        if name:
            if name not in self._robots:
                self._robots[name] = load_robot(name)
            return self._robots[name]
        if decl is not None and decl.name is not None:
            name = decl.name
        elif decl is not None and decl.profile is not None:
            key = f"{decl.profile}|{decl.urdf}"
            if key not in self._robots:
                self._robots[key] = load_robot(str(decl.profile), urdf=str(decl.urdf))
            return self._robots[key]
        if not name:
            raise MscriptError("no robot: the script names none and none was given",
                               hint="add 'robot g1' to the script, or pass --robot NAME")
        if name not in self._robots:
            self._robots[name] = load_robot(name)
        return self._robots[name]

    def cache(self):
        if not self.options.cache:
            return None
        if self._cache is None:
            from mscript.retarget import Cache

            self._cache = Cache(Path(self.options.cache_dir)) if self.options.cache_dir else Cache.default()
        return self._cache

    # -- stages
    def check(self, path: str | os.PathLike, text: str | None = None):
        from mscript.semantics.check import CheckContext, check

        env = os.environ.get("MSCRIPT_PATH")
        extra = self.options.search_path
        search = os.pathsep.join(p for p in (extra, env) if p) or None
        return check(path, text, CheckContext(mscript_path=search))

    def run_file(self, path: str | os.PathLike, robot: str | None = None):
        """Check, build, time and validate a script; returns its Trajectory."""
        return self.run(path, None, robot)

    def run_text(self, text: str, filename: str = "<string>", robot: str | None = None):
        """Like :meth:`run_file` for a script given as text."""
        return self.run(filename, text, robot)

    def run(self, path, text, robot=None):
        from mscript.semantics.lower import lower_script

        checked = self.check(path, text)
        self.warnings = list(checked.warnings)
        if not checked.plays:
            raise MscriptError(f"'{path}' plays nothing", hint="add a 'play NAME' line")
        ir = lower_script(checked)
        return self.build(ir, self.robot(robot, checked.robot))

    def build(self, ir, robot):
        """MotionIR on ``robot`` to a validated Trajectory."""
        from mscript.compose import BuildContext, fill, flatten
        from mscript.compose.timed import time_pieces

        ctx = BuildContext(robot=robot, cache=self.cache(), progress=self.progress, seed=self.options.seed)
        pieces = fill(flatten(ir, ctx), robot.standing_q)
        self.warnings.extend(ctx.warnings)
        traj, timing_warnings = time_pieces(pieces, robot, rate=self.options.rate,
                                            velocity_scale=self.options.velocity_scale,
                                            fastest=self.options.fastest,
                                            check_collisions=self.options.collision)
        self.warnings.extend(timing_warnings)
        self.warnings = self._dedupe(self.warnings)
        return self._validate(traj, robot)

    def _validate(self, traj, robot):
        from mscript.validate import validate

        report = validate(traj, robot, collision=self.options.collision)
        meta = dict(traj.meta)
        meta["report"] = report_dict(report)
        meta["warnings"] = [w.render() for w in self.warnings]
        meta["options"] = {"rate_hz": self.options.rate, "velocity_scale": self.options.velocity_scale,
                           "fastest": self.options.fastest, "allow_unsafe": self.options.allow_unsafe}
        meta["limits"] = {
            "position_lower": robot.lower.tolist(), "position_upper": robot.upper.tolist(),
            "velocity": (robot.velocity * self.options.velocity_scale).tolist(),
            "acceleration": robot.acceleration.tolist(), "jerk": robot.jerk.tolist(),
        }
        from dataclasses import replace

        traj = replace(traj, meta=meta)
        if not report.ok and not self.options.allow_unsafe:
            raise MscriptError(diagnostics=list(report.diagnostics()) + [
                Diagnostic("the motion is not safe for the robot, so nothing was written", None,
                           "fix the lines above, or pass --allow-unsafe to write it anyway "
                           "(the violations are recorded in the output's metadata)")])
        self.last_report = report
        return traj

    @staticmethod
    def _dedupe(diags: list[Diagnostic]) -> list[Diagnostic]:
        seen, out = set(), []
        for d in diags:
            key = (d.message, d.span, d.severity)
            if key not in seen:
                seen.add(key)
                out.append(d)
        return out


def report_dict(report) -> dict:
    """A validation Report as JSON-ready values (written into outputs)."""
    def src(iv):
        if iv is None:
            return None
        return {"label": iv.label, "file": iv.span.file if iv.span else None,
                "line": iv.span.line if iv.span else None}

    return {
        "ok": bool(report.ok),
        "violations": [
            {"kind": v.kind, "subject": list(v.subject), "time": float(v.time), "start": float(v.start),
             "end": float(v.end), "value": float(v.value), "limit": float(v.limit),
             "message": v.message(), "source": src(v.source)}
            for v in report.violations
        ],
        "margins": {
            m.joint: {"position": m.position, "velocity": m.velocity, "acceleration": m.acceleration,
                      "jerk": m.jerk, "clearance_rad": m.clearance}
            for m in report.margins
        },
        "min_collision_distance_m": report.min_distance,
        "min_collision_distance_bodies": list(report.min_distance_bodies or ()),
        "balance_margin_m": report.balance_margin,
        "warnings": [w.render() for w in report.warnings],
    }


def run_file(path: str | os.PathLike, robot: str | None = None, **options):
    """Run one script and return its validated :class:`~mscript.timing.Trajectory`.

    ``options`` are those of :class:`RunOptions` (``rate``, ``velocity_scale``,
    ``fastest``, ``allow_unsafe``, ...).
    """
    return Interpreter(RunOptions(robot=robot, **options)).run_file(path)
