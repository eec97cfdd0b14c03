r"""Body clearance of an edit: where ``rotate`` or ``scale`` would bring an arm into the body,
the edit is held back there, with a warning.

An edit acts on robot-free :class:`~mscript.retarget.LimbTargets`, so it cannot
know where the robot's torso and hips are. A rotation that turns a left-hand
figure to the right (``infinity rotate -30deg``) asks the hand to pass
*through* a robot's torso. IK then keeps the arm's control points out of the
keep-out volumes (``[keepout]`` in the robot profile, the same volumes and
margin as for any motion), but only by fighting its targets: the wrist misses
its target by up to half an arm length, the path swerves around the body at
the velocity limit, and the key-frame spline the timing stage plays
(3 deg RMS, 8 deg worst case) cuts the swerve, so the played path grazes
the body (g1: 0.4 mm from the torso, or a collision in ``--fastest``).

:func:`keep_clear` compares IK of the motion before the edit (``reference``)
with IK of the edited one. A frame *needs* clearance where the edited arm is
within ``margin + buffer`` of a keep-out volume and misses its targets by much
more than the reference did (:attr:`ClearanceOptions.wrist_error`,
:attr:`ClearanceOptions.elbow_error`): IK holds it out of the body against
its targets. There the edit is blended back toward the reference,

.. math::

    w(t) = \mathrm{lerp}(w_{ref}(t), w_{edit}(t), \lambda(t)), \quad
    |w(t)| = \mathrm{lerp}(|w_{ref}(t)|, |w_{edit}(t)|, \lambda(t))

(the same for the elbow; for a rotation this is a partial rotation, for a
scale a partial scale), with :math:`\lambda(t) \in [0, 1]` lowered at the
frames that need it (rounds of IK, each lowering them by
:attr:`ClearanceOptions.shrink`) and ramped in and out over
:attr:`ClearanceOptions.ramp` seconds, so the held-back stretch adds no jerk.
``lambda = 0`` is the reference, whose clearance is what retargeting keeps
for unedited motions. One warning per arm names the edit's line, the arm's
control point and the keep-out volume, the times, the clearance the full edit
would leave and how much of the edit is kept.

An edit that needs nothing returns its targets unchanged (the same object),
and motions without edits never come here: unedited paths are bit-identical.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from mscript.errors import Diagnostic, MscriptError, Span
from mscript.edit._common import Edited, describe_runs, frame_runs, warning, with_arms
from mscript.retarget.normalize import LimbTargets

__all__ = ["ClearanceOptions", "keep_clear", "arm_clearance", "blend", "apply_edits", "edit_name"]


@dataclass(frozen=True)
class ClearanceOptions:
    """How :func:`keep_clear` holds an edit back.

    Attributes:
        buffer: metres beyond the keep-out margin within which an arm counts as
            against a keep-out volume.
        wrist_error: how much more (fraction of the arm length) than the
            reference the wrist of an arm against a volume may miss its target
            (a frame held back is held until it misses by less than half that).
            On the stdlib edits the harmless ones miss by at most 0.15 more,
            the hand-through-the-body ones by 0.45-0.6.
        elbow_error: the same for the elbow direction, degrees (harmless: at
            most 18, through the body: 28-36).
        ramp: seconds over which the kept share of the edit goes from 1 to 0
            (in and out of a held-back stretch), about.
        shrink: factor on the kept share of the frames that still need
            clearance, per round.
        rounds: most rounds of IK after the first check.
    """

    buffer: float = 0.005
    wrist_error: float = 0.2
    elbow_error: float = 30.0
    ramp: float = 1.0
    shrink: float = 0.55
    rounds: int = 6

    def __post_init__(self) -> None:
        if not (self.buffer >= 0 and self.wrist_error > 0 and self.elbow_error > 0 and self.ramp > 0
                and 0 < self.shrink < 1 and self.rounds >= 1):
            raise MscriptError(f"invalid clearance options: {self}")


def blend(reference: LimbTargets, edited: LimbTargets, share: dict[str, np.ndarray]) -> LimbTargets:
    """``edited`` with each arm in ``share`` (side -> ``(n,)`` kept share of the edit, 0..1)
    blended back toward ``reference``: vectors interpolated, their length interpolated
    separately (see the module docstring). Other arms and fields are ``edited``'s."""
    arms = {}
    for side, lam in share.items():
        lam = np.asarray(lam, dtype=float)[:, None]
        ref, ed = reference.arms[side], edited.arms[side]
        arms[side] = tuple(_lerp(a, b, lam) for a, b in ((ref.wrist, ed.wrist), (ref.elbow, ed.elbow)))
    return with_arms(edited, arms)


def _lerp(a: np.ndarray, b: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """``(n, 3)`` vectors between ``a`` and ``b`` at ``lam`` ``(n, 1)``, length interpolated too;
    exactly ``b`` where ``lam`` is 1 and ``a`` where it is 0."""
    v = a + lam * (b - a)
    na, nb, nv = (np.linalg.norm(x, axis=1, keepdims=True) for x in (a, b, v))
    length = na + lam * (nb - na)
    v = np.where(nv > 1e-12, v * (length / np.maximum(nv, 1e-12)), v)
    return np.where(lam >= 1.0, b, np.where(lam <= 0.0, a, v))


def arm_clearance(targets: LimbTargets, robot, limbs: Sequence[str], retarget_options=None):
    """IK of ``targets`` on ``robot`` with ``limbs`` and, per driven arm, ``(n,)`` the smallest
    distance (metres) between its keep-out control points and the keep-out volumes along it
    (:func:`mscript.retarget.ik.keepout_clearance`). Returns ``(JointPath, {side: (n,)})``."""
    import warnings

    from mscript.retarget import solve
    from mscript.retarget.ik import KeepoutWarning, keepout_clearance

    with warnings.catch_warnings():
        # the caller's own solve of the final targets reports what is left
        warnings.simplefilter("ignore", KeepoutWarning)
        path = solve(targets, robot, limbs, retarget_options)
    return path, keepout_clearance(path, robot)


def _ramped(cap: np.ndarray, times: np.ndarray, ramp: float) -> np.ndarray:
    """The largest smooth ``(n,)`` share at most ``cap`` (frames): eroded over a quarter
    ``ramp``, slopes at most ``2 / ramp`` per second, box-averaged over a quarter ``ramp``
    (the average of values each at most the cap over its window stays under the cap)."""
    from scipy.ndimage import minimum_filter1d, uniform_filter1d

    n = len(cap)
    if n < 2:
        return cap.copy()
    dt = float(np.median(np.diff(times)))
    half = max(int(round(0.125 * ramp / dt)), 0)
    width = 2 * half + 1
    eroded = minimum_filter1d(cap, width, mode="nearest")
    slope = 2.0 / ramp
    fwd = np.minimum.accumulate(eroded - slope * times) + slope * times
    bwd = (np.minimum.accumulate((eroded + slope * times)[::-1]) - slope * times[::-1])[::-1]
    lam = np.minimum(fwd, bwd)
    lam = uniform_filter1d(lam, width, mode="nearest") if width > 1 else lam
    return np.clip(np.minimum(lam, 1.0), 0.0, 1.0)


def _closest(robot, path, side: str, frame: int) -> tuple[str, str, str]:
    """At ``frame`` of ``path``: the arm's control point and the keep-out volume (and its
    link) closest to each other."""
    import pinocchio as pin

    from mscript.robots.model import clearances

    ko = robot.keepout
    model = robot.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, np.asarray(path.q[frame], dtype=float))
    a, b = ko.volumes_world(model, data)
    pts = ko.points_world(side, model, data)
    c, _ = clearances(pts, np.asarray(ko.point_radius[side]), a, b, np.asarray(ko.volume_radius))
    p, v = np.unravel_index(int(np.argmin(c)), c.shape)
    link = model.frames[int(ko.volume_frames[v])].name
    return ko.point_names[side][p], ko.volume_names[v], link


def keep_clear(reference: LimbTargets, edited: LimbTargets, robot, limbs: Sequence[str], *,
               span: Span | None = None, what: str = "the edit", options: ClearanceOptions | None = None,
               retarget_options=None) -> Edited:
    """``edited`` held back toward ``reference`` where it brings an arm into the body.

    Args:
        reference: the targets before the edit (same frames as ``edited``).
        edited: the targets after it.
        robot: the :class:`~mscript.robots.Robot`; without ``[keepout]`` nothing
            is checked.
        limbs: the limbs the motion drives on it (as passed to ``solve``).
        span: the edit's place in the script; every warning carries it.
        what: how to name the edit in messages (``"rotate -30deg"``).
        options: :class:`ClearanceOptions`.
        retarget_options: the :class:`~mscript.retarget.RetargetOptions` the
            motion is retargeted with.

    Returns:
        :class:`~mscript.edit.Edited`: ``edited`` itself when no frame needs
        clearance, else the blended targets, and one warning per arm held back.
    """
    options = options or ClearanceOptions()
    limbs = tuple(limbs)
    sides = [l[: -len("_arm")] for l in limbs if l.endswith("_arm")]
    if robot.keepout is None or not sides or edited is reference:
        return Edited(edited, ())
    if len(reference.times) != len(edited.times):
        raise MscriptError(f"{what}: the edited motion has {len(edited.times)} frames, "
                           f"the original {len(reference.times)}", span)
    sides = [s for s in sides if reference.arms[s] is not edited.arms[s]]
    if not sides:
        return Edited(edited, ())

    def solver(t: LimbTargets):
        return arm_clearance(t, robot, limbs, retarget_options)

    times = np.asarray(edited.times, dtype=float)
    margin = float(robot.keepout.margin)
    ref = solver(reference)
    first = solver(edited)
    near = margin + options.buffer
    held = {s: np.zeros(len(times), dtype=bool) for s in sides}

    def short(run) -> dict[str, np.ndarray]:
        """Per side: frames near a volume where the edited arm misses its targets by much
        more than the reference did (IK holds it out of the body against its targets); a
        frame already held back stays so until it misses by less than half that."""
        path, clear = run
        out = {}
        for s in sides:
            dw = path.wrist_error[s] - ref[0].wrist_error[s]
            de = path.elbow_error[s] - ref[0].elbow_error[s]
            k = np.where(held[s], 0.5, 1.0)
            out[s] = (clear[s] < near) & ((dw > k * options.wrist_error) | (de > k * options.elbow_error))
        return out

    bad = short(first)
    first_bad = bad
    todo = [s for s in sides if bad[s].any()]
    if not todo:
        return Edited(edited, ())
    cap = {s: np.ones(len(times)) for s in todo}
    share = {s: np.ones(len(times)) for s in todo}
    result = edited
    for _ in range(options.rounds):
        live = [s for s in todo if bad[s].any()]
        if not live:
            break
        for s in live:
            held[s] |= bad[s]
            cap[s][bad[s]] *= options.shrink
            share[s] = _ramped(cap[s], times, options.ramp)
        result = blend(reference, edited, share)
        bad = short(solver(result))
    out: list[Diagnostic] = []
    for s in todo:
        runs = frame_runs(share[s] < 1.0 - 1e-9)
        miss = first[0].wrist_error[s] - ref[0].wrist_error[s]
        turn = first[0].elbow_error[s] - ref[0].elbow_error[s]
        worst = int(np.argmax(np.where(first_bad[s], miss + turn / options.elbow_error * options.wrist_error,
                                       -np.inf)))
        point, volume, link = _closest(robot, first[0], s, worst)
        kept = int(np.argmin(share[s]))
        text = (f"{what}: the {s} arm would reach into the body at {times[worst]:.2f} s ('{point}' pressed "
                f"against keep-out '{volume}' on {link}, the wrist {max(miss[worst], 0.0):.0%} of the arm "
                f"length and the elbow {max(turn[worst], 0.0):.0f} deg further off target than unedited); "
                f"the edit is held back {describe_runs(times, runs)}, down to {share[s][kept]:.0%} of it "
                f"at {times[kept]:.2f} s")
        if bad[s].any():
            text += f", and still presses against the body {describe_runs(times, frame_runs(bad[s]))}"
        out.append(warning(text, span, "turn or scale it less, or move it away from the body"))
    return Edited(result, tuple(out))


def edit_name(kind: str, value: float | None) -> str:
    """How a script writes an edit: ``rotate -30deg``, ``scale 1.2``, ``mirror``."""
    if kind == "rotate":
        return f"rotate {np.degrees(value):.4g}deg"
    if kind == "scale":
        return f"scale {value:.4g}"
    return kind


def _merge_rotations(edits: tuple) -> tuple:
    """``edits`` with every run of consecutive rotations about the same axis made one rotation by the
    sum of their angles (``rotate a`` then ``rotate b`` is ``rotate a+b``: a law of the edit, tested),
    at the first one's span; a run that sums to no turn at all is dropped. So the body-clearance check
    judges the run's net turn: ``rotate 30deg rotate -30deg`` is the clip as it was, even where the
    first turn alone would have been held back (checked turn by turn, the second would then turn the
    held-back part the other way)."""
    import dataclasses

    out: list = []
    for e in edits:
        prev = out[-1] if out else None
        if e.kind == "rotate" and prev is not None and prev.kind == "rotate" \
                and _same_axis(prev.axis, e.axis):
            out[-1] = dataclasses.replace(prev, value=prev.value + e.value)
        else:
            out.append(e)
    return tuple(e for e in out if not (e.kind == "rotate" and abs(e.value) <= 1e-12))


def _same_axis(a, b) -> bool:
    a, b = a or "z", b or "z"
    if isinstance(a, str) or isinstance(b, str):
        return isinstance(a, str) and isinstance(b, str) and a == b
    return bool(np.allclose(np.asarray(a, float) / np.linalg.norm(a), np.asarray(b, float) / np.linalg.norm(b),
                            atol=1e-12))


def apply_edits(targets: LimbTargets, edits: Sequence, robot=None, limbs: Sequence[str] = (), *,
                retarget_options=None, options: ClearanceOptions | None = None) -> Edited:
    """Apply a script's edits in order (each with ``kind`` = ``rotate``/``scale``/``mirror``,
    ``value`` (radians, factor), ``axis`` and ``span``), each ``rotate`` and ``scale`` then
    kept clear of the body (:func:`keep_clear`) when ``robot`` is given. Consecutive rotations
    about the same axis are applied and checked as one (:func:`_merge_rotations`). ``limbs``: the
    limbs the result is retargeted with (after any mirror). Returns the targets and every warning,
    in edit order. No edits (or turns that cancel): ``targets`` itself."""
    from mscript.edit.direction import rotate
    from mscript.edit.magnitude import scale
    from mscript.edit.mirror import mirror, mirror_limbs

    warns: list[Diagnostic] = []
    edits = _merge_rotations(tuple(edits))
    for i, e in enumerate(edits):
        before = targets
        # the limbs this edit's targets are performed with: mirrors after it swap the arms
        flips = sum(x.kind == "mirror" for x in edits[i + 1:]) % 2
        own = mirror_limbs(limbs) if flips else tuple(limbs)
        if e.kind == "rotate":
            targets, w = rotate(targets, e.value, axis=e.axis or "z", span=e.span)
        elif e.kind == "scale":
            targets, w = scale(targets, e.value, span=e.span)
        elif e.kind == "mirror":
            targets, w = mirror(targets, span=e.span)
        else:
            raise MscriptError(f"unknown edit '{e.kind}'", e.span)
        warns.extend(w)
        if robot is not None and e.kind in ("rotate", "scale"):
            targets, w = keep_clear(before, targets, robot, own, span=e.span, what=edit_name(e.kind, e.value),
                                    options=options, retarget_options=retarget_options)
            warns.extend(w)
    return Edited(targets, tuple(warns))
