"""What ``mscript plot`` draws, as arrays (no matplotlib here).

* :func:`demo_motion` / :func:`script_motion`: the dense joint angles of a
  demonstration retargeted onto a robot, or of one motion of a script as the
  interpreter builds it (``flatten`` + ``fill``, pieces back to back in
  demonstrated time), with their key frames (paper 4.1) and the playback
  from those key frames: a :class:`MotionData`.
* :func:`wrist_positions`: the robot's wrist by forward kinematics, in the
  torso frame (see :data:`FRAME`).
* :func:`wrist_paths`: the wrist path of a motion and of edited variants of
  it (``rotate``, ``scale``, ``mirror`` applied to the normalized targets
  and solved again, paper 4.2-4.3): a list of :class:`WristPath`.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Mapping, Sequence

import numpy as np

from mscript.errors import MscriptError, did_you_mean

__all__ = ["DEMO_EXTENSIONS", "FRAME", "Segment", "MotionData", "WristPath", "parse_variant", "demo_motion",
           "script_motion", "wrist_positions", "target_positions", "shoulder_position", "wrist_paths", "driven_sides"]

#: Demonstration file types (anything else is taken for a ``.motion`` script).
DEMO_EXTENSIONS = (".bvh", ".mvnx", ".csv")

#: The frame of every wrist position: the robot's torso frame placed where it
#: is at the standing posture, with axes forward, left, up (the robot's body
#: axes) and its origin at the base (root link) origin; metres. When the
#: torso does not move this is simply the base frame; when it does, the path
#: is the wrist relative to the chest, which is what the arm targets are.
FRAME = "torso frame at standing (x forward, y left, z up; origin at the base), metres"

_PLOT_VERSION = "plot-variant-1"


@dataclass(frozen=True)
class Segment:
    """A stretch of the motion: the whole demo, or one piece of a script's motion.

    Attributes:
        label: what made it (``hearts > heart rotate 30deg``).
        start, end: frame index range ``[start, end)`` into :attr:`MotionData.times`.
        t0, t1: its first and last time, seconds.
        hold: True for ``hold``.
    """

    label: str
    start: int
    end: int
    t0: float
    t1: float
    hold: bool = False


@dataclass(frozen=True, eq=False)
class MotionData:
    """Dense joint angles of one motion with its key frames.

    Attributes:
        robot: the :class:`~mscript.robots.Robot`.
        source: a demo path, or ``FILE:NAME``.
        times: ``(n,)`` seconds, non-decreasing (pieces back to back; a
            boundary time occurs twice, once per piece).
        q: ``(n, n_joints)`` rad, every joint (undriven ones filled).
        reconstruction: ``(n, n_joints)`` rad, playback from the key frames
            (per piece, with the piece's own interpolant).
        driven: ``(n_joints,)`` bool, the joints some piece moves.
        limbs: the driven limbs, in :data:`mscript.robots.LIMBS` order.
        key_index: ``(k,)`` frame indices of the key frames into ``times``.
        segments: the pieces, in order.
        rms_deg, max_deg: ``(n_joints,)`` per-joint playback error, degrees
            (0 for undriven joints).
    """

    robot: object
    source: str
    times: np.ndarray
    q: np.ndarray
    reconstruction: np.ndarray
    driven: np.ndarray
    limbs: tuple[str, ...]
    key_index: np.ndarray
    segments: tuple[Segment, ...]
    rms_deg: np.ndarray
    max_deg: np.ndarray

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(self.robot.joint_names)

    @property
    def n_frames(self) -> int:
        return int(len(self.times))

    @property
    def worst_rms_deg(self) -> float:
        return float(self.rms_deg.max()) if self.rms_deg.size else 0.0

    @property
    def worst_max_deg(self) -> float:
        return float(self.max_deg.max()) if self.max_deg.size else 0.0

    def limb_joints(self) -> dict[str, list[int]]:
        """Driven limb -> its joint indices (limbs of the robot with no joint left out)."""
        out = {}
        for limb in self.limbs:
            idx = [i for i in self.robot.limbs.get(limb, ()) if self.driven[i]]
            if idx:
                out[limb] = idx
        return out


@dataclass(frozen=True, eq=False)
class WristPath:
    """The robot's wrist path of one motion (or one edited variant of it).

    Attributes:
        label: ``"original"`` or the variant's text (``"rotate 30deg"``).
        times: ``(n,)`` seconds.
        positions: side (``left``/``right``) -> ``(n, 3)`` wrist positions
            in :data:`FRAME`, metres, for each driven arm.
        key_index: ``(k,)`` frame indices of the key frames.
        shoulders: side -> ``(3,)`` shoulder position at standing, same frame.
        segments: the pieces (as in :class:`MotionData`).
        warnings: what the edits had to clamp (``Diagnostic`` values).
        robot: the robot's name.
        targets: side -> ``(n, 3)`` the wrist target the IK was given (the
            demonstration scaled to the robot's arm, paper eq. 4), same
            frame; demo files only (None for scripts).
        wrist_error: side -> ``(n,)`` distance from the wrist to its
            target, fraction of the robot's arm length; demo files only.
    """

    label: str
    times: np.ndarray
    positions: Mapping[str, np.ndarray]
    key_index: np.ndarray
    shoulders: Mapping[str, np.ndarray]
    segments: tuple[Segment, ...] = ()
    warnings: tuple = ()
    robot: str = ""
    targets: Mapping[str, np.ndarray] | None = None
    wrist_error: Mapping[str, np.ndarray] | None = None


# -- variants -----------------------------------------------------------------------

def parse_variant(text: str):
    """``"rotate 30deg"``, ``"scale 1.5"``, ``"scale 70%"``, ``"rotate 20deg about x"``,
    ``"mirror"`` (or several, ``"mirror rotate 30deg"``) -> a tuple of
    :class:`mscript.semantics.lower.Edit`, in the script language's own words."""
    from mscript.semantics import lower as L
    from mscript.syntax import ast as A
    from mscript.syntax.parser import parse

    words = " ".join(str(text).split())
    if not words:
        raise MscriptError("an empty --variants entry", hint='e.g. --variants "rotate 30deg" "scale 1.5"')
    try:
        script = parse(f"play variant {words}\n", "<--variants>")
    except MscriptError:
        raise MscriptError(f"cannot read the variant '{words}'",
                           hint="write it as in a script: 'rotate 30deg', 'rotate 15deg about x', "
                                "'scale 1.5', 'scale 70%', 'mirror'") from None
    transforms = script.statements[0].motion.transforms
    edits = []
    for t in transforms:
        if isinstance(t, A.Rotate):
            if t.angle.unit not in ("deg", "rad"):
                raise MscriptError(f"variant '{words}': a rotation needs an angle unit (deg or rad), "
                                   f"got '{t.angle.text}{t.angle.unit or ''}'", hint=f"rotate {t.angle.text}deg")
            axis = t.axis.name if t.axis else "z"
            if axis not in ("x", "y", "z"):
                raise MscriptError(f"variant '{words}': unknown axis '{axis}' (expected x, y or z)",
                                   hint=did_you_mean(axis, ("x", "y", "z")))
            edits.append(L.Edit("rotate", t.angle.radians(), axis))
        elif isinstance(t, A.Scale):
            if t.factor.unit not in (None, "", "%"):
                raise MscriptError(f"variant '{words}': a scale is a number or a percentage, "
                                   f"not '{t.factor.text}{t.factor.unit}'")
            factor = t.factor.fraction()
            if not factor > 0:
                raise MscriptError(f"variant '{words}': scale needs a positive factor, got {factor:g}")
            edits.append(L.Edit("scale", factor))
        elif isinstance(t, A.Mirror):
            edits.append(L.Edit("mirror"))
        else:
            raise MscriptError(f"variant '{words}': only rotate, scale and mirror change a wrist path",
                               hint="time edits (speed, lasting, reversed, repeat) draw the same path")
    if not edits:
        raise MscriptError(f"variant '{words}' has no edit", hint="e.g. 'rotate 30deg'")
    return tuple(edits)


def _edit_targets(targets, edits):
    """Apply lowered edits to normalized targets; ``(targets, warnings)``."""
    from mscript import edit as E

    warnings = []
    for e in edits:
        if e.kind == "rotate":
            targets, w = E.rotate(targets, e.value, axis=e.axis)
        elif e.kind == "scale":
            targets, w = E.scale(targets, e.value)
        else:
            targets, w = E.mirror(targets)
        warnings.extend(w)
    return targets, tuple(warnings)


def _edited_limbs(limbs: Sequence[str], edits) -> tuple[str, ...]:
    from mscript.edit import mirror_limbs
    from mscript.robots import LIMBS

    for e in edits:
        if e.kind == "mirror":
            limbs = mirror_limbs(limbs)
    return tuple(l for l in LIMBS if l in limbs)


# -- forward kinematics -------------------------------------------------------------

def shoulder_position(robot, side: str) -> np.ndarray:
    """``(3,)`` the shoulder at standing in :data:`FRAME`, metres."""
    return np.asarray(robot.body_axes).T @ np.asarray(robot.shoulders[side], dtype=float)


def wrist_positions(robot, q: np.ndarray, sides: Sequence[str] = ("left", "right")) -> dict[str, np.ndarray]:
    """side -> ``(n, 3)`` wrist positions in :data:`FRAME` (metres) for ``(n, n_joints)`` postures ``q``."""
    import pinocchio as pin

    q = np.atleast_2d(np.asarray(q, dtype=float))
    model = robot.model
    data = model.createData()
    fid = {s: robot.frame_ids[f"{s}_wrist"] for s in sides}
    torso_id = robot.frame_ids.get("torso")
    pin.framesForwardKinematics(model, data, np.asarray(robot.standing_q, dtype=float))
    standing_torso = data.oMf[torso_id].copy() if torso_id is not None else None
    out = {s: np.empty((len(q), 3)) for s in sides}
    for i, qi in enumerate(q):
        pin.framesForwardKinematics(model, data, qi)
        to_frame = standing_torso * data.oMf[torso_id].inverse() if torso_id is not None else None
        for s in sides:
            p = data.oMf[fid[s]].translation
            out[s][i] = to_frame.act(p) if to_frame is not None else p
    axes = np.asarray(robot.body_axes, dtype=float)
    for s in sides:
        out[s] = out[s] @ axes            # rows: p_body = axes^T p  <=>  P axes
        out[s].setflags(write=False)
    return out


def driven_sides(limbs: Sequence[str]) -> tuple[str, ...]:
    """The arm sides among ``limbs`` (``left_arm`` -> ``left``)."""
    return tuple(l[: -len("_arm")] for l in ("left_arm", "right_arm") if l in limbs)


# -- key frames ---------------------------------------------------------------------

def _keys_of(robot, times: np.ndarray, q: np.ndarray, limbs, hold: bool, source: str):
    """(key indices into the piece, reconstruction ``(n, n_joints)``)."""
    from mscript.keyframes import extract_keyframes

    n = len(times)
    if hold or n < 3:
        return np.array(sorted({0, n - 1}), dtype=int), np.array(q, dtype=float)
    t = np.asarray(times, dtype=float) - float(times[0])
    keep = np.concatenate(([True], np.diff(t) > 0))          # a reversed or merged piece may repeat a time
    idx = np.flatnonzero(keep)
    from mscript.keyframes.motion import PathView

    view = PathView(robot.name, t[idx], np.asarray(q, dtype=float)[idx], tuple(robot.joint_names), tuple(limbs))
    motion = extract_keyframes(view, source=source, position_limits=(robot.lower, robot.upper))
    keys = idx[np.asarray(motion.indices, dtype=int)]
    return keys, motion.reconstruct(t)


def _assemble(robot, source: str, pieces, limbs) -> MotionData:
    """pieces: ``[(label, times, q, driven, hold)]`` -> :class:`MotionData` (back to back)."""
    from mscript.robots import LIMBS

    times, qs, recs, keys, segs = [], [], [], [], []
    offset, start = 0.0, 0
    driven = np.zeros(robot.n_joints, bool)
    for label, t, q, drv, hold in pieces:
        t = np.asarray(t, dtype=float)
        t = t - t[0] + offset
        k, rec = _keys_of(robot, t, q, limbs, hold, label)
        times.append(t)
        qs.append(np.asarray(q, dtype=float))
        recs.append(rec)
        keys.append(k + start)
        segs.append(Segment(label, start, start + len(t), float(t[0]), float(t[-1]), bool(hold)))
        driven |= np.asarray(drv, bool)
        start += len(t)
        offset = float(t[-1])
    if not times:
        raise MscriptError(f"{source}: nothing to draw")
    T, Q, R = np.concatenate(times), np.concatenate(qs), np.concatenate(recs)
    diff = np.degrees(R - Q)
    rms = np.sqrt(np.mean(diff ** 2, axis=0))
    mx = np.abs(diff).max(axis=0)
    rms[~driven] = 0.0
    mx[~driven] = 0.0
    for a in (T, Q, R):
        a.setflags(write=False)
    limbs = tuple(l for l in LIMBS if l in limbs)
    return MotionData(robot=robot, source=source, times=T, q=Q, reconstruction=R, driven=driven, limbs=limbs,
                      key_index=np.unique(np.concatenate(keys)), segments=tuple(segs), rms_deg=rms, max_deg=mx)


def _driven_mask(robot, limbs) -> np.ndarray:
    m = np.zeros(robot.n_joints, bool)
    for limb in limbs:
        m[list(robot.limbs.get(limb, ()))] = True
    return m


# -- demos --------------------------------------------------------------------------

def _variant_key(base_key: str, edits) -> str:
    h = hashlib.sha256()
    h.update(_PLOT_VERSION.encode())
    h.update(base_key.encode())
    h.update(repr([(e.kind, float(e.value), e.axis) for e in edits]).encode())
    return h.hexdigest()


def _demo_path(demo, robot, limbs, edits=(), cache=None, *, with_targets: bool = False):
    """The retargeted (and edited) JointPath of a demo, cached; ``(path, limbs, warnings)``
    (and the edited :class:`~mscript.retarget.LimbTargets` last, with ``with_targets``)."""
    from mscript.retarget import RetargetOptions, normalize, retarget, solve
    from mscript.retarget.cache import cache_key

    if not edits:
        path = retarget(demo, robot, limbs, cache=cache)
        return (path, tuple(limbs), ()) + ((normalize(demo),) if with_targets else ())
    targets, warnings = _edit_targets(normalize(demo), edits)
    new_limbs = _edited_limbs(limbs, edits)
    options = RetargetOptions()
    key = None
    if cache is not None:
        key = _variant_key(cache_key(demo, robot, new_limbs, options), edits)
        hit = cache.get(key)
        if hit is not None:
            return (hit, new_limbs, warnings) + ((targets,) if with_targets else ())
    path = solve(targets, robot, new_limbs, options)
    if cache is not None and key is not None:
        cache.put(key, path)
    return (path, new_limbs, warnings) + ((targets,) if with_targets else ())


def _robot(robot):
    from mscript.robots import Robot, load_robot

    if robot is None:
        raise MscriptError("a demo file needs --robot NAME to be retargeted", hint="e.g. --robot g1")
    return robot if isinstance(robot, Robot) else load_robot(robot)


def _limbs(using) -> tuple[str, ...]:
    from mscript.retarget import limbs_for

    if isinstance(using, str):
        return limbs_for(using)
    return tuple(using)


def demo_motion(demo_path, robot, using: str | Sequence[str] = "upper body", *, cache=None,
                edits=()) -> MotionData:
    """A demonstration retargeted onto ``robot`` (cached in ``cache``), with its key frames."""
    from mscript.demos import read_demo

    robot = _robot(robot)
    limbs = _limbs(using)
    path, limbs, _ = _demo_path(read_demo(demo_path), robot, limbs, edits, cache)
    return _assemble(robot, str(demo_path), [(Path(demo_path).name, path.times, path.q,
                                              _driven_mask(robot, limbs), False)], limbs)


# -- scripts ------------------------------------------------------------------------

def _checked(file, robot, cache, search_path=None):
    from mscript.interpreter import Interpreter, RunOptions

    if not Path(file).is_file():
        raise MscriptError(f"'{file}': no such file")
    interp = Interpreter(RunOptions(robot=robot if isinstance(robot, str) else None, cache=False,
                                    search_path=search_path))
    checked = interp.check(file)
    from mscript.robots import Robot

    rob = robot if isinstance(robot, Robot) else interp.robot(None, checked.robot)
    return checked, rob


def _script_ir(checked, file, name):
    from mscript.semantics.lower import lower_name, lower_script

    if name is None:
        if not checked.plays:
            raise MscriptError(f"'{file}' plays nothing: name the motion to draw",
                               hint="defined: " + ", ".join(sorted(checked.definitions)))
        return lower_script(checked)
    if name not in checked.definitions:
        raise MscriptError(f"'{name}' is not defined in {file}",
                           hint=did_you_mean(name, checked.definitions)
                           or "defined: " + ", ".join(sorted(checked.definitions)))
    return lower_name(checked, name)


def _push_edits(ir, edits):
    from mscript.semantics import lower as L

    for e in edits:
        ir = L._push_edit(ir, e)
    return ir


def _script_pieces(checked, file, name, robot, cache, edits=(), seed: int | None = 0):
    from mscript.compose import BuildContext, fill, flatten
    from mscript.robots import LIMBS

    ir = _push_edits(_script_ir(checked, file, name), edits)
    ctx = BuildContext(robot=robot, cache=cache, seed=seed)
    pieces = fill(flatten(ir, ctx), robot.standing_q)
    limbs = [l for l in LIMBS if robot.limbs.get(l) and any(p.driven[list(robot.limbs[l])].any() for p in pieces)]
    rows = [(p.label, p.times, p.q, p.driven, p.hold) for p in pieces]
    return rows, tuple(limbs), tuple(ctx.warnings)


def script_motion(file, name: str | None = None, robot=None, *, cache=None, edits=(),
                  search_path: str | None = None) -> MotionData:
    """Motion ``name`` of a ``.motion`` script (None: what its ``play`` lines perform), as the
    interpreter builds it, on ``robot`` (None: the script's ``robot``)."""
    checked, robot = _checked(file, robot, cache, search_path)
    rows, limbs, _ = _script_pieces(checked, file, name, robot, cache, edits)
    return _assemble(robot, f"{file}:{name}" if name else str(file), rows, limbs)


# -- wrist paths ----------------------------------------------------------------------

def target_positions(robot, targets, sides: Sequence[str]) -> dict[str, np.ndarray]:
    """side -> ``(n, 3)`` the IK's wrist targets (paper eq. 4) for normalized ``targets``, in :data:`FRAME`."""
    from mscript.retarget.ik import arm_problem

    axes = np.asarray(robot.body_axes, dtype=float)
    out = {}
    for s in sides:
        wrist, _ = arm_problem(robot, s).targets(targets)
        out[s] = np.asarray(wrist, dtype=float) @ axes
        out[s].setflags(write=False)
    return out


def _wrist_path(label: str, data: MotionData, warnings=(), targets=None, path=None) -> WristPath:
    sides = driven_sides(data.limbs)
    if not sides:
        raise MscriptError(f"{data.source}: drives no arm of {data.robot.name}, so there is no wrist path",
                           hint="use --using 'left arm' (or a motion that moves an arm)")
    pos = wrist_positions(data.robot, data.q, sides)
    shoulders = {s: shoulder_position(data.robot, s) for s in sides}
    tpos = werr = None
    if targets is not None:
        tpos = MappingProxyType(target_positions(data.robot, targets, sides))
    if path is not None:
        werr = MappingProxyType({s: np.asarray(path.wrist_error[s]) for s in sides if s in path.wrist_error})
    return WristPath(label=label, times=data.times, positions=MappingProxyType(pos), key_index=data.key_index,
                     targets=tpos, wrist_error=werr,
                     shoulders=MappingProxyType(shoulders), segments=data.segments, warnings=tuple(warnings),
                     robot=data.robot.name)


def wrist_paths(source, robot=None, *, name: str | None = None, using: str | Sequence[str] = "upper body",
                variants: Sequence[str] = (), cache=None, search_path: str | None = None) -> list[WristPath]:
    """The wrist path of a demo (or of motion ``name`` of a script) and of each variant.

    Args:
        source: a demo file (``.bvh``, ``.mvnx``, ``.csv``) or a ``.motion`` script.
        robot: a robot name or :class:`~mscript.robots.Robot` (needed for a
            demo; for a script it overrides the script's ``robot``).
        name: the script's motion (None: what its ``play`` lines perform).
        using: the limbs a demo drives (ignored for scripts).
        variants: edits as written in a script, e.g. ``"rotate 30deg"``,
            ``"scale 1.5"``: each is applied to the normalized targets
            (for a script: pushed onto every clip of the motion, after the
            script's own edits) and solved again.
        cache: a :class:`~mscript.retarget.Cache`, or None.

    Returns:
        ``[original, variant 1, ...]``; each a :class:`WristPath` in :data:`FRAME`.
    """
    edits_of = [(str(v), parse_variant(v)) for v in variants]
    out = []
    if Path(source).suffix.lower() in DEMO_EXTENSIONS:
        from mscript.demos import read_demo

        robot = _robot(robot)
        limbs = _limbs(using)
        demo = read_demo(source)
        for label, edits in [("original", ())] + edits_of:
            path, lb, warns, targets = _demo_path(demo, robot, limbs, edits, cache, with_targets=True)
            data = _assemble(robot, str(source), [(Path(source).name, path.times, path.q,
                                                   _driven_mask(robot, lb), False)], lb)
            out.append(_wrist_path(label, data, warns, targets, path))
        return out
    checked, robot = _checked(source, robot, cache, search_path)
    for label, edits in [("original", ())] + edits_of:
        rows, limbs, warns = _script_pieces(checked, source, name, robot, cache, edits)
        data = _assemble(robot, f"{source}:{name}" if name else str(source), rows, limbs)
        out.append(_wrist_path(label, data, warns))
    return out
