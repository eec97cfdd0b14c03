"""The abstract syntax tree of a ``.motion`` script.

Every node is a frozen dataclass with a :class:`~mscript.errors.Span`.
Spans, and the layout flags the formatter keeps (blank lines, the spelling
``behaviour``/``behavior``), are left out of equality, so
``parse(format(ast)) == ast`` holds for any script.

Comments belong to the statement or step they stand before
(``comments``) or end the line of (``trailing``); those that close a file
are ``Script.end_comments``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Union

from mscript.errors import Span

__all__ = [
    "Ident", "Str", "Quantity", "Limbs", "Trim",
    "Rotate", "Scale", "Mirror", "Speed", "Repeat", "Reversed", "Lasting", "Transform",
    "Motion", "MotionStep", "HoldStep", "TogetherStep", "Step",
    "FileSource", "MotionSource", "LearnItem", "SeedItem", "VigilanceItem", "StochItem",
    "RobotBuiltin", "RobotUrdf", "Use", "Action", "Alias", "Behaviour", "Scenario",
    "Stochastic", "Play", "Statement", "Script", "KEYWORDS", "UNITS",
]

#: Reserved words: none of them may be used as a name.
KEYWORDS = frozenset(
    "robot profile use action from using trim behaviour behavior scenario "
    "stochastic for learn seed vigilance play hold together rotate about "
    "scale mirror speed repeat reversed lasting".split()
)

#: The units a quantity may carry, by kind.
UNITS = {
    "time": ("s", "ms"),
    "angle": ("deg", "rad"),
    "rate": ("Hz",),
    "fraction": ("%",),
}

_NOSPAN = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class Ident:
    """A name as written, e.g. ``wave_left``."""

    name: str
    span: Span | None = _NOSPAN


@dataclass(frozen=True)
class Str:
    """A quoted string (a file name); ``value`` is without the quotes."""

    value: str
    span: Span | None = _NOSPAN


@dataclass(frozen=True)
class Quantity:
    """A number with an optional unit: ``2s`` is ``Quantity(2.0, "s", "2")``.

    ``text`` is the number as written (kept so the formatter prints it back
    unchanged); ``unit`` is ``None`` for a plain number.
    """

    value: float
    unit: str | None
    text: str = field(default="", compare=False)
    span: Span | None = _NOSPAN

    def __str__(self) -> str:
        return f"{self.text}{self.unit or ''}"

    def seconds(self) -> float:
        """The value in seconds; only for a time quantity."""
        return self.value / 1000.0 if self.unit == "ms" else self.value

    def radians(self) -> float:
        """The value in radians; only for an angle quantity."""
        import math

        return math.radians(self.value) if self.unit == "deg" else self.value

    def fraction(self) -> float:
        """A plain number, or a percentage as a fraction (``80%`` is 0.8)."""
        return self.value / 100.0 if self.unit == "%" else self.value


@dataclass(frozen=True)
class Limbs:
    """``using left arm``: the words as written (checked by the checker)."""

    words: tuple[str, ...]
    span: Span | None = _NOSPAN

    def __str__(self) -> str:
        return " ".join(self.words)


@dataclass(frozen=True)
class Trim:
    """``trim 1s..3.5s``: keep only this window of the demonstration."""

    start: Quantity
    end: Quantity
    span: Span | None = _NOSPAN


# -- transforms -------------------------------------------------------------

@dataclass(frozen=True)
class Rotate:
    """``rotate 30deg [about x|y|z]``: direction transformation (paper 4.2)."""

    angle: Quantity
    axis: Ident | None = None
    span: Span | None = _NOSPAN


@dataclass(frozen=True)
class Scale:
    """``scale 1.5`` / ``scale 150%``: magnitude scaling (paper 4.3)."""

    factor: Quantity
    span: Span | None = _NOSPAN


@dataclass(frozen=True)
class Mirror:
    """``mirror``: the left arm does what the right did, and back."""

    span: Span | None = _NOSPAN


@dataclass(frozen=True)
class Speed:
    """``speed 1.5`` / ``speed 50%``: tempo."""

    factor: Quantity
    span: Span | None = _NOSPAN


@dataclass(frozen=True)
class Repeat:
    """``repeat 3``: three times in a row, smoothly joined."""

    count: Quantity
    span: Span | None = _NOSPAN


@dataclass(frozen=True)
class Reversed:
    """``reversed``: played backwards."""

    span: Span | None = _NOSPAN


@dataclass(frozen=True)
class Lasting:
    """``lasting 2s``: stretched or squeezed in time to last 2 s."""

    duration: Quantity
    span: Span | None = _NOSPAN


Transform = Union[Rotate, Scale, Mirror, Speed, Repeat, Reversed, Lasting]


@dataclass(frozen=True)
class Motion:
    """A name followed by postfix transforms, applied left to right."""

    name: Ident
    transforms: tuple[Transform, ...] = ()
    span: Span | None = _NOSPAN


# -- steps ------------------------------------------------------------------

@dataclass(frozen=True)
class MotionStep:
    motion: Motion
    comments: tuple[str, ...] = ()
    trailing: str | None = None
    span: Span | None = _NOSPAN


@dataclass(frozen=True)
class HoldStep:
    """``hold 1.5s``: keep the current posture."""

    duration: Quantity
    comments: tuple[str, ...] = ()
    trailing: str | None = None
    span: Span | None = _NOSPAN


@dataclass(frozen=True)
class TogetherStep:
    """``together:`` children that run at the same time on disjoint limbs."""

    children: tuple[MotionStep, ...]
    comments: tuple[str, ...] = ()
    trailing: str | None = None
    span: Span | None = _NOSPAN


Step = Union[MotionStep, HoldStep, TogetherStep]


# -- stochastic items -------------------------------------------------------

@dataclass(frozen=True)
class FileSource:
    path: Str
    span: Span | None = _NOSPAN


@dataclass(frozen=True)
class MotionSource:
    motion: Motion
    span: Span | None = _NOSPAN


@dataclass(frozen=True)
class LearnItem:
    """``learn from SOURCE, SOURCE``: demo files and/or motion names."""

    sources: tuple[FileSource | MotionSource, ...]
    comments: tuple[str, ...] = ()
    trailing: str | None = None
    span: Span | None = _NOSPAN


@dataclass(frozen=True)
class SeedItem:
    value: Quantity
    comments: tuple[str, ...] = ()
    trailing: str | None = None
    span: Span | None = _NOSPAN


@dataclass(frozen=True)
class VigilanceItem:
    value: Quantity
    comments: tuple[str, ...] = ()
    trailing: str | None = None
    span: Span | None = _NOSPAN


StochItem = Union[LearnItem, SeedItem, VigilanceItem]


# -- statements -------------------------------------------------------------

@dataclass(frozen=True)
class RobotBuiltin:
    """``robot g1``."""

    name: Ident
    comments: tuple[str, ...] = ()
    trailing: str | None = None
    blank_before: bool = field(default=False, compare=False)
    span: Span | None = _NOSPAN


@dataclass(frozen=True)
class RobotUrdf:
    """``robot "x.urdf" profile "x.toml"``."""

    urdf: Str
    profile: Str
    comments: tuple[str, ...] = ()
    trailing: str | None = None
    blank_before: bool = field(default=False, compare=False)
    span: Span | None = _NOSPAN


@dataclass(frozen=True)
class Use:
    """``use "gestures.motion"``."""

    path: Str
    comments: tuple[str, ...] = ()
    trailing: str | None = None
    blank_before: bool = field(default=False, compare=False)
    span: Span | None = _NOSPAN


@dataclass(frozen=True)
class Action:
    """``action NAME from "FILE" [using LIMBS] [trim T1..T2] [TRANSFORMS]``."""

    name: Ident
    source: Str
    limbs: Limbs | None = None
    trim: Trim | None = None
    transforms: tuple[Transform, ...] = ()
    comments: tuple[str, ...] = ()
    trailing: str | None = None
    blank_before: bool = field(default=False, compare=False)
    span: Span | None = _NOSPAN


@dataclass(frozen=True)
class Alias:
    """``action NAME = MOTION``."""

    name: Ident
    motion: Motion
    comments: tuple[str, ...] = ()
    trailing: str | None = None
    blank_before: bool = field(default=False, compare=False)
    span: Span | None = _NOSPAN


@dataclass(frozen=True)
class Behaviour:
    """``behaviour NAME:`` and its steps (``spelling`` keeps behavior/behaviour)."""

    name: Ident
    steps: tuple[Step, ...]
    comments: tuple[str, ...] = ()
    trailing: str | None = None
    blank_before: bool = field(default=False, compare=False)
    spelling: str = field(default="behaviour", compare=False)
    span: Span | None = _NOSPAN


@dataclass(frozen=True)
class Scenario:
    """``scenario NAME:`` and its steps."""

    name: Ident
    steps: tuple[Step, ...]
    comments: tuple[str, ...] = ()
    trailing: str | None = None
    blank_before: bool = field(default=False, compare=False)
    span: Span | None = _NOSPAN


@dataclass(frozen=True)
class Stochastic:
    """``stochastic NAME for DURATION:`` with learn/seed/vigilance items."""

    name: Ident
    duration: Quantity
    items: tuple[StochItem, ...]
    comments: tuple[str, ...] = ()
    trailing: str | None = None
    blank_before: bool = field(default=False, compare=False)
    span: Span | None = _NOSPAN


@dataclass(frozen=True)
class Play:
    """``play MOTION``."""

    motion: Motion
    comments: tuple[str, ...] = ()
    trailing: str | None = None
    blank_before: bool = field(default=False, compare=False)
    span: Span | None = _NOSPAN


Statement = Union[RobotBuiltin, RobotUrdf, Use, Action, Alias, Behaviour, Scenario, Stochastic, Play]
Definition = Union[Action, Alias, Behaviour, Scenario, Stochastic]


@dataclass(frozen=True)
class Script:
    """A parsed ``.motion`` file."""

    file: str
    statements: tuple[Statement, ...]
    end_comments: tuple[str, ...] = ()
    end_blank_before: bool = field(default=False, compare=False)

    def __eq__(self, other: object) -> bool:  # the file name is not content
        if not isinstance(other, Script):
            return NotImplemented
        return self.statements == other.statements and self.end_comments == other.end_comments

    __hash__ = None  # type: ignore[assignment]
