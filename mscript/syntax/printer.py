"""The AST back to canonical text (what ``mscript fmt`` writes).

Canonical form: four spaces per block level, one space between words,
two spaces before a trailing comment, a blank line around every block
statement (and wherever the author left one), comments kept where they
were. ``format_script(parse(format_script(s))) == format_script(s)``.
"""

from __future__ import annotations

from mscript.syntax import ast as A

__all__ = ["format_script", "format_motion", "format_statement"]

_INDENT = "    "


def _q(q: A.Quantity) -> str:
    return f"{q.text}{q.unit or ''}"


def _transform(t: A.Transform) -> str:
    if isinstance(t, A.Rotate):
        return f"rotate {_q(t.angle)}" + (f" about {t.axis.name}" if t.axis else "")
    if isinstance(t, A.Scale):
        return f"scale {_q(t.factor)}"
    if isinstance(t, A.Mirror):
        return "mirror"
    if isinstance(t, A.Speed):
        return f"speed {_q(t.factor)}"
    if isinstance(t, A.Repeat):
        return f"repeat {_q(t.count)}"
    if isinstance(t, A.Reversed):
        return "reversed"
    if isinstance(t, A.Lasting):
        return f"lasting {_q(t.duration)}"
    raise TypeError(f"not a transform: {t!r}")


def format_motion(m: A.Motion) -> str:
    """``wave_left mirror speed 120%``."""
    return " ".join([m.name.name, *(_transform(t) for t in m.transforms)])


def _line(depth: int, text: str, trailing: str | None) -> str:
    out = _INDENT * depth + text
    return out + ("  " + trailing if trailing else "")


def _comments(depth: int, comments: tuple[str, ...]) -> list[str]:
    return [_INDENT * depth + c for c in comments]


def _step(step: A.Step, depth: int) -> list[str]:
    out = _comments(depth, step.comments)
    if isinstance(step, A.MotionStep):
        out.append(_line(depth, format_motion(step.motion), step.trailing))
    elif isinstance(step, A.HoldStep):
        out.append(_line(depth, f"hold {_q(step.duration)}", step.trailing))
    elif isinstance(step, A.TogetherStep):
        out.append(_line(depth, "together:", step.trailing))
        for child in step.children:
            out.extend(_step(child, depth + 1))
    else:
        raise TypeError(f"not a step: {step!r}")
    return out


def _source(src) -> str:
    if isinstance(src, A.FileSource):
        return f'"{src.path.value}"'
    return format_motion(src.motion)


def _item(item: A.StochItem, depth: int) -> list[str]:
    out = _comments(depth, item.comments)
    if isinstance(item, A.LearnItem):
        text = "learn from " + ", ".join(_source(s) for s in item.sources)
    elif isinstance(item, A.SeedItem):
        text = f"seed {_q(item.value)}"
    else:
        text = f"vigilance {_q(item.value)}"
    out.append(_line(depth, text, item.trailing))
    return out


def format_statement(st: A.Statement) -> list[str]:
    """The lines of one statement (its leading comments included)."""
    out = _comments(0, st.comments)
    if isinstance(st, A.RobotBuiltin):
        out.append(_line(0, f"robot {st.name.name}", st.trailing))
    elif isinstance(st, A.RobotUrdf):
        out.append(_line(0, f'robot "{st.urdf.value}" profile "{st.profile.value}"', st.trailing))
    elif isinstance(st, A.Use):
        out.append(_line(0, f'use "{st.path.value}"', st.trailing))
    elif isinstance(st, A.Action):
        words = [f"action {st.name.name} from \"{st.source.value}\""]
        if st.limbs:
            words.append(f"using {st.limbs}")
        if st.trim:
            words.append(f"trim {_q(st.trim.start)}..{_q(st.trim.end)}")
        words.extend(_transform(t) for t in st.transforms)
        out.append(_line(0, " ".join(words), st.trailing))
    elif isinstance(st, A.Alias):
        out.append(_line(0, f"action {st.name.name} = {format_motion(st.motion)}", st.trailing))
    elif isinstance(st, (A.Behaviour, A.Scenario)):
        kw = st.spelling if isinstance(st, A.Behaviour) else "scenario"
        out.append(_line(0, f"{kw} {st.name.name}:", st.trailing))
        for step in st.steps:
            out.extend(_step(step, 1))
    elif isinstance(st, A.Stochastic):
        out.append(_line(0, f"stochastic {st.name.name} for {_q(st.duration)}:", st.trailing))
        for item in st.items:
            out.extend(_item(item, 1))
    elif isinstance(st, A.Play):
        out.append(_line(0, f"play {format_motion(st.motion)}", st.trailing))
    else:
        raise TypeError(f"not a statement: {st!r}")
    return out


_BLOCKS = (A.Behaviour, A.Scenario, A.Stochastic)


def format_script(script: A.Script) -> str:
    """The canonical text of a whole script, ending in one newline."""
    lines: list[str] = []
    prev = None
    for st in script.statements:
        if prev is not None and (st.blank_before or isinstance(st, _BLOCKS) or isinstance(prev, _BLOCKS)):
            lines.append("")
        lines.extend(format_statement(st))
        prev = st
    if script.end_comments:
        if lines and (script.end_blank_before or isinstance(prev, _BLOCKS)):
            lines.append("")
        lines.extend(script.end_comments)
    return "\n".join(lines) + "\n" if lines else ""
