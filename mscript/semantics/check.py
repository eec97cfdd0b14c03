"""Resolution and checks: a parsed Script becomes a CheckedScript.

Everything a script can get wrong before any demo is read is found here,
and *all* of it is reported at once, in source order: ``use`` imports and
their cycles, duplicate and unknown names (with ``did you mean``), a
behaviour that contains itself, units and value ranges, limbs that two
``together`` children share, unknown robots and demo files that do not
exist (with the paths that were tried), tabs in indentation.

This module is what editors and the REPL call on every keystroke: it
imports the parser and the standard library, nothing heavier.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Mapping

from mscript.errors import Diagnostic, ScriptError, Span, did_you_mean, suggest
from mscript.resources import library_roots, robots_dir, stdlib_dir
from mscript.syntax import ast as A
from mscript.syntax.parser import parse

__all__ = [
    "CheckContext", "CheckedScript", "Definition", "LIMB_SETS", "ALL_LIMBS",
    "check", "check_file", "check_text", "known_robots",
]

#: The limbs a robot motion can drive.
ALL_LIMBS = ("left_arm", "right_arm", "head", "torso")

#: ``using`` phrases and the limbs they name.
LIMB_SETS: dict[str, frozenset[str]] = {
    "left arm": frozenset({"left_arm"}),
    "right arm": frozenset({"right_arm"}),
    "both arms": frozenset({"left_arm", "right_arm"}),
    "upper body": frozenset(ALL_LIMBS),
}
DEFAULT_LIMBS = LIMB_SETS["upper body"]
_MIRROR = {"left_arm": "right_arm", "right_arm": "left_arm"}

_TIME = ("s", "ms")
_ANGLE = ("deg", "rad")
_FRACTION = (None, "%")
_ALL_UNITS = ("s", "ms", "deg", "rad", "Hz", "%")


def known_robots() -> list[str]:
    """The names of the built-in robot profiles (``library/robots/*.toml``)."""
    try:
        return sorted(p.stem for p in robots_dir().glob("*.toml"))
    except OSError:
        return []


@dataclass(frozen=True)
class CheckContext:
    """What checking depends on besides the script text.

    Attributes:
        mscript_path: the value of ``MSCRIPT_PATH`` (folders searched last).
        robots: the built-in robot names; None means ``known_robots()``.
        check_files: whether demo files, URDFs and profiles must exist.
    """

    mscript_path: str | None = None
    robots: tuple[str, ...] | None = None
    check_files: bool = True

    @classmethod
    def from_env(cls) -> "CheckContext":
        return cls(mscript_path=os.environ.get("MSCRIPT_PATH"))

    def roots(self) -> tuple[Path, ...]:
        return library_roots(self.mscript_path)

    def robot_names(self) -> tuple[str, ...]:
        return self.robots if self.robots is not None else tuple(known_robots())


@dataclass(frozen=True)
class Definition:
    """A named motion visible in a script.

    ``kind`` is ``action``, ``alias``, ``behaviour``, ``scenario`` or
    ``stochastic``; ``limbs`` are the limbs it drives; ``file`` is where it
    is defined; ``demo`` is the resolved demo file of an action.
    """

    name: str
    kind: str
    node: A.Statement = field(compare=False, repr=False)
    file: str
    limbs: frozenset[str] = frozenset()
    demo: Path | None = None

    @property
    def span(self) -> Span | None:
        return self.node.span

    @property
    def level(self) -> str:
        """The paper's hierarchy level (section 5.1)."""
        return {
            "action": "atomic action", "alias": "atomic action",
            "behaviour": "basic behaviour", "scenario": "task scenario",
            "stochastic": "stochastic model",
        }[self.kind]


@dataclass(frozen=True)
class RobotDecl:
    """The robot a script asks for: a built-in name, or a URDF and a profile."""

    name: str | None
    urdf: Path | None = None
    profile: Path | None = None
    span: Span | None = field(default=None, compare=False)


@dataclass(frozen=True)
class CheckedScript:
    """A script whose names, units, values and files have been checked.

    Attributes:
        script: the parsed main script.
        robot: the robot it asks for, or None.
        definitions: every visible definition, local and imported, by name.
        plays: the ``play`` statements of the main script, in order.
        files: every script file read (the main one first).
        demo_files: resolved path of each ``from "FILE"`` / ``learn from``.
        warnings: what is not wrong but worth saying.
    """

    script: A.Script
    robot: RobotDecl | None
    definitions: Mapping[str, Definition]
    plays: tuple[A.Play, ...]
    files: tuple[str, ...]
    demo_files: Mapping[tuple[str, str], Path]
    warnings: tuple[Diagnostic, ...] = ()


# ---------------------------------------------------------------------------


@dataclass
class _Module:
    path: str
    script: A.Script | None
    exports: dict[str, Definition]


class _Checker:
    def __init__(self, ctx: CheckContext) -> None:
        self.ctx = ctx
        self.diags: list[Diagnostic] = []
        self.modules: dict[str, _Module] = {}
        self.loading: list[str] = []
        self.order: list[str] = []
        self.demo_files: dict[tuple[str, str], Path] = {}

    # -- reporting
    def error(self, message: str, span: Span | None, hint: str | None = None,
              notes: tuple = ()) -> None:
        self.diags.append(Diagnostic(message, span, hint, "error", notes))

    def warning(self, message: str, span: Span | None, hint: str | None = None) -> None:
        self.diags.append(Diagnostic(message, span, hint, "warning"))

    # -- files
    def _candidates(self, name: str, base: Path) -> list[Path]:
        p = Path(name)
        if p.is_absolute():
            return [p]
        out = [base / p]
        if name.startswith("stdlib/"):
            out.append(stdlib_dir() / name[len("stdlib/"):])
        out.extend(root / p for root in self.ctx.roots())
        seen, uniq = set(), []
        for c in out:
            key = os.path.normpath(str(c))
            if key not in seen:
                seen.add(key)
                uniq.append(c)
        return uniq

    def resolve(self, name: str, base: Path, span: Span | None, what: str) -> Path | None:
        if not name.strip():
            self.error(f"empty {what} name", span)
            return None
        tried = self._candidates(name, base)
        for c in tried:
            try:
                if c.is_file():
                    return c
            except OSError:
                continue
        listing = ", ".join(str(t) for t in tried)
        hint = None
        parent_hits = []
        for c in tried:
            try:
                if c.parent.is_dir():
                    parent_hits.extend(x.name for x in c.parent.iterdir() if x.is_file())
            except OSError:
                pass
        suffix = Path(name).suffix
        stems = {Path(h).stem: h for h in parent_hits if Path(h).suffix == suffix}
        best = suggest(Path(name).stem, stems, strict=True)
        if best:
            hint = f"did you mean '{str(Path(name).with_name(stems[best]))}'?"
        self.error(f"{what} '{name}' not found; tried: {listing}", span, hint)
        return None

    # -- modules
    def load(self, path: Path, text: str | None = None, span: Span | None = None) -> _Module:
        key = os.path.normpath(str(path))
        if key in self.modules:
            return self.modules[key]
        if key in self.loading:
            start = self.loading.index(key)
            cycle = [Path(p).name for p in self.loading[start:]] + [Path(key).name]
            self.error("import cycle: " + " -> ".join(cycle), span,
                       "move the shared definitions into a third file that both use")
            return _Module(key, None, {})
        if text is None:
            try:
                raw = Path(path).read_bytes()
            except OSError as exc:
                self.error(f"cannot read '{path}': {exc.strerror or exc}", span)
                return _Module(key, None, {})
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError as exc:
                line = raw[: exc.start].count(b"\n") + 1
                col = exc.start - (raw.rfind(b"\n", 0, exc.start) + 1) + 1
                self.error("this file is not UTF-8 text", Span.point(str(path), line, col),
                           "save the script as UTF-8")
                return _Module(key, None, {})
        display = str(path)
        self.order.append(display)
        try:
            script = parse(text, display)
        except ScriptError as exc:
            self.diags.extend(exc.diagnostics)
            mod = _Module(key, None, {})
            self.modules[key] = mod
            return mod
        self.loading.append(key)
        try:
            mod = self._check_module(key, Path(display), script)
        finally:
            self.loading.pop()
        self.modules[key] = mod
        return mod

    def _check_module(self, key: str, path: Path, script: A.Script) -> _Module:
        base = path.parent
        visible: dict[str, Definition] = {}
        origin: dict[str, A.Use] = {}
        local: dict[str, Definition] = {}

        # imports first: their names are visible everywhere in this file
        for st in script.statements:
            if isinstance(st, A.Use):
                target = self.resolve(st.path.value, base, st.path.span, "script")
                if target is None:
                    continue
                mod = self.load(target, span=st.path.span)
                for name, d in mod.exports.items():
                    prev = visible.get(name)
                    if prev is not None and (prev.file, prev.span) != (d.file, d.span):
                        self.error(f"'{name}' is defined both in {prev.file} and in {d.file}",
                                   st.span, notes=(("first imported here", origin[name].span),))
                        continue
                    visible[name] = d
                    origin[name] = st

        # local definitions
        for st in script.statements:
            if isinstance(st, (A.Action, A.Alias, A.Behaviour, A.Scenario, A.Stochastic)):
                name = st.name.name
                if name in local:
                    self.error(f"'{name}' is defined twice", st.name.span,
                               "rename one of them",
                               notes=((f"'{name}' is first defined here", local[name].node.name.span),))
                    continue
                if name in visible:
                    d = visible[name]
                    self.error(f"'{name}' is already defined in {d.file}", st.name.span,
                               "rename it, or drop the definition that is imported",
                               notes=((f"'{name}' is defined here", d.node.name.span),))
                    continue
                kind = {A.Action: "action", A.Alias: "alias", A.Behaviour: "behaviour",
                        A.Scenario: "scenario", A.Stochastic: "stochastic"}[type(st)]
                local[name] = Definition(name, kind, st, str(path))
        scope = {**visible, **local}

        # bodies
        for st in script.statements:
            if isinstance(st, A.Action):
                self._check_action(st, base)
            elif isinstance(st, A.Alias):
                self._check_motion(st.motion, scope)
            elif isinstance(st, (A.Behaviour, A.Scenario)):
                self._check_steps(st.steps, scope)
            elif isinstance(st, A.Stochastic):
                self._check_stochastic(st, scope, base)
            elif isinstance(st, A.Play):
                self._check_motion(st.motion, scope)

        # containment cycles, then limbs (which need a cycle-free graph)
        cyclic = self._check_cycles(local, scope)
        limbs: dict[str, frozenset[str]] = {}
        for name, d in list(local.items()):
            lim = self._limbs_of_def(d, scope, limbs, cyclic, set())
            demo = None
            if isinstance(d.node, A.Action):
                demo = self.demo_files.get((str(path), d.node.source.value))
            local[name] = Definition(name, d.kind, d.node, d.file, lim, demo)
        scope = {**visible, **local}
        for st in script.statements:
            if isinstance(st, (A.Behaviour, A.Scenario)):
                self._check_together(st.steps, scope, limbs, cyclic)
        return _Module(key, script, scope)

    # -- quantities
    def _unit(self, q: A.Quantity, allowed: tuple, what: str, example: str) -> bool:
        unit = q.unit
        if unit in allowed:
            return True
        if allowed == _FRACTION:
            want = "a plain number or a percentage"
        else:
            want = " or ".join(f"'{u}'" for u in allowed if u) or "no unit"
        if unit is None:
            self.error(f"'{q.text}' needs a unit: {what} in {want}", q.span, f"write e.g. '{example}'")
        elif unit not in _ALL_UNITS:
            near = suggest(unit, [u for u in allowed if u] or _ALL_UNITS)
            hint = f"did you mean '{q.text}{near}'?" if near else f"the units are {', '.join(_ALL_UNITS)}"
            self.error(f"unknown unit '{unit}' in '{q}': expected {what} in {want}", q.span, hint)
        elif allowed == (None,):
            self.error(f"'{q}' takes no unit: expected {what}", q.span, f"write '{q.text}'")
        else:
            self.error(f"'{q}' has the wrong unit: expected {what} in {want}", q.span,
                       f"write e.g. '{example}'")
        return False

    def _time(self, q: A.Quantity, what: str, allow_zero: bool = False) -> float | None:
        if not self._unit(q, _TIME, "a time", "2s"):
            return None
        v = q.seconds()
        if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
            self.error(f"{what} must be {'zero or more' if allow_zero else 'more than zero'}, not '{q}'",
                       q.span)
            return None
        return v

    def _positive_fraction(self, q: A.Quantity, what: str, example: str) -> None:
        if not self._unit(q, _FRACTION, what, example):
            return
        if not (q.fraction() > 0 and math.isfinite(q.fraction())):
            self.error(f"{what} must be more than zero, not '{q}'", q.span)

    # -- transforms and motions
    def _check_transforms(self, transforms: Iterable[A.Transform]) -> None:
        for t in transforms:
            if isinstance(t, A.Rotate):
                if self._unit(t.angle, _ANGLE, "an angle", "30deg") and not math.isfinite(t.angle.value):
                    self.error(f"'{t.angle}' is not a finite angle", t.angle.span)
                if t.axis is not None and t.axis.name not in ("x", "y", "z"):
                    self.error(f"unknown axis '{t.axis.name}': expected x, y or z", t.axis.span,
                               "z is the vertical axis (the default)")
            elif isinstance(t, A.Scale):
                self._positive_fraction(t.factor, "a scale factor", "1.5")
            elif isinstance(t, A.Speed):
                self._positive_fraction(t.factor, "a speed factor", "80%")
            elif isinstance(t, A.Repeat):
                if self._unit(t.count, (None,), "a count", "3"):
                    v = t.count.value
                    if v != int(v) or "." in t.count.text:
                        self.error(f"repeat needs a whole number, not '{t.count}'", t.count.span)
                    elif v < 1:
                        self.error(f"repeat needs 1 or more, not '{t.count}'", t.count.span)
            elif isinstance(t, A.Lasting):
                self._time(t.duration, "a duration")

    def _check_motion(self, m: A.Motion, scope: Mapping[str, Definition]) -> None:
        if m.name.name not in scope:
            hint = did_you_mean(m.name.name, scope) or (
                f"define it with 'action {m.name.name} from \"FILE\"', or import the script "
                "that defines it with 'use'")
            self.error(f"unknown motion '{m.name.name}'", m.name.span, hint)
        self._check_transforms(m.transforms)

    def _check_action(self, st: A.Action, base: Path) -> None:
        if self.ctx.check_files:
            found = self.resolve(st.source.value, base, st.source.span, "demo file")
            if found is not None:
                self.demo_files[(str(st.span.file), st.source.value)] = found
        if st.limbs is not None:
            phrase = " ".join(st.limbs.words)
            if phrase not in LIMB_SETS:
                self.error(f"unknown limbs '{phrase}': expected one of "
                           + ", ".join(f"'{k}'" for k in LIMB_SETS), st.limbs.span,
                           did_you_mean(phrase, LIMB_SETS))
        if st.trim is not None:
            a = self._time(st.trim.start, "the start of a trim", allow_zero=True)
            b = self._time(st.trim.end, "the end of a trim")
            if a is not None and b is not None and b <= a:
                self.error(f"the trim ends at {st.trim.end} which is not after its start {st.trim.start}",
                           st.trim.span, "write the window as START..END with END > START")
        self._check_transforms(st.transforms)

    def _check_steps(self, steps: Iterable[A.Step], scope: Mapping[str, Definition]) -> None:
        for step in steps:
            if isinstance(step, A.MotionStep):
                self._check_motion(step.motion, scope)
            elif isinstance(step, A.HoldStep):
                self._time(step.duration, "a hold")
            elif isinstance(step, A.TogetherStep):
                self._check_steps(step.children, scope)
                if len(step.children) < 2:
                    self.warning("'together' with a single motion does nothing special", step.span)

    def _check_stochastic(self, st: A.Stochastic, scope: Mapping[str, Definition], base: Path) -> None:
        self._time(st.duration, "the duration of a stochastic motion")
        seen: dict[type, A.StochItem] = {}
        learned = False
        for item in st.items:
            if isinstance(item, A.LearnItem):
                learned = True
                for src in item.sources:
                    if isinstance(src, A.FileSource):
                        if self.ctx.check_files:
                            found = self.resolve(src.path.value, base, src.path.span, "demo file")
                            if found is not None:
                                self.demo_files[(str(st.span.file), src.path.value)] = found
                    else:
                        self._check_motion(src.motion, scope)
                continue
            if type(item) in seen:
                word = "seed" if isinstance(item, A.SeedItem) else "vigilance"
                self.error(f"'{word}' is given twice", item.span,
                           notes=((f"first '{word}' here", seen[type(item)].span),))
                continue
            seen[type(item)] = item
            q = item.value
            if isinstance(item, A.SeedItem):
                if self._unit(q, (None,), "a seed", "7"):
                    if q.value != int(q.value) or "." in q.text or q.value < 0:
                        self.error(f"a seed is a whole number 0 or more, not '{q}'", q.span)
            else:
                if self._unit(q, _FRACTION, "a vigilance", "0.75"):
                    v = q.fraction()
                    if not (0 < v <= 1):
                        self.error(f"vigilance must be in (0, 1], not '{q}'", q.span,
                                   "higher vigilance gives more, tighter clusters; 0.75 is a good start")
        if not learned:
            self.error(f"stochastic '{st.name.name}' has nothing to learn from", st.name.span,
                       "add a line 'learn from \"demos/boxing.bvh\"' or 'learn from some_action'")

    # -- the motion graph
    @staticmethod
    def _refs(node: A.Statement) -> list[A.Motion]:
        out: list[A.Motion] = []

        def steps(ss):
            for s in ss:
                if isinstance(s, A.MotionStep):
                    out.append(s.motion)
                elif isinstance(s, A.TogetherStep):
                    steps(s.children)

        if isinstance(node, A.Alias):
            out.append(node.motion)
        elif isinstance(node, (A.Behaviour, A.Scenario)):
            steps(node.steps)
        elif isinstance(node, A.Stochastic):
            for item in node.items:
                if isinstance(item, A.LearnItem):
                    out.extend(s.motion for s in item.sources if isinstance(s, A.MotionSource))
        return out

    def _check_cycles(self, local: Mapping[str, Definition], scope: Mapping[str, Definition]) -> set[str]:
        cyclic: set[str] = set()
        reported: set[frozenset] = set()
        for name, d in local.items():
            # depth-first search for a path from d back to itself
            stack = [(name, [name])]
            seen = set()
            while stack:
                cur, path = stack.pop()
                cd = scope.get(cur)
                if cd is None:
                    continue
                for ref in self._refs(cd.node):
                    n = ref.name.name
                    if n == name:
                        cycle = path + [name]
                        cyclic.update(cycle)
                        key = frozenset(cycle)
                        if key not in reported:
                            reported.add(key)
                            what = "itself" if len(cycle) == 2 else "itself through " + ", ".join(
                                f"'{c}'" for c in cycle[1:-1])
                            self.error(f"{d.kind} '{name}' contains {what}: " + " -> ".join(cycle),
                                       d.node.name.span,
                                       "a motion cannot be part of itself; remove one of the steps")
                        continue
                    if n not in seen and n in scope:
                        seen.add(n)
                        stack.append((n, path + [n]))
        return cyclic

    def _limbs_of_motion(self, m: A.Motion, scope, memo, cyclic, visiting) -> frozenset[str]:
        d = scope.get(m.name.name)
        if d is None:
            return frozenset()
        lim = self._limbs_of_def(d, scope, memo, cyclic, visiting)
        flips = sum(isinstance(t, A.Mirror) for t in m.transforms)
        if flips % 2:
            lim = frozenset(_MIRROR.get(x, x) for x in lim)
        return lim

    def _limbs_of_def(self, d: Definition, scope, memo, cyclic, visiting) -> frozenset[str]:
        if d.limbs:
            return d.limbs
        if d.name in memo:
            return memo[d.name]
        if d.name in visiting or d.name in cyclic:
            return frozenset()
        visiting = visiting | {d.name}
        node = d.node
        if isinstance(node, A.Action):
            phrase = " ".join(node.limbs.words) if node.limbs else "upper body"
            lim = LIMB_SETS.get(phrase, DEFAULT_LIMBS)
            if sum(isinstance(t, A.Mirror) for t in node.transforms) % 2:
                lim = frozenset(_MIRROR.get(x, x) for x in lim)
        elif isinstance(node, A.Stochastic):
            lim = frozenset()
            for item in node.items:
                if isinstance(item, A.LearnItem):
                    for s in item.sources:
                        lim |= (DEFAULT_LIMBS if isinstance(s, A.FileSource)
                                else self._limbs_of_motion(s.motion, scope, memo, cyclic, visiting))
        else:
            lim = frozenset()
            for ref in self._refs(node):
                lim |= self._limbs_of_motion(ref, scope, memo, cyclic, visiting)
        memo[d.name] = lim
        return lim

    def _check_together(self, steps, scope, memo, cyclic) -> None:
        for step in steps:
            if not isinstance(step, A.TogetherStep):
                continue
            owners: dict[str, A.MotionStep] = {}
            for child in step.children:
                lim = self._limbs_of_motion(child.motion, scope, memo, cyclic, set())
                for limb in sorted(lim):
                    if limb in owners:
                        from mscript.syntax.printer import format_motion

                        a = format_motion(owners[limb].motion)
                        b = format_motion(child.motion)
                        self.error(f"'{a}' and '{b}' both drive the {limb.replace('_', ' ')}",
                                   child.span,
                                   "the motions in 'together' must use different limbs; "
                                   "'mirror' one of them or pick its limbs with 'using'",
                                   notes=((f"'{a}' drives the {limb.replace('_', ' ')} here",
                                           owners[limb].span),))
                        break
                    owners[limb] = child

    # -- the main script
    def main(self, path: Path, text: str | None) -> CheckedScript | None:
        mod = self.load(path, text)
        script = mod.script
        if script is None:
            return None
        robot: RobotDecl | None = None
        first_robot = None
        base = path.parent
        for st in script.statements:
            if isinstance(st, (A.RobotBuiltin, A.RobotUrdf)):
                if first_robot is not None:
                    self.error("a script names its robot once", st.span,
                               notes=(("the robot is named here", first_robot.span),))
                    continue
                first_robot = st
                if isinstance(st, A.RobotBuiltin):
                    names = self.ctx.robot_names()
                    if st.name.name not in names:
                        self.error(f"unknown robot '{st.name.name}'; the built-in robots are "
                                   + (", ".join(names) if names else "(none installed)"),
                                   st.name.span,
                                   did_you_mean(st.name.name, names)
                                   or 'for another robot write robot "my.urdf" profile "my.toml"')
                    robot = RobotDecl(st.name.name, span=st.span)
                else:
                    urdf = prof = None
                    if self.ctx.check_files:
                        urdf = self.resolve(st.urdf.value, base, st.urdf.span, "URDF file")
                        prof = self.resolve(st.profile.value, base, st.profile.span, "robot profile")
                    robot = RobotDecl(None, urdf, prof, span=st.span)
        plays = tuple(st for st in script.statements if isinstance(st, A.Play))
        if plays and robot is None:
            self.warning("this script plays motions but names no robot", plays[0].span,
                         "add 'robot g1' (or another robot) at the top, or pass --robot to 'mscript run'")
        return CheckedScript(script, robot, dict(mod.exports), plays, tuple(self.order),
                             dict(self.demo_files))

    def sorted_diagnostics(self) -> list[Diagnostic]:
        rank = {f: i for i, f in enumerate(self.order)}

        def key(d: Diagnostic):
            s = d.span
            if s is None:
                return (len(rank), 0, 0)
            return (rank.get(s.file, len(rank)), s.line, s.column)

        out, seen = [], set()
        for d in sorted(self.diags, key=key):
            k = (d.message, d.span, d.severity)
            if k not in seen:
                seen.add(k)
                out.append(d)
        return out


def check(path: str | os.PathLike, text: str | None = None,
          ctx: CheckContext | None = None) -> CheckedScript:
    """Parse and check a script (and everything it uses).

    Returns the :class:`CheckedScript` (whose ``warnings`` may be non-empty),
    or raises :class:`~mscript.errors.ScriptError` holding every error and
    warning, in source order.
    """
    ctx = ctx or CheckContext.from_env()
    checker = _Checker(ctx)
    result = checker.main(Path(path), text)
    diags = checker.sorted_diagnostics()
    if result is None or any(d.severity == "error" for d in diags):
        raise ScriptError(diagnostics=diags or [Diagnostic("cannot check this script")])
    return CheckedScript(result.script, result.robot, result.definitions, result.plays,
                         result.files, result.demo_files, tuple(diags))


def check_file(path: str | os.PathLike, ctx: CheckContext | None = None) -> CheckedScript:
    """Check the script at ``path``; see :func:`check`."""
    return check(path, None, ctx)


def check_text(text: str, filename: str = "<string>", ctx: CheckContext | None = None) -> CheckedScript:
    """Check a script given as text; ``filename`` places it (its folder is
    searched first for ``use`` and demo files)."""
    return check(filename, text, ctx)
