"""Composition: MotionIR on one robot becomes a list of untimed pieces.

``flatten`` walks the IR and returns :class:`Piece` values, each a stretch
of motion in *demonstrated* time (the tempo the demonstrator used, changed
by ``speed`` and ``lasting``), one after another:

- a clip is read, trimmed, normalized, edited (rotate, scale, mirror act on
  the normalized targets, paper 4.2-4.3) and retargeted (paper 3), cached on
  disk by the content of everything it depends on;
- ``speed``/``lasting``/``reversed`` change the times or order of pieces,
  ``repeat`` repeats them, ``hold`` is a piece that does not move;
- ``together`` merges its children onto one time grid: each drives its own
  joints, and a shorter child holds its last posture.

A piece says which joints it drives; ``fill`` then gives every undriven
joint the posture it had at the end of the previous piece (the robot starts
at its standing posture), so an arm that is not part of a step stays where
it was. Timing (``mscript.timing``) turns the pieces, and the transitions
between them, into a trajectory.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from mscript import __version__
from mscript.errors import Diagnostic, MscriptError, Span
from mscript.semantics import lower as L

__all__ = ["Piece", "BuildContext", "flatten", "fill", "demonstrated_duration", "learn_stochastic"]

COMPOSE_VERSION = "compose-3"


@dataclass(frozen=True, eq=False)
class Piece:
    """A stretch of motion in demonstrated time.

    Attributes:
        times: ``(n,)`` seconds from 0, increasing (n >= 2).
        q: ``(n, n_joints)`` rad; only the ``driven`` columns are meaningful
            until :func:`fill` has run.
        driven: ``(n_joints,)`` bool, the joints this piece moves.
        label: what made it, e.g. ``greeting > wave_left repeat 2``.
        span: the script text that asked for it.
        hold: True for ``hold``: the robot keeps its posture.
        keyframes: True when ``q`` already holds key postures (a stochastic
            motion); otherwise timing first reduces the dense frames to key
            frames (paper 4.1).
        target: seconds the *timed* piece should last (``stochastic NAME for
            60s``); timing ends the piece at the key frame that reaches it.
    """

    times: np.ndarray
    q: np.ndarray
    driven: np.ndarray
    label: str
    span: Span | None = None
    hold: bool = False
    keyframes: bool = False
    target: float | None = None

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0])


@dataclass
class BuildContext:
    """What building a motion for one robot needs; no globals.

    Attributes:
        robot: the :class:`mscript.robots.Robot`.
        cache: a :class:`mscript.retarget.Cache`, or None for no disk cache.
        options: :class:`mscript.retarget.RetargetOptions`.
        warnings: collected :class:`Diagnostic` warnings, in order.
        progress: called as ``progress(label)`` before each clip is built.
        seed: the seed of stochastic motions that give none (None: fresh).
    """

    robot: object
    cache: object | None = None
    options: object | None = None
    warnings: list[Diagnostic] = field(default_factory=list)
    progress: Callable[[str], None] | None = None
    seed: int | None = None
    _memo: dict = field(default_factory=dict)
    _warned: set = field(default_factory=set)

    def warn(self, message: str, span: Span | None, hint: str | None = None) -> None:
        key = (message, span)
        if key not in self._warned:
            self._warned.add(key)
            self.warnings.append(Diagnostic(message, span, hint, "warning"))


# -- clips ----------------------------------------------------------------------

def _clip_key(clip: L.Clip, ctx: BuildContext, limbs: tuple[str, ...]) -> str:
    from mscript.retarget.cache import ALGORITHM_VERSION

    h = hashlib.sha256()
    robot = ctx.robot
    for part in (COMPOSE_VERSION, ALGORITHM_VERSION, __version__, ctx.options.key(), ",".join(limbs),
                 repr(clip.trim), repr([(e.kind, e.value, e.axis) for e in clip.edits])):
        h.update(part.encode())
        h.update(b"\0")
    h.update(Path(clip.demo).read_bytes())
    h.update(b"\0")
    digest = ctx._memo.get(("robot-digest",))
    if digest is None:
        r = hashlib.sha256()
        r.update(robot.profile.text if isinstance(robot.profile.text, bytes) else str(robot.profile.text).encode())
        r.update(Path(robot.urdf_path).read_bytes())
        digest = ctx._memo[("robot-digest",)] = r.digest()
    h.update(digest)
    return h.hexdigest()


def _trim(demo, window: tuple[float, float], span: Span | None, ctx: BuildContext):
    from mscript.demos.types import Demo

    start, end = window
    if start >= demo.duration:
        raise MscriptError(f"the trim starts at {start:g} s but '{Path(demo.source).name}' lasts only "
                           f"{demo.duration:.2f} s", span)
    if end > demo.duration + 1e-9:
        ctx.warn(f"the trim ends at {end:g} s but '{Path(demo.source).name}' lasts only "
                 f"{demo.duration:.2f} s: kept up to its end", span)
    sel = (demo.times >= start - 1e-9) & (demo.times <= end + 1e-9)
    if sel.sum() < 2:
        raise MscriptError(f"the trim {start:g}s..{end:g}s keeps fewer than two frames of "
                           f"'{Path(demo.source).name}'", span)
    t = demo.times[sel]
    return Demo(
        source=demo.source,
        times=t - t[0],
        positions=demo.positions[sel],
        orientations=None if demo.orientations is None else demo.orientations[sel],
        arm_lengths=demo.arm_lengths,
        hand_flex=None if demo.hand_flex is None else demo.hand_flex[sel],
        skeleton=demo.skeleton,
        meta=dict(demo.meta),
    )


# Warnings found while a clip was built are stored beside its cached path, so a
# second run says the same as the first. A warning's place is stored as the
# index of the edit it belongs to (-1: the action), not as a line, because the
# cache key leaves spans out: the script may have moved since.

def _warnings_file(ctx: BuildContext, key: str) -> Path:
    return ctx.cache.file(key).with_suffix(".warnings.json")


def _span_ref(span: Span | None, clip: L.Clip) -> int:
    for i, e in enumerate(clip.edits):
        if e.span is not None and span == e.span:
            return i
    return -1


def _store_warnings(ctx: BuildContext, key: str, clip: L.Clip, warns: list[Diagnostic]) -> None:
    import json

    from mscript.fileio import write_atomic

    rows = [{"message": w.message, "hint": w.hint, "at": _span_ref(w.span, clip)} for w in warns]
    try:
        write_atomic(_warnings_file(ctx, key), json.dumps(rows).encode(), fsync=False)
    except OSError:
        pass


def _stored_warnings(ctx: BuildContext, key: str, clip: L.Clip) -> list[Diagnostic] | None:
    """The warnings stored with a cached clip; None when there is no readable record
    (the path is then built again, so nothing said the first time is lost)."""
    import json

    try:
        rows = json.loads(_warnings_file(ctx, key).read_text(encoding="utf-8"))
        out = []
        for r in rows:
            at = int(r["at"])
            span = clip.edits[at].span if 0 <= at < len(clip.edits) else clip.span
            out.append(Diagnostic(str(r["message"]), span, r["hint"], "warning"))
        return out
    except (OSError, ValueError, KeyError, TypeError, IndexError):
        return None


def _edit_limit_warnings(path, clip: L.Clip, ctx: BuildContext) -> list[Diagnostic]:
    """Joints the clip's rotate/scale edits newly hold at a position or velocity
    limit (issue: an edit is clamped at the limit and says so, never silently)."""
    from mscript import edit as E
    from mscript.edit.clearance import edit_name

    shaping = [e for e in clip.edits if e.kind in ("rotate", "scale")]
    if not shaping or path is None:
        return []
    base = replace(clip, edits=tuple(e for e in clip.edits if e.kind == "mirror"))
    base_path, _ = _build_clip(base, ctx)
    if base_path is None:
        return []
    what = " ".join(edit_name(e.kind, e.value) for e in shaping)
    return E.limit_warnings(base_path, path, shaping[-1].span, what=what, robot=ctx.robot)


def _robot_limbs(clip: L.Clip, ctx: BuildContext) -> tuple[str, ...]:
    from mscript.retarget import LIMBS

    robot = ctx.robot
    limbs = []
    for limb in LIMBS:
        if limb not in clip.limbs:
            continue
        if not robot.limbs.get(limb):
            if ("no-limb", limb) not in ctx._warned:
                ctx._warned.add(("no-limb", limb))
                ctx.warn(f"{robot.name} has no {limb.replace('_', ' ')} joints: the "
                         f"{limb.replace('_', ' ')} part of '{clip.name}' (and of any other motion) "
                         "is skipped", clip.span)
            continue
        limbs.append(limb)
    return tuple(limbs)


def _build_clip(clip: L.Clip, ctx: BuildContext) -> "object":
    """The retarget JointPath of a clip (cached in memory and on disk)."""
    from mscript import edit
    from mscript.demos import read_demo
    from mscript.retarget import RetargetOptions, normalize, solve

    ctx.options = ctx.options or RetargetOptions()
    limbs = _robot_limbs(clip, ctx)
    memo_key = (clip.demo, clip.trim, tuple((e.kind, e.value, e.axis) for e in clip.edits), limbs)
    if memo_key in ctx._memo:
        return ctx._memo[memo_key]
    if ctx.progress:
        ctx.progress(clip.name)
    key = None
    path = None
    warns: list[Diagnostic] | None = None
    if ctx.cache is not None:
        try:
            key = _clip_key(clip, ctx, limbs)
        except OSError as exc:
            raise MscriptError(f"cannot read '{clip.demo}': {exc.strerror or exc}", clip.span) from None
        warns = _stored_warnings(ctx, key, clip)
        path = ctx.cache.get(key) if warns is not None else None
    if path is None:
        demo = read_demo(clip.demo)
        if clip.trim is not None:
            demo = _trim(demo, clip.trim, clip.span, ctx)
        # each rotate and scale held back where it would take an arm into the body
        edited = edit.apply_edits(normalize(demo), clip.edits, ctx.robot, limbs, retarget_options=ctx.options)
        targets, warns = edited.targets, list(edited.warnings)
        import warnings

        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            path = solve(targets, ctx.robot, limbs or ("left_arm",), ctx.options) if limbs else None
        for w in caught:  # the IK's own warnings become diagnostics at the action
            text = str(w.message).split(": ", 1)[-1]
            warns.append(Diagnostic(f"'{clip.name}': {text}", clip.span,
                                    "validation checks the real collision geometry; this is the IK's "
                                    "conservative keep-out", "warning"))
        if path is None:
            raise MscriptError(f"'{clip.name}' drives no joint of {ctx.robot.name}", clip.span)
        if ctx.cache is not None and key is not None:
            ctx.cache.put(key, path)
            _store_warnings(ctx, key, clip, warns)
    for w in warns + _edit_limit_warnings(path, clip, ctx):
        ctx.warn(w.message, w.span, w.hint)
    ctx._memo[memo_key] = (path, limbs)
    return ctx._memo[memo_key]


# -- flattening -------------------------------------------------------------------

def _join(trail: str, label: str) -> str:
    if trail and label and trail.rsplit(" > ", 1)[-1] == label:
        return trail
    return f"{trail} > {label}" if trail and label else (label or trail)


def _retime(pieces: list[Piece], factor: float) -> list[Piece]:
    """Demonstrated times divided by ``factor`` (2 = twice as fast)."""
    return [replace(p, times=p.times / factor) for p in pieces]


def demonstrated_duration(pieces: list[Piece]) -> float:
    """Total demonstrated time of pieces (transitions not counted), seconds."""
    return float(sum(p.duration for p in pieces))


def _merge_together(children: list[list[Piece]], n_joints: int, label: str,
                    span: Span | None, node: L.Together) -> Piece:
    """Children at the same time on one time grid (the finest frame time)."""
    flat: list[Piece] = []
    for pieces in children:
        if not pieces:
            continue
        if len(pieces) == 1:
            flat.append(pieces[0])
            continue
        # a child that is itself a sequence: its pieces back to back
        t_all, q_all, off = [], [], 0.0
        driven = np.zeros(n_joints, bool)
        for p in pieces:
            t_all.append(p.times - p.times[0] + off)
            q_all.append(p.q)
            off = t_all[-1][-1] + 1e-3
            driven |= p.driven
        flat.append(Piece(np.concatenate(t_all), np.concatenate(q_all), driven, pieces[0].label, pieces[0].span))
    if not flat:
        raise MscriptError("'together' has nothing to perform", span)
    dt = min(float(np.min(np.diff(p.times))) for p in flat if len(p.times) > 1)
    dt = max(dt, 1e-3)
    total = max(p.duration for p in flat)
    n = int(np.ceil(total / dt - 1e-9)) + 1
    grid = np.linspace(0.0, total, max(n, 2))
    q = np.zeros((len(grid), n_joints))
    driven = np.zeros(n_joints, bool)
    for p in flat:
        cols = np.where(p.driven & ~driven)[0]
        t = p.times - p.times[0]
        idx = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 2)
        u = np.clip((grid - t[idx]) / np.maximum(t[idx + 1] - t[idx], 1e-12), 0.0, 1.0)
        sub = p.q[:, cols]
        q[:, cols] = sub[idx] * (1 - u)[:, None] + sub[idx + 1] * u[:, None]
        driven[cols] = True
    return Piece(grid, q, driven, label, span)


def flatten(ir: L.MotionIR, ctx: BuildContext, trail: str = "", site: Span | None = None) -> list[Piece]:
    """The pieces of ``ir`` on ``ctx.robot``, in order (see the module doc)."""
    n_joints = ctx.robot.n_joints
    if isinstance(ir, L.Clip):
        path, limbs = _build_clip(ir, ctx)
        driven = np.zeros(n_joints, bool)
        for limb in limbs:
            driven[list(ctx.robot.limbs[limb])] = True
        return [Piece(np.asarray(path.times, float), np.asarray(path.q, float), driven,
                      _join(trail, ir.name),
                      site or ir.span)]
    if isinstance(ir, L.Hold):
        q = np.zeros((2, n_joints))
        return [Piece(np.array([0.0, ir.seconds]), q, np.zeros(n_joints, bool),
                      _join(trail, f"hold {ir.seconds:g}s"), ir.span, hold=True)]
    if isinstance(ir, L.Sequence):
        sub_trail = _join(trail, ir.label) if ir.label and ir.label != "play" else trail
        out: list[Piece] = []
        for item in ir.items:
            out.extend(flatten(item, ctx, sub_trail, ir.span if ir.label != "play" else site))
        return out
    if isinstance(ir, L.Together):
        children = [flatten(c, ctx, "", None) for c in ir.items]
        labels = " + ".join(p[0].label for p in children if p)
        return [_merge_together(children, n_joints, _join(trail, f"together({labels})"), ir.span or site, ir)]
    if isinstance(ir, L.Retime):
        pieces = flatten(ir.child, ctx, trail, site)
        if ir.kind == "speed":
            return _retime(pieces, ir.value)
        if ir.kind == "lasting":
            total = demonstrated_duration(pieces)
            if total <= 0:
                raise MscriptError("'lasting' of a motion that takes no time", ir.span)
            return _retime(pieces, total / ir.value)
        if ir.kind == "reversed":
            return [replace(p, times=p.times[-1] - p.times[::-1], q=p.q[::-1].copy()) for p in reversed(pieces)]
        raise MscriptError(f"unknown time edit '{ir.kind}'", ir.span)  # pragma: no cover
    if isinstance(ir, L.Repeat):
        pieces = flatten(ir.child, ctx, trail, site)
        return pieces * ir.count
    if isinstance(ir, L.Stochastic):
        return [_stochastic(ir, ctx, trail, site)]
    raise MscriptError(f"cannot perform {type(ir).__name__}")  # pragma: no cover


def _PathView(robot: str, times, q, joint_names, limbs=()):
    """A dense path as key-frame extraction reads it (see ``PathView``)."""
    from mscript.keyframes.motion import PathView

    return PathView(robot, times, q, tuple(joint_names), tuple(limbs))


#: Key frames of stochastic sources, in-process: content hash -> key-frame indices.
_KEYFRAME_MEMO: dict[str, np.ndarray] = {}
_KEYFRAME_CODE: list[bytes] = []


def _keyframe_code_digest() -> bytes:
    """A digest of the key-frame extractor's code (its package's sources), so a change invalidates the cache."""
    if not _KEYFRAME_CODE:
        import mscript.keyframes as kf

        h = hashlib.sha256()
        for f in sorted(Path(kf.__file__).parent.glob("*.py")):
            h.update(f.name.encode())
            h.update(f.read_bytes())
        _KEYFRAME_CODE.append(h.digest())
    return _KEYFRAME_CODE[0]


def _source_keyframes(view, label: str, ctx: BuildContext):
    """``extract_keyframes(view)``, cached in-process and on disk next to the retargeting cache
    (``<cache>/keyframes/<key>.npy``: the key frames' indices), keyed by the piece's content
    (times, postures, joint names, robot and its position limits) and the extractor's code.
    The key frames are chosen for the played path, flattened at the robot's position limits
    (``extract_keyframes(position_limits=...)``), as the timing stage plays it. Their postures
    are the demonstrated ones (``DEMONSTRATED_POSTURES``): a stochastic model clusters and
    recombines postures the demonstrator took (paper 5.2), not values fitted for playback."""
    from mscript.keyframes.motion import DEMONSTRATED_POSTURES, KeyframeMotion, extract_keyframes

    h = hashlib.sha256()
    h.update(_keyframe_code_digest())
    for a in (np.ascontiguousarray(view.times, float), np.ascontiguousarray(view.q, float)):
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    h.update("\0".join((view.robot,) + tuple(view.joint_names)).encode())
    lower = np.ascontiguousarray(ctx.robot.lower, float)
    upper = np.ascontiguousarray(ctx.robot.upper, float)
    lower, upper = lower.copy(), upper.copy()
    lower.setflags(write=False)
    upper.setflags(write=False)
    h.update(lower.tobytes() + upper.tobytes())       # playback is flattened at the limits
    key = h.hexdigest()
    keys = _KEYFRAME_MEMO.get(key)
    folder = getattr(ctx.cache, "folder", None) if ctx.cache is not None else None
    file = Path(folder) / "keyframes" / f"{key}.npy" if folder is not None else None
    if keys is None and file is not None and file.is_file():
        try:
            keys = np.load(file, allow_pickle=False).astype(np.int64)
            if keys.ndim != 1 or len(keys) == 0 or keys.min() < 0 or keys.max() >= view.n_frames \
                    or np.any(np.diff(keys) <= 0):
                keys = None
        except (OSError, ValueError):
            keys = None
    if keys is None:
        kf = extract_keyframes(view, DEMONSTRATED_POSTURES, source=label, position_limits=(lower, upper))
        keys = np.asarray(kf.indices, dtype=np.int64)
        if file is not None:
            try:
                file.parent.mkdir(parents=True, exist_ok=True)
                tmp = file.with_name(f"{file.name}.{id(keys)}.tmp")
                with open(tmp, "wb") as fh:
                    np.save(fh, keys)
                tmp.replace(file)
            except OSError:
                pass
        _KEYFRAME_MEMO[key] = keys
        return kf
    _KEYFRAME_MEMO[key] = keys
    times = np.asarray(view.times, float)[keys] - float(view.times[0])
    q = np.array(view.q[keys], dtype=float)
    for a in (times, q):
        a.setflags(write=False)
    return KeyframeMotion(times=times, q=q, joint_names=tuple(view.joint_names), limbs=tuple(view.limbs),
                          source=label, robot=view.robot, indices=keys, frames=view.n_frames,
                          lower=lower, upper=upper)


def learn_stochastic(ir: L.Stochastic, ctx: BuildContext):
    """The stochastic model of ``ir`` on ``ctx.robot`` (paper 5.2): key frames
    of every source piece (paper 4.1; cached, see :func:`_source_keyframes`),
    clustered with Gaussian ART, and the transition graph. Returns
    ``(StochasticModel, driven (n_joints,) bool)``."""
    from mscript.models.stochastic import learn

    robot = ctx.robot
    sequences = []
    driven = np.zeros(robot.n_joints, bool)
    for src in ir.sources:
        for p in fill(flatten(src, ctx, "", None), robot.standing_q):
            if p.hold or len(p.times) < 3:
                continue
            view = _PathView(robot.name, p.times - p.times[0], p.q, tuple(robot.joint_names), ())
            sequences.append(_source_keyframes(view, p.label, ctx))
            driven |= p.driven
    if not sequences:
        raise MscriptError(f"stochastic '{ir.name}' has no motion to learn from", ir.span)
    kw = {} if ir.vigilance is None else {"vigilance": ir.vigilance}
    model = learn(sequences, lower=robot.lower, upper=robot.upper,
                  joint_names=tuple(robot.joint_names), **kw)
    return model, driven


def _stochastic(ir: L.Stochastic, ctx: BuildContext, trail: str, site: Span | None) -> Piece:
    """A stochastic motion (paper 6.2): a seeded walk on the learned graph, its key postures and the
    moves between them kept clear of self-collision (:mod:`mscript.models.safety`)."""
    from mscript.models.safety import Clearance
    from mscript.models.stochastic import generate_motion, resolve_seed

    model, driven = learn_stochastic(ir, ctx)
    seed = ir.seed if ir.seed is not None else ctx.seed
    if seed is None:
        seed = resolve_seed(None)
        ctx.warnings.append(Diagnostic(
            f"stochastic '{ir.name}' used seed {seed}", ir.span,
            f"add 'seed {seed}' to its block to get this motion again", "note"))
    clearance = Clearance.for_model(ctx.robot, model, driven)
    gen = generate_motion(model, ir.seconds, seed, clearance=clearance, initial=ctx.robot.standing_q)
    if gen.stats.get("unsafe"):
        ctx.warn(f"stochastic '{ir.name}': no collision-free posture found for every step; "
                 "some key postures were accepted unchecked", ir.span,
                 "try another seed, or a higher vigilance")
    return Piece(np.asarray(gen.times, float), np.array(gen.postures, float), driven,
                 _join(trail, ir.name), site or ir.span, keyframes=True, target=float(ir.seconds))


def fill(pieces: list[Piece], start: np.ndarray) -> list[Piece]:
    """Undriven joints keep the posture of the end of the previous piece.

    ``start`` ``(n_joints,)`` is where the robot is before the first piece
    (its standing posture). Returns new pieces with every column set.
    """
    state = np.asarray(start, float).copy()
    out = []
    for p in pieces:
        q = np.array(p.q, float, copy=True)
        keep = ~p.driven
        q[:, keep] = state[keep]
        out.append(replace(p, q=q))
        state = q[-1].copy()
    return out
