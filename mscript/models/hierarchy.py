"""The hierarchical motion model as a queryable database (paper 5.1, 6.1).

Atomic actions (learned from one demonstration), basic behaviours (built
from actions) and task scenarios (built from behaviours) form a tree; this
module lists them and draws the tree, from checked scripts only (no robot
needed), so it is as light as ``mscript check``. Durations on a robot come
from the interpreter (``mscript library --robot``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mscript.semantics.check import CheckedScript, Definition
from mscript.syntax import ast as A
from mscript.syntax.printer import format_motion

__all__ = ["Entry", "Node", "entries", "tree", "render_tree", "LEVEL_ORDER"]

LEVEL_ORDER = {"atomic action": 0, "basic behaviour": 1, "task scenario": 2, "stochastic model": 3}


@dataclass(frozen=True)
class Entry:
    """One row of the motion database.

    ``limbs`` are the limbs it drives, ``demo`` the demonstration an atomic
    action was learned from (None above that level), ``where`` its
    definition as ``file:line``.
    """

    name: str
    level: str
    limbs: tuple[str, ...]
    demo: str | None
    where: str
    definition: Definition


def demo_of(d: Definition, checked: CheckedScript) -> str | None:
    """The demonstration an atomic action (or an alias of one) comes from."""
    seen = set()
    while d is not None and d.name not in seen:
        seen.add(d.name)
        if d.demo is not None:
            return str(d.demo)
        if isinstance(d.node, A.Alias):
            d = checked.definitions.get(d.node.motion.name.name)
        else:
            return None
    return None


def entries(checked: CheckedScript) -> list[Entry]:
    """Every definition visible in ``checked``, lowest level first, then by name."""
    out = []
    for name, d in checked.definitions.items():
        demo = demo_of(d, checked)
        where = f"{d.file}:{d.span.line}" if d.span else d.file
        out.append(Entry(name, d.level, tuple(sorted(d.limbs)), demo, where, d))
    out.sort(key=lambda e: (LEVEL_ORDER.get(e.level, 9), e.name))
    return out


@dataclass(frozen=True)
class Node:
    """A node of a motion's tree: its text, what it is, and its children."""

    text: str
    kind: str
    children: tuple["Node", ...] = ()


def _node_for(motion: A.Motion, checked: CheckedScript, seen: frozenset[str]) -> Node:
    name = motion.name.name
    d = checked.definitions.get(name)
    text = format_motion(motion)
    if d is None:
        return Node(text, "unknown")
    return _def_node(d, checked, seen, text)


def _steps(steps, checked, seen) -> tuple[Node, ...]:
    out = []
    for s in steps:
        if isinstance(s, A.MotionStep):
            out.append(_node_for(s.motion, checked, seen))
        elif isinstance(s, A.HoldStep):
            out.append(Node(f"hold {s.duration}", "hold"))
        elif isinstance(s, A.TogetherStep):
            out.append(Node("together", "together", tuple(_node_for(c.motion, checked, seen) for c in s.children)))
    return tuple(out)


def _def_node(d: Definition, checked: CheckedScript, seen: frozenset[str], text: str | None = None) -> Node:
    text = text or d.name
    if d.name in seen:  # the checker forbids cycles; stay safe anyway
        return Node(text, d.level)
    seen = seen | {d.name}
    node = d.node
    if isinstance(node, A.Action):
        extra = f"{Path(node.source.value).name}, {', '.join(sorted(d.limbs)).replace('_', ' ')}"
        return Node(f"{text}  [{extra}]", "atomic action")
    if isinstance(node, A.Alias):
        inner = _node_for(node.motion, checked, seen)
        label = text if text == d.name else f"{text} ({d.name})"
        if inner.kind == "atomic action":
            demo = demo_of(d, checked)
            extra = f"{Path(demo).name if demo else '?'}, {', '.join(sorted(d.limbs)).replace('_', ' ')}"
            return Node(f"{label} = {format_motion(node.motion)}  [{extra}]", inner.kind)
        return Node(f"{label} = {format_motion(node.motion)}", inner.kind, inner.children)
    if isinstance(node, (A.Behaviour, A.Scenario)):
        return Node(text, d.level, _steps(node.steps, checked, seen))
    if isinstance(node, A.Stochastic):
        kids = []
        for item in node.items:
            if isinstance(item, A.LearnItem):
                for src in item.sources:
                    if isinstance(src, A.FileSource):
                        kids.append(Node(f'"{src.path.value}"', "demo"))
                    else:
                        kids.append(_node_for(src.motion, checked, seen))
        return Node(f"{text}  [for {node.duration}]", "stochastic model", tuple(kids))
    return Node(text, d.level)


def tree(checked: CheckedScript, name: str) -> Node:
    """The tree of definition ``name``, down to atomic actions."""
    return _def_node(checked.definitions[name], checked, frozenset())


def render_tree(node: Node) -> str:
    """The tree as text, one node a line, with box-drawing branches."""
    lines = [f"{node.text}  ({node.kind})"]

    def walk(n: Node, prefix: str) -> None:
        for i, c in enumerate(n.children):
            last = i == len(n.children) - 1
            kind = "" if c.kind in ("hold", "together", "demo") else f"  ({c.kind})"
            lines.append(f"{prefix}{'└── ' if last else '├── '}{c.text}{kind}")
            walk(c, prefix + ("    " if last else "│   "))

    walk(node, "")
    return "\n".join(lines)


def draw_tree(node: Node, path: str | Path) -> Path:
    """The tree as a picture (paper figures 12 and 19), with matplotlib."""
    from mscript.plot.draw import require_matplotlib

    plt = require_matplotlib()
    # layout: leaves left to right, parents centred over their children
    pos: dict[int, tuple[float, float]] = {}
    order: list[Node] = []
    counter = [0]

    def place(n: Node, depth: int) -> float:
        order.append(n)
        if not n.children:
            x = float(counter[0])
            counter[0] += 1
        else:
            xs = [place(c, depth + 1) for c in n.children]
            x = sum(xs) / len(xs)
        pos[id(n)] = (x, -depth)
        return x

    place(node, 0)
    width = max(counter[0], 1)
    depth = -min(y for _, y in pos.values()) + 1
    fig, ax = plt.subplots(figsize=(max(4.0, 1.9 * width), 1.4 * depth + 0.8))
    colours = {"task scenario": "#c44e52", "basic behaviour": "#dd8452", "atomic action": "#4c72b0",
               "stochastic model": "#8172b3", "hold": "#999999", "together": "#55a868", "demo": "#64b5cd"}

    def edges(n: Node) -> None:
        x0, y0 = pos[id(n)]
        for c in n.children:
            x1, y1 = pos[id(c)]
            ax.plot([x0, x1], [y0, y1], color="#888888", lw=1, zorder=1)
            edges(c)

    edges(node)
    for n in order:
        x, y = pos[id(n)]
        ax.text(x, y, n.text.split("  [")[0], ha="center", va="center", fontsize=8, zorder=2,
                bbox=dict(boxstyle="round,pad=0.3", fc=colours.get(n.kind, "#cccccc"), ec="none", alpha=0.9),
                color="white")
    for kind, colour in list(colours.items())[:4]:
        ax.plot([], [], "s", color=colour, label=kind)
    ax.legend(loc="lower right", fontsize=7, frameon=False)
    ax.set_xlim(-0.8, width - 0.2)
    ax.set_ylim(-depth + 0.4, 0.6)
    ax.axis("off")
    fig.tight_layout()
    from mscript.export import write_atomic
    import io

    buf = io.BytesIO()
    path = Path(path)
    fig.savefig(buf, format=(path.suffix[1:] or "png"), dpi=90)
    plt.close(fig)
    write_atomic(path, buf.getvalue())
    return path
