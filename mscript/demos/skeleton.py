"""Mapping a source skeleton (a tree of named joints) to the canonical one.

The canonical skeleton is :data:`mscript.demos.types.JOINTS`.  A reader
describes its source skeleton as a :class:`JointTree` and calls
:func:`map_joints`, which fills every canonical joint automatically, from
names *and* structure, unless a mapping file says otherwise.

The automatic rules (documented with examples in ``docs/demos.md``):

* **side** — a joint is left or right when its name says so: ``Left``/``Right``
  anywhere, or a lone ``L``/``R`` part (``Hand_L``, ``L_hand``, ``LThumb``,
  ``LHipJoint``), or an ``l``/``r`` prefix glued to a body word (``lhand``,
  ``rShldr``).
* **wrist** — per side, the shallowest joint whose name contains ``hand`` or
  ``wrist`` (and not finger, thumb, index...).  Its origin is the wrist.
* **elbow, shoulder** — walk up from the wrist towards the root.  The elbow
  is the first ancestor that lies at a non-zero distance from the wrist; the
  shoulder is the next ancestor at a non-zero distance from the elbow.
  Joints named ``roll``/``twist`` and zero-length joints are skipped.  So the
  *word* "Shoulder" never decides anything: in Bandai ``Shoulder_L`` is the
  clavicle (it is the elbow's grandparent), in the CMU 3dsMax and Xsens
  skeletons ``LeftShoulder`` is the upper arm (the elbow's parent), and both
  come out right.
* **hand** — from the wrist joint, follow the child chain (not the thumb,
  preferring the child with the largest subtree) down to its end; the end
  point is the hand.  If everything below the wrist has zero length the hand
  is the wrist.
* **head** — the shallowest unsided joint named ``head``.
* **pelvis** — the shallowest unsided joint named ``pelvis``/``hips``/``hip``
  on the path to the head, else the first joint on that path with two or more
  children (where legs and spine split).
* **neck** — on the path from the pelvis to the head, the shallowest unsided
  joint named ``neck`` that has a non-zero offset (CMU's zero-length ``Neck``
  and ``lowerneck`` sit on the chest); else the head's parent.
* **chest** — the lowest common ancestor of the two shoulders (the spine
  joint the arms branch from).

A mapping file (``<clip>.map.toml`` or ``skeleton.map.toml`` beside the clip)
overrides any of these::

    [joints]
    l_shoulder = "LeftArm"     # a joint name from the file
    l_hand = "LeftHand/end"    # the End Site of LeftHand
    [units]
    scale = 0.01               # metres per file unit (or unit = "cm")
    [axes]
    up = "y"                   # the file's up axis: "y" (BVH default) or "z"
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

from mscript.errors import DemoError, Span, did_you_mean, register_source

from .types import JOINTS

__all__ = [
    "JointTree",
    "MapFile",
    "UNITS",
    "side_of",
    "map_joints",
    "find_map_file",
    "read_map_file",
    "infer_scale",
]

#: Length units a file can be in, metres per unit.  ``cmu`` is the CMU
#: database's unit (1 unit = 0.056444 m, the "inch / 0.45" of the original ASF).
UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001, "cmu": 0.056444, "in": 0.0254}

_SIDE_WORDS = {"l": "l", "left": "l", "r": "r", "right": "r"}
_BODY_WORDS = (
    "hand", "wrist", "elbow", "arm", "forearm", "uparm", "upperarm", "lowerarm", "shldr",
    "shoulder", "collar", "clavicle", "thumb", "finger", "fingers", "index", "hip", "leg",
    "upleg", "knee", "foot", "ankle", "toe", "toes", "shin", "thigh", "eye", "heel",
)
_FINGER_WORDS = ("finger", "thumb", "index", "middle", "ring", "pinky", "little", "thb", "palm")
_TWIST_WORDS = ("roll", "twist")


@dataclass(frozen=True, eq=False)
class JointTree:
    """A source skeleton: joints and end points in parent-before-child order.

    Attributes:
        names: node names; an end site of joint ``J`` is named ``"J/end"``.
        parents: index of each node's parent, -1 for a root.
        rest: ``(n_nodes, 3)`` local translation of each node from its parent
            in the rest (or first) frame, in file units.
        is_end: whether a node is an end site (no channels, a point only).
        lines: 1-based line where each node is declared (0 if unknown).
    """

    names: tuple[str, ...]
    parents: tuple[int, ...]
    rest: np.ndarray
    is_end: tuple[bool, ...]
    lines: tuple[int, ...]

    def children(self, i: int) -> list[int]:
        return [k for k, p in enumerate(self.parents) if p == i]

    def depth(self, i: int) -> int:
        d = 0
        while self.parents[i] >= 0:
            i = self.parents[i]
            d += 1
        return d

    def ancestors(self, i: int) -> list[int]:
        """Parent, grandparent, ... of node ``i`` (nearest first)."""
        out = []
        while self.parents[i] >= 0:
            i = self.parents[i]
            out.append(i)
        return out

    def subtree_size(self, i: int) -> int:
        return 1 + sum(self.subtree_size(c) for c in self.children(i))

    def joint_names(self) -> list[str]:
        return [n for n, e in zip(self.names, self.is_end) if not e]


@dataclass(frozen=True)
class MapFile:
    """A hand-written skeleton mapping (see the module docstring).

    Attributes:
        path: the mapping file.
        joints: canonical joint name -> source node name.
        scale: metres per file unit, or None to infer it.
        up: the file's up axis, ``"y"`` or ``"z"``, or None for the default.
        lines: canonical joint name -> the line it is given on (for spans).
    """

    path: str
    joints: Mapping[str, str]
    scale: float | None = None
    up: str | None = None
    lines: Mapping[str, int] | None = None


def _name_parts(name: str) -> list[str]:
    base = name.split(":")[-1].split("|")[-1]
    parts: list[str] = []
    for chunk in re.split(r"[_\s.\-]+", base):
        parts.extend(re.findall(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+|\d+", chunk))
    return [p.lower() for p in parts if p]


def side_of(name: str) -> str | None:
    """``"l"``, ``"r"`` or None: which side a joint name says it is on.

    >>> side_of("LeftForeArm"), side_of("Hand_R"), side_of("lhand"), side_of("Spine1")
    ('l', 'r', 'l', None)
    """
    low = name.split(":")[-1].lower()
    if "left" in low:
        return "l"
    if "right" in low:
        return "r"
    for part in _name_parts(name):
        if part in _SIDE_WORDS:
            return _SIDE_WORDS[part]
        if part[:1] in "lr" and part[1:] in _BODY_WORDS:
            return part[0]
        if part[:1] in "lr" and any(part[1:].startswith(w) for w in _BODY_WORDS):
            return part[0]
    return None


def _is_finger(name: str) -> bool:
    low = name.lower()
    return any(w in low for w in _FINGER_WORDS)


def _is_twist(name: str) -> bool:
    low = name.lower()
    return any(w in low for w in _TWIST_WORDS)


def _unsided_named(tree: JointTree, words: tuple[str, ...], among: list[int] | None = None) -> list[int]:
    nodes = among if among is not None else range(len(tree.names))
    out = []
    for i in nodes:
        if tree.is_end[i] or side_of(tree.names[i]) is not None:
            continue
        low = tree.names[i].split(":")[-1].lower()
        if any(w in low for w in words):
            out.append(i)
    return out


def _lengths(tree: JointTree) -> np.ndarray:
    return np.linalg.norm(tree.rest, axis=1)


def _zero_tol(tree: JointTree) -> float:
    lens = _lengths(tree)
    finite = lens[np.isfinite(lens)]
    return 1e-4 * (float(finite.max()) if finite.size else 1.0) + 1e-12


def _auto_arm(tree: JointTree, side: str) -> tuple[dict[str, int], str | None]:
    """The four arm joints of one side, or a reason why not."""
    word = "left" if side == "l" else "right"
    cands = [i for i, n in enumerate(tree.names)
             if not tree.is_end[i] and side_of(n) == side
             and ("hand" in n.lower() or "wrist" in n.lower()) and not _is_finger(n)]
    if not cands:
        return {}, f"no {word}-side joint is named like a hand or wrist"
    wrist = min(cands, key=lambda i: (tree.depth(i), i))
    tol = _zero_tol(tree)
    lens = _lengths(tree)

    def next_up(i: int) -> int | None:
        # the nearest ancestor at a non-zero distance from node i
        moved = False
        while tree.parents[i] >= 0:
            moved = moved or lens[i] > tol
            i = tree.parents[i]
            if moved and not _is_twist(tree.names[i]):
                return i
        return None

    elbow = next_up(wrist)
    shoulder = next_up(elbow) if elbow is not None else None
    if elbow is None or shoulder is None:
        return {}, f"the {word} wrist '{tree.names[wrist]}' has too few ancestors for an elbow and a shoulder"
    for role, i in (("elbow", elbow), ("shoulder", shoulder)):
        if side_of(tree.names[i]) != side:
            return {}, (f"walking up from the {word} wrist '{tree.names[wrist]}', the {role} "
                        f"would be '{tree.names[i]}', which is not a {word}-side joint")
    # hand end: follow the main child chain down from the wrist
    node = wrist
    while True:
        kids = tree.children(node)
        if not kids:
            break
        non_thumb = [k for k in kids if "thumb" not in tree.names[k].lower()
                     and "thb" not in tree.names[k].lower()] or kids
        node = max(non_thumb, key=lambda k: (tree.subtree_size(k), -k))
    return {f"{side}_wrist": wrist, f"{side}_elbow": elbow, f"{side}_shoulder": shoulder,
            f"{side}_hand": node}, None


def _lca(tree: JointTree, a: int, b: int) -> int | None:
    pa = [a] + tree.ancestors(a)
    pb = set([b] + tree.ancestors(b))
    for i in pa:
        if i in pb:
            return i
    return None


def _auto_map(tree: JointTree, fixed: dict[str, int]) -> tuple[dict[str, int], list[str]]:
    """Fill canonical joints not in ``fixed``; returns (mapping, problems)."""
    out = dict(fixed)
    problems: list[str] = []
    for side in ("l", "r"):
        keys = [f"{side}_{k}" for k in ("shoulder", "elbow", "wrist", "hand")]
        if all(k in out for k in keys):
            continue
        arm, why = _auto_arm(tree, side)
        if why:
            problems.append(why)
        for k in keys:
            if k not in out and k in arm:
                out[k] = arm[k]
    if "head" not in out:
        heads = _unsided_named(tree, ("head",))
        heads = [h for h in heads if not any(w in tree.names[h].lower() for w in ("end", "top", "nub"))] or heads
        if heads:
            out["head"] = min(heads, key=lambda i: (tree.depth(i), i))
        else:
            problems.append("no joint is named like a head")
    if "head" in out:
        path = list(reversed(tree.ancestors(out["head"])))  # root ... parent of head
        if "pelvis" not in out:
            named = [i for i in _unsided_named(tree, ("pelvis", "hips", "hip"), path)]
            if named:
                out["pelvis"] = named[0]
            else:
                branching = [i for i in path if len(tree.children(i)) >= 2]
                if branching:
                    out["pelvis"] = branching[0]
                elif path:
                    out["pelvis"] = path[0]
                else:
                    problems.append("the head has no ancestors to serve as pelvis")
        if "neck" not in out:
            tol = _zero_tol(tree)
            lens = _lengths(tree)
            below = path[path.index(out["pelvis"]) + 1:] if out.get("pelvis") in path else path
            necks = [i for i in _unsided_named(tree, ("neck",), below) if lens[i] > tol]
            if necks:
                out["neck"] = necks[0]
            elif path:
                out["neck"] = path[-1]
    if "chest" not in out and "l_shoulder" in out and "r_shoulder" in out:
        c = _lca(tree, out["l_shoulder"], out["r_shoulder"])
        if c is not None:
            out["chest"] = c
    for k in JOINTS:
        if k not in out and not any(k[2:] in p or k in p for p in problems):
            problems.append(f"could not place '{k}'")
    return out, problems


def find_map_file(clip: str | Path) -> Path | None:
    """The mapping file for ``clip``: ``<clip>.map.toml``, ``<stem>.map.toml``
    or ``skeleton.map.toml`` in the clip's folder, the first that exists."""
    p = Path(clip)
    for cand in (p.with_name(p.name + ".map.toml"), p.with_name(p.stem + ".map.toml"),
                 p.with_name("skeleton.map.toml")):
        if cand.is_file():
            return cand
    return None


def _key_line(lines: list[str], key: str) -> int:
    pat = re.compile(r"^\s*[\"']?" + re.escape(key) + r"[\"']?\s*=")
    for n, text in enumerate(lines, 1):
        if pat.match(text):
            return n
    return 1


def read_map_file(path: str | Path) -> MapFile:
    """Read a skeleton mapping file (TOML, see the module docstring).

    Raises:
        DemoError: TOML syntax errors (with line and column), unknown
            canonical names (with a suggestion), values of the wrong type.
    """
    file = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise DemoError(f"cannot read mapping file '{file}': {exc}") from None
    register_source(file, text)
    lines = text.splitlines()
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"line (\d+), column (\d+)", str(exc))
        span = Span.point(file, int(m.group(1)), int(m.group(2))) if m else Span.point(file, 1, 1)
        raise DemoError(f"mapping file '{file}' is not valid TOML: {exc}", span,
                        'expected lines like  l_shoulder = "LeftArm"  under a [joints] table') from None
    unknown_tables = set(data) - {"joints", "units", "axes"}
    if unknown_tables:
        t = sorted(unknown_tables)[0]
        raise DemoError(f"unknown table [{t}] in mapping file '{file}'",
                        Span.point(file, _key_line(lines, "[" + t), 1),
                        did_you_mean(t, ("joints", "units", "axes")) or "expected [joints], [units] or [axes]")
    joints_raw = data.get("joints", {})
    if not isinstance(joints_raw, dict):
        raise DemoError(f"[joints] in '{file}' must be a table", Span.point(file, 1, 1))
    joints: dict[str, str] = {}
    key_lines: dict[str, int] = {}
    for key, value in joints_raw.items():
        line = _key_line(lines, key)
        if key not in JOINTS:
            raise DemoError(f"unknown canonical joint '{key}' in mapping file '{file}'",
                            Span.point(file, line, 1, len(key)),
                            did_you_mean(key, JOINTS) or f"expected one of: {', '.join(JOINTS)}")
        if not isinstance(value, str):
            raise DemoError(f"the joint for '{key}' must be a quoted joint name", Span.point(file, line, 1, len(key)))
        joints[key] = value
        key_lines[key] = line
    scale = None
    units = data.get("units", {})
    if isinstance(units, dict) and units:
        if "scale" in units:
            scale = units["scale"]
            if not isinstance(scale, (int, float)) or not np.isfinite(scale) or scale <= 0:
                raise DemoError(f"[units] scale in '{file}' must be a positive number (metres per file unit)",
                                Span.point(file, _key_line(lines, "scale"), 1, 5))
            scale = float(scale)
        elif "unit" in units:
            u = units["unit"]
            if u not in UNITS:
                raise DemoError(f"unknown unit {u!r} in '{file}'", Span.point(file, _key_line(lines, "unit"), 1, 4),
                                f"expected one of: {', '.join(UNITS)}")
            scale = UNITS[u]
    up = None
    axes = data.get("axes", {})
    if isinstance(axes, dict) and "up" in axes:
        up = axes["up"]
        if up not in ("y", "z"):
            raise DemoError(f"[axes] up in '{file}' must be \"y\" or \"z\"", Span.point(file, _key_line(lines, "up"), 1, 2))
    return MapFile(file, joints, scale, up, key_lines)


def _mapping_hint(tree: JointTree, clip: str) -> str:
    p = Path(clip)
    names = tree.joint_names()
    return (
        f"joints in the file: {', '.join(names)}.\n"
        f"Give the mapping by hand in '{p.with_name(p.stem + '.map.toml')}' "
        f"(or 'skeleton.map.toml' in the same folder), e.g.\n"
        "    [joints]\n"
        '    pelvis = "Hips"\n'
        '    l_shoulder = "LeftUpperArm"   # the shoulder joint (upper-arm origin), not the clavicle\n'
        '    l_elbow = "LeftForeArm"\n'
        '    l_wrist = "LeftHand"\n'
        '    l_hand = "LeftHand/end"        # an end site, or the wrist itself\n'
        "Canonical joints: " + ", ".join(JOINTS) + ". Any joint left out is found automatically."
    )


def map_joints(tree: JointTree, clip: str, map_file: MapFile | None = None,
               mapping: Mapping[str, str] | None = None) -> dict[str, int]:
    """Canonical joint name -> node index in ``tree``.

    ``mapping`` (a dict given in code) wins over ``map_file``, which wins over
    the automatic rules.

    Raises:
        DemoError: a given name is not in the tree (with a suggestion), or
            some canonical joint cannot be found; the message lists the
            joints found and the hint explains the mapping file.
    """
    index = {n: i for i, n in enumerate(tree.names)}
    fixed: dict[str, int] = {}
    given: list[tuple[str, str, Span | None]] = []
    if map_file is not None:
        for k, v in map_file.joints.items():
            line = (map_file.lines or {}).get(k, 1)
            given.append((k, v, Span.point(map_file.path, line, 1, len(k))))
    for k, v in (mapping or {}).items():
        if k not in JOINTS:
            raise DemoError(f"unknown canonical joint '{k}' in the mapping", None,
                            did_you_mean(k, JOINTS) or f"expected one of: {', '.join(JOINTS)}")
        given.append((k, v, None))
    for k, v, span in given:
        if v not in index:
            hint = did_you_mean(v, tree.names) or f"joints in '{clip}': {', '.join(tree.joint_names())}"
            raise DemoError(f"'{k} = \"{v}\"': there is no joint '{v}' in '{clip}'", span, hint)
        fixed[k] = index[v]
    out, problems = _auto_map(tree, fixed)
    missing = [k for k in JOINTS if k not in out]
    if missing:
        raise DemoError(
            f"cannot map the skeleton of '{clip}' to the canonical joints "
            f"(missing: {', '.join(missing)}): " + "; ".join(problems),
            Span.point(clip, tree.lines[0] if tree.lines and tree.lines[0] else 1, 1),
            _mapping_hint(tree, clip),
        )
    return out


def infer_scale(tree: JointTree, joints: Mapping[str, int]) -> tuple[float, str, float]:
    """Metres per file unit, inferred from the skeleton's size.

    The size ``S`` is the left and right arm chains (shoulder to elbow to
    wrist, averaged) plus the spine chain from the pelvis to the head, all
    summed bone lengths in the rest pose.  For an adult this is about 1 m
    (0.5 m arm + 0.5 m pelvis to head).  The unit is the one of ``m``,
    ``cmu``, ``cm``, ``mm`` that brings ``S`` closest to 0.95 m on a log
    scale; the boundaries fall at S = 4 (m | cmu), 40 (cmu | cm) and
    300 (cm | mm) file units.  Inches are never inferred (they overlap cm for
    small people); give ``[units] unit = "in"`` in a mapping file.

    Returns:
        (metres per unit, unit name, S in file units).
    """
    lens = _lengths(tree)

    def chain(a: int, b: int) -> float:
        # summed bone lengths from ancestor a down to descendant b
        total, i = 0.0, b
        while i != a and i >= 0:
            total += float(lens[i])
            i = tree.parents[i]
        return total if i == a else 0.0

    arms = []
    for s in ("l", "r"):
        arms.append(chain(joints[f"{s}_shoulder"], joints[f"{s}_elbow"])
                    + chain(joints[f"{s}_elbow"], joints[f"{s}_wrist"]))
    size = float(np.mean(arms)) + chain(joints["pelvis"], joints["head"])
    if not np.isfinite(size) or size <= 0:
        return 1.0, "m", size
    cands = ("m", "cmu", "cm", "mm")
    best = min(cands, key=lambda u: abs(np.log(size * UNITS[u] / 0.95)))
    return UNITS[best], best, size
