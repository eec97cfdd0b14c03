"""Lowering: a CheckedScript becomes MotionIR, what to perform on any robot.

The IR is a small tree of frozen values:

``Clip``       an atomic action: one demo file, its limbs, an optional trim
               window, and the spatial edits (rotate, scale, mirror) to apply
               to its normalized targets before IK, in order.
``Sequence``   steps one after another (behaviours, scenarios, several plays).
``Together``   children at the same time on disjoint limbs.
``Hold``       keep the current posture for a while.
``Retime``     ``speed`` / ``lasting`` / ``reversed`` of a child.
``Repeat``     a child N times in a row.
``Stochastic`` a stochastic model's request (sources, duration, seed, vigilance).

Spatial edits commute with time edits and distribute over sequences, so
lowering pushes every ``rotate``/``scale``/``mirror`` down to the clips
(``(a, b) rotate 20deg`` is ``(a rotate 20deg, b rotate 20deg)``); a
``mirror`` also swaps the limbs a clip drives. Every node keeps the span of
the script text that asked for it, so later stages can point at a line.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Union

from mscript.errors import ScriptError, Span
from mscript.semantics.check import DEFAULT_LIMBS, LIMB_SETS, CheckedScript, Definition
from mscript.syntax import ast as A

__all__ = [
    "Clip", "Edit", "Sequence", "Together", "Hold", "Retime", "Repeat", "Stochastic",
    "MotionIR", "lower_play", "lower_script", "lower_name",
]

_MIRROR = {"left_arm": "right_arm", "right_arm": "left_arm"}


@dataclass(frozen=True)
class Edit:
    """A spatial edit of normalized targets: ``kind`` is ``rotate`` (value in
    rad, ``axis`` x/y/z), ``scale`` (value a factor) or ``mirror``."""

    kind: str
    value: float = 0.0
    axis: str = "z"
    span: Span | None = None


@dataclass(frozen=True)
class Clip:
    """An atomic action: ``demo`` retargeted for ``limbs``, trimmed to
    ``trim`` = (start, end) seconds if given, then ``edits`` applied in order."""

    name: str
    demo: Path
    limbs: frozenset[str]
    trim: tuple[float, float] | None = None
    edits: tuple[Edit, ...] = ()
    span: Span | None = None


@dataclass(frozen=True)
class Hold:
    """Keep the current posture for ``seconds``."""

    seconds: float
    span: Span | None = None


@dataclass(frozen=True)
class Sequence:
    """``items`` one after another; ``label`` names what made it."""

    items: tuple["MotionIR", ...]
    label: str = ""
    span: Span | None = None


@dataclass(frozen=True)
class Together:
    """``items`` at the same time, on disjoint limbs."""

    items: tuple["MotionIR", ...]
    span: Span | None = None


@dataclass(frozen=True)
class Retime:
    """``kind`` ``speed`` (value a factor: 2 is twice as fast), ``lasting``
    (value in seconds) or ``reversed`` of ``child``."""

    child: "MotionIR"
    kind: str
    value: float = 1.0
    span: Span | None = None


@dataclass(frozen=True)
class Repeat:
    """``child`` ``count`` times in a row."""

    child: "MotionIR"
    count: int
    span: Span | None = None


@dataclass(frozen=True)
class Stochastic:
    """A motion generated from a stochastic model (paper 5.2, 6.2)."""

    name: str
    sources: tuple["MotionIR", ...]
    seconds: float
    seed: int | None
    vigilance: float | None
    limbs: frozenset[str]
    span: Span | None = None


MotionIR = Union[Clip, Hold, Sequence, Together, Retime, Repeat, Stochastic]


def _mirror_limbs(limbs: frozenset[str]) -> frozenset[str]:
    return frozenset(_MIRROR.get(x, x) for x in limbs)


def _push_edit(ir: MotionIR, edit: Edit) -> MotionIR:
    """Apply a spatial edit to every clip below ``ir``."""
    if isinstance(ir, Clip):
        limbs = _mirror_limbs(ir.limbs) if edit.kind == "mirror" else ir.limbs
        return replace(ir, edits=ir.edits + (edit,), limbs=limbs)
    if isinstance(ir, (Sequence, Together)):
        return replace(ir, items=tuple(_push_edit(i, edit) for i in ir.items))
    if isinstance(ir, (Retime, Repeat)):
        return replace(ir, child=_push_edit(ir.child, edit))
    if isinstance(ir, Stochastic):
        limbs = _mirror_limbs(ir.limbs) if edit.kind == "mirror" else ir.limbs
        return replace(ir, sources=tuple(_push_edit(s, edit) for s in ir.sources), limbs=limbs)
    return ir  # Hold


def _apply(ir: MotionIR, transforms, file: str) -> MotionIR:
    for t in transforms:
        if isinstance(t, A.Rotate):
            axis = t.axis.name if t.axis else "z"
            ir = _push_edit(ir, Edit("rotate", t.angle.radians(), axis, t.span))
        elif isinstance(t, A.Scale):
            ir = _push_edit(ir, Edit("scale", t.factor.fraction(), span=t.span))
        elif isinstance(t, A.Mirror):
            ir = _push_edit(ir, Edit("mirror", span=t.span))
        elif isinstance(t, A.Speed):
            ir = Retime(ir, "speed", t.factor.fraction(), t.span)
        elif isinstance(t, A.Lasting):
            ir = Retime(ir, "lasting", t.duration.seconds(), t.span)
        elif isinstance(t, A.Reversed):
            ir = Retime(ir, "reversed", 1.0, t.span)
        elif isinstance(t, A.Repeat):
            ir = Repeat(ir, int(t.count.value), t.span)
    return ir


class _Lowerer:
    def __init__(self, checked: CheckedScript) -> None:
        self.checked = checked
        self.memo: dict[str, MotionIR] = {}

    def motion(self, m: A.Motion) -> MotionIR:
        """A motion reference: wrapped in a one-item Sequence that carries
        the reference's own text and span (so messages point at the step
        that asked for the motion, not only at its definition)."""
        from mscript.syntax.printer import format_motion

        ir = _apply(self.name(m.name.name, m.name.span), m.transforms, "")
        return Sequence((ir,), format_motion(m), m.span)

    def name(self, name: str, span: Span | None) -> MotionIR:
        if name in self.memo:
            return self.memo[name]
        d = self.checked.definitions.get(name)
        if d is None:  # the checker guarantees this does not happen
            raise ScriptError(f"unknown motion '{name}'", span)
        ir = self.definition(d)
        self.memo[name] = ir
        return ir

    def steps(self, steps) -> tuple[MotionIR, ...]:
        out: list[MotionIR] = []
        for s in steps:
            if isinstance(s, A.MotionStep):
                out.append(self.motion(s.motion))
            elif isinstance(s, A.HoldStep):
                out.append(Hold(s.duration.seconds(), s.span))
            elif isinstance(s, A.TogetherStep):
                out.append(Together(tuple(self.motion(c.motion) for c in s.children), s.span))
        return tuple(out)

    def definition(self, d: Definition) -> MotionIR:
        node = d.node
        if isinstance(node, A.Action):
            if d.demo is None:
                raise ScriptError(f"the demo file of '{d.name}' was not found", node.source.span)
            phrase = " ".join(node.limbs.words) if node.limbs else "upper body"
            limbs = LIMB_SETS.get(phrase, DEFAULT_LIMBS)
            trim = (node.trim.start.seconds(), node.trim.end.seconds()) if node.trim else None
            clip = Clip(d.name, d.demo, limbs, trim, (), node.span)
            return _apply(clip, node.transforms, d.file)
        if isinstance(node, A.Alias):
            return self.motion(node.motion)
        if isinstance(node, (A.Behaviour, A.Scenario)):
            return Sequence(self.steps(node.steps), d.name, node.span)
        if isinstance(node, A.Stochastic):
            sources: list[MotionIR] = []
            seed = vigilance = None
            for item in node.items:
                if isinstance(item, A.LearnItem):
                    for src in item.sources:
                        if isinstance(src, A.FileSource):
                            path = self.checked.demo_files.get((d.file, src.path.value))
                            if path is None:
                                raise ScriptError(f"demo file '{src.path.value}' not found", src.span)
                            sources.append(Clip(Path(path).stem, Path(path), DEFAULT_LIMBS, None, (),
                                                src.span))
                        else:
                            sources.append(self.motion(src.motion))
                elif isinstance(item, A.SeedItem):
                    seed = int(item.value.value)
                elif isinstance(item, A.VigilanceItem):
                    vigilance = item.value.fraction()
            return Stochastic(d.name, tuple(sources), node.duration.seconds(), seed, vigilance,
                              d.limbs or DEFAULT_LIMBS, node.span)
        raise ScriptError(f"cannot perform '{d.name}'", d.span)


def lower_name(checked: CheckedScript, name: str) -> MotionIR:
    """The IR of one definition of a checked script."""
    return _Lowerer(checked).name(name, None)


def lower_play(checked: CheckedScript, play: A.Play) -> MotionIR:
    """The IR of one ``play`` statement."""
    return _Lowerer(checked).motion(play.motion)


def lower_script(checked: CheckedScript) -> Sequence:
    """What ``mscript run`` performs: every ``play`` in order."""
    low = _Lowerer(checked)
    items = tuple(low.motion(p.motion) for p in checked.plays)
    span = checked.plays[0].span if checked.plays else None
    return Sequence(items, "play", span)
